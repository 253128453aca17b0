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
//! supervoxel has fewer than 2³¹ members.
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
        let snap = &surface.snapshot[slot as usize];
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
    pub count: u32,
}

impl Sums {
    /// Adds (`sign` = 1) or subtracts (`sign` = −1) a contribution.
    #[inline]
    pub fn apply(&mut self, c: &Contribution, sign: i64) {
        for a in 0..3 {
            self.index[a] += sign * i64::from(c.index[a]);
            self.normal_q[a] += sign * i64::from(c.normal_q[a]);
            self.rgb[a] += sign * i64::from(c.rgb[a]);
        }
        self.count = if sign > 0 {
            self.count.wrapping_add(1)
        } else {
            self.count.wrapping_sub(1)
        };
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
    }
}
