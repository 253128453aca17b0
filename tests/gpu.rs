//! The GPU path (`--features gpu`) against the CPU path it replaces: TSDF values on 7-Scenes
//! frames, the network on the NumPy reference vectors, output labels on the analytic room, the
//! host allocations of its frame loop, and the CPU fallback. Needs a wgpu adapter: CI runs it
//! on Mesa's software rasteriser (lavapipe or llvmpipe GL). Tests share the counting allocator
//! and the process environment, so they run one at a time (`serial`).

use std::path::Path;
use svseg::core::engine::{Clock, ComputeStatus, Engine};
use svseg::core::gpu::integrate::GpuIntegration;
use svseg::core::gpu::network::GpuNetwork;
use svseg::core::gpu::GpuDevice;
use svseg::core::integrate::Integrator;
use svseg::core::labels::LabelImage;
use svseg::core::model::{Architecture, Model, ModelWeights, Workspace};
use svseg::core::segment::Mode;
use svseg::core::{Compute, Config, Frame, VoxelMap};
use svseg::runtime::dataset::{self, FrameBuffers};
use svseg_test_support::counting_alloc::{self, allocations, serial, CountingAlloc};
use svseg_test_support::room;

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

struct Frozen;
impl Clock for Frozen {
    fn now_us(&self) -> u64 {
        0
    }
}

fn device() -> GpuDevice {
    GpuDevice::open().expect("a wgpu adapter (CI installs Mesa's software rasteriser)")
}

/// Largest |ΔTSDF| (normalised) of a voxel observed in both maps, allowed between the paths:
/// 3 steps of the i16 quantum. Why: the shader compiler may fuse `a · b + c` and round the
/// projection and the running average differently by an ulp, which moves a stored value by
/// one quantum, and a voxel's later samples average such steps.
const TSDF_TOLERANCE: f32 = 3.0 / 32767.0;

/// Integration of the 7-Scenes kitchen frames at 1 cm on both paths: the same blocks (the
/// allocation is shared), every voxel's weights equal but on a voxel whose nearest pixel flips
/// at a pixel border, TSDF within [`TSDF_TOLERANCE`] on 99.9 % of the voxels.
#[test]
fn tsdf_on_the_gpu_agrees_with_the_cpu_kernels_on_7_scenes() {
    let _guard = serial();
    let Some(dir) = svseg::runtime::shared_data_dir().map(|d| d.join("7scenes-redkitchen")) else {
        eprintln!("skipped: ../shared/data/7scenes-redkitchen not found");
        return;
    };
    let mut seq = dataset::open(&dir, None).unwrap();
    let (k, unit) = (seq.intrinsics(), seq.depth_unit_m());
    let config = Config::default();
    let gpu = device();
    let mut cpu_map = VoxelMap::new(&config.map).unwrap();
    let mut gpu_map = VoxelMap::new(&config.map).unwrap();
    let mut cpu = Integrator::new(cpu_map.capacity()).unwrap();
    let mut on_gpu = Integrator::new(gpu_map.capacity()).unwrap();
    on_gpu.use_gpu(GpuIntegration::new(&gpu, gpu_map.capacity()).unwrap());
    let mut buffers = FrameBuffers::new();
    let frames = seq.len().min(40);
    for i in 0..frames {
        seq.read_frame(i, &mut buffers).unwrap();
        let frame = buffers.frame(k, unit);
        let a = cpu.integrate_depth(&mut cpu_map, &frame, &config.integration);
        let b = on_gpu.integrate_depth(&mut gpu_map, &frame, &config.integration);
        let (a, b) = (a.unwrap(), b.unwrap());
        assert_eq!(a.touched_blocks, b.touched_blocks, "frame {i}");
        let ratio = b.voxel_updates as f64 / a.voxel_updates as f64;
        assert!(
            (ratio - 1.0).abs() < 1e-4,
            "frame {i}: updates {a:?} vs {b:?}"
        );
    }
    assert_eq!(cpu_map.block_count(), gpu_map.block_count());
    let (mut observed, mut within, mut weight_differs, mut colour_max) = (0u64, 0u64, 0u64, 0u8);
    let mut max_error = 0f32;
    for b in 0..cpu_map.block_count() as u32 {
        assert_eq!(cpu_map.block_coord(b), gpu_map.block_coord(b));
        let pairs = cpu_map.block(b).voxels.iter().zip(&gpu_map.block(b).voxels);
        for (c, g) in pairs.filter(|(c, g)| c.weight > 0 || g.weight > 0) {
            observed += 1;
            weight_differs += u64::from(c.weight != g.weight);
            if c.weight > 0 && g.weight > 0 {
                let error = (c.sdf() - g.sdf()).abs();
                max_error = max_error.max(error);
                within += u64::from(error <= TSDF_TOLERANCE);
                let channels = c.rgb.iter().zip(&g.rgb);
                colour_max = channels.fold(colour_max, |m, (a, b)| m.max(a.abs_diff(*b)));
            }
        }
    }
    let share = within as f64 / observed as f64;
    eprintln!(
        "{frames} frames, {observed} voxels: {:.4} % within {TSDF_TOLERANCE:.1e}, max |Δsdf| \
         {max_error:.2e}, {weight_differs} weights differ, colour max Δ {colour_max}",
        100.0 * share
    );
    assert!(observed > 500_000, "only {observed} voxels observed");
    assert!(share >= 0.999, "{share}");
    assert!((weight_differs as f64) < 1e-4 * observed as f64);
}

/// Largest |Δp| between the GPU and CPU forwards: f32 sums over up to 1,856 products in
/// another order.
const PROBABILITY_TOLERANCE: f32 = 1e-5;

/// The small trained-shape model of `weights-tool/tests/data` on the GPU: within
/// [`PROBABILITY_TOLERANCE`] of the CPU forward, within 1e-4 relative of the NumPy reference
/// (the CPU path's bound), the same arg-max on every row.
#[test]
fn network_on_the_gpu_matches_the_cpu_and_the_numpy_reference() {
    let _guard = serial();
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights-tool/tests/data");
    let tensors = svseg_weights::read_tensors(&data.join("small_state_dict.safetensors")).unwrap();
    let weights = svseg_weights::convert_state_dict(&tensors, &Default::default()).unwrap();
    let vectors = svseg_weights::read_vectors(&data.join("small_vectors.npz")).unwrap();
    let model = Model::new(&weights).unwrap();
    let m = model.architecture().classes();
    let rows = vectors.probabilities.len() / m;
    let mut cpu = vec![0f32; rows * m];
    let mut ws = Workspace::new(&model, rows).unwrap();
    let (d, x) = (&vectors.displacements, &vectors.features);
    model.forward(&mut ws, d, x, &mut cpu).unwrap();
    let mut gpu = vec![0f32; rows * m];
    let mut net = GpuNetwork::new(&device(), &model, 64).unwrap();
    net.forward(&model, d, x, &mut gpu).unwrap();

    let max_vs_cpu = cpu
        .iter()
        .zip(&gpu)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    let max_relative = gpu
        .iter()
        .zip(&vectors.probabilities)
        .map(|(&g, &e)| (g as f64 - e).abs() / e.abs().max(f64::MIN_POSITIVE))
        .fold(0f64, f64::max);
    let argmax = |row: &[f32]| (0..row.len()).max_by(|&a, &b| row[a].total_cmp(&row[b]));
    let flips = cpu
        .chunks_exact(m)
        .zip(gpu.chunks_exact(m))
        .filter(|(a, b)| argmax(a) != argmax(b))
        .count();
    eprintln!(
        "{rows} rows: max |Δp| vs CPU {max_vs_cpu:.2e}, vs NumPy relative {max_relative:.2e}"
    );
    assert!(max_vs_cpu <= PROBABILITY_TOLERANCE, "{max_vs_cpu}");
    assert!(max_relative <= 1e-4, "{max_relative}");
    assert_eq!(flips, 0);
    // The CPU path's typed errors hold on the device too.
    let mut short = vec![0f32; rows * m];
    assert!(matches!(
        net.forward(&model, &d[1..], x, &mut short),
        Err(svseg::core::Error::BufferSize {
            buffer: "displacements",
            ..
        })
    ));
    let mut big = vec![0f32; 65 * m];
    assert!(matches!(
        net.forward(&model, d, x, &mut big),
        Err(svseg::core::Error::BatchTooLarge {
            batch: 65,
            capacity: 64
        })
    ));
}

fn room_config(compute: Compute) -> Config {
    let mut c = Config::with_voxel_size(0.02);
    c.map.max_blocks = 1 << 13;
    c.labels.keyframes.every_n_frames = 1;
    c.supervoxel.max_supervoxels = 2048;
    c.segment.mode = Mode::SvConv;
    c.compute = compute;
    c
}

fn room_model() -> Model {
    let mut w = ModelWeights::seeded(Architecture::paper(10, 20), 4);
    let ids = &svseg::core::labels::SCANNET20_NYU40;
    w.class_map_nyu40 = ids.iter().copied().cycle().take(20).collect();
    Model::new(&w).unwrap()
}

fn step(e: &mut Engine<Frozen>, s: &room::Shot) {
    let frame = Frame {
        depth: &s.depth,
        depth_unit_m: 0.001,
        colour: Some(&s.colour),
        T_W_C: s.pose,
        intrinsics: room::K,
    };
    let labels = LabelImage {
        ids: &s.labels,
        confidence: None,
    };
    e.process(&frame, Some(&labels)).unwrap();
}

/// Output label of every observed voxel, in map order.
fn output_labels(e: &Engine<Frozen>) -> Vec<u8> {
    let map = e.map();
    let blocks = (0..map.block_count() as u32).map(|b| map.block(b));
    let voxels = blocks.flat_map(|b| b.voxels.iter().filter(|v| v.weight > 0));
    voxels.map(|v| e.voxel_label(v)).collect()
}

/// svconv on the analytic room, random weights, exact 2D labels: the GPU engine's output labels
/// equal the CPU engine's on at least 99.9 % of the observed voxels.
#[test]
fn svconv_labels_on_the_gpu_equal_the_cpu_labels_on_the_room() {
    let _guard = serial();
    let shots = room::shots(12);
    let run = |compute| {
        let pool = counting_alloc::counted_pool(2);
        pool.install(|| {
            let mut e = Engine::new(room_config(compute), Some(room_model()), Frozen).unwrap();
            shots.iter().for_each(|s| step(&mut e, s));
            (output_labels(&e), e.compute().clone())
        })
    };
    let (cpu, cpu_status) = run(Compute::Cpu);
    let (gpu, gpu_status) = run(Compute::Gpu);
    assert_eq!(cpu_status, ComputeStatus::Cpu);
    assert!(
        matches!(gpu_status, ComputeStatus::Gpu { .. }),
        "{gpu_status:?}"
    );
    assert_eq!(cpu.len(), gpu.len(), "observed voxels differ");
    let equal = cpu.iter().zip(&gpu).filter(|(a, b)| a == b).count();
    let labelled = cpu.iter().filter(|&&l| l != 0).count();
    let share = equal as f64 / cpu.len() as f64;
    eprintln!(
        "{} voxels ({labelled} labelled): {:.4} % labels equal ({gpu_status:?})",
        cpu.len(),
        100.0 * share
    );
    assert!(labelled > 20_000, "only {labelled} labelled");
    assert!(share >= 0.999, "{share}");
}

/// After warm-up the GPU engine's frame loop creates no buffer and grows nothing of its own:
/// what it allocates per frame is wgpu's submission bookkeeping (command encoders, the mapping
/// callback), the same few blocks every frame.
#[test]
fn the_gpu_frame_loop_allocates_the_same_few_blocks_every_frame() {
    let _guard = serial();
    let shots = room::shots(10);
    let pool = counting_alloc::counted_pool(2);
    let per_frame: Vec<usize> = pool.install(|| {
        let mut e = Engine::new(room_config(Compute::Gpu), Some(room_model()), Frozen).unwrap();
        assert!(matches!(e.compute(), ComputeStatus::Gpu { .. }));
        step(&mut e, &shots[0]);
        step(&mut e, &shots[1]);
        shots[2..]
            .iter()
            .map(|s| {
                let before = allocations();
                step(&mut e, s);
                allocations() - before
            })
            .collect()
    });
    eprintln!("host allocations per frame after warm-up: {per_frame:?}");
    let (min, max) = (per_frame.iter().min(), per_frame.iter().max());
    assert!(
        max.unwrap() - min.unwrap() <= max.unwrap() / 4,
        "{per_frame:?}"
    );
    assert!(*max.unwrap() < 2_000, "{per_frame:?}");
}

/// With no adapter of the allowed backends (`WGPU_BACKEND` set to one this build lacks) the
/// engine runs on the CPU, says why, and gives the CPU path's map bit for bit.
#[test]
fn without_an_adapter_the_engine_falls_back_to_the_cpu_and_says_why() {
    let _guard = serial();
    let shots = room::shots(3);
    // SAFETY (of the test): every test of this binary holds `serial`, so no other thread reads
    // the environment meanwhile.
    std::env::set_var("WGPU_BACKEND", "metal");
    let fallback = Engine::new(room_config(Compute::Gpu), Some(room_model()), Frozen);
    std::env::remove_var("WGPU_BACKEND");
    let mut fallback = fallback.unwrap();
    match fallback.compute() {
        ComputeStatus::CpuFallback { reason } => {
            eprintln!("fallback: {reason}");
            assert!(reason.contains("no GPU adapter"), "{reason}");
        }
        other => panic!("expected a fallback, got {other:?}"),
    }
    let mut cpu = Engine::new(room_config(Compute::Cpu), Some(room_model()), Frozen).unwrap();
    for s in &shots {
        step(&mut fallback, s);
        step(&mut cpu, s);
    }
    assert_eq!(fallback.map().content_hash(), cpu.map().content_hash());
}
