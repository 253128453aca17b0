//! Ground truth of a procedural room as labelled surface points, the way ScanNet scores per mesh
//! vertex: every primitive's faces sampled on a regular grid, minus the parts hidden inside
//! another primitive (a bed's back against the wall, a table leg's foot on the floor) and the
//! outside of the shell. The ceiling (label 0, not a ScanNet class) is left out.

use super::primitive::{Scene, Shape};
use crate::points::LabelledPoints;
use nalgebra::Vector3;

/// Samples the visible surface of `scene` every `spacing_m` (about 1-2 cm) with outward normals.
pub fn sample_surface(scene: &Scene, spacing_m: f32) -> LabelledPoints {
    let spacing_m = spacing_m.max(0.002);
    let mut out = LabelledPoints::default();
    let mut normals = Vec::new();
    let size = scene.size_m;
    let inside_room = |p: &Vector3<f32>| {
        let e = 1e-3;
        (0..3).all(|i| p[i] >= -e && p[i] <= size[i] + e)
    };
    for (index, prim) in scene.primitives.iter().enumerate() {
        if prim.label == 0 {
            continue;
        }
        for (p, n) in face_samples(&prim.shape, spacing_m) {
            let hidden = scene
                .primitives
                .iter()
                .enumerate()
                .any(|(j, other)| j != index && other.shape.contains(&p, 3e-3));
            if hidden || !inside_room(&p) {
                continue;
            }
            out.positions_m.push([p.x, p.y, p.z]);
            out.colours.push(prim.colour_at(&p));
            out.labels.push(u32::from(prim.label));
            normals.push([n.x, n.y, n.z]);
        }
    }
    out.normals = Some(normals);
    out
}

/// Grid samples (cell centres) over every face of a shape, with outward normals.
fn face_samples(shape: &Shape, spacing_m: f32) -> Vec<(Vector3<f32>, Vector3<f32>)> {
    let mut out = Vec::new();
    let steps = |length_m: f32| ((length_m / spacing_m).ceil() as usize).max(1);
    match *shape {
        Shape::Box {
            centre_W,
            half_m,
            cos_sin_yaw: [c, s],
        } => {
            let turn = |v: Vector3<f32>| Vector3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z);
            for axis in 0..3 {
                let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
                let (nu, nv) = (steps(2.0 * half_m[u]), steps(2.0 * half_m[v]));
                for sign in [-1.0f32, 1.0] {
                    let mut normal = Vector3::zeros();
                    normal[axis] = sign;
                    for i in 0..nu {
                        for j in 0..nv {
                            let mut local = normal.component_mul(&half_m);
                            local[u] = half_m[u] * (2.0 * (i as f32 + 0.5) / nu as f32 - 1.0);
                            local[v] = half_m[v] * (2.0 * (j as f32 + 0.5) / nv as f32 - 1.0);
                            out.push((centre_W + turn(local), turn(normal)));
                        }
                    }
                }
            }
        }
        Shape::Cylinder {
            x_m,
            y_m,
            radius_m,
            z0_m,
            z1_m,
        } => {
            let tau = core::f32::consts::TAU;
            let (na, nz) = (steps(tau * radius_m), steps(z1_m - z0_m));
            for i in 0..na {
                let a = tau * i as f32 / na as f32;
                let n = Vector3::new(libm::cosf(a), libm::sinf(a), 0.0);
                for j in 0..nz {
                    let z = z0_m + (z1_m - z0_m) * (j as f32 + 0.5) / nz as f32;
                    out.push((
                        Vector3::new(x_m + radius_m * n.x, y_m + radius_m * n.y, z),
                        n,
                    ));
                }
            }
            let rings = steps(radius_m);
            for (z, nz) in [(z0_m, -1.0), (z1_m, 1.0)] {
                for k in 0..rings {
                    let r = radius_m * (k as f32 + 0.5) / rings as f32;
                    let count = steps(tau * r);
                    for i in 0..count {
                        let a = tau * i as f32 / count as f32;
                        let p = Vector3::new(x_m + r * libm::cosf(a), y_m + r * libm::sinf(a), z);
                        out.push((p, Vector3::new(0.0, 0.0, nz)));
                    }
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_cube_faces_have_expected_sample_count_and_normals() {
        let cube = Shape::turned_box(Vector3::zeros(), Vector3::new(0.5, 0.5, 0.5), 0.3);
        let samples = face_samples(&cube, 0.1);
        assert_eq!(samples.len(), 6 * 10 * 10);
        for (p, n) in &samples {
            assert!((n.norm() - 1.0).abs() < 1e-5);
            // Every sample lies on the surface: on the boundary, 0.5 m along its normal.
            assert!((p.dot(n) - 0.5).abs() < 1e-5, "{p:?} {n:?}");
        }
    }
}
