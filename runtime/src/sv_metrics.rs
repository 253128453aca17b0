//! Supervoxel quality against per-voxel ground truth, and a point cloud coloured by supervoxel
//! for inspection (written with [`crate::points::write_points_ply`]).
//!
//! Definitions (N = assigned voxels with a GT label, `s` a supervoxel, `g` a GT segment):
//! - boundary recall: share of GT boundary voxels (a 26-neighbour has another GT label) that
//!   are within one voxel (26-neighbourhood, or itself) of a supervoxel boundary voxel (a
//!   26-neighbour is in another supervoxel); the usual 1-voxel tolerance of VCCS/Lin's tables;
//! - under-segmentation error, the corrected form of Neubert & Protzel 2012:
//!   (1/N) Σ_s Σ_g min(|s∩g|, |s∖g|);
//! - label purity: (1/N) Σ_s max_g |s∩g|, the share of voxels carrying their supervoxel's
//!   majority GT label;
//! - size coefficient of variation: std / mean of the supervoxel sizes (population std);
//! - count: supervoxels with at least one such voxel.

use crate::points::LabelledPoints;
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use svseg_core::map::VoxelIndex;
use svseg_core::{Voxel, VoxelMap};

/// Supervoxel quality figures.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct SupervoxelMetrics {
    /// Supervoxels.
    pub count: usize,
    /// Voxels evaluated (assigned to a supervoxel and labelled).
    pub voxels: usize,
    /// Boundary recall in [0, 1].
    pub boundary_recall: f64,
    /// Under-segmentation error in [0, 1] (lower is better).
    pub undersegmentation_error: f64,
    /// Label purity in [0, 1].
    pub label_purity: f64,
    /// Mean supervoxel size, voxels.
    pub mean_size: f64,
    /// Coefficient of variation of supervoxel sizes.
    pub size_cv: f64,
}

/// Computes [`SupervoxelMetrics`] over the voxels of `map` with `Voxel::supervoxel != 0` and a
/// non-zero ground-truth label `gt(index, voxel)` (e.g. `|_, v| v.label` when the map was
/// labelled exactly).
pub fn supervoxel_metrics(
    map: &VoxelMap,
    gt: impl Fn(VoxelIndex, &Voxel) -> u8,
) -> SupervoxelMetrics {
    let mut voxels: HashMap<VoxelIndex, (u32, u8)> = HashMap::new();
    for (c, b) in map.block_coords().iter().zip(map.blocks()) {
        for (i, v) in b.voxels.iter().enumerate() {
            if v.supervoxel == 0 {
                continue;
            }
            let [x, y, z] = svseg_core::Block::local_coords(i);
            let w = [
                c[0] * 8 + x as i32,
                c[1] * 8 + y as i32,
                c[2] * 8 + z as i32,
            ];
            let label = gt(w, v);
            if label != 0 {
                voxels.insert(w, (v.supervoxel, label));
            }
        }
    }
    let n = voxels.len();
    if n == 0 {
        return SupervoxelMetrics::default();
    }
    let neighbours = |w: VoxelIndex| {
        (0..27)
            .filter(|&d| d != 13)
            .map(move |d| [w[0] + d % 3 - 1, w[1] + (d / 3) % 3 - 1, w[2] + d / 9 - 1])
    };
    let sv_boundary = |w: VoxelIndex, sv: u32| {
        neighbours(w).any(|q| voxels.get(&q).is_some_and(|&(s, _)| s != sv))
    };
    let (mut gt_boundary, mut recalled) = (0usize, 0usize);
    for (&w, &(sv, label)) in &voxels {
        if !neighbours(w).any(|q| voxels.get(&q).is_some_and(|&(_, l)| l != label)) {
            continue;
        }
        gt_boundary += 1;
        let near = sv_boundary(w, sv)
            || neighbours(w).any(|q| voxels.get(&q).is_some_and(|&(s, _)| sv_boundary(q, s)));
        recalled += usize::from(near);
    }
    let mut overlap: BTreeMap<(u32, u8), usize> = BTreeMap::new();
    let mut size: BTreeMap<u32, usize> = BTreeMap::new();
    for &(sv, label) in voxels.values() {
        *overlap.entry((sv, label)).or_default() += 1;
        *size.entry(sv).or_default() += 1;
    }
    let (mut pure, mut leak) = (0usize, 0usize);
    for (&sv, &s) in &size {
        let parts = overlap.range((sv, 0)..=(sv, u8::MAX)).map(|(_, &k)| k);
        pure += parts.clone().max().unwrap_or(0);
        leak += parts.map(|k| k.min(s - k)).sum::<usize>();
    }
    let (count, mean, size_cv) = spread(&size);
    SupervoxelMetrics {
        count,
        voxels: n,
        boundary_recall: if gt_boundary == 0 {
            1.0
        } else {
            recalled as f64 / gt_boundary as f64
        },
        undersegmentation_error: leak as f64 / n as f64,
        label_purity: pure as f64 / n as f64,
        mean_size: mean,
        size_cv,
    }
}

/// Sizes of the supervoxels over every assigned voxel, labelled or not: what a stream without
/// ground truth can be judged by.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct SupervoxelSizes {
    /// Supervoxels holding an assigned voxel.
    pub count: usize,
    /// Assigned voxels (`Voxel::supervoxel != 0`).
    pub voxels: usize,
    /// Mean supervoxel size, voxels.
    pub mean_size: f64,
    /// Coefficient of variation of supervoxel sizes.
    pub size_cv: f64,
}

/// Computes [`SupervoxelSizes`] over the voxels of `map` with `Voxel::supervoxel != 0`.
pub fn supervoxel_sizes(map: &VoxelMap) -> SupervoxelSizes {
    let mut size: BTreeMap<u32, usize> = BTreeMap::new();
    for v in map.blocks().iter().flat_map(|b| b.voxels.iter()) {
        if v.supervoxel != 0 {
            *size.entry(v.supervoxel).or_default() += 1;
        }
    }
    let (count, mean_size, size_cv) = spread(&size);
    SupervoxelSizes {
        count,
        voxels: size.values().sum(),
        mean_size,
        size_cv,
    }
}

/// Count, mean and coefficient of variation (population std / mean) of the sizes; zeros for
/// none.
fn spread(size: &BTreeMap<u32, usize>) -> (usize, f64, f64) {
    let count = size.len();
    if count == 0 {
        return (0, 0.0, 0.0);
    }
    let mean = size.values().sum::<usize>() as f64 / count as f64;
    let var = size
        .values()
        .map(|&s| (s as f64 - mean).powi(2))
        .sum::<f64>()
        / count as f64;
    (count, mean, var.sqrt() / mean)
}

/// Assigned voxels as points at their sample positions, coloured by supervoxel (a fixed hash of
/// the slot, so colours are stable across runs) and labelled with the voxel's label.
pub fn supervoxel_points(map: &VoxelMap) -> LabelledPoints {
    let s = map.voxel_size_m();
    let mut out = LabelledPoints::default();
    for (c, b) in map.block_coords().iter().zip(map.blocks()) {
        for (i, v) in b.voxels.iter().enumerate() {
            if v.supervoxel == 0 {
                continue;
            }
            let [x, y, z] = svseg_core::Block::local_coords(i);
            let w = [
                c[0] * 8 + x as i32,
                c[1] * 8 + y as i32,
                c[2] * 8 + z as i32,
            ];
            out.positions_m.push(w.map(|k| k as f32 * s));
            let h = v.supervoxel.wrapping_mul(0x9E37_79B9);
            out.colours
                .push([(h >> 24) as u8, (h >> 16) as u8, (h >> 8) as u8]);
            out.labels.push(v.label as u32);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use svseg_core::config::MapConfig;

    /// A 4×1×1 row of voxels: GT labels 1 1 2 2, supervoxels given per test.
    fn row(svs: [u32; 4]) -> VoxelMap {
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.01,
            max_blocks: 1,
        })
        .unwrap();
        map.find_or_allocate([0, 0, 0]);
        for (x, sv) in svs.into_iter().enumerate() {
            let v = map.voxel_mut([x as i32, 0, 0]).unwrap();
            v.supervoxel = sv;
            v.label = if x < 2 { 1 } else { 2 };
        }
        map
    }

    #[test]
    fn perfect_segmentation_scores_one() {
        let m = supervoxel_metrics(&row([1, 1, 2, 2]), |_, v| v.label);
        assert_eq!((m.count, m.voxels), (2, 4));
        assert_eq!(m.boundary_recall, 1.0);
        assert_eq!(m.undersegmentation_error, 0.0);
        assert_eq!(m.label_purity, 1.0);
        assert_eq!(m.size_cv, 0.0);
    }

    #[test]
    fn one_leaking_voxel_is_counted_by_hand() {
        // Supervoxel 1 = {x0, x1, x2} (labels 1 1 2), supervoxel 2 = {x3}.
        let m = supervoxel_metrics(&row([1, 1, 1, 2]), |_, v| v.label);
        assert_eq!(m.label_purity, 0.75);
        // s1: min(2, 1) + min(1, 2) = 2; s2: min(1, 0) = 0 → 2 / 4.
        assert_eq!(m.undersegmentation_error, 0.5);
        // GT boundary voxels x1, x2; SV boundary voxels x2, x3: x1 is next to x2 → recall 1.
        assert_eq!(m.boundary_recall, 1.0);
        // Sizes 3 and 1: mean 2, std 1.
        assert_eq!(m.size_cv, 0.5);
    }

    #[test]
    fn sizes_count_unlabelled_voxels_too() {
        let mut map = row([1, 1, 1, 2]);
        for x in 0..4 {
            map.voxel_mut([x, 0, 0]).unwrap().label = 0;
        }
        map.voxel_mut([5, 0, 0]).unwrap().supervoxel = 2;
        assert_eq!(supervoxel_metrics(&map, |_, v| v.label).count, 0);
        // Sizes 3 and 2: mean 2.5, std 0.5.
        let s = supervoxel_sizes(&map);
        assert_eq!(
            (s.count, s.voxels, s.mean_size, s.size_cv),
            (2, 5, 2.5, 0.2)
        );
        assert_eq!(supervoxel_sizes(&row([0; 4])), SupervoxelSizes::default());
    }

    #[test]
    fn a_single_supervoxel_misses_the_boundary() {
        let m = supervoxel_metrics(&row([5, 5, 5, 5]), |_, v| v.label);
        assert_eq!((m.count, m.boundary_recall, m.label_purity), (1, 0.0, 0.5));
        assert_eq!(supervoxel_points(&row([5, 5, 5, 5])).positions_m.len(), 4);
    }
}
