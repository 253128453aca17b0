//! Label fusion end to end on a procedural room: render a stream with clean 2D labels, run the
//! engine in both label-fusion modes, and score the map against the room's GT points.

use svseg::runtime::cli::run::{run_stream, Args as RunArgs, Mode};
use svseg::runtime::cli::synth::{run as synth, Args as SynthArgs};
use svseg::runtime::synth::segmenter::Profile;

#[test]
fn clean_labels_reach_the_fusion_ceiling_in_both_modes() {
    let tmp = tempfile::tempdir().unwrap();
    let stream = tmp.path().join("room");
    synth(&SynthArgs {
        seed: 1,
        out: stream.clone(),
        frames: 45,
        profile: Profile::Clean,
        gt_spacing_m: 0.02,
    })
    .unwrap();
    for mode in [Mode::Maxpool, Mode::Sf] {
        let out = tmp.path().join(format!("{mode:?}"));
        let outcome = run_stream(&RunArgs {
            dataset: stream.clone(),
            out: out.clone(),
            mode,
            labels: None,
            gt: None,
            format: None,
            voxel_size_m: 0.02,
            keyframe_every: 1,
            frames: None,
            threads: Some(2),
        })
        .unwrap();
        assert_eq!(outcome.reports.len(), 45);
        let seen = outcome.confusion_observed.unwrap().metrics();
        let all = outcome.confusion.unwrap().metrics();
        eprintln!(
            "{mode:?}: reconstructed-part mIoU {:.4} over {} points; whole-room mIoU {:.4}",
            seen.miou, seen.valid_points, all.miou
        );
        assert!(
            seen.valid_points > 10_000,
            "{mode:?}: {} points seen",
            seen.valid_points
        );
        assert!(seen.miou >= 0.90, "{mode:?}: mIoU {}", seen.miou);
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
    }
}
