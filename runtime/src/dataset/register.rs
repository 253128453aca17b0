//! Registration of a colour image to the depth image's pixel grid.
//!
//! Per depth pixel: back-project with the depth intrinsics and its depth, move the point into
//! the colour camera, project with the colour intrinsics and take the nearest colour pixel.
//! Pixels without depth are mapped as points at infinity (rotation only), which is exact for
//! far surfaces and a fair guess otherwise. This is the nearest-neighbour simplification of
//! ScanNet's and Open3D's registration (no occlusion test, no interpolation).

use nalgebra::Point3;
use svseg_core::{Intrinsics, Pose};

/// Where the colour camera sits relative to the depth camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColourCalibration {
    /// Intrinsics of the colour image, with its own width and height.
    pub intrinsics: Intrinsics,
    /// Depth-camera frame to colour-camera frame. From ScanNet extrinsics `E` (camera to rig),
    /// `T_C_D = E_colour⁻¹ · E_depth`; identity when the files are absent.
    pub T_C_D: Pose,
}

impl ColourCalibration {
    /// True when colour already lies on the depth grid (same size, intrinsics, no offset), so
    /// registration is a copy.
    pub fn is_identity_for(&self, depth_intrinsics: &Intrinsics) -> bool {
        self.intrinsics == *depth_intrinsics && self.T_C_D == Pose::identity()
    }
}

/// Resamples `colour` (laid out by `calibration.intrinsics`) onto the depth grid of
/// `depth_intrinsics`, writing `out` (resized to the depth pixel count). Pixels that project
/// outside the colour image are black. Caller guarantees `depth` and `colour` sizes match their
/// intrinsics.
pub fn register_colour(
    depth: &[u16],
    depth_unit_m: f32,
    depth_intrinsics: &Intrinsics,
    colour: &[[u8; 3]],
    calibration: &ColourCalibration,
    out: &mut Vec<[u8; 3]>,
) {
    out.clear();
    if calibration.is_identity_for(depth_intrinsics) {
        out.extend_from_slice(colour);
        return;
    }
    let colour_intrinsics = &calibration.intrinsics;
    let (w_c, h_c) = (
        colour_intrinsics.width as i64,
        colour_intrinsics.height as i64,
    );
    let width = depth_intrinsics.width.max(1) as usize;
    out.extend(depth.iter().enumerate().map(|(i, &d)| {
        let (u, v) = ((i % width) as f32, (i / width) as f32);
        let ray_D = depth_intrinsics.ray_C(u, v);
        let p_C = if d == 0 {
            Point3::from(calibration.T_C_D.rotation * ray_D)
        } else {
            calibration.T_C_D * Point3::from(ray_D * (f32::from(d) * depth_unit_m))
        };
        let Some((u_c, v_c)) = colour_intrinsics.project(&p_C) else {
            return [0; 3];
        };
        let (u_c, v_c) = (u_c.round() as i64, v_c.round() as i64);
        if (0..w_c).contains(&u_c) && (0..h_c).contains(&v_c) {
            colour
                .get((v_c * w_c + u_c) as usize)
                .copied()
                .unwrap_or([0; 3])
        } else {
            [0; 3]
        }
    }));
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn intrinsics(f: f32, c: f32, w: u32, h: u32) -> Intrinsics {
        Intrinsics {
            fx: f,
            fy: f,
            cx: c,
            cy: c,
            width: w,
            height: h,
        }
    }

    /// A colour pattern that identifies its pixel.
    fn pattern(w: u32, h: u32) -> Vec<[u8; 3]> {
        (0..w * h)
            .map(|i| [(i % w) as u8, (i / w) as u8, 7])
            .collect()
    }

    #[test]
    fn same_grid_is_a_copy() {
        let k = intrinsics(10.0, 3.5, 8, 8);
        let colour = pattern(8, 8);
        let calibration = ColourCalibration {
            intrinsics: k,
            T_C_D: Pose::identity(),
        };
        let mut out = vec![[9; 3]; 3];
        register_colour(&[0; 64], 0.001, &k, &colour, &calibration, &mut out);
        assert_eq!(out, colour);
    }

    #[test]
    fn doubled_colour_maps_back_to_its_source_pixel() {
        // Colour at twice the resolution, principal point offset so that pixel centre u maps
        // to 2u + 0.75, i.e. nearest pixel 2u + 1 (away from the rounding tie at 2u + 0.5).
        let k_d = intrinsics(10.0, 3.5, 8, 8);
        let k_c = intrinsics(20.0, 7.75, 16, 16);
        let colour = pattern(16, 16);
        let calibration = ColourCalibration {
            intrinsics: k_c,
            T_C_D: Pose::identity(),
        };
        let depth: Vec<u16> = (0..64).map(|i| if i % 3 == 0 { 0 } else { 1500 }).collect();
        let mut out = Vec::new();
        register_colour(&depth, 0.001, &k_d, &colour, &calibration, &mut out);
        for (i, c) in out.iter().enumerate() {
            let (u, v) = (i % 8, i / 8);
            assert_eq!(
                *c,
                [(2 * u + 1) as u8, (2 * v + 1) as u8, 7],
                "pixel {u},{v}"
            );
        }
    }

    #[test]
    fn baseline_shifts_by_disparity_and_infinity_does_not() {
        // Colour camera 0.05 m to the right of depth: points at 1 m appear f*b/z = 5 px to
        // the left in colour; points without depth (infinity) do not shift.
        let k = intrinsics(100.0, 15.5, 32, 32);
        let colour = pattern(32, 32);
        let calibration = ColourCalibration {
            intrinsics: k,
            T_C_D: Pose::from_parts(
                Translation3::new(-0.05, 0.0, 0.0),
                UnitQuaternion::identity(),
            ),
        };
        let mut depth = vec![1000u16; 32 * 32];
        depth[16 * 32 + 20] = 0;
        let mut out = Vec::new();
        register_colour(&depth, 0.001, &k, &colour, &calibration, &mut out);
        assert_eq!(out[16 * 32 + 10], [5, 16, 7]);
        assert_eq!(out[16 * 32 + 20], [20, 16, 7]);
        assert_eq!(out[16 * 32 + 2], [0, 0, 0], "projects off the left edge");
    }
}
