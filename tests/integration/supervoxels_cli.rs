//! `svseg supervoxels`: the PLY and the metrics JSON, the supervoxel overrides recorded as
//! used, and bad overrides refused with the config's typed errors.

use super::room_stream;
use svseg::runtime::cli::supervoxels::{run, Args, Method};
use svseg::runtime::online::SupervoxelOverrides;

#[test]
fn supervoxels_command_writes_ply_and_metrics() {
    let tmp = tempfile::tempdir().unwrap();
    let stream = room_stream(tmp.path(), 1, 3);
    let args = |out: &str, overrides| Args {
        dataset: stream.clone(),
        out: tmp.path().join(out),
        method: Method::Bp,
        supervoxel_size_m: 0.25,
        voxel_size_m: 0.02,
        max_blocks: None,
        overrides,
        format: None,
        frames: None,
        track: false,
    };
    let thick = SupervoxelOverrides {
        recluster_changes: None,
        recluster_thickness_m: Some(0.03),
        drift_test_period_scans: Some(2),
    };
    run(&args("bp", thick)).unwrap();
    let out = tmp.path().join("bp");
    assert!(out.join("supervoxels.ply").is_file());
    let text = std::fs::read_to_string(out.join("metrics.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    // The unset override keeps the default; the set one is written as given.
    assert_eq!(json["recluster_changes"], 0.25);
    assert_eq!(json["recluster_thickness_m"], 0.03);
    assert_eq!(json["drift_test_period_scans"], 2);
    assert_eq!(json["voxel_size_m"], 0.02);
    assert_eq!(json["frames"], 3);
    let m = &json["metrics"];
    assert!(m["count"].as_u64().unwrap() > 50, "{m}");
    let purity = m["label_purity"].as_f64().unwrap();
    assert!((0.95..=1.0).contains(&purity), "{m}");
    let bad = SupervoxelOverrides {
        recluster_changes: Some(-1.0),
        ..SupervoxelOverrides::default()
    };
    let err = run(&args("bad", bad)).unwrap_err().to_string();
    assert!(err.contains("supervoxel.recluster_changes"), "{err}");
    let never = SupervoxelOverrides {
        drift_test_period_scans: Some(0),
        ..SupervoxelOverrides::default()
    };
    let err = run(&args("never", never)).unwrap_err().to_string();
    assert!(err.contains("supervoxel.drift_test_period_scans"), "{err}");
}

/// Without ground-truth labels the metrics are `null` and the sizes still count every assigned
/// voxel; a frame the reader rejects is skipped and counted, and the others are clustered.
#[test]
fn supervoxels_command_without_labels_gives_sizes_and_counts_skipped_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let stream = room_stream(tmp.path(), 1, 3);
    std::fs::remove_dir_all(stream.join("label-nyu40")).unwrap();
    std::fs::write(stream.join("depth/1.png"), b"not a png").unwrap();
    let out = tmp.path().join("out");
    run(&Args {
        dataset: stream,
        out: out.clone(),
        method: Method::Vccs,
        supervoxel_size_m: 0.25,
        voxel_size_m: 0.02,
        max_blocks: None,
        overrides: SupervoxelOverrides::default(),
        format: None,
        frames: None,
        track: false,
    })
    .unwrap();
    let text = std::fs::read_to_string(out.join("metrics.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(
        (json["frames"].as_u64(), json["frames_skipped"].as_u64()),
        (Some(3), Some(1))
    );
    assert!(json["metrics"].is_null(), "{json}");
    let sizes = &json["sizes"];
    let (count, voxels) = (
        sizes["count"].as_u64().unwrap(),
        sizes["voxels"].as_u64().unwrap(),
    );
    assert!(count > 20 && voxels > 50 * count / 2, "{sizes}");
    // The PLY holds the assigned voxels, one vertex each.
    let ply = std::fs::read(out.join("supervoxels.ply")).unwrap();
    let header = String::from_utf8_lossy(&ply[..ply.len().min(1024)]).into_owned();
    let vertices = format!("element vertex {voxels}\n");
    assert!(header.contains(&vertices), "{header}");
}

/// A stream most of whose depth frames are garbage (frame 0 gives the export's size, so it
/// stays) is an error quoting the first reasons, and no metrics are written as a result.
#[test]
fn supervoxels_command_on_garbage_frames_fails_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let stream = room_stream(tmp.path(), 1, 3);
    for i in 1..3 {
        std::fs::write(stream.join(format!("depth/{i}.png")), b"not a png").unwrap();
    }
    let out = tmp.path().join("out");
    let err = run(&Args {
        dataset: stream,
        out: out.clone(),
        method: Method::Bp,
        supervoxel_size_m: 0.25,
        voxel_size_m: 0.02,
        max_blocks: None,
        overrides: SupervoxelOverrides::default(),
        format: None,
        frames: None,
        track: false,
    })
    .unwrap_err();
    assert!(
        err.downcast_ref::<svseg::runtime::online::StreamError>()
            .is_some(),
        "{err}"
    );
    let text = err.to_string();
    assert!(text.contains("2 of 3 frames skipped"), "{text}");
    assert!(text.contains("first reasons: frame 1: "), "{text}");
    assert!(!out.join("metrics.json").exists());
}

/// `--max-blocks` as `fuse` takes it: a small arena fills and refuses blocks, the run goes on;
/// a capacity outside 1..=2^28 is the config's typed error.
#[test]
fn supervoxels_command_takes_the_block_capacity() {
    let tmp = tempfile::tempdir().unwrap();
    let stream = room_stream(tmp.path(), 1, 2);
    let args = |out: &str, max_blocks| Args {
        dataset: stream.clone(),
        out: tmp.path().join(out),
        method: Method::Bp,
        supervoxel_size_m: 0.25,
        voxel_size_m: 0.02,
        max_blocks,
        overrides: SupervoxelOverrides::default(),
        format: None,
        frames: None,
        track: false,
    };
    let voxels = |out: &str| {
        let text = std::fs::read_to_string(tmp.path().join(out).join("metrics.json")).unwrap();
        let json: serde_json::Value = serde_json::from_str(&text).unwrap();
        json["sizes"]["voxels"].as_u64().unwrap()
    };
    run(&args("full", None)).unwrap();
    run(&args("small", Some(8))).unwrap();
    assert!(
        voxels("small") < voxels("full") / 4,
        "{} vs {}",
        voxels("small"),
        voxels("full")
    );
    let err = run(&args("huge", Some((1 << 28) + 1)))
        .unwrap_err()
        .to_string();
    assert!(err.contains("map.max_blocks"), "{err}");
}
