//! A small training run on a real stream: render a procedural room, collect its samples with
//! `svseg collect`'s library path, train one epoch on them (a few hundred samples), and run the
//! engine with the trained model on the same stream: it must beat `maxpool`, the mode whose
//! labels it reads.

use svseg_core::model::LabelWeighting;
use svseg_core::segment::Mode;
use svseg_runtime::cli::run::run_stream;
use svseg_runtime::cli::synth::{run as synth, Args as SynthArgs};
use svseg_runtime::collect::collect_samples;
use svseg_runtime::online::RunSpec;
use svseg_runtime::synth::segmenter::Profile;
use svseg_weights::train::{train, Dataset, Loss, Quiet, TrainOptions};

#[test]
fn one_epoch_on_a_room_lowers_the_loss_and_beats_maxpool_there() {
    let tmp = tempfile::tempdir().unwrap();
    let stream = tmp.path().join("room5");
    synth(&SynthArgs {
        seed: 5,
        out: stream.clone(),
        frames: 40,
        profile: Profile::Typical,
        gt_spacing_m: 0.02,
        path: None,
        fps: 30,
        width: 640,
        height: 480,
    })
    .unwrap();
    let spec = |mode| {
        let mut s = RunSpec::new(stream.clone(), mode);
        s.voxel_size_m = 0.02;
        s.threads = Some(2);
        s
    };
    let samples = tmp.path().join("room5.smp");
    let collected = collect_samples(
        &spec(Mode::SvConv),
        5,
        LabelWeighting::Posterior,
        &samples,
        &mut || {},
    )
    .unwrap();
    assert!((300..2000).contains(&collected.samples), "{collected:?}");

    let mut dataset = Dataset::load(&[samples]).unwrap();
    dataset.balance_classes();
    let options = TrainOptions {
        epochs: 1,
        loss: Loss::SoftCe,
        seed: 1,
        ..TrainOptions::default()
    };
    let arch = svseg_core::model::Architecture::paper(10, 20);
    let trained = train(&dataset, &arch, &options, &mut Quiet).unwrap();
    // The classifier starts at zero: the first loss is ln 20 ≈ 3.0 per sample.
    let loss = trained.epochs[0].train_loss;
    assert!(loss < 0.5 * 20f32.ln(), "mean loss of the epoch {loss}");

    let weights = tmp.path().join("room5.svw");
    std::fs::write(&weights, trained.weights.to_bytes().unwrap()).unwrap();
    let mut with_model = spec(Mode::SvConv);
    with_model.weights = Some(weights);
    let score = |s: &RunSpec, dir: &str| {
        let outcome = run_stream(s, &tmp.path().join(dir)).unwrap();
        outcome.confusion_observed.unwrap().metrics()
    };
    let svconv = score(&with_model, "svconv");
    let maxpool = score(&spec(Mode::MaxPool), "maxpool");
    eprintln!(
        "{} samples, loss {loss:.3}; reconstructed part: svconv mIoU {:.4} mAcc {:.4}, maxpool mIoU {:.4} mAcc {:.4}",
        collected.samples, svconv.miou, svconv.macc, maxpool.miou, maxpool.macc
    );
    assert!(
        svconv.miou > maxpool.miou,
        "{} vs {}",
        svconv.miou,
        maxpool.miou
    );
    assert!(
        svconv.macc > maxpool.macc,
        "{} vs {}",
        svconv.macc,
        maxpool.macc
    );
}
