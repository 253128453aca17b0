//! `align`: point-to-plane ICP with projective data association, coarse to fine. Each input
//! point `p_W = T · p_C` is projected into the model raycast (seen from the last pose); the
//! model point `m_W` and normal `n` at that pixel give the residual `r = n · (p_W − m_W)`, and
//! the small motion `ξ = (ω, τ)` minimising `Σ (r + (p_W × n)·ω + n·τ)²` updates `T ← exp(ξ) T`.

use super::pyramid::{Pyramid, LEVELS};
use super::{Lost, TrackReport, TrackingConfig};
use crate::camera::{Intrinsics, Pose};
use crate::extract::RaycastImage;
use crate::par;
use nalgebra::{Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};

/// Image rows per reduction band: the unit of parallel work, fixed so the sums (added band by
/// band in order) never depend on the thread count.
pub(super) const ROWS_PER_BAND: usize = 8;
/// f64 sums per band: the 21 upper-triangle entries of ΣJJᵀ, the 6 of ΣJr, Σr² and the count.
pub(super) const SUMS: usize = 29;
/// Model pixels with a surface below which there is nothing to track against.
const MIN_MODEL_PIXELS: usize = 100;

/// Aligns the pyramid to `model` (raycast from `T_W_last` with intrinsics `k`); `bands` is
/// scratch of at least `k.height / ROWS_PER_BAND + 1` entries.
pub(super) fn align(
    model: &RaycastImage,
    pyramid: &Pyramid,
    k: &Intrinsics,
    T_W_last: &Pose,
    config: &TrackingConfig,
    bands: &mut [[f64; SUMS]],
) -> TrackReport {
    let lost = |lost, iterations, residual_m, inlier_share| TrackReport {
        T_W_C: *T_W_last,
        lost: Some(lost),
        iterations,
        residual_m,
        inlier_share,
    };
    if model.depth_m().iter().filter(|&&d| d > 0.0).count() < MIN_MODEL_PIXELS {
        return lost(Lost::NoModel, 0, 0.0, 0.0);
    }
    let association = Association {
        model,
        k,
        T_W_last: *T_W_last,
        T_last_W: T_W_last.inverse(),
    };
    let mut T = *T_W_last;
    let mut iterations = 0;
    let (mut residual_m, mut inlier_share) = (0.0, 0.0);
    for level in (0..LEVELS).rev() {
        let (Some(kl), depth) = (&pyramid.intrinsics[level], &pyramid.levels[level]) else {
            continue;
        };
        let gate_m = config.max_distance_m * (1u32 << level) as f32;
        let valid = depth.iter().filter(|&&d| d > 0.0).count().max(1);
        for _ in 0..config.iterations[level] {
            iterations += 1;
            let sums = association.reduce(&T, kl, depth, gate_m, bands);
            let count = sums[28];
            if count < 6.0 {
                return lost(Lost::Degenerate, iterations, 0.0, 0.0);
            }
            residual_m = libm::sqrt(sums[27] / count) as f32;
            inlier_share = (count / valid as f64) as f32;
            let Some(xi) = solve(&sums) else {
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

/// The model side of the association: the raycast and the pose it was taken from.
struct Association<'a> {
    model: &'a RaycastImage,
    k: &'a Intrinsics,
    T_W_last: Pose,
    T_last_W: Pose,
}

impl Association<'_> {
    /// The normal-equation sums of the level image `depth` (intrinsics `kl`) posed at `T`,
    /// band by band in parallel, then added in band order.
    fn reduce(
        &self,
        T: &Pose,
        kl: &Intrinsics,
        depth: &[f32],
        gate_m: f32,
        bands: &mut [[f64; SUMS]],
    ) -> [f64; SUMS] {
        let (w, h) = (kl.width as usize, kl.height as usize);
        let n = h.div_ceil(ROWS_PER_BAND).min(bands.len());
        par::fill(&mut bands[..n], 1, &|band| {
            let mut s = [0.0; SUMS];
            let rows = band * ROWS_PER_BAND..((band + 1) * ROWS_PER_BAND).min(h);
            for y in rows {
                for x in 0..w {
                    let d = depth[y * w + x];
                    if d > 0.0 {
                        let p_W = T * nalgebra::Point3::from(kl.ray_C(x as f32, y as f32) * d);
                        if let Some((m_W, n_W)) = self.model_point(&p_W) {
                            accumulate(&mut s, &p_W.coords, &m_W, &n_W, gate_m);
                        }
                    }
                }
            }
            s
        });
        let mut total = [0.0; SUMS];
        for band in &bands[..n] {
            total.iter_mut().zip(band).for_each(|(t, b)| *t += b);
        }
        total
    }

    /// The model point and normal at the pixel `p_W` projects to, seen from the last pose.
    #[inline]
    fn model_point(&self, p_W: &nalgebra::Point3<f32>) -> Option<(Vector3<f32>, Vector3<f32>)> {
        let q = self.T_last_W * p_W;
        if q.z <= 0.0 {
            return None;
        }
        let k = self.k;
        let u = k.fx * q.x / q.z + k.cx + 0.5;
        let v = k.fy * q.y / q.z + k.cy + 0.5;
        if !(u >= 0.0 && v >= 0.0 && u < k.width as f32 && v < k.height as f32) {
            return None;
        }
        let (u, v) = (u as usize, v as usize);
        let i = v * k.width as usize + u;
        let dm = *self.model.depth_m().get(i)?;
        let n = Vector3::from(*self.model.normals_W().get(i)?);
        if dm <= 0.0 || n == Vector3::zeros() {
            return None;
        }
        let m_W = self.T_W_last * nalgebra::Point3::from(k.ray_C(u as f32, v as f32) * dm);
        Some((m_W.coords, n))
    }
}

/// Adds one correspondence to the sums, unless it is farther apart than `gate_m`.
#[inline]
fn accumulate(
    s: &mut [f64; SUMS],
    p: &Vector3<f32>,
    m: &Vector3<f32>,
    n: &Vector3<f32>,
    gate_m: f32,
) {
    let diff = p - m;
    if diff.norm_squared() > gate_m * gate_m {
        return;
    }
    let r = f64::from(n.dot(&diff));
    let c = p.cross(n);
    let j = [c.x, c.y, c.z, n.x, n.y, n.z].map(f64::from);
    let mut e = 0;
    for a in 0..6 {
        for b in a..6 {
            s[e] += j[a] * j[b];
            e += 1;
        }
    }
    for a in 0..6 {
        s[21 + a] += j[a] * r;
    }
    s[27] += r * r;
    s[28] += 1.0;
}

/// ξ solving `(ΣJJᵀ) ξ = −ΣJr`, or `None` when the system is singular.
fn solve(s: &[f64; SUMS]) -> Option<Vector6<f64>> {
    let mut a = Matrix6::zeros();
    let mut e = 0;
    for i in 0..6 {
        for j in i..6 {
            a[(i, j)] = s[e];
            a[(j, i)] = s[e];
            e += 1;
        }
    }
    let b = Vector6::from_fn(|i, _| -s[21 + i]);
    let xi = a.cholesky()?.solve(&b);
    xi.iter().all(|v| v.is_finite()).then_some(xi)
}
