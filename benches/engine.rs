//! The whole online loop (`Engine::process`) on a 640×480 procedural-room stream with the
//! `typical` simulated 2D labels: ms per frame for maxpool, psf and svconv at 1 cm and 2 cm,
//! 1 and 2 threads, keyframe every 10 frames (the paper's settings). SVConv runs the shipped
//! default weights when present, else seeded weights of the same size (same cost).
//!
//! Criterion times frames in stream order (the engine keeps its map across iterations and is
//! rebuilt, untimed, when the stream wraps). Before each benchmark one untimed pass over the
//! stream prints the per-frame median, p99 and the per-stage shares of the median frame.
//! Run: `cargo bench --bench engine` (add `-- --quick` for a short run, or a filter such as
//! `engine/2cm`).
#![allow(non_snake_case)]

use criterion::{criterion_group, criterion_main, Criterion};
use std::time::{Duration, Instant};
use svseg_core::engine::{Engine, FrameReport, StdClock};
use svseg_core::labels::{LabelImage, SCANNET20_NYU40};
use svseg_core::model::{Architecture, Model, ModelWeights};
use svseg_core::segment::Mode;
use svseg_core::{Config, Frame, Intrinsics, Pose};
use svseg_runtime::cli::run::{stage_ms, STAGES};
use svseg_runtime::synth::raycast::raycast_frame;
use svseg_runtime::synth::room::generate_room;
use svseg_runtime::synth::segmenter::{Prediction, Profile};
use svseg_runtime::synth::stream::{render_labelled, room_walk, StreamOptions};
use svseg_runtime::synth::{scannet_depth_intrinsics, RenderedFrame};

const FRAMES: usize = 90;

struct Shot {
    pose: Pose,
    depth_mm: Vec<u16>,
    colour: Vec<[u8; 3]>,
    labels: Vec<u8>,
    confidence: Vec<u8>,
}

fn stream(k: &Intrinsics) -> Vec<Shot> {
    let room = generate_room(1);
    let poses = room_walk(&room, FRAMES).expect("room 1 has free space");
    let options = StreamOptions {
        seed: 1,
        profile: Profile::Typical,
        intrinsics: *k,
    };
    let render = |T_W_C: &Pose, f: &mut RenderedFrame| raycast_frame(&room, k, T_W_C, f);
    let (mut frame, mut prediction) = (RenderedFrame::default(), Prediction::default());
    poses
        .iter()
        .enumerate()
        .map(|(i, pose)| {
            render_labelled(
                &render,
                pose,
                &options,
                i as u64,
                &mut frame,
                &mut prediction,
            );
            Shot {
                pose: *pose,
                depth_mm: frame.depth_mm.clone(),
                colour: frame.colour.clone(),
                labels: prediction.label.clone(),
                confidence: prediction.confidence.clone(),
            }
        })
        .collect()
}

fn model() -> Model {
    if let Some(path) = svseg_runtime::online::default_weights() {
        return svseg_runtime::online::read_model(&path).expect("default weights load");
    }
    let mut w = ModelWeights::seeded(Architecture::paper(10, 20), 1);
    w.class_map_nyu40 = SCANNET20_NYU40.to_vec();
    Model::new(&w).expect("seeded weights")
}

fn engine(mode: Mode, voxel_m: f32) -> Engine<StdClock> {
    let mut config = Config::with_voxel_size(voxel_m);
    config.segment.mode = mode;
    Engine::new(config, mode.needs_model().then(model), StdClock::default()).expect("engine")
}

fn step(e: &mut Engine<StdClock>, s: &Shot, k: &Intrinsics) -> FrameReport {
    let frame = Frame {
        depth: &s.depth_mm,
        depth_unit_m: 0.001,
        colour: Some(&s.colour),
        T_W_C: s.pose,
        intrinsics: *k,
    };
    let labels = LabelImage {
        ids: &s.labels,
        confidence: Some(&s.confidence),
    };
    e.process(&frame, Some(&labels)).expect("frame")
}

/// Median, p99 and per-stage shares of one pass, printed.
fn profile(name: &str, reports: &[FrameReport]) {
    let (total, p99) = stage_ms(reports, |r| r.total_us);
    let shares: Vec<String> = STAGES
        .iter()
        .map(|(s, f)| format!("{s} {:.2}", stage_ms(reports, *f).0))
        .collect();
    let (predicted, _) = stage_ms(reports, |r| 1000 * r.selection.selected as u64);
    eprintln!(
        "{name}: median {total:.2} ms ({:.1} fps), p99 {p99:.2} ms; stage medians ms: {}; \
         predicted per frame (median) {predicted:.0}",
        1e3 / total,
        shares.join(", ")
    );
}

fn bench_engine(c: &mut Criterion) {
    let k = scannet_depth_intrinsics();
    let shots = stream(&k);
    let mut group = c.benchmark_group("engine");
    group.sample_size(10);
    group.warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(10));
    for voxel_m in [0.02f32, 0.01] {
        for threads in [1usize, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            for mode in [Mode::MaxPool, Mode::Psf, Mode::SvConv] {
                let name = format!("{}cm/{}/{threads}t", (voxel_m * 100.0) as u32, mode.name());
                let mut e = engine(mode, voxel_m);
                let reports: Vec<FrameReport> = shots
                    .iter()
                    .map(|s| pool.install(|| step(&mut e, s, &k)))
                    .collect();
                profile(&name, &reports);
                let mut e = engine(mode, voxel_m);
                let mut i = 0;
                group.bench_function(&name, |b| {
                    b.iter_custom(|iters| {
                        let mut spent = Duration::ZERO;
                        for _ in 0..iters {
                            if i == shots.len() {
                                e = engine(mode, voxel_m);
                                i = 0;
                            }
                            let t = Instant::now();
                            pool.install(|| step(&mut e, &shots[i], &k));
                            spent += t.elapsed();
                            i += 1;
                        }
                        spent
                    })
                });
            }
        }
    }
    group.finish();
}

criterion_group!(benches, bench_engine);
criterion_main!(benches);
