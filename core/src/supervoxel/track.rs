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
//! Overflow policy: changes are recorded in block-scan order up to `max_changed_voxels`; further
//! changed voxels are counted as `deferred` and left as they are (new voxels untracked, moved
//! voxels with their old snapshot), so the next frame that touches their block finds them again.

use super::surface::{SurfaceSet, LIVE};
use super::SupervoxelConfig;
use crate::map::{Block, VoxelMap, BLOCK_SIDE, TSDF_SCALE, VOXELS_PER_BLOCK};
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
}

/// Counts of one tracking pass.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrackReport {
    /// On-surface voxels seen in the touched blocks.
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

/// Reusable state: the bounded change buffer.
pub struct SurfaceTracker {
    changes: Vec<Change>,
}

impl SurfaceTracker {
    /// A tracker recording at most `capacity` changes per frame.
    pub fn new(capacity: usize) -> Self {
        SurfaceTracker {
            changes: Vec::with_capacity(capacity),
        }
    }

    /// The last frame's changes.
    pub fn changes(&self) -> &[Change] {
        &self.changes
    }

    /// Scans every voxel of `touched` blocks; updates `surface` and records changes.
    pub fn track_surface(
        &mut self,
        map: &mut VoxelMap,
        touched: &[u32],
        surface: &mut SurfaceSet,
        config: &SupervoxelConfig,
    ) -> TrackReport {
        self.changes.clear();
        let mut report = TrackReport::default();
        let cap = self.changes.capacity();
        for &b in touched {
            if b as usize >= map.block_count() {
                continue;
            }
            let coord = map.block_coord(b);
            let mut corner_blocks = [None; 8];
            for (k, cb) in corner_blocks.iter_mut().enumerate() {
                let d = [(k & 1) as i32, ((k >> 1) & 1) as i32, ((k >> 2) & 1) as i32];
                *cb = map.find_block([coord[0] + d[0], coord[1] + d[1], coord[2] + d[2]]);
            }
            let candidates = candidate_rows(map, &corner_blocks);
            for local in 0..VOXELS_PER_BLOCK {
                let slot = surface.slot_at(b, local);
                let candidate = candidates[local / BLOCK_SIDE] >> (local % BLOCK_SIDE) & 1 != 0;
                if !candidate && slot.is_none() {
                    continue;
                }
                let cube = candidate
                    .then(|| surface_cube(map, &corner_blocks, local))
                    .flatten();
                let voxel = map.block(b).voxels[local];
                let change = match (cube, slot) {
                    (None, None) => None,
                    (Some(_), None) => Some((ChangeKind::New, None)),
                    (None, Some(s)) => Some((ChangeKind::Removed, Some(s))),
                    (Some(n), Some(s)) => {
                        surface.set_normal(s, n);
                        let snap = &surface.snapshot[s as usize];
                        classify(&voxel, n, snap, config).map(|k| (k, Some(s)))
                    }
                };
                if cube.is_some() {
                    report.on_surface += 1;
                }
                let Some((kind, slot)) = change else { continue };
                if self.changes.len() >= cap {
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
                    if surface.status(slot) != LIVE {
                        continue;
                    }
                    surface.mark_removed(slot);
                    map.block_mut(b).voxels[local].supervoxel = 0;
                }
                match kind {
                    ChangeKind::Geometry
                        if cube.is_some_and(|n| {
                            normal_turned(n, &surface.snapshot[slot as usize], config)
                        }) =>
                    {
                        report.normal_moved += 1
                    }
                    ChangeKind::Geometry => report.sdf_moved += 1,
                    ChangeKind::Colour => report.colour_moved += 1,
                    ChangeKind::Label => report.relabelled += 1,
                    _ => {}
                }
                self.changes.push(Change {
                    slot,
                    kind,
                    old_supervoxel: voxel.supervoxel,
                });
            }
        }
        report.changed = self.changes.len() as u32;
        report
    }
}

/// Decides whether a tracked on-surface voxel changed since its snapshot.
fn classify(
    voxel: &crate::map::Voxel,
    n: [f32; 3],
    snap: &super::surface::Snapshot,
    config: &SupervoxelConfig,
) -> Option<ChangeKind> {
    if voxel.supervoxel == 0 {
        return Some(ChangeKind::New);
    }
    let dsdf = (voxel.tsdf as i32 - snap.tsdf as i32).unsigned_abs() as f32 / TSDF_SCALE;
    if normal_turned(n, snap, config) || dsdf > config.sdf_change {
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

/// The on-surface test of [`surface_cube`] without the normal, for a whole block at once on
/// bit masks: per row of the 9×9×9 corner lattice (x fastest, reaching into the +x/+y/+z
/// neighbour blocks `blocks`), which corners are observed and which negative; a cube at
/// (x, y, z) is a candidate when its 8 corners are observed and neither all negative nor all
/// not. Returns one byte per (y, z) row of the block, bit x. Why: it reads each voxel once
/// instead of eight times, and the full test (with the normal) then runs only on candidates.
fn candidate_rows(map: &VoxelMap, blocks: &[Option<u32>; 8]) -> [u16; 64] {
    const N: usize = BLOCK_SIDE + 1;
    let (mut observed, mut negative) = ([[0u16; N]; N], [[0u16; N]; N]);
    for z in 0..N {
        for y in 0..N {
            let (mut o, mut n) = (0u16, 0u16);
            for x in 0..N {
                let kb = x / BLOCK_SIDE + 2 * (y / BLOCK_SIDE) + 4 * (z / BLOCK_SIDE);
                let Some(block) = blocks[kb] else { continue };
                let l = Block::local_index(x % BLOCK_SIDE, y % BLOCK_SIDE, z % BLOCK_SIDE);
                let v = &map.block(block).voxels[l];
                o |= u16::from(v.weight != 0) << x;
                n |= u16::from(v.tsdf < 0) << x;
            }
            observed[z][y] = o;
            negative[z][y] = n;
        }
    }
    let mut rows = [0u16; 64];
    for z in 0..BLOCK_SIDE {
        for y in 0..BLOCK_SIDE {
            let four = |m: &[[u16; N]; N], f: fn(u16, u16) -> u16| {
                f(f(m[z][y], m[z][y + 1]), f(m[z + 1][y], m[z + 1][y + 1]))
            };
            let o = four(&observed, |a, b| a & b);
            let any = four(&negative, |a, b| a | b);
            let all = four(&negative, |a, b| a & b);
            let both = (o & (o >> 1)) & (any | (any >> 1)) & !(all & (all >> 1));
            rows[y + BLOCK_SIDE * z] = both & 0xFF;
        }
    }
    rows
}

/// True when unit normal `n` turned past the threshold from the snapshot's.
#[inline]
fn normal_turned(n: [f32; 3], snap: &super::surface::Snapshot, config: &SupervoxelConfig) -> bool {
    let q = snap.normal_q;
    let cos = (n[0] * q[0] as f32 + n[1] * q[1] as f32 + n[2] * q[2] as f32) / 127.0;
    cos < config.normal_change_cos
}

/// The on-surface test for local voxel `local` of the block whose `+{0,1}³` neighbours are
/// `blocks` (index k = dx + 2 dy + 4 dz); returns the unit normal when on the surface.
#[inline]
fn surface_cube(map: &VoxelMap, blocks: &[Option<u32>; 8], local: usize) -> Option<[f32; 3]> {
    let [x, y, z] = Block::local_coords(local);
    let mut sdf = [0.0f32; 8];
    let mut index = 0u8;
    for (k, s) in sdf.iter_mut().enumerate() {
        let (cx, cy, cz) = (x + (k & 1), y + ((k >> 1) & 1), z + ((k >> 2) & 1));
        let side = BLOCK_SIDE;
        let kb = (cx / side) + 2 * (cy / side) + 4 * (cz / side);
        let block = map.block(blocks[kb]?);
        let v = &block.voxels[Block::local_index(cx % side, cy % side, cz % side)];
        if v.weight == 0 {
            return None;
        }
        *s = v.sdf();
        if *s < 0.0 {
            index |= 1 << k;
        }
    }
    if index == 0 || index == 255 {
        return None;
    }
    // Corner k has offsets (k&1, k>>1&1, k>>2&1): each axis difference averages 4 edges.
    let g = [
        (sdf[1] - sdf[0] + sdf[3] - sdf[2] + sdf[5] - sdf[4] + sdf[7] - sdf[6]) * 0.25,
        (sdf[2] - sdf[0] + sdf[3] - sdf[1] + sdf[6] - sdf[4] + sdf[7] - sdf[5]) * 0.25,
        (sdf[4] - sdf[0] + sdf[5] - sdf[1] + sdf[6] - sdf[2] + sdf[7] - sdf[3]) * 0.25,
    ];
    let len = libm::sqrtf(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
    if len <= 1e-6 {
        return None;
    }
    Some([g[0] / len, g[1] / len, g[2] / len])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MapConfig;

    /// One 1 cm block holding the plane z = 3.5 voxels (free space above), μ = 4 voxels.
    fn plane_map() -> VoxelMap {
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.01,
            max_blocks: 4,
        })
        .unwrap();
        map.find_or_allocate([0, 0, 0]);
        for (i, v) in map.block_mut(0).voxels.iter_mut().enumerate() {
            let z = Block::local_coords(i)[2] as f32;
            v.weight = 1;
            v.tsdf = libm::roundf((z - 3.5) / 4.0 * TSDF_SCALE) as i16;
            v.rgb = [100, 100, 100];
        }
        map
    }

    #[test]
    fn plane_voxels_are_found_with_exact_normals_and_changes_are_classified() {
        let mut map = plane_map();
        let config = SupervoxelConfig::default();
        let mut surface = SurfaceSet::new(1024, map.capacity()).unwrap();
        let mut tracker = SurfaceTracker::new(1024);
        let r = tracker.track_surface(&mut map, &[0], &mut surface, &config);
        // Cubes at z = 3 cross the plane; x = 7 or y = 7 would need the missing +x/+y block.
        assert_eq!((r.on_surface, r.changed, r.deferred), (49, 49, 0));
        for c in tracker.changes() {
            assert_eq!(c.kind, ChangeKind::New);
            let v = surface.voxel_index(c.slot);
            assert!(v[0] < 7 && v[1] < 7 && v[2] == 3, "{v:?}");
            assert_eq!(surface.normal(c.slot), [0.0, 0.0, 1.0]);
        }
        // Pretend clustering took a snapshot of everything: nothing changes on a rescan.
        for c in tracker.changes().to_vec() {
            let (b, l) = surface.map_position(c.slot);
            let v = &mut map.block_mut(b).voxels[l];
            v.supervoxel = 1;
            surface.snapshot[c.slot as usize] = super::super::surface::Snapshot {
                normal_q: [0, 0, 127],
                tsdf: v.tsdf,
                rgb: v.rgb,
                label: v.label,
            };
        }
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
    fn block_candidates_match_the_per_voxel_cube_test() {
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.01,
            max_blocks: 8,
        })
        .unwrap();
        // Block (0,0,0) and four of its +x/+y/+z neighbours (three missing), pseudo-random
        // weights (one in five unobserved) and SDF signs.
        for c in [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]] {
            map.find_or_allocate(c);
            let b = map.find_block(c).unwrap();
            for (i, v) in map.block_mut(b).voxels.iter_mut().enumerate() {
                let h = (i as u32 ^ (c[0] * 7 + c[1] * 3 + c[2]) as u32).wrapping_mul(2654435761);
                v.weight = u8::from(h >> 29 != 0);
                v.tsdf = if h & 0x100 != 0 { 500 } else { -500 };
            }
        }
        let mut blocks = [None; 8];
        for (k, b) in blocks.iter_mut().enumerate() {
            *b = map.find_block([(k & 1) as i32, (k >> 1 & 1) as i32, (k >> 2 & 1) as i32]);
        }
        let rows = candidate_rows(&map, &blocks);
        let mut hits = 0;
        for local in 0..VOXELS_PER_BLOCK {
            let bit = rows[local / BLOCK_SIDE] >> (local % BLOCK_SIDE) & 1 != 0;
            // Brute force: the 8 corners through the world index; a normal implies the bit.
            let [x, y, z] = Block::local_coords(local).map(|c| c as i32);
            let corners: Vec<_> = (0..8)
                .map(|k| map.voxel([x + (k & 1), y + (k >> 1 & 1), z + (k >> 2 & 1)]))
                .collect();
            let observed = corners.iter().all(|c| c.is_some_and(|v| v.weight != 0));
            let negative = corners
                .iter()
                .filter(|c| c.is_some_and(|v| v.tsdf < 0))
                .count();
            assert_eq!(bit, observed && negative % 8 != 0, "{local}");
            assert!(bit || surface_cube(&map, &blocks, local).is_none());
            hits += usize::from(bit);
        }
        assert!(hits > 20 && hits < 400, "{hits} candidates");
    }

    #[test]
    fn a_full_change_buffer_defers_the_rest() {
        let mut map = plane_map();
        let config = SupervoxelConfig::default();
        let mut surface = SurfaceSet::new(1024, map.capacity()).unwrap();
        let mut tracker = SurfaceTracker::new(10);
        let r = tracker.track_surface(&mut map, &[0], &mut surface, &config);
        assert_eq!((r.changed, r.deferred), (10, 39));
        assert_eq!(surface.len(), 10, "deferred voxels are not tracked yet");
        let mut small = SurfaceSet::new(5, map.capacity()).unwrap();
        let mut tracker = SurfaceTracker::new(100);
        let r = tracker.track_surface(&mut map, &[0], &mut small, &config);
        assert_eq!((r.changed, r.refused), (5, 44));
    }
}
