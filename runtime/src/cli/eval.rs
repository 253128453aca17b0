//! `svseg eval`: scores predictions against labelled ground-truth points with the ScanNet
//! protocol, prints the per-class table and writes the report files and the IoU plot.

use super::CliResult;
use crate::eval::report::{self, SceneMetrics};
use crate::eval::{plots, predict, ClassList, Confusion};
use crate::points::read_points;
use std::path::{Path, PathBuf};

/// Name of the per-class IoU plot in the output folder.
pub const IOU_PLOT_FILE: &str = "class_iou.png";
/// Size of the per-class IoU plot, pixels.
const IOU_PLOT_SIZE_PX: (u32, u32) = (900, 640);

/// Arguments of `svseg eval`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Ground truth: ScanNet `*_vert_all.npy`, a Pointcept folder or a PLY with `label`
    /// (e.g. `*_vh_clean_2.labels.ply`). Repeat with `--pred` for several scenes: they share
    /// one confusion matrix, as in the ScanNet benchmark.
    #[arg(long, required = true)]
    pub gt: Vec<PathBuf>,
    /// Prediction for the `--gt` of the same position: `.txt` (ScanNet benchmark, one id per
    /// line), `.npy` label array, or `.ply` with `label` (nearest point within `--radius-m`).
    #[arg(long, required = true)]
    pub pred: Vec<PathBuf>,
    /// Class list (`id name [r g b]` per line); default: ScanNet's 20 benchmark classes.
    #[arg(long)]
    pub classes: Option<PathBuf>,
    /// Transfer radius for PLY predictions, metres, 1e-4..=1.
    #[arg(long, default_value_t = 0.05)]
    pub radius_m: f32,
    /// Output folder for `classes.md`, `confusion.csv`, `summary.json` and `class_iou.png`.
    #[arg(long)]
    pub out: PathBuf,
}

/// What an evaluation produced.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The matrix over all scenes.
    pub confusion: Confusion,
    /// Each scene's own figures.
    pub scenes: Vec<SceneMetrics>,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// Evaluates every (GT, prediction) pair and writes the report and the plot.
pub fn evaluate(args: &Args) -> Result<Outcome, Box<dyn std::error::Error + Send + Sync>> {
    if args.gt.len() != args.pred.len() {
        return Err(format!(
            "{} --gt paths but {} --pred paths: give one prediction per ground truth",
            args.gt.len(),
            args.pred.len()
        )
        .into());
    }
    let classes = match &args.classes {
        Some(path) => ClassList::read(path)?,
        None => ClassList::scannet20(),
    };
    let mut confusion = Confusion::new(&classes);
    let mut scenes = Vec::with_capacity(args.gt.len());
    for (gt_path, pred_path) in args.gt.iter().zip(&args.pred) {
        let gt = read_points(gt_path)?;
        let pred = predict::read_prediction(pred_path, &gt, args.radius_m)?;
        let mut scene = Confusion::new(&classes);
        scene.accumulate(pred_path, &gt.labels, &pred)?;
        confusion.accumulate(pred_path, &gt.labels, &pred)?;
        scenes.push(SceneMetrics {
            name: scene_name(gt_path),
            metrics: scene.metrics(),
        });
    }
    let mut files = report::write_report(&args.out, &confusion, &scenes)?;
    let plot = args.out.join(IOU_PLOT_FILE);
    plots::plot_class_iou(&plot, &classes, &confusion.metrics(), IOU_PLOT_SIZE_PX)?;
    files.push(plot);
    Ok(Outcome {
        confusion,
        scenes,
        files,
    })
}

fn scene_name(gt_path: &Path) -> String {
    gt_path.file_stem().map_or_else(
        || gt_path.display().to_string(),
        |s| s.to_string_lossy().into_owned(),
    )
}

/// Runs `svseg eval`.
pub fn run(args: &Args) -> CliResult {
    let outcome = evaluate(args)?;
    let metrics = outcome.confusion.metrics();
    print!(
        "{}",
        report::class_table(outcome.confusion.classes(), &metrics)
    );
    for s in &outcome.scenes {
        println!(
            "{}: overall acc {:.4}, mIoU {:.4} ({} valid points)",
            s.name, s.metrics.overall_acc, s.metrics.miou, s.metrics.valid_points
        );
    }
    for f in &outcome.files {
        println!("wrote {}", f.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::label_files::write_benchmark_txt;
    use crate::eval::EvalError;

    fn scene0000_00() -> Option<PathBuf> {
        let Some(data) = crate::shared_data_dir() else {
            eprintln!("skipped: ../shared/data not found");
            return None;
        };
        Some(data.join("scannet-scene0000/scene0000_00_vert_all.npy"))
    }

    fn args(gt: PathBuf, pred: PathBuf, out: &Path) -> Args {
        Args {
            gt: vec![gt],
            pred: vec![pred],
            classes: None,
            radius_m: 0.05,
            out: out.into(),
        }
    }

    #[test]
    fn scannet_gt_against_itself_scores_one() {
        let Some(gt) = scene0000_00() else { return };
        let labels = gt.with_file_name("scene0000_00_sem_label_all.npy");
        let dir = tempfile::tempdir().unwrap();
        let outcome = evaluate(&args(gt, labels, dir.path())).unwrap();
        let m = outcome.confusion.metrics();
        let present = m.per_class.iter().filter(|c| c.gt_points() > 0).count();
        assert!(present >= 10, "{present} classes present");
        assert!(m
            .per_class
            .iter()
            .all(|c| c.iou == c.acc && c.iou.is_none_or(|v| v == 1.0)));
        assert_eq!(
            (m.miou, m.macc, m.fwiou, m.overall_acc),
            (1.0, 1.0, 1.0, 1.0)
        );
        assert_eq!(outcome.scenes[0].metrics, m);
        for f in &outcome.files {
            assert!(f.is_file(), "{}", f.display());
        }
    }

    #[test]
    fn scannet_gt_against_a_flipped_copy_gives_the_hand_figure() {
        let Some(gt_path) = scene0000_00() else {
            return;
        };
        let gt = read_points(&gt_path).unwrap().labels;
        // Every 4th wall point becomes floor; every 3rd sofa point becomes unlabelled.
        let mut pred = gt.clone();
        let (mut walls, mut floors, mut sofas, mut to_floor, mut missed) = (0, 0, 0, 0, 0);
        for (i, p) in pred.iter_mut().enumerate() {
            match *p {
                1 => {
                    walls += 1;
                    if i % 4 == 0 {
                        (*p, to_floor) = (2, to_floor + 1);
                    }
                }
                2 => floors += 1,
                6 => {
                    sofas += 1;
                    if i % 3 == 0 {
                        (*p, missed) = (0, missed + 1);
                    }
                }
                _ => {}
            }
        }
        let dir = tempfile::tempdir().unwrap();
        let pred_path = dir.path().join("flipped.txt");
        write_benchmark_txt(&pred_path, &pred).unwrap();
        let outcome = evaluate(&args(gt_path, pred_path, dir.path())).unwrap();
        let m = outcome.confusion.metrics();
        let [wall, floor, sofa] = [0, 1, 5].map(|i| m.per_class[i].iou.unwrap());
        assert_eq!(wall, (walls - to_floor) as f64 / walls as f64);
        assert_eq!(floor, floors as f64 / (floors + to_floor) as f64);
        assert_eq!(sofa, (sofas - missed) as f64 / sofas as f64);
        let present = m.per_class.iter().filter(|c| c.iou.is_some()).count() as f64;
        let expected_miou = (wall + floor + sofa + (present - 3.0)) / present;
        assert!(
            (m.miou - expected_miou).abs() < 1e-12,
            "{} vs {expected_miou}",
            m.miou
        );
        let valid = m.valid_points as f64;
        let expected_oa = (valid - (to_floor + missed) as f64) / valid;
        assert!((m.overall_acc - expected_oa).abs() < 1e-12);
        assert_eq!(m.missed_points, missed as u64);
        eprintln!(
            "flipped scene0000_00: {to_floor} of {walls} walls → floor, {missed} of {sofas} \
             sofas missed: mIoU {:.4}, OA {:.4}",
            m.miou, m.overall_acc
        );
    }

    #[test]
    fn mismatched_inputs_are_errors() {
        let Some(gt) = scene0000_00() else { return };
        let dir = tempfile::tempdir().unwrap();
        let short = dir.path().join("short.txt");
        write_benchmark_txt(&short, &[1, 2, 3]).unwrap();
        let err = evaluate(&args(gt.clone(), short, dir.path())).unwrap_err();
        assert!(matches!(
            err.downcast_ref::<EvalError>(),
            Some(EvalError::LengthMismatch {
                gt: 81_369,
                pred: 3,
                ..
            })
        ));
        let mut two = args(gt.clone(), gt, dir.path());
        two.gt.push(PathBuf::from("other"));
        assert!(evaluate(&two).is_err());
    }
}
