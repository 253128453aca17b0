//! `align`: point-to-plane ICP with projective data association, coarse to fine, optionally
//! with a photometric term. Each input point `p_W = T · p_C` is projected into the model raycast
//! (seen from the last pose); the model point `m_W` and normal `n` at that pixel give the
//! residual `r = n · (p_W − m_W)`, and the small motion `ξ = (ω, τ)` minimising
//! `Σ (r + (p_W × n)·ω + n·τ)²` updates `T ← exp(ξ) T`. The photometric residual is the model's
//! fused intensity at the projection (first order from the pixel's centre) less the input's,
//! `r_I = I_m(π(q)) − I(x)`, with `J = [p_W × a, a]` for `a` the model image's gradient
//! carried back to the world frame (`a = R_W_last (∂π/∂q)ᵀ ∇I_m`); its normal equations are
//! added with `TrackingConfig::photometric_weight` (InfiniTAM's extended tracker and
//! ElasticFusion weigh the two terms the same way).

use super::pyramid::{Pyramid, LEVELS};
use super::{Lost, TrackReport, TrackingConfig};
use crate::camera::{Intrinsics, Pose};
use crate::par;
use nalgebra::{Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};

/// Image rows per reduction band: the unit of parallel work, fixed so the sums (added band by
/// band in order) never depend on the thread count.
pub(super) const ROWS_PER_BAND: usize = 8;
/// f64 sums per band: the 21 upper-triangle entries of ΣJJᵀ, the 6 of ΣJr, Σr² and the count.
pub(super) const SUMS: usize = 29;
/// A band's sums: point-to-plane, then photometric.
pub(super) type BandSums = [[f64; SUMS]; 2];
/// Model pixels with a surface below which there is nothing to track against.
const MIN_MODEL_PIXELS: usize = 100;

/// Photometric correspondences whose residual exceeds this (intensity, 0..1) are left out:
/// occlusions, specularities and exposure changes rather than misalignment.
const MAX_INTENSITY_RESIDUAL: f32 = 0.1;

/// A normal (model or input) is left out where a neighbour's depth differs by more than this
/// share of the pixel's own per pixel between them (a depth edge; a surface seen at 80° from
/// its normal differs by about 3 % between neighbours at half resolution).
const NORMAL_EDGE_GATE: f32 = 0.05;

/// Writes into `normals` the unit normal of each of the row-major camera points `points_C`
/// (`w` a row, depth 0 = none), facing the camera: the cross product of the differences of the
/// neighbours `s` pixels away; zero within `s` of the border, without a neighbour, or across a
/// depth edge ([`NORMAL_EDGE_GATE`] per pixel of `s`).
pub(super) fn normals(points_C: &[[f32; 3]], w: usize, s: usize, normals: &mut [[f32; 3]]) {
    let w = w.max(1);
    let h = points_C.len() / w;
    let rows = &mut normals[..w * h];
    par::for_each_chunk(rows, w, ROWS_PER_BAND, &|y, row| {
        for (x, out) in row.iter_mut().enumerate() {
            *out = [0.0; 3];
            if x < s || y < s || x + s >= w || y + s >= h {
                continue;
            }
            let at = |x: usize, y: usize| Vector3::from(points_C[y * w + x]);
            let p = at(x, y);
            let [l, r, u, d] = [at(x - s, y), at(x + s, y), at(x, y - s), at(x, y + s)];
            if let Some(n) = normal(&p, [l, r, u, d], s as f32) {
                *out = n.into();
            }
        }
    });
}

/// The unit normal at camera point `p` from its left, right, up and down neighbours `s` pixels
/// away, facing the camera; `None` when one has no depth or lies across a depth edge.
#[inline]
fn normal(p: &Vector3<f32>, [l, r, u, d]: [Vector3<f32>; 4], s: f32) -> Option<Vector3<f32>> {
    let gate_m = NORMAL_EDGE_GATE * s * p.z;
    let near = |q: &Vector3<f32>| q.z > 0.0 && (q.z - p.z).abs() <= gate_m;
    if !(p.z > 0.0 && near(&l) && near(&r) && near(&u) && near(&d)) {
        return None;
    }
    let n = (r - l).cross(&(d - u));
    let norm = n.norm();
    if !(norm > 0.0 && norm.is_finite()) {
        return None;
    }
    Some(if n.dot(p) > 0.0 { -n / norm } else { n / norm })
}

/// A model pixel: the raycast hit in the world frame and its unit world normal; a zero normal
/// marks a pixel without a usable surface. The fused intensity and its image gradient
/// (per model pixel, central differences) are negative / zero where unknown.
#[derive(Debug, Clone, Copy)]
pub(super) struct ModelPoint {
    pub(super) p_W: [f32; 3],
    pub(super) n_W: [f32; 3],
    pub(super) intensity: f32,
    pub(super) gradient: [f32; 2],
}

impl Default for ModelPoint {
    fn default() -> Self {
        ModelPoint {
            p_W: [0.0; 3],
            n_W: [0.0; 3],
            intensity: -1.0,
            gradient: [0.0; 2],
        }
    }
}

/// Fills `points` (one per model pixel) from the raycast depth `depth` taken from `T_W_C` with
/// intrinsics `k`: once per frame, so ICP iterations only look the points up. Normals are the
/// cross product of the neighbours' differences (InfiniTAM's model normals), facing the camera;
/// a pixel without its four neighbours, or across a depth edge ([`NORMAL_EDGE_GATE`]), has
/// none. `intensity` (−1 = unknown) gives each pixel's
/// intensity and, where both neighbours on each axis have one, its gradient. Returns the
/// number of pixels with a normal.
pub(super) fn model_points(
    depth: &[f32],
    intensity: &[f32],
    k: &Intrinsics,
    T_W_C: &Pose,
    points: &mut [ModelPoint],
) -> usize {
    let (w, h) = (k.width as usize, k.height as usize);
    let point_C = |x: usize, y: usize| k.ray_C(x as f32, y as f32) * depth[y * w + x];
    let R_W_C = T_W_C.rotation.to_rotation_matrix().into_inner();
    let mut surface = 0;
    for (i, out) in points.iter_mut().enumerate().take(w * h) {
        let (x, y) = (i % w, i / w);
        *out = ModelPoint::default();
        if x == 0 || y == 0 || x + 1 == w || y + 1 == h {
            continue;
        }
        let p = point_C(x, y);
        let neighbours = [(x - 1, y), (x + 1, y), (x, y - 1), (x, y + 1)];
        let Some(n_C) = normal(&p, neighbours.map(|(x, y)| point_C(x, y)), 1.0) else {
            continue;
        };
        let p_W = T_W_C * nalgebra::Point3::from(p);
        surface += 1;
        let at = |x: usize, y: usize| intensity.get(y * w + x).copied().unwrap_or(-1.0);
        let (l, r, u, d) = (at(x - 1, y), at(x + 1, y), at(x, y - 1), at(x, y + 1));
        let known = at(x, y) >= 0.0 && [l, r, u, d].iter().all(|&i| i >= 0.0);
        *out = ModelPoint {
            p_W: p_W.coords.into(),
            n_W: (R_W_C * n_C).into(),
            intensity: if known { at(x, y) } else { -1.0 },
            gradient: if known {
                [0.5 * (r - l), 0.5 * (d - u)]
            } else {
                [0.0; 2]
            },
        };
    }
    surface
}

/// The model as raycast: its points, the number with a surface, and the view they were raycast
/// in (intrinsics `k` from `T_W_C`).
pub(super) struct ModelView<'a> {
    pub(super) points: &'a [ModelPoint],
    pub(super) surface: usize,
    pub(super) k: &'a Intrinsics,
    pub(super) T_W_C: &'a Pose,
}

/// Aligns the pyramid to the model, starting from `T_W_predicted`; `bands` is scratch of at
/// least `model.k.height / ROWS_PER_BAND + 1` entries.
pub(super) fn align(
    model: &ModelView<'_>,
    pyramid: &Pyramid,
    T_W_predicted: &Pose,
    config: &TrackingConfig,
    bands: &mut [BandSums],
) -> TrackReport {
    let ModelView {
        points: model,
        surface,
        k,
        T_W_C: T_W_last,
    } = *model;
    let lost = |lost, iterations, residual_m, inlier_share| TrackReport {
        T_W_C: *T_W_last,
        lost: Some(lost),
        iterations,
        residual_m,
        inlier_share,
    };
    if surface < MIN_MODEL_PIXELS {
        return lost(Lost::NoModel, 0, 0.0, 0.0);
    }
    let association = Association {
        model,
        k,
        T_last_W: T_W_last.inverse(),
        R_W_last: T_W_last.rotation.to_rotation_matrix().into_inner(),
        photometric: config.photometric_weight > 0.0,
    };
    let mut T = *T_W_predicted;
    let mut iterations = 0;
    let (mut residual_m, mut inlier_share) = (0.0, 0.0);
    for level in (0..LEVELS).rev() {
        let Some(kl) = &pyramid.intrinsics[level] else {
            continue;
        };
        let input = Input {
            points_C: &pyramid.points_C[level],
            normals_C: &pyramid.normals_C[level],
            intensity: &pyramid.intensity[level],
        };
        let gate_m = config.max_distance_m * (1u32 << level) as f32;
        let valid = pyramid.valid[level].max(1);
        for _ in 0..config.iterations[level] {
            iterations += 1;
            let [sums, photometric] = association.reduce(&T, kl, input, gate_m, bands);
            let count = sums[28];
            if count < 6.0 {
                return lost(Lost::Degenerate, iterations, 0.0, 0.0);
            }
            residual_m = libm::sqrt(sums[27] / count) as f32;
            inlier_share = (count / valid as f64) as f32;
            let Some(xi) = solve(&sums, &photometric, config.photometric_weight) else {
                return lost(Lost::Degenerate, iterations, residual_m, inlier_share);
            };
            let rotation = UnitQuaternion::from_scaled_axis(Vector3::new(xi[0], xi[1], xi[2]));
            let step = Pose::from_parts(
                Translation3::new(xi[3] as f32, xi[4] as f32, xi[5] as f32),
                rotation.cast::<f32>(),
            );
            T = step * T;
            if xi.amax() < f64::from(config.convergence) {
                break;
            }
        }
    }
    if inlier_share < config.min_inlier_share {
        return lost(Lost::TooFewInliers, iterations, residual_m, inlier_share);
    }
    if residual_m.is_nan() || residual_m > config.max_residual_m {
        return lost(Lost::LargeResidual, iterations, residual_m, inlier_share);
    }
    TrackReport {
        T_W_C: T,
        lost: None,
        iterations,
        residual_m,
        inlier_share,
    }
}

/// A pyramid level's input: camera points, their normals (zero = none) and intensities.
#[derive(Clone, Copy)]
struct Input<'a> {
    points_C: &'a [[f32; 3]],
    normals_C: &'a [[f32; 3]],
    intensity: &'a [f32],
}

/// Correspondences whose input and model normals are farther apart than this cosine's angle
/// are rejected: KinectFusion's normal test. 30°, not its 20°: the input here is not smoothed
/// bilaterally first, so its normals are noisier.
const MAX_NORMAL_ANGLE_COS: f32 = 0.866_025_4;

/// The model side of the association: its points and the pose they were raycast from.
struct Association<'a> {
    model: &'a [ModelPoint],
    k: &'a Intrinsics,
    T_last_W: Pose,
    R_W_last: nalgebra::Matrix3<f32>,
    /// Whether the photometric term is summed.
    photometric: bool,
}

impl Association<'_> {
    /// The normal-equation sums (point-to-plane, photometric) of the level's camera points and
    /// intensities `input` (intrinsics `kl`) posed at `T`, band by band in parallel, then added
    /// in band order.
    fn reduce(
        &self,
        T: &Pose,
        kl: &Intrinsics,
        input: Input<'_>,
        gate_m: f32,
        bands: &mut [BandSums],
    ) -> BandSums {
        let (w, h) = (kl.width as usize, kl.height as usize);
        let n = h.div_ceil(ROWS_PER_BAND).min(bands.len());
        let R_W_C = T.rotation.to_rotation_matrix().into_inner();
        let t_W = T.translation.vector;
        let T_last_C = self.T_last_W * T;
        let R_last_C = T_last_C.rotation.to_rotation_matrix().into_inner();
        let t_last = T_last_C.translation.vector;
        par::fill(&mut bands[..n], 1, &|band| {
            let (mut geometric, mut photometric) = (Sums::default(), Sums::default());
            let pixels = band * ROWS_PER_BAND * w..((band + 1) * ROWS_PER_BAND).min(h) * w;
            let points = input.points_C[pixels.clone()].iter();
            let normals = input.normals_C[pixels.clone()].iter();
            for ((&p, &n), &i_in) in points.zip(normals).zip(&input.intensity[pixels]) {
                if n == [0.0; 3] {
                    continue;
                }
                let p_C = Vector3::from(p);
                let q = R_last_C * p_C + t_last;
                let Some((m, offset)) = self.model_point(&q) else {
                    continue;
                };
                let p_W = R_W_C * p_C + t_W;
                let n_W = R_W_C * Vector3::from(n);
                let Some(j) = point_to_plane(&p_W, &n_W, m, gate_m) else {
                    continue;
                };
                geometric.push(j);
                if self.photometric {
                    if let Some(j) = self.photometric_row(&p_W, &q, m, offset, i_in) {
                        photometric.push(j);
                    }
                }
            }
            [geometric.finish(), photometric.finish()]
        });
        let mut total = [[0.0; SUMS]; 2];
        for band in &bands[..n] {
            for (t, b) in total.iter_mut().zip(band) {
                t.iter_mut().zip(b).for_each(|(t, b)| *t += b);
            }
        }
        total
    }

    /// The model pixel that the point `q` (in the last camera's frame) projects to, and the
    /// projection's offset from that pixel's centre, pixels.
    #[inline]
    fn model_point(&self, q: &Vector3<f32>) -> Option<(&ModelPoint, [f32; 2])> {
        if q.z <= 0.0 {
            return None;
        }
        let k = self.k;
        let u = k.fx * q.x / q.z + k.cx + 0.5;
        let v = k.fy * q.y / q.z + k.cy + 0.5;
        if !(u >= 0.0 && v >= 0.0 && u < k.width as f32 && v < k.height as f32) {
            return None;
        }
        let (x, y) = (u as usize, v as usize);
        let m = self.model.get(y * k.width as usize + x)?;
        let offset = [u - x as f32 - 0.5, v - y as f32 - 0.5];
        (m.n_W != [0.0; 3]).then_some((m, offset))
    }

    /// The photometric row `[J, r]` of the world point `p_W` (`q` in the last camera's frame,
    /// `offset` from the model pixel `m`'s centre) with input intensity `i_in`, when both
    /// intensities are known and they differ by at most [`MAX_INTENSITY_RESIDUAL`].
    #[inline]
    fn photometric_row(
        &self,
        p_W: &Vector3<f32>,
        q: &Vector3<f32>,
        m: &ModelPoint,
        offset: [f32; 2],
        i_in: f32,
    ) -> Option<[f32; 7]> {
        if m.intensity < 0.0 || i_in < 0.0 {
            return None;
        }
        let [gx, gy] = m.gradient;
        let r = m.intensity + gx * offset[0] + gy * offset[1] - i_in;
        if r.abs() > MAX_INTENSITY_RESIDUAL {
            return None;
        }
        let (fx, fy, z_inv) = (self.k.fx, self.k.fy, 1.0 / q.z);
        let g_last = Vector3::new(
            fx * gx * z_inv,
            fy * gy * z_inv,
            -(fx * gx * q.x + fy * gy * q.y) * z_inv * z_inv,
        );
        let a = self.R_W_last * g_last;
        let c = p_W.cross(&a);
        Some([c.x, c.y, c.z, a.x, a.y, a.z, r])
    }
}

/// The point-to-plane row `[J, r]` of the world point `p_W` (normal `n_W`) against model
/// point `m`, unless they are farther apart than `gate_m` or their normals differ by more than
/// [`MAX_NORMAL_ANGLE_COS`]'s angle.
#[inline]
fn point_to_plane(
    p_W: &Vector3<f32>,
    n_W: &Vector3<f32>,
    m: &ModelPoint,
    gate_m: f32,
) -> Option<[f32; 7]> {
    let n = Vector3::from(m.n_W);
    let diff = p_W - Vector3::from(m.p_W);
    if diff.norm_squared() > gate_m * gate_m || n.dot(n_W) < MAX_NORMAL_ANGLE_COS {
        return None;
    }
    let c = p_W.cross(&n);
    Some([c.x, c.y, c.z, n.x, n.y, n.z, n.dot(&diff)])
}

/// Correspondences per batch of [`Sums`]: the Jacobian rows of a batch are summed lane by lane
/// (vectorisable without reordering any sum), then added to the f64 totals.
const BATCH: usize = 64;
/// Independent partial sums per batch entry (a fixed order, whatever the vector width).
const LANES: usize = 8;
/// The (row, row) pairs of the 7 Jacobian-and-residual rows summed, in the order of the sums:
/// the 21 upper-triangle entries of JJᵀ, then J·r, then r².
const PAIRS: [(usize, usize); 28] = {
    let mut pairs = [(0, 0); 28];
    let mut e = 0;
    let mut a = 0;
    while a < 6 {
        let mut b = a;
        while b < 6 {
            pairs[e] = (a, b);
            e += 1;
            b += 1;
        }
        a += 1;
    }
    while e < 27 {
        pairs[e] = (e - 21, 6);
        e += 1;
    }
    pairs[27] = (6, 6);
    pairs
};

/// A band's running sums of one term: a batch of rows `[J, r]`, flushed into f64.
struct Sums {
    rows: [[f32; BATCH]; 7],
    len: usize,
    total: [f64; SUMS],
}

impl Default for Sums {
    fn default() -> Self {
        Sums {
            rows: [[0.0; BATCH]; 7],
            len: 0,
            total: [0.0; SUMS],
        }
    }
}

impl Sums {
    /// Adds one row `[J, r]`.
    #[inline]
    fn push(&mut self, j: [f32; 7]) {
        for (row, v) in self.rows.iter_mut().zip(j) {
            row[self.len] = v;
        }
        self.len += 1;
        if self.len == BATCH {
            self.flush();
        }
    }

    /// Sums the batch into the totals and empties it.
    fn flush(&mut self) {
        for row in &mut self.rows {
            row[self.len..].fill(0.0);
        }
        for (total, &(a, b)) in self.total.iter_mut().zip(&PAIRS) {
            let (x, y) = (&self.rows[a], &self.rows[b]);
            let mut lanes = [0.0f32; LANES];
            for (xs, ys) in x.chunks_exact(LANES).zip(y.chunks_exact(LANES)) {
                for l in 0..LANES {
                    lanes[l] += xs[l] * ys[l];
                }
            }
            *total += lanes.iter().map(|&v| f64::from(v)).sum::<f64>();
        }
        self.total[28] += self.len as f64;
        self.len = 0;
    }

    /// The totals, after the last batch.
    fn finish(mut self) -> [f64; SUMS] {
        if self.len > 0 {
            self.flush();
        }
        self.total
    }
}

/// Directions whose eigenvalue of the normal matrix is below this share of the largest are
/// left unmoved: the correspondences do not constrain them (a single plane leaves the motion
/// along it free), and a step there would follow noise (degeneracy-aware ICP, Zhang et al.,
/// ICRA 2016).
const MIN_EIGENVALUE_SHARE: f64 = 1e-3;

/// ξ solving `(H_g + λ H_I) ξ = −(b_g + λ b_I)` from the point-to-plane sums `g` and the
/// photometric sums `photometric` with weight `λ`, within the span of the directions the
/// system constrains ([`MIN_EIGENVALUE_SHARE`]); `None` when it constrains none.
fn solve(g: &[f64; SUMS], photometric: &[f64; SUMS], weight: f32) -> Option<Vector6<f64>> {
    let lambda = f64::from(weight);
    let s = |e: usize| g[e] + lambda * photometric[e];
    let mut a = Matrix6::zeros();
    let mut e = 0;
    for i in 0..6 {
        for j in i..6 {
            a[(i, j)] = s(e);
            a[(j, i)] = s(e);
            e += 1;
        }
    }
    let b = Vector6::from_fn(|i, _| -s(21 + i));
    let eigen = a.symmetric_eigen();
    let largest = eigen.eigenvalues.max();
    if !(largest.is_finite() && largest > 0.0) {
        return None;
    }
    let mut xi = Vector6::zeros();
    for (i, &value) in eigen.eigenvalues.iter().enumerate() {
        if value > MIN_EIGENVALUE_SHARE * largest {
            let v = eigen.eigenvectors.column(i);
            xi += v * (v.dot(&b) / value);
        }
    }
    xi.iter().all(|v| v.is_finite()).then_some(xi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;

    /// A tilted plane's raycast depth gives its normal, facing the camera, at every inner pixel
    /// and none on the border or next to a hole; a linear intensity gives its gradient.
    #[test]
    fn model_normals_are_the_planes_and_face_the_camera() {
        let k = Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 15.5,
            cy: 11.5,
            width: 32,
            height: 24,
        };
        // The plane n·p = 2 with n = (0, 0.6, 0.8) (camera frame), seen along +z.
        let n_C = Vector3::new(0.0, 0.6, 0.8);
        let mut depth: alloc::vec::Vec<f32> = (0..k.pixel_count())
            .map(|i| 2.0 / n_C.dot(&k.ray_C((i % 32) as f32, (i / 32) as f32)))
            .collect();
        depth[5 * 32 + 7] = 0.0;
        let T_W_C = Pose::from_parts(
            Translation3::new(1.0, 2.0, 3.0),
            UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0),
        );
        let mut points = vec![ModelPoint::default(); k.pixel_count()];
        let intensity: alloc::vec::Vec<f32> = (0..k.pixel_count())
            .map(|i| 0.1 + 0.01 * (i % 32) as f32 + 0.02 * (i / 32) as f32)
            .collect();
        let surface = model_points(&depth, &intensity, &k, &T_W_C, &mut points);
        let expected_W = T_W_C.rotation * -n_C;
        assert_eq!(surface, 30 * 22 - 5);
        for (i, m) in points.iter().enumerate() {
            let (x, y) = (i % 32, i / 32);
            let border = x == 0 || y == 0 || x == 31 || y == 23;
            let by_hole = (x as i32 - 7).abs() + (y as i32 - 5).abs() <= 1;
            if border || by_hole {
                assert_eq!(m.n_W, [0.0; 3], "({x}, {y})");
                continue;
            }
            let err = (Vector3::from(m.n_W) - expected_W).norm();
            assert!(err < 1e-3, "({x}, {y}): {err}");
            assert_eq!(m.intensity, intensity[i]);
            let [gx, gy] = m.gradient;
            assert!(
                (gx - 0.01).abs() < 1e-5 && (gy - 0.02).abs() < 1e-5,
                "{gx} {gy}"
            );
            let p_C = k.ray_C(x as f32, y as f32) * depth[i];
            let p_W = T_W_C * nalgebra::Point3::from(p_C);
            assert!((Vector3::from(m.p_W) - p_W.coords).norm() < 1e-5);
        }
    }
}

#[cfg(test)]
mod solve_tests {
    use super::*;

    /// Points of one plane 2 cm behind the model plane z = 1: the step moves the points onto it
    /// and leaves the three motions the plane does not constrain (along x and y, about z) at 0.
    #[test]
    fn a_single_plane_moves_only_along_its_normal() {
        let mut sums = Sums::default();
        for i in 0..200 {
            let (x, y) = ((i % 20) as f32 * 0.05 - 0.5, (i / 20) as f32 * 0.07 - 0.35);
            let m = ModelPoint {
                p_W: [x, y, 1.0],
                n_W: [0.0, 0.0, -1.0],
                ..ModelPoint::default()
            };
            let p_W = Vector3::new(x + 0.003, y - 0.002, 1.02);
            let n_W = Vector3::new(0.0, 0.0, -1.0);
            sums.push(point_to_plane(&p_W, &n_W, &m, 0.1).unwrap());
        }
        let g = sums.finish();
        let xi = solve(&g, &[0.0; SUMS], 0.0).unwrap();
        assert!((xi[5] + 0.02).abs() < 1e-4, "{xi}");
        for free in [2, 3, 4] {
            assert!(xi[free].abs() < 1e-6, "{xi}");
        }
        assert_eq!(solve(&[0.0; SUMS], &[0.0; SUMS], 0.0), None);
    }
}

#[cfg(test)]
mod normal_tests {
    use super::*;

    /// The camera points of the plane z = 1 + 0.5 x (a 27° tilt) in columns 0-11 of a 16 × 8
    /// image, and of the plane z = 0.6 (a step at least 35 cm nearer) in columns 12-15.
    fn tilted_plane_with_a_step() -> (Vec<[f32; 3]>, usize) {
        let k = Intrinsics {
            fx: 20.0,
            fy: 20.0,
            cx: 7.5,
            cy: 3.5,
            width: 16,
            height: 8,
        };
        let points = (0..16 * 8)
            .map(|i| {
                let ray = k.ray_C((i % 16) as f32, (i / 16) as f32);
                // z = 1 + 0.5 x along the ray (x = ray.x z): z = 1 / (1 − 0.5 ray.x).
                let z = if i % 16 >= 12 {
                    0.6
                } else {
                    1.0 / (1.0 - 0.5 * ray.x)
                };
                (ray * z).into()
            })
            .collect();
        (points, 16)
    }

    #[test]
    fn input_normals_are_the_plane_facing_the_camera_and_none_across_an_edge_or_border() {
        let (points, w) = tilted_plane_with_a_step();
        let tilted = Vector3::new(0.5, 0.0, -1.0).normalize();
        for s in [1, 2] {
            let mut out = vec![[1.0; 3]; points.len()];
            normals(&points, w, s, &mut out);
            for (i, n) in out.iter().enumerate() {
                let (x, y) = (i % w, i / w);
                let inside = x >= s && y >= s && x + s < w && y + s < 8;
                let across_the_step = x < 12 && x + s >= 12 || x >= 12 && x < 12 + s;
                if inside && !across_the_step {
                    let n = Vector3::from(*n);
                    let expected = if x < 12 { tilted } else { -Vector3::z() };
                    assert!((n - expected).norm() < 1e-5, "s {s} pixel {x},{y}: {n}");
                } else {
                    assert_eq!(*n, [0.0; 3], "s {s} pixel {x},{y}");
                }
            }
        }
    }

    #[test]
    fn correspondences_with_normals_over_30_degrees_apart_are_rejected() {
        let m = ModelPoint {
            p_W: [0.0, 0.0, 1.0],
            n_W: [0.0, 0.0, -1.0],
            ..ModelPoint::default()
        };
        let p_W = Vector3::new(0.0, 0.0, 1.01);
        let tilted = |deg: f32| {
            let a = deg.to_radians();
            Vector3::new(libm::sinf(a), 0.0, -libm::cosf(a))
        };
        let row = point_to_plane(&p_W, &tilted(25.0), &m, 0.1).unwrap();
        assert!((row[6] + 0.01).abs() < 1e-6, "{row:?}");
        assert_eq!(point_to_plane(&p_W, &tilted(35.0), &m, 0.1), None);
        assert_eq!(
            point_to_plane(&Vector3::new(0.0, 0.0, 1.2), &tilted(0.0), &m, 0.1),
            None
        );
    }
}

#[cfg(test)]
mod photometric_tests {
    use super::*;
    use alloc::vec::Vec;

    /// The photometric row's Jacobian predicts how the residual changes under a small motion
    /// (to first order), on a model whose intensity grows linearly across the image.
    #[test]
    fn photometric_jacobian_matches_finite_differences() {
        let k = Intrinsics {
            fx: 200.0,
            fy: 210.0,
            cx: 31.5,
            cy: 23.5,
            width: 64,
            height: 48,
        };
        let T_W_last = Pose::from_parts(
            Translation3::new(0.3, -0.2, 1.0),
            UnitQuaternion::from_euler_angles(0.1, 0.2, -0.3),
        );
        let model: Vec<ModelPoint> = (0..k.pixel_count())
            .map(|i| ModelPoint {
                p_W: [0.0; 3],
                n_W: [0.0, 0.0, 1.0],
                intensity: 0.2 + 0.004 * (i % 64) as f32 + 0.003 * (i / 64) as f32,
                gradient: [0.004, 0.003],
            })
            .collect();
        let a = Association {
            model: &model,
            k: &k,
            T_last_W: T_W_last.inverse(),
            R_W_last: T_W_last.rotation.to_rotation_matrix().into_inner(),
            photometric: true,
        };
        // The model's intensity at a world point, exactly (it is linear in the pixel).
        let exact = |p_W: &Vector3<f32>| {
            let q = a.T_last_W * nalgebra::Point3::from(*p_W);
            let u = k.fx * q.x / q.z + k.cx;
            let v = k.fy * q.y / q.z + k.cy;
            0.2 + 0.004 * u + 0.003 * v
        };
        let xi = [2e-3f32, -1e-3, 1.5e-3, 1e-3, 2e-3, -1.5e-3];
        let step = Pose::from_parts(
            Translation3::new(xi[3], xi[4], xi[5]),
            UnitQuaternion::from_scaled_axis(Vector3::new(xi[0], xi[1], xi[2])),
        );
        let mut checked = 0;
        for (x, y, z) in [(10.0, 12.0, 1.5), (40.0, 30.0, 2.0), (55.0, 5.0, 1.2)] {
            let p_C = k.ray_C(x, y) * z;
            let p_W = T_W_last * nalgebra::Point3::from(p_C);
            let q = a.T_last_W * p_W;
            let (m, offset) = a.model_point(&q.coords).unwrap();
            let i_in = exact(&p_W.coords) - 0.05;
            let j = a
                .photometric_row(&p_W.coords, &q.coords, m, offset, i_in)
                .unwrap();
            assert!((j[6] - 0.05).abs() < 1e-5, "{}", j[6]);
            let moved = (step * p_W).coords;
            let change = exact(&moved) - exact(&p_W.coords);
            let predicted: f32 = (0..6).map(|e| j[e] * xi[e]).sum();
            assert!(
                (change - predicted).abs() < 0.02 * change.abs() + 1e-6,
                "{change} vs {predicted}"
            );
            checked += 1;
        }
        assert_eq!(checked, 3);
    }
}
