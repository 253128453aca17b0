//! Label fusion end to end on a procedural room: render a stream whose 2D labels come from the
//! `typical` simulated segmenter, run the engine in both label-fusion modes with the per-pixel
//! ground truth as 2D input (the clean case) and with the simulated labels, and score the maps
//! against the room's GT points.

use svseg::runtime::cli::run::{run_stream, Args as RunArgs, Mode, RunOutcome};
use svseg::runtime::cli::synth::{run as synth, Args as SynthArgs};
use svseg::runtime::synth::segmenter::Profile;

fn run(
    stream: &std::path::Path,
    out: std::path::PathBuf,
    mode: Mode,
    labels_gt: bool,
    simulate: Option<Profile>,
) -> RunOutcome {
    run_stream(&RunArgs {
        dataset: stream.to_path_buf(),
        out,
        mode,
        labels: None,
        labels_gt,
        simulate,
        seed: 7,
        label_map: None,
        gt: None,
        format: None,
        voxel_size_m: 0.02,
        keyframe_every: 1,
        frames: None,
        threads: Some(2),
    })
    .unwrap()
}

#[test]
fn clean_labels_reach_the_fusion_ceiling_and_simulated_errors_cost_accuracy() {
    let tmp = tempfile::tempdir().unwrap();
    let stream = tmp.path().join("room");
    synth(&SynthArgs {
        seed: 1,
        out: stream.clone(),
        frames: 45,
        profile: Profile::Typical,
        gt_spacing_m: 0.02,
    })
    .unwrap();
    for mode in [Mode::Maxpool, Mode::Sf] {
        let out = tmp.path().join(format!("{mode:?}-clean"));
        let clean = run(&stream, out.clone(), mode, true, None);
        assert_eq!(clean.reports.len(), 45);
        let seen = clean.confusion_observed.unwrap().metrics();
        let all = clean.confusion.unwrap().metrics();
        assert!(
            seen.valid_points > 10_000,
            "{mode:?}: {} points seen",
            seen.valid_points
        );
        assert!(seen.miou >= 0.90, "{mode:?}: clean mIoU {}", seen.miou);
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
            false,
            None,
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
        let resim = run(&stream, sim_dir, mode, false, Some(Profile::Typical));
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
