//! Camera model and the borrowed view of one RGB-D frame that every stage reads.

use crate::error::{Error, Result};
use nalgebra::{Isometry3, Point3, Vector3};

/// A rigid camera-to-world transform (`T_W_C`).
pub type Pose = Isometry3<f32>;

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
