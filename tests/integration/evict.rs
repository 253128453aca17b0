//! `svseg run --evict` end to end on a walk larger than the map: the corridor of
//! `svseg-test-support` (three rooms joined by doors, walked to the far end and back) written
//! as a ScanNet-layout stream with sensor noise and simulated 2D labels, run at 4 cm with a
//! map of a third of the blocks the walk visits, evicting to memory and to a file: the labelled
//! mesh and the benchmark labels equal the unbounded run's, and `frames.jsonl` counts the
//! blocks that went and came back.

use std::path::{Path, PathBuf};
use svseg::runtime::cli::run::run_stream;
use svseg::runtime::online::{EvictTo, RunSpec};
use svseg::runtime::points::LabelledPoints;
use svseg::runtime::synth::segmenter::Profile;
use svseg::runtime::synth::stream::{write_stream, StreamOptions};
use svseg::runtime::synth::RenderedFrame;
use svseg_core::segment::Mode;
use svseg_test_support::corridor;
use svseg_test_support::room::K;

/// The corridor walk of `frames` frames as a stream under `dir`, with GT points every 4 cm on
/// the surfaces the walk sees.
fn corridor_stream(dir: &Path, frames: usize) -> PathBuf {
    let stream = dir.join("corridor");
    let poses = corridor::walk(frames);
    let render = |T_W_C: &svseg_core::Pose, out: &mut RenderedFrame| {
        let (depth, colour, labels) = corridor::render(T_W_C);
        out.width = K.width;
        out.height = K.height;
        out.range_m = depth.iter().map(|&d| d as f32 / 1000.0).collect();
        out.cos_incidence = vec![1.0; depth.len()];
        out.instance = labels.iter().map(|&l| u16::from(l)).collect();
        out.depth_mm = depth;
        out.colour = colour;
        out.label = labels;
    };
    let mut gt = LabelledPoints::default();
    for x in (0..450).map(|i| i as f32 * 0.04) {
        for y in (0..60).map(|i| i as f32 * 0.04) {
            gt.positions_m.push([x, y, 0.0]);
            gt.colours.push([120, 100, 80]);
            gt.labels.push(u32::from(corridor::gt_label([x, y, 0.0])));
        }
    }
    let options = StreamOptions {
        seed: 3,
        profile: Profile::Typical,
        intrinsics: K,
    };
    write_stream(
        &stream,
        "corridor",
        &render,
        &poses,
        &gt,
        &options,
        &mut |_| {},
    )
    .unwrap();
    stream
}

#[test]
fn a_bounded_run_evicts_reloads_and_writes_the_unbounded_outputs() {
    let tmp = tempfile::tempdir().unwrap();
    let stream = corridor_stream(tmp.path(), 60);
    let spec = |max_blocks: u32, evict: Option<EvictTo>| {
        let mut s = RunSpec::new(stream.clone(), Mode::MaxPool);
        s.voxel_size_m = 0.04;
        s.keyframe_every = 1;
        s.threads = Some(2);
        s.eval_every = 0;
        s.max_blocks = Some(max_blocks);
        s.keep_radius_m = Some(3.75);
        s.evict = evict;
        s
    };
    let out = |name: &str| tmp.path().join(name);
    let unbounded = run_stream(&spec(1 << 14, None), &out("unbounded")).unwrap();
    let visited = unbounded.run.engine.map().live_block_count() as u32;
    let file = tmp.path().join("blocks.bin");
    for (name, evict) in [
        ("memory", EvictTo::Memory),
        ("file", EvictTo::File(file.clone())),
    ] {
        let bounded = run_stream(&spec(800, Some(evict)), &out(name)).unwrap();
        assert!(3 * 800 / 2 < visited, "{visited}");
        let reports = &bounded.run.reports;
        let evicted: u32 = reports.iter().map(|r| r.eviction.evicted_blocks).sum();
        let reloaded: u32 = reports.iter().map(|r| r.eviction.reloaded_blocks).sum();
        assert!(
            evicted > visited - 800 && reloaded > 100,
            "{evicted} {reloaded}"
        );
        assert!(reports.iter().all(|r| r.map_blocks <= 800));
        assert!(reports.iter().all(|r| r.integration.refused_blocks == 0));
        for output in ["mesh.ply", "prediction.txt"] {
            let (a, b) = (out(name).join(output), out("unbounded").join(output));
            assert!(
                std::fs::read(a).unwrap() == std::fs::read(b).unwrap(),
                "{name}: {output}"
            );
        }
        let lines = std::fs::read_to_string(out(name).join("frames.jsonl")).unwrap();
        let counted: u64 = lines
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
            .map(|v| v["evicted_blocks"].as_u64().unwrap())
            .sum();
        assert_eq!(counted, u64::from(evicted));
    }
    assert!(std::fs::metadata(&file).unwrap().len() > 100_000);
}

/// Writes a 300-frame corridor stream to `target/corridor` for the eviction memory figures of
/// BENCHMARKS.md (`svseg run target/corridor --evict ...`).
#[test]
#[ignore]
fn write_the_corridor_stream_for_the_memory_figures() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target");
    let stream = corridor_stream(&dir, 300);
    assert!(stream.join("gt_points.ply").is_file());
}
