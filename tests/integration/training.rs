//! Training samples from a procedural room: `svseg collect` writes a readable, deterministic
//! file whose records follow the inference input layout, and refuses a non-SVConv mode.

use svseg::core::model::samples::SampleReader;
use svseg::core::model::LabelWeighting;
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
    let fusion = LabelWeighting::FusionWeight;
    let report = collect_samples(&spec, 10, fusion, &a, &mut || {}).unwrap();
    spec.threads = Some(1);
    assert_eq!(
        collect_samples(&spec, 10, fusion, &b, &mut || {}).unwrap(),
        report
    );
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
    assert!(collect_samples(&wrong, 10, fusion, &tmp.path().join("c.smp"), &mut || {}).is_err());

    // The voxel-count ablation: the same supervoxels and geometry, label distributions that
    // differ wherever members' fusion weights W differ.
    let counts = tmp.path().join("counts.smp");
    let counted =
        collect_samples(&spec, 10, LabelWeighting::VoxelCount, &counts, &mut || {}).unwrap();
    assert_eq!(counted.samples, report.samples);
    let mut by_weight = SampleReader::new(std::fs::File::open(&a).unwrap()).unwrap();
    let mut by_count = SampleReader::new(std::fs::File::open(&counts).unwrap()).unwrap();
    assert_eq!(
        by_count.header().label_weighting,
        LabelWeighting::VoxelCount
    );
    assert_eq!(by_weight.header().label_weighting, fusion);
    let (mut xw, mut xc) = (vec![0.0; k * f], vec![0.0; k * f]);
    let (mut differ, mut mixed) = (0, 0);
    while by_weight.read(&mut d, &mut xw).unwrap().is_some() {
        by_count.read(&mut d, &mut xc).unwrap().unwrap();
        for j in 0..k {
            let (gw, gc) = (&xw[j * f..j * f + 9], &xc[j * f..j * f + 9]);
            assert_eq!(gw, gc, "geometry does not depend on the weighting");
        }
        let (pw, pc) = (&xw[9..f], &xc[9..f]);
        // Either weighting gives a class a share only where members carry it.
        for (w, c) in pw.iter().zip(pc) {
            assert_eq!(*w > 0.0, *c > 0.0);
        }
        mixed += usize::from(pc.iter().filter(|&&c| c > 0.0).count() > 1);
        differ += usize::from(pw.iter().zip(pc).any(|(w, c)| (w - c).abs() > 1e-3));
    }
    assert!(
        differ > 0 && differ <= mixed,
        "{differ} differ, {mixed} mixed"
    );
}
