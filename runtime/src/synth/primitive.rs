//! Scene primitives of the procedural rooms and exact ray casting against them: boxes
//! (axis-aligned or turned about the vertical axis) and vertical cylinders, each with a NYU40
//! label, an instance id and a colour texture that is a function of world position (so the same
//! surface point has the same colour in every view, as on a real object).

use super::rng::value_noise;
use nalgebra::Vector3;

/// Geometry of one primitive, world frame (z up), metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// A box with centre `centre_W`, half extents `half_m` along its own axes, turned about the
    /// world z axis so that its x axis is `(cos yaw, sin yaw, 0)` (stored, not recomputed per ray).
    Box {
        /// Centre, world frame.
        centre_W: Vector3<f32>,
        /// Half extents along the box axes.
        half_m: Vector3<f32>,
        /// `[cos yaw, sin yaw]`.
        cos_sin_yaw: [f32; 2],
    },
    /// A vertical cylinder from `z0_m` to `z1_m` around `(x_m, y_m)`.
    Cylinder {
        /// Axis x, world frame.
        x_m: f32,
        /// Axis y, world frame.
        y_m: f32,
        /// Radius.
        radius_m: f32,
        /// Bottom height.
        z0_m: f32,
        /// Top height.
        z1_m: f32,
    },
}

/// How colour varies over a surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Texture {
    /// One colour with faint blotches.
    Plain,
    /// Bands of the two colours along world axis `axis`, `period_m` apart.
    Stripes {
        /// World axis 0, 1 or 2.
        axis: usize,
        /// Band width.
        period_m: f32,
    },
    /// A 3D checkerboard of `cell_m` cubes.
    Checker {
        /// Cube edge.
        cell_m: f32,
    },
    /// Wavy grain lines, like wood.
    Wood {
        /// Distance between grain lines.
        period_m: f32,
    },
    /// Smooth blotches of the two colours, like carpet, stone or worn paint.
    Mottled {
        /// Blotch size.
        cell_m: f32,
    },
}

/// One labelled, textured primitive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Primitive {
    /// Geometry.
    pub shape: Shape,
    /// NYU40 class id (0 = unannotated, e.g. the ceiling).
    pub label: u8,
    /// Object instance (several primitives may form one object); 0 is never used.
    pub instance: u16,
    /// Base colour.
    pub albedo: [u8; 3],
    /// Second colour of the texture pattern.
    pub albedo2: [u8; 3],
    /// Pattern.
    pub texture: Texture,
}

/// The nearest surface a ray meets.
#[derive(Debug, Clone, Copy)]
pub struct SurfaceHit {
    /// Ray parameter (metres along a unit direction).
    pub t: f32,
    /// Outward unit normal, world frame.
    pub normal_W: Vector3<f32>,
    /// Index of the primitive hit.
    pub primitive: usize,
}

/// A room: its primitives (shell first) and its inner size.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// The seed that named it.
    pub seed: u64,
    /// Inner extent: x from 0 to `size_m.x`, y from 0 to `size_m.y`, z from 0 (floor) to the ceiling.
    pub size_m: Vector3<f32>,
    /// All primitives.
    pub primitives: Vec<Primitive>,
}

impl Shape {
    /// A box turned by `yaw_rad` about world z.
    pub fn turned_box(centre_W: Vector3<f32>, half_m: Vector3<f32>, yaw_rad: f32) -> Shape {
        Shape::Box {
            centre_W,
            half_m,
            cos_sin_yaw: [libm::cosf(yaw_rad), libm::sinf(yaw_rad)],
        }
    }

    /// World point to the shape's own frame (box: centred, unturned; cylinder: unchanged).
    fn local_point(&self, p_W: &Vector3<f32>) -> Vector3<f32> {
        match *self {
            Shape::Box {
                centre_W,
                cos_sin_yaw: [c, s],
                ..
            } => rotate_cs(&(p_W - centre_W), c, -s),
            Shape::Cylinder { .. } => *p_W,
        }
    }

    /// Whether `p_W` lies inside the shape grown by `margin_m`.
    pub fn contains(&self, p_W: &Vector3<f32>, margin_m: f32) -> bool {
        match *self {
            Shape::Box { half_m, .. } => {
                let p = self.local_point(p_W);
                (0..3).all(|i| p[i].abs() <= half_m[i] + margin_m)
            }
            Shape::Cylinder {
                x_m,
                y_m,
                radius_m,
                z0_m,
                z1_m,
            } => {
                let r = radius_m + margin_m;
                let (dx, dy) = (p_W.x - x_m, p_W.y - y_m);
                dx * dx + dy * dy <= r * r && p_W.z >= z0_m - margin_m && p_W.z <= z1_m + margin_m
            }
        }
    }

    /// Centre and squared radius of a sphere enclosing the shape, for cheap ray rejection.
    pub fn bounding_sphere(&self) -> (Vector3<f32>, f32) {
        match *self {
            Shape::Box {
                centre_W, half_m, ..
            } => (centre_W, half_m.norm_squared()),
            Shape::Cylinder {
                x_m,
                y_m,
                radius_m,
                z0_m,
                z1_m,
            } => {
                let half_height = 0.5 * (z1_m - z0_m);
                (
                    Vector3::new(x_m, y_m, z0_m + half_height),
                    radius_m * radius_m + half_height * half_height,
                )
            }
        }
    }

    /// Entry distance and outward normal of a ray from outside (`dir_W` unit length).
    pub fn intersect(
        &self,
        o_W: &Vector3<f32>,
        dir_W: &Vector3<f32>,
    ) -> Option<(f32, Vector3<f32>)> {
        match *self {
            Shape::Box {
                half_m,
                cos_sin_yaw: [c, s],
                ..
            } => {
                let o = self.local_point(o_W);
                let d = rotate_cs(dir_W, c, -s);
                let (mut t_near, mut t_far, mut axis) = (f32::NEG_INFINITY, f32::INFINITY, 0);
                for i in 0..3 {
                    if d[i].abs() < 1e-12 {
                        if o[i].abs() > half_m[i] {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / d[i];
                    let (t0, t1) = ((-half_m[i] - o[i]) * inv, (half_m[i] - o[i]) * inv);
                    let (t0, t1) = if t0 < t1 { (t0, t1) } else { (t1, t0) };
                    if t0 > t_near {
                        t_near = t0;
                        axis = i;
                    }
                    t_far = t_far.min(t1);
                }
                if t_near > t_far || t_near <= 0.0 {
                    return None;
                }
                let mut n = Vector3::zeros();
                n[axis] = -d[axis].signum();
                Some((t_near, rotate_cs(&n, c, s)))
            }
            Shape::Cylinder {
                x_m,
                y_m,
                radius_m,
                z0_m,
                z1_m,
            } => {
                let (ox, oy) = (o_W.x - x_m, o_W.y - y_m);
                let a = dir_W.x * dir_W.x + dir_W.y * dir_W.y;
                let mut best: Option<(f32, Vector3<f32>)> = None;
                if a > 1e-12 {
                    let b = ox * dir_W.x + oy * dir_W.y;
                    let c = ox * ox + oy * oy - radius_m * radius_m;
                    let disc = b * b - a * c;
                    if disc >= 0.0 {
                        let t = (-b - libm::sqrtf(disc)) / a;
                        let z = o_W.z + t * dir_W.z;
                        if t > 0.0 && z >= z0_m && z <= z1_m {
                            let n = Vector3::new(ox + t * dir_W.x, oy + t * dir_W.y, 0.0);
                            best = Some((t, n / radius_m));
                        }
                    }
                }
                for (z_cap, sign) in [(z1_m, 1.0f32), (z0_m, -1.0)] {
                    if dir_W.z.abs() < 1e-12 || (o_W.z - z_cap) * sign <= 0.0 {
                        continue;
                    }
                    let t = (z_cap - o_W.z) / dir_W.z;
                    let (px, py) = (ox + t * dir_W.x, oy + t * dir_W.y);
                    if t > 0.0
                        && px * px + py * py <= radius_m * radius_m
                        && best.is_none_or(|b| t < b.0)
                    {
                        best = Some((t, Vector3::new(0.0, 0.0, sign)));
                    }
                }
                best
            }
        }
    }
}

impl Primitive {
    /// Colour of the surface at `p_W`.
    pub fn colour_at(&self, p_W: &Vector3<f32>) -> [u8; 3] {
        let key = u64::from(self.instance);
        let mix = match self.texture {
            Texture::Plain => 0.35 * value_noise(key, p_W.x + p_W.z, p_W.y - p_W.z, 0.3),
            Texture::Stripes { axis, period_m } => {
                (libm::floorf(p_W[axis.min(2)] / period_m) as i64).rem_euclid(2) as f32
            }
            Texture::Checker { cell_m } => {
                let s: i64 = (0..3).map(|i| libm::floorf(p_W[i] / cell_m) as i64).sum();
                s.rem_euclid(2) as f32
            }
            Texture::Wood { period_m } => {
                let warp = 4.0 * value_noise(key, p_W.x, p_W.y + p_W.z, 0.25);
                let phase = core::f32::consts::TAU / period_m * (p_W.x + 0.3 * p_W.y);
                0.5 + 0.5 * libm::sinf(phase + warp)
            }
            Texture::Mottled { cell_m } => {
                value_noise(key, p_W.x + 0.7 * p_W.z, p_W.y - 0.4 * p_W.z, cell_m)
            }
        };
        let lerp = |a: u8, b: u8| (a as f32 + (b as f32 - a as f32) * mix).round() as u8;
        [
            lerp(self.albedo[0], self.albedo2[0]),
            lerp(self.albedo[1], self.albedo2[1]),
            lerp(self.albedo[2], self.albedo2[2]),
        ]
    }
}

impl Scene {
    /// Casts a ray (unit `dir_W`) against the primitives listed in `candidates` and returns the
    /// nearest surface it meets. Primitives whose bounding sphere the ray misses, or which lie
    /// wholly beyond the nearest hit so far, are skipped before the exact test.
    pub fn cast(
        &self,
        o_W: &Vector3<f32>,
        dir_W: &Vector3<f32>,
        candidates: &[usize],
    ) -> Option<SurfaceHit> {
        let mut best: Option<SurfaceHit> = None;
        for &i in candidates {
            let Some(p) = self.primitives.get(i) else {
                continue;
            };
            let (centre, radius2) = p.shape.bounding_sphere();
            let to_centre = centre - o_W;
            let along = to_centre.dot(dir_W);
            if to_centre.norm_squared() - along * along > radius2 {
                continue;
            }
            let beyond = along - best.map_or(f32::INFINITY, |b| b.t);
            if beyond > 0.0 && beyond * beyond > radius2 {
                continue;
            }
            if let Some((t, normal_W)) = p.shape.intersect(o_W, dir_W) {
                if best.is_none_or(|b| t < b.t) {
                    best = Some(SurfaceHit {
                        t,
                        normal_W,
                        primitive: i,
                    });
                }
            }
        }
        best
    }
}

/// Rotates `v` about the z axis by the angle with cosine `c` and sine `s`.
pub fn rotate_cs(v: &Vector3<f32>, c: f32, s: f32) -> Vector3<f32> {
    Vector3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_meets_turned_box_at_hand_computed_distance() {
        // A 1 m cube at (3, 0, 0) turned 45°: its corner points at the origin, 3 - √2/2 ≈ 2.2929 m away.
        let cube = Shape::turned_box(
            Vector3::new(3.0, 0.0, 0.0),
            Vector3::new(0.5, 0.5, 0.5),
            core::f32::consts::FRAC_PI_4,
        );
        let (t, _) = cube.intersect(&Vector3::zeros(), &Vector3::x()).unwrap();
        assert!(
            (t - (3.0 - core::f32::consts::SQRT_2 / 2.0)).abs() < 1e-5,
            "t = {t}"
        );
        let axis_aligned = Shape::turned_box(
            Vector3::new(3.0, 0.0, 0.0),
            Vector3::new(0.5, 0.5, 0.5),
            0.0,
        );
        let (t, n) = axis_aligned
            .intersect(&Vector3::zeros(), &Vector3::x())
            .unwrap();
        assert!((t - 2.5).abs() < 1e-6);
        assert!((n - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-6);
        assert!(axis_aligned
            .intersect(&Vector3::zeros(), &-Vector3::x())
            .is_none());
    }

    #[test]
    fn ray_meets_cylinder_side_and_cap() {
        let cyl = Shape::Cylinder {
            x_m: 2.0,
            y_m: 0.0,
            radius_m: 0.5,
            z0_m: 0.0,
            z1_m: 1.0,
        };
        let (t, n) = cyl
            .intersect(&Vector3::new(0.0, 0.0, 0.5), &Vector3::x())
            .unwrap();
        assert!((t - 1.5).abs() < 1e-6);
        assert!((n - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-6);
        let (t, n) = cyl
            .intersect(&Vector3::new(2.1, 0.0, 3.0), &-Vector3::z())
            .unwrap();
        assert!((t - 2.0).abs() < 1e-6);
        assert_eq!(n, Vector3::z());
        assert!(cyl.contains(&Vector3::new(2.0, 0.4, 0.5), 0.0));
        assert!(!cyl.contains(&Vector3::new(2.0, 0.6, 0.5), 0.0));
    }
}
