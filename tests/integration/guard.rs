//! The guard against shipping a model that makes labels worse: on the ScanNet validation scan
//! (never trained on), the shipped `svconv` weights must score at least the mIoU of `maxpool`,
//! the mode whose fused labels the network reads.

use svseg::core::segment::Mode;
use svseg::runtime::cli::run::run_stream;
use svseg::runtime::online::{shipped_weights, LabelSource, RunSpec};
use svseg::runtime::synth::segmenter::Profile;

/// 60 frames of scene0451_01 with `typical` simulated 2D labels, 2 cm voxels, both modes at
/// their defaults; scored on the reconstructed part.
#[test]
fn shipped_svconv_is_not_worse_than_its_label_input_on_the_validation_scan() {
    let Some(data) = svseg::runtime::shared_data_dir() else {
        eprintln!("skipped: ../shared/data not found");
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let stream = tmp.path().join("scene0451_01");
    svseg::runtime::cli::render::run(&svseg::runtime::cli::render::Args {
        scan: data.join("scannet-val/scene0451_01_vert_all.npy"),
        out: stream.clone(),
        frames: Some(60),
        profile: Profile::Typical,
        seed: 5,
        poses: None,
    })
    .unwrap();
    let miou = |mode: Mode| {
        let mut spec = RunSpec::new(stream.clone(), mode);
        spec.labels = LabelSource::Dataset;
        spec.voxel_size_m = 0.02;
        spec.threads = Some(2);
        spec.weights = shipped_weights(mode);
        let outcome = run_stream(&spec, &tmp.path().join(mode.name())).unwrap();
        outcome.confusion_observed.unwrap().metrics().miou
    };
    let (maxpool, svconv) = (miou(Mode::MaxPool), miou(Mode::SvConv));
    eprintln!("scene0451_01, 60 frames, 2 cm: maxpool mIoU {maxpool:.4}, svconv {svconv:.4}");
    assert!(svconv >= maxpool, "svconv {svconv} < maxpool {maxpool}");
}
