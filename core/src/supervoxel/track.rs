//! Stage 3, `track_surface`: which voxels of the touched blocks lie on the surface, their
//! normals, and which of them changed since they were last clustered.
//!
//! A voxel `v` is on the surface when the marching-cubes cube with corners `v + {0,1}³` has all
//! eight corners observed and a zero crossing (cube index neither 0 nor 255, i.e.
//! `edgeTable[index] != 0`), as SVNet's `pointOnSurface`. The normal is the TSDF gradient by
//! central differences at the cube centre (mean of the four parallel edge differences per axis),
//! so it needs no voxel outside the cube. Simplification: only voxels of touched blocks are
//! examined, although a cube reaches one voxel into the +x/+y/+z neighbour blocks; integration
//! touches whole ray segments, so those neighbours are almost always touched too.
//!
//! Staggered drift test: a block's tracked voxels that are still candidates (on the surface by
//! the bit masks) get their normal and change test only on every `drift_test_period_scans`-th
//! scan of the block, each block counting its own scans from a start staggered by its index,
//! so a frame tests about one block in that many; the others visit only the voxels that
//! arrived (candidate, untracked) or left (tracked, no longer a candidate). A block edited since
//! its last scan (`VoxelMap::block_edits`: a voxel relabelled by label fusion, a public write
//! to it or to a +x/+y/+z neighbour its cubes reach into) is tested whatever its count, so
//! label changes are found on the next scan. Why: testing every tracked voxel is most of the
//! block scan at 1 cm, and what it finds there is integration's gradual drift; found up to
//! `period - 1` scans late, drift over several frames often counts as one change.
//! A tracked voxel still without a supervoxel (one the working set or the arena had no room
//! for, `cluster.rs`'s policies) is likewise found again at its block's next drift test.
//! Simplification: an untested tracked candidate is counted on the surface without its normal
//! (one whose gradient is exactly zero, a saddle, leaves at its next test).
//!
//! Recording (`record.rs`): each chunk of blocks is scanned (`scan.rs`) and recorded in
//! parallel, with the serial path's slots and order; a chunk that would overflow is recorded
//! serially by the policy below.
//!
//! Overflow policy: changes are recorded in block-scan order up to `max_changed_voxels`; further
//! changed voxels are counted as `deferred` and left as they are (new voxels untracked, moved
//! voxels with their old snapshot), so a later scan of their block finds them again (a moved or
//! relabelled voxel at the block's next drift test).

use super::record::{record_block, record_in_parallel};
use super::scan::{chunk_blocks, BlockScan, BlockScanner, CHUNK};
use super::surface::{SurfaceSet, NORMAL_SCALE};
use super::SupervoxelConfig;
use crate::error::Result;
use crate::map::{VoxelMap, TSDF_SCALE};
use crate::mem::{bytes, filled, reserved};
use alloc::vec::Vec;

/// Why a voxel is re-examined by clustering.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChangeKind {
    /// Newly on the surface, or on the surface without a supervoxel.
    New,
    /// Normal or SDF moved beyond the configured thresholds.
    Geometry,
    /// Colour moved beyond the threshold.
    Colour,
    /// Only the semantic label changed (statistics refresh, no re-clustering).
    Label,
    /// Left the surface; `Voxel::supervoxel` was reset to 0.
    Removed,
}

/// One recorded change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Change {
    /// Surface slot.
    pub slot: u32,
    /// Kind.
    pub kind: ChangeKind,
    /// `Voxel::supervoxel` before this frame (slot + 1, 0 = none).
    pub old_supervoxel: u32,
    /// The voxel's `tsdf`, `rgb` and `label` when tracked, which clustering takes for its new
    /// snapshot without reading the map again (the voxel has left the cache by then).
    pub tsdf: i16,
    /// See `tsdf`.
    pub rgb: [u8; 3],
    /// See `tsdf`.
    pub label: u8,
}

/// Counts of one tracking pass.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrackReport {
    /// On-surface voxels seen in the touched blocks (tracked ones not tested this scan by
    /// their bit-mask test alone, see the module doc).
    pub on_surface: u32,
    /// Changes recorded (all kinds).
    pub changed: u32,
    /// Changes beyond the buffer, left for a later frame (overflow policy).
    pub deferred: u32,
    /// New surface voxels refused because the surface set was full.
    pub refused: u32,
    /// Geometry changes whose normal turned past `normal_change_cos` (which threshold fires
    /// on a stream, for tuning).
    pub normal_moved: u32,
    /// Geometry changes by the SDF alone.
    pub sdf_moved: u32,
    /// Colour changes.
    pub colour_moved: u32,
    /// Label-only changes.
    pub relabelled: u32,
}

/// Reusable state: the bounded change buffer and the blocks' drift-test countdowns.
pub struct SurfaceTracker {
    changes: Vec<Change>,
    scanner: BlockScanner,
    /// Per block: scans left before its next drift test (0: the next scan tests).
    drift_countdown_scans: Vec<u8>,
    /// Per block: `VoxelMap::block_edits` at its last scan.
    edits_seen: Vec<u32>,
    /// `drift_test_period_scans` of the config the tracker was built with.
    period_scans: u8,
    /// Per block: the pass (by [`Self::pass_stamp`]) that last scanned it, to drop repeats.
    seen_in_pass: Vec<u32>,
    pass_stamp: u32,
}

impl SurfaceTracker {
    /// A tracker recording at most `config.max_changed_voxels` changes per frame, for a map of
    /// `map_capacity_blocks` blocks, testing for drift every `config.drift_test_period_scans`
    /// scans of a block (fixed here: later calls' configs do not change it).
    pub fn new(config: &SupervoxelConfig, map_capacity_blocks: usize) -> Result<Self> {
        let period_scans = config.drift_test_period_scans.max(1);
        let mut drift_countdown_scans = reserved(map_capacity_blocks)?;
        drift_countdown_scans
            .extend((0..map_capacity_blocks).map(|b| (b % period_scans as usize) as u8));
        Ok(SurfaceTracker {
            changes: reserved(config.max_changed_voxels as usize)?,
            scanner: BlockScanner::new(map_capacity_blocks)?,
            drift_countdown_scans,
            edits_seen: filled(map_capacity_blocks, 0)?,
            period_scans,
            seen_in_pass: filled(map_capacity_blocks, 0)?,
            pass_stamp: 0,
        })
    }

    /// Bytes [`SurfaceTracker::new`] allocates.
    pub fn memory_bytes(config: &SupervoxelConfig, map_capacity_blocks: usize) -> usize {
        bytes::<Change>(config.max_changed_voxels as usize)
            + bytes::<BlockScan>(chunk_blocks(map_capacity_blocks))
            + bytes::<u8>(map_capacity_blocks)
            + 2 * bytes::<u32>(map_capacity_blocks)
    }

    /// Starts a tracking pass for [`Self::first_in_pass`].
    fn next_pass(&mut self) {
        self.pass_stamp = self.pass_stamp.wrapping_add(1);
        if self.pass_stamp == 0 {
            self.seen_in_pass.iter_mut().for_each(|s| *s = 0);
            self.pass_stamp = 1;
        }
    }

    /// False when block `b` came earlier in this pass, or lies beyond the map capacity the
    /// tracker was built for.
    fn first_in_pass(&mut self, b: u32) -> bool {
        match self.seen_in_pass.get_mut(b as usize) {
            Some(seen) => core::mem::replace(seen, self.pass_stamp) != self.pass_stamp,
            None => false,
        }
    }

    /// Whether this scan of block `b` (which has had `edits` edits) tests its tracked voxels
    /// for drift; counts the scan down, edited or not, so the blocks stay staggered.
    fn drift_test_due(&mut self, b: u32, edits: u32) -> bool {
        let i = b as usize;
        let (Some(left), Some(seen)) = (
            self.drift_countdown_scans.get_mut(i),
            self.edits_seen.get_mut(i),
        ) else {
            return true;
        };
        let edited = core::mem::replace(seen, edits) != edits;
        let due = *left == 0;
        *left = if due {
            self.period_scans - 1
        } else {
            *left - 1
        };
        edited || due
    }

    /// The last frame's changes.
    pub fn changes(&self) -> &[Change] {
        &self.changes
    }

    /// Scans the `touched` blocks, each once however often listed (see the module doc for which
    /// voxels a scan tests); updates `surface` and records changes. Blocks beyond the map
    /// capacity the tracker or `surface` was built for are skipped (policy: they have no
    /// table entries to track their voxels in).
    pub fn track_surface(
        &mut self,
        map: &mut VoxelMap,
        touched: &[u32],
        surface: &mut SurfaceSet,
        config: &SupervoxelConfig,
    ) -> TrackReport {
        self.changes.clear();
        let mut report = TrackReport::default();
        // A block repeated in `touched` is scanned once: two scans in one chunk would both see
        // the state before the frame and record its changes twice.
        self.next_pass();
        for touched_chunk in touched.chunks(self.scanner.chunk_len()) {
            let mut chunk = [BEYOND_MAP; CHUNK];
            let mut drift_test = [false; CHUNK];
            for (i, &b) in touched_chunk.iter().enumerate() {
                if b as usize >= surface.map_blocks() || !self.first_in_pass(b) {
                    continue;
                }
                chunk[i] = b;
                // Indices beyond the map scan to empty records whatever this says.
                let edits = if (b as usize) < map.block_count() {
                    map.block_edits(b)
                } else {
                    0
                };
                drift_test[i] = self.drift_test_due(b, edits);
            }
            let chunk = &chunk[..touched_chunk.len()];
            let scans = self
                .scanner
                .scan_blocks(map, surface, chunk, &drift_test, config);
            let changes = &mut self.changes;
            if !record_in_parallel(changes, map, chunk, scans, surface, &mut report) {
                for (&b, scan) in chunk.iter().zip(scans) {
                    if (b as usize) < map.block_count() {
                        record_block(changes, map, b, scan, surface, &mut report);
                    }
                }
            }
        }
        report.changed = self.changes.len() as u32;
        report
    }
}

/// A block index beyond any map: scans to an empty record.
const BEYOND_MAP: u32 = u32::MAX;

/// Decides whether a tracked on-surface voxel changed since its snapshot; `turned`: its
/// normal turned past the threshold ([`normal_turned`], which the caller also reports).
pub(super) fn classify(
    voxel: &crate::map::Voxel,
    turned: bool,
    snap: &super::surface::Snapshot,
    config: &SupervoxelConfig,
) -> Option<ChangeKind> {
    if voxel.supervoxel == 0 {
        return Some(ChangeKind::New);
    }
    let dsdf = (voxel.tsdf as i32 - snap.tsdf as i32).unsigned_abs() as f32 / TSDF_SCALE;
    if turned || dsdf > config.sdf_change {
        return Some(ChangeKind::Geometry);
    }
    let dc: u16 = (0..3)
        .map(|i| voxel.rgb[i].abs_diff(snap.rgb[i]) as u16)
        .sum();
    if dc > config.colour_change {
        return Some(ChangeKind::Colour);
    }
    (voxel.label != snap.label).then_some(ChangeKind::Label)
}

/// True when unit normal `n` turned past the threshold from the snapshot's.
#[inline]
pub(super) fn normal_turned(
    n: [f32; 3],
    snap: &super::surface::Snapshot,
    config: &SupervoxelConfig,
) -> bool {
    let q = snap.normal_q;
    let cos = (n[0] * q[0] as f32 + n[1] * q[1] as f32 + n[2] * q[2] as f32) / NORMAL_SCALE;
    cos < config.normal_change_cos
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MapConfig;
    use crate::map::Block;
    use crate::supervoxel::surface::Snapshot;

    /// One 1 cm block holding the plane z = 3.5 voxels (free space above), μ = 4 voxels.
    fn plane_map() -> VoxelMap {
        planes_map(&[[0, 0, 0]])
    }

    /// [`plane_map`]'s block at each of `coords` (arena indices in that order).
    fn planes_map(coords: &[[i32; 3]]) -> VoxelMap {
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.01,
            max_blocks: 8,
        })
        .unwrap();
        for (b, &c) in coords.iter().enumerate() {
            map.find_or_allocate(c);
            for (i, v) in map.block_mut(b as u32).voxels.iter_mut().enumerate() {
                let z = Block::local_coords(i)[2] as f32;
                v.weight = 1;
                v.tsdf = libm::roundf((z - 3.5) / 4.0 * TSDF_SCALE) as i16;
                v.rgb = [100, 100, 100];
            }
        }
        map
    }

    /// Pretends clustering took a snapshot of every voxel of `changes` (plane normals), through
    /// `block_mut`: an edit of the map.
    fn snapshot_all(map: &mut VoxelMap, surface: &mut SurfaceSet, changes: &[Change]) {
        for c in changes {
            let (b, l) = surface.map_position(c.slot);
            let v = &mut map.block_mut(b).voxels[l];
            v.supervoxel = 1;
            *surface.snapshot_mut(c.slot) = Snapshot {
                normal_q: [0, 0, 32767],
                tsdf: v.tsdf,
                rgb: v.rgb,
                label: v.label,
            };
        }
    }

    #[test]
    fn drift_is_tested_every_period_scans_arrivals_and_departures_every_scan() {
        use ChangeKind::{Colour, New, Removed};
        let (x, y) = (Block::local_index(1, 1, 3), Block::local_index(3, 3, 4));
        for period in [1u8, 4] {
            let mut map = plane_map();
            let config = SupervoxelConfig {
                drift_test_period_scans: period,
                ..SupervoxelConfig::default()
            };
            let mut surface = SurfaceSet::new(1024, map.capacity()).unwrap();
            let mut tracker = SurfaceTracker::new(&config, map.capacity()).unwrap();
            let mut scan = |map: &mut VoxelMap, surface: &mut SurfaceSet| {
                let r = tracker.track_surface(map, &[0], surface, &config);
                let kinds: Vec<_> = tracker.changes().iter().map(|c| c.kind).collect();
                (r.on_surface, kinds, tracker.changes().to_vec())
            };
            let (_, kinds, new) = scan(&mut map, &mut surface);
            assert_eq!(kinds, [New; 49]);
            // Block 0 (counting down from 0) was due on the first scan and is due again on the
            // fifth; the second tests as the first after an edit (the snapshots), and finds
            // nothing.
            snapshot_all(&mut map, &mut surface, &new);
            assert_eq!(scan(&mut map, &mut surface).1, []);
            // Writes as integration's (no edit): a colour drift, and a voxel no longer observed
            // that removes the 4 cubes it is a corner of; then observed again, so they arrive.
            map.block_mut_keep_masks(0).voxels[x].rgb = [140, 100, 100];
            map.block_mut_keep_masks(0).voxels[y].weight = 0;
            let third = scan(&mut map, &mut surface);
            map.block_mut_keep_masks(0).voxels[y].weight = 1;
            let fourth = scan(&mut map, &mut surface);
            let fifth = scan(&mut map, &mut surface);
            let found = [third, fourth, fifth].map(|(on, kinds, _)| (on, kinds));
            // Nothing here renews snapshots or clusters, so each test finds the drift again and
            // the arrivals (tracked now, without a supervoxel) as new again.
            let again = [vec![Colour], vec![New; 4]].concat();
            let expected = match period {
                1 => [
                    (45, [vec![Colour], vec![Removed; 4]].concat()),
                    (49, again.clone()),
                    (49, again.clone()),
                ],
                _ => [
                    (45, vec![Removed; 4]),
                    (49, vec![New; 4]),
                    (49, again.clone()),
                ],
            };
            assert_eq!(found, expected, "period {period}");
            // An edit is tested on the next scan, whether or not its block is due (for period
            // 4 it is not).
            map.voxel_mut([5, 5, 3]).unwrap().rgb = [100, 140, 100];
            let edited = scan(&mut map, &mut surface).1;
            assert_eq!(edited, [again, vec![Colour]].concat(), "period {period}");
        }
    }

    #[test]
    fn each_scan_tests_a_quarter_of_the_blocks_in_turn() {
        let mut map = planes_map(&[[0, 0, 0], [2, 0, 0], [4, 0, 0], [6, 0, 0]]);
        let config = SupervoxelConfig::default();
        assert_eq!(config.drift_test_period_scans, 4);
        let mut surface = SurfaceSet::new(1024, map.capacity()).unwrap();
        let mut tracker = SurfaceTracker::new(&config, map.capacity()).unwrap();
        let blocks = [0, 1, 2, 3];
        tracker.track_surface(&mut map, &blocks, &mut surface, &config);
        assert_eq!(tracker.changes().len(), 4 * 49);
        snapshot_all(&mut map, &mut surface, tracker.changes());
        let r = tracker.track_surface(&mut map, &blocks, &mut surface, &config);
        assert_eq!(r.changed, 0);
        // The same drift in every block, as integration's (no edit).
        let x = Block::local_index(1, 1, 3);
        for b in blocks {
            map.block_mut_keep_masks(b).voxels[x].rgb = [140, 100, 100];
        }
        // Block b counts down from b: the first two scans were due for blocks 0 and 1, so the
        // next four are due for 2, 3, 0 and 1, one each.
        let tested: Vec<Vec<u32>> = (0..4)
            .map(|_| {
                tracker.track_surface(&mut map, &blocks, &mut surface, &config);
                let changes = tracker.changes().iter();
                changes.map(|c| surface.map_position(c.slot).0).collect()
            })
            .collect();
        assert_eq!(tested, [[2], [3], [0], [1]]);
    }

    #[test]
    fn plane_voxels_are_found_with_exact_normals_and_changes_are_classified() {
        let mut map = plane_map();
        let config = SupervoxelConfig::default();
        let mut surface = SurfaceSet::new(1024, map.capacity()).unwrap();
        let mut tracker = SurfaceTracker::new(&config, map.capacity()).unwrap();
        let r = tracker.track_surface(&mut map, &[0], &mut surface, &config);
        // Cubes at z = 3 cross the plane; x = 7 or y = 7 would need the missing +x/+y block.
        assert_eq!((r.on_surface, r.changed, r.deferred), (49, 49, 0));
        for c in tracker.changes() {
            assert_eq!(c.kind, ChangeKind::New);
            let v = surface.voxel_index(c.slot);
            assert!(v[0] < 7 && v[1] < 7 && v[2] == 3, "{v:?}");
            assert_eq!(surface.normal(c.slot), [0.0, 0.0, 1.0]);
        }
        snapshot_all(&mut map, &mut surface, tracker.changes());
        let r = tracker.track_surface(&mut map, &[0], &mut surface, &config);
        assert_eq!((r.on_surface, r.changed), (49, 0));
        // One colour change, one label change, and an unobserved voxel that removes 4 cubes.
        map.voxel_mut([1, 1, 3]).unwrap().rgb = [140, 100, 100];
        map.voxel_mut([5, 5, 3]).unwrap().label = 7;
        map.voxel_mut([3, 3, 4]).unwrap().weight = 0;
        let r = tracker.track_surface(&mut map, &[0], &mut surface, &config);
        let kinds: Vec<_> = tracker.changes().iter().map(|c| c.kind).collect();
        let count = |k| kinds.iter().filter(|&&x| x == k).count();
        assert_eq!((r.on_surface, r.changed), (45, 6));
        assert_eq!(count(ChangeKind::Colour), 1);
        assert_eq!(count(ChangeKind::Label), 1);
        assert_eq!(count(ChangeKind::Removed), 4);
        assert_eq!(
            map.voxel([2, 2, 3]).unwrap().supervoxel,
            0,
            "removed voxel leaves"
        );
    }

    #[test]
    fn a_full_change_buffer_defers_the_rest() {
        let mut map = plane_map();
        let mut config = SupervoxelConfig {
            max_changed_voxels: 10,
            ..SupervoxelConfig::default()
        };
        let mut surface = SurfaceSet::new(1024, map.capacity()).unwrap();
        let mut tracker = SurfaceTracker::new(&config, map.capacity()).unwrap();
        let r = tracker.track_surface(&mut map, &[0], &mut surface, &config);
        assert_eq!((r.changed, r.deferred), (10, 39));
        assert_eq!(surface.len(), 10, "deferred voxels are not tracked yet");
        let mut small = SurfaceSet::new(5, map.capacity()).unwrap();
        config.max_changed_voxels = 100;
        let mut tracker = SurfaceTracker::new(&config, map.capacity()).unwrap();
        let r = tracker.track_surface(&mut map, &[0], &mut small, &config);
        assert_eq!((r.changed, r.refused), (5, 44));
    }

    /// Changes, report, surface size, every changed slot's normal, every slot's status,
    /// map position and snapshot, and the map's content hash after one tracking pass.
    type Outcome = (
        Vec<Change>,
        TrackReport,
        usize,
        Vec<[f32; 3]>,
        Vec<(u8, (u32, usize), Snapshot)>,
        u64,
    );

    fn outcome(
        changes: &[Change],
        r: TrackReport,
        surface: &SurfaceSet,
        map: &VoxelMap,
    ) -> Outcome {
        let normals = changes.iter().map(|c| surface.normal(c.slot)).collect();
        let slots = (0..surface.capacity() as u32)
            .map(|s| {
                (
                    surface.status(s),
                    surface.map_position(s),
                    *surface.snapshot(s),
                )
            })
            .collect();
        (
            changes.to_vec(),
            r,
            surface.len(),
            normals,
            slots,
            map.content_hash(),
        )
    }

    /// Tracking `touched` the serial way: each block's scan recorded by `record_block`.
    fn track_serially(
        map: &mut VoxelMap,
        touched: &[u32],
        surface: &mut SurfaceSet,
        config: &SupervoxelConfig,
    ) -> Outcome {
        let mut scanner = BlockScanner::new(CHUNK).unwrap();
        let mut changes = Vec::with_capacity(config.max_changed_voxels as usize);
        let mut report = TrackReport::default();
        let scans = scanner.scan_blocks(map, surface, touched, &[true; CHUNK], config);
        for (&b, scan) in touched.iter().zip(scans) {
            record_block(&mut changes, map, b, scan, surface, &mut report);
        }
        report.changed = changes.len() as u32;
        outcome(&changes, report, surface, map)
    }

    /// A surface set whose free list hands out 7 low slots out of order first, as a used
    /// one would (inserted at block 4's last voxels, then released in a scrambled order).
    fn used_surface(map: &VoxelMap) -> SurfaceSet {
        let mut surface = SurfaceSet::new(4096, map.capacity()).unwrap();
        let slots: Vec<u32> = (0..7)
            .map(|i| surface.insert(4, [3, 0, 0], 511 - i).unwrap())
            .collect();
        for i in [3, 0, 6, 1, 5, 2, 4] {
            surface.mark_removed(slots[i]);
            surface.release(slots[i]);
        }
        surface
    }

    /// A removal, a colour change and a patch pushed below the surface (its SDF moves).
    fn edit(map: &mut VoxelMap) {
        map.voxel_mut([3, 3, 4]).unwrap().weight = 0;
        map.voxel_mut([9, 1, 3]).unwrap().rgb = [160, 100, 100];
        for x in 2..6 {
            map.voxel_mut([x, 9, 3]).unwrap().tsdf = (-3000 * (x - 1)) as i16;
        }
    }

    #[test]
    fn the_parallel_pass_records_what_the_serial_one_does_and_repeated_blocks_count_once() {
        let coords = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [3, 0, 0]];
        let touched = [0, 1, 2, 3, 4];
        // Period 1: every scan tests every tracked voxel, as `track_serially` does.
        let config = SupervoxelConfig {
            drift_test_period_scans: 1,
            ..SupervoxelConfig::default()
        };
        let run = |repeat: bool| -> [Outcome; 2] {
            let mut map = planes_map(&coords);
            let mut surface = used_surface(&map);
            let mut tracker = SurfaceTracker::new(&config, map.capacity()).unwrap();
            let mut frame = |map: &mut VoxelMap, surface: &mut SurfaceSet| -> Outcome {
                let t: Vec<u32> = match repeat {
                    // Repeats in the first chunk and, past 260 blocks beyond the map, in
                    // the second.
                    true => [&touched[..], &[3, 0, 3], &[100; 260], &[1, 4]].concat(),
                    false => touched.to_vec(),
                };
                let r = tracker.track_surface(map, &t, surface, &config);
                outcome(tracker.changes(), r, surface, map)
            };
            let first = frame(&mut map, &mut surface);
            snapshot_all(&mut map, &mut surface, &first.0);
            edit(&mut map);
            [first, frame(&mut map, &mut surface)]
        };
        let parallel = run(false);
        // The same two frames tracked serially.
        let mut map = planes_map(&coords);
        let mut surface = used_surface(&map);
        let first = track_serially(&mut map, &touched, &mut surface, &config);
        snapshot_all(&mut map, &mut surface, &first.0);
        edit(&mut map);
        let second = track_serially(&mut map, &touched, &mut surface, &config);
        assert_eq!(parallel, [first.clone(), second.clone()]);
        // The first new voxel took the slot released last.
        assert_eq!(first.0[0].slot, 4);
        assert!(first.1.changed > 150 && first.2 == first.1.changed as usize);
        let kinds = |k| second.0.iter().filter(|c| c.kind == k).count();
        assert!(kinds(ChangeKind::Removed) == 4 && kinds(ChangeKind::Colour) == 1);
        let moved = second.1.sdf_moved + second.1.normal_moved;
        assert!(kinds(ChangeKind::Geometry) == moved as usize && moved >= 2);
        // Repeated blocks: the same outcome as each block once.
        assert_eq!(run(true), parallel);
        // On one thread and on two.
        #[cfg(feature = "rayon")]
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            assert_eq!(pool.install(|| run(false)), parallel, "{threads} threads");
        }
    }
}
