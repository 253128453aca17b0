//! An analytic room for supervoxel tests: floor, two walls, a box and a cylinder, each with its
//! own colour and NYU40 id. Depth frames are ray-cast exactly; voxels are labelled with the id
//! of the nearest object surface, so the ground truth is exact.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use svseg_core::{Intrinsics, VoxelMap};

/// Test camera: 320×240, about 58° horizontal field of view.
pub const K: Intrinsics = Intrinsics {
    fx: 290.0,
    fy: 290.0,
    cx: 159.5,
    cy: 119.5,
    width: 320,
    height: 240,
};

/// Objects: (NYU40 id, colour).
pub const OBJECTS: [(u8, [u8; 3]); 5] = [
    (2, [120, 100, 80]),  // floor z = 0
    (1, [200, 200, 190]), // wall x = 0
    (9, [170, 190, 210]), // wall y = 0 (NYU40 "window", a distinct class)
    (3, [150, 40, 40]),   // box
    (5, [40, 60, 150]),   // cylinder
];

const ROOM: f32 = 3.0;
const HEIGHT: f32 = 2.2;
const BOX_MIN: [f32; 3] = [0.9, 0.9, 0.0];
const BOX_MAX: [f32; 3] = [1.5, 1.4, 0.5];
const CYL: [f32; 2] = [2.0, 0.7];
const CYL_R: f32 = 0.25;
const CYL_H: f32 = 0.8;

/// Camera-to-world pose at `eye` looking at `target` (OpenCV axes, world z up).
pub fn look_at(eye: [f32; 3], target: [f32; 3]) -> Isometry3<f32> {
    let e = Vector3::from(eye);
    let z = (Vector3::from(target) - e).normalize();
    let x = z.cross(&Vector3::z()).normalize();
    let y = z.cross(&x);
    let R = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Isometry3::from_parts(
        Translation3::from(e),
        UnitQuaternion::from_rotation_matrix(&R),
    )
}

/// Ray parameter and object index of the first hit along `o + t d`.
fn cast(o: Vector3<f32>, d: Vector3<f32>) -> Option<(f32, usize)> {
    let mut best: Option<(f32, usize)> = None;
    let mut take = |t: f32, obj: usize| {
        if t > 1e-4 && best.is_none_or(|(b, _)| t < b) {
            best = Some((t, obj));
        }
    };
    let inside = |p: Vector3<f32>, lo: [f32; 3], hi: [f32; 3]| {
        (0..3).all(|a| p[a] >= lo[a] - 1e-5 && p[a] <= hi[a] + 1e-5)
    };
    for (axis, obj, lo, hi) in [
        (2, 0, [0.0, 0.0, 0.0], [ROOM, ROOM, 0.0]),
        (0, 1, [0.0, 0.0, 0.0], [0.0, ROOM, HEIGHT]),
        (1, 2, [0.0, 0.0, 0.0], [ROOM, 0.0, HEIGHT]),
    ] {
        if d[axis].abs() > 1e-9 {
            let t = -o[axis] / d[axis];
            if inside(o + d * t, lo, hi) {
                take(t, obj);
            }
        }
    }
    // Box: slab intersection.
    let (mut t0, mut t1) = (f32::NEG_INFINITY, f32::INFINITY);
    for a in 0..3 {
        if d[a].abs() < 1e-9 {
            if o[a] < BOX_MIN[a] || o[a] > BOX_MAX[a] {
                t0 = f32::INFINITY;
            }
            continue;
        }
        let (ta, tb) = ((BOX_MIN[a] - o[a]) / d[a], (BOX_MAX[a] - o[a]) / d[a]);
        t0 = t0.max(ta.min(tb));
        t1 = t1.min(ta.max(tb));
    }
    if t0 <= t1 && t0.is_finite() {
        take(t0, 3);
    }
    // Cylinder side and top cap.
    let (px, py) = (o.x - CYL[0], o.y - CYL[1]);
    let a = d.x * d.x + d.y * d.y;
    let b = 2.0 * (px * d.x + py * d.y);
    let c = px * px + py * py - CYL_R * CYL_R;
    let disc = b * b - 4.0 * a * c;
    if a > 1e-9 && disc >= 0.0 {
        let t = (-b - disc.sqrt()) / (2.0 * a);
        let z = o.z + d.z * t;
        if (0.0..=CYL_H).contains(&z) {
            take(t, 4);
        }
    }
    if d.z.abs() > 1e-9 {
        let t = (CYL_H - o.z) / d.z;
        let p = o + d * t;
        if (p.x - CYL[0]).powi(2) + (p.y - CYL[1]).powi(2) <= CYL_R * CYL_R {
            take(t, 4);
        }
    }
    best
}

/// Depth (mm) and colour images of the room seen from `T_W_C` by the test camera [`K`].
pub fn render(T_W_C: &Isometry3<f32>) -> (Vec<u16>, Vec<[u8; 3]>) {
    render_with(&K, T_W_C)
}

/// Depth (mm) and colour images of the room seen from `T_W_C` through `k`.
pub fn render_with(k: &Intrinsics, T_W_C: &Isometry3<f32>) -> (Vec<u16>, Vec<[u8; 3]>) {
    let n = k.pixel_count();
    let (mut depth, mut colour) = (vec![0u16; n], vec![[0u8; 3]; n]);
    let o = T_W_C.translation.vector;
    for v in 0..k.height {
        for u in 0..k.width {
            let d = T_W_C.rotation * k.ray_C(u as f32, v as f32);
            if let Some((t, obj)) = cast(o, d) {
                let i = (v * k.width + u) as usize;
                depth[i] = (t * 1000.0).round().min(65535.0) as u16;
                colour[i] = OBJECTS[obj].1;
            }
        }
    }
    (depth, colour)
}

/// Unsigned distance from `p` to each object's surface.
fn distances(p: Point3<f32>) -> [f32; 5] {
    let q = [
        p.x.clamp(BOX_MIN[0], BOX_MAX[0]),
        p.y.clamp(BOX_MIN[1], BOX_MAX[1]),
        p.z.clamp(BOX_MIN[2], BOX_MAX[2]),
    ];
    let outside = ((p.x - q[0]).powi(2) + (p.y - q[1]).powi(2) + (p.z - q[2]).powi(2)).sqrt();
    let inside_box = (0..3)
        .map(|a| (p[a] - BOX_MIN[a]).min(BOX_MAX[a] - p[a]))
        .fold(f32::INFINITY, f32::min)
        .min(p.z - BOX_MIN[2] + 1.0);
    let box_d = if outside > 0.0 { outside } else { inside_box };
    let r = ((p.x - CYL[0]).powi(2) + (p.y - CYL[1]).powi(2)).sqrt();
    let radial = (r - CYL_R).max(0.0);
    let vertical = (p.z - CYL_H).max(0.0);
    let cyl_d = if r <= CYL_R && p.z <= CYL_H {
        (CYL_R - r).min(CYL_H - p.z)
    } else {
        (radial * radial + vertical * vertical).sqrt()
    };
    [p.z.abs(), p.x.abs(), p.y.abs(), box_d, cyl_d]
}

/// Ground-truth NYU40 id at world point `p`: the nearest object surface.
pub fn gt_label(p: Point3<f32>) -> u8 {
    let d = distances(p);
    let best = (0..5).min_by(|&a, &b| d[a].total_cmp(&d[b])).unwrap_or(0);
    OBJECTS[best].0
}

/// Writes the exact label into every observed voxel.
pub fn label_map(map: &mut VoxelMap) {
    let s = map.voxel_size_m();
    for b in 0..map.block_count() as u32 {
        let c = map.block_coord(b);
        for (i, v) in map.block_mut(b).voxels.iter_mut().enumerate() {
            if v.weight > 0 {
                let [x, y, z] = svseg_core::Block::local_coords(i);
                let p = Point3::new(
                    (c[0] * 8 + x as i32) as f32 * s,
                    (c[1] * 8 + y as i32) as f32 * s,
                    (c[2] * 8 + z as i32) as f32 * s,
                );
                v.label = gt_label(p);
            }
        }
    }
}

/// A stream of `n` poses panning across the room from its far corner.
pub fn trajectory(n: usize) -> Vec<Isometry3<f32>> {
    (0..n)
        .map(|i| {
            let a = i as f32 / (n.max(2) - 1) as f32;
            let eye = [2.7 - 0.3 * a, 2.7 - 0.2 * (1.0 - a), 1.5];
            let target = [0.3 + 1.6 * a, 1.8 - 1.6 * a, 0.2];
            look_at(eye, target)
        })
        .collect()
}

/// Per-pixel NYU40 labels of the room seen from `T_W_C` by [`K`] (0 where nothing is hit).
pub fn render_labels(T_W_C: &Isometry3<f32>) -> Vec<u8> {
    let o = T_W_C.translation.vector;
    (0..K.height)
        .flat_map(|v| (0..K.width).map(move |u| (u, v)))
        .map(|(u, v)| {
            let d = T_W_C.rotation * K.ray_C(u as f32, v as f32);
            cast(o, d).map_or(0, |(_, obj)| OBJECTS[obj].0)
        })
        .collect()
}

/// One rendered frame of the room with its exact 2D labels.
#[derive(Clone)]
pub struct Shot {
    pub pose: Isometry3<f32>,
    pub depth: Vec<u16>,
    pub colour: Vec<[u8; 3]>,
    pub labels: Vec<u8>,
}

/// The `n` frames of [`trajectory`]`(n)`, rendered.
pub fn shots(n: usize) -> Vec<Shot> {
    trajectory(n)
        .into_iter()
        .map(|pose| {
            let (depth, colour) = render(&pose);
            Shot {
                labels: render_labels(&pose),
                pose,
                depth,
                colour,
            }
        })
        .collect()
}
