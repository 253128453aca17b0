//! `svseg run <dataset> --mode M --out DIR`: the online engine over a stream with its 2D
//! labels; writes `frames.jsonl` (one FrameReport per line), the labelled mesh, its pictures
//! (`map_top.png`, `map_oblique.png`) and, with GT points (default `<dataset>/gt_points.ply`,
//! as `svseg synth` writes), the ScanNet benchmark file, the evaluation and its plots, and the
//! pictures show the GT and the errors beside the prediction; prints per-stage medians and fps.

use super::CliResult;
use crate::dataset::Format;
use crate::eval::label_files::write_benchmark_txt;
use crate::eval::pictures::{render_map_panels, write_map_pictures, MapPanels};
use crate::eval::report::SceneMetrics;
use crate::eval::trajectory::{write_trajectory, Trajectory};
use crate::eval::{plots, report, ClassList, Confusion};
use crate::mesh_io::write_mesh_ply;
use crate::online::{self, FrameInput, LabelSource, RunError, RunResult, RunSpec};
use crate::synth::segmenter::Profile;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::Write;
use std::path::{Path, PathBuf};
use svseg_core::engine::{Engine, FrameReport, StdClock};
use svseg_core::segment::Mode;
use svseg_core::track::Lost;
use svseg_core::ComputeStatus;

/// Parses a mode name (`svconv`, `svconv-no-bp`, `svconv-no-2d`, `svconv-no-3d`,
/// `svconv-no-crf`, `maxpool`, `sf`, `psf`).
pub fn parse_mode(name: &str) -> Result<Mode, String> {
    Mode::from_name(name).ok_or_else(|| {
        let names: Vec<&str> = Mode::ALL.iter().map(|m| m.name()).collect();
        format!("unknown mode '{name}' (one of {})", names.join(", "))
    })
}

/// The stream and engine options shared by `run`, `compare` and `collect`.
#[derive(clap::Args, Debug, Clone)]
pub struct StreamArgs {
    /// Dataset folder or `.sens` file; 2D labels come from its `labels2d/` folder unless
    /// `--labels`, `--labels-gt` or `--simulate` says otherwise.
    pub dataset: PathBuf,
    /// Folder of 2D label images `<i>.png` (8-bit class ids) and optional `<i>-conf.png`.
    #[arg(long)]
    pub labels: Option<PathBuf>,
    /// Use the per-pixel ground truth (`label-nyu40/`, or `label-filt/` with `--label-map`) as
    /// the 2D labels: the `clean` case on real data.
    #[arg(long, conflicts_with = "labels")]
    pub labels_gt: bool,
    /// Simulate the 2D segmenter with this profile on each frame's per-pixel GT labels.
    #[arg(long, value_enum, conflicts_with_all = ["labels", "labels_gt"])]
    pub simulate: Option<Profile>,
    /// Seed of the simulated segmenter's errors.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// ScanNet `scannetv2-labels.combined.tsv`: read `label-filt/` through it. Never guessed.
    #[arg(long)]
    pub label_map: Option<PathBuf>,
    /// Ground-truth labelled points (any layout `svseg eval` reads).
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// Override format detection.
    #[arg(long, value_enum)]
    pub format: Option<Format>,
    /// Supervoxel-CNN weights for the SVConv modes (default: `--weights-dir`, else the shipped
    /// `weights/svconv-default.svw` or `weights/ablations/<mode>.svw`).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Folder of per-mode weights `<mode>.svw` (e.g. `svconv-no-bp.svw`), for comparing the
    /// ablations, each with the model trained for it.
    #[arg(long)]
    pub weights_dir: Option<PathBuf>,
    /// Voxel edge length, metres.
    #[arg(long, default_value_t = 0.01)]
    pub voxel_size_m: f32,
    /// Fuse the labels of every N-th frame (keyframes; motion can add more).
    #[arg(long, default_value_t = 10)]
    pub keyframe_every: u32,
    /// Process at most this many frames.
    #[arg(long)]
    pub frames: Option<usize>,
    /// With GT, score the reconstructed part every N frames for the mIoU curve over the stream
    /// (0: only at the end).
    #[arg(long, default_value_t = 10)]
    pub eval_every: u32,
    /// Worker threads, 1..=256 (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Estimate each frame's pose by frame-to-model tracking (ICP against the fused map); the
    /// stream's poses then only anchor the first frame (and score `trajectory.txt` with
    /// `svseg eval-trajectory`). A stream without poses is always tracked.
    #[arg(long)]
    pub track: bool,
    /// With tracking: weight of a photometric term against the fused colour (Open3D's hybrid
    /// odometry uses about 0.033); 0 tracks on depth alone.
    #[arg(long, default_value_t = 0.0)]
    pub photometric_weight: f32,
    /// Run TSDF integration and the Supervoxel-CNN on a GPU (a build with `--features gpu`);
    /// without a usable adapter the CPU path runs and the summary says why.
    #[arg(long)]
    pub gpu: bool,
    /// Capacity of the block arena (8 KiB per block), 1..=2^28 [default: 65536].
    #[arg(long)]
    pub max_blocks: Option<u32>,
    /// When the map passes 85 % of `--max-blocks`, evict the blocks farthest from the camera
    /// (beyond 5 m, least recently seen first) to memory, and read them back when the camera
    /// returns; the outputs cover every block. Without it a full map refuses new blocks.
    #[arg(long)]
    pub evict: bool,
    /// `--evict` into this file (created empty; it holds every record written) instead of
    /// memory.
    #[arg(long, value_name = "FILE")]
    pub evict_to: Option<PathBuf>,
    /// With `--evict`: blocks within this distance of the camera stay, metres [default: 5, or
    /// the least allowed: the depth range + the truncation + a block diagonal].
    #[arg(long)]
    pub keep_radius_m: Option<f32>,
    /// Largest fixed storage the engine may allocate, MiB [default: 8192]; a configuration
    /// above it is refused with its size before anything is allocated.
    #[arg(long)]
    pub memory_limit_mib: Option<u64>,
    /// Supervoxel modes: the label is the majority of the last N predictions (1 = latest).
    #[arg(long, default_value_t = 1)]
    pub temporal_window: u8,
    /// Supervoxel modes: predict every dirty supervoxel again, not only those whose features
    /// drifted past the refresh thresholds since their last prediction.
    #[arg(long)]
    pub predict_every_dirty: bool,
    /// Supervoxel modes: an observed voxel with no label takes the nearest committed label
    /// within this many voxels (0: it stays unlabelled; at most 8).
    #[arg(long, default_value_t = 2)]
    pub fill_radius_vox: u8,
    #[command(flatten)]
    pub overrides: online::SupervoxelOverrides,
}

impl StreamArgs {
    /// `--weights`, else `<weights-dir>/<mode>.svw`, else the shipped weights for `mode`.
    fn weights_for(&self, mode: Mode) -> Option<PathBuf> {
        if !mode.needs_model() {
            return None;
        }
        let in_dir = self
            .weights_dir
            .as_ref()
            .map(|d| d.join(format!("{}.svw", mode.name())));
        self.weights
            .clone()
            .or(in_dir)
            .or_else(|| online::shipped_weights(mode))
    }

    /// The run spec for `mode`.
    pub fn spec(&self, mode: Mode) -> RunSpec {
        let labels = match (&self.labels, self.labels_gt, self.simulate) {
            (Some(dir), _, _) => LabelSource::Folder(dir.clone()),
            (None, true, _) => LabelSource::GroundTruth,
            (None, false, Some(profile)) => LabelSource::Simulate {
                profile,
                seed: self.seed,
            },
            (None, false, None) => LabelSource::Dataset,
        };
        RunSpec {
            dataset: self.dataset.clone(),
            format: self.format,
            label_map: self.label_map.clone(),
            labels,
            gt: self.gt.clone(),
            mode,
            weights: self.weights_for(mode),
            voxel_size_m: self.voxel_size_m,
            keyframe_every: self.keyframe_every,
            frames: self.frames,
            eval_every: self.eval_every,
            threads: self.threads,
            gpu: self.gpu,
            track: self.track,
            photometric_weight: self.photometric_weight,
            max_blocks: self.max_blocks,
            evict: match (&self.evict_to, self.evict) {
                (Some(path), _) => Some(online::EvictTo::File(path.clone())),
                (None, true) => Some(online::EvictTo::Memory),
                (None, false) => None,
            },
            keep_radius_m: self.keep_radius_m,
            memory_limit_mib: self.memory_limit_mib,
            run_network: true,
            temporal_window: self.temporal_window,
            predict_every_dirty: self.predict_every_dirty,
            fill_radius_vox: self.fill_radius_vox,
            label_weighting: svseg_core::segment::SegmentConfig::default().label_weighting,
            overrides: self.overrides,
        }
    }
}

/// Arguments of `svseg run`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    #[command(flatten)]
    pub stream: StreamArgs,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// The system: svconv, svconv-no-bp, svconv-no-2d, svconv-no-3d, svconv-no-crf, maxpool,
    /// sf, psf.
    #[arg(long, value_parser = parse_mode, default_value = "maxpool")]
    pub mode: Mode,
    /// Also log the run to this Rerun recording (`.rrd`): images, pose, the labelled map,
    /// supervoxels, stage times. Needs a build with the `rerun` feature; without it the run
    /// stops with an error before it starts, rather than silently writing no recording.
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
    /// With `--rerun`: log the labelled map and the supervoxels every N frames and after the
    /// last one (0: only after the last one).
    #[arg(long, default_value_t = RERUN_MAP_EVERY, requires = "rerun")]
    pub rerun_map_every: u32,
}

/// Default of `--rerun-map-every`: a labelled 1 cm mesh of a room is tens of MB, so logging
/// it every frame would make the recording far larger than the stream.
pub const RERUN_MAP_EVERY: u32 = 50;

/// `--rerun` given to a binary built without the `rerun` feature.
#[cfg(not(feature = "rerun"))]
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "--rerun {}: this svseg was built without the `rerun` feature; rebuild with \
     `cargo build --release -p svseg-runtime --features rerun`",
    path.display()
)]
pub struct RerunUnavailable {
    /// The recording asked for.
    pub path: PathBuf,
}

/// What a run produced, for callers that go on with it (`demo`, `compare`, tests).
pub struct RunOutcome {
    /// The run (engine, reports, GT).
    pub run: RunResult,
    /// Scores at all GT points, when GT was given.
    pub confusion: Option<Confusion>,
    /// Scores at the GT points of the reconstructed part only.
    pub confusion_observed: Option<Confusion>,
    /// The rendered views of the labelled map (and of GT and errors with GT).
    pub pictures: MapPanels,
}

/// Runs the engine with a progress bar, writes every output into `out`, returns the figures.
pub fn run_stream(spec: &RunSpec, out: &Path) -> Result<RunOutcome, RunError> {
    run_stream_with(spec, out, &mut |_, _, _, _| Ok(()))
}

/// [`run_stream`], calling `on_frame` after each processed frame as well.
pub fn run_stream_with(
    spec: &RunSpec,
    out: &Path,
    on_frame: &mut online::FrameHook<'_>,
) -> Result<RunOutcome, RunError> {
    std::fs::create_dir_all(out)?;
    let mut lines = std::io::BufWriter::new(std::fs::File::create(out.join("frames.jsonl"))?);
    let bar = ProgressBar::new(spec.frames.unwrap_or(0) as u64).with_style(
        ProgressStyle::with_template("{bar:40} {pos} frames {per_sec} {msg}")?,
    );
    bar.set_message(spec.mode.name());
    let mut trajectory = Trajectory::default();
    let mut hook =
        |engine: &Engine<StdClock>, index: usize, report: &FrameReport, input: &FrameInput<'_>| {
            bar.inc(1);
            if let (None, Some(pose)) = (report.track_lost, engine.pose()) {
                trajectory.push(index as f64, &pose);
            }
            serde_json::to_writer(&mut lines, &ReportLine { index, report })?;
            lines.write_all(b"\n")?;
            on_frame(engine, index, report, input)
        };
    let run = online::run_stream(spec, &mut hook)?;
    bar.finish_and_clear();
    for (index, reason) in &run.skipped {
        writeln!(
            lines,
            "{}",
            serde_json::json!({"frame": index, "skipped": reason})
        )?;
    }
    lines.flush()?;
    drop(lines);
    write_trajectory(&out.join("trajectory.txt"), &trajectory)?;
    let labels = run.labels();
    let mesh = labels.labelled_mesh();
    write_mesh_ply(&out.join("mesh.ply"), &mesh)?;
    let classes = ClassList::scannet20();
    let predicted = run.gt.as_ref().map(|gt| online::predicted_at(gt, &labels));
    let truth = run.gt.as_ref().zip(predicted.as_deref());
    let pictures = render_map_panels(&mesh, truth, &classes, None);
    write_map_pictures(out, "map", &[(spec.mode.name(), &pictures)], &classes)?;
    let (names, times) = stage_times(&run.reports);
    let title = format!("time per frame by stage, {}", spec.mode.name());
    plots::plot_stage_times(
        &out.join("stage_times.png"),
        &title,
        &names,
        &times,
        (900, 450),
    )?;
    let mut outcome = RunOutcome {
        confusion: None,
        confusion_observed: None,
        pictures,
        run,
    };
    if let (Some(gt), Some(predicted)) = (&outcome.run.gt, predicted) {
        write_benchmark_txt(&out.join("prediction.txt"), &predicted)?;
        let labels = outcome.run.labels();
        let (all, seen) = online::score_labels(&classes, gt, &labels, &predicted)?;
        let frames = outcome.run.reports.len() as u32;
        let curve = &mut outcome.run.miou_over_frames;
        if curve.last().is_none_or(|&(f, _)| f != frames) {
            curve.push((frames, seen.metrics().miou));
        }
        let scene = SceneMetrics {
            name: scene_name(&spec.dataset),
            metrics: all.metrics(),
        };
        report::write_report(out, &all, &[scene])?;
        plots::plot_class_iou(
            &out.join("class_iou.png"),
            &classes,
            &all.metrics(),
            (800, 600),
        )?;
        let fps = plots::fps_per_frame(outcome.run.reports.iter().map(|r| r.total_us));
        let curve = plots::StreamCurve {
            name: spec.mode.name(),
            miou: &outcome.run.miou_over_frames,
            fps: &fps,
        };
        plots::plot_miou_over_frames(&out.join("miou_over_frames.png"), &[curve], (900, 450))?;
        report::write_report(&out.join("reconstructed"), &seen, &[])?;
        outcome.confusion = Some(all);
        outcome.confusion_observed = Some(seen);
    }
    Ok(outcome)
}

fn scene_name(dataset: &Path) -> String {
    dataset
        .file_name()
        .map_or_else(|| "scene".into(), |n| n.to_string_lossy().into_owned())
}

/// One `frames.jsonl` line: frame `index` and its report. Serialised straight into the
/// writer, so a line allocates nothing; keys in alphabetical order, as the lines have always
/// been written.
struct ReportLine<'a> {
    index: usize,
    report: &'a FrameReport,
}

impl serde::Serialize for ReportLine<'_> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let r = self.report;
        let mut s = serializer.serialize_struct("ReportLine", 42)?;
        s.serialize_field("allocated_blocks", &r.integration.allocated_blocks)?;
        s.serialize_field(
            "cell_uncounted_voxels",
            &r.supervoxel.cluster.uncounted_voxels,
        )?;
        s.serialize_field("changed_voxels_deferred", &r.supervoxel.track.deferred)?;
        s.serialize_field("commit_us", &r.commit_us)?;
        s.serialize_field("crf_us", &r.crf_us)?;
        s.serialize_field("deferred", &r.selection.deferred)?;
        s.serialize_field("dirty", &r.supervoxel.cluster.dirty)?;
        s.serialize_field("dirty_unchanged", &r.selection.unchanged)?;
        s.serialize_field("evicted_blocks", &r.eviction.evicted_blocks)?;
        s.serialize_field("evicted_kept", &r.eviction.kept_blocks)?;
        s.serialize_field("frame", &self.index)?;
        s.serialize_field("integrate_us", &r.integrate_us)?;
        s.serialize_field("kept_ids", &r.supervoxel.cluster.kept_ids)?;
        s.serialize_field("keyframe", &r.labels.keyframe)?;
        s.serialize_field("label_refused", &r.labels.refused)?;
        s.serialize_field("label_votes", &r.labels.votes)?;
        s.serialize_field("labels_us", &r.labels_us)?;
        s.serialize_field("map_blocks", &r.map_blocks)?;
        s.serialize_field("predict_us", &r.predict_us)?;
        s.serialize_field("predicted", &r.selection.selected)?;
        s.serialize_field(
            "reclustered_supervoxels",
            &r.supervoxel.cluster.reclustered_supervoxels,
        )?;
        s.serialize_field("reclustered_voxels", &r.supervoxel.cluster.reclustered)?;
        s.serialize_field("refused_blocks", &r.integration.refused_blocks)?;
        s.serialize_field("relabelled", &r.labels.relabelled)?;
        s.serialize_field("relabelled_supervoxels", &r.relabelled_supervoxels)?;
        s.serialize_field("reloaded_blocks", &r.eviction.reloaded_blocks)?;
        s.serialize_field("select_us", &r.select_us)?;
        s.serialize_field("store_errors", &r.eviction.store_errors)?;
        s.serialize_field("stored_blocks", &r.eviction.stored_blocks)?;
        s.serialize_field("supervoxels", &r.supervoxels)?;
        s.serialize_field(
            "supervoxels_refused",
            &r.supervoxel.cluster.refused_clusters,
        )?;
        s.serialize_field("supervoxels_us", &r.supervoxels_us)?;
        s.serialize_field("surface_refused", &r.supervoxel.track.refused)?;
        s.serialize_field("surface_voxels", &r.surface_voxels)?;
        s.serialize_field("total_us", &r.total_us)?;
        s.serialize_field("touched_blocks", &r.integration.touched_blocks)?;
        s.serialize_field("track_iterations", &r.track_iterations)?;
        s.serialize_field("track_lost", &r.track_lost.map(Lost::name))?;
        s.serialize_field("track_residual_um", &r.track_residual_um)?;
        s.serialize_field("track_us", &r.track_us)?;
        s.serialize_field("valid_pixels", &r.integration.valid_pixels)?;
        s.serialize_field(
            "working_voxels_deferred",
            &r.supervoxel.cluster.skipped_voxels,
        )?;
        s.end()
    }
}

/// With eviction: blocks evicted and read back over the run, the store and the peak map.
fn eviction_line(run: &RunResult) -> Option<String> {
    let config = run.engine.config();
    config.eviction.as_ref()?;
    let sum = |f: fn(&FrameReport) -> u32| run.reports.iter().map(|r| u64::from(f(r))).sum::<u64>();
    let peak = run.reports.iter().map(|r| r.map_blocks).max().unwrap_or(0);
    let stored = run.engine.block_store().map_or(0, |s| s.len());
    Some(format!(
        "eviction: {} blocks evicted, {} read back, {stored} stored at the end, map peak {peak} \
         of {} blocks, {} store errors",
        sum(|r| r.eviction.evicted_blocks),
        sum(|r| r.eviction.reloaded_blocks),
        config.map.max_blocks,
        sum(|r| r.eviction.store_errors),
    ))
}

/// Runs the command and prints per-stage medians, fps and the scores; with `--rerun`, logs
/// the run to a Rerun recording as well (feature `rerun`).
pub fn run(args: &Args) -> CliResult {
    let spec = args.stream.spec(args.mode);
    let outcome = match &args.rerun {
        None => run_stream(&spec, &args.out)?,
        Some(path) => run_logged(&spec, &args.out, path, args.rerun_map_every)?,
    };
    print_summary(&outcome);
    if let Some(path) = &args.rerun {
        println!(
            "  Rerun recording: {} (open with `rerun {0}`)",
            path.display()
        );
    }
    Ok(())
}

/// [`run_stream`] logging every frame to the Rerun recording `path`, the map every
/// `map_every` frames and after the last one.
#[cfg(feature = "rerun")]
pub fn run_logged(
    spec: &RunSpec,
    out: &Path,
    path: &Path,
    map_every: u32,
) -> Result<RunOutcome, RunError> {
    let mut log = crate::rerun_log::RerunLog::create(path, map_every)?;
    let mut last = None;
    let outcome = run_stream_with(spec, out, &mut |engine, index, report, input| {
        last = Some(index);
        Ok(log.log_frame(engine, index, report, input)?)
    })?;
    log.finish(&outcome.run.engine, last)?;
    Ok(outcome)
}

/// Without the `rerun` feature: the [`RerunUnavailable`] error, before anything runs.
#[cfg(not(feature = "rerun"))]
pub fn run_logged(
    _spec: &RunSpec,
    _out: &Path,
    path: &Path,
    _map_every: u32,
) -> Result<RunOutcome, RunError> {
    Err(RerunUnavailable {
        path: path.to_path_buf(),
    }
    .into())
}

/// A per-frame figure of a report, microseconds.
pub type StageField = fn(&FrameReport) -> u64;

/// The engine's stages and their report fields, in pipeline order.
pub const STAGES: [(&str, StageField); 7] = [
    ("integrate", |r| r.integrate_us),
    ("labels", |r| r.labels_us),
    ("supervoxels", |r| r.supervoxels_us),
    ("select", |r| r.select_us),
    ("predict", |r| r.predict_us),
    ("crf", |r| r.crf_us),
    ("commit", |r| r.commit_us),
];

/// The stage names and each frame's microseconds per stage, [`STAGES`] then `other` (the
/// frame's total less its stages), for the stacked chart.
pub fn stage_times(reports: &[FrameReport]) -> (Vec<&'static str>, Vec<Vec<u64>>) {
    let mut names: Vec<&str> = STAGES.iter().map(|(name, _)| *name).collect();
    names.push("other");
    let times = reports
        .iter()
        .map(|r| {
            let mut t: Vec<u64> = STAGES.iter().map(|(_, f)| f(r)).collect();
            t.push(r.total_us.saturating_sub(t.iter().sum()));
            t
        })
        .collect();
    (names, times)
}

/// Median and 99th percentile of a per-frame figure, milliseconds.
pub fn stage_ms(reports: &[FrameReport], f: StageField) -> (f64, f64) {
    let mut v: Vec<u64> = reports.iter().map(f).collect();
    v.sort_unstable();
    let at = |q: f64| {
        v.get(((v.len() as f64 - 1.0) * q).round() as usize)
            .copied()
            .unwrap_or(0)
    };
    (at(0.5) as f64 / 1e3, at(0.99) as f64 / 1e3)
}

/// The settings a run's figures depend on most: map resolution, supervoxel method and size,
/// the re-clustering of drifted supervoxels (`--recluster-changes`,
/// `--recluster-thickness-m`) and how often tracking tests for drift
/// (`--drift-test-period-scans`), so a printed summary says what it measured.
pub fn settings_line(config: &svseg_core::config::Config) -> String {
    let sv = &config.supervoxel;
    let recluster = match sv.recluster_changes {
        c if c > 0.0 => format!(
            "re-clustering at {c} changes per member, thickness ≥ {} m",
            sv.recluster_thickness_m
        ),
        _ => "re-clustering off".into(),
    };
    let drift = match sv.drift_test_period_scans {
        1 => "drift tested every scan".into(),
        n => format!("drift tested every {n} scans"),
    };
    let voxel_m = config.map.voxel_size_m;
    match config.segment.mode.cluster_method() {
        Some(method) => format!(
            "settings: voxel {voxel_m} m · {method:?} supervoxels, R {} m · {recluster} · {drift}",
            sv.supervoxel_size_m
        ),
        None => format!("settings: voxel {voxel_m} m · no supervoxels"),
    }
}

/// Where integration and the network ran, for the summary.
pub fn compute_line(status: &ComputeStatus) -> String {
    match status {
        ComputeStatus::Cpu => "compute: CPU".into(),
        ComputeStatus::Gpu { adapter } => format!("compute: GPU, {adapter}"),
        ComputeStatus::CpuFallback { reason } => {
            format!("compute: CPU (--gpu was given, but {reason})")
        }
    }
}

/// Per-stage medians, fps, the settings and, with GT, the score table.
pub fn print_summary(outcome: &RunOutcome) {
    let reports = &outcome.run.reports;
    let (total, p99) = stage_ms(reports, |r| r.total_us);
    println!(
        "{} ({} frames): median {total:.2} ms per frame ({:.1} fps), p99 {p99:.2} ms",
        outcome.run.engine.mode().name(),
        reports.len(),
        if total > 0.0 { 1e3 / total } else { 0.0 },
    );
    let parts: Vec<String> = STAGES
        .iter()
        .map(|(name, f)| format!("{name} {:.2}", stage_ms(reports, *f).0))
        .collect();
    println!("  median ms per stage: {}", parts.join(" · "));
    println!("  {}", settings_line(outcome.run.engine.config()));
    println!("  {}", compute_line(outcome.run.engine.compute()));
    if outcome.run.poseless {
        println!("  {}", online::POSELESS_LINE);
    }
    if let Some(line) = eviction_line(&outcome.run) {
        println!("  {line}");
    }
    if let Some(bytes) = outcome.run.loop_peak_rss_bytes {
        println!(
            "  peak resident memory by the last frame: {:.0} MiB",
            bytes as f64 / f64::from(1 << 20)
        );
    }
    if let (Some(all), Some(seen)) = (&outcome.confusion, &outcome.confusion_observed) {
        print!("{}", report::class_table(all.classes(), &all.metrics()));
        let m = seen.metrics();
        println!(
            "reconstructed part only ({} GT points): mIoU {:.4} · mAcc {:.4}",
            m.valid_points, m.miou, m.macc
        );
        let samples = outcome.run.evaluations;
        let run_us: u64 = reports.iter().map(|r| r.total_us).sum();
        if samples > 0 {
            println!(
                "  curve over the stream: scored {samples} times during the run, {:.1} ms each, \
                 {:.1} % of the engine's time",
                outcome.run.eval_us as f64 / 1e3 / f64::from(samples),
                100.0 * outcome.run.eval_us as f64 / run_us.max(1) as f64
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Without the feature, `--rerun` is refused with the way to enable it, before anything
    /// runs (the dataset here does not exist).
    #[cfg(not(feature = "rerun"))]
    #[test]
    fn rerun_without_the_feature_is_an_error_naming_the_feature() {
        let spec = RunSpec::new(PathBuf::from("nowhere"), Mode::MaxPool);
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("run.rrd");
        let err = run_logged(&spec, &tmp.path().join("out"), &path, 1)
            .err()
            .unwrap();
        assert_eq!(
            err.downcast_ref::<RerunUnavailable>(),
            Some(&RerunUnavailable { path: path.clone() })
        );
        assert!(err.to_string().contains("--features rerun"), "{err}");
        assert!(!path.exists() && !tmp.path().join("out").exists());
    }

    #[test]
    fn rerun_map_every_needs_rerun() {
        #[derive(clap::Parser)]
        struct Line {
            #[command(flatten)]
            args: Args,
        }
        use clap::Parser;
        let parse = |extra: &[&str]| {
            let mut line = vec!["run", "data", "--out", "o"];
            line.extend(extra);
            Line::try_parse_from(line).map(|l| l.args)
        };
        assert!(parse(&["--rerun-map-every", "5"]).is_err());
        let args = parse(&["--rerun", "r.rrd"]).unwrap();
        assert_eq!(args.rerun, Some(PathBuf::from("r.rrd")));
        assert_eq!(args.rerun_map_every, RERUN_MAP_EVERY);
        assert_eq!(parse(&[]).unwrap().rerun, None);
    }

    #[test]
    fn the_settings_line_names_resolution_method_size_reclustering_and_drift_test() {
        let mut config = svseg_core::config::Config::with_voxel_size(0.02);
        assert_eq!(
            settings_line(&config),
            "settings: voxel 0.02 m · BoundaryPreserving supervoxels, R 0.25 m · \
             re-clustering at 0.25 changes per member, thickness ≥ 0.02 m · \
             drift tested every 4 scans"
        );
        config.supervoxel.recluster_changes = 0.0;
        config.supervoxel.drift_test_period_scans = 1;
        let line = settings_line(&config);
        assert!(
            line.ends_with("R 0.25 m · re-clustering off · drift tested every scan"),
            "{line}"
        );
    }

    /// The capacity events of the supervoxel stage land in their own fields: changes the
    /// tracking buffer deferred, new voxels the working set deferred, voxels re-clustered,
    /// voxels the full R-cell table did not count.
    #[test]
    fn frames_jsonl_reports_the_supervoxel_stage_events() {
        let mut r = FrameReport::default();
        r.supervoxel.track.deferred = 5;
        r.supervoxel.track.refused = 3;
        r.supervoxel.cluster.skipped_voxels = 7;
        r.supervoxel.cluster.reclustered = 9;
        r.supervoxel.cluster.reclustered_supervoxels = 2;
        r.supervoxel.cluster.kept_ids = 1;
        r.supervoxel.cluster.uncounted_voxels = 11;
        let text = serde_json::to_string(&ReportLine {
            index: 4,
            report: &r,
        })
        .unwrap();
        let line: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(
            text,
            line.to_string(),
            "keys in the order a JSON map sorts them"
        );
        for (key, value) in [
            ("frame", 4),
            ("changed_voxels_deferred", 5),
            ("surface_refused", 3),
            ("working_voxels_deferred", 7),
            ("reclustered_voxels", 9),
            ("reclustered_supervoxels", 2),
            ("kept_ids", 1),
            ("cell_uncounted_voxels", 11),
        ] {
            assert_eq!(line[key], value, "{key}");
        }
    }
}
