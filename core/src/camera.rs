//! Camera model and the borrowed view of one RGB-D frame that every stage reads.

use crate::error::{Error, Result};
use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point3, Quaternion, Rotation3, Translation3, UnitQuaternion,
    Vector3,
};

/// A rigid camera-to-world transform (`T_W_C`).
pub type Pose = Isometry3<f32>;

/// Largest accepted deviation of `RᵀR` from identity. Dataset poses are written with a few
/// significant digits (7-Scenes reaches 1.4e-4), so anything within this is rounding.
pub const ORTHONORMAL_TOLERANCE: f64 = 1e-3;
/// Largest accepted absolute translation component of a pose, metres: far beyond any room,
/// building or campus a stream maps, and small enough that every accepted pose is finite and
/// representable as an f32 pose. Larger ones are corrupt (1e39 is not even a finite f32).
pub const MAX_TRANSLATION_M: f64 = 1e4;
/// Largest accepted deviation of the bottom row from `0 0 0 1`.
const BOTTOM_ROW_TOLERANCE: f64 = 1e-6;

/// Why a 4×4 camera-to-world matrix is not a usable pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PoseError {
    /// An entry is NaN or infinite.
    NonFinite,
    /// Not a rigid transform: `deviation` from it, and which test failed.
    NonRigid {
        /// How far the failing test is from rigid.
        deviation: f64,
        /// The failing test.
        reason: &'static str,
    },
    /// A translation component beyond [`MAX_TRANSLATION_M`].
    OutOfRange {
        /// The largest absolute translation component, metres.
        translation_m: f64,
    },
}

/// Checks that `m` is a finite rigid transform with a translation within
/// [`MAX_TRANSLATION_M`] and converts it to a `Pose`. The rotation is re-orthonormalised
/// (nearest rotation), so entries may move by up to the input's rounding.
pub fn pose_from_matrix(m: &Matrix4<f64>) -> core::result::Result<Pose, PoseError> {
    if !m.iter().all(|v| v.is_finite()) {
        return Err(PoseError::NonFinite);
    }
    let non_rigid = |deviation, reason| Err(PoseError::NonRigid { deviation, reason });
    let bottom = m.row(3) - nalgebra::RowVector4::new(0.0, 0.0, 0.0, 1.0);
    if bottom.amax() > BOTTOM_ROW_TOLERANCE {
        return non_rigid(bottom.amax(), "bottom row is not 0 0 0 1");
    }
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let orthonormal_deviation = (r.transpose() * r - Matrix3::identity()).amax();
    if orthonormal_deviation > ORTHONORMAL_TOLERANCE {
        return non_rigid(orthonormal_deviation, "rotation is not orthonormal");
    }
    if r.determinant() <= 0.0 {
        return non_rigid(r.determinant(), "rotation is a reflection");
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    let t = m.fixed_view::<3, 1>(0, 3).into_owned();
    check_translation(&t)?;
    Ok(pose_from_parts(&t, &rotation))
}

/// [`PoseError::OutOfRange`] when a component of `t` is beyond [`MAX_TRANSLATION_M`].
pub fn check_translation(t: &Vector3<f64>) -> core::result::Result<(), PoseError> {
    let translation_m = t.amax();
    match translation_m > MAX_TRANSLATION_M {
        true => Err(PoseError::OutOfRange { translation_m }),
        false => Ok(()),
    }
}

/// The f32 `Pose` of an f64 translation and rotation (the quaternion rounded to f32).
pub fn pose_from_parts(t: &Vector3<f64>, rotation: &UnitQuaternion<f64>) -> Pose {
    let q = rotation.quaternion().coords;
    let q_f32 = Quaternion::new(q.w as f32, q.x as f32, q.y as f32, q.z as f32);
    Pose::from_parts(
        Translation3::new(t.x as f32, t.y as f32, t.z as f32),
        UnitQuaternion::from_quaternion(q_f32),
    )
}

/// Pinhole intrinsics of the depth image (colour is registered to it by the readers).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length along x, pixels.
    pub fx: f32,
    /// Focal length along y, pixels.
    pub fy: f32,
    /// Principal point x, pixels.
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl Intrinsics {
    /// Number of pixels, `width * height`.
    pub fn pixel_count(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Checks that focal lengths and principal point are finite and the focal lengths positive.
    pub fn validate(&self) -> Result<()> {
        let finite = [self.fx, self.fy, self.cx, self.cy]
            .iter()
            .all(|v| v.is_finite());
        if !finite || self.fx <= 0.0 || self.fy <= 0.0 || self.width == 0 || self.height == 0 {
            return Err(Error::InvalidIntrinsics);
        }
        Ok(())
    }

    /// Projects a camera-frame point to continuous pixel coordinates (u right, v down).
    /// Returns `None` behind the camera.
    #[inline]
    pub fn project(&self, p_C: &Point3<f32>) -> Option<(f32, f32)> {
        if p_C.z <= 0.0 {
            return None;
        }
        let inv_z = 1.0 / p_C.z;
        Some((
            self.fx * p_C.x * inv_z + self.cx,
            self.fy * p_C.y * inv_z + self.cy,
        ))
    }

    /// Camera-frame ray direction (z = 1) through the centre of pixel `(u, v)`.
    #[inline]
    pub fn ray_C(&self, u: f32, v: f32) -> Vector3<f32> {
        Vector3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }
}

/// Luma (Rec. 601) of an sRGB colour, 0..1: the intensity photometric tracking compares.
#[inline]
pub fn luma(rgb: [u8; 3]) -> f32 {
    let [r, g, b] = rgb.map(f32::from);
    (0.299 * r + 0.587 * g + 0.114 * b) * (1.0 / 255.0)
}

/// Borrowed view of one RGB-D frame: depth, colour registered to the depth image, pose and
/// intrinsics. Buffers are row-major, `width * height` long.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    /// Depth in sensor units (`depth_unit_m` metres each); 0 means no measurement.
    pub depth: &'a [u16],
    /// Metres per depth unit (0.001 for millimetre depth).
    pub depth_unit_m: f32,
    /// RGB colour registered to the depth image, or `None` for depth-only input.
    pub colour: Option<&'a [[u8; 3]]>,
    /// Camera-to-world pose of this frame.
    pub T_W_C: Pose,
    /// Intrinsics of the depth image.
    pub intrinsics: Intrinsics,
}

impl Frame<'_> {
    /// Checks sizes, intrinsics and pose; every stage calls this before touching the map so a
    /// bad frame changes nothing.
    pub fn validate(&self) -> Result<()> {
        self.intrinsics.validate()?;
        let n = self.intrinsics.pixel_count();
        if self.depth.len() != n {
            return Err(Error::ImageSize {
                image: "depth",
                expected: n,
                actual: self.depth.len(),
            });
        }
        if let Some(colour) = self.colour {
            if colour.len() != n {
                return Err(Error::ImageSize {
                    image: "colour",
                    expected: n,
                    actual: colour.len(),
                });
            }
        }
        let t = &self.T_W_C.translation.vector;
        let q = self.T_W_C.rotation.coords;
        if !(t.iter().all(|v| v.is_finite()) && q.iter().all(|v| v.is_finite())) {
            return Err(Error::NonFinitePose);
        }
        if !(self.depth_unit_m.is_finite() && self.depth_unit_m > 0.0) {
            return Err(Error::InvalidConfig("depth_unit_m"));
        }
        Ok(())
    }
}
