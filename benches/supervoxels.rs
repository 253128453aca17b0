#![allow(non_snake_case)]
//! Supervoxel stage timings on the analytic room (640×480 stream):
//! - `progressive/{1cm,2cm}`: `Supervoxels::update` per frame (tracking + progressive
//!   clustering) after the frame was integrated; integration is not timed;
//! - `full/1cm`: tracking + boundary-preserving clustering of a whole fused map at once.
//!
//! Run briefly: `cargo bench --bench supervoxels -- --warm-up-time 1 --measurement-time 5`.

#[path = "../tests/common/room.rs"]
mod room;

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Isometry3;
use std::time::{Duration, Instant};
use svseg_core::config::Config;
use svseg_core::integrate::Integrator;
use svseg_core::labels::ClassMap;
use svseg_core::supervoxel::Supervoxels;
use svseg_core::{Frame, Intrinsics, VoxelMap};

const VGA: Intrinsics = Intrinsics {
    fx: 525.0,
    fy: 525.0,
    cx: 319.5,
    cy: 239.5,
    width: 640,
    height: 480,
};

type Image = (Vec<u16>, Vec<[u8; 3]>);

struct Stream {
    config: Config,
    map: VoxelMap,
    integrator: Integrator,
    frames: Vec<(Isometry3<f32>, Image)>,
}

impl Stream {
    fn new(voxel_m: f32, frames: usize) -> Self {
        let mut config = Config::with_voxel_size(voxel_m);
        config.map.max_blocks = 1 << 16;
        config.supervoxel.max_surface_voxels = 1 << 21;
        config.supervoxel.max_working_voxels = 1 << 18;
        config.supervoxel.max_changed_voxels = 1 << 18;
        let map = VoxelMap::new(&config.map).unwrap();
        let integrator = Integrator::new(map.capacity());
        let frames = room::trajectory(frames)
            .into_iter()
            .map(|p| (p, room::render_with(&VGA, &p)))
            .collect();
        Stream {
            config,
            map,
            integrator,
            frames,
        }
    }

    fn integrate(&mut self, i: usize) {
        let (pose, (depth, colour)) = &self.frames[i % self.frames.len()];
        let frame = Frame {
            depth,
            depth_unit_m: 0.001,
            colour: Some(colour),
            T_W_C: *pose,
            intrinsics: VGA,
        };
        self.integrator
            .integrate_depth(&mut self.map, &frame, &self.config.integration)
            .unwrap();
    }

    fn stage(&self) -> Supervoxels {
        Supervoxels::new(
            &self.config.supervoxel,
            self.map.capacity(),
            &ClassMap::scannet20(),
        )
        .unwrap()
    }
}

fn progressive(c: &mut Criterion) {
    for (name, voxel_m) in [("progressive/1cm", 0.01), ("progressive/2cm", 0.02)] {
        let mut s = Stream::new(voxel_m, 60);
        let mut sv = s.stage();
        for i in 0..3 {
            s.integrate(i);
            let touched = s.integrator.touched_blocks().to_vec();
            sv.update(&mut s.map, &touched);
        }
        let mut next = 3;
        let (mut frames, mut changed, mut working) = (0u64, 0u64, 0u64);
        c.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    s.integrate(next);
                    next += 1;
                    let t0 = Instant::now();
                    let r = sv.update(&mut s.map, s.integrator.touched_blocks());
                    total += t0.elapsed();
                    frames += 1;
                    changed += r.track.changed as u64;
                    working += r.cluster.working_voxels as u64;
                }
                total
            })
        });
        eprintln!(
            "{name}: per frame {} changed, {} re-clustered voxels (mean of {frames})",
            changed / frames.max(1),
            working / frames.max(1)
        );
    }
}

fn full(c: &mut Criterion) {
    let mut s = Stream::new(0.01, 8);
    for i in 0..8 {
        s.integrate(i);
    }
    let all: Vec<u32> = (0..s.map.block_count() as u32).collect();
    let mut sv = s.stage();
    let r = sv.update(&mut s.map, &all);
    eprintln!(
        "full/1cm: {} surface voxels, {} supervoxels",
        r.track.on_surface, r.cluster.clusters
    );
    c.bench_function("full/1cm", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                for blk in s.map.blocks_mut() {
                    blk.voxels.iter_mut().for_each(|v| v.supervoxel = 0);
                }
                let mut sv = s.stage();
                let t0 = Instant::now();
                sv.update(&mut s.map, &all);
                total += t0.elapsed();
            }
            total
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = progressive, full
}
criterion_main!(benches);
