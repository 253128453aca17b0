//! `svseg run <dataset> --mode maxpool|sf --out DIR`: the online engine over a stream with its
//! 2D labels, then the labelled mesh, the ScanNet benchmark file and the evaluation when GT
//! points exist (default `<dataset>/gt_points.ply`, as `svseg synth` writes).

use super::CliResult;
use crate::dataset::{self, Format, FrameBuffers};
use crate::eval::label_files::write_benchmark_txt;
use crate::eval::predict::{labels_from_map, observed_from_map};
use crate::eval::report::SceneMetrics;
use crate::eval::{plots, report, ClassList, Confusion};
use crate::mesh_io::write_mesh_ply;
use crate::points::{read_points, LabelledPoints};
use crate::synth::recorded::simulate_on_recorded;
use crate::synth::segmenter::{Prediction, Profile};
use crate::synth::RenderedFrame;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::Write;
use std::path::{Path, PathBuf};
use svseg_core::engine::{Engine, FrameReport, StdClock};
use svseg_core::labels::{LabelFusionMode, LabelImage};
use svseg_core::surface::marching_cubes;
use svseg_core::Config;

/// Label-fusion mode of `svseg run`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// The paper's per-voxel max-pooling labels.
    Maxpool,
    /// SemanticFusion's Bayesian per-voxel class probabilities.
    Sf,
}

/// Arguments of `svseg run`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Dataset folder or `.sens` file; 2D labels come from its `labels2d/` folder unless
    /// `--labels` is given.
    pub dataset: PathBuf,
    /// Output folder: mesh.ply, frames.jsonl, and with GT prediction.txt + the evaluation.
    #[arg(long)]
    pub out: PathBuf,
    /// Label-fusion mode.
    #[arg(long, value_enum, default_value = "maxpool")]
    pub mode: Mode,
    /// Folder of 2D label images `<i>.png` (8-bit class ids) and optional `<i>-conf.png`.
    #[arg(long)]
    pub labels: Option<PathBuf>,
    /// Use the per-pixel ground truth (`label-nyu40/`, or `label-filt/` with `--label-map`) as
    /// the 2D labels: the `clean` case on real data.
    #[arg(long, conflicts_with = "labels")]
    pub labels_gt: bool,
    /// Simulate the 2D segmenter with this profile on each frame's per-pixel GT labels (needs
    /// `label-nyu40/`, or `label-filt/` with `--label-map`); see `synth::recorded`.
    #[arg(long, value_enum, conflicts_with_all = ["labels", "labels_gt"])]
    pub simulate: Option<Profile>,
    /// Seed of the simulated segmenter's errors.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// ScanNet `scannetv2-labels.combined.tsv`: read a ScanNet export's `label-filt/` (ScanNet
    /// label ids) as NYU40 ground truth through it. Never guessed without it.
    #[arg(long)]
    pub label_map: Option<PathBuf>,
    /// Ground-truth labelled points (any layout `svseg eval` reads).
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// Override format detection.
    #[arg(long, value_enum)]
    pub format: Option<Format>,
    /// Voxel edge length, metres.
    #[arg(long, default_value_t = 0.01)]
    pub voxel_size_m: f32,
    /// Fuse the labels of every N-th frame (keyframes; motion can add more).
    #[arg(long, default_value_t = 10)]
    pub keyframe_every: u32,
    /// Process at most this many frames.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// What a run produced, for callers that go on with it (`demo`, tests).
pub struct RunOutcome {
    /// Per-frame reports.
    pub reports: Vec<FrameReport>,
    /// The evaluation over the final map, when GT was given: all GT points (ScanNet protocol:
    /// points never reconstructed are misses).
    pub confusion: Option<Confusion>,
    /// The same, on the GT points of the reconstructed part only (within 2 voxels of an
    /// observed surface voxel): what fusion and scoring allow for what was seen.
    pub confusion_observed: Option<Confusion>,
    /// (frame, mIoU on the part reconstructed so far) every 100 frames and at the end.
    pub miou_over_frames: Vec<(u32, f64)>,
}

/// Runs the engine and writes every output; returns the figures.
pub fn run_stream(args: &Args) -> Result<RunOutcome, Box<dyn std::error::Error + Send + Sync>> {
    let mut config = Config::with_voxel_size(args.voxel_size_m);
    config.labels.mode = match args.mode {
        Mode::Maxpool => LabelFusionMode::MaxPool,
        Mode::Sf => LabelFusionMode::Bayes,
    };
    config.labels.keyframes.every_n_frames = args.keyframe_every;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads.unwrap_or(0))
        .build()?;
    let mut sequence: Box<dyn dataset::Sequence> = match &args.label_map {
        Some(tsv) => Box::new(
            dataset::ScanNetExport::open(&args.dataset)?
                .with_label_mapping(dataset::LabelMapping::from_scannet_tsv(tsv)?),
        ),
        None => dataset::open(&args.dataset, args.format)?,
    };
    let gt_path = args.gt.clone().or_else(|| {
        let p = args.dataset.join("gt_points.ply");
        p.is_file().then_some(p)
    });
    let gt = gt_path.as_deref().map(read_points).transpose()?;
    std::fs::create_dir_all(&args.out)?;
    let mut lines = std::io::BufWriter::new(std::fs::File::create(args.out.join("frames.jsonl"))?);
    let mut engine = Engine::new(config, StdClock::default())?;
    let (k, unit) = (sequence.intrinsics(), sequence.depth_unit_m());
    let mut buffers = FrameBuffers::new();
    let mut external = ExternalLabels::default();
    let (mut scratch, mut simulated) = (RenderedFrame::default(), Prediction::default());
    let count = args
        .frames
        .map_or(sequence.len(), |n| n.min(sequence.len()));
    let bar = ProgressBar::new(count as u64).with_style(ProgressStyle::with_template(
        "{bar:40} {pos}/{len} frames {per_sec} eta {eta}",
    )?);
    let classes = ClassList::scannet20();
    let mut outcome = RunOutcome {
        reports: Vec::with_capacity(count),
        confusion: None,
        confusion_observed: None,
        miou_over_frames: Vec::new(),
    };
    for index in 0..count {
        bar.inc(1);
        if let Err(e) = sequence.read_frame(index, &mut buffers) {
            writeln!(
                lines,
                "{}",
                serde_json::json!({"frame": index, "skipped": e.to_string()})
            )?;
            continue;
        }
        let labels = match (&args.labels, args.simulate) {
            (Some(dir), _) => external.read(dir, index, (k.width, k.height))?,
            (None, Some(profile)) => match buffers.labels_gt.as_deref() {
                Some(gt) => {
                    let frame = buffers.frame(k, unit);
                    simulate_on_recorded(
                        &frame,
                        gt,
                        profile,
                        args.seed,
                        index as u64,
                        &mut scratch,
                        &mut simulated,
                    );
                    Some(LabelImage {
                        ids: &simulated.label,
                        confidence: Some(&simulated.confidence),
                    })
                }
                None => None,
            },
            (None, None) if args.labels_gt => buffers.labels_gt.as_deref().map(|ids| LabelImage {
                ids,
                confidence: None,
            }),
            (None, None) => buffers.labels2d.as_deref().map(|ids| LabelImage {
                ids,
                confidence: buffers.labels2d_confidence.as_deref(),
            }),
        };
        let frame = buffers.frame(k, unit);
        let report = pool.install(|| engine.process(&frame, labels.as_ref()))?;
        writeln!(lines, "{}", report_json(index, &report))?;
        outcome.reports.push(report);
        if let Some(gt) = &gt {
            if (index + 1) % 100 == 0 {
                let predicted = labels_from_map(engine.map(), &gt.positions_m);
                let (_, observed) = evaluate(&classes, gt, engine.map(), &predicted)?;
                outcome
                    .miou_over_frames
                    .push((index as u32 + 1, observed.metrics().miou));
            }
        }
    }
    bar.finish_and_clear();
    lines.flush()?;
    let mesh = marching_cubes(engine.map(), 1);
    write_mesh_ply(&args.out.join("mesh.ply"), &mesh)?;
    if let Some(gt) = &gt {
        let predicted = labels_from_map(engine.map(), &gt.positions_m);
        write_benchmark_txt(&args.out.join("prediction.txt"), &predicted)?;
        let (confusion, observed) = evaluate(&classes, gt, engine.map(), &predicted)?;
        outcome
            .miou_over_frames
            .push((count as u32, observed.metrics().miou));
        let scene = SceneMetrics {
            name: scene_name(&args.dataset),
            metrics: confusion.metrics(),
        };
        report::write_report(&args.out, &confusion, &[scene])?;
        plots::plot_class_iou(
            &args.out.join("class_iou.png"),
            &classes,
            &confusion.metrics(),
            (800, 600),
        )?;
        plots::plot_miou_over_frames(
            &args.out.join("miou_over_frames.png"),
            &outcome.miou_over_frames,
            (800, 400),
        )?;
        report::write_report(&args.out.join("reconstructed"), &observed, &[])?;
        outcome.confusion = Some(confusion);
        outcome.confusion_observed = Some(observed);
    }
    Ok(outcome)
}

/// Scores `predicted` (the map's labels at the GT points) at all GT points and at those of the
/// reconstructed part of `map`.
fn evaluate(
    classes: &ClassList,
    gt: &LabelledPoints,
    map: &svseg_core::VoxelMap,
    predicted: &[u32],
) -> Result<(Confusion, Confusion), crate::eval::EvalError> {
    let mut all = Confusion::new(classes);
    all.accumulate(Path::new("map"), &gt.labels, predicted)?;
    let observed = observed_from_map(map, &gt.positions_m);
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

fn scene_name(dataset: &Path) -> String {
    dataset
        .file_name()
        .map_or_else(|| "scene".into(), |n| n.to_string_lossy().into_owned())
}

fn report_json(index: usize, r: &FrameReport) -> serde_json::Value {
    serde_json::json!({
        "frame": index,
        "integrate_us": r.integrate_us,
        "labels_us": r.labels_us,
        "total_us": r.total_us,
        "map_blocks": r.map_blocks,
        "valid_pixels": r.integration.valid_pixels,
        "touched_blocks": r.integration.touched_blocks,
        "allocated_blocks": r.integration.allocated_blocks,
        "refused_blocks": r.integration.refused_blocks,
        "keyframe": r.labels.keyframe,
        "label_votes": r.labels.votes,
        "relabelled": r.labels.relabelled,
        "label_refused": r.labels.refused,
    })
}

/// Label images read from a folder given on the command line, into reused buffers.
#[derive(Default)]
struct ExternalLabels {
    ids: Vec<u8>,
    confidence: Vec<u8>,
    scratch: Vec<u8>,
}

impl ExternalLabels {
    fn read(
        &mut self,
        dir: &Path,
        index: usize,
        size: (u32, u32),
    ) -> Result<Option<LabelImage<'_>>, dataset::DatasetError> {
        let ids_path = dir.join(format!("{index}.png"));
        if !ids_path.is_file() {
            return Ok(None);
        }
        dataset::read_file_into(&ids_path, &mut self.scratch)?;
        dataset::decode_png_u8(&ids_path, &self.scratch, size, &mut self.ids)?;
        let conf_path = dir.join(format!("{index}-conf.png"));
        let has_conf = conf_path.is_file();
        if has_conf {
            dataset::read_file_into(&conf_path, &mut self.scratch)?;
            dataset::decode_png_u8(&conf_path, &self.scratch, size, &mut self.confidence)?;
        }
        Ok(Some(LabelImage {
            ids: &self.ids,
            confidence: has_conf.then_some(self.confidence.as_slice()),
        }))
    }
}

/// Runs the command and prints per-stage medians, fps and the scores.
pub fn run(args: &Args) -> CliResult {
    let outcome = run_stream(args)?;
    print_summary(&outcome);
    Ok(())
}

/// Per-stage medians, fps and, with GT, the score table.
pub fn print_summary(outcome: &RunOutcome) {
    let median = |f: fn(&FrameReport) -> u64| {
        let mut v: Vec<u64> = outcome.reports.iter().map(f).collect();
        v.sort_unstable();
        v.get(v.len() / 2).copied().unwrap_or(0) as f64 / 1e3
    };
    let total = median(|r| r.total_us);
    println!(
        "{} frames: median per frame {total:.2} ms ({:.1} fps): integrate {:.2} ms, labels {:.2} ms",
        outcome.reports.len(),
        if total > 0.0 { 1e3 / total } else { 0.0 },
        median(|r| r.integrate_us),
        median(|r| r.labels_us),
    );
    if let (Some(all), Some(seen)) = (&outcome.confusion, &outcome.confusion_observed) {
        print!("{}", report::class_table(all.classes(), &all.metrics()));
        let m = seen.metrics();
        println!(
            "reconstructed part only ({} GT points): mIoU {:.4} · mAcc {:.4}",
            m.valid_points, m.miou, m.macc
        );
    }
}
