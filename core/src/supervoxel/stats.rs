//! Incremental supervoxel statistics: exact integer running sums of the members' features.
//!
//! A member contributes what its surface snapshot holds (the values it had when it was last
//! clustered or last moved past a change threshold): voxel index, normal × 32767 (i16), RGB and
//! label. When a member joins, leaves or moves, its old contribution is subtracted and the new
//! one added, so a refresh costs O(1) per changed voxel instead of an O(|s|) pass over all
//! members. Why integers: sums of integers are exact and independent of the order in which
//! members are added or removed, so results stay bit-identical for any thread count and no
//! rounding drift accumulates however long a supervoxel lives (f32 running sums would drift
//! and would need a periodic full recompute). i64 cannot overflow: |index| < 2³¹ and a
//! supervoxel has fewer than 2³¹ members; the second moments of the index (for the thickness
//! along the normal) are i128 for the same reason.
//!
//! Simplification: statistics use the snapshot colour and the snapshot normal quantised to
//! 1/32767, not the live values; a member only drifts within the thresholds that trigger a new
//! snapshot (`normal_change_cos`, `colour_change`), so the means lag the map by at most that.

use super::surface::SurfaceSet;
use crate::labels::ClassMap;

/// One member's share of its supervoxel's sums.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Contribution {
    pub index: [i32; 3],
    pub normal_q: [i16; 3],
    pub rgb: [u8; 3],
    /// Class index in the arena histogram (`ClassMap` order), `None` when unlabelled.
    pub class: Option<usize>,
}

impl Contribution {
    /// What surface slot `slot` contributes, from its index and current snapshot.
    pub fn of(surface: &SurfaceSet, slot: u32, classes: &ClassMap) -> Self {
        let snap = surface.snapshot(slot);
        Contribution {
            index: surface.voxel_index(slot),
            normal_q: snap.normal_q,
            rgb: snap.rgb,
            class: classes.index(snap.label),
        }
    }
}

/// Running sums of one supervoxel.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Sums {
    index: [i64; 3],
    normal_q: [i64; 3],
    rgb: [i64; 3],
    /// Σ index_a · index_b for (a, b) = xx, yy, zz, xy, xz, yz.
    index_sq: [i128; 6],
    pub count: u32,
}

/// The (a, b) axis pairs of [`Sums::index_sq`].
const PAIRS: [(usize, usize); 6] = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)];

impl Sums {
    /// Adds (`sign` = 1) or subtracts (`sign` = −1) a contribution.
    #[inline]
    pub fn apply(&mut self, c: &Contribution, sign: i64) {
        for a in 0..3 {
            self.index[a] += sign * i64::from(c.index[a]);
            self.normal_q[a] += sign * i64::from(c.normal_q[a]);
            self.rgb[a] += sign * i64::from(c.rgb[a]);
        }
        for (sq, (a, b)) in self.index_sq.iter_mut().zip(PAIRS) {
            *sq += i128::from(sign * i64::from(c.index[a]) * i64::from(c.index[b]));
        }
        self.count = if sign > 0 {
            self.count.wrapping_add(1)
        } else {
            self.count.wrapping_sub(1)
        };
    }

    /// Replaces a member's contribution `old` by `new` of the same voxel: only the normal and
    /// colour sums move (its index, so the first and second moments, stays). Equal to
    /// `apply(old, −1)` then `apply(new, 1)`, without the 15 index terms of each.
    #[inline]
    pub fn restate(&mut self, old: &Contribution, new: &Contribution) {
        debug_assert_eq!(old.index, new.index, "a restated member keeps its voxel");
        for a in 0..3 {
            self.normal_q[a] += i64::from(new.normal_q[a]) - i64::from(old.normal_q[a]);
            self.rgb[a] += i64::from(new.rgb[a]) - i64::from(old.rgb[a]);
        }
    }

    /// Centroid (m), unit mean normal and mean RGB; zeros for an empty supervoxel.
    pub fn means(&self, voxel_size_m: f32) -> [[f32; 3]; 3] {
        let n = f64::from(self.count.max(1));
        let s = f64::from(voxel_size_m);
        let centroid = self.index.map(|x| (x as f64 * s / n) as f32);
        let q = self.normal_q.map(|x| x as f64);
        let len = libm::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).max(1e-12);
        let normal = q.map(|x| (x / len) as f32);
        let rgb = self.rgb.map(|x| (x as f64 / n) as f32);
        [centroid, normal, rgb]
    }

    /// Standard deviation (m) of the members' positions along unit `normal`: about the voxel
    /// quantisation and sensor noise for one flat patch, more for one that spans two layers
    /// (a curtain and the wall behind it) or bends over an edge. The covariance is exact
    /// (count · Σxx − Σx · Σx in i128) before it turns into floating point.
    pub fn thickness_m(&self, normal: [f32; 3], voxel_size_m: f32) -> f32 {
        let n = i128::from(self.count);
        if n < 2 {
            return 0.0;
        }
        let mut var = 0.0f64;
        for (k, (a, b)) in PAIRS.into_iter().enumerate() {
            let cov_n2 =
                n * self.index_sq[k] - i128::from(self.index[a]) * i128::from(self.index[b]);
            let w = if a == b { 1.0 } else { 2.0 };
            var += w * f64::from(normal[a]) * f64::from(normal[b]) * cov_n2 as f64;
        }
        let var = var / (n as f64 * n as f64);
        (libm::sqrt(var.max(0.0)) * f64::from(voxel_size_m)) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sums_are_exact_and_order_independent() {
        let c = |i: i32| Contribution {
            index: [i, -2 * i, 1_000_000 + i],
            normal_q: [0, 0, 127],
            rgb: [10, 20, (i % 256) as u8],
            class: None,
        };
        let (mut up, mut down) = (Sums::default(), Sums::default());
        (0..1000).for_each(|i| up.apply(&c(i), 1));
        (0..1000).rev().for_each(|i| down.apply(&c(i), 1));
        assert_eq!(up, down);
        // Remove half and add it back in another order: identical sums, no drift.
        (0..500).for_each(|i| up.apply(&c(2 * i), -1));
        (0..500).rev().for_each(|i| up.apply(&c(2 * i), 1));
        assert_eq!(up, down);
        let [centroid, normal, rgb] = up.means(0.01);
        // Mean index 499.5 → 4.995 m; −9.99 m; 1,000,499.5 × 0.01 m.
        assert_eq!(centroid, [4.995, -9.99, 10004.995]);
        assert_eq!(normal, [0.0, 0.0, 1.0]);
        // Blue: 0..=255 three times, then 0..=231: (3·32640 + 26796) / 1000.
        assert_eq!(rgb, [10.0, 20.0, 124.716]);
        (0..1000).for_each(|i| up.apply(&c(i), -1));
        assert_eq!(up, Sums::default());
        // A restate is a removal and a re-addition of the same voxel.
        let (old, new) = (
            c(7),
            Contribution {
                normal_q: [5, -3, 9],
                rgb: [1, 2, 3],
                ..c(7)
            },
        );
        let (mut a, mut b) = (down, down);
        a.restate(&old, &new);
        b.apply(&old, -1);
        b.apply(&new, 1);
        assert_eq!(a, b);
        assert_ne!(a, down);
    }

    #[test]
    fn thickness_is_the_spread_along_the_normal() {
        let at = |index: [i32; 3]| Contribution {
            index,
            normal_q: [0, 0, 32767],
            rgb: [0; 3],
            class: None,
        };
        // A 10 × 10 plane z = 1000: no spread along z, whatever its extent in x and y.
        let mut plane = Sums::default();
        for (x, y) in (0..100).map(|i| (i % 10, i / 10)) {
            plane.apply(&at([x + 500_000, y - 500_000, 1000]), 1);
        }
        assert_eq!(plane.thickness_m([0.0, 0.0, 1.0], 0.02), 0.0);
        // Two such layers 4 voxels apart: ±2 voxels about the middle, 4 cm at 2 cm voxels.
        let mut two = plane;
        for (x, y) in (0..100).map(|i| (i % 10, i / 10)) {
            two.apply(&at([x + 500_000, y - 500_000, 1004]), 1);
        }
        assert!((two.thickness_m([0.0, 0.0, 1.0], 0.02) - 0.04).abs() < 1e-6);
        // Along x the plane's spread is that of 0..9: √8.25 voxels.
        let sx = plane.thickness_m([1.0, 0.0, 0.0], 1.0);
        assert!((sx - 8.25f32.sqrt()).abs() < 1e-5, "{sx}");
        // Along the diagonal (1, 1, 0)/√2 with independent x and y: the same √8.25.
        let d = core::f32::consts::FRAC_1_SQRT_2;
        assert!((plane.thickness_m([d, d, 0.0], 1.0) - 8.25f32.sqrt()).abs() < 1e-4);
        // The tilted plane z = x: no spread along its normal (−1, 0, 1)/√2, which only the
        // xz cross term (weight 2) cancels; along z alone it spreads like x.
        let mut tilted = Sums::default();
        for (x, y) in (0..100).map(|i| (i % 10, i / 10)) {
            tilted.apply(&at([x, y, x]), 1);
        }
        assert!(tilted.thickness_m([-d, 0.0, d], 1.0).abs() < 1e-3);
        assert!((tilted.thickness_m([0.0, 0.0, 1.0], 1.0) - 8.25f32.sqrt()).abs() < 1e-5);
        // Removing the second layer restores the plane exactly.
        for (x, y) in (0..100).map(|i| (i % 10, i / 10)) {
            two.apply(&at([x + 500_000, y - 500_000, 1004]), -1);
        }
        assert_eq!(two, plane);
    }
}
