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
use svseg_core::model::Model;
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
const FRAMES: usize = 60;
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

/// The shipped trained weights (`weights/svconv-default.svw`).
fn model() -> Model {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../weights/svconv-default.svw");
    Model::from_bytes(&std::fs::read(path).unwrap()).unwrap()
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
                [
                    t0,
                    t1,
                    c0,
                    c1,
                    v.weight,
                    v.colour_weight,
                    r,
                    g,
                    bl,
                    v.label,
                    v.output_label,
                ]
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
    let same = a
        .labels
        .iter()
        .zip(&b.labels)
        .filter(|(x, y)| x == y)
        .count();
    same as f64 / a.labels.len().max(1) as f64
}

/// Per-voxel modes (max-pooling; Bayes, whose side arena travels with the blocks): the
/// bounded run's whole map is the unbounded run's voxel for voxel, and so is its labelled
/// mesh; the map never holds more than its capacity.
#[test]
fn a_walk_larger_than_the_map_keeps_every_voxel() {
    let _serial = serial();
    for mode in [Mode::MaxPool, Mode::Sf] {
        let mut unbounded = engine(config(mode, 1 << 15, false));
        let plain = walk(&mut unbounded);
        let mut bounded = engine(config(mode, BOUNDED_BLOCKS, true));
        let reports = walk(&mut bounded);
        let visited = unbounded.map().live_block_count();
        assert!(BOUNDED_BLOCKS as usize * 2 < visited, "{visited} blocks");
        assert!(plain
            .iter()
            .chain(&reports)
            .all(|r| r.integration.refused_blocks == 0));
        assert!(reports.iter().all(|r| r.map_blocks <= BOUNDED_BLOCKS));
        let (evicted, reloaded, kept, errors) = totals(&reports);
        assert!(
            evicted as usize >= visited - BOUNDED_BLOCKS as usize,
            "{evicted}"
        );
        assert!(
            reloaded > 300,
            "the walk back reads blocks back: {reloaded}"
        );
        assert_eq!((kept, errors), (0, 0));
        let stored = reports.last().unwrap().eviction.stored_blocks as usize;
        assert_eq!(bounded.map().live_block_count() + stored, visited);
        let whole = bounded.whole_map().unwrap();
        let (a, b) = (voxels_by_coord(&whole), voxels_by_coord(unbounded.map()));
        let differing = a.iter().filter(|(c, v)| b.get(*c) != Some(v)).count();
        assert!(
            a.len() == b.len() && differing == 0,
            "{}: {differing} blocks differ",
            mode.name()
        );
        let mesh = bounded.labels_over(&whole).labelled_mesh();
        assert!(mesh.positions.len() > 50_000);
        assert_eq!(mesh_agreement(&mesh, &unbounded.labelled_mesh()), 1.0);
    }
}

/// Accuracy of a labelled mesh against the corridor's boxes.
fn accuracy(m: &svseg_core::extract::Mesh) -> f64 {
    let right = m.positions.iter().zip(&m.labels);
    let right = right
        .filter(|(p, l)| corridor::gt_label(**p) == **l)
        .count();
    right as f64 / m.labels.len().max(1) as f64
}

/// Supervoxel modes: members in evicted blocks leave their supervoxels, which are re-formed
/// when the blocks come back; the whole labelled mesh agrees with the unbounded run's on
/// ≥ 99 % of its vertices (svconv with the shipped weights), and labels the boxes as well.
#[test]
fn supervoxel_modes_agree_with_the_unbounded_run() {
    let _serial = serial();
    for mode in [Mode::Psf, Mode::SvConv] {
        let mut unbounded = engine(config(mode, 1 << 15, false));
        walk(&mut unbounded);
        let mut bounded = engine(config(mode, BOUNDED_BLOCKS, true));
        let reports = walk(&mut bounded);
        let (evicted, reloaded, kept, errors) = totals(&reports);
        assert!(evicted > 1000 && reloaded > 300, "{evicted} {reloaded}");
        assert_eq!((kept, errors), (0, 0));
        let whole = bounded.whole_map().unwrap();
        let (a, b) = (
            bounded.labels_over(&whole).labelled_mesh(),
            unbounded.labelled_mesh(),
        );
        let agreement = mesh_agreement(&a, &b);
        let (acc_a, acc_b) = (accuracy(&a), accuracy(&b));
        eprintln!(
            "{}: agreement {agreement:.4}, accuracy {acc_a:.4} {acc_b:.4}",
            mode.name()
        );
        assert!(agreement >= 0.99, "{}: {agreement}", mode.name());
        assert!(
            acc_a > 0.9 && (acc_a - acc_b).abs() < 0.01,
            "{acc_a} {acc_b}"
        );
    }
}

/// A store with room for `blocks` records fixed up front, so that a test can tell the
/// engine's allocations from the store's.
struct SlabStore {
    bytes: Vec<u8>,
    index: Vec<(BlockCoord, usize, usize)>,
    free: Vec<usize>,
    record: usize,
}

impl SlabStore {
    fn new(blocks: usize, classes: usize) -> Self {
        let record = max_record_bytes(classes);
        SlabStore {
            bytes: vec![0; blocks * record],
            index: Vec::with_capacity(blocks),
            free: (0..blocks).rev().collect(),
            record,
        }
    }
}

impl BlockStore for SlabStore {
    fn put(&mut self, coord: BlockCoord, record: &[u8]) -> svseg_core::Result<()> {
        self.remove(coord)?;
        let slot = self.free.pop().ok_or(Error::Store("slab store full"))?;
        self.bytes[slot * self.record..][..record.len()].copy_from_slice(record);
        self.index.push((coord, slot, record.len()));
        Ok(())
    }

    fn get(&mut self, coord: BlockCoord, buf: &mut [u8]) -> svseg_core::Result<Option<usize>> {
        let Some(&(_, slot, n)) = self.index.iter().find(|e| e.0 == coord) else {
            return Ok(None);
        };
        buf[..n].copy_from_slice(&self.bytes[slot * self.record..][..n]);
        Ok(Some(n))
    }

    fn contains(&self, coord: BlockCoord) -> bool {
        self.index.iter().any(|e| e.0 == coord)
    }

    fn remove(&mut self, coord: BlockCoord) -> svseg_core::Result<()> {
        if let Some(i) = self.index.iter().position(|e| e.0 == coord) {
            self.free.push(self.index.swap_remove(i).1);
        }
        Ok(())
    }

    fn for_each_coord(&self, f: &mut dyn FnMut(BlockCoord)) {
        self.index.iter().for_each(|e| f(e.0));
    }

    fn len(&self) -> usize {
        self.index.len()
    }
}

/// With a store that allocates nothing itself, the loop allocates nothing after the first
/// frames, while it evicts and reloads, in a per-voxel mode and a supervoxel mode.
#[test]
fn eviction_allocates_nothing_after_warm_up() {
    let _serial = serial();
    for mode in [Mode::Sf, Mode::SvConv] {
        let (allocated, reports) = in_pool(|| {
            let mut e = engine(config(mode, BOUNDED_BLOCKS, true));
            let classes = e.semantic().map_or(0, |a| a.classes());
            e.set_block_store(Box::new(SlabStore::new(4000, classes)))
                .unwrap();
            let (warm, rest) = shots().split_at(3);
            for s in warm {
                step(&mut e, s).unwrap();
            }
            let mut reports = Vec::with_capacity(rest.len());
            let before = allocations();
            for s in rest {
                reports.push(step(&mut e, s).unwrap());
            }
            (allocations() - before, reports)
        });
        let (evicted, reloaded, _, errors) = totals(&reports);
        assert!(evicted > 1000 && reloaded > 300 && errors == 0);
        assert_eq!(allocated, 0, "{}: {allocated} allocations", mode.name());
    }
}

/// Runs `f` inside a 2-thread rayon pool when the `rayon` feature is on (calls from outside a
/// pool go through rayon's global injector queue, which allocates a block every 63 jobs).
fn in_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    #[cfg(feature = "rayon")]
    {
        counting_alloc::counted_pool(2).install(f)
    }
    #[cfg(not(feature = "rayon"))]
    f()
}

/// The same walk on 1 and 2 threads: the same reports and the same whole map.
#[cfg(feature = "rayon")]
#[test]
fn one_and_two_threads_evict_the_same_blocks() {
    let _serial = serial();
    let run = |threads: usize| {
        let pool = counting_alloc::counted_pool(threads);
        pool.install(|| {
            let mut e = engine(config(Mode::SvConv, BOUNDED_BLOCKS, true));
            let reports = walk(&mut e);
            (reports, e.whole_map().unwrap().content_hash())
        })
    };
    let (one, two) = (run(1), run(2));
    assert!(totals(&one.0).0 > 1000);
    assert!(one == two, "1 and 2 threads differ");
}

/// A store that fails: evictions that cannot be written keep their blocks in the map; a
/// record that cannot be read back stops the frame with a typed error and stays in the store;
/// an engine without eviction refuses a store and a bad setting is refused.
#[test]
fn store_failures_are_typed_and_lose_nothing() {
    let _serial = serial();
    struct Failing {
        inner: svseg_core::evict::MemoryStore,
        fail_puts: bool,
        corrupt_gets: bool,
    }
    impl BlockStore for Failing {
        fn put(&mut self, c: BlockCoord, r: &[u8]) -> svseg_core::Result<()> {
            match self.fail_puts {
                true => Err(Error::Store("disk full")),
                false => self.inner.put(c, r),
            }
        }
        fn get(&mut self, c: BlockCoord, b: &mut [u8]) -> svseg_core::Result<Option<usize>> {
            let n = self.inner.get(c, b)?;
            if let (Some(n), true) = (n, self.corrupt_gets) {
                b[n / 2] ^= 0xff;
                b[..n].iter_mut().take(4).for_each(|x| *x = 0xff);
            }
            Ok(n)
        }
        fn contains(&self, c: BlockCoord) -> bool {
            self.inner.contains(c)
        }
        fn remove(&mut self, c: BlockCoord) -> svseg_core::Result<()> {
            self.inner.remove(c)
        }
        fn for_each_coord(&self, f: &mut dyn FnMut(BlockCoord)) {
            self.inner.for_each_coord(f)
        }
        fn len(&self) -> usize {
            self.inner.len()
        }
    }
    // Writes fail: nothing is evicted, the map fills and then refuses as without eviction.
    let mut e = engine(config(Mode::MaxPool, BOUNDED_BLOCKS, true));
    let failing = Failing {
        inner: Default::default(),
        fail_puts: true,
        corrupt_gets: false,
    };
    e.set_block_store(Box::new(failing)).unwrap();
    let reports = walk(&mut e);
    let (evicted, _, _, errors) = totals(&reports);
    assert_eq!(evicted, 0);
    assert!(errors > 0);
    assert_eq!(e.map().live_block_count(), BOUNDED_BLOCKS as usize);
    // Reads fail on the walk back: a typed error, the record stays, the map loses nothing.
    let mut e = engine(config(Mode::MaxPool, BOUNDED_BLOCKS, true));
    let store = Failing {
        inner: Default::default(),
        fail_puts: false,
        corrupt_gets: true,
    };
    e.set_block_store(Box::new(store)).unwrap();
    let mut failed = None;
    for s in shots() {
        let (stored, before) = (e.block_store().unwrap().len(), voxels_by_coord(e.map()));
        match step(&mut e, s) {
            Ok(_) => {}
            Err(err) => {
                assert_eq!(e.block_store().unwrap().len(), stored);
                let after = voxels_by_coord(e.map());
                assert!(before.iter().all(|(c, v)| after.get(c) == Some(v)));
                failed = Some(err);
                break;
            }
        }
    }
    assert!(matches!(failed, Some(Error::Store(_))), "{failed:?}");
    assert!(e
        .set_block_store(Box::new(svseg_core::evict::MemoryStore::new()))
        .is_err());
    let mut plain = engine(config(Mode::MaxPool, BOUNDED_BLOCKS, false));
    let store = Box::new(svseg_core::evict::MemoryStore::new());
    assert!(matches!(
        plain.set_block_store(store),
        Err(Error::InvalidConfig(_))
    ));
    let mut c = config(Mode::MaxPool, BOUNDED_BLOCKS, true);
    c.eviction.as_mut().unwrap().keep_radius_m = 2.0;
    assert!(matches!(c.validate(), Err(Error::InvalidConfig(f)) if f.contains("keep_radius")));
    c.eviction.as_mut().unwrap().low_water = 0.9;
    assert!(Engine::new(c, None, Frozen).is_err());
}
