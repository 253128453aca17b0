//! Camera trajectory accuracy, the TUM RGB-D benchmark's way (Sturm et al., IROS 2012):
//! the absolute trajectory error (ATE) of the camera positions after the rigid alignment that
//! minimises it (Horn's method, by SVD as Umeyama; no scale), and the relative pose error (RPE)
//! of the motion over a fixed step of frames. Trajectories are TUM files,
//! `timestamp tx ty tz qx qy qz qw` per line (camera-to-world, `#` comments).

use crate::dataset::tum::{nearest, read_list};
use crate::dataset::DatasetError;
use nalgebra::{Isometry3, Matrix3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use std::io::Write;
use std::path::Path;

/// Largest accepted deviation of a quaternion's norm from 1: files write 4-7 digits.
const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// A camera trajectory: camera-to-world poses with their timestamps, in time order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trajectory {
    /// Seconds (or frame indices, for streams without time).
    pub timestamps: Vec<f64>,
    /// `T_W_C` of each timestamp.
    pub poses: Vec<Isometry3<f64>>,
}

impl Trajectory {
    /// Appends the engine's pose `T_W_C` at `timestamp`.
    pub fn push(&mut self, timestamp: f64, T_W_C: &svseg_core::Pose) {
        self.timestamps.push(timestamp);
        self.poses.push(T_W_C.cast::<f64>());
    }
}

/// The trajectory errors of an estimate against ground truth.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TrajectoryErrors {
    /// Estimated poses matched to a ground-truth pose (timestamps within `max_dt_s`).
    pub matched: usize,
    /// ATE: RMSE of the aligned position errors, metres.
    pub ate_rmse_m: f64,
    /// ATE: mean, median and largest aligned position error, metres.
    pub ate_mean_m: f64,
    /// See `ate_mean_m`.
    pub ate_median_m: f64,
    /// See `ate_mean_m`.
    pub ate_max_m: f64,
    /// RPE step, in matched frames.
    pub rpe_step: usize,
    /// RPE: RMSE of the translation of the relative error over `rpe_step`, metres.
    pub rpe_translation_rmse_m: f64,
    /// RPE: RMSE of the rotation angle of the relative error over `rpe_step`, degrees.
    pub rpe_rotation_rmse_deg: f64,
}

/// Why trajectories could not be read or compared.
#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    /// The file could not be read or parsed.
    #[error(transparent)]
    Read(#[from] DatasetError),
    /// A pose is not finite or its quaternion is not unit length.
    #[error("{path}:{line}: {message}")]
    BadPose {
        /// The file.
        path: std::path::PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// Fewer matched poses than the comparison needs.
    #[error("only {matched} estimated poses match a ground-truth timestamp; {needed} needed")]
    TooFewMatches {
        /// Matched poses.
        matched: usize,
        /// Needed: 3 for the alignment, and more than the RPE step.
        needed: usize,
    },
}

/// Reads a TUM trajectory file.
pub fn read_trajectory(path: &Path) -> Result<Trajectory, TrajectoryError> {
    let entries = read_list(path, 7)?;
    let mut trajectory = Trajectory {
        timestamps: Vec::with_capacity(entries.len()),
        poses: Vec::with_capacity(entries.len()),
    };
    for (t, fields, line) in &entries {
        let bad = |message: String| TrajectoryError::BadPose {
            path: path.to_path_buf(),
            line: *line,
            message,
        };
        let mut v = [0.0f64; 7];
        for (value, field) in v.iter_mut().zip(fields) {
            *value = field
                .parse()
                .map_err(|_| bad(format!("not a number: {field:?}")))?;
        }
        if !v.iter().all(|x| x.is_finite()) {
            return Err(bad("a pose value is not finite".into()));
        }
        let q = Quaternion::new(v[6], v[3], v[4], v[5]);
        if (q.norm() - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(bad(format!("quaternion norm {} is not 1", q.norm())));
        }
        let rotation = UnitQuaternion::from_quaternion(q);
        let pose = Isometry3::from_parts(Translation3::new(v[0], v[1], v[2]), rotation);
        trajectory.timestamps.push(*t);
        trajectory.poses.push(pose);
    }
    Ok(trajectory)
}

/// Writes `trajectory` as a TUM file (timestamps with 6 decimals, metres with 6).
pub fn write_trajectory(path: &Path, trajectory: &Trajectory) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(out, "# timestamp tx ty tz qx qy qz qw (camera-to-world)")?;
    for (t, pose) in trajectory.timestamps.iter().zip(&trajectory.poses) {
        let p = pose.translation.vector;
        let q = pose.rotation.quaternion().coords; // x, y, z, w
        writeln!(
            out,
            "{t:.6} {:.6} {:.6} {:.6} {:.7} {:.7} {:.7} {:.7}",
            p.x, p.y, p.z, q.x, q.y, q.z, q.w
        )?;
    }
    out.flush()
}

/// The rigid transform `T` minimising `Σ |dst_i − T src_i|²` (Horn / Umeyama without scale).
pub fn align_rigid(src: &[Point3<f64>], dst: &[Point3<f64>]) -> Isometry3<f64> {
    let n = src.len().min(dst.len()).max(1) as f64;
    let centroid = |ps: &[Point3<f64>]| ps.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let (cs, cd) = (centroid(src), centroid(dst));
    let h: Matrix3<f64> = src
        .iter()
        .zip(dst)
        .map(|(s, d)| (s.coords - cs) * (d.coords - cd).transpose())
        .sum();
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Isometry3::translation(cd.x - cs.x, cd.y - cs.y, cd.z - cs.z);
    };
    let v = v_t.transpose();
    let sign = (v * u.transpose()).determinant().signum();
    let r = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, sign)) * u.transpose();
    let rotation = UnitQuaternion::from_matrix(&r);
    let t = cd - rotation * cs;
    Isometry3::from_parts(Translation3::from(t), rotation)
}

/// ATE and RPE of `estimate` against `truth`: each estimated pose is matched to the
/// ground-truth pose nearest in time within 0.02 s (TUM's association; pass frame indices
/// as timestamps for streams without time), the positions aligned rigidly, and the RPE taken
/// over `rpe_step` matched frames.
pub fn trajectory_errors(
    truth: &Trajectory,
    estimate: &Trajectory,
    rpe_step: usize,
) -> Result<TrajectoryErrors, TrajectoryError> {
    let entries: Vec<_> = (truth.timestamps.iter().enumerate())
        .map(|(i, &t)| (t, Vec::new(), i))
        .collect();
    let pairs: Vec<(Isometry3<f64>, Isometry3<f64>)> = (estimate.timestamps.iter())
        .zip(&estimate.poses)
        .filter_map(|(&t, est)| nearest(&entries, t).map(|e| (truth.poses[e.2], *est)))
        .collect();
    let step = rpe_step.max(1);
    let needed = 3.max(step + 1);
    if pairs.len() < needed {
        return Err(TrajectoryError::TooFewMatches {
            matched: pairs.len(),
            needed,
        });
    }
    let gt_points: Vec<Point3<f64>> = pairs
        .iter()
        .map(|(g, _)| g.translation.vector.into())
        .collect();
    let est_points: Vec<Point3<f64>> = pairs
        .iter()
        .map(|(_, e)| e.translation.vector.into())
        .collect();
    let align = align_rigid(&est_points, &gt_points);
    let mut ate: Vec<f64> = (est_points.iter().zip(&gt_points))
        .map(|(e, g)| (align * e - g).norm())
        .collect();
    let rmse = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let ate_rmse_m = rmse(&ate);
    let ate_mean_m = ate.iter().sum::<f64>() / ate.len() as f64;
    ate.sort_by(f64::total_cmp);
    let (mut rpe_t, mut rpe_r) = (Vec::new(), Vec::new());
    for w in pairs.windows(step + 1) {
        let ((g0, e0), (g1, e1)) = (w[0], w[step]);
        let error = (g0.inverse() * g1).inverse() * (e0.inverse() * e1);
        rpe_t.push(error.translation.vector.norm());
        rpe_r.push(error.rotation.angle().to_degrees());
    }
    Ok(TrajectoryErrors {
        matched: pairs.len(),
        ate_rmse_m,
        ate_mean_m,
        ate_median_m: match ate.len() % 2 {
            1 => ate[ate.len() / 2],
            _ => 0.5 * (ate[ate.len() / 2 - 1] + ate[ate.len() / 2]),
        },
        ate_max_m: ate[ate.len() - 1],
        rpe_step: step,
        rpe_translation_rmse_m: rmse(&rpe_t),
        rpe_rotation_rmse_deg: rmse(&rpe_r),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trajectory(poses: Vec<Isometry3<f64>>) -> Trajectory {
        Trajectory {
            timestamps: (0..poses.len()).map(|i| i as f64).collect(),
            poses,
        }
    }

    fn at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
        Isometry3::translation(x, y, z)
    }

    #[test]
    fn a_rigidly_moved_estimate_has_no_error() {
        let truth = trajectory(
            (0..12)
                .map(|i| {
                    let a = i as f64 * 0.3;
                    let r = UnitQuaternion::from_euler_angles(0.1 * a, -0.2, a);
                    Isometry3::from_parts(Translation3::new(a.cos(), a.sin(), 0.1 * a), r)
                })
                .collect(),
        );
        let moved = Isometry3::from_parts(
            Translation3::new(3.0, -1.0, 0.5),
            UnitQuaternion::from_euler_angles(0.3, 0.2, -1.1),
        );
        let estimate = trajectory(truth.poses.iter().map(|p| moved * p).collect());
        let e = trajectory_errors(&truth, &estimate, 1).unwrap();
        assert_eq!(e.matched, 12);
        assert!(e.ate_rmse_m < 1e-9, "{e:?}");
        assert!(
            e.rpe_translation_rmse_m < 1e-9 && e.rpe_rotation_rmse_deg < 1e-6,
            "{e:?}"
        );
    }

    /// Four positions on a square with z offsets +d, +d, −d, −d on opposite corners: the
    /// offsets are uncorrelated with the positions, so the best alignment is the identity and
    /// every error is d: ATE RMSE = mean = max = d.
    #[test]
    fn ate_of_offsets_the_alignment_cannot_absorb_is_their_size() {
        let d = 0.05;
        let truth = trajectory(vec![
            at(1.0, 0.0, 0.0),
            at(-1.0, 0.0, 0.0),
            at(0.0, 1.0, 0.0),
            at(0.0, -1.0, 0.0),
        ]);
        let estimate = trajectory(vec![
            at(1.0, 0.0, d),
            at(-1.0, 0.0, d),
            at(0.0, 1.0, -d),
            at(0.0, -1.0, -d),
        ]);
        let e = trajectory_errors(&truth, &estimate, 1).unwrap();
        for v in [e.ate_rmse_m, e.ate_mean_m, e.ate_median_m, e.ate_max_m] {
            assert!((v - d).abs() < 1e-12, "{e:?}");
        }
    }

    /// Truth moves 1 m along x per frame, the estimate 1.1 m: every relative error is 0.1 m
    /// (RPE 0.1), or 0.2 m over two frames; no rotation error.
    #[test]
    fn rpe_of_an_overscaled_walk_is_the_excess_per_step() {
        let truth = trajectory((0..6).map(|i| at(i as f64, 0.0, 0.0)).collect());
        let estimate = trajectory((0..6).map(|i| at(1.1 * i as f64, 0.0, 0.0)).collect());
        let one = trajectory_errors(&truth, &estimate, 1).unwrap();
        assert!((one.rpe_translation_rmse_m - 0.1).abs() < 1e-12, "{one:?}");
        assert_eq!(one.rpe_rotation_rmse_deg, 0.0);
        let two = trajectory_errors(&truth, &estimate, 2).unwrap();
        assert!((two.rpe_translation_rmse_m - 0.2).abs() < 1e-12, "{two:?}");
    }

    #[test]
    fn unmatched_timestamps_and_bad_files_are_typed_errors() {
        let truth = trajectory((0..5).map(|i| at(i as f64, 0.0, 0.0)).collect());
        let mut late = truth.clone();
        late.timestamps.iter_mut().for_each(|t| *t += 0.5);
        assert!(matches!(
            trajectory_errors(&truth, &late, 1),
            Err(TrajectoryError::TooFewMatches {
                matched: 0,
                needed: 3
            })
        ));
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("t.txt");
        for (text, what) in [
            ("0 1 2 3 0 0 0 1\n1 nan 2 3 0 0 0 1\n", "not finite"),
            ("0 1 2 3 0 0 0 2\n", "quaternion norm"),
            ("0 1 2 3 0 0 x 1\n", "not a number"),
        ] {
            std::fs::write(&file, text).unwrap();
            let e = read_trajectory(&file).unwrap_err();
            assert!(e.to_string().contains(what), "{e}");
        }
        std::fs::write(&file, "0 1 2\n").unwrap();
        assert!(matches!(
            read_trajectory(&file),
            Err(TrajectoryError::Read(_))
        ));
    }

    #[test]
    fn written_trajectories_read_back_within_the_printed_digits() {
        let truth = trajectory(
            (0..4)
                .map(|i| {
                    let r = UnitQuaternion::from_euler_angles(0.1, 0.2 * i as f64, -0.3);
                    Isometry3::from_parts(Translation3::new(0.5, -1.25, i as f64 / 3.0), r)
                })
                .collect(),
        );
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("trajectory.txt");
        write_trajectory(&file, &truth).unwrap();
        let back = read_trajectory(&file).unwrap();
        assert_eq!(back.timestamps, truth.timestamps);
        for (a, b) in back.poses.iter().zip(&truth.poses) {
            assert!((a.translation.vector - b.translation.vector).norm() < 1e-6);
            assert!(a.rotation.angle_to(&b.rotation) < 1e-6);
        }
    }
}
