//! Renders a procedural room by casting one exact ray per pixel centre: clean depth, the
//! surface's incidence angle, shaded colour, NYU40 label and instance. Sensor effects (noise,
//! dropout) are added afterwards by [`super::noise::add_sensor_noise`], shared with the splat
//! renderer. Rows are rendered in parallel; each pixel depends only on its own ray.

use super::primitive::Scene;
use super::RenderedFrame;
use nalgebra::Vector3;
use rayon::prelude::*;
use svseg_core::{Intrinsics, Pose};

/// Tile edge in pixels: primitives are culled per tile before any ray is cast.
const TILE_PX: usize = 16;

/// Renders `scene` from `T_W_C` into `out` (resized to the intrinsics).
pub fn raycast_frame(
    scene: &Scene,
    intrinsics: &Intrinsics,
    T_W_C: &Pose,
    out: &mut RenderedFrame,
) {
    out.resize(intrinsics);
    let width = intrinsics.width as usize;
    let origin_W = T_W_C.translation.vector;
    let R_W_C = T_W_C.rotation.to_rotation_matrix();
    let band = TILE_PX * width;
    let bands = out
        .range_m
        .par_chunks_mut(band)
        .zip(out.cos_incidence.par_chunks_mut(band))
        .zip(out.colour.par_chunks_mut(band))
        .zip(out.label.par_chunks_mut(band))
        .zip(out.instance.par_chunks_mut(band));
    bands
        .enumerate()
        .for_each(|(b, ((((range, cos_inc), colour), label), instance))| {
            let rows = range.len() / width.max(1);
            let mut candidates = Vec::with_capacity(scene.primitives.len());
            for u0 in (0..width).step_by(TILE_PX) {
                let cols = TILE_PX.min(width - u0);
                let corner_rays = [(0, 0), (cols, 0), (0, rows), (cols, rows)].map(|(du, dv)| {
                    (R_W_C
                        * intrinsics.ray_C((u0 + du) as f32 - 0.5, (b * TILE_PX + dv) as f32 - 0.5))
                    .normalize()
                });
                tile_candidates(scene, &origin_W, &corner_rays, &mut candidates);
                for dv in 0..rows {
                    let v = b * TILE_PX + dv;
                    for u in u0..u0 + cols {
                        let i = dv * width + u;
                        let ray_C = intrinsics.ray_C(u as f32, v as f32);
                        let dir_W: Vector3<f32> = (R_W_C * ray_C).normalize();
                        let Some(hit) = scene.cast(&origin_W, &dir_W, &candidates) else {
                            continue;
                        };
                        let Some(prim) = scene.primitives.get(hit.primitive) else {
                            continue;
                        };
                        let p_W = origin_W + dir_W * hit.t;
                        let cos_i = (-dir_W.dot(&hit.normal_W)).clamp(0.0, 1.0);
                        // Depth along the optical axis: ray_C has z = 1.
                        range[i] = hit.t / ray_C.norm();
                        cos_inc[i] = cos_i;
                        let shade = 0.55 + 0.45 * cos_i;
                        colour[i] = prim.colour_at(&p_W).map(|c| (c as f32 * shade) as u8);
                        label[i] = prim.label;
                        instance[i] = prim.instance;
                    }
                }
            }
        });
}

/// The primitives whose bounding sphere meets the cone around a tile's corner rays.
fn tile_candidates(
    scene: &Scene,
    origin_W: &Vector3<f32>,
    corner_rays: &[Vector3<f32>; 4],
    out: &mut Vec<usize>,
) {
    let axis = (corner_rays.iter().sum::<Vector3<f32>>()).normalize();
    let half_angle = corner_rays
        .iter()
        .map(|r| libm::acosf(r.dot(&axis).clamp(-1.0, 1.0)))
        .fold(0.0f32, f32::max);
    out.clear();
    for (i, p) in scene.primitives.iter().enumerate() {
        let (centre, radius2) = p.shape.bounding_sphere();
        let to_centre = centre - origin_W;
        let distance2 = to_centre.norm_squared();
        if distance2 <= radius2 {
            out.push(i);
            continue;
        }
        let distance = libm::sqrtf(distance2);
        let angle = libm::acosf((to_centre.dot(&axis) / distance).clamp(-1.0, 1.0));
        let angular_radius = libm::asinf((libm::sqrtf(radius2) / distance).min(1.0));
        if angle <= half_angle + angular_radius {
            out.push(i);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::primitive::{Primitive, Shape, Texture};
    use crate::synth::trajectory::look_pose;

    #[test]
    fn wall_in_front_renders_at_exact_depth() {
        // A wall 2 m ahead along world +x: every pixel's optical-axis depth is 2 m.
        let wall = Primitive {
            shape: Shape::turned_box(
                Vector3::new(2.5, 0.0, 0.0),
                Vector3::new(0.5, 10.0, 10.0),
                0.0,
            ),
            label: 1,
            instance: 1,
            albedo: [100, 100, 100],
            albedo2: [100, 100, 100],
            texture: Texture::Plain,
        };
        let scene = Scene {
            seed: 0,
            size_m: Vector3::new(1.0, 1.0, 1.0),
            primitives: vec![wall],
        };
        let intrinsics = Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 31.5,
            cy: 23.5,
            width: 64,
            height: 48,
        };
        let mut frame = RenderedFrame::default();
        raycast_frame(
            &scene,
            &intrinsics,
            &look_pose(Vector3::zeros(), 0.0, 0.0, 0.0),
            &mut frame,
        );
        assert!(frame.range_m.iter().all(|&z| (z - 2.0).abs() < 1e-5));
        assert!(frame.label.iter().all(|&l| l == 1));
        // Incidence at the image centre is head-on.
        assert!(frame.cos_incidence[23 * 64 + 31] > 0.999);
    }
}
