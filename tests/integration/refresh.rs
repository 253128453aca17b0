//! The refresh gate (`svseg_core::segment::refresh`) end to end: on a procedural room with the
//! `typical` simulated 2D labels, svconv with the default thresholds predicts far fewer
//! supervoxels than with every dirty one predicted, at no cost in mIoU (re-predicting a
//! supervoxel whose inputs barely moved can flip it as easily as fix it, so the gate may gain).

use svseg::core::segment::Mode;
use svseg::runtime::cli::run::run_stream;
use svseg::runtime::online::{shipped_weights, RunSpec};

#[test]
fn the_refresh_gate_predicts_less_at_no_cost_in_miou() {
    let tmp = tempfile::tempdir().unwrap();
    let stream = crate::room_stream(tmp.path(), 1, 40);
    let run = |every_dirty: bool| {
        let mut spec = RunSpec::new(stream.clone(), Mode::SvConv);
        spec.voxel_size_m = 0.02;
        spec.threads = Some(2);
        spec.weights = shipped_weights(Mode::SvConv);
        spec.predict_every_dirty = every_dirty;
        let out = tmp.path().join(format!("every-dirty-{every_dirty}"));
        let outcome = run_stream(&spec, &out).unwrap();
        let predicted: u32 = outcome
            .run
            .reports
            .iter()
            .map(|r| r.selection.selected)
            .sum();
        let unchanged: u32 = outcome
            .run
            .reports
            .iter()
            .map(|r| r.selection.unchanged)
            .sum();
        let miou = outcome.confusion_observed.unwrap().metrics().miou;
        (predicted, unchanged, miou)
    };
    let (gated, skipped, gated_miou) = run(false);
    let (all, none_skipped, all_miou) = run(true);
    eprintln!(
        "refresh gate: {gated} predictions ({skipped} dirty skipped), mIoU {gated_miou:.4}; \
         every dirty: {all} predictions, mIoU {all_miou:.4}"
    );
    assert!(skipped > 0 && none_skipped < skipped / 10);
    assert!(
        (gated as f64) < 0.7 * all as f64,
        "{gated} vs {all} predictions"
    );
    assert!(
        gated_miou > all_miou - 0.01,
        "mIoU {gated_miou} gated vs {all_miou} every dirty"
    );
}
