#![allow(non_snake_case)]
//! Supervoxel stage timings on 640×480 streams:
//! - `progressive/{room,7scenes}/{1cm,2cm}`: `Supervoxels::update` per frame (tracking +
//!   progressive clustering) after the frame was integrated; integration is not timed. `room`
//!   is procedural room 1 (`svseg_runtime::synth`, ray-cast with sensor noise, ScanNet camera);
//!   `7scenes` the 100 real redkitchen frames of `../shared/data` (skipped when absent);
//! - `full/room/1cm`: tracking + boundary-preserving clustering of a whole fused map at once
//!   (three frames of the room, about 1e5 surface voxels).
//!
//! Each timed frame is a first visit of its pose (the stream restarts on an empty map at its
//! end). Printed after each progressive bench: per-frame counts (changed voxels, voxels
//! clustered, anchors, refreshed supervoxels, re-clustered voxels), the frame time's median,
//! p10 and p90 over the stream's frames (each frame's time being its median over the passes)
//! and the share of CPU time stolen by the hypervisor while it ran. Run briefly:
//! `cargo bench --bench supervoxels -- --warm-up-time 1 --measurement-time 5`.

use criterion::{criterion_group, criterion_main, Criterion};
use std::time::{Duration, Instant};
use svseg_core::config::Config;
use svseg_core::integrate::Integrator;
use svseg_core::labels::ClassMap;
use svseg_core::supervoxel::{ClusterMethod, Supervoxels};
use svseg_core::{Intrinsics, Pose, VoxelMap};
use svseg_runtime::dataset::{self, FrameBuffers, Sequence};
use svseg_runtime::synth::noise::add_sensor_noise;
use svseg_runtime::synth::raycast::raycast_frame;
use svseg_runtime::synth::room::generate_room;
use svseg_runtime::synth::stream::room_walk;
use svseg_runtime::synth::{scannet_depth_intrinsics, RenderedFrame};

/// Where frames come from: rendered in memory, or decoded from a recorded sequence.
enum Source {
    Rendered(Vec<(Pose, RenderedFrame)>),
    Recorded(Box<dyn Sequence>, Box<FrameBuffers>),
}

struct Stream {
    config: Config,
    map: VoxelMap,
    integrator: Integrator,
    source: Source,
    intrinsics: Intrinsics,
}

/// Procedural room 1: `frames` poses of its walk, every second one (a brisk hand-held pace).
fn room_frames(frames: usize) -> Vec<(Pose, RenderedFrame)> {
    let scene = generate_room(1);
    let k = scannet_depth_intrinsics();
    let poses = room_walk(&scene, 2 * frames).unwrap();
    poses
        .iter()
        .step_by(2)
        .enumerate()
        .map(|(i, pose)| {
            let mut f = RenderedFrame::default();
            raycast_frame(&scene, &k, pose, &mut f);
            add_sensor_noise(&mut f, 1, i as u64);
            (*pose, f)
        })
        .collect()
}

impl Stream {
    fn new(voxel_m: f32, source: Source) -> Self {
        let mut config = Config::with_voxel_size(voxel_m);
        config.map.max_blocks = 1 << 16;
        config.supervoxel.max_surface_voxels = 1 << 21;
        config.supervoxel.max_working_voxels = 1 << 18;
        config.supervoxel.max_changed_voxels = 1 << 18;
        let map = VoxelMap::new(&config.map).unwrap();
        let integrator = Integrator::new(map.capacity()).unwrap();
        let intrinsics = match &source {
            Source::Rendered(_) => scannet_depth_intrinsics(),
            Source::Recorded(s, _) => s.intrinsics(),
        };
        Stream {
            config,
            map,
            integrator,
            source,
            intrinsics,
        }
    }

    fn len(&self) -> usize {
        match &self.source {
            Source::Rendered(f) => f.len(),
            Source::Recorded(s, _) => s.len(),
        }
    }

    /// Integrates frame `i` (modulo the stream length).
    fn integrate(&mut self, i: usize) {
        let i = i % self.len();
        let (k, cfg) = (self.intrinsics, &self.config.integration);
        let frame = match &mut self.source {
            Source::Rendered(frames) => {
                let (pose, f) = &frames[i];
                svseg_core::Frame {
                    depth: &f.depth_mm,
                    depth_unit_m: 0.001,
                    colour: Some(&f.colour),
                    T_W_C: *pose,
                    intrinsics: k,
                }
            }
            Source::Recorded(seq, buffers) => {
                seq.read_frame(i, buffers).unwrap();
                buffers.frame(k, seq.depth_unit_m())
            }
        };
        self.integrator
            .integrate_depth(&mut self.map, &frame, cfg)
            .unwrap();
    }

    fn stage(&self) -> Supervoxels {
        Supervoxels::new(
            &self.config.supervoxel,
            ClusterMethod::BoundaryPreserving,
            self.map.capacity(),
            &ClassMap::scannet20(),
        )
        .unwrap()
    }
}

fn seven_scenes() -> Option<Source> {
    let Some(data) = svseg_runtime::shared_data_dir() else {
        eprintln!("skipping 7scenes: ../shared/data not found");
        return None;
    };
    let seq = dataset::open(&data.join("7scenes-redkitchen"), None).unwrap();
    Some(Source::Recorded(seq, Box::new(FrameBuffers::new())))
}

fn progressive(c: &mut Criterion) {
    let room = room_frames(60);
    for voxel_m in [0.01, 0.02] {
        let cm = (voxel_m * 100.0) as u32;
        let sources = [
            ("room", Some(Source::Rendered(room.clone()))),
            ("7scenes", seven_scenes()),
        ];
        for (what, source) in sources {
            let Some(source) = source else { continue };
            bench_progressive(c, &format!("progressive/{what}/{cm}cm"), voxel_m, source);
        }
    }
}

/// Frames integrated (untimed) before the first timed update of a pass.
const WARM_UP_FRAMES: usize = 3;

/// The machine's CPU time counters (Linux `/proc/stat`, USER_HZ ticks): (stolen, all).
/// Why: on a shared VM the hypervisor may give the cores to others; a figure measured while
/// a large share was stolen is an upper bound, and the print says how large.
fn cpu_ticks() -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let fields: Vec<u64> = stat
        .lines()
        .next()?
        .split_whitespace()
        .skip(1)
        .map(|f| f.parse().ok())
        .collect::<Option<_>>()?;
    Some((*fields.get(7)?, fields.iter().take(8).sum()))
}

/// The share of CPU time stolen since `start` (a [`cpu_ticks`] reading), as ", steal X %".
fn steal_since(start: Option<(u64, u64)>) -> String {
    match (start, cpu_ticks()) {
        (Some((s0, t0)), Some((s1, t1))) if t1 > t0 => {
            let stolen = s1.saturating_sub(s0); // may step back on some hypervisors
            format!(", steal {:.0} %", 100.0 * stolen as f64 / (t1 - t0) as f64)
        }
        _ => String::new(),
    }
}

fn bench_progressive(c: &mut Criterion, name: &str, voxel_m: f32, source: Source) {
    let mut s = Stream::new(voxel_m, source);
    let ticks = cpu_ticks();
    let mut sv = s.stage();
    let mut next = 0;
    let mut sums = [0u64; 6];
    // Every timed frame's own durations, by frame of the stream: criterion's estimate is a
    // median of per-sample means, the aim is the median frame. Each frame's time is its median
    // over the passes, so the figure does not depend on where in the stream criterion's
    // iterations stopped (the stream has easy and hard frames).
    let mut frame_times = vec![Vec::new(); s.len()];
    c.bench_function(name, |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                // Every timed frame is a first visit: at the end of the stream, start over
                // on an empty map (untimed), so the work per frame does not depend on how
                // many iterations criterion asks for.
                if next % s.len() == 0 {
                    s.map = VoxelMap::new(&s.config.map).unwrap();
                    sv = s.stage();
                    for i in 0..WARM_UP_FRAMES {
                        s.integrate(i);
                        let touched = s.integrator.touched_blocks().to_vec();
                        sv.update(&mut s.map, &touched);
                    }
                    next = WARM_UP_FRAMES;
                }
                s.integrate(next);
                let frame = next % s.len();
                next += 1;
                let t0 = Instant::now();
                let r = sv.update(&mut s.map, s.integrator.touched_blocks());
                let dt = t0.elapsed();
                total += dt;
                frame_times[frame].push(dt);
                let counts = [
                    1,
                    r.track.changed,
                    r.cluster.working_voxels,
                    r.cluster.anchors,
                    r.cluster.refreshed,
                    r.cluster.reclustered,
                ];
                sums.iter_mut()
                    .zip(counts)
                    .for_each(|(s, c)| *s += c as u64);
            }
            total
        })
    });
    // Nothing timed: the bench was filtered out.
    if frame_times.iter().all(Vec::is_empty) {
        return;
    }
    let f = sums[0].max(1);
    // A run shorter than one pass times only the stream's first frames: the print says so.
    let reached = frame_times.get(WARM_UP_FRAMES..).unwrap_or_default();
    let passes = reached.iter().map(Vec::len).min().unwrap_or(0);
    let timed = reached.iter().filter(|t| !t.is_empty()).count();
    let frames = reached.len();
    let mut per_frame: Vec<Duration> = frame_times
        .iter_mut()
        .filter(|t| !t.is_empty())
        .map(|t| {
            t.sort_unstable();
            t[t.len() / 2]
        })
        .collect();
    per_frame.sort_unstable();
    let ms = |q: f64| {
        let i = ((per_frame.len() as f64 - 1.0) * q).round() as usize;
        per_frame.get(i).map_or(f64::NAN, |d| d.as_secs_f64() * 1e3)
    };
    eprintln!(
        "{name}: per frame (mean of {f}) {} changed, {} voxels clustered, {} anchors, \
         {} supervoxels refreshed, {} voxels re-clustered; \
         frame ms over {timed} of {frames} frames (each its median over {passes} or more passes) \
         median {:.2}, p10 {:.2}, p90 {:.2}{}",
        sums[1] / f,
        sums[2] / f,
        sums[3] / f,
        sums[4] / f,
        sums[5] / f,
        ms(0.5),
        ms(0.1),
        ms(0.9),
        steal_since(ticks),
    );
}

fn full(c: &mut Criterion) {
    let mut s = Stream::new(0.01, Source::Rendered(room_frames(3)));
    for i in 0..3 {
        s.integrate(i);
    }
    let all: Vec<u32> = (0..s.map.block_count() as u32).collect();
    let mut sv = s.stage();
    let r = sv.update(&mut s.map, &all);
    eprintln!(
        "full/room/1cm: {} surface voxels, {} supervoxels",
        r.track.on_surface, r.cluster.clusters
    );
    c.bench_function("full/room/1cm", |b| {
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
