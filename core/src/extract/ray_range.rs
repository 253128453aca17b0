//! `bound_ray_ranges`: for each 16×16-pixel tile, the camera-z interval in which its rays can
//! meet an allocated block (InfiniTAM's "expected depth" range image, `CreateExpectedDepths`).
//! Rays then start at the first block instead of stepping block by block through empty space
//! from the near plane, which was most of the raycast's time on real scans (~45 empty-block
//! steps per ray on the 7-Scenes frames).
//!
//! Each block is bounded by the region its voxels are sampled from, grown by one voxel for the
//! trilinear cells and the hit bracket, so the bound is conservative: a ray outside every
//! tile range would only have visited unallocated blocks.

use crate::camera::{Intrinsics, Pose};
use crate::map::{VoxelMap, BLOCK_SIDE};
use nalgebra::Point3;

/// Side of a range tile, pixels.
pub const TILE_PX: u32 = 16;

/// An empty interval (near > far): no allocated block projects into the tile.
pub const EMPTY_RANGE: [f32; 2] = [f32::INFINITY, f32::NEG_INFINITY];

/// Tiles across an image `width` pixels wide (rounded up).
pub fn tiles_across(width: u32) -> usize {
    width.div_ceil(TILE_PX) as usize
}

/// Writes into `range_m` (row-major tiles, [`tiles_across`] per row) the camera-z interval,
/// clamped to `[min_depth_m, max_depth_m]`, covered by the allocated blocks that project into
/// each tile; [`EMPTY_RANGE`] where none does.
pub fn bound_ray_ranges(
    map: &VoxelMap,
    intrinsics: &Intrinsics,
    T_W_C: &Pose,
    min_depth_m: f32,
    max_depth_m: f32,
    range_m: &mut [[f32; 2]],
) {
    range_m.iter_mut().for_each(|r| *r = EMPTY_RANGE);
    let T_C_W = T_W_C.inverse();
    let s = map.voxel_size_m();
    let side = BLOCK_SIDE as f32;
    let tiles_x = tiles_across(intrinsics.width);
    let tiles_y = intrinsics.height.div_ceil(TILE_PX) as usize;
    let (w, h) = (intrinsics.width as f32, intrinsics.height as f32);
    for b in map.block_coords() {
        let lo = b.map(|c| (c as f32 * side - 1.5) * s);
        let hi = b.map(|c| (c as f32 * side + side + 0.5) * s);
        let mut z = [f32::INFINITY, f32::NEG_INFINITY];
        let mut uv = [
            f32::INFINITY,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
        ];
        let mut behind = false;
        for k in 0..8 {
            let pick = |axis: usize| {
                if (k >> axis) & 1 == 0 {
                    lo[axis]
                } else {
                    hi[axis]
                }
            };
            let p_C = T_C_W * Point3::new(pick(0), pick(1), pick(2));
            z = [z[0].min(p_C.z), z[1].max(p_C.z)];
            match intrinsics.project(&p_C) {
                Some((u, v)) if p_C.z > 1e-3 => {
                    uv = [uv[0].min(u), uv[1].min(v), uv[2].max(u), uv[3].max(v)];
                }
                _ => behind = true,
            }
        }
        if z[1] < min_depth_m || z[0] > max_depth_m {
            continue;
        }
        // A block reaching behind the camera can project anywhere: bound the whole image.
        let [u0, v0, u1, v1] = if behind {
            [0.0, 0.0, w - 1.0, h - 1.0]
        } else {
            uv
        };
        if u1 < -0.5 || v1 < -0.5 || u0 > w - 0.5 || v0 > h - 0.5 {
            continue;
        }
        // Pixel u covers [u - 0.5, u + 0.5); tiles of the pixels the rectangle touches.
        let tile =
            |c: f32, n: usize| ((libm::roundf(c.max(0.0)) as usize) / TILE_PX as usize).min(n - 1);
        let near = z[0].max(min_depth_m);
        let far = z[1].min(max_depth_m);
        for ty in tile(v0, tiles_y)..=tile(v1, tiles_y) {
            for r in
                &mut range_m[ty * tiles_x + tile(u0, tiles_x)..=ty * tiles_x + tile(u1, tiles_x)]
            {
                *r = [r[0].min(near), r[1].max(far)];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MapConfig;

    #[test]
    fn one_block_bounds_only_the_tiles_it_projects_to() {
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.05,
            max_blocks: 4,
        })
        .unwrap();
        // Voxels 0..7 in x and y, 16..23 in z: x, y in [0, 0.35] m, z in [0.8, 1.15] m.
        map.find_or_allocate([0, 0, 2]);
        let k = Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 79.5,
            cy: 59.5,
            width: 160,
            height: 120,
        };
        let mut range = vec![[0.0; 2]; tiles_across(160) * 8];
        bound_ray_ranges(&map, &k, &Pose::identity(), 0.2, 3.0, &mut range);
        // Grown region: [-0.075, 0.425] in x and y, [0.725, 1.225] in z. Its projection spans
        // u from 79.5 - 0.075/0.725·100 ≈ 69 to 79.5 + 0.425/0.725·100 ≈ 138: tiles 4..=8.
        let tile = |r: &[[f32; 2]], tx: usize, ty: usize| r[ty * tiles_across(160) + tx];
        let close =
            |r: [f32; 2], e: [f32; 2]| (r[0] - e[0]).abs() < 1e-6 && (r[1] - e[1]).abs() < 1e-6;
        assert!(
            close(tile(&range, 6, 5), [0.725, 1.225]),
            "{:?}",
            tile(&range, 6, 5)
        );
        assert!(close(tile(&range, 4, 3), [0.725, 1.225]));
        assert!(close(tile(&range, 8, 7), [0.725, 1.225]));
        for (tx, ty) in [(3, 5), (9, 5), (6, 2), (0, 0)] {
            assert_eq!(tile(&range, tx, ty), EMPTY_RANGE, "tile {tx}, {ty}");
        }
        let covered = range.iter().filter(|r| **r != EMPTY_RANGE).count();
        assert_eq!(covered, 5 * 5);
        // Clamped to the depth range; a block beyond it bounds nothing.
        bound_ray_ranges(&map, &k, &Pose::identity(), 1.0, 1.1, &mut range);
        assert_eq!(tile(&range, 6, 5), [1.0, 1.1]);
        bound_ray_ranges(&map, &k, &Pose::identity(), 0.2, 0.5, &mut range);
        assert!(range.iter().all(|r| *r == EMPTY_RANGE));
    }
}
