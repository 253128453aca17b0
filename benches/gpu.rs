//! The GPU path against the CPU path on the same inputs: TSDF integration of the 7-Scenes
//! frames at 1 cm (steady state, as `benches/integrate.rs`: the map holds all frames and each
//! iteration fuses the next one again), and the Supervoxel-CNN forward of a batch of 256
//! supervoxels with the default weights (`weights/svconv-default.svw`, the paper's sizes). The CPU runs on 2 threads; the adapter's name is
//! printed first.
//!
//! Run: `cargo bench --features gpu --bench gpu` (needs a wgpu adapter and ../shared/data).

use criterion::{criterion_group, criterion_main, Criterion};
use svseg_core::gpu::integrate::GpuIntegration;
use svseg_core::gpu::network::GpuNetwork;
use svseg_core::gpu::GpuDevice;
use svseg_core::integrate::Integrator;
use svseg_core::model::{Model, Workspace};
use svseg_core::{Config, VoxelMap};
use svseg_runtime::dataset::{self, FrameBuffers};

/// Supervoxels per forward: the engine's default batch (`segment.batch`).
const BATCH: usize = 256;

fn gpu(c: &mut Criterion) {
    let device = match GpuDevice::open() {
        Ok(d) => d,
        Err(reason) => {
            eprintln!("skipped: {reason}");
            return;
        }
    };
    eprintln!("adapter: {}", device.adapter());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    if let Some(data) = svseg_runtime::shared_data_dir() {
        integrate(c, &device, &pool, &data.join("7scenes-redkitchen"));
    } else {
        eprintln!("integration skipped: ../shared/data not found");
    }
    forward(c, &device, &pool);
}

fn integrate(
    c: &mut Criterion,
    device: &GpuDevice,
    pool: &rayon::ThreadPool,
    dir: &std::path::Path,
) {
    let mut sequence = dataset::open(dir, None).expect("7-Scenes");
    let (k, unit) = (sequence.intrinsics(), sequence.depth_unit_m());
    let frames: Vec<FrameBuffers> = (0..sequence.len())
        .map(|i| {
            let mut b = FrameBuffers::new();
            sequence.read_frame(i, &mut b).expect("frame");
            b
        })
        .collect();
    let config = Config::default();
    let mut group = c.benchmark_group("gpu_integrate_7scenes_1cm");
    group.sample_size(20);
    for on_gpu in [false, true] {
        let mut map = VoxelMap::new(&config.map).unwrap();
        let mut integrator = Integrator::new(map.capacity()).unwrap();
        if on_gpu {
            integrator.use_gpu(GpuIntegration::new(device, map.capacity()).unwrap());
        }
        let mut fuse = |f: &FrameBuffers| {
            pool.install(|| {
                integrator.integrate_depth(&mut map, &f.frame(k, unit), &config.integration)
            })
            .unwrap()
        };
        frames.iter().for_each(|f| {
            fuse(f);
        });
        let mut next = 0;
        group.bench_function(if on_gpu { "gpu" } else { "cpu_2threads" }, |b| {
            b.iter(|| {
                next += 1;
                fuse(&frames[next % frames.len()])
            })
        });
    }
    group.finish();
}

fn forward(c: &mut Criterion, device: &GpuDevice, pool: &rayon::ThreadPool) {
    let weights =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/svconv-default.svw");
    let model = Model::from_bytes(&std::fs::read(weights).unwrap()).unwrap();
    let arch = model.architecture().clone();
    let (k, f, m) = (arch.k(), arch.features(), arch.classes());
    // Inputs of the magnitudes the weights were trained on: mean ± std of each feature.
    let (mean, std) = model.normalisation();
    let d: Vec<f32> = (0..BATCH * k * 3)
        .map(|i| ((i * 37 % 101) as f32 / 101.0 - 0.5) * 0.4)
        .collect();
    let x: Vec<f32> = (0..BATCH * k * f)
        .map(|i| mean[i % f] + std[i % f] * ((i * 53 % 97) as f32 / 48.5 - 1.0))
        .collect();
    let mut p = vec![0f32; BATCH * m];
    let mut group = c.benchmark_group("gpu_svconv_forward_256");
    group.sample_size(10);
    let mut ws = Workspace::new(&model, BATCH).unwrap();
    group.bench_function("cpu_2threads", |b| {
        b.iter(|| {
            pool.install(|| model.forward(&mut ws, &d, &x, &mut p))
                .unwrap()
        })
    });
    let mut net = GpuNetwork::new(device, &model, BATCH).unwrap();
    group.bench_function("gpu", |b| {
        b.iter(|| net.forward(&model, &d, &x, &mut p).unwrap())
    });
    group.finish();
}

criterion_group!(benches, gpu);
criterion_main!(benches);
