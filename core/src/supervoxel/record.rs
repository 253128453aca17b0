//! Stage 3's recording: a block scan's changes written into the surface set, the change list
//! and the report. The block scan (`scan.rs`) finds each block's changes in parallel; they are
//! recorded in parallel too, each block's entries and new slots placed by prefix sums over the
//! chunk's scans, so the slots and order are the serial ones whatever the thread count. A chunk
//! that would overflow the change buffer or the surface set is recorded serially, block after
//! block, by `track.rs`'s overflow policy.

use super::scan::{BlockScan, ScanChange, CHUNK, UNTRACKED};
use super::surface::{SurfaceSet, LIVE};
use super::track::{Change, ChangeKind, TrackReport};
use crate::cpu::PREFETCH_AHEAD;
use crate::map::VoxelMap;
use crate::par;
use alloc::vec::Vec;

/// A [`Change`] about to be overwritten.
const PLACEHOLDER: Change = Change {
    slot: 0,
    kind: ChangeKind::New,
    old_supervoxel: 0,
    tsdf: 0,
    rgb: [0; 3],
    label: 0,
};

/// [`record_block`] for every block of `chunk` (distinct, or beyond the map) at once, the
/// per-voxel part in parallel, when the chunk's changes fit the buffer and its new voxels the
/// surface set; false (and nothing done) otherwise, for the serial path's overflow policies.
/// Each block's changes and new slots are known from its scan, so block `i` writes changes
/// from `starts[i][0]` on and takes the free slots the serial path would pop from
/// `starts[i][1]` on: the same slots and the same order. A tracked voxel's slot is live
/// (removal clears the voxel's table entry), so every change is recorded. The counts and the
/// removed voxels' `supervoxel` resets follow serially.
pub(super) fn record_in_parallel(
    changes: &mut Vec<Change>,
    map: &mut VoxelMap,
    chunk: &[u32],
    scans: &[BlockScan],
    surface: &mut SurfaceSet,
    report: &mut TrackReport,
) -> bool {
    let blocks = map.block_count();
    let (starts, [recorded, inserts]) = chunk_starts(chunk, scans, blocks);
    let base = changes.len();
    let (free, writer) = surface.parallel_inserts();
    if base + recorded as usize > changes.capacity() || inserts as usize > free.len() {
        return false;
    }
    changes.resize(base + recorded as usize, PLACEHOLDER);
    let out = par::Disjoint::new(&mut changes[base..]);
    let map_read: &VoxelMap = map;
    par::for_each_index(chunk.len(), 4, &|i| {
        let b = chunk[i];
        if b as usize >= blocks {
            return;
        }
        let coord = map_read.block_coord(b);
        let [first, mut taken] = starts[i];
        let scanned = scans[i].changes();
        // SAFETY: the blocks' ranges of changes are consecutive (prefix sums), and the
        // chunk's blocks are distinct (repeats in `touched` were dropped), so the range and
        // the block's entries are this task's alone.
        let (recorded, mut block) = unsafe {
            (
                out.range_mut(first as usize..first as usize + scanned.len()),
                writer.block(b),
            )
        };
        for (j, (change, entry)) in scanned.iter().zip(recorded).enumerate() {
            if let Some(later) = scanned.get(j + PREFETCH_AHEAD) {
                writer.prefetch_slot(later.slot);
            }
            let (slot, new_in) = match change.slot {
                UNTRACKED => {
                    // The k-th insert of the chunk pops the k-th slot from the list's end.
                    let at = free.len() - 1 - taken as usize;
                    taken += 1;
                    if let Some(&ahead) = at.checked_sub(PREFETCH_AHEAD).map(|a| &free[a]) {
                        writer.prefetch_slot(ahead);
                    }
                    (free[at], Some(coord))
                }
                s => (s, None),
            };
            let removed = change.kind == ChangeKind::Removed;
            // SAFETY: `slot` is a free slot from this task's share of the list (the slots the
            // serial path would pop for this block), or the slot of one of its block's
            // voxels, each changed once.
            unsafe {
                block.record_change(slot, change.local as usize, new_in, change.normal, removed)
            };
            *entry = recorded_change(slot, change);
        }
    });
    surface.commit_inserts(inserts as usize);
    count_chunk(map, chunk, scans, report);
    true
}

/// Per block of the chunk, its first change and its first insert (prefix sums over the
/// scans); with the chunk's totals.
fn chunk_starts(
    chunk: &[u32],
    scans: &[BlockScan],
    blocks: usize,
) -> ([[u32; 2]; CHUNK], [u32; 2]) {
    let [mut recorded, mut inserts] = [0u32; 2];
    let mut starts = [[0u32; 2]; CHUNK];
    for ((&b, scan), start) in chunk.iter().zip(scans).zip(starts.iter_mut()) {
        *start = [recorded, inserts];
        if (b as usize) < blocks {
            recorded += scan.changes().len() as u32;
            inserts += scan.untracked;
        }
    }
    (starts, [recorded, inserts])
}

/// The serial tail of a recorded chunk: its counts into `report`, and removed voxels leave
/// their supervoxel in the map.
fn count_chunk(map: &mut VoxelMap, chunk: &[u32], scans: &[BlockScan], report: &mut TrackReport) {
    let blocks = map.block_count();
    for (&b, scan) in chunk.iter().zip(scans) {
        if (b as usize) >= blocks {
            continue;
        }
        report.on_surface += scan.on_surface;
        for change in scan.changes() {
            count_change(report, change);
            if change.kind == ChangeKind::Removed {
                map.block_mut_keep_masks(b).voxels[change.local as usize].supervoxel = 0;
            }
        }
    }
}

/// The change recorded for scanned `change` of the voxel in `slot`.
fn recorded_change(slot: u32, change: &ScanChange) -> Change {
    Change {
        slot,
        kind: change.kind,
        old_supervoxel: change.old_supervoxel,
        tsdf: change.tsdf,
        rgb: change.rgb,
        label: change.label,
    }
}

/// Counts a recorded change by what fired.
fn count_change(report: &mut TrackReport, change: &ScanChange) {
    match change.kind {
        ChangeKind::Geometry if change.normal_moved => report.normal_moved += 1,
        ChangeKind::Geometry => report.sdf_moved += 1,
        ChangeKind::Colour => report.colour_moved += 1,
        ChangeKind::Label => report.relabelled += 1,
        _ => {}
    }
}

/// The serial recording of `SurfaceTracker::track_surface`, for a chunk that would overflow
/// (see [`record_in_parallel`]), for block `b`: records the changes of
/// its scan in index order, with the current normals of the changed voxels. Unchanged voxels
/// keep the normal of their last recorded change: only changed voxels are clustered or
/// snapshotted, so nothing reads a newer one.
pub(super) fn record_block(
    changes: &mut Vec<Change>,
    map: &mut VoxelMap,
    b: u32,
    scan: &BlockScan,
    surface: &mut SurfaceSet,
    report: &mut TrackReport,
) {
    let cap = changes.capacity();
    let coord = map.block_coord(b);
    report.on_surface += scan.on_surface;
    let scanned = scan.changes();
    for (i, change) in scanned.iter().enumerate() {
        if let Some(later) = scanned.get(i + PREFETCH_AHEAD) {
            surface.prefetch_slot(later.slot);
        }
        let (local, kind, cube) = (change.local as usize, change.kind, change.normal);
        let slot = Some(change.slot).filter(|&s| s != UNTRACKED);
        if let (Some(n), Some(s)) = (cube, slot) {
            surface.set_normal(s, n);
        }
        if changes.len() >= cap {
            report.deferred += 1;
            continue;
        }
        let slot = match slot {
            Some(s) => s,
            None => match surface.insert(b, coord, local) {
                Some(s) => {
                    if let Some(n) = cube {
                        surface.set_normal(s, n);
                    }
                    s
                }
                None => {
                    report.refused += 1;
                    continue;
                }
            },
        };
        if kind == ChangeKind::Removed {
            // Removal clears the voxel's table entry, so a tracked slot is live.
            debug_assert_eq!(surface.status(slot), LIVE);
            surface.mark_removed(slot);
            map.block_mut_keep_masks(b).voxels[local].supervoxel = 0;
        }
        count_change(report, change);
        changes.push(recorded_change(slot, change));
    }
}
