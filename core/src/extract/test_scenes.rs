//! Analytic scenes for the surface tests: a plane, a sphere and a box, rendered to exact depth
//! images by ray-primitive intersection and fused with the real integrator.

use crate::camera::{Frame, Intrinsics, Pose};
use crate::config::Config;
use crate::integrate::Integrator;
use crate::map::{BlockSlot, VoxelMap, BLOCK_SIDE, TSDF_SCALE};
use alloc::vec::Vec;
use nalgebra::{Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Depth unit of the rendered images: 0.1 mm keeps quantisation far below a voxel.
pub const DEPTH_UNIT_M: f32 = 0.0001;

/// An analytic surface.
#[derive(Debug, Clone, Copy)]
pub enum Shape {
    /// Points with `n · p = d` (`n` unit), seen from the side `n` points to.
    Plane { n: Vector3<f32>, d: f32 },
    /// Sphere seen from outside.
    Sphere { centre: Vector3<f32>, radius: f32 },
    /// Axis-aligned box seen from outside.
    Box { lo: Vector3<f32>, hi: Vector3<f32> },
    /// The inside of the cube `[-half, half]³`, seen from within: a background that gives every
    /// ray a depth, so free space next to an object is observed as in real scans.
    Room { half: f32 },
}

/// Shapes seen together and the camera poses that observe them.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Name for messages.
    pub name: &'static str,
    /// The surfaces; free space is outside every one.
    pub shapes: Vec<Shape>,
    /// Camera-to-world poses of the fused frames.
    pub poses: Vec<Pose>,
}

impl Scene {
    /// The test scenes: a plane seen from above, and a sphere and a box inside a room, seen from
    /// thirteen cameras around them.
    pub fn all() -> [Scene; 3] {
        let plane = Shape::Plane {
            n: Vector3::z(),
            d: 0.0,
        };
        let plane_poses = [[0.0, 0.0], [0.2, 0.15], [-0.2, 0.1], [0.1, -0.2]]
            .iter()
            .map(|&[x, y]| look_at(Vector3::new(x, y, 0.8), Vector3::new(-x * 0.5, 0.0, 0.0)))
            .collect();
        let sphere = Shape::Sphere {
            centre: Vector3::new(0.02, -0.01, 0.03),
            radius: 0.25,
        };
        let boxed = Shape::Box {
            lo: Vector3::new(-0.2, -0.15, -0.1),
            hi: Vector3::new(0.2, 0.15, 0.12),
        };
        let room = Shape::Room { half: ROOM_HALF_M };
        [
            Scene {
                name: "plane",
                shapes: alloc::vec![plane],
                poses: plane_poses,
            },
            Scene {
                name: "sphere",
                shapes: alloc::vec![sphere, room],
                poses: orbit(0.65, ORBIT_VIEWS),
            },
            Scene {
                name: "box",
                shapes: alloc::vec![boxed, room],
                poses: orbit(0.65, ORBIT_VIEWS),
            },
        ]
    }

    /// Nearest hit over all shapes: ray length, outward normal and the shape's index.
    pub fn intersect(&self, o: Vector3<f32>, dir: Vector3<f32>) -> Option<Hit> {
        self.shapes
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.intersect(o, dir).map(|(t, n)| (t, n, i)))
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }

    /// Signed distance to the nearest surface, positive in free space.
    pub fn sdf(&self, p: Vector3<f32>) -> f32 {
        self.shapes
            .iter()
            .map(|s| s.sdf(p))
            .fold(f32::INFINITY, f32::min)
    }

    /// True within `margin_m` of two faces of a box or the room, i.e. near a sharp edge.
    pub fn near_edge(&self, p: Vector3<f32>, margin_m: f32) -> bool {
        self.shapes.iter().any(|s| {
            let q = match *s {
                Shape::Box { lo, hi } => (p - (lo + hi) * 0.5).abs() - (hi - lo) * 0.5,
                Shape::Room { half } => p.abs().add_scalar(-half),
                _ => return false,
            };
            q.iter().all(|&c| c < margin_m) && q.iter().filter(|&&c| c > -margin_m).count() >= 2
        })
    }
}

/// The three scenes fused at 1 cm (`voxel_cm` = 1) or 2 cm, computed once per test binary
/// because several tests read them.
pub fn fused_scenes(voxel_cm: usize) -> &'static [(Scene, VoxelMap)] {
    static CACHE: [std::sync::OnceLock<Vec<(Scene, VoxelMap)>>; 2] =
        [std::sync::OnceLock::new(), std::sync::OnceLock::new()];
    CACHE[voxel_cm - 1].get_or_init(|| {
        Scene::all()
            .into_iter()
            .map(|scene| {
                let map = fuse(&scene, voxel_cm as f32 * 0.01);
                (scene, map)
            })
            .collect()
    })
}

/// Cameras around the sphere and the box. Each bad vote at a silhouette (see [`TRUNCATION_VOX`])
/// is averaged with the others, so more views shrink it: 6 gave 0.54 voxel on the sphere.
const ORBIT_VIEWS: usize = 12;

/// Truncation used by the analytic tests, voxels. Projective fusion is biased near silhouettes
/// (a voxel just inside an object can take the depth of the background pixel next to it, and
/// voxels behind a short chord through an edge are marked occupied); the bias is a fraction of
/// μ, so at 4 voxels it moved box-edge vertices by 2 voxels and sphere vertices by 0.75 voxel
/// (measured, 7 views). At 2 voxels (voxblox's default) it stays under half a voxel.
pub const TRUNCATION_VOX: f32 = 2.0;

/// Ray length, outward normal and index of the shape hit.
pub type Hit = (f32, Vector3<f32>, usize);

/// Half the side of the background room, metres.
const ROOM_HALF_M: f32 = 0.9;

impl Shape {
    /// Ray length `t` to the first hit from `o` along unit `dir`, and the outward normal there.
    pub fn intersect(&self, o: Vector3<f32>, dir: Vector3<f32>) -> Option<(f32, Vector3<f32>)> {
        match *self {
            Shape::Plane { n, d } => {
                let den = n.dot(&dir);
                let t = (d - n.dot(&o)) / den;
                (den < 0.0 && t > 0.0).then_some((t, n))
            }
            Shape::Sphere { centre, radius } => {
                let oc = o - centre;
                let b = oc.dot(&dir);
                let disc = b * b - (oc.norm_squared() - radius * radius);
                let t = -b - disc.max(0.0).sqrt();
                (disc >= 0.0 && t > 0.0).then(|| (t, (o + dir * t - centre) / radius))
            }
            Shape::Box { lo, hi } => {
                let (mut t_in, mut t_out, mut axis) = (f32::NEG_INFINITY, f32::INFINITY, 0);
                for k in 0..3 {
                    let (a, b) = ((lo[k] - o[k]) / dir[k], (hi[k] - o[k]) / dir[k]);
                    let (near, far) = (a.min(b), a.max(b));
                    if near > t_in {
                        t_in = near;
                        axis = k;
                    }
                    t_out = t_out.min(far);
                }
                let mut n = Vector3::zeros();
                n[axis] = -dir[axis].signum();
                (t_in <= t_out && t_in > 0.0).then_some((t_in, n))
            }
            Shape::Room { half } => {
                let (mut t_out, mut axis) = (f32::INFINITY, 0);
                for k in 0..3 {
                    let t = (half * dir[k].signum() - o[k]) / dir[k];
                    if t < t_out {
                        t_out = t;
                        axis = k;
                    }
                }
                let mut n = Vector3::zeros();
                n[axis] = -dir[axis].signum();
                (t_out > 0.0 && t_out.is_finite()).then_some((t_out, n))
            }
        }
    }

    /// Signed distance to the surface, positive on the observed (outer) side.
    pub fn sdf(&self, p: Vector3<f32>) -> f32 {
        match *self {
            Shape::Plane { n, d } => n.dot(&p) - d,
            Shape::Sphere { centre, radius } => (p - centre).norm() - radius,
            Shape::Box { lo, hi } => {
                let c = (lo + hi) * 0.5;
                let q = (p - c).abs() - (hi - lo) * 0.5;
                q.map(|v| v.max(0.0)).norm() + q.max().min(0.0)
            }
            Shape::Room { half } => half - p.abs().max(),
        }
    }
}

/// Camera at `eye` looking at `target` (OpenCV axes: z forward, y down, world z up).
pub fn look_at(eye: Vector3<f32>, target: Vector3<f32>) -> Pose {
    let z = (target - eye).normalize();
    let up = if z.cross(&Vector3::z()).norm() < 1e-3 {
        Vector3::y()
    } else {
        Vector3::z()
    };
    let x = z.cross(&up).normalize();
    let y = z.cross(&x);
    let R = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Pose::from_parts(
        Translation3::from(eye),
        UnitQuaternion::from_rotation_matrix(&R),
    )
}

/// `n` cameras around the origin at distance `r`, alternately above and below, plus one on top.
fn orbit(r: f32, n: usize) -> Vec<Pose> {
    let mut poses: Vec<Pose> = (0..n)
        .map(|i| {
            let a = i as f32 * 2.0 * core::f32::consts::PI / n as f32 + 0.2;
            let e = if i % 2 == 0 { 0.45f32 } else { -0.35 };
            let eye = Vector3::new(a.cos() * e.cos(), a.sin() * e.cos(), e.sin()) * r;
            look_at(eye, Vector3::zeros())
        })
        .collect();
    poses.push(look_at(Vector3::new(0.05, 0.0, r), Vector3::zeros()));
    poses
}

/// 320×240 pinhole camera, about 56° horizontal field of view.
pub fn intrinsics() -> Intrinsics {
    Intrinsics {
        fx: 300.0,
        fy: 300.0,
        cx: 159.5,
        cy: 119.5,
        width: 320,
        height: 240,
    }
}

/// Exact camera-z depth (metres, 0 = miss), outward normal and shape index at pixel centres.
pub fn render(scene: &Scene, k: &Intrinsics, T_W_C: &Pose) -> Vec<Hit> {
    let o = T_W_C.translation.vector;
    let mut out = Vec::with_capacity(k.pixel_count());
    for v in 0..k.height {
        for u in 0..k.width {
            let ray_C = k.ray_C(u as f32, v as f32);
            let dir = T_W_C.rotation * ray_C.normalize();
            out.push(match scene.intersect(o, dir) {
                Some((t, n, shape)) => (t / ray_C.norm(), n, shape),
                None => (0.0, Vector3::zeros(), usize::MAX),
            });
        }
    }
    out
}

/// Fuses the exact depth of every pose of `scene` into a new map at `voxel_size_m`.
pub fn fuse(scene: &Scene, voxel_size_m: f32) -> VoxelMap {
    let mut config = Config::with_voxel_size(voxel_size_m);
    config.map.max_blocks = 1 << 15;
    config.integration.truncation_m = TRUNCATION_VOX * voxel_size_m;
    let mut map = VoxelMap::new(&config.map).unwrap();
    let mut integrator = Integrator::new(map.capacity()).unwrap();
    let k = intrinsics();
    for T_W_C in &scene.poses {
        let depth: Vec<u16> = render(scene, &k, T_W_C)
            .iter()
            .map(|&(d, _, _)| libm::roundf(d / DEPTH_UNIT_M) as u16)
            .collect();
        let colour: Vec<[u8; 3]> = (0..depth.len())
            .map(|i| [(i % 251) as u8, 90, 200])
            .collect();
        let frame = Frame {
            depth: &depth,
            depth_unit_m: DEPTH_UNIT_M,
            colour: Some(&colour),
            T_W_C: *T_W_C,
            intrinsics: k,
        };
        integrator
            .integrate_depth(&mut map, &frame, &config.integration)
            .unwrap();
    }
    map
}

/// A map holding the exact truncated SDF of `shape` in every voxel of the blocks that cover the
/// cube `[-half_m, half_m]³`, all observed with weight 1 and label 7.
pub fn exact_map(shape: &Shape, voxel_size_m: f32, truncation_m: f32, half_m: f32) -> VoxelMap {
    let config = Config::with_voxel_size(voxel_size_m);
    let mut map = VoxelMap::new(&config.map).unwrap();
    let side = BLOCK_SIDE as i32;
    let b = libm::ceilf(half_m / (voxel_size_m * side as f32)) as i32;
    for bz in -b..b {
        for by in -b..b {
            for bx in -b..b {
                let BlockSlot::Allocated(i) = map.find_or_allocate([bx, by, bz]) else {
                    panic!("block refused");
                };
                for (l, voxel) in map.block_mut(i).voxels.iter_mut().enumerate() {
                    let [x, y, z] = crate::map::Block::local_coords(l);
                    let v = [
                        bx * side + x as i32,
                        by * side + y as i32,
                        bz * side + z as i32,
                    ];
                    let p = Point3::from(Vector3::from(v.map(|c| c as f32 * voxel_size_m)));
                    let f = (shape.sdf(p.coords) / truncation_m).clamp(-1.0, 1.0);
                    voxel.tsdf = libm::roundf(f * TSDF_SCALE) as i16;
                    voxel.weight = 1;
                    voxel.label = 7;
                    voxel.rgb = [10, 20, 30];
                }
            }
        }
    }
    map
}

/// Max and mean distance of the mesh vertices to the surface described by `sdf`.
pub fn vertex_error_m(positions: &[[f32; 3]], sdf: impl Fn(Vector3<f32>) -> f32) -> (f32, f32) {
    let d: Vec<f32> = positions
        .iter()
        .map(|p| sdf(Vector3::from(*p)).abs())
        .collect();
    let max = d.iter().cloned().fold(0.0, f32::max);
    (max, d.iter().sum::<f32>() / d.len().max(1) as f32)
}
