//! Renders a procedural room by casting one exact ray per pixel centre: clean depth, the
//! surface's incidence angle, shaded colour, NYU40 label and instance. Sensor effects (noise,
//! dropout) are added afterwards by [`super::noise::add_sensor_noise`], shared with the splat
//! renderer. Rows are rendered in parallel; each pixel depends only on its own ray.

use super::primitive::Scene;
use super::RenderedFrame;
use nalgebra::Vector3;
use rayon::prelude::*;
use svseg_core::{Intrinsics, Pose};

/// Renders `scene` from `T_W_C` into `out` (resized to the intrinsics).
pub fn raycast_frame(scene: &Scene, intrinsics: &Intrinsics, T_W_C: &Pose, out: &mut RenderedFrame) {
    out.resize(intrinsics);
    let width = intrinsics.width as usize;
    let origin_W = T_W_C.translation.vector;
    let R_W_C = T_W_C.rotation.to_rotation_matrix();
    let rows = out
        .range_m
        .par_chunks_mut(width)
        .zip(out.cos_incidence.par_chunks_mut(width))
        .zip(out.colour.par_chunks_mut(width))
        .zip(out.label.par_chunks_mut(width))
        .zip(out.instance.par_chunks_mut(width));
    rows.enumerate()
        .for_each(|(v, ((((range, cos_inc), colour), label), instance))| {
            for u in 0..width {
                let ray_C = intrinsics.ray_C(u as f32, v as f32);
                let dir_W: Vector3<f32> = (R_W_C * ray_C).normalize();
                let Some(hit) = scene.cast(&origin_W, &dir_W) else {
                    continue;
                };
                let Some(prim) = scene.primitives.get(hit.primitive) else {
                    continue;
                };
                let p_W = origin_W + dir_W * hit.t;
                let cos_i = (-dir_W.dot(&hit.normal_W)).clamp(0.0, 1.0);
                // Depth along the optical axis: t times the ray's z component per unit length.
                range[u] = hit.t / ray_C.norm();
                cos_inc[u] = cos_i;
                let albedo = prim.colour_at(&p_W);
                let shade = 0.55 + 0.45 * cos_i;
                colour[u] = albedo.map(|c| (c as f32 * shade) as u8);
                label[u] = prim.label;
                instance[u] = prim.instance;
            }
        });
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
            shape: Shape::turned_box(Vector3::new(2.5, 0.0, 0.0), Vector3::new(0.5, 10.0, 10.0), 0.0),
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
        raycast_frame(&scene, &intrinsics, &look_pose(Vector3::zeros(), 0.0, 0.0, 0.0), &mut frame);
        assert!(frame.range_m.iter().all(|&z| (z - 2.0).abs() < 1e-5));
        assert!(frame.label.iter().all(|&l| l == 1));
        // Incidence at the image centre is head-on.
        assert!(frame.cos_incidence[23 * 64 + 31] > 0.999);
    }
}
