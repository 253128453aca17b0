//! Frame-to-model camera tracking (KinectFusion, Newcombe et al. 2011; InfiniTAM's depth
//! tracker): the fused TSDF is raycast from the last pose, and the new depth frame is aligned
//! to it by point-to-plane ICP with projective data association, coarse to fine over a depth
//! pyramid, optionally with a photometric term against the fused colour
//! (`TrackingConfig::photometric_weight`). Correspondences are gated by distance and by the
//! angle between the input's and the model's normals (KinectFusion's test).
//!
//! ICP starts from the constant-velocity prediction (the last motion applied again) when the
//! last two frames were tracked, else from the last pose.
//!
//! Per frame, the model's world points and normals (from neighbouring raycast depths, as
//! InfiniTAM's) and the input's camera points and normals are computed once, and the model's
//! rays start just before the last frame's depth when the raycast is taken from that frame's
//! pose (InfiniTAM bounds its rays by the projected blocks only).
//!
//! Deterministic: every reduction sums fixed row bands in band order, so the pose does not
//! depend on the thread count. Buffers are sized at the first frame of an image size.

mod icp;
mod pyramid;

use crate::camera::{Frame, Intrinsics, Pose};
use crate::config::IntegrationConfig;
use crate::error::{Error, Result};
use crate::extract::{raycast, RaycastImage};
use crate::map::VoxelMap;
use alloc::vec::Vec;
use pyramid::Pyramid;

/// Tracking settings. `Default`: InfiniTAM's three levels and gates, KinectFusion's iteration
/// counts (InfiniTAM's 2 at the finest level lose frames after a 25° turn that 4 follow).
#[derive(Debug, Clone, PartialEq)]
pub struct TrackingConfig {
    /// ICP iterations per pyramid level, finest first (levels halve the image each).
    pub iterations: [u8; 3],
    /// Correspondences farther apart than this are rejected, metres, at the finest level (×2
    /// per coarser level): KinectFusion's 10 cm.
    pub max_distance_m: f32,
    /// The frame is lost when fewer than this share of its pixels with depth (finest level)
    /// find a correspondence (pixels without a normal find none).
    pub min_inlier_share: f32,
    /// The frame is lost when the final RMS point-to-plane residual exceeds this, metres.
    pub max_residual_m: f32,
    /// Iterations stop once an update moves less than this (metres, or radians of rotation).
    pub convergence: f32,
    /// Weight of the photometric term's normal equations against point-to-plane's (intensity
    /// 0..1 against metres; Open3D's hybrid odometry weighs them 0.032 : 0.968). Default 0,
    /// depth alone: at 0.033 the term lowered the ATE on two rendered ScanNet streams and
    /// raised it on a third and on 7-Scenes, whose colour is not registered to its depth.
    /// Only pixels that pass the point-to-plane tests add photometric rows.
    pub photometric_weight: f32,
}

impl TrackingConfig {
    /// Gates and thresholds finite and in range: distances and the residual positive, the
    /// inlier share in [0, 1], the convergence step non-negative, at least one iteration.
    pub fn validate(&self) -> Result<()> {
        let positive = |v: f32| v.is_finite() && v > 0.0;
        if !positive(self.max_distance_m) {
            return Err(Error::InvalidConfig("tracking.max_distance_m"));
        }
        if !positive(self.max_residual_m) {
            return Err(Error::InvalidConfig("tracking.max_residual_m"));
        }
        if !(0.0..=1.0).contains(&self.min_inlier_share) {
            return Err(Error::InvalidConfig("tracking.min_inlier_share (0 to 1)"));
        }
        if !(self.convergence.is_finite() && self.convergence >= 0.0) {
            return Err(Error::InvalidConfig("tracking.convergence"));
        }
        if !(self.photometric_weight.is_finite() && self.photometric_weight >= 0.0) {
            return Err(Error::InvalidConfig("tracking.photometric_weight"));
        }
        if self.iterations.iter().all(|&n| n == 0) {
            return Err(Error::InvalidConfig("tracking.iterations (all zero)"));
        }
        Ok(())
    }
}

impl Default for TrackingConfig {
    fn default() -> Self {
        TrackingConfig {
            iterations: [4, 5, 10],
            max_distance_m: 0.1,
            min_inlier_share: 0.2,
            max_residual_m: 0.02,
            convergence: 1e-5,
            photometric_weight: 0.0,
        }
    }
}

/// Why a frame could not be tracked. Policy: the frame is not integrated, the last pose is kept,
/// and the next frame is tracked from it. [`TrackReport`]'s `inlier_share` and `residual_m`
/// give the figures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lost {
    /// The raycast of the map from the last pose shows (almost) no surface.
    NoModel,
    /// Fewer correspondences than `min_inlier_share` of the valid pixels.
    TooFewInliers,
    /// The ICP system constrained no direction of motion (no correspondence with a usable
    /// normal); weakly constrained directions alone are left unmoved instead.
    Degenerate,
    /// The final RMS residual above `max_residual_m`.
    LargeResidual,
}

impl Lost {
    /// Short name for reports ("no_model", "too_few_inliers", "degenerate", "large_residual").
    pub fn name(self) -> &'static str {
        match self {
            Lost::NoModel => "no_model",
            Lost::TooFewInliers => "too_few_inliers",
            Lost::Degenerate => "degenerate",
            Lost::LargeResidual => "large_residual",
        }
    }
}

/// What tracking one frame did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackReport {
    /// The estimated `T_W_C`, or the last pose when lost.
    pub T_W_C: Pose,
    /// `None` when tracked.
    pub lost: Option<Lost>,
    /// ICP iterations run over all levels.
    pub iterations: u32,
    /// RMS point-to-plane residual of the last iteration at the finest level, metres.
    pub residual_m: f32,
    /// Share of the finest level's valid pixels with a correspondence.
    pub inlier_share: f32,
}

/// The tracker's reusable state: the model raycast and the depth pyramid.
pub struct Tracker {
    model: Option<RaycastImage>,
    /// The pose of the last tracked frame, whose depth the pyramid still holds until the next
    /// frame's is built: a raycast from that same pose starts its rays just before that depth.
    pyramid_T_W_C: Option<Pose>,
    /// The estimate before `pyramid_T_W_C`, when both frames were tracked: the last motion.
    /// Read only while `pyramid_T_W_C` is the pose the next frame is tracked from.
    previous_T_W_C: Option<Pose>,
    model_points: Vec<icp::ModelPoint>,
    pyramid: Pyramid,
    bands: Vec<icp::BandSums>,
}

impl Default for Tracker {
    fn default() -> Self {
        Self::new()
    }
}

impl Tracker {
    /// An empty tracker; buffers are sized at the first frame.
    pub fn new() -> Self {
        Tracker {
            model: None,
            pyramid_T_W_C: None,
            previous_T_W_C: None,
            model_points: Vec::new(),
            pyramid: Pyramid::default(),
            bands: Vec::new(),
        }
    }

    /// Bytes the tracker holds once it has tracked a frame of `intrinsics`' size: the pyramid
    /// (depth, camera points, normals and intensity per level), the model raycast at half
    /// resolution with its start depths, the model points and the reduction bands.
    /// `MemoryBudget` knows no image size, so a tracking configuration adds this to it.
    pub fn memory_bytes(intrinsics: &Intrinsics) -> usize {
        use crate::mem::bytes;
        let levels: usize = (0..pyramid::LEVELS)
            .map(|l| level_intrinsics(intrinsics, l).pixel_count())
            .map(|n| bytes::<f32>(n) * 2 + bytes::<[f32; 3]>(n) * 2)
            .sum();
        let km = level_intrinsics(intrinsics, MODEL_LEVEL);
        let n = km.pixel_count();
        let model = RaycastImage::memory_bytes(&km) + bytes::<f32>(n);
        let bands = intrinsics.height as usize / icp::ROWS_PER_BAND + 1;
        levels + model + bytes::<icp::ModelPoint>(n) + bytes::<icp::BandSums>(bands)
    }

    /// Estimates `frame`'s pose against `map` seen from `T_W_last`; `frame.T_W_C` is not used
    /// (it must still be finite: the frame is validated as for integration). An invalid frame
    /// is an error; a frame that cannot be aligned is a report with `lost`. ICP starts from the
    /// constant-velocity prediction when `T_W_last` is this tracker's last estimate and the one
    /// before it was tracked too (weakly constrained views then follow the walk instead of
    /// sliding), else from `T_W_last`.
    pub fn track(
        &mut self,
        map: &VoxelMap,
        frame: &Frame<'_>,
        T_W_last: &Pose,
        integration: &IntegrationConfig,
        config: &TrackingConfig,
    ) -> Result<TrackReport> {
        frame.validate()?;
        let k = frame.intrinsics;
        let km = level_intrinsics(&k, MODEL_LEVEL);
        let model = match &mut self.model {
            Some(m) if m.width() == km.width && m.height() == km.height => m,
            slot => slot.insert(RaycastImage::for_tracking(&km)),
        };
        let i = integration;
        let (mu, near, far) = (i.truncation_m, i.min_depth_m, i.max_depth_m);
        let photometric = config.photometric_weight > 0.0;
        model.set_intensity(photometric);
        let same_view = self.pyramid.intrinsics[MODEL_LEVEL] == Some(km);
        let continues = self.pyramid_T_W_C == Some(*T_W_last);
        let T_W_predicted = match self.previous_T_W_C {
            Some(T_W_previous) if continues => {
                let mut T = T_W_last * T_W_previous.inverse() * T_W_last;
                // The inverse takes the rotation as unit: without this its rounding compounds.
                T.rotation.renormalize();
                T
            }
            _ => *T_W_last,
        };
        if same_view && continues {
            let margin_m = RAY_START_MARGIN_TRUNCATIONS * mu;
            self.pyramid
                .ray_starts(MODEL_LEVEL, margin_m, model.starts_m_mut());
        } else {
            model.clear_starts();
        }
        raycast(map, &km, T_W_last, mu, near, far, model)?;
        self.pyramid.build(frame, near, far, photometric);
        self.pyramid_T_W_C = None;
        let bands = k.height as usize / icp::ROWS_PER_BAND + 1;
        self.bands.resize(bands, [[0.0; icp::SUMS]; 2]);
        self.model_points
            .resize(model.depth_m().len(), icp::ModelPoint::default());
        let surface = icp::model_points(
            model.depth_m(),
            model.intensity(),
            &km,
            T_W_last,
            &mut self.model_points,
        );
        let view = icp::ModelView {
            points: &self.model_points,
            surface,
            k: &km,
            T_W_C: T_W_last,
        };
        let report = icp::align(
            &view,
            &self.pyramid,
            &T_W_predicted,
            config,
            &mut self.bands,
        );
        self.previous_T_W_C = continues.then_some(*T_W_last);
        if report.lost.is_none() {
            self.pyramid_T_W_C = Some(report.T_W_C);
        }
        Ok(report)
    }
}

/// Rays of the model raycast start this many truncation distances before the last frame's
/// depth (the nearest in a pixel's 3 × 3 neighbourhood): the fused surface lies within the
/// sensor noise of it, and the field is positive (free) that far in front.
const RAY_START_MARGIN_TRUNCATIONS: f32 = 1.0;

/// The pyramid level whose resolution the model is raycast at. Why: the raycast is most of
/// tracking's time (about 4/5 at full resolution, 7-Scenes at 1 cm), and a half-resolution
/// model still gives every full-resolution point a surface within a pixel. A simplification of
/// InfiniTAM, which raycasts at full resolution.
const MODEL_LEVEL: usize = 1;

/// The intrinsics of pyramid level `level` (each level halves the image).
fn level_intrinsics(k: &Intrinsics, level: usize) -> Intrinsics {
    let s = 1.0 / (1u32 << level) as f32;
    Intrinsics {
        fx: k.fx * s,
        fy: k.fy * s,
        cx: (k.cx + 0.5) * s - 0.5,
        cy: (k.cy + 0.5) * s - 0.5,
        width: k.width >> level,
        height: k.height >> level,
    }
}
