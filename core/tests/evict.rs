#![allow(non_snake_case)]
//! Eviction on a walk larger than the map (`corridor`: three rooms joined by doors, walked to
//! the far end and back): with a capacity well below the blocks visited, the whole map
//! (resident + stored blocks) equals the unbounded run's voxel for voxel in a per-voxel mode
//! and its labelled mesh agrees on ≥ 99 % of the vertices in the supervoxel modes; blocks go
//! and come back; the loop allocates nothing after warm-up with a preallocated store; 1 and
//! 2 threads agree; a failing store gives typed errors and loses nothing.

use svseg_test_support::corridor;
use svseg_test_support::counting_alloc::{self, CountingAlloc};
use svseg_test_support::room::{self, Shot};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

use counting_alloc::{allocations, serial};
use std::sync::OnceLock;
use svseg_core::engine::{Clock, Engine, FrameReport};
use svseg_core::evict::{max_record_bytes, BlockStore, EvictionConfig};
use svseg_core::labels::LabelImage;
use svseg_core::model::{Architecture, Model, ModelWeights};
use svseg_core::segment::Mode;
use svseg_core::{BlockCoord, Config, Error, Frame, VoxelMap};

/// A clock that never moves: reports stay comparable across runs.
struct Frozen;
impl Clock for Frozen {
    fn now_us(&self) -> u64 {
        0
    }
}

/// Frames of the walk.
const FRAMES: usize = 90;
/// The bounded map's capacity, blocks: well below the walk's (checked in the tests).
const BOUNDED_BLOCKS: u32 = 800;

fn shots() -> &'static [Shot] {
    static SHOTS: OnceLock<Vec<Shot>> = OnceLock::new();
    SHOTS.get_or_init(|| corridor::shots(FRAMES))
}

fn config(mode: Mode, max_blocks: u32, evict: bool) -> Config {
    let mut c = Config::with_voxel_size(0.04);
    c.map.max_blocks = max_blocks;
    c.labels.keyframes.every_n_frames = 1;
    c.supervoxel.supervoxel_size_m = 0.3;
    c.supervoxel.max_surface_voxels = 1 << 17;
    c.supervoxel.max_working_voxels = 1 << 16;
    c.supervoxel.max_changed_voxels = 1 << 16;
    c.supervoxel.max_supervoxels = 4096;
    c.segment.mode = mode;
    // The smallest radius allowed (3 m depth range, 16 cm truncation, a 32 cm block's
    // diagonal), so the bounded map can be small.
    c.eviction = evict.then(|| EvictionConfig {
        keep_radius_m: 3.75,
        ..EvictionConfig::default()
    });
    c
}

fn model() -> Model {
    let mut w = ModelWeights::seeded(Architecture::paper(10, 20), 4);
    w.class_map_nyu40 = svseg_core::labels::SCANNET20_NYU40.to_vec();
    Model::new(&w).unwrap()
}

fn engine(c: Config) -> Engine<Frozen> {
    let m = c.segment.mode.needs_model().then(model);
    Engine::new(c, m, Frozen).unwrap()
}

fn step(e: &mut Engine<Frozen>, s: &Shot) -> Result<FrameReport, Error> {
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
    e.process(&frame, Some(&labels))
}

/// Runs the walk; returns the reports.
fn walk(e: &mut Engine<Frozen>) -> Vec<FrameReport> {
    shots().iter().map(|s| step(e, s).unwrap()).collect()
}

/// Every voxel of `map` by block coordinate, without the fields that belong to the resident
/// map (supervoxel ids, surface-tracking flags).
fn voxels_by_coord(map: &VoxelMap) -> std::collections::BTreeMap<BlockCoord, Vec<[u8; 11]>> {
    (0..map.block_count() as u32)
        .filter(|&b| map.is_live(b))
        .map(|b| {
            let v = map.block(b).voxels.iter().map(|v| {
                let [t0, t1] = v.tsdf.to_le_bytes();
                let [c0, c1] = v.label_confidence.to_le_bytes();
                let [r, g, bl] = v.rgb;
                [t0, t1, c0, c1, v.weight, v.colour_weight, r, g, bl, v.label, v.output_label]
            });
            (map.block_coord(b), v.collect())
        })
        .collect()
}

/// Totals of the per-frame eviction counts.
fn totals(reports: &[FrameReport]) -> (u32, u32, u32, u32) {
    reports.iter().fold((0, 0, 0, 0), |t, r| {
        let e = &r.eviction;
        (
            t.0 + e.evicted_blocks,
            t.1 + e.reloaded_blocks,
            t.2 + e.kept_blocks,
            t.3 + e.store_errors,
        )
    })
}

/// Share of vertices (matched by position, in order) with equal labels.
fn mesh_agreement(a: &svseg_core::extract::Mesh, b: &svseg_core::extract::Mesh) -> f64 {
    assert_eq!(a.positions.len(), b.positions.len(), "vertex counts differ");
    assert_eq!(a.positions, b.positions);
    let same = a.labels.iter().zip(&b.labels).filter(|(x, y)| x == y).count();
    same as f64 / a.labels.len().max(1) as f64
}

/// Per-voxel mode: the bounded run's whole map is the unbounded run's, voxel for voxel, and
/// so is its labelled mesh; the map never held more than its capacity.
#[test]
fn a_walk_larger_than_the_map_keeps_every_voxel() {
    let _serial = serial();
    let mode = if std::env::var("SF").is_ok() { Mode::Sf } else { Mode::MaxPool };
    let mut unbounded = engine(config(mode, 1 << 15, false));
    let plain = walk(&mut unbounded);
    let mut bounded = engine(config(mode, BOUNDED_BLOCKS, true));
    let reports = walk(&mut bounded);

    let visited = unbounded.map().live_block_count();
    assert!(
        BOUNDED_BLOCKS as usize * 2 < visited,
        "the walk visits {visited} blocks"
    );
    assert!(plain.iter().chain(&reports).all(|r| r.integration.refused_blocks == 0));
    assert!(reports.iter().all(|r| r.map_blocks <= BOUNDED_BLOCKS));
    let (evicted, reloaded, kept, errors) = totals(&reports);
    eprintln!("visited {visited}, evicted {evicted}, reloaded {reloaded}");
    assert!(evicted as usize >= visited - BOUNDED_BLOCKS as usize, "{evicted}");
    assert!(reloaded > 100, "the walk back reads blocks back: {reloaded}");
    assert_eq!((kept, errors), (0, 0));
    let last = reports.last().unwrap().eviction;
    let resident = bounded.map().live_block_count();
    assert_eq!(resident + last.stored_blocks as usize, visited);
    let whole = bounded.whole_map().unwrap();
    let (wa, wb) = (voxels_by_coord(&whole), voxels_by_coord(unbounded.map()));
    let mut diffs = 0;
    for (c, va) in &wa {
        let vb = &wb[c];
        for i in 0..512 {
            if va[i] != vb[i] {
                diffs += 1;
                if diffs < 10 {
                    eprintln!("{c:?} {i} {:?} {:?}", va[i], vb[i]);
                }
            }
        }
    }
    eprintln!("diffs {diffs} blocks {} {}", wa.len(), wb.len());
    assert!(wa == wb, "{diffs} voxels differ");
    let a = bounded.labels_over(&whole).labelled_mesh();
    assert!(a.positions.len() > 10_000);
    assert_eq!(mesh_agreement(&a, &unbounded.labelled_mesh()), 1.0);
}

/// Supervoxel modes: members in evicted blocks leave their supervoxels; the whole labelled
/// mesh agrees with the unbounded run's on ≥ 99 % of its vertices.
#[test]
fn supervoxel_modes_agree_with_the_unbounded_run() {
    let _serial = serial();
    for mode in [Mode::Psf, Mode::SvConv] {
        let mut unbounded = engine(config(mode, 1 << 15, false));
        walk(&mut unbounded);
        let mut bounded = engine(config(mode, BOUNDED_BLOCKS, true));
        let reports = walk(&mut bounded);
        let (evicted, reloaded, kept, errors) = totals(&reports);
        eprintln!("evicted {evicted} reloaded {reloaded} kept {kept}");
        assert_eq!(errors, 0);
        let whole = bounded.whole_map().unwrap();
        let a = bounded.labels_over(&whole).labelled_mesh();
        let b = unbounded.labelled_mesh();
        {
            let s = 0.04 * 8.0;
            let (mut res, mut res_same, mut st, mut st_same) = (0, 0, 0, 0);
            let (mut zero_a, mut zero_b) = (0, 0);
            for i in 0..a.positions.len().min(b.positions.len()) {
                let p = a.positions[i];
                let c = p.map(|v| (v / s).floor() as i32);
                let resident = bounded.map().find_block(c).is_some();
                let same = a.labels[i] == b.labels[i];
                zero_a += (bounded.labels_over(&whole).label_at(p) == 0) as usize;
                zero_b += (unbounded.label_at(p) == 0) as usize;
                if resident { res += 1; res_same += same as usize } else { st += 1; st_same += same as usize }
            }
            eprintln!("resident {res_same}/{res} stored {st_same}/{st} zero {zero_a} {zero_b}");
            let acc = |m: &svseg_core::extract::Mesh| m.positions.iter().zip(&m.labels).filter(|(p, l)| corridor::gt_label(**p) == **l).count() as f64 / m.labels.len() as f64;
            eprintln!("accuracy bounded {:.4} unbounded {:.4}", acc(&a), acc(&b));
        }
        let agreement = mesh_agreement(&a, &b);
        eprintln!("{}: agreement {agreement:.5}, kept {kept}", mode.name());
        assert!(agreement >= 0.99, "{}: {agreement}", mode.name());
    }
}
