//! Training samples from a procedural room: `svseg collect` writes a readable, deterministic
//! file whose records follow the inference input layout, and refuses a non-SVConv mode.

use svseg::core::model::samples::SampleReader;
use svseg::core::segment::Mode;
use svseg::runtime::collect::collect_samples;
use svseg::runtime::online::{LabelSource, RunSpec};

#[test]
fn collect_writes_deterministic_samples_in_the_inference_layout() {
    let tmp = tempfile::tempdir().unwrap();
    let stream = crate::room_stream(tmp.path(), 3, 30);
    let mut spec = RunSpec::new(stream.clone(), Mode::SvConv);
    spec.voxel_size_m = 0.02;
    spec.threads = Some(2);
    let (a, b) = (tmp.path().join("a.smp"), tmp.path().join("b.smp"));
    let report = collect_samples(&spec, 10, &a).unwrap();
    spec.threads = Some(1);
    assert_eq!(collect_samples(&spec, 10, &b).unwrap(), report);
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert!(report.samples > 300, "{report:?}");
    assert!(!tmp.path().join("a.smp.partial").exists());

    let mut reader = SampleReader::new(std::fs::File::open(&a).unwrap()).unwrap();
    let (k, f) = (reader.header().k as usize, reader.header().features());
    assert_eq!((k, f), (10, 29));
    let (mut d, mut x) = (vec![0.0; k * 3], vec![0.0; k * f]);
    let (mut n, mut classes) = (0u64, std::collections::BTreeSet::new());
    while let Some((label, weight)) = reader.read(&mut d, &mut x).unwrap() {
        n += 1;
        classes.insert(label);
        assert!((0.0..=1.0).contains(&weight) && weight > 0.0);
        // Row 0 is the supervoxel itself: zero displacement, and its position feature is the
        // centroid the other rows' displacements are measured from.
        assert_eq!(&d[..3], &[0.0, 0.0, 0.0]);
        for j in 1..k {
            for a in 0..3 {
                let expected = x[a] - x[j * f + a];
                assert!((d[j * 3 + a] - expected).abs() < 1e-5);
            }
        }
        let labels: f32 = x[9..f].iter().sum();
        assert!(labels == 0.0 || (labels - 1.0).abs() < 1e-4, "{labels}");
    }
    assert_eq!(n, report.samples);
    assert!(classes.len() >= 4, "{classes:?}");

    let mut wrong = RunSpec::new(stream, Mode::MaxPool);
    wrong.labels = LabelSource::GroundTruth;
    assert!(collect_samples(&wrong, 10, &tmp.path().join("c.smp")).is_err());
}
