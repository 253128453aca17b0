//! Reading the TSDF between voxels: nearest-voxel and trilinear samples of the normalised SDF at
//! a world point, and its gradient for normals. Only observed voxels (weight > 0) count: a sample
//! that needs an unobserved or unallocated voxel is unknown (`None`), never a guess.

use crate::map::{Block, BlockCoord, Voxel, VoxelIndex, VoxelMap};
use crate::num::floor_i32;

/// Outcome of looking up the voxel nearest to a world point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NearestSample {
    /// The point's block is not allocated (no depth ever reached it).
    Unallocated(BlockCoord),
    /// The block exists but this voxel was never observed.
    Unobserved,
    /// Normalised SDF of the nearest observed voxel.
    Sdf(f32),
}

/// Samples one map, remembering the last two blocks it looked up (allocated or not): a ray's
/// consecutive samples and a cell's corners mostly share blocks, and each hash lookup is a
/// likely cache miss in a table of megabytes. The cache never changes a result.
pub struct Sampler<'a> {
    map: &'a VoxelMap,
    inv_voxel: f32,
    recent: [(BlockCoord, Option<&'a Block>); 2],
}

impl<'a> Sampler<'a> {
    /// A sampler with an empty cache.
    pub fn new(map: &'a VoxelMap) -> Self {
        // No block has coordinate i32::MIN on every axis (voxel indices would overflow).
        let none = ([i32::MIN; 3], None);
        Sampler {
            map,
            inv_voxel: 1.0 / map.voxel_size_m(),
            recent: [none, none],
        }
    }

    /// The block at `coord`, from the cache when possible.
    #[inline]
    fn block(&mut self, coord: BlockCoord) -> Option<&'a Block> {
        if self.recent[0].0 == coord {
            return self.recent[0].1;
        }
        if self.recent[1].0 == coord {
            self.recent.swap(0, 1);
            return self.recent[0].1;
        }
        let map = self.map;
        let block = map.find_block(coord).map(|i| map.block(i));
        self.recent[1] = self.recent[0];
        self.recent[0] = (coord, block);
        block
    }

    /// Continuous voxel coordinates of a world point (voxel `i` sits at `i`).
    #[inline]
    fn voxel_coords(&self, p_W: [f32; 3]) -> [f32; 3] {
        p_W.map(|c| c * self.inv_voxel)
    }

    /// Normalised SDF of the voxel nearest to `p_W`, or why there is none.
    #[inline]
    pub fn nearest_sdf(&mut self, p_W: [f32; 3]) -> NearestSample {
        let v = self.voxel_coords(p_W).map(|c| floor_i32(c + 0.5));
        let (b, l) = VoxelMap::split_voxel_index(v);
        match self.block(b) {
            None => NearestSample::Unallocated(b),
            Some(block) if block.voxels[l].is_observed() => {
                NearestSample::Sdf(block.voxels[l].sdf())
            }
            Some(_) => NearestSample::Unobserved,
        }
    }

    /// The eight voxels of the cell whose lowest corner is `base`, in x-fastest order (corner
    /// `k` is `base + (k & 1, (k >> 1) & 1, k >> 2)`), or `None` if one is missing or
    /// unobserved.
    #[inline]
    pub fn cell_voxels(&mut self, base: VoxelIndex) -> Option<[&'a Voxel; 8]> {
        let inner = base.iter().all(|&c| (c & 7) < 7);
        if inner {
            // The whole cell lies in one block (7 cells in 8 per axis): one look-up.
            let (b, l) = VoxelMap::split_voxel_index(base);
            let voxels = &self.block(b)?.voxels;
            let out = CELL_OFFSETS.map(|o| &voxels[l + o]);
            return out.iter().all(|v| v.is_observed()).then_some(out);
        }
        let mut out = [&UNOBSERVED; 8];
        for (k, slot) in out.iter_mut().enumerate() {
            let v = [
                base[0] + (k & 1) as i32,
                base[1] + ((k >> 1) & 1) as i32,
                base[2] + (k >> 2) as i32,
            ];
            let (b, l) = VoxelMap::split_voxel_index(v);
            let voxel = &self.block(b)?.voxels[l];
            if !voxel.is_observed() {
                return None;
            }
            *slot = voxel;
        }
        Some(out)
    }

    /// Trilinear interpolation of the normalised SDF at `p_W`; `None` if a corner is unknown.
    #[inline]
    pub fn trilinear_sdf(&mut self, p_W: [f32; 3]) -> Option<f32> {
        let q = self.voxel_coords(p_W);
        let base = q.map(floor_i32);
        let c = self.cell_voxels(base)?.map(|v| v.sdf());
        Some(trilinear(c, [0, 1, 2].map(|a| q[a] - base[a] as f32)))
    }

    /// Unit gradient of the trilinear SDF at `p_W` by central differences half a voxel either
    /// side, pointing toward free space. InfiniTAM steps one voxel; half a voxel needs only the
    /// voxels next to the surface, which are observed even at a 2-voxel truncation where the
    /// ones two voxels behind it often are not. `None` if a sample is unknown or the gradient
    /// vanishes.
    pub fn normal(&mut self, p_W: [f32; 3]) -> Option<[f32; 3]> {
        let s = 0.5 * self.map.voxel_size_m();
        let mut g = [0.0f32; 3];
        for (axis, g_axis) in g.iter_mut().enumerate() {
            let mut plus = p_W;
            let mut minus = p_W;
            plus[axis] += s;
            minus[axis] -= s;
            *g_axis = self.trilinear_sdf(plus)? - self.trilinear_sdf(minus)?;
        }
        let norm = libm::sqrtf(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
        if norm <= f32::MIN_POSITIVE || !norm.is_finite() {
            return None;
        }
        Some(g.map(|c| c / norm))
    }
}

impl Sampler<'_> {
    /// Luma (Rec. 601, 0..1) of the fused colour at `p_W`: trilinear over the cell when all
    /// eight voxels hold colour, else the nearest voxel's; `None` when that has none.
    pub fn intensity(&mut self, p_W: [f32; 3]) -> Option<f32> {
        let luma = |v: &Voxel| crate::camera::luma(v.rgb);
        let q = self.voxel_coords(p_W);
        let base = q.map(floor_i32);
        if let Some(cell) = self.cell_voxels(base) {
            if cell.iter().all(|v| v.colour_weight > 0) {
                let t = [0, 1, 2].map(|a| q[a] - base[a] as f32);
                return Some(trilinear(cell.map(luma), t));
            }
        }
        let v = q.map(|c| floor_i32(c + 0.5));
        let (b, l) = VoxelMap::split_voxel_index(v);
        let voxel = &self.block(b)?.voxels[l];
        (voxel.colour_weight > 0).then(|| luma(voxel))
    }
}

/// Trilinear interpolation of a cell's corner values `c` (in [`Sampler::cell_voxels`]' order)
/// at fractions `t` of the cell along x, y and z.
#[inline]
fn trilinear(c: [f32; 8], [tx, ty, tz]: [f32; 3]) -> f32 {
    let x00 = c[0] + (c[1] - c[0]) * tx;
    let x10 = c[2] + (c[3] - c[2]) * tx;
    let x01 = c[4] + (c[5] - c[4]) * tx;
    let x11 = c[6] + (c[7] - c[6]) * tx;
    let y0 = x00 + (x10 - x00) * ty;
    let y1 = x01 + (x11 - x01) * ty;
    y0 + (y1 - y0) * tz
}

/// Local-index offsets of a cell's corners from its lowest one, in `cell_voxels`' order.
const CELL_OFFSETS: [usize; 8] = {
    let side = crate::map::BLOCK_SIDE;
    let mut o = [0; 8];
    let mut k = 0;
    while k < 8 {
        o[k] = (k & 1) + side * ((k >> 1) & 1) + side * side * (k >> 2);
        k += 1;
    }
    o
};

/// Placeholder for not-yet-filled corner arrays; never read as data.
pub(crate) static UNOBSERVED: Voxel = Voxel {
    supervoxel: 0,
    tsdf: 0,
    label_confidence: 0,
    weight: 0,
    colour_weight: 0,
    rgb: [0; 3],
    label: 0,
    flags: 0,
    output_label: 0,
};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MapConfig;
    use crate::map::{BlockSlot, TSDF_SCALE};

    /// A map whose voxels in blocks (-1..=1)³ hold the linear field sdf = a·x + b·y + c·z + d
    /// (x, y, z in voxel units), exactly representable after rounding to i16.
    fn linear_map(coef: [f32; 4]) -> VoxelMap {
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.02,
            max_blocks: 64,
        })
        .unwrap();
        for bz in -1..=1 {
            for by in -1..=1 {
                for bx in -1..=1 {
                    assert!(matches!(
                        map.find_or_allocate([bx, by, bz]),
                        BlockSlot::Allocated(_)
                    ));
                }
            }
        }
        for z in -8..16 {
            for y in -8..16 {
                for x in -8..16 {
                    let f = coef[0] * x as f32 + coef[1] * y as f32 + coef[2] * z as f32 + coef[3];
                    let v = map.voxel_mut([x, y, z]).unwrap();
                    v.tsdf = libm::roundf(f * TSDF_SCALE) as i16;
                    v.weight = 1;
                }
            }
        }
        map
    }

    #[test]
    fn trilinear_reproduces_a_linear_field() {
        let coef = [0.01, -0.02, 0.03, 0.1];
        let map = linear_map(coef);
        let s = map.voxel_size_m();
        for p_vox in [[0.25, 0.5, 0.75], [7.5, 7.9, 8.1], [-3.3, 2.2, -0.01]] {
            let p_W = p_vox.map(|c: f32| c * s);
            let expect = coef[0] * p_vox[0] + coef[1] * p_vox[1] + coef[2] * p_vox[2] + coef[3];
            let got = Sampler::new(&map).trilinear_sdf(p_W).unwrap();
            assert!((got - expect).abs() < 1e-4, "{p_vox:?}: {got} vs {expect}");
        }
        let n = Sampler::new(&map).normal([0.05, 0.05, 0.05]).unwrap();
        let len = libm::sqrtf(0.01f32 * 0.01 + 0.02 * 0.02 + 0.03 * 0.03);
        for (k, c) in n.iter().enumerate() {
            assert!((c - coef[k] / len).abs() < 1e-3, "normal {n:?}");
        }
    }

    #[test]
    fn unobserved_or_missing_corner_is_unknown() {
        let mut map = linear_map([0.01, 0.0, 0.0, 0.0]);
        let s = map.voxel_size_m();
        assert!(Sampler::new(&map)
            .trilinear_sdf([0.5 * s, 0.5 * s, 0.5 * s])
            .is_some());
        map.voxel_mut([1, 1, 1]).unwrap().weight = 0;
        assert_eq!(
            Sampler::new(&map).trilinear_sdf([0.5 * s, 0.5 * s, 0.5 * s]),
            None
        );
        assert_eq!(
            Sampler::new(&map).nearest_sdf([s, s, s]),
            NearestSample::Unobserved
        );
        // Voxel 15 is the last allocated one along x; a cell reaching 16 has a missing corner.
        assert_eq!(Sampler::new(&map).trilinear_sdf([15.5 * s, 0.0, 0.0]), None);
        assert_eq!(
            Sampler::new(&map).nearest_sdf([16.0 * s, 0.0, 0.0]),
            NearestSample::Unallocated([2, 0, 0])
        );
        match Sampler::new(&map).nearest_sdf([2.4 * s, 0.0, 0.0]) {
            NearestSample::Sdf(v) => assert!((v - 0.02).abs() < 1e-4),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_reused_sampler_answers_like_fresh_ones() {
        let map = linear_map([0.013, -0.021, 0.017, 0.05]);
        let s = map.voxel_size_m();
        let mut reused = Sampler::new(&map);
        for i in 0..500 {
            // Points wander across block borders and outside the allocated blocks.
            let t = i as f32 * 0.137;
            let p = [
                (t.sin() * 13.0) * s,
                (t * 0.7).cos() * 11.0 * s,
                (t * 0.3 - 7.0) * s,
            ];
            assert_eq!(reused.trilinear_sdf(p), Sampler::new(&map).trilinear_sdf(p));
            assert_eq!(reused.nearest_sdf(p), Sampler::new(&map).nearest_sdf(p));
        }
    }
}
