//! Settings of stages 3-4: the clusterer, the supervoxel size and the tracking, re-clustering
//! and capacity limits, with their valid ranges.

use crate::error::{Error, Result};

/// Which clustering algorithm re-clusters the working set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClusterMethod {
    /// Lin et al. 2018 fusion + exchange with SVNet's changes (the paper's method).
    BoundaryPreserving,
    /// Papon et al. 2013 VCCS seeded region growing (the paper's "w/o BP" ablation).
    Vccs,
}

/// Largest supervoxel size R, metres. Region growing runs about 1.8 R / voxel rounds and never
/// stops early, so an unbounded R hangs; 4 m is 16× the paper's 0.25 m.
pub const MAX_SUPERVOXEL_SIZE_M: f32 = 4.0;
/// Supervoxel size R in voxels, checked by `Config::validate` where the voxel size is known:
/// at least one voxel (a smaller R has no meaning on the grid), at most 256 (≈ 460 growing
/// rounds, bounded work per update).
pub const SUPERVOXEL_SIZE_RANGE_VOXELS: (f32, f32) = (1.0, 256.0);

/// Supervoxel settings; `Default` follows the paper (R = 0.25 m, K = 10, 2000 exchanges).
#[derive(Debug, Clone, PartialEq)]
pub struct SupervoxelConfig {
    /// Supervoxel size R, metres: the target count is the number of occupied R-cells [paper §5.6].
    /// In (0, [`MAX_SUPERVOXEL_SIZE_M`]] and [`SUPERVOXEL_SIZE_RANGE_VOXELS`] voxels.
    pub supervoxel_size_m: f32,
    /// Neighbours stored per supervoxel (the SVConv neighbourhood) [paper §3.1].
    pub k_neighbours: usize,
    /// Exchange sweeps stop once fewer voxels than this change in one sweep [paper §3.1].
    pub exchange_min_changes: u32,
    /// λ₀ (median nearest-neighbour distance) is multiplied by this [paper: "8× larger"].
    pub lambda_scale: f32,
    /// Size rule [DESIGN, §1.8]: a merge or exchange move is refused when the supervoxel would
    /// exceed this many times the nominal size s_nom (`cluster.rs`). Keeps sizes nearly equal.
    pub max_size_ratio: f32,
    /// ... except when one side is smaller than this many times s_nom (crease and edge
    /// stragglers; `bp.rs`).
    pub min_size_ratio: f32,
    /// Weight of ‖p_a − p_b‖ / R in the distance (SVNet's engine: 0.2).
    pub spatial_weight: f32,
    /// Weight of ‖c_a − c_b‖ with RGB in 0..255 (SVNet's engine: 0.002).
    pub colour_weight: f32,
    /// A clustered voxel counts as moved when its normal turned by more than this (cosine).
    pub normal_change_cos: f32,
    /// ... or when its normalised SDF moved by more than this (0.1 = 0.4 voxel at μ = 4 voxels).
    pub sdf_change: f32,
    /// ... or when its colour moved by more than this L1 distance (sum over RGB, 0..765).
    pub colour_change: u16,
    /// Tracked voxels still on the surface are tested against these thresholds on every
    /// this-many-th scan of their block (blocks staggered); new, removed and edited voxels
    /// (`VoxelMap::block_edits`) are found on every scan. 1 tests every voxel every scan.
    /// Default 4: the block scan costs about 38 % less at 1 cm, and drift is found at most
    /// 3 scans late (`track.rs`).
    pub drift_test_period_scans: u8,
    /// A touched supervoxel whose members changed this many times per member since it formed
    /// (and that is thick, below) is dissolved and its voxels clustered again (`cluster.rs`);
    /// 0 turns this off. It keeps its id when most of its members form most of one new
    /// cluster (`assign.rs`). Default 0.25: with the thickness test, progressive purity stays
    /// within a point of a full re-clustering on long walks (the ignored test
    /// `progressive_is_within_a_point_on_18_long_walks`) at 2-85 % more voxels clustered.
    pub recluster_changes: f32,
    /// ... and whose members spread at least this far (standard deviation, m) along its mean
    /// normal: a flat patch is kept, one that spans two layers or bends over an edge is redone.
    /// 0 re-clusters every changed one (up to 3× the clustering work at 1 cm).
    pub recluster_thickness_m: f32,
    /// Per frame, at most this many times (new voxels + s_nom) old members are re-clustered.
    pub recluster_budget: f32,
    /// Surface voxels tracked at once (about 70 bytes each: the surface record, 44; member
    /// links, 12; working-set entry, 8; free list, 4); further ones are refused and counted.
    pub max_surface_voxels: u32,
    /// Changed voxels recorded per frame; the rest are deferred (see [`super::track`]).
    pub max_changed_voxels: u32,
    /// New voxels clustered per frame (about 400 bytes each of scratch); further ones wait.
    pub max_working_voxels: u32,
    /// Supervoxel arena capacity; further clusters are refused and counted.
    pub max_supervoxels: u32,
}

impl Default for SupervoxelConfig {
    fn default() -> Self {
        SupervoxelConfig {
            supervoxel_size_m: 0.25,
            k_neighbours: 10,
            exchange_min_changes: 2000,
            lambda_scale: 8.0,
            max_size_ratio: 2.0,
            min_size_ratio: 0.25,
            spatial_weight: 0.2,
            colour_weight: 0.002,
            normal_change_cos: 0.95,
            sdf_change: 0.1,
            colour_change: 30,
            drift_test_period_scans: 4,
            recluster_changes: 0.25,
            recluster_thickness_m: 0.02,
            recluster_budget: 2.0,
            max_surface_voxels: 1 << 20,
            max_changed_voxels: 1 << 15,
            max_working_voxels: 1 << 16,
            max_supervoxels: 1 << 14,
        }
    }
}

impl SupervoxelConfig {
    /// Checks every field against its documented range.
    pub fn validate(&self) -> Result<()> {
        let positive = |x: f32| x.is_finite() && x > 0.0;
        if !(positive(self.supervoxel_size_m) && self.supervoxel_size_m <= MAX_SUPERVOXEL_SIZE_M) {
            return Err(Error::InvalidConfig("supervoxel.supervoxel_size_m"));
        }
        if self.k_neighbours == 0 || self.k_neighbours > 64 {
            return Err(Error::InvalidConfig("supervoxel.k_neighbours"));
        }
        let ratios = (0.0..=1.0).contains(&self.min_size_ratio) && self.max_size_ratio >= 1.0;
        if !(positive(self.lambda_scale) && ratios) {
            return Err(Error::InvalidConfig(
                "supervoxel.lambda_scale/max_size_ratio",
            ));
        }
        if !(self.spatial_weight >= 0.0 && self.colour_weight >= 0.0) {
            return Err(Error::InvalidConfig(
                "supervoxel.spatial_weight/colour_weight",
            ));
        }
        if !((-1.0..=1.0).contains(&self.normal_change_cos) && self.sdf_change >= 0.0) {
            return Err(Error::InvalidConfig(
                "supervoxel.normal_change_cos/sdf_change",
            ));
        }
        if self.drift_test_period_scans == 0 {
            return Err(Error::InvalidConfig("supervoxel.drift_test_period_scans"));
        }
        let finite = |x: f32| x.is_finite() && x >= 0.0;
        if !(finite(self.recluster_changes)
            && finite(self.recluster_budget)
            && finite(self.recluster_thickness_m))
        {
            return Err(Error::InvalidConfig(
                "supervoxel.recluster_changes/recluster_budget/recluster_thickness_m",
            ));
        }
        if self.max_surface_voxels == 0
            || self.max_surface_voxels >= u32::MAX / 2
            || self.max_changed_voxels == 0
            || self.max_working_voxels == 0
            || self.max_working_voxels >= (1 << 26)
            || self.max_supervoxels == 0
            || self.max_supervoxels >= u32::MAX / 2
        {
            return Err(Error::InvalidConfig("supervoxel.max_*"));
        }
        Ok(())
    }
}
