//! Text matrices and poses: parse whitespace-separated numbers, reject non-finite and non-rigid
//! camera-to-world matrices, and convert the accepted ones to `Pose` (`Isometry3<f32>`).

use super::error::DatasetError;
use nalgebra::{Matrix4, Quaternion, UnitQuaternion, Vector3};
use std::path::Path;
use svseg_core::camera::{self, PoseError, MAX_TRANSLATION_M, ORTHONORMAL_TOLERANCE};
use svseg_core::Pose;

/// Parses exactly `out.len()` whitespace-separated numbers from `text` (the contents of `path`),
/// skipping `first_line - 1` lines. Errors give the 1-based line number.
pub(crate) fn parse_numbers(
    path: &Path,
    text: &str,
    first_line: usize,
    out: &mut [f64],
) -> Result<(), DatasetError> {
    let mut count = 0;
    for (line_index, line) in text.lines().enumerate().skip(first_line.saturating_sub(1)) {
        if count == out.len() {
            break;
        }
        for token in line.split_whitespace() {
            let value: f64 = token.parse().map_err(|_| {
                DatasetError::parse(path, line_index + 1, format!("not a number: {token:?}"))
            })?;
            let slot = out.get_mut(count).ok_or_else(|| {
                let msg = format!("more than {} numbers", count);
                DatasetError::parse(path, line_index + 1, msg)
            })?;
            *slot = value;
            count += 1;
        }
    }
    if count != out.len() {
        let msg = format!("expected {} numbers, found {count}", out.len());
        return Err(DatasetError::parse(path, first_line, msg));
    }
    Ok(())
}

/// Parses a 4x4 row-major matrix (16 numbers from `first_line` on).
pub(crate) fn parse_matrix4(
    path: &Path,
    text: &str,
    first_line: usize,
) -> Result<Matrix4<f64>, DatasetError> {
    let mut values = [0.0; 16];
    parse_numbers(path, text, first_line, &mut values)?;
    Ok(Matrix4::from_row_slice(&values))
}

/// Reads a pose file holding one 4x4 camera-to-world matrix into a rigid `Pose`; a missing file
/// is `MissingPose`. `text` is reused scratch.
pub(crate) fn read_pose_file(path: &Path, text: &mut String) -> Result<Pose, DatasetError> {
    text.clear();
    let read =
        std::fs::File::open(path).and_then(|mut f| std::io::Read::read_to_string(&mut f, text));
    match read {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(DatasetError::MissingPose {
            path: path.to_path_buf(),
        }),
        Err(e) => Err(DatasetError::io(path, e)),
        Ok(_) => {
            let m = parse_matrix4(path, text, 1)?;
            check_number_count(path, text, 16)?;
            pose_from_matrix(path, &m)
        }
    }
}

/// A pose file holds exactly `expected` numbers: anything after them (a 17th number, a second
/// matrix) means the file is not what it claims, so it is a `Parse` error at that line.
fn check_number_count(path: &Path, text: &str, expected: usize) -> Result<(), DatasetError> {
    let mut count = 0;
    for (index, line) in text.lines().enumerate() {
        count += line.split_whitespace().count();
        if count > expected {
            let msg = format!("more than the {expected} numbers of a pose");
            return Err(DatasetError::parse(path, index + 1, msg));
        }
    }
    Ok(())
}

/// [`camera::pose_from_matrix`], its errors naming `path`.
pub(crate) fn pose_from_matrix(path: &Path, m: &Matrix4<f64>) -> Result<Pose, DatasetError> {
    camera::pose_from_matrix(m).map_err(|e| pose_error(path, e))
}

/// Builds a `Pose` from a translation and a quaternion `(qx, qy, qz, qw)` as in TUM's
/// `groundtruth.txt`; the quaternion must be of unit norm within the orthonormal tolerance.
pub(crate) fn pose_from_quaternion(
    path: &Path,
    t: &Vector3<f64>,
    q_xyzw: [f64; 4],
) -> Result<Pose, DatasetError> {
    if !(t.iter().all(|v| v.is_finite()) && q_xyzw.iter().all(|v| v.is_finite())) {
        return Err(DatasetError::NonFinitePose {
            path: path.to_path_buf(),
        });
    }
    let [x, y, z, w] = q_xyzw;
    let q = Quaternion::new(w, x, y, z);
    let norm_deviation = (q.norm() - 1.0).abs();
    if norm_deviation > ORTHONORMAL_TOLERANCE {
        return Err(non_rigid(
            path,
            norm_deviation,
            "quaternion is not of unit norm",
        ));
    }
    camera::check_translation(t).map_err(|e| pose_error(path, e))?;
    Ok(camera::pose_from_parts(
        t,
        &UnitQuaternion::from_quaternion(q),
    ))
}

fn pose_error(path: &Path, e: PoseError) -> DatasetError {
    let path = path.to_path_buf();
    match e {
        PoseError::NonFinite => DatasetError::NonFinitePose { path },
        PoseError::NonRigid { deviation, reason } => DatasetError::NonRigidPose {
            path,
            deviation,
            reason,
        },
        PoseError::OutOfRange { translation_m } => DatasetError::PoseOutOfRange {
            path,
            translation_m,
            max_m: MAX_TRANSLATION_M,
        },
    }
}

fn non_rigid(path: &Path, deviation: f64, reason: &'static str) -> DatasetError {
    DatasetError::NonRigidPose {
        path: path.to_path_buf(),
        deviation,
        reason,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    const P: &str = "pose.txt";

    fn matrix(text: &str) -> Matrix4<f64> {
        parse_matrix4(Path::new(P), text, 1).unwrap()
    }

    #[test]
    fn rigid_matrix_converts_exactly() {
        // 90 degrees about z, then translate (1, 2, 3).
        let m = matrix("0 -1 0 1\n1 0 0 2\n0 0 1 3\n0 0 0 1\n");
        let pose = pose_from_matrix(Path::new(P), &m).unwrap();
        let back = pose.to_homogeneous();
        for (a, b) in back.iter().zip(m.iter()) {
            assert!((f64::from(*a) - b).abs() < 1e-6, "{back} vs {m}");
        }
    }

    #[test]
    fn rounded_rotation_is_reorthonormalised() {
        // A rotation written with 3 digits: accepted, and the result is exactly orthonormal.
        let m = matrix("0.866 -0.5 0 0\n0.5 0.866 0 0\n0 0 1 0\n0 0 0 1");
        let pose = pose_from_matrix(Path::new(P), &m).unwrap();
        let r = pose.rotation.to_rotation_matrix().into_inner();
        assert!((r.transpose() * r - Matrix3::identity()).amax() < 1e-6);
        assert!((f64::from(r[(0, 0)]) - 0.866).abs() < 1e-3);
    }

    #[test]
    fn bad_matrices_are_typed_errors() {
        let nan = matrix("nan 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1");
        let inf = matrix(
            "-inf -inf -inf -inf\n-inf -inf -inf -inf\n-inf -inf -inf -inf\n-inf -inf -inf -inf",
        );
        let scaled = matrix("2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1");
        let mirror = matrix("-1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1");
        let projective = matrix("1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0.5 1");
        let p = Path::new(P);
        assert!(matches!(
            pose_from_matrix(p, &nan),
            Err(DatasetError::NonFinitePose { .. })
        ));
        assert!(matches!(
            pose_from_matrix(p, &inf),
            Err(DatasetError::NonFinitePose { .. })
        ));
        for (m, why) in [
            (scaled, "rotation is not orthonormal"),
            (mirror, "rotation is a reflection"),
            (projective, "bottom row is not 0 0 0 1"),
        ] {
            match pose_from_matrix(p, &m) {
                Err(DatasetError::NonRigidPose { reason, path, .. }) => {
                    assert_eq!(reason, why);
                    assert_eq!(path, Path::new(P));
                }
                other => panic!("{other:?}"),
            }
        }
    }

    #[test]
    fn number_count_and_syntax_are_checked() {
        let p = Path::new(P);
        let mut out = [0.0; 4];
        let short = parse_numbers(p, "1 2\n3\n", 1, &mut out);
        assert!(matches!(short, Err(DatasetError::Parse { .. })));
        let long = parse_numbers(p, "1 2\n3 4 5\n", 1, &mut out);
        assert!(matches!(long, Err(DatasetError::Parse { line: 2, .. })));
        let word = parse_numbers(p, "skip me\n1 2 x 4", 2, &mut out);
        assert!(matches!(word, Err(DatasetError::Parse { line: 2, .. })));
        parse_numbers(p, "skip me\n1 2\n3 4\nextra", 2, &mut out).unwrap();
        assert_eq!(out, [1.0, 2.0, 3.0, 4.0]);
    }

    #[test]
    fn translations_beyond_the_bound_are_out_of_range() {
        let p = Path::new(P);
        let at = |t: &str| matrix(&format!("1 0 0 {t}\n0 1 0 0\n0 0 1 0\n0 0 0 1"));
        pose_from_matrix(p, &at("1e4")).unwrap();
        pose_from_matrix(p, &at("-1e4")).unwrap();
        for t in ["1e9", "-1.0001e4", "1e30", "1e39"] {
            match pose_from_matrix(p, &at(t)) {
                Err(DatasetError::PoseOutOfRange {
                    path,
                    translation_m,
                    max_m,
                }) => {
                    assert_eq!(path, p);
                    assert_eq!(translation_m, t.parse::<f64>().unwrap().abs());
                    assert_eq!(max_m, MAX_TRANSLATION_M);
                }
                other => panic!("{t}: {other:?}"),
            }
        }
        let far = Vector3::new(0.0, 2e4, 0.0);
        let q = pose_from_quaternion(p, &far, [0.0, 0.0, 0.0, 1.0]);
        assert!(
            matches!(q, Err(DatasetError::PoseOutOfRange { .. })),
            "{q:?}"
        );
    }

    #[test]
    fn a_pose_file_holds_exactly_16_numbers() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("0.txt");
        let mut text = String::new();
        let identity = "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
        std::fs::write(&file, format!("{identity}\n  \n")).unwrap();
        read_pose_file(&file, &mut text).unwrap();
        for (bad, line) in [
            (format!("{identity}5\n"), 5),
            ("1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1 7\n".to_string(), 4),
            (format!("{identity}{identity}"), 5),
        ] {
            std::fs::write(&file, bad).unwrap();
            match read_pose_file(&file, &mut text) {
                Err(DatasetError::Parse { path, line: l, .. }) => {
                    assert_eq!((path, l), (file.clone(), line))
                }
                other => panic!("{other:?}"),
            }
        }
        std::fs::write(&file, "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0\n").unwrap();
        assert!(matches!(
            read_pose_file(&file, &mut text),
            Err(DatasetError::Parse { .. })
        ));
    }

    #[test]
    fn quaternion_pose_matches_rotation() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let t = Vector3::new(1.0, 2.0, 3.0);
        let pose = pose_from_quaternion(Path::new(P), &t, [0.0, 0.0, h, h]).unwrap();
        let p = pose * nalgebra::Point3::new(1.0, 0.0, 0.0);
        assert!((p - nalgebra::Point3::new(1.0, 3.0, 3.0)).norm() < 1e-6);
        let bad = pose_from_quaternion(Path::new(P), &t, [0.0, 0.0, 1.0, 1.0]);
        assert!(matches!(bad, Err(DatasetError::NonRigidPose { .. })));
    }
}
