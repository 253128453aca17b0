//! `svseg run --rerun FILE.rrd` on a tiny synthetic stream writes a Rerun recording holding
//! every entity the logger documents (feature `rerun`).
#![cfg(feature = "rerun")]

use clap::Parser;
use std::collections::BTreeSet;
use std::path::Path;
use svseg_runtime::cli::run;

#[derive(Parser)]
struct Line {
    #[command(flatten)]
    args: run::Args,
}

/// Four 64×48 frames of room 1, as `svseg synth` writes them.
fn write_stream(out: &Path) {
    let args = svseg_runtime::cli::synth::Args {
        seed: 1,
        out: out.to_path_buf(),
        frames: 4,
        profile: svseg_runtime::synth::segmenter::Profile::Typical,
        gt_spacing_m: 0.5,
        path: None,
        fps: 30,
        width: 64,
        height: 48,
    };
    svseg_runtime::cli::synth::run(&args).unwrap();
}

/// The entity paths of the recording's data chunks, without the leading `/`.
fn entity_paths(rrd: &Path) -> BTreeSet<String> {
    use rerun::external::re_log_encoding::DecoderApp;
    use rerun::external::re_log_types::LogMsg;
    let file = std::io::BufReader::new(std::fs::File::open(rrd).unwrap());
    let mut paths = BTreeSet::new();
    for msg in DecoderApp::decode_lazy(file) {
        if let LogMsg::ArrowMsg(_, arrow) = msg.unwrap() {
            let chunk = rerun::log::Chunk::from_arrow_msg(&arrow).unwrap();
            paths.insert(
                chunk
                    .entity_path()
                    .to_string()
                    .trim_start_matches('/')
                    .into(),
            );
        }
    }
    paths
}

#[test]
fn run_with_rerun_writes_a_recording_of_every_entity() {
    let tmp = tempfile::tempdir().unwrap();
    let stream = tmp.path().join("stream");
    write_stream(&stream);
    let rrd = tmp.path().join("run.rrd");
    let line = Line::try_parse_from([
        "run".as_ref(),
        stream.as_os_str(),
        "--out".as_ref(),
        tmp.path().join("out").as_os_str(),
        "--mode".as_ref(),
        "psf".as_ref(),
        "--voxel-size-m".as_ref(),
        "0.05".as_ref(),
        "--rerun".as_ref(),
        rrd.as_os_str(),
        "--rerun-map-every".as_ref(),
        "2".as_ref(),
    ])
    .unwrap();
    run::run(&line.args).unwrap();

    let bytes = std::fs::read(&rrd).unwrap();
    assert!(bytes.len() > 1000, "{} bytes", bytes.len());
    assert_eq!(&bytes[..4], b"RRF2", "Rerun's file magic");
    let paths = entity_paths(&rrd);
    let mut expected: Vec<String> = [
        "world",
        "world/camera",
        "world/camera/image",
        "world/camera/image/colour",
        "world/camera/image/depth",
        "world/camera/image/labels",
        "world/map",
        "world/supervoxels/centroids",
        "world/supervoxels/graph",
        "stages/total_ms",
    ]
    .map(String::from)
    .into();
    expected.extend(
        run::STAGES
            .iter()
            .map(|(name, _)| format!("stages/{name}_ms")),
    );
    for path in &expected {
        assert!(paths.contains(path), "{path} missing from {paths:?}");
    }
}

#[test]
fn a_recording_that_cannot_be_created_is_a_typed_error_before_the_run() {
    let tmp = tempfile::tempdir().unwrap();
    let rrd = tmp.path().join("no such folder").join("run.rrd");
    let err = svseg_runtime::rerun_log::RerunLog::create(&rrd, 1)
        .err()
        .unwrap();
    assert!(
        matches!(err, svseg_runtime::rerun_log::RerunLogError::Open { .. }),
        "{err}"
    );
    assert!(err.to_string().contains("no such folder"), "{err}");
}
