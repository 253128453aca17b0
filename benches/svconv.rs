//! Supervoxel-CNN forward and CRF at the paper's sizes (K = 10, M = 20), per 1000 supervoxels,
//! on 1 and 2 threads; the big dense layers beside faer's GEMM on the same shapes (GFLOP/s is
//! criterion's "elem/s" with 2·m·k·n elements). Short run:
//! `cargo bench --bench svconv -- --warm-up-time 1 --measurement-time 3`.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use svseg_core::model::kernels::{Activation, PackedDense};
use svseg_core::model::{Architecture, Model, ModelWeights, Workspace};
use svseg_core::segment::crf::{Crf, CrfGraph, CrfParams};
use svseg_core::Kernel;

const N: usize = 1000;
const K: usize = 10;
const M: usize = 20;

fn wave(i: usize, p: usize) -> f32 {
    ((i * p % 1009) as f32 / 1009.0) - 0.5
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
}

fn forward(c: &mut Criterion) {
    let model = Model::new(&ModelWeights::seeded(
        Architecture::paper(K as u32, M as u32),
        1,
    ))
    .unwrap();
    let d: Vec<f32> = (0..N * K * 3).map(|i| wave(i, 31) * 0.5).collect();
    let x: Vec<f32> = (0..N * K * (9 + M)).map(|i| wave(i, 57) + 0.5).collect();
    let mut ws = Workspace::new(&model, N).unwrap();
    let mut p = vec![0.0f32; N * M];
    let mut group = c.benchmark_group("forward_1000_supervoxels");
    let flops = 2 * model.architecture().macs_per_supervoxel() * N;
    group.throughput(Throughput::Elements(flops as u64));
    // The scalar kernel is left out here: about 15 s per iteration.
    for kernel in Kernel::available().filter(|k| *k != Kernel::scalar()) {
        let model = model.clone().with_kernel(kernel);
        for threads in [1, 2] {
            let pool = pool(threads);
            group.bench_function(format!("{}_{threads}_threads", kernel.name()), |b| {
                b.iter(|| pool.install(|| model.forward(&mut ws, &d, &x, &mut p).unwrap()))
            });
        }
    }
    group.finish();
}

fn layers(c: &mut Criterion) {
    let mut group = c.benchmark_group("dense_layer_1000_rows");
    let single = pool(1);
    for (k, n) in [(1856, 1024), (1024, 256), (256, 128)] {
        let m = N;
        let w: Vec<f32> = (0..k * n).map(|i| wave(i, 13) * 0.1).collect();
        let a: Vec<f32> = (0..m * k).map(|i| wave(i, 17)).collect();
        let layer = PackedDense::pack(k, n, &w, &vec![0.0; n]).unwrap();
        let mut out = vec![0.0f32; m * n];
        group.throughput(Throughput::Elements((2 * m * k * n) as u64));
        // The scalar kernel only on the small shape: 21 s per iteration on the largest.
        let small = k * n <= 256 * 128;
        for kernel in Kernel::available().filter(|k| small || *k != Kernel::scalar()) {
            group.bench_function(format!("svseg_{}_{m}x{k}x{n}", kernel.name()), |b| {
                b.iter(|| {
                    single.install(|| {
                        kernel
                            .dense(&layer, Activation::Relu, &a, &mut out, m)
                            .unwrap()
                    })
                })
            });
        }
        #[cfg(feature = "faer-compare")]
        faer_dense(&mut group, &a, &w, m, k, n);
    }
    group.finish();
}

/// faer's sequential GEMM on the same shape (`--features faer-compare`: faer and its kernels
/// take about 9 CPU-minutes to compile, so the default build leaves them out).
#[cfg(feature = "faer-compare")]
fn faer_dense(
    group: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    a: &[f32],
    w: &[f32],
    m: usize,
    k: usize,
    n: usize,
) {
    let fa = faer::Mat::<f32>::from_fn(m, k, |i, j| a[i * k + j]);
    let fb = faer::Mat::<f32>::from_fn(k, n, |i, j| w[i * n + j]);
    let mut fc = faer::Mat::<f32>::zeros(m, n);
    group.bench_function(format!("faer_seq_{m}x{k}x{n}"), |b| {
        b.iter(|| {
            faer::linalg::matmul::matmul(
                fc.as_mut(),
                faer::Accum::Replace,
                fa.as_ref(),
                fb.as_ref(),
                1.0f32,
                faer::Par::Seq,
            );
            std::hint::black_box(&fc);
        })
    });
}

fn crf(c: &mut Criterion) {
    let centroids: Vec<[f32; 3]> = (0..N)
        .map(|i| [(i % 32) as f32 * 0.2, (i / 32) as f32 * 0.2, 0.0])
        .collect();
    let colours: Vec<[f32; 3]> = (0..N).map(|i| [wave(i, 3) + 0.5, 0.5, 0.2]).collect();
    let normals = vec![[0.0f32, 0.0, 1.0]; N];
    let neighbours: Vec<u32> = (0..N)
        .flat_map(|i| (0..K).map(move |k| ((i + k * 31) % N) as u32))
        .collect();
    let probs: Vec<f32> = (0..N * M)
        .map(|i| (wave(i, 11) + 0.6) / (M as f32 * 0.6))
        .collect();
    let graph = CrfGraph {
        neighbours: &neighbours,
        centroids_m: &centroids,
        colours: &colours,
        normals: &normals,
    };
    let mut crf = Crf::new(CrfParams::default(), K, M, N).unwrap();
    let mut out = vec![0.0f32; N * M];
    let mut group = c.benchmark_group("crf_1000_supervoxels_10_iterations");
    for threads in [1, 2] {
        let pool = pool(threads);
        group.bench_function(format!("{threads}_threads"), |b| {
            b.iter(|| pool.install(|| crf.refine(&graph, &probs, &mut out).unwrap()))
        });
    }
    group.finish();
}

criterion_group!(benches, forward, layers, crf);
criterion_main!(benches);
