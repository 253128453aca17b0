//! Local geometry of a scan for splatting: for each point its k nearest neighbours through a
//! uniform grid hash, giving a disc radius (distance to the k-th neighbour, so neighbouring
//! discs overlap and flat surfaces render without holes) and, when the scan has none, a normal
//! by PCA over those neighbours (the eigenvector of the smallest covariance eigenvalue).

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rayon::prelude::*;
use std::collections::HashMap;

/// Neighbours used for radius and normal.
pub const K_NEIGHBOURS: usize = 6;

/// Disc radius and unit normal per point.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalGeometry {
    /// Disc radius per point, metres.
    pub radii_m: Vec<f32>,
    /// Unit normal per point (sign arbitrary when estimated).
    pub normals: Vec<Vector3<f32>>,
}

/// Radii (and normals where `normals` is `None`) for `positions_m`.
pub fn estimate_local_geometry(
    positions_m: &[Vector3<f32>],
    normals: Option<&[Vector3<f32>]>,
) -> LocalGeometry {
    let cell_m = grid_cell(positions_m);
    let key = |p: &Vector3<f32>| [p.x, p.y, p.z].map(|c| libm::floorf(c / cell_m) as i32);
    let mut cells: HashMap<[i32; 3], Vec<u32>> = HashMap::new();
    for (i, p) in positions_m.iter().enumerate() {
        cells.entry(key(p)).or_default().push(i as u32);
    }
    let per_point: Vec<(f32, Vector3<f32>)> = positions_m
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let c = key(p);
            let mut near: Vec<(f32, u32)> = Vec::with_capacity(64);
            for dz in -1..=1 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let Some(ids) = cells.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) else {
                            continue;
                        };
                        for &j in ids {
                            if j as usize != i {
                                near.push(((positions_m[j as usize] - p).norm_squared(), j));
                            }
                        }
                    }
                }
            }
            near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            near.truncate(K_NEIGHBOURS);
            let radius_m = near
                .last()
                .map_or(cell_m, |&(d2, _)| libm::sqrtf(d2).max(1e-3));
            let normal = match normals.and_then(|n| n.get(i)) {
                Some(n) if n.norm() > 0.0 => n.normalize(),
                _ => pca_normal(p, near.iter().map(|&(_, j)| positions_m[j as usize])),
            };
            (radius_m, normal)
        })
        .collect();
    LocalGeometry {
        radii_m: per_point.iter().map(|g| g.0).collect(),
        normals: per_point.iter().map(|g| g.1).collect(),
    }
}

/// A grid cell about three times the mean point spacing of a surface scan, so that a 3×3×3
/// neighbourhood holds well over k points: spacing ≈ sqrt(area per point), area estimated from
/// the points per occupied 0.2 m cell.
fn grid_cell(positions_m: &[Vector3<f32>]) -> f32 {
    let probe_m = 0.2;
    let mut occupied: HashMap<[i32; 3], u32> = HashMap::new();
    for p in positions_m {
        *occupied
            .entry([p.x, p.y, p.z].map(|c| libm::floorf(c / probe_m) as i32))
            .or_default() += 1;
    }
    let per_cell = positions_m.len() as f32 / occupied.len().max(1) as f32;
    (3.0 * probe_m / libm::sqrtf(per_cell.max(1.0))).clamp(0.005, 0.5)
}

/// Normal of the plane through `p` and its neighbours; +z when they do not span a plane.
fn pca_normal(p: &Vector3<f32>, neighbours: impl Iterator<Item = Vector3<f32>>) -> Vector3<f32> {
    let pts: Vec<Vector3<f32>> = core::iter::once(*p).chain(neighbours).collect();
    if pts.len() < 3 {
        return Vector3::z();
    }
    let mean = pts.iter().sum::<Vector3<f32>>() / pts.len() as f32;
    let cov = pts.iter().fold(Matrix3::zeros(), |acc, q| {
        let d = q - mean;
        acc + d * d.transpose()
    });
    let eig = SymmetricEigen::new(cov);
    let smallest = eig.eigenvalues.imin();
    let n = eig.eigenvectors.column(smallest).into_owned();
    if n.norm() > 0.0 {
        n.normalize()
    } else {
        Vector3::z()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plane_grid_gets_vertical_normals_and_spacing_radii() {
        // A 2 cm grid on the plane z = 1: normals ±z; the 6th neighbour is at 2√2 cm.
        let positions: Vec<Vector3<f32>> = (0..50 * 50)
            .map(|i| Vector3::new((i % 50) as f32 * 0.02, (i / 50) as f32 * 0.02, 1.0))
            .collect();
        let geometry = estimate_local_geometry(&positions, None);
        let interior = 25 * 50 + 25;
        assert!(geometry.normals[interior].z.abs() > 0.999);
        assert!((geometry.radii_m[interior] - 0.02 * core::f32::consts::SQRT_2).abs() < 1e-4);
        let given = vec![Vector3::x(); positions.len()];
        let kept = estimate_local_geometry(&positions, Some(&given));
        assert_eq!(kept.normals[interior], Vector3::x());
    }
}
