//! `svseg supervoxels`: the PLY and the metrics JSON, the re-clustering overrides recorded as
//! used, and a bad override refused with the config's typed error.

use super::room_stream;
use svseg::runtime::cli::supervoxels::{run, Args, Method};
use svseg::runtime::online::Recluster;

#[test]
fn supervoxels_command_writes_ply_and_metrics() {
    let tmp = tempfile::tempdir().unwrap();
    let stream = room_stream(tmp.path(), 1, 3);
    let args = |out: &str, recluster| Args {
        dataset: stream.clone(),
        out: tmp.path().join(out),
        method: Method::Bp,
        supervoxel_size_m: 0.25,
        voxel_size_m: 0.02,
        recluster,
        format: None,
        frames: None,
    };
    let thick = Recluster {
        recluster_changes: None,
        recluster_thickness_m: Some(0.03),
    };
    run(&args("bp", thick)).unwrap();
    let out = tmp.path().join("bp");
    assert!(out.join("supervoxels.ply").is_file());
    let text = std::fs::read_to_string(out.join("metrics.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    // The unset override keeps the default; the set one is written as given.
    assert_eq!(json["recluster_changes"], 0.25);
    assert_eq!(json["recluster_thickness_m"], 0.03);
    assert_eq!(json["voxel_size_m"], 0.02);
    assert_eq!(json["frames"], 3);
    let m = &json["metrics"];
    assert!(m["count"].as_u64().unwrap() > 50, "{m}");
    let purity = m["label_purity"].as_f64().unwrap();
    assert!((0.95..=1.0).contains(&purity), "{m}");
    let bad = Recluster {
        recluster_changes: Some(-1.0),
        recluster_thickness_m: None,
    };
    let err = run(&args("bad", bad)).unwrap_err().to_string();
    assert!(err.contains("supervoxel.recluster_changes"), "{err}");
}
