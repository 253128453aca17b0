//! Label fusion end to end on a procedural room: render a stream whose 2D labels come from the
//! `typical` simulated segmenter, run the engine in both label-fusion modes with the per-pixel
//! ground truth as 2D input (the clean case) and with the simulated labels, and score the maps
//! against the room's GT points.

use svseg::core::segment::Mode;
use svseg::runtime::cli::run::{run_stream, RunOutcome};
use svseg::runtime::cli::synth::{run as synth, Args as SynthArgs};
use svseg::runtime::online::{LabelSource, RunSpec};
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
    let stream = tmp.path().join("room");
    synth(&SynthArgs {
        seed: 1,
        out: stream.clone(),
        frames: 45,
        profile: Profile::Typical,
        gt_spacing_m: 0.02,
    })
    .unwrap();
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
