#![allow(non_snake_case)]
//! Soak: a looping stream through `Engine::process` in every supervoxel mode, with every
//! capacity (map blocks, surface voxels, supervoxels, changed and working voxels per frame,
//! the Bayes arena) set below what the stream needs, so each one fills and refuses work.
//! Checked per mode: no allocation in `process` after warm-up, no capacity exceeded, refused
//! work counted (and counted again on every pass over the views that did not fit), and no
//! committed label lost. The default test runs 600 frames per mode; the ignored one 10 000,
//! and it also measures resident memory every 1000 frames (BENCHMARKS.md, "Soak"):
//! `cargo test --release --test soak -- --ignored --nocapture`.
//! One binary per counting allocator: its tests run one at a time (`serial`).

use svseg_test_support::room;

use svseg_test_support::counting_alloc::{self, CountingAlloc};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;
use counting_alloc::{allocations, counted_pool, serial};

use room::Shot;
use std::time::{Duration, Instant};
use svseg_core::engine::{Clock, Engine, FrameReport};
use svseg_core::labels::LabelImage;
use svseg_core::model::{Architecture, LabelPath, LabelWeighting, Model, ModelWeights};
use svseg_core::segment::Mode;
use svseg_core::{Config, Frame, VOXELS_PER_BLOCK};

/// Poses of the room trajectory in the loop; it is played forward then backward (118 frames a
/// pass), so the camera never jumps.
const SHOTS: usize = 60;
const PASS: usize = 2 * SHOTS - 2;
/// Frames before the checks that need a steady state (zero allocations, refusals every pass):
/// two passes. Every capacity has refused work within the first pass.
const WARM_UP: usize = 2 * PASS;

/// Capacities, each below the stream's need at 2 cm, measured with roomy ones: 1149 blocks,
/// 51 k surface voxels in 1024 blocks, 286-305 supervoxels, 23 k changed and new voxels in the
/// first frame (a few hundred a frame later), 31 k voxels with a Bayes distribution.
const MAX_BLOCKS: u32 = 1024;
const MAX_SURFACE_VOXELS: u32 = 45_000;
const MAX_SUPERVOXELS: u32 = 256;
const MAX_CHANGED_VOXELS: u32 = 16_384;
const MAX_WORKING_VOXELS: u32 = 8_192;
const SF_MAX_VOXELS: u32 = 24_000;

/// A clock that never moves: the soak times `process` itself.
struct Frozen;
impl Clock for Frozen {
    fn now_us(&self) -> u64 {
        0
    }
}

/// Shot index of stream frame `i`: 0, 1, ..., 59, 58, ..., 1, 0, 1, ...
fn shot_of(i: usize) -> usize {
    let p = i % PASS;
    if p < SHOTS {
        p
    } else {
        PASS - p
    }
}

fn config(mode: Mode) -> Config {
    let mut c = Config::with_voxel_size(0.02);
    c.map.max_blocks = MAX_BLOCKS;
    c.labels.keyframes.every_n_frames = 1;
    c.labels.sf_max_voxels = SF_MAX_VOXELS;
    c.supervoxel.max_surface_voxels = MAX_SURFACE_VOXELS;
    c.supervoxel.max_supervoxels = MAX_SUPERVOXELS;
    c.supervoxel.max_changed_voxels = MAX_CHANGED_VOXELS;
    c.supervoxel.max_working_voxels = MAX_WORKING_VOXELS;
    c.segment.mode = mode;
    c.segment.temporal_window = 3;
    c
}

/// Random SVConv weights over the ScanNet-20 classes (enough to exercise every stage).
fn model(weighting: LabelWeighting) -> Model {
    let mut w = ModelWeights::seeded(Architecture::paper(10, 20), 4);
    let ids = &svseg_core::labels::SCANNET20_NYU40;
    w.class_map_nyu40 = ids.iter().copied().cycle().take(20).collect();
    w.label_path = LabelPath {
        weighting,
        residual_alpha: 1.0,
    };
    Model::new(&w).unwrap()
}

/// Every supervoxel mode (the SVConv ones with a random model), and svconv with a model that
/// reads the Bayes posterior (its label fusion fills the Bayes arena too).
fn cases() -> Vec<(String, Config, Option<Model>)> {
    let mut cases: Vec<_> = Mode::ALL
        .into_iter()
        .filter(|m| m.cluster_method().is_some())
        .map(|mode| {
            let m = mode
                .needs_model()
                .then(|| model(LabelWeighting::FusionWeight));
            (mode.name().to_string(), config(mode), m)
        })
        .collect();
    let posterior = Some(model(LabelWeighting::Posterior));
    cases.push(("svconv posterior".into(), config(Mode::SvConv), posterior));
    cases
}

fn step(e: &mut Engine<Frozen>, s: &Shot) -> FrameReport {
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
    e.process(&frame, Some(&labels)).unwrap()
}

/// The capacity counters of a report, in [`COUNTERS`] order.
fn refusals(r: &FrameReport) -> [u64; 6] {
    [
        r.integration.refused_blocks,
        r.supervoxel.track.refused,
        r.supervoxel.cluster.refused_clusters,
        r.labels.refused,
        r.supervoxel.track.deferred,
        r.supervoxel.cluster.skipped_voxels,
    ]
    .map(u64::from)
}

const COUNTERS: [&str; 6] = [
    "refused blocks",
    "refused surface voxels",
    "refused supervoxels",
    "refused Bayes votes",
    "deferred changes",
    "deferred working voxels",
];
/// The first four count work refused by a full store (map, surface set, arena, Bayes arena):
/// what did not fit is seen again on every pass, so each pass must add to them. The per-frame
/// budgets (changes, working voxels) are exceeded only while the first views pour in.
const STORES: usize = 4;

/// What one soak of one mode measured.
struct Soak {
    /// Frames per second of `process` alone, over the whole run.
    fps: f64,
    /// (frame, VmRSS in KiB) after every `rss_every` frames.
    rss: Vec<(usize, u64)>,
    failures: Vec<String>,
}

/// Resident set size of this process, KiB (`VmRSS` of /proc/self/status).
fn rss_kib() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find_map(|l| l.strip_prefix("VmRSS:"));
    let kib = line.and_then(|l| l.trim().strip_suffix("kB"));
    kib.unwrap().trim().parse().unwrap()
}

/// Runs `frames` frames of the loop through one engine and checks it (see the module doc).
///
/// "No committed label lost", precisely: after every frame, every voxel that carried a
/// committed label (`Voxel::output_label != 0`) at the end of any earlier frame still has a
/// label (`Engine::voxel_label != 0`). A later commit may change it to another class; it must
/// never read unlabelled, whatever was refused (a supervoxel dissolved and not formed again,
/// a voxel that left the surface, votes the Bayes arena refused). Voxels are identified by
/// arena position: blocks are never moved or freed.
fn soak(
    name: &str,
    config: Config,
    model: Option<Model>,
    shots: &[Shot],
    frames: usize,
    rss_every: usize,
) -> Soak {
    const NEVER: u8 = u8::MAX;
    let bayes_capacity = config.labels.sf_max_voxels as usize;
    let mut e = Engine::new(config, model, Frozen).unwrap();
    let bayes = e.semantic().is_some();
    // Filled with a non-zero byte so its pages are resident before RSS is first read.
    let mut seen = vec![NEVER; MAX_BLOCKS as usize * VOXELS_PER_BLOCK];
    let mut failures = Vec::new();
    let mut fail = |f: String| {
        if failures.len() < 20 {
            failures.push(format!("{name}: {f}"));
        }
    };
    let (mut totals, mut pass) = ([0u64; 6], [0u64; 6]);
    let (mut allocs, mut busy, mut rss) = (0, Duration::ZERO, Vec::new());
    let (mut committed, mut committed_outside) = (0, 0);
    for i in 0..frames {
        let before = allocations();
        let t = Instant::now();
        let r = step(&mut e, &shots[shot_of(i)]);
        busy += t.elapsed();
        if i >= WARM_UP {
            allocs += allocations() - before;
        }

        let over = [
            (r.map_blocks, MAX_BLOCKS),
            (r.surface_voxels, MAX_SURFACE_VOXELS),
            (r.supervoxels, MAX_SUPERVOXELS),
        ];
        let bayes_len = e.semantic().map_or(0, |s| s.len());
        if over.iter().any(|(n, cap)| n > cap) || bayes_len > bayes_capacity {
            fail(format!(
                "frame {i}: over capacity {over:?}, Bayes {bayes_len}"
            ));
        }
        if r.integration.refused_blocks > 0 && r.map_blocks != MAX_BLOCKS {
            fail(format!("frame {i}: blocks refused with room left"));
        }
        let refused = refusals(&r);
        for c in 0..6 {
            totals[c] += refused[c];
            pass[c] += refused[c];
        }
        if i == WARM_UP - 1 {
            for (c, name) in COUNTERS.iter().enumerate() {
                if totals[c] == 0 && (c != 3 || bayes) {
                    fail(format!(
                        "no {name} in the warm-up: the capacity did not fill"
                    ));
                }
            }
        }
        if (i + 1) % PASS == 0 {
            if i >= WARM_UP {
                for (c, name) in COUNTERS[..STORES].iter().enumerate() {
                    if pass[c] == 0 && (c != 3 || bayes) {
                        fail(format!("pass ending at frame {i}: no {name} counted"));
                    }
                }
            }
            pass = [0; 6];
        }

        let (mut lost, mut first_lost) = (0, None);
        (committed, committed_outside) = (0, 0);
        let voxels = e.map().blocks().iter().flat_map(|b| b.voxels.iter());
        for (at, (v, seen)) in voxels.zip(seen.iter_mut()).enumerate() {
            if *seen != NEVER && e.voxel_label(v) == 0 {
                lost += 1;
                first_lost.get_or_insert((at, *seen));
            }
            if v.output_label != 0 {
                *seen = v.output_label;
                committed += 1;
                committed_outside += usize::from(v.supervoxel == 0);
            }
        }
        if let Some((at, was)) = first_lost {
            let block = e.map().block_coord((at / VOXELS_PER_BLOCK) as u32);
            let local = at % VOXELS_PER_BLOCK;
            fail(format!(
                "frame {i}: {lost} committed labels lost (first: block {block:?} voxel {local}, was {was})"
            ));
        }

        if rss_every > 0 && (i + 1) % rss_every == 0 {
            rss.push((i + 1, rss_kib()));
        }
    }
    if allocs != 0 {
        fail(format!("{allocs} allocations after warm-up"));
    }
    // Committed voxels outside any supervoxel are those whose label survived a refusal (their
    // supervoxel dissolved and not formed again) or that left the surface.
    if committed < 10_000 || committed_outside == 0 {
        fail(format!(
            "{committed} committed voxels, {committed_outside} outside a supervoxel"
        ));
    }
    eprintln!(
        "{name}: {frames} frames, {:.1} frames/s; refused/deferred {:?}; committed {committed} \
         voxels ({committed_outside} outside a supervoxel)",
        frames as f64 / busy.as_secs_f64(),
        COUNTERS.iter().zip(totals).collect::<Vec<_>>(),
    );
    Soak {
        fps: frames as f64 / busy.as_secs_f64(),
        rss,
        failures,
    }
}

/// Runs every case on a counted 2-thread pool (see `counting_alloc`) and asserts no failures.
fn soak_every_mode(frames: usize, rss_every: usize) -> Vec<(String, Soak)> {
    let _guard = serial();
    let shots = room::shots(SHOTS);
    let pool = counted_pool(2);
    let results: Vec<_> = cases()
        .into_iter()
        .map(|(name, c, m)| {
            let s = pool.install(|| soak(&name, c, m, &shots, frames, rss_every));
            (name, s)
        })
        .collect();
    let failures: Vec<_> = results.iter().flat_map(|(_, s)| &s.failures).collect();
    assert!(failures.is_empty(), "{failures:#?}");
    results
}

#[test]
fn every_supervoxel_mode_soaks_600_frames_at_full_capacity() {
    soak_every_mode(600, 0);
}

/// The full soak, with resident memory every 1000 frames: flat after a warm-up of 1000 frames
/// (the capacities are full by frame 118; what grows until then is pages of the preallocated
/// stores touched for the first time).
#[test]
#[ignore = "10 000 frames per mode, about 20 minutes in release on 2 cores"]
fn every_supervoxel_mode_soaks_10_000_frames_with_flat_resident_memory() {
    let results = soak_every_mode(10_000, 1000);
    eprintln!("| mode | RSS at 1000 (MiB) | RSS at 10 000 (MiB) | frames/s |");
    eprintln!("|---|---|---|---|");
    let mut growing = Vec::new();
    for (name, s) in &results {
        let mib = |kib: u64| kib as f64 / 1024.0;
        let (warm, last) = (s.rss[0].1, s.rss[s.rss.len() - 1].1);
        eprintln!(
            "| {name} | {:.1} | {:.1} | {:.0} |",
            mib(warm),
            mib(last),
            s.fps
        );
        eprintln!("  {name}: RSS (frame, KiB) {:?}", s.rss);
        let peak = s.rss.iter().map(|&(_, kib)| kib).max().unwrap();
        if peak > warm + 1024 {
            growing.push(format!("{name}: {warm} KiB at 1000, peak {peak} KiB"));
        }
    }
    assert!(growing.is_empty(), "RSS grew after warm-up: {growing:?}");
}
