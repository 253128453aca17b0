//! A predicted label per ground-truth point, from a labelled voxel map, a label array (npy or
//! ScanNet benchmark txt) or a labelled PLY. A GT point with nothing to take a label from is a
//! miss: it is predicted 0 (unlabelled), which the confusion matrix counts as a false negative.

use super::label_files::{read_benchmark_txt, read_label_npy};
use super::{EvalError, Result};
use crate::points::{read_points, LabelledPoints};
use rayon::prelude::*;
use std::collections::HashMap;
use std::path::Path;
use svseg_core::map::VoxelIndex;
use svseg_core::VoxelMap;

/// Search radius of the map transfer, in voxel sizes (ScanNet-style scoring in `evaluation.md`).
pub const MAP_SEARCH_RADIUS_VOX: i32 = 2;

/// Each point takes the label `label_of(voxel)` of the nearest surface voxel (weight > 0,
/// |sdf| < 1, i.e. inside the truncation band) with a label ≠ 0 whose sample position
/// `index · voxel_size_m` is within 2 voxel sizes; else 0. Ties go to the first voxel in
/// x-fastest scan order. `label_of(index, voxel)` is `|_, v| v.label` for the fused 2D
/// labels, or `Engine::output_label(index)` for an engine's output labels.
///
/// Simplification: "surface" is the truncation band, not a zero-crossing test; the band is
/// where max-pooled labels are written, so it is what the map claims to know.
pub fn labels_from_map(
    map: &VoxelMap,
    points_m: &[[f32; 3]],
    label_of: impl Fn(VoxelIndex, &svseg_core::Voxel) -> u8 + Sync,
) -> Vec<u32> {
    let inv_voxel = 1.0 / map.voxel_size_m();
    points_m
        .par_iter()
        .map(|p_m| {
            nearest_voxel(map, p_m.map(|c| c * inv_voxel), |i, v| label_of(i, v) != 0)
                .map_or(0, |(i, v)| u32::from(label_of(i, v)))
        })
        .collect()
}

/// Whether each point lies within 2 voxel sizes of an observed voxel near the fused surface
/// (weight > 0, |sdf| < 0.5: within half a truncation of the zero crossing), labelled or not:
/// the part of the scene reconstructed so far, which online figures are scored on
/// (`evaluation.md`, "Online curves").
pub fn observed_from_map(map: &VoxelMap, points_m: &[[f32; 3]]) -> Vec<bool> {
    let inv_voxel = 1.0 / map.voxel_size_m();
    points_m
        .par_iter()
        .map(|p_m| {
            nearest_voxel(map, p_m.map(|c| c * inv_voxel), |_, v| v.sdf().abs() < 0.5).is_some()
        })
        .collect()
}

/// For each point, `None` when [`observed_from_map`] says it is not in the reconstructed part,
/// else the label [`labels_from_map`] gives it: both in one search, for the curve over a
/// stream, which scores only the reconstructed part and does so every few frames.
pub fn observed_labels_from_map(
    map: &VoxelMap,
    points_m: &[[f32; 3]],
    label_of: impl Fn(VoxelIndex, &svseg_core::Voxel) -> u8 + Sync,
) -> Vec<Option<u32>> {
    let inv_voxel = 1.0 / map.voxel_size_m();
    points_m
        .par_iter()
        .map(|p_m| {
            let (mut observed, mut best) = (false, None::<(f32, u8)>);
            for_each_near(map, p_m.map(|c| c * inv_voxel), |v, voxel, d2| {
                observed |= voxel.sdf().abs() < 0.5;
                if best.is_none_or(|(bd, _)| d2 < bd) {
                    match label_of(v, voxel) {
                        0 => {}
                        l => best = Some((d2, l)),
                    }
                }
            });
            observed.then(|| best.map_or(0, |(_, l)| u32::from(l)))
        })
        .collect()
}

/// The nearest surface voxel (weight > 0, |sdf| < 1) within the search radius that `accept`
/// takes; ties go to the first in x-fastest scan order.
fn nearest_voxel(
    map: &VoxelMap,
    p_vox: [f32; 3],
    accept: impl Fn(VoxelIndex, &svseg_core::Voxel) -> bool,
) -> Option<(VoxelIndex, &svseg_core::Voxel)> {
    let mut best: Option<(f32, VoxelIndex, &svseg_core::Voxel)> = None;
    for_each_near(map, p_vox, |v, voxel, d2| {
        if best.is_none_or(|(bd, ..)| d2 < bd) && accept(v, voxel) {
            best = Some((d2, v, voxel));
        }
    });
    best.map(|(_, i, v)| (i, v))
}

/// Calls `f(index, voxel, squared distance in voxels)` for every surface voxel (weight > 0,
/// |sdf| < 1) within the search radius of `p_vox`, in x-fastest scan order.
fn for_each_near<'m>(
    map: &'m VoxelMap,
    p_vox: [f32; 3],
    mut f: impl FnMut(VoxelIndex, &'m svseg_core::Voxel, f32),
) {
    if !p_vox.iter().all(|c| c.is_finite()) {
        return;
    }
    let r = MAP_SEARCH_RADIUS_VOX as f32;
    let lo = p_vox.map(|c| (c - r).ceil() as i32);
    let hi = p_vox.map(|c| (c + r).floor() as i32);
    // The search box spans at most two blocks per axis: look them up once, not per voxel (a
    // point far from the map then costs a few hash probes, not 125), and stop early when none
    // exists.
    let block_lo = lo.map(|c| c >> 3);
    let mut blocks: [Option<&svseg_core::map::Block>; 8] = [None; 8];
    for (k, slot) in blocks.iter_mut().enumerate() {
        let d = [k & 1, (k >> 1) & 1, k >> 2].map(|d| d as i32);
        let b = [0, 1, 2].map(|a| block_lo[a] + d[a]);
        if (0..3).all(|a| b[a] <= hi[a] >> 3) {
            *slot = map.find_block(b).map(|i| map.block(i));
        }
    }
    if blocks.iter().all(Option::is_none) {
        return;
    }
    for z in lo[2]..=hi[2] {
        for y in lo[1]..=hi[1] {
            for x in lo[0]..=hi[0] {
                let v: VoxelIndex = [x, y, z];
                let d = [0, 1, 2].map(|a| ((v[a] >> 3) - block_lo[a]) as usize);
                let Some(block) = blocks.get(d[0] + 2 * d[1] + 4 * d[2]).copied().flatten() else {
                    continue;
                };
                let (_, local) = VoxelMap::split_voxel_index(v);
                let Some(voxel) = block.voxels.get(local) else {
                    continue;
                };
                if voxel.weight == 0 || voxel.sdf().abs() >= 1.0 {
                    continue;
                }
                let d2: f32 = (0..3).map(|a| (v[a] as f32 - p_vox[a]).powi(2)).sum();
                if d2 <= r * r {
                    f(v, voxel, d2);
                }
            }
        }
    }
}

/// Each target takes the label of the nearest source point with a non-zero label within
/// `radius_m`, else 0. A uniform grid hash with cells of `radius_m` finds the candidates in the
/// 27 cells around the target. Ties go to the lower source index, so of source points at the
/// same position only the first is kept: a file of many copies of one point is not an
/// all-pairs search.
pub fn labels_from_points(
    source: &LabelledPoints,
    targets_m: &[[f32; 3]],
    radius_m: f32,
) -> Vec<u32> {
    let inv_cell = 1.0 / radius_m;
    let cell_of = |p: &[f32; 3]| p.map(|c| (c * inv_cell).floor() as i32);
    let mut grid: HashMap<[i32; 3], Vec<u32>> = HashMap::new();
    let mut seen = std::collections::HashSet::new();
    for (i, (p, &label)) in source.positions_m.iter().zip(&source.labels).enumerate() {
        if label != 0 && p.iter().all(|c| c.is_finite()) && seen.insert(p.map(f32::to_bits)) {
            grid.entry(cell_of(p)).or_default().push(i as u32);
        }
    }
    let r2 = radius_m * radius_m;
    targets_m
        .par_iter()
        .map(|t| {
            if !t.iter().all(|c| c.is_finite()) {
                return 0;
            }
            let c = cell_of(t);
            let mut best: Option<(f32, u32)> = None;
            for dz in -1..=1 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let key = [
                            c[0].saturating_add(dx),
                            c[1].saturating_add(dy),
                            c[2].saturating_add(dz),
                        ];
                        for &i in grid.get(&key).map(Vec::as_slice).unwrap_or(&[]) {
                            let s = source.positions_m[i as usize];
                            let d2: f32 = (0..3).map(|a| (s[a] - t[a]).powi(2)).sum();
                            let closer =
                                best.is_none_or(|(bd, bi)| d2 < bd || (d2 == bd && i < bi));
                            if d2 <= r2 && closer {
                                best = Some((d2, i));
                            }
                        }
                    }
                }
            }
            best.map_or(0, |(_, i)| source.labels[i as usize])
        })
        .collect()
}

/// Accepted transfer radii, metres (checked for every prediction format). Below 0.1 mm or
/// above 1 m the grid degenerates: at 1e30 m, or at 1e-30 m where cell indices saturate,
/// every point lands in one cell and the search is all pairs, which never finishes on a scan.
pub const TRANSFER_RADIUS_RANGE_M: (f32, f32) = (1e-4, 1.0);

/// The prediction for the points of `gt` from a file: `.npy` label array, `.txt` benchmark
/// file (both must have one label per GT point), or `.ply` with a `label` property (transferred
/// by [`labels_from_points`] within `radius_m`).
pub fn read_prediction(path: &Path, gt: &LabelledPoints, radius_m: f32) -> Result<Vec<u32>> {
    let (min, max) = TRANSFER_RADIUS_RANGE_M;
    if !(min..=max).contains(&radius_m) {
        return Err(EvalError::InvalidRadius { radius_m });
    }
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let labels = if name.ends_with(".npy") {
        read_label_npy(path)?
    } else if name.ends_with(".txt") {
        read_benchmark_txt(path)?
    } else if name.ends_with(".ply") {
        labels_from_points(&read_points(path)?, &gt.positions_m, radius_m)
    } else {
        return Err(EvalError::UnknownPredictionFormat { path: path.into() });
    };
    if labels.len() != gt.labels.len() {
        return Err(EvalError::LengthMismatch {
            path: path.into(),
            gt: gt.labels.len(),
            pred: labels.len(),
        });
    }
    Ok(labels)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::label_files::write_benchmark_txt;
    use crate::points::write_points_ply;
    use svseg_core::config::MapConfig;

    /// Voxel size 0.1 m. Labelled surface voxels: [10,10,10] chair (5), [13,10,10] table (7),
    /// [16,10,10] window (9, next block), [-1,0,0] floor (2). Decoys that must be skipped:
    /// [10,12,10] labelled but unobserved, [10,8,10] labelled but |sdf| = 1.
    fn hand_map() -> VoxelMap {
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.1,
            max_blocks: 16,
        })
        .unwrap();
        let voxels = [
            ([10, 10, 10], 5, 1, 0),
            ([13, 10, 10], 7, 3, 1000),
            ([16, 10, 10], 9, 1, -1000),
            ([-1, 0, 0], 2, 1, 0),
            ([10, 12, 10], 3, 0, 0),
            ([10, 8, 10], 4, 1, 32767),
        ];
        for (v, label, weight, tsdf) in voxels {
            map.find_or_allocate(VoxelMap::split_voxel_index(v).0);
            let voxel = map.voxel_mut(v).unwrap();
            (voxel.label, voxel.weight, voxel.tsdf) = (label, weight, tsdf);
        }
        map
    }

    #[test]
    fn map_transfer_takes_the_nearest_surface_voxel_within_two_voxels() {
        let map = hand_map();
        let cases: [([f32; 3], u32); 9] = [
            ([1.0, 1.0, 1.0], 5),      // on the chair voxel
            ([1.1, 1.0, 1.0], 5),      // 1 vox from chair, 2 from table
            ([1.0, 1.19, 1.0], 5),     // 1.9 vox; the nearer unobserved voxel is skipped
            ([1.0, 0.82, 1.0], 5),     // 1.8 vox; the nearer |sdf| = 1 voxel is skipped
            ([1.0, 1.0, 1.21], 0),     // 2.1 vox from everything: a miss
            ([1.42, 1.0, 1.0], 7),     // table 1.2 vox, window 1.8 vox
            ([1.75, 1.0, 1.0], 9),     // window 1.5 vox, across the block boundary
            ([-0.12, 0.0, 0.0], 2),    // negative voxel indices
            ([f32::NAN, 1.0, 1.0], 0), // not a position: a miss
        ];
        let points: Vec<[f32; 3]> = cases.iter().map(|c| c.0).collect();
        let expected: Vec<u32> = cases.iter().map(|c| c.1).collect();
        assert_eq!(labels_from_map(&map, &points, |_, v| v.label), expected);
    }

    #[test]
    fn scannet_vertices_voxelised_at_2cm_transfer_back_without_misses() {
        let Some(data) = crate::shared_data_dir() else {
            eprintln!("skipped: ../shared/data not found");
            return;
        };
        let gt = read_points(&data.join("scannet-scene0000/scene0000_00_vert_all.npy")).unwrap();
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.02,
            max_blocks: 1 << 15,
        })
        .unwrap();
        // Every vertex of an evaluated class writes its label into the voxel it rounds to (last
        // one wins).
        let classes = crate::eval::ClassList::scannet20();
        for (p, &label) in gt.positions_m.iter().zip(&gt.labels) {
            let v = p.map(|c| (c / 0.02).round() as i32);
            if classes.index_of(label).is_none() {
                continue;
            }
            map.find_or_allocate(VoxelMap::split_voxel_index(v).0);
            let voxel = map.voxel_mut(v).unwrap();
            (voxel.label, voxel.weight) = (label as u8, 1);
        }
        let pred = labels_from_map(&map, &gt.positions_m, |_, v| v.label);
        let mut confusion = crate::eval::Confusion::new(&classes);
        confusion
            .accumulate(Path::new("map"), &gt.labels, &pred)
            .unwrap();
        let m = confusion.metrics();
        // Each labelled vertex is ≤ 0.87 voxel from its own voxel, so nothing is missed; only
        // vertices sharing a voxel with another class can be wrong.
        assert_eq!(m.missed_points, 0);
        assert!(m.overall_acc > 0.99 && m.miou > 0.99, "{m:?}");
        eprintln!(
            "scene0000_00 via a 2 cm map: OA {:.4}, mIoU {:.4}",
            m.overall_acc, m.miou
        );
    }

    #[test]
    fn copies_of_one_point_keep_the_first_label_without_an_all_pairs_search() {
        let n = 200_000;
        let source = LabelledPoints {
            positions_m: vec![[1.0, 2.0, 3.0]; n],
            colours: vec![[0; 3]; n],
            normals: None,
            labels: (0..n as u32).map(|i| 1 + i % 7).collect(),
        };
        let targets = vec![[1.01, 2.0, 3.0]; n];
        // Without the de-duplication this is 4e10 distance tests; with it, one per target.
        let labels = labels_from_points(&source, &targets, 0.05);
        assert!(labels.iter().all(|&l| l == 1), "the first copy's label");
    }

    #[test]
    fn ply_transfer_takes_the_nearest_labelled_point_within_the_radius() {
        let source = LabelledPoints {
            positions_m: vec![[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.05, 0.0, 0.0]],
            colours: vec![[0; 3]; 3],
            normals: None,
            labels: vec![1, 2, 0], // the unlabelled point in the middle is no candidate
        };
        let gt = LabelledPoints {
            positions_m: vec![
                [0.04, 0.0, 0.0],
                [0.06, 0.0, 0.0],
                [0.13, 0.0, 0.0],
                [-0.049, 0.0, 0.0],
                [0.5, 0.0, 0.0],
            ],
            labels: vec![1; 5],
            ..Default::default()
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("pred.ply");
        write_points_ply(&path, &source).unwrap();
        assert_eq!(
            read_prediction(&path, &gt, 0.05).unwrap(),
            vec![1, 2, 2, 1, 0]
        );
        for radius_m in [0.0, 1e-30, 9e-5, 1.01, 1e30, f32::NAN] {
            assert!(
                matches!(
                    read_prediction(&path, &gt, radius_m),
                    Err(EvalError::InvalidRadius { .. })
                ),
                "{radius_m}"
            );
        }
        read_prediction(&path, &gt, 1e-4).unwrap();
        read_prediction(&path, &gt, 1.0).unwrap();
        // Checked whatever the format, so a bad setting never passes unnoticed.
        let txt = dir.path().join("pred.txt");
        write_benchmark_txt(&txt, &[1; 5]).unwrap();
        assert!(matches!(
            read_prediction(&txt, &gt, 1e30),
            Err(EvalError::InvalidRadius { .. })
        ));
    }

    #[test]
    fn bad_predictions_give_typed_errors() {
        let dir = tempfile::tempdir().unwrap();
        let txt = dir.path().join("short.txt");
        let gt = LabelledPoints {
            positions_m: vec![[0.0; 3]; 3],
            labels: vec![1, 2, 3],
            ..Default::default()
        };
        std::fs::write(&txt, "1\n2\n").unwrap();
        assert!(matches!(
            read_prediction(&txt, &gt, 0.05),
            Err(EvalError::LengthMismatch { gt: 3, pred: 2, .. })
        ));
        // npy of a signed dtype: -1 (Pointcept's ignore) reads as unlabelled.
        let npy = dir.path().join("pred.npy");
        npyz::to_file_1d(&npy, [5i16, -1, 39]).unwrap();
        assert_eq!(read_prediction(&npy, &gt, 0.05).unwrap(), vec![5, 0, 39]);
        npyz::to_file_1d(&npy, [5.0f32, 1.0, 2.0]).unwrap();
        assert!(matches!(
            read_prediction(&npy, &gt, 0.05),
            Err(EvalError::Points(_))
        ));
        assert!(matches!(
            read_prediction(&dir.path().join("pred.bin"), &gt, 0.05),
            Err(EvalError::UnknownPredictionFormat { .. })
        ));
    }
}
