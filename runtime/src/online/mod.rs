//! One online run: open a stream, build the engine for a mode, feed it every frame with its 2D
//! labels, and score the output labels against GT points when there are some. Shared by
//! `svseg run`, `compare`, `collect` and `demo`.

pub mod source;

pub use source::{FrameLabels, LabelSource};

use crate::dataset::{self, Format, FrameBuffers};
use crate::eval::predict::{labels_from_map, observed_from_map, observed_labels_from_map};
use crate::eval::{ClassList, Confusion};
use crate::points::{read_points, LabelledPoints};
use std::path::{Path, PathBuf};
use svseg_core::camera::Frame;
use svseg_core::engine::{Engine, FrameReport, LabelledMap, StdClock};
use svseg_core::labels::LabelImage;
use svseg_core::model::Model;
use svseg_core::segment::features::{FeatureMask, Neighbourhood};
use svseg_core::segment::refresh::RefreshConfig;
use svseg_core::segment::Mode;
use svseg_core::supervoxel::SupervoxelConfig;
use svseg_core::{Config, MemoryBudget, VoxelMap};

/// Errors of a run (any stage's typed error, boxed with its context).
pub type RunError = Box<dyn std::error::Error + Send + Sync>;

/// Largest share of a run's frames that may be skipped. More, and the stream is not what the
/// run takes it for (wrong layout, garbage or mis-encoded files): its figures would describe a
/// fraction of it, so the run fails instead.
pub const MAX_SKIPPED_SHARE: f64 = 0.5;

/// Accepted worker thread counts: more than 256 threads is no machine this runs on, and a
/// pool of 100 000 threads never finishes starting.
pub const THREADS_RANGE: std::ops::RangeInclusive<usize> = 1..=256;

/// A run setting outside its documented range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SettingError {
    /// A worker thread count outside [`THREADS_RANGE`].
    #[error("threads {threads} is outside {}..={}", THREADS_RANGE.start(), THREADS_RANGE.end())]
    Threads {
        /// The count given.
        threads: usize,
    },
}

/// The worker pool for `threads` (None: all cores), checked against [`THREADS_RANGE`].
pub fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool, RunError> {
    if let Some(threads) = threads.filter(|t| !THREADS_RANGE.contains(t)) {
        return Err(SettingError::Threads { threads }.into());
    }
    Ok(rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()?)
}

/// How many skip reasons a [`StreamError`] quotes.
pub const REASONS_QUOTED: usize = 3;

/// A run whose frames were mostly unusable: no result is reported for it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StreamError {
    /// Not one frame was processed.
    #[error("{path}: no frame of {frames} could be processed; {}", quote(reasons))]
    NoFrames {
        /// The stream.
        path: PathBuf,
        /// Frames the run tried.
        frames: usize,
        /// The first skipped frames and why (at most [`REASONS_QUOTED`]).
        reasons: Vec<(usize, String)>,
    },
    /// More than [`MAX_SKIPPED_SHARE`] of the frames were skipped.
    #[error(
        "{path}: {skipped} of {frames} frames skipped, more than half; {}",
        quote(reasons)
    )]
    TooManySkipped {
        /// The stream.
        path: PathBuf,
        /// Frames skipped.
        skipped: usize,
        /// Frames the run tried.
        frames: usize,
        /// The first skipped frames and why (at most [`REASONS_QUOTED`]).
        reasons: Vec<(usize, String)>,
    },
}

fn quote(reasons: &[(usize, String)]) -> String {
    if reasons.is_empty() {
        return "no frame to read".into();
    }
    let quoted: Vec<String> = reasons
        .iter()
        .map(|(index, reason)| format!("frame {index}: {reason}"))
        .collect();
    format!("first reasons: {}", quoted.join("; "))
}

/// Fails a run over `path` that tried `frames` frames and skipped `skipped` (index, reason)
/// when it processed none or skipped more than [`MAX_SKIPPED_SHARE`] of them. Every command
/// that walks a stream calls this before it reports any figure.
pub fn check_skipped(
    path: &Path,
    frames: usize,
    skipped: &[(usize, String)],
) -> Result<(), StreamError> {
    let reasons = || skipped.iter().take(REASONS_QUOTED).cloned().collect();
    if skipped.len() >= frames {
        return Err(StreamError::NoFrames {
            path: path.to_path_buf(),
            frames,
            reasons: reasons(),
        });
    }
    if skipped.len() as f64 > MAX_SKIPPED_SHARE * frames as f64 {
        return Err(StreamError::TooManySkipped {
            path: path.to_path_buf(),
            skipped: skipped.len(),
            frames,
            reasons: reasons(),
        });
    }
    Ok(())
}

/// What to run on which stream.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// Dataset folder or `.sens` file.
    pub dataset: PathBuf,
    /// Override format detection.
    pub format: Option<Format>,
    /// ScanNet `scannetv2-labels.combined.tsv` for `label-filt/`.
    pub label_map: Option<PathBuf>,
    /// Where the 2D labels come from.
    pub labels: LabelSource,
    /// GT points (default `<dataset>/gt_points.ply` when present).
    pub gt: Option<PathBuf>,
    /// The system to run.
    pub mode: Mode,
    /// Supervoxel-CNN weights (postcard file) for the SVConv modes.
    pub weights: Option<PathBuf>,
    /// Voxel edge length, metres.
    pub voxel_size_m: f32,
    /// Fuse the labels of every N-th frame (motion can add keyframes).
    pub keyframe_every: u32,
    /// Process at most this many frames.
    pub frames: Option<usize>,
    /// With GT, score the reconstructed part after every this-many-th frame for the curve over
    /// the stream (0: only at the end).
    pub eval_every: u32,
    /// Worker threads (None: all cores), in [`THREADS_RANGE`].
    pub threads: Option<usize>,
    /// Integration and the network on a GPU adapter when there is one (`Compute::Gpu`).
    pub gpu: bool,
    /// Frame-to-model tracking (`Config::tracking`): the stream's poses only anchor the first
    /// frame. A stream without poses is tracked whatever this says ([`track_when_poseless`]).
    pub track: bool,
    /// With tracking, `TrackingConfig::photometric_weight` (0: depth alone).
    pub photometric_weight: f32,
    /// Capacity of the block arena (8 KiB per block; None: `MapConfig`'s default), checked by
    /// `Config::validate` and allocated fallibly.
    pub max_blocks: Option<u32>,
    /// Evict far blocks when the map fills, and where to (`Config::eviction`); `None` refuses
    /// new blocks once the map is full.
    pub evict: Option<EvictTo>,
    /// With `evict`: the keep radius, metres (None: [`eviction_for`]'s).
    pub keep_radius_m: Option<f32>,
    /// Largest fixed storage the engine may allocate, MiB (None: `Config`'s default, 8 GiB);
    /// a configuration above it is refused before anything is allocated.
    pub memory_limit_mib: Option<u64>,
    /// False runs an SVConv mode without its network (`svseg collect`).
    pub run_network: bool,
    /// Predictions per supervoxel in the temporal vote (1 = the latest).
    pub temporal_window: u8,
    /// Predict every dirty supervoxel, not only those whose features drifted
    /// (`svseg_core::segment::refresh`).
    pub predict_every_dirty: bool,
    /// Supervoxel modes: observed voxels with no label take the nearest committed label
    /// within this many voxels (`SegmentConfig::fill_radius_vox`; 0 leaves them unlabelled).
    pub fill_radius_vox: u8,
    /// The network's label input without a model (`SegmentConfig::label_weighting`; sample
    /// collection); `None` takes the model's.
    pub label_weighting: Option<svseg_core::model::LabelWeighting>,
    /// Overrides of the supervoxel stage's tracking and re-clustering settings.
    pub overrides: SupervoxelOverrides,
}

/// Switches frame-to-model tracking on (`TrackingConfig::default()`, as `--track` does) when
/// the stream has no poses, so its first frame anchors the map at the identity and the others
/// are tracked from it. Tracking holds no fixed storage, so the configuration's memory budget
/// is unchanged. Returns whether the stream is tracked for want of poses.
pub fn track_when_poseless(config: &mut Config, has_poses: bool) -> bool {
    if has_poses {
        return false;
    }
    config
        .tracking
        .get_or_insert_with(svseg_core::track::TrackingConfig::default);
    true
}

/// What `run` and `fuse` print for a stream they track for want of poses.
pub const POSELESS_LINE: &str = "no poses in the stream: tracking the camera";

/// Where evicted blocks go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum EvictTo {
    /// An in-memory store (`svseg_core::evict::MemoryStore`).
    Memory,
    /// A scratch file of the run ([`crate::block_file::FileStore`]).
    File(PathBuf),
}

/// `svseg_core::evict::EvictionConfig` for `config` with `keep_radius_m`, else the default
/// radius raised to the least `Config::validate` accepts for the voxel size (a block diagonal
/// past the depth range and the truncation) when the default is below it.
pub fn eviction_for(
    config: &Config,
    keep_radius_m: Option<f32>,
) -> svseg_core::evict::EvictionConfig {
    let default = config.default_eviction();
    svseg_core::evict::EvictionConfig {
        keep_radius_m: keep_radius_m.unwrap_or(default.keep_radius_m),
        ..default
    }
}

/// `--recluster-changes`, `--recluster-thickness-m` and `--drift-test-period-scans` of the
/// commands that cluster: overrides of `SupervoxelConfig`'s re-clustering and drift-test
/// settings; an unset one keeps the default.
#[derive(clap::Args, Debug, Clone, Copy, Default, PartialEq)]
pub struct SupervoxelOverrides {
    /// Re-cluster a touched supervoxel once its members changed this many times per member
    /// since it formed and it is thick (below); 0: off [default: 0.25].
    #[arg(long)]
    pub recluster_changes: Option<f32>,
    /// ... only when its members spread at least this far along its normal (standard
    /// deviation, m); 0: every changed one, at up to 3× the clustering work [default: 0.02].
    #[arg(long)]
    pub recluster_thickness_m: Option<f32>,
    /// Test tracked voxels for geometry and colour drift on every this-many-th scan of their
    /// block (new and removed voxels, and edited blocks, every scan); 1: every voxel every
    /// scan [default: 4].
    #[arg(long)]
    pub drift_test_period_scans: Option<u8>,
}

impl SupervoxelOverrides {
    /// Writes the set overrides into `config`.
    pub fn apply(&self, config: &mut SupervoxelConfig) {
        if let Some(x) = self.recluster_changes {
            config.recluster_changes = x;
        }
        if let Some(x) = self.recluster_thickness_m {
            config.recluster_thickness_m = x;
        }
        if let Some(x) = self.drift_test_period_scans {
            config.drift_test_period_scans = x;
        }
    }
}

impl RunSpec {
    /// A spec with the paper's settings (1 cm, keyframe every 10) for `dataset` and `mode`.
    pub fn new(dataset: PathBuf, mode: Mode) -> Self {
        RunSpec {
            dataset,
            format: None,
            label_map: None,
            labels: LabelSource::Dataset,
            gt: None,
            mode,
            weights: None,
            voxel_size_m: 0.01,
            keyframe_every: 10,
            frames: None,
            eval_every: 10,
            threads: None,
            gpu: false,
            track: false,
            photometric_weight: 0.0,
            max_blocks: None,
            evict: None,
            keep_radius_m: None,
            memory_limit_mib: None,
            run_network: true,
            temporal_window: 1,
            predict_every_dirty: false,
            fill_radius_vox: svseg_core::segment::SegmentConfig::default().fill_radius_vox,
            label_weighting: svseg_core::segment::SegmentConfig::default().label_weighting,
            overrides: SupervoxelOverrides::default(),
        }
    }

    /// The engine configuration of this spec.
    pub fn config(&self) -> Config {
        let mut config = Config::with_voxel_size(self.voxel_size_m);
        if let Some(n) = self.max_blocks {
            config.map.max_blocks = n;
        }
        if let Some(mib) = self.memory_limit_mib {
            config.memory_limit_bytes = mib.saturating_mul(1 << 20);
        }
        config.labels.keyframes.every_n_frames = self.keyframe_every;
        config.segment.mode = self.mode;
        if self.gpu {
            config.compute = svseg_core::Compute::Gpu;
        }
        if self.track {
            config.tracking = Some(svseg_core::track::TrackingConfig {
                photometric_weight: self.photometric_weight,
                ..Default::default()
            });
        }
        if self.evict.is_some() {
            config.eviction = Some(eviction_for(&config, self.keep_radius_m));
        }
        config.segment.run_network = self.run_network;
        config.segment.temporal_window = self.temporal_window;
        config.segment.fill_radius_vox = self.fill_radius_vox;
        config.segment.label_weighting = self.label_weighting;
        self.overrides.apply(&mut config.supervoxel);
        if self.predict_every_dirty {
            config.segment.refresh = RefreshConfig::ALWAYS;
        }
        config
    }
}

/// A finished run: the engine with its map, the per-frame reports, the GT points and the
/// scores over frames.
pub struct RunResult {
    /// The engine after the last frame.
    pub engine: Engine<StdClock>,
    /// One report per processed frame.
    pub reports: Vec<FrameReport>,
    /// Frames whose files could not be read (index, reason naming the file); they were
    /// skipped. At most [`MAX_SKIPPED_SHARE`] of the frames, else the run is an error.
    pub skipped: Vec<(usize, String)>,
    /// GT points, when given or found.
    pub gt: Option<LabelledPoints>,
    /// (frames processed, mIoU on the part reconstructed so far) every `RunSpec::eval_every`
    /// frames.
    pub miou_over_frames: Vec<(u32, f64)>,
    /// Microseconds spent in those evaluations (not counted in the frames' reports) and their
    /// number.
    pub eval_us: u64,
    /// See `eval_us`.
    pub evaluations: u32,
    /// `input_ids[id]`: some 2D label image given to the engine held dataset id `id`.
    pub input_ids: [bool; 256],
    /// With eviction: every block of the walk after the last frame, resident and stored
    /// (`Engine::whole_map`), which the outputs are made from.
    pub whole_map: Option<VoxelMap>,
    /// The stream had no poses, so the camera was tracked ([`track_when_poseless`]).
    pub poseless: bool,
    /// The process's peak resident memory when the last frame was done, before the outputs
    /// (and, with eviction, the whole map) were made, bytes; `None` off Linux.
    pub loop_peak_rss_bytes: Option<u64>,
}

impl RunResult {
    /// The output labels over the whole walk: the engine's map, or with eviction the whole map.
    pub fn labels(&self) -> LabelledMap<'_> {
        let map = self.whole_map.as_ref().unwrap_or(self.engine.map());
        self.engine.labels_over(map)
    }
}

/// What the engine was given for one processed frame: the frame (depth, colour, pose,
/// intrinsics) and, when there was one, its 2D label image.
#[derive(Debug, Clone, Copy)]
pub struct FrameInput<'a> {
    /// The frame as the engine read it.
    pub frame: &'a Frame<'a>,
    /// Its 2D labels (None: the frame came without, or the source gave none).
    pub labels: Option<&'a LabelImage<'a>>,
}

/// Called after each processed frame with the engine, the frame index, its report and what
/// the engine was given.
pub type FrameHook<'a> =
    dyn FnMut(&Engine<StdClock>, usize, &FrameReport, &FrameInput<'_>) -> Result<(), RunError> + 'a;

/// Runs `spec`'s stream through the engine; `on_frame` sees every processed frame. A frame
/// whose files (images, pose, 2D labels) cannot be read is skipped with its reason; a run that
/// processes none, or skips more than [`MAX_SKIPPED_SHARE`], is a [`StreamError`]. A stream
/// without poses is tracked ([`track_when_poseless`]). The settings and their memory budget
/// are checked before the stream is opened, the engine allocated after.
pub fn run_stream(spec: &RunSpec, on_frame: &mut FrameHook<'_>) -> Result<RunResult, RunError> {
    let pool = thread_pool(spec.threads)?;
    let model = spec.weights.as_deref().map(read_model).transpose()?;
    let mut config = spec.config();
    MemoryBudget::of(&config, model.as_ref())?.check(config.memory_limit_bytes)?;
    let mut sequence = open_sequence(spec)?;
    let poseless = track_when_poseless(&mut config, sequence.has_poses());
    let mut engine = Engine::new(config, model, StdClock::default())?;
    if let Some(EvictTo::File(path)) = &spec.evict {
        let store = crate::block_file::FileStore::create(path)
            .map_err(|e| format!("--evict-to {}: {e}", path.display()))?;
        engine.set_block_store(Box::new(store))?;
    }
    let gt_path = spec.gt.clone().or_else(|| {
        let p = spec.dataset.join("gt_points.ply");
        p.is_file().then_some(p)
    });
    let gt = gt_path.as_deref().map(read_points).transpose()?;
    let (k, unit) = (sequence.intrinsics(), sequence.depth_unit_m());
    let count = spec
        .frames
        .map_or(sequence.len(), |n| n.min(sequence.len()));
    let (mut buffers, mut labels) = (FrameBuffers::new(), FrameLabels::default());
    let classes = ClassList::scannet20();
    let mut result = RunResult {
        engine,
        reports: Vec::with_capacity(count),
        skipped: Vec::new(),
        gt,
        miou_over_frames: Vec::new(),
        eval_us: 0,
        evaluations: 0,
        input_ids: [false; 256],
        whole_map: None,
        poseless,
        loop_peak_rss_bytes: None,
    };
    for index in 0..count {
        if let Err(e) = sequence.read_frame(index, &mut buffers) {
            result.skipped.push((index, e.to_string()));
            continue;
        }
        let image = match labels.labels_for(&spec.labels, index, &buffers, k, unit) {
            Ok(image) => image,
            Err(e) => {
                result.skipped.push((index, e.to_string()));
                continue;
            }
        };
        if let Some(image) = &image {
            image
                .ids
                .iter()
                .for_each(|&id| result.input_ids[id as usize] = true);
        }
        let frame = buffers.frame(k, unit);
        let engine = &mut result.engine;
        let report = pool.install(|| engine.process(&frame, image.as_ref()))?;
        let input = FrameInput {
            frame: &frame,
            labels: image.as_ref(),
        };
        on_frame(&result.engine, index, &report, &input)?;
        result.reports.push(report);
        let due = spec.eval_every > 0 && (index + 1) % spec.eval_every as usize == 0;
        if let (Some(gt), true) = (&result.gt, due) {
            let start = std::time::Instant::now();
            let whole = match spec.evict {
                Some(_) => Some(result.engine.whole_map()?),
                None => None,
            };
            let map = whole.as_ref().unwrap_or(result.engine.map());
            let miou = observed_miou(&classes, gt, &result.engine.labels_over(map))?;
            result.miou_over_frames.push((index as u32 + 1, miou));
            result.eval_us += start.elapsed().as_micros() as u64;
            result.evaluations += 1;
        }
    }
    check_skipped(&spec.dataset, count, &result.skipped)?;
    result.loop_peak_rss_bytes = peak_rss_bytes();
    if spec.evict.is_some() {
        result.whole_map = Some(result.engine.whole_map()?);
    }
    Ok(result)
}

/// The process's peak resident set size so far (`VmHWM` of `/proc/self/status`), bytes;
/// `None` where that file is not there or not readable.
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// mIoU of the engine's output labels at the GT points of the reconstructed part: what the
/// curve over the stream samples, equal to [`score`]'s second figure. One map search per
/// point finds both whether it is reconstructed and its label, so a sample every few frames
/// stays cheap.
pub fn observed_miou(
    classes: &ClassList,
    gt: &LabelledPoints,
    labels: &LabelledMap<'_>,
) -> Result<f64, crate::eval::EvalError> {
    let found =
        observed_labels_from_map(labels.map(), &gt.positions_m, |i, _| labels.output_label(i));
    let (labels, predicted): (Vec<u32>, Vec<u32>) = gt
        .labels
        .iter()
        .zip(&found)
        .filter_map(|(&l, p)| Some((l, (*p)?)))
        .unzip();
    let mut seen = Confusion::new(classes);
    seen.accumulate(Path::new("map"), &labels, &predicted)?;
    Ok(seen.metrics().miou)
}

/// The engine's output labels at the GT points, scored at all of them (ScanNet protocol:
/// never-reconstructed points are misses) and at those of the reconstructed part (within 2
/// voxels of an observed surface voxel). Returns (all, reconstructed).
pub fn score(
    classes: &ClassList,
    gt: &LabelledPoints,
    labels: &LabelledMap<'_>,
) -> Result<(Confusion, Confusion), crate::eval::EvalError> {
    let predicted = predicted_at(gt, labels);
    score_labels(classes, gt, labels, &predicted)
}

/// The output label at each GT point (0 = none).
pub fn predicted_at(gt: &LabelledPoints, labels: &LabelledMap<'_>) -> Vec<u32> {
    labels_from_map(labels.map(), &gt.positions_m, |i, _| labels.output_label(i))
}

/// [`score`] for labels already computed with [`predicted_at`].
pub fn score_labels(
    classes: &ClassList,
    gt: &LabelledPoints,
    labels: &LabelledMap<'_>,
    predicted: &[u32],
) -> Result<(Confusion, Confusion), crate::eval::EvalError> {
    let mut all = Confusion::new(classes);
    all.accumulate(Path::new("map"), &gt.labels, predicted)?;
    let observed = observed_from_map(labels.map(), &gt.positions_m);
    let keep = |v: &[u32]| -> Vec<u32> {
        v.iter()
            .zip(&observed)
            .filter(|(_, &o)| o)
            .map(|(&l, _)| l)
            .collect()
    };
    let mut seen = Confusion::new(classes);
    seen.accumulate(Path::new("map"), &keep(&gt.labels), &keep(predicted))?;
    Ok((all, seen))
}

/// Opens the dataset, through the ScanNet label map when one is given.
fn open_sequence(spec: &RunSpec) -> Result<Box<dyn dataset::Sequence>, RunError> {
    Ok(match &spec.label_map {
        Some(tsv) => Box::new(
            dataset::ScanNetExport::open(&spec.dataset)?
                .with_label_mapping(dataset::LabelMapping::from_scannet_tsv(tsv)?),
        ),
        None => dataset::open(&spec.dataset, spec.format)?,
    })
}

/// Reads and packs a weights file.
pub fn read_model(path: &Path) -> Result<Model, RunError> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    Model::from_bytes(&bytes).map_err(|e| format!("{}: {e}", path.display()).into())
}

/// The shipped default weights (`weights/svconv-default.svw` in the repository), if present.
pub fn default_weights() -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../weights/svconv-default.svw");
    p.is_file().then_some(p)
}

/// The shipped weights for `mode`, if present: the default weights for the modes whose network
/// inputs are the full model's (`svconv`, `svconv-no-crf`, and `svconv-no-bp`, which then runs
/// the BP-trained model on VCCS supervoxels), `weights/ablations/<mode>.svw` for the ablations
/// whose inputs differ (`svconv-no-2d`, `svconv-no-3d`, `pointconv-uniform`); `None` for the
/// modes without a network.
pub fn shipped_weights(mode: Mode) -> Option<PathBuf> {
    if !mode.needs_model() {
        return None;
    }
    let full_inputs =
        mode.features() == FeatureMask::ALL && mode.neighbourhood() == Neighbourhood::Adjacent;
    if full_inputs {
        return default_weights();
    }
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../weights/ablations")
        .join(format!("{}.svw", mode.name()));
    p.is_file().then_some(p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Args;

    #[test]
    fn a_frame_with_a_far_pose_is_skipped_with_its_file_and_the_run_goes_on() {
        let Some(src) = crate::dataset::test_support::seven_scenes_dir() else {
            return;
        };
        let tmp = tempfile::tempdir().unwrap();
        crate::dataset::test_support::copy_seven_scenes(&src, tmp.path(), 3);
        let pose = tmp.path().join("frame-000001.pose.txt");
        std::fs::write(&pose, "1 0 0 1e39\n0 1 0 0\n0 0 1 0\n0 0 0 1\n").unwrap();
        let mut spec = RunSpec::new(tmp.path().into(), Mode::MaxPool);
        spec.voxel_size_m = 0.04;
        let result = run_stream(&spec, &mut |_, _, _, _| Ok(())).unwrap();
        assert_eq!(result.reports.len(), 2);
        assert_eq!(result.skipped.len(), 1);
        let (index, reason) = &result.skipped[0];
        assert_eq!(*index, 1);
        assert!(reason.contains(&*pose.to_string_lossy()), "{reason}");
    }

    #[test]
    fn tracking_is_switched_on_only_for_a_stream_without_poses() {
        let mut config = Config::with_voxel_size(0.04);
        assert!(!track_when_poseless(&mut config, true));
        assert_eq!(config.tracking, None);
        assert!(track_when_poseless(&mut config, false));
        assert_eq!(
            config.tracking,
            Some(svseg_core::track::TrackingConfig::default())
        );
        // `--track`'s settings are kept.
        let mut tracked = Config::with_voxel_size(0.04);
        let mut settings = svseg_core::track::TrackingConfig::default();
        settings.max_residual_m *= 2.0;
        tracked.tracking = Some(settings.clone());
        assert!(track_when_poseless(&mut tracked, false));
        assert_eq!(tracked.tracking, Some(settings));
    }

    #[test]
    fn a_stream_without_poses_is_tracked_and_says_so() {
        let Some(src) = crate::dataset::test_support::seven_scenes_dir() else {
            return;
        };
        let tmp = tempfile::tempdir().unwrap();
        crate::dataset::test_support::copy_seven_scenes_without_poses(&src, tmp.path(), 3);
        let mut spec = RunSpec::new(tmp.path().into(), Mode::MaxPool);
        spec.voxel_size_m = 0.04;
        spec.threads = Some(1);
        let result = run_stream(&spec, &mut |_, _, _, _| Ok(())).unwrap();
        assert!(result.poseless);
        assert!(result.engine.config().tracking.is_some());
        assert_eq!(result.reports.len(), 3);
        assert!(result.reports.iter().all(|r| r.track_lost.is_none()));

        crate::dataset::test_support::copy_seven_scenes(&src, tmp.path(), 3);
        let result = run_stream(&spec, &mut |_, _, _, _| Ok(())).unwrap();
        assert!(!result.poseless);
        assert!(result.engine.config().tracking.is_none());
    }

    #[test]
    fn a_stream_of_garbage_depth_frames_is_an_error_not_an_empty_result() {
        let Some(src) = crate::dataset::test_support::seven_scenes_dir() else {
            return;
        };
        let tmp = tempfile::tempdir().unwrap();
        crate::dataset::test_support::copy_seven_scenes(&src, tmp.path(), 3);
        let depth = |i: usize| tmp.path().join(format!("frame-{i:06}.depth.png"));
        for i in 0..3 {
            std::fs::write(depth(i), b"\x89PNG\r\n\x1a\ngarbage").unwrap();
        }
        let mut spec = RunSpec::new(tmp.path().into(), Mode::MaxPool);
        spec.voxel_size_m = 0.04;
        let err = run_stream(&spec, &mut |_, _, _, _| Ok(())).err().unwrap();
        match err.downcast_ref::<StreamError>() {
            Some(StreamError::NoFrames {
                path,
                frames: 3,
                reasons,
            }) => {
                assert_eq!(path, tmp.path());
                let indices: Vec<usize> = reasons.iter().map(|r| r.0).collect();
                assert_eq!(indices, [0, 1, 2]);
                assert!(reasons[0].1.contains(&*depth(0).to_string_lossy()));
            }
            other => panic!("{other:?}: {err}"),
        }
        assert!(
            err.to_string().contains("first reasons: frame 0: "),
            "{err}"
        );

        // Two of three skipped is more than half; one of three is not.
        crate::dataset::test_support::copy_seven_scenes(&src, tmp.path(), 1);
        let err = run_stream(&spec, &mut |_, _, _, _| Ok(())).err().unwrap();
        assert!(
            matches!(
                err.downcast_ref::<StreamError>(),
                Some(StreamError::TooManySkipped {
                    skipped: 2,
                    frames: 3,
                    ..
                })
            ),
            "{err}"
        );
        let mut spec_one = spec.clone();
        spec_one.frames = Some(0);
        let err = run_stream(&spec_one, &mut |_, _, _, _| Ok(()))
            .err()
            .unwrap();
        assert!(err.to_string().contains("no frame of 0"), "{err}");
    }

    #[test]
    fn threads_and_capacity_are_bounded_with_typed_errors() {
        for threads in [0, 257, 100_000] {
            let err = thread_pool(Some(threads)).err().unwrap();
            assert_eq!(
                err.downcast_ref::<SettingError>(),
                Some(&SettingError::Threads { threads })
            );
        }
        assert_eq!(thread_pool(Some(1)).unwrap().current_num_threads(), 1);
        let mut spec = RunSpec::new(PathBuf::from("nowhere"), Mode::MaxPool);
        spec.max_blocks = Some(1 << 10);
        assert_eq!(spec.config().map.max_blocks, 1 << 10);
        spec.threads = Some(100_000);
        let err = run_stream(&spec, &mut |_, _, _, _| Ok(())).err().unwrap();
        assert!(err.downcast_ref::<SettingError>().is_some(), "{err}");
        spec.threads = Some(1);
        for max_blocks in [0, (1 << 28) + 1] {
            spec.max_blocks = Some(max_blocks);
            let err = run_stream(&spec, &mut |_, _, _, _| Ok(())).err().unwrap();
            assert_eq!(
                err.downcast_ref::<svseg_core::Error>(),
                Some(&svseg_core::Error::InvalidConfig("map.max_blocks"))
            );
        }
        // The largest capacity (2 TiB of voxels) is above the memory limit: refused with its
        // size before the stream is opened; a limit raised to it passes the budget, and the
        // stream, opened before the engine allocates, is the error.
        spec.max_blocks = Some(1 << 28);
        let err = run_stream(&spec, &mut |_, _, _, _| Ok(())).err().unwrap();
        assert!(
            matches!(
                err.downcast_ref::<svseg_core::Error>(),
                Some(svseg_core::Error::MemoryBudget { needed_bytes, limit_bytes: 0x2_0000_0000 })
                    if *needed_bytes > 1 << 41
            ),
            "{err}"
        );
        spec.memory_limit_mib = Some(u64::MAX);
        let err = run_stream(&spec, &mut |_, _, _, _| Ok(())).err().unwrap();
        assert!(
            err.downcast_ref::<crate::dataset::DatasetError>().is_some(),
            "{err}"
        );
    }

    #[test]
    fn the_skip_rule_allows_at_most_half() {
        let p = Path::new("s");
        let skip = |n: usize| -> Vec<(usize, String)> { (0..n).map(|i| (i, "x".into())).collect() };
        check_skipped(p, 4, &skip(2)).unwrap();
        check_skipped(p, 1, &skip(0)).unwrap();
        assert!(matches!(
            check_skipped(p, 4, &skip(3)),
            Err(StreamError::TooManySkipped { skipped: 3, .. })
        ));
        match check_skipped(p, 10, &skip(10)) {
            Err(StreamError::NoFrames { reasons, .. }) => assert_eq!(reasons.len(), REASONS_QUOTED),
            other => panic!("{other:?}"),
        }
    }

    /// The help text states `SupervoxelConfig`'s defaults by hand; this keeps them equal.
    #[test]
    fn the_supervoxel_overrides_help_states_the_defaults() {
        let command = SupervoxelOverrides::augment_args(clap::Command::new("t"));
        let defaults = SupervoxelConfig::default();
        for (id, value) in [
            ("recluster_changes", defaults.recluster_changes.to_string()),
            (
                "recluster_thickness_m",
                defaults.recluster_thickness_m.to_string(),
            ),
            (
                "drift_test_period_scans",
                defaults.drift_test_period_scans.to_string(),
            ),
        ] {
            let arg = command.get_arguments().find(|a| a.get_id() == id).unwrap();
            let help = arg.get_help().unwrap().to_string();
            assert!(
                help.ends_with(&format!("[default: {value}]")),
                "{id}: {help}"
            );
        }
        let mut config = SupervoxelConfig::default();
        SupervoxelOverrides::default().apply(&mut config);
        assert_eq!(config, SupervoxelConfig::default());
        let set = SupervoxelOverrides {
            recluster_changes: Some(0.0),
            recluster_thickness_m: Some(0.05),
            drift_test_period_scans: Some(1),
        };
        set.apply(&mut config);
        assert_eq!(
            (
                config.recluster_changes,
                config.recluster_thickness_m,
                config.drift_test_period_scans
            ),
            (0.0, 0.05, 1)
        );
    }
}
