//! Label fusion end to end on a procedural room: render a stream whose 2D labels come from the
//! `typical` simulated segmenter, run the engine in both label-fusion modes with the per-pixel
//! ground truth as 2D input (the clean case) and with the simulated labels, and score the maps
//! against the room's GT points.

use svseg::core::segment::Mode;
use svseg::runtime::cli::run::{run_stream, RunOutcome};
use svseg::runtime::online::{shipped_weights, LabelSource, RunSpec};
use svseg::runtime::synth::segmenter::Profile;

fn run(
    stream: &std::path::Path,
    out: std::path::PathBuf,
    mode: Mode,
    labels: LabelSource,
) -> RunOutcome {
    let mut spec = RunSpec::new(stream.to_path_buf(), mode);
    spec.labels = labels;
    spec.voxel_size_m = 0.02;
    spec.keyframe_every = 1;
    spec.threads = Some(2);
    run_stream(&spec, &out).unwrap()
}

#[test]
fn clean_labels_reach_the_fusion_ceiling_and_simulated_errors_cost_accuracy() {
    let tmp = tempfile::tempdir().unwrap();
    let stream = crate::room_stream(tmp.path(), 1, 45);
    for mode in [Mode::MaxPool, Mode::Sf, Mode::Psf] {
        let out = tmp.path().join(format!("{mode:?}-clean"));
        let clean = run(&stream, out.clone(), mode, LabelSource::GroundTruth);
        assert_eq!(clean.run.reports.len(), 45);
        let seen = clean.confusion_observed.unwrap().metrics();
        let all = clean.confusion.unwrap().metrics();
        assert!(
            seen.valid_points > 10_000,
            "{mode:?}: {} points seen",
            seen.valid_points
        );
        // Per-voxel modes keep each voted voxel's label; psf gives a supervoxel one label, so a
        // supervoxel straddling a boundary costs it a little more.
        let ceiling = if mode == Mode::Psf { 0.85 } else { 0.90 };
        assert!(seen.miou >= ceiling, "{mode:?}: clean mIoU {}", seen.miou);
        // The whole-room figure counts never-seen points as misses, so it is lower.
        assert!(all.miou < seen.miou);
        for file in [
            "mesh.ply",
            "prediction.txt",
            "summary.json",
            "class_iou.png",
            "frames.jsonl",
        ] {
            assert!(out.join(file).is_file(), "{mode:?}: {file} missing");
        }
        let typical = run(
            &stream,
            tmp.path().join(format!("{mode:?}-typical")),
            mode,
            LabelSource::Dataset,
        );
        let noisy = typical.confusion_observed.unwrap().metrics();
        eprintln!(
            "{mode:?}: reconstructed-part mIoU clean {:.4}, typical {:.4} ({} points); whole room clean {:.4}",
            seen.miou, noisy.miou, seen.valid_points, all.miou
        );
        assert!(
            noisy.miou < seen.miou - 0.05,
            "{mode:?}: typical {} vs clean {}",
            noisy.miou,
            seen.miou
        );
        // The same profile simulated afresh on the recorded frames' per-pixel GT labels.
        let sim_dir = tmp.path().join(format!("{mode:?}-sim"));
        let simulate = LabelSource::Simulate {
            profile: Profile::Typical,
            seed: 7,
        };
        let resim = run(&stream, sim_dir, mode, simulate);
        let resim = resim.confusion_observed.unwrap().metrics();
        eprintln!(
            "{mode:?}: --simulate typical on the recorded frames: mIoU {:.4}",
            resim.miou
        );
        assert!(
            resim.miou < seen.miou - 0.05 && resim.miou > 0.2,
            "{mode:?}: {}",
            resim.miou
        );
    }
}

/// Runs every mode on `stream` with its per-pixel GT as 2D labels and checks that each mode
/// that uses 2D labels stays accurate. The SVConv modes run their shipped weights
/// (`online::shipped_weights`: the default model, or `weights/ablations/<mode>.svw` for the
/// ablations whose inputs differ from the full model's).
///
/// Scored on the reconstructed part: overall accuracy ≥ 0.9 and mIoU ≥ 0.85 (the bound)
/// over the classes present in the GT. The standard mIoU (printed) also averages classes absent
/// from the GT that a handful of points were predicted as (IoU 0); on a short scan that sees
/// ~4k GT points three stray points of two absent classes take it from 0.89 to 0.64, which says
/// nothing about the mode.
fn every_mode_keeps_clean_labels_accurate(stream: &std::path::Path, frames: usize, what: &str) {
    let tmp = tempfile::tempdir().unwrap();
    for mode in Mode::ALL {
        let mut spec = RunSpec::new(stream.to_path_buf(), mode);
        spec.labels = LabelSource::GroundTruth;
        spec.voxel_size_m = 0.02;
        spec.keyframe_every = 1;
        spec.threads = Some(2);
        spec.frames = Some(frames);
        spec.weights = shipped_weights(mode);
        assert_eq!(
            spec.weights.is_some(),
            mode.needs_model(),
            "{}",
            mode.name()
        );
        let outcome = run_stream(&spec, &tmp.path().join(mode.name())).unwrap();
        assert_eq!(outcome.run.reports.len(), frames);
        let seen = outcome.confusion_observed.unwrap().metrics();
        let present: Vec<f64> = seen
            .per_class
            .iter()
            .filter(|c| c.gt_points() > 0)
            .filter_map(|c| c.iou)
            .collect();
        let miou_present = present.iter().sum::<f64>() / present.len().max(1) as f64;
        eprintln!(
            "{what}, clean 2D labels, {}: mIoU {:.4}, over GT classes {miou_present:.4}, \
             overall acc {:.4} ({} points)",
            mode.name(),
            seen.miou,
            seen.overall_acc,
            seen.valid_points
        );
        assert!(
            seen.valid_points > 2_000,
            "{}: {}",
            mode.name(),
            seen.valid_points
        );
        if mode.features().labels {
            let name = mode.name();
            assert!(
                seen.overall_acc >= 0.9,
                "{what} {name}: acc {}",
                seen.overall_acc
            );
            assert!(miou_present >= 0.85, "{what} {name}: mIoU {miou_present}");
        }
    }
}

/// Every mode on procedural room 1.
#[test]
fn every_mode_keeps_clean_labels_accurate_on_a_procedural_room() {
    let tmp = tempfile::tempdir().unwrap();
    let stream = crate::room_stream(tmp.path(), 1, 40);
    every_mode_keeps_clean_labels_accurate(&stream, 40, "room 1");
}

/// Every mode on a stream rendered from the ScanNet scan scene0000_00 (ScanNet's train split).
#[test]
fn every_mode_keeps_clean_labels_accurate_on_a_rendered_scannet_scene() {
    let Some(data) = svseg::runtime::shared_data_dir() else {
        eprintln!("skipped: ../shared/data not found");
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let stream = tmp.path().join("scene0000_00");
    svseg::runtime::cli::render::run(&svseg::runtime::cli::render::Args {
        scan: data.join("scannet-scene0000/scene0000_00_vert_all.npy"),
        out: stream.clone(),
        frames: Some(60),
        profile: Profile::Typical,
        seed: 0,
        poses: None,
    })
    .unwrap();
    every_mode_keeps_clean_labels_accurate(&stream, 60, "scene0000_00");
}
