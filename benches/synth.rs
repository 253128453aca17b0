//! Frames per second of the synthetic stream sources at 640×480: ray-cast procedural room and
//! splatted ScanNet scan, each alone and with sensor noise plus the `typical` simulated
//! segmenter. Criterion reports time per frame; fps = 1 / time.
//! Run: `cargo bench --bench synth` (add `-- --quick` for a short run).
#![allow(non_snake_case)]

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use svseg_core::Pose;
use svseg_runtime::synth::raycast::raycast_frame;
use svseg_runtime::synth::room::generate_room;
use svseg_runtime::synth::scan::scan_walk;
use svseg_runtime::synth::segmenter::{Prediction, Profile};
use svseg_runtime::synth::splat::{splat_frame, SplatScene};
use svseg_runtime::synth::stream::{render_labelled, room_walk, StreamOptions};
use svseg_runtime::synth::{scannet_depth_intrinsics, RenderedFrame};

fn bench_sources(c: &mut Criterion) {
    let k = scannet_depth_intrinsics();
    let options = StreamOptions {
        seed: 1,
        profile: Profile::Typical,
        intrinsics: k,
    };
    let mut group = c.benchmark_group("synth_frame_640x480");
    group.sample_size(10);
    let (mut frame, mut prediction) = (RenderedFrame::default(), Prediction::default());

    let room = generate_room(1);
    let poses = room_walk(&room, 300).expect("room 1 has free space");
    let mut i = 0;
    group.bench_function("procedural_raycast", |b| {
        b.iter(|| {
            i = (i + 7) % poses.len();
            raycast_frame(&room, &k, &poses[i], &mut frame);
            black_box(&frame.range_m);
        })
    });
    let render = |T_W_C: &Pose, f: &mut RenderedFrame| raycast_frame(&room, &k, T_W_C, f);
    group.bench_function("procedural_labelled", |b| {
        b.iter(|| {
            i = (i + 7) % poses.len();
            render_labelled(
                &render,
                &poses[i],
                &options,
                i as u64,
                &mut frame,
                &mut prediction,
            );
            black_box(&prediction.label);
        })
    });

    let scan = svseg_runtime::shared_data_dir()
        .map(|d| d.join("scannet-scene0000/scene0000_00_vert_all.npy"));
    if let Some(Ok((_, scene))) = scan.as_deref().map(SplatScene::read) {
        let poses = scan_walk(
            &scene.positions_m,
            1,
            300,
            std::path::Path::new("scene0000_00"),
        )
        .expect("scan walk");
        group.bench_function("scannet_splat", |b| {
            b.iter(|| {
                i = (i + 7) % poses.len();
                splat_frame(&scene, &k, &poses[i], &mut frame);
                black_box(&frame.range_m);
            })
        });
        let render = |T_W_C: &Pose, f: &mut RenderedFrame| splat_frame(&scene, &k, T_W_C, f);
        group.bench_function("scannet_labelled", |b| {
            b.iter(|| {
                i = (i + 7) % poses.len();
                render_labelled(
                    &render,
                    &poses[i],
                    &options,
                    i as u64,
                    &mut frame,
                    &mut prediction,
                );
                black_box(&prediction.label);
            })
        });
    } else {
        eprintln!("scannet_splat skipped: no ../shared/data/scannet-scene0000");
    }
    group.finish();
}

criterion_group!(benches, bench_sources);
criterion_main!(benches);
