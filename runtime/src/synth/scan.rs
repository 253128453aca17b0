//! Camera paths for rendered scans: an automatic walk through the scan's free floor space, or
//! poses read from a file (one 4x4 camera-to-world matrix per frame, 16 numbers each, row-major)
//! or a ScanNet `pose/` folder (`0.txt`, `1.txt`, ...).

use super::stream::FPS;
use super::trajectory::{walk, FreeGrid};
use super::SynthError;
use nalgebra::{Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};
use std::path::Path;
use svseg_core::Pose;

/// Floor grid of a scan: a 20 cm cell is free when floor was scanned there (a point within
/// 15 cm of the floor height, the 2nd percentile of z) and no point between knee and head
/// height (0.25-2.0 m above the floor) lies within 0.4 m. Returns the grid and the floor height.
pub fn scan_free_grid(positions_m: &[Vector3<f32>]) -> (FreeGrid, f32) {
    let mut zs: Vec<f32> = positions_m.iter().map(|p| p.z).collect();
    zs.sort_by(f32::total_cmp);
    let floor_m = zs.get(zs.len() / 50).copied().unwrap_or(0.0);
    let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
    for p in positions_m {
        lo = [lo[0].min(p.x), lo[1].min(p.y)];
        hi = [hi[0].max(p.x), hi[1].max(p.y)];
    }
    let cell_m = 0.2;
    let nx = (((hi[0] - lo[0]) / cell_m).ceil() as usize).clamp(1, 4096);
    let ny = (((hi[1] - lo[1]) / cell_m).ceil() as usize).clamp(1, 4096);
    let index = |p: &Vector3<f32>| {
        let ix = (((p.x - lo[0]) / cell_m) as usize).min(nx - 1);
        let iy = (((p.y - lo[1]) / cell_m) as usize).min(ny - 1);
        iy * nx + ix
    };
    let (mut floor, mut blocked) = (vec![false; nx * ny], vec![false; nx * ny]);
    for p in positions_m {
        let height = p.z - floor_m;
        if height < 0.15 {
            floor[index(p)] = true;
        } else if (0.25..2.0).contains(&height) {
            blocked[index(p)] = true;
        }
    }
    let reach = 2isize;
    let grid = FreeGrid::from_fn(lo, cell_m, nx, ny, |x, y| {
        let (ix, iy) = (
            ((x - lo[0]) / cell_m) as isize,
            ((y - lo[1]) / cell_m) as isize,
        );
        let near_blocked = (-reach..=reach).any(|dy| {
            (-reach..=reach).any(|dx| {
                let (cx, cy) = (ix + dx, iy + dy);
                cx < 0
                    || cy < 0
                    || cx >= nx as isize
                    || cy >= ny as isize
                    || blocked[cy as usize * nx + cx as usize]
            })
        });
        floor[iy as usize * nx + ix as usize] && !near_blocked
    });
    (grid, floor_m)
}

/// An automatic walk through the scan at eye height above its floor.
pub fn scan_walk(
    positions_m: &[Vector3<f32>],
    seed: u64,
    frames: usize,
    what: &Path,
) -> Result<Vec<Pose>, SynthError> {
    let (grid, floor_m) = scan_free_grid(positions_m);
    let mut poses = walk(&grid, seed, frames, FPS).ok_or_else(|| SynthError::NoFreeSpace {
        what: what.display().to_string(),
    })?;
    for pose in &mut poses {
        pose.translation.vector.z += floor_m;
    }
    Ok(poses)
}

/// Reads camera-to-world poses from a matrix file or a ScanNet pose folder.
pub fn read_poses(path: &Path) -> Result<Vec<Pose>, SynthError> {
    let fail = |message: String| SynthError::Poses {
        path: path.into(),
        message,
    };
    let folder = if path.join("pose").is_dir() {
        path.join("pose")
    } else {
        path.to_path_buf()
    };
    let mut texts = Vec::new();
    if folder.is_dir() {
        while let Ok(text) = std::fs::read_to_string(folder.join(format!("{}.txt", texts.len()))) {
            texts.push(text);
        }
    } else {
        texts.push(std::fs::read_to_string(path).map_err(|e| fail(e.to_string()))?);
    }
    let numbers: Vec<f32> = texts
        .iter()
        .flat_map(|t| t.split_whitespace())
        .map(|s| s.parse::<f32>().map_err(|e| fail(format!("'{s}': {e}"))))
        .collect::<Result<_, _>>()?;
    if numbers.is_empty() || !numbers.len().is_multiple_of(16) {
        return Err(fail(format!(
            "{} numbers, expected a non-zero multiple of 16",
            numbers.len()
        )));
    }
    numbers
        .chunks_exact(16)
        .enumerate()
        .map(|(i, m)| {
            if m.iter().any(|v| !v.is_finite()) {
                return Err(fail(format!("pose {i} is not finite")));
            }
            let m = Matrix4::from_row_slice(m);
            let r: Matrix3<f32> = m.fixed_view::<3, 3>(0, 0).into_owned();
            let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
            Ok(Pose::from_parts(
                Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
                rotation,
            ))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_file_round_trips_and_rejects_bad_input() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("poses.txt");
        let text = "0 -1 0 1.5\n1 0 0 2\n0 0 1 0.5\n0 0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
        std::fs::write(&path, text).unwrap();
        let poses = read_poses(&path).unwrap();
        assert_eq!(poses.len(), 2);
        let m = poses[0].to_homogeneous();
        assert!((m[(0, 1)] + 1.0).abs() < 1e-6 && (m[(1, 3)] - 2.0).abs() < 1e-6);
        std::fs::write(&path, "1 0 0\n").unwrap();
        assert!(matches!(read_poses(&path), Err(SynthError::Poses { .. })));
        std::fs::write(&path, text.replace("1.5", "-inf")).unwrap();
        assert!(matches!(read_poses(&path), Err(SynthError::Poses { .. })));
    }
}
