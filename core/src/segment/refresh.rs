//! Which dirty supervoxels are worth predicting again. The supervoxel stage marks a supervoxel
//! dirty whenever any member moved, turned, changed colour or label, or joined or left; at 1 cm
//! almost every visible supervoxel is dirty every frame although its mean features moved by a
//! fraction of a millimetre. The network sees only those means (and the neighbours'), so a
//! supervoxel is predicted again only when they drifted past [`RefreshConfig`] since its last
//! prediction, more than `changed_neighbours` of its neighbours were replaced, or its slot has a
//! new occupant; one that is predicted pulls its neighbours into the batch (stage 5), so a
//! drift is also seen by every supervoxel it feeds. Every prediction is therefore at most one
//! threshold stale, and [`RefreshConfig::ALWAYS`] re-predicts every dirty supervoxel that
//! changed at all.
//!
//! DESIGN: The paper predicts every updated supervoxel; this gate is our addition for speed
//! (the network was a third of the frame at 1 cm; the gate halves the predictions per frame).
//! Its defaults keep mIoU within 0.3 point of gating off on the procedural rooms (see
//! `ACCURACY.md` and `tests/integration/refresh.rs`). In `psf` the label term is the histogram
//! of the members' argmax labels, so a member distribution that sharpens without changing its
//! argmax waits for another trigger; the same holds for the SVConv modes whose model reads
//! fusion weights or the posterior (`LabelWeighting`), whose P(s) can change that way too.

use crate::error::Result;
use crate::mem::{bytes, filled};
use crate::supervoxel::SupervoxelArena;
use alloc::vec::Vec;

/// How far a supervoxel's features may drift before it is predicted again.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefreshConfig {
    /// Centroid movement, metres.
    pub centroid_m: f32,
    /// Mean-normal turn, degrees.
    pub normal_deg: f32,
    /// Mean colour change in any channel, 0..255 units.
    pub colour: f32,
    /// L1 distance between the label distributions (0..2).
    pub label_l1: f32,
    /// Relative change of the member count.
    pub count_fraction: f32,
    /// Neighbours that may differ from those of the last prediction (the order never matters:
    /// the network sums over neighbours). One tolerates the K-th and (K+1)-th nearest trading
    /// places as centroids settle, the most common change at 1 cm.
    pub changed_neighbours: u32,
}

impl RefreshConfig {
    /// Re-predicts every dirty supervoxel whose features changed at all.
    pub const ALWAYS: RefreshConfig = RefreshConfig {
        centroid_m: 0.0,
        normal_deg: 0.0,
        colour: 0.0,
        label_l1: 0.0,
        count_fraction: 0.0,
        changed_neighbours: 0,
    };

    /// True when every threshold is finite and not negative.
    pub fn is_valid(&self) -> bool {
        [
            self.centroid_m,
            self.normal_deg,
            self.colour,
            self.label_l1,
            self.count_fraction,
        ]
        .iter()
        .all(|t| t.is_finite() && *t >= 0.0)
    }
}

impl Default for RefreshConfig {
    fn default() -> Self {
        RefreshConfig {
            centroid_m: 0.01,
            normal_deg: 5.0,
            colour: 8.0,
            label_l1: 0.05,
            count_fraction: 0.1,
            changed_neighbours: 1,
        }
    }
}

/// Arena generation meaning "never predicted".
const NEVER: u32 = u32::MAX;

/// Per-slot features at the last prediction, sized for the arena at construction.
pub struct PredictedState {
    config: RefreshConfig,
    cos_normal: f32,
    k: usize,
    m: usize,
    generation: Vec<u32>,
    count: Vec<u32>,
    means: Vec<[[f32; 3]; 3]>,
    histogram: Vec<u32>,
    neighbours: Vec<u32>,
}

impl PredictedState {
    /// Room for `slots` arena slots of `k` neighbours and `m` classes.
    pub fn new(config: RefreshConfig, slots: usize, k: usize, m: usize) -> Result<Self> {
        Ok(PredictedState {
            config,
            cos_normal: libm::cosf(config.normal_deg.to_radians()),
            k,
            m,
            generation: filled(slots, NEVER)?,
            count: filled(slots, 0)?,
            means: filled(slots, [[0.0; 3]; 3])?,
            histogram: filled(slots * m, 0)?,
            neighbours: filled(slots * k, 0)?,
        })
    }

    /// Bytes [`PredictedState::new`] allocates.
    pub fn memory_bytes(slots: usize, k: usize, m: usize) -> usize {
        2 * bytes::<u32>(slots)
            + bytes::<[[f32; 3]; 3]>(slots)
            + bytes::<u32>(slots * m)
            + bytes::<u32>(slots * k)
    }

    /// True when `s` has drifted from its last prediction (or was never predicted).
    pub fn needs_prediction(&self, s: u32, arena: &SupervoxelArena) -> bool {
        let i = s as usize;
        if self.generation.get(i) != Some(&arena.generation(s)) {
            return true;
        }
        let c = &self.config;
        let recorded = &self.neighbours[i * self.k..(i + 1) * self.k];
        let changed = arena.neighbours(s).iter().filter(|n| !recorded.contains(n));
        if changed.count() > c.changed_neighbours as usize {
            return true;
        }
        let (count, before) = (arena.count(s) as f32, self.count[i] as f32);
        let [centroid_m, normal, rgb] = self.means[i];
        let moved_m = distance(arena.centroid_m(s), centroid_m);
        // The angle test scaled by the lengths: a zero mean normal (members facing opposite
        // ways) compares equal instead of always triggering.
        let now = arena.normal(s);
        let turned =
            dot(now, normal) < self.cos_normal * libm::sqrtf(dot(now, now) * dot(normal, normal));
        let colour = arena
            .rgb(s)
            .iter()
            .zip(rgb)
            .fold(0.0f32, |d, (a, b)| d.max((a - b).abs()));
        (count - before).abs() > c.count_fraction * before
            || moved_m > c.centroid_m
            || turned
            || colour > c.colour
            || self.label_drift(s, arena) > c.label_l1
    }

    /// Remembers the features `s` is predicted with now.
    pub fn record(&mut self, s: u32, arena: &SupervoxelArena) {
        let i = s as usize;
        let Some(generation) = self.generation.get_mut(i) else {
            return;
        };
        *generation = arena.generation(s);
        self.count[i] = arena.count(s);
        self.means[i] = [arena.centroid_m(s), arena.normal(s), arena.rgb(s)];
        self.histogram[i * self.m..(i + 1) * self.m].copy_from_slice(arena.histogram(s));
        self.neighbours[i * self.k..(i + 1) * self.k].copy_from_slice(arena.neighbours(s));
    }

    /// L1 distance between the current and the recorded label distributions (2 when one side
    /// has no labelled member and the other has).
    fn label_drift(&self, s: u32, arena: &SupervoxelArena) -> f32 {
        let i = s as usize;
        let (now, then) = (
            arena.histogram(s),
            &self.histogram[i * self.m..(i + 1) * self.m],
        );
        let (n, t) = (now.iter().sum::<u32>(), then.iter().sum::<u32>());
        match (n, t) {
            (0, 0) => 0.0,
            (0, _) | (_, 0) => 2.0,
            _ => {
                let (inv_n, inv_t) = (1.0 / n as f32, 1.0 / t as f32);
                now.iter()
                    .zip(then)
                    .map(|(&a, &b)| (a as f32 * inv_n - b as f32 * inv_t).abs())
                    .sum()
            }
        }
    }
}

fn distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    libm::sqrtf((0..3).map(|j| (a[j] - b[j]) * (a[j] - b[j])).sum())
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    (0..3).map(|j| a[j] * b[j]).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `link_test_member`'s voxel size.
    const VOXEL_M: f32 = 0.01;

    /// Two supervoxels of 10 members each at x = 0 and x = 1 m (voxel 0 and 100), neighbours
    /// of each other, members labelled class 0.
    fn arena() -> SupervoxelArena {
        let mut a = SupervoxelArena::new(4, 2, 3, 64).unwrap();
        for s in 0..2u32 {
            assert_eq!(a.allocate(), Some(s));
            for m in 0..10 {
                let index = [100 * s as i32, 0, 0];
                a.link_test_member(s, 10 * s + m, index, [0, 0, 32767], [100; 3], Some(0));
            }
        }
        a.set_neighbours(0, &[1]);
        a.set_neighbours(1, &[0]);
        a
    }

    fn recorded(a: &SupervoxelArena) -> PredictedState {
        let mut p = PredictedState::new(RefreshConfig::default(), 4, 2, 3).unwrap();
        assert!(p.needs_prediction(0, a), "never predicted");
        p.record(0, a);
        p.record(1, a);
        assert!(!p.needs_prediction(0, a));
        p
    }

    #[test]
    fn growth_past_the_count_fraction_needs_a_prediction() {
        let mut a = arena();
        let p = recorded(&a);
        // One more member is 10 %: not past the 0.1 threshold (strictly greater).
        a.link_test_member(0, 40, [0, 0, 0], [0, 0, 32767], [100; 3], Some(0));
        assert!(!p.needs_prediction(0, &a));
        a.link_test_member(0, 41, [0, 0, 0], [0, 0, 32767], [100; 3], Some(0));
        assert!(p.needs_prediction(0, &a));
    }

    #[test]
    fn a_centroid_shift_past_one_centimetre_needs_a_prediction() {
        let mut a = arena();
        let p = recorded(&a);
        // One member 10 voxels away among 11: the centroid moves 10/11 cm, below 1 cm.
        a.link_test_member(0, 40, [10, 0, 0], [0, 0, 32767], [100; 3], Some(0));
        assert!((a.centroid_m(0)[0] - 10.0 / 11.0 * VOXEL_M).abs() < 1e-6);
        assert!(!p.needs_prediction(0, &a));
        let mut q = PredictedState::new(
            RefreshConfig {
                count_fraction: 1.0,
                ..RefreshConfig::default()
            },
            4,
            2,
            3,
        )
        .unwrap();
        q.record(0, &arena());
        // A second member 14 voxels away (count +20 %, ignored by `q`):
        a.link_test_member(0, 41, [14, 0, 0], [0, 0, 32767], [100; 3], Some(0));
        // the centroid is (10 + 14) / 12 = 2 voxels = 2 cm away.
        assert!(q.needs_prediction(0, &a));
    }

    #[test]
    fn labels_colour_and_normal_drift_are_measured() {
        let only = |c: RefreshConfig| PredictedState::new(c, 4, 2, 3).unwrap();
        let loose = RefreshConfig {
            count_fraction: 1.0,
            ..RefreshConfig::default()
        };
        // One relabelled member among 11 (class 1): L1 = |10/11 − 1| + 1/11 = 2/11 > 0.05.
        let mut a = arena();
        let mut p = only(loose);
        p.record(0, &a);
        a.link_test_member(0, 40, [0, 0, 0], [0, 0, 32767], [100; 3], Some(1));
        assert!((p.label_drift(0, &a) - 2.0 / 11.0).abs() < 1e-6);
        assert!(p.needs_prediction(0, &a));
        // One member 88 units brighter: mean +8 exactly, not past 8; 99 brighter: +9.
        let mut a = arena();
        p.record(0, &a);
        a.link_test_member(0, 40, [0, 0, 0], [0, 0, 32767], [188; 3], Some(0));
        assert_eq!(a.rgb(0), [108.0; 3]);
        assert!(!p.needs_prediction(0, &a));
        let mut a = arena();
        a.link_test_member(0, 40, [0, 0, 0], [0, 0, 32767], [199; 3], Some(0));
        assert!(p.needs_prediction(0, &a));
        // A member along x among 11 turns the mean normal by atan(1/10) = 5.7° > 5°.
        let mut a = arena();
        a.link_test_member(0, 40, [0, 0, 0], [32767, 0, 0], [100; 3], Some(0));
        assert!(p.needs_prediction(0, &a));
        // Every threshold at zero: any change at all.
        let mut p = only(RefreshConfig::ALWAYS);
        let mut a = arena();
        p.record(0, &a);
        assert!(!p.needs_prediction(0, &a));
        a.link_test_member(0, 40, [0, 0, 0], [0, 0, 32767], [100; 3], Some(0));
        assert!(p.needs_prediction(0, &a));
    }

    #[test]
    fn neighbour_order_never_matters_and_one_replacement_is_tolerated() {
        let mut a = SupervoxelArena::new(6, 3, 1, 8).unwrap();
        for s in 0..6u32 {
            assert_eq!(a.allocate(), Some(s));
        }
        a.set_neighbours(0, &[1, 2, 3]);
        let mut p = PredictedState::new(RefreshConfig::default(), 6, 3, 1).unwrap();
        p.record(0, &a);
        a.set_neighbours(0, &[3, 1, 2]);
        assert!(!p.needs_prediction(0, &a), "re-sorted");
        a.set_neighbours(0, &[1, 2, 4]);
        assert!(!p.needs_prediction(0, &a), "one replaced");
        a.set_neighbours(0, &[1, 4, 5]);
        assert!(p.needs_prediction(0, &a), "two replaced");
        // A reused slot is a new supervoxel.
        let mut p = PredictedState::new(RefreshConfig::default(), 6, 3, 1).unwrap();
        p.record(5, &a);
        a.release(5);
        assert_eq!(a.allocate(), Some(5));
        assert!(p.needs_prediction(5, &a));
    }

    #[test]
    fn invalid_thresholds_are_refused() {
        assert!(RefreshConfig::default().is_valid());
        assert!(RefreshConfig::ALWAYS.is_valid());
        let nan = RefreshConfig {
            centroid_m: f32::NAN,
            ..RefreshConfig::default()
        };
        let negative = RefreshConfig {
            colour: -1.0,
            ..RefreshConfig::default()
        };
        assert!(!nan.is_valid() && !negative.is_valid());
    }
}
