//! Integration speed on the 7-Scenes frames: ms per frame and voxel updates per second, at 1 cm
//! and 2 cm voxels, on 1 and 2 threads. Steady state: the map already holds all 100 frames and
//! each iteration fuses the next frame again (blocks exist; the cost is the per-frame work).
//!
//! Run: `cargo bench --bench integrate` (needs ../shared/data).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use svseg_core::integrate::Integrator;
use svseg_core::{Config, VoxelMap};
use svseg_runtime::dataset::{self, FrameBuffers};

fn integrate(c: &mut Criterion) {
    let Some(data) = svseg_runtime::shared_data_dir() else {
        eprintln!("skipped: ../shared/data not found");
        return;
    };
    let mut sequence = dataset::open(&data.join("7scenes-redkitchen"), None).expect("7-Scenes");
    let (k, unit) = (sequence.intrinsics(), sequence.depth_unit_m());
    let frames: Vec<FrameBuffers> = (0..sequence.len())
        .map(|i| {
            let mut b = FrameBuffers::new();
            sequence.read_frame(i, &mut b).expect("frame");
            b
        })
        .collect();
    let mut group = c.benchmark_group("integrate_7scenes");
    group.sample_size(20);
    for voxel_m in [0.01f32, 0.02] {
        for threads in [1usize, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let config = Config::with_voxel_size(voxel_m);
            let mut map = VoxelMap::new(&config.map).unwrap();
            let mut integrator = Integrator::new(map.capacity()).unwrap();
            let mut updates = 0;
            for f in &frames {
                let r = pool
                    .install(|| {
                        integrator.integrate_depth(&mut map, &f.frame(k, unit), &config.integration)
                    })
                    .unwrap();
                updates += r.voxel_updates;
            }
            group.throughput(Throughput::Elements(updates / frames.len() as u64));
            let mut next = 0;
            let name = format!("{}cm_{}threads", (voxel_m * 100.0).round(), threads);
            group.bench_function(name, |b| {
                b.iter(|| {
                    let f = &frames[next % frames.len()];
                    next += 1;
                    pool.install(|| {
                        integrator.integrate_depth(&mut map, &f.frame(k, unit), &config.integration)
                    })
                    .unwrap()
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, integrate);
criterion_main!(benches);
