//! Model inputs from the supervoxel arena. This is the one code path that both inference
//! (`segment`) and training-sample collection (`svseg collect`) use, so a trained model sees
//! exactly the inputs it was trained on.
//!
//! Per supervoxel `s_0` and K entries `s_k`: `s_0` itself, then the first K − 1 of its arena
//! neighbours (nearest adjacent first; the arena pads missing ones with `s_0`):
//! - displacement `centroid(s_0) − centroid(s_k)`, metres;
//! - features `[centroid xyz (m, world), mean colour rgb (0..1), mean normal xyz, label
//!   distribution (M)]`, raw (the model normalises).
//!
//! Label distribution P(s), by the model's [`LabelWeighting`]: each labelled member voxel adds
//! one (`VoxelCount`, from the arena's histogram, O(1)) or `1 + max(W(v), 0)` (`FusionWeight`,
//! algorithms.md §3.2 with a guard for just-flipped voxels, from the map's current labels and
//! confidences, O(members)), or the members' fused Bayes posterior (`Posterior`, the `psf`
//! rule, from the Bayes side arena, O(members · M)). All zeros when no member carries a label.

use crate::error::{Error, Result};
use crate::labels::bayes::SemanticArena;
use crate::map::VoxelMap;
use crate::mem::{bytes, filled};
use crate::model::LabelWeighting;
use crate::segment::psf;
use crate::supervoxel::{SupervoxelArena, Supervoxels};
use alloc::vec::Vec;

/// Which feature groups are filled; the others are written as zeros. The paper's "w/o 3D"
/// and "w/o 2D" ablations [paper §5.4] train and run with one group off.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FeatureMask {
    /// Position, colour and normal (the 3D geometric feature f^s).
    pub geometry: bool,
    /// The label distribution P(s) from the fused 2D labels.
    pub labels: bool,
}

/// Which supervoxels fill entries 1..K of a supervoxel's inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Neighbourhood {
    /// The arena's adjacent supervoxels, nearest first (SVConv: on-surface neighbours).
    Adjacent,
    /// The nearest live supervoxels by centroid distance, adjacent or not (the paper's
    /// PointConv-Uniform, §5.3: centroids as uniformly sampled points, Euclidean kNN). Ties go to
    /// the lower slot; when fewer exist the rest repeat the supervoxel itself.
    Nearest,
}

impl FeatureMask {
    /// Both groups (the full model).
    pub const ALL: FeatureMask = FeatureMask {
        geometry: true,
        labels: true,
    };
}

/// Which inputs a model takes: its mode's neighbourhood and feature groups, and the label
/// weighting it was trained with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputSpec {
    /// Entries 1..K.
    pub neighbourhood: Neighbourhood,
    /// Feature groups filled.
    pub mask: FeatureMask,
    /// Weighting of P(s).
    pub weighting: LabelWeighting,
}

/// Builds model inputs for one engine (or sample collector), keeping the label distributions
/// of [`LabelWeighting::FusionWeight`] and [`LabelWeighting::Posterior`] per slot between
/// frames: an entry is recomputed only after a keyframe fused labels, or after its supervoxel
/// was dirty and its members are not the same voxels as before, so a neighbour usually costs
/// O(M) instead of O(members · M). Sized once; no allocation after.
pub struct InputBuilder {
    spec: InputSpec,
    classes: usize,
    /// Per slot: its normalised weighted distribution (M values) ...
    distribution: Vec<f32>,
    /// ... and whether it is current.
    current: Vec<bool>,
    /// The stale slots of one call (each at most once: capacity = the arena's slots) ...
    stale: Vec<u32>,
    /// ... and the rows one parallel round recomputes (`REFRESH_ROUND × M`) ...
    scratch: Vec<f32>,
    /// ... and those slots' membership signatures.
    scratch_signature: Vec<u64>,
    /// Per slot: the membership signature its kept distribution was computed for (0: none).
    /// Between keyframes a distribution depends only on which voxels are members, so a dirty
    /// slot whose members merely moved keeps it.
    signature: Vec<u64>,
}

/// Stale slots recomputed per parallel round (the scratch rows).
const REFRESH_ROUND: usize = 512;

impl InputBuilder {
    /// A builder for `spec` over an arena of `slots` slots and `classes` classes.
    pub fn new(spec: InputSpec, slots: usize, classes: usize) -> Result<Self> {
        let cached = Self::cached_slots(spec.weighting, slots);
        if spec.weighting == LabelWeighting::Posterior && classes > psf::MAX_CLASSES {
            return Err(Error::InvalidConfig(
                "features: a posterior label input fuses at most 64 classes",
            ));
        }
        Ok(Self {
            spec,
            classes,
            distribution: filled(cached * classes, 0.0f32)?,
            current: filled(cached, false)?,
            stale: filled(cached, 0u32)?,
            scratch: filled(cached.min(REFRESH_ROUND) * classes, 0.0f32)?,
            scratch_signature: filled(cached.min(REFRESH_ROUND), 0u64)?,
            signature: filled(cached, 0u64)?,
        })
    }

    /// Slots whose label distribution is kept (every slot, unless the input counts voxels).
    fn cached_slots(weighting: LabelWeighting, slots: usize) -> usize {
        match weighting {
            LabelWeighting::FusionWeight | LabelWeighting::Posterior => slots,
            LabelWeighting::VoxelCount => 0,
        }
    }

    /// Bytes [`InputBuilder::new`] allocates.
    pub fn memory_bytes(weighting: LabelWeighting, slots: usize, classes: usize) -> usize {
        let cached = Self::cached_slots(weighting, slots);
        let round = cached.min(REFRESH_ROUND);
        bytes::<f32>(cached.saturating_mul(classes))
            + bytes::<bool>(cached)
            + bytes::<u32>(cached)
            + bytes::<f32>(round * classes)
            + bytes::<u64>(round)
            + bytes::<u64>(cached)
    }

    /// The inputs this builder writes.
    pub fn spec(&self) -> InputSpec {
        self.spec
    }

    /// Forgets what the last frame changed: every entry after a keyframe (`labels_fused`),
    /// else the entries of the `dirty` slots (`Supervoxels::dirty`). Call once per frame.
    pub fn invalidate(&mut self, dirty: &[u32], labels_fused: bool) {
        if labels_fused {
            self.current.fill(false);
            self.signature.fill(0);
        } else {
            for &s in dirty {
                if let Some(c) = self.current.get_mut(s as usize) {
                    *c = false;
                }
            }
        }
    }

    /// Writes the inputs of the supervoxels `slots` (all live) into `displacements_m`
    /// (`n × K × 3`) and `features` (`n × K × (9 + M)`), M = the arena's class count, with the
    /// label distributions read from `source`.
    pub fn build_inputs(
        &mut self,
        supervoxels: &Supervoxels,
        source: LabelSource<'_>,
        slots: &[u32],
        displacements_m: &mut [f32],
        features: &mut [f32],
    ) -> Result<()> {
        let arena = supervoxels.arena();
        let k = arena.k();
        let m = arena.classes();
        let f = crate::model::architecture::GEOMETRY_CHANNELS + m;
        let n = slots.len();
        for (buffer, expected, actual) in [
            ("displacements", n * k * 3, displacements_m.len()),
            ("features", n * k * f, features.len()),
        ] {
            if expected != actual {
                return Err(Error::BufferSize {
                    buffer,
                    expected,
                    actual,
                });
            }
        }
        if m != self.classes {
            return Err(Error::InvalidConfig(
                "features: class count differs from the builder's",
            ));
        }
        if self.spec.weighting == LabelWeighting::Posterior && source.semantic.is_none() {
            return Err(Error::InvalidConfig(
                "features: a posterior label input needs Bayes label fusion",
            ));
        }
        self.refresh(supervoxels, source, slots);
        let rows = displacements_m
            .chunks_exact_mut(k * 3)
            .zip(features.chunks_exact_mut(k * f));
        for (&s0, (d_rows, f_rows)) in slots.iter().zip(rows) {
            let c0 = arena.centroid_m(s0);
            // Entry 0 is the supervoxel itself, then K − 1 neighbours.
            let mut nearest = [s0; MAX_K];
            let others = match self.spec.neighbourhood {
                Neighbourhood::Adjacent => arena.neighbours(s0),
                Neighbourhood::Nearest => nearest_slots(arena, s0, &mut nearest[..k - 1]),
            };
            let entries = core::iter::once(&s0).chain(others.iter().take(k - 1));
            for ((&sk, d), x) in entries
                .zip(d_rows.chunks_exact_mut(3))
                .zip(f_rows.chunks_exact_mut(f))
            {
                let ck = arena.centroid_m(sk);
                for a in 0..3 {
                    d[a] = c0[a] - ck[a];
                }
                self.write_features(supervoxels, source, sk, x);
            }
        }
        Ok(())
    }

    /// Recomputes the stale kept distributions of `slots` and their adjacent neighbours, in
    /// parallel rounds (each slot's row is independent of the others, so the result does not
    /// depend on the thread count). Entries it does not reach (nearest neighbourhoods) are
    /// computed when read.
    fn refresh(&mut self, supervoxels: &Supervoxels, source: LabelSource<'_>, slots: &[u32]) {
        let weighting = self.spec.weighting;
        if weighting == LabelWeighting::VoxelCount
            || !self.spec.mask.labels
            || self.spec.neighbourhood != Neighbourhood::Adjacent
        {
            return;
        }
        let (arena, m) = (supervoxels.arena(), self.classes);
        let mut n = 0;
        for &s0 in slots {
            let entries = core::iter::once(&s0).chain(arena.neighbours(s0).iter());
            for &s in entries.take(arena.k()) {
                match (self.current.get_mut(s as usize), self.stale.get_mut(n)) {
                    (Some(current), Some(stale)) if !*current => {
                        *current = true;
                        *stale = s;
                        n += 1;
                    }
                    _ => {}
                }
            }
        }
        for round in self.stale[..n].chunks(REFRESH_ROUND) {
            let signatures = &mut self.scratch_signature[..round.len()];
            crate::par::fill(signatures, 16, &|i| {
                membership_signature(supervoxels, round[i])
            });
            let (kept, signatures) = (&self.signature, &*signatures);
            let changed = |i: usize| kept[round[i] as usize] != signatures[i];
            let rows = &mut self.scratch[..round.len() * m];
            crate::par::for_each_chunk(rows, m, 16, &|i, row: &mut [f32]| {
                if changed(i) {
                    source.distribution(supervoxels, weighting, round[i], row)
                }
            });
            let rows = round
                .iter()
                .zip(rows.chunks_exact(m))
                .zip(signatures.iter());
            for ((&s, row), &signature) in rows {
                let s = s as usize;
                if self.signature[s] != signature {
                    self.distribution[s * m..(s + 1) * m].copy_from_slice(row);
                    self.signature[s] = signature;
                }
            }
        }
    }

    /// The `9 + M` raw features of one supervoxel.
    fn write_features(
        &mut self,
        supervoxels: &Supervoxels,
        source: LabelSource<'_>,
        slot: u32,
        out: &mut [f32],
    ) {
        let arena = supervoxels.arena();
        let mask = self.spec.mask;
        let (geometry, labels) = out.split_at_mut(crate::model::architecture::GEOMETRY_CHANNELS);
        if mask.geometry {
            let rgb = arena.rgb(slot);
            geometry[0..3].copy_from_slice(&arena.centroid_m(slot));
            geometry[3..6].copy_from_slice(&rgb.map(|c| c / 255.0));
            geometry[6..9].copy_from_slice(&arena.normal(slot));
        } else {
            geometry.fill(0.0);
        }
        labels.fill(0.0);
        if !mask.labels {
            return;
        }
        match self.spec.weighting {
            LabelWeighting::VoxelCount => {
                let histogram = arena.histogram(slot);
                let total: u64 = histogram.iter().map(|&h| u64::from(h)).sum();
                if total > 0 {
                    let scale = 1.0 / total as f32;
                    for (o, &h) in labels.iter_mut().zip(histogram) {
                        *o = h as f32 * scale;
                    }
                }
            }
            LabelWeighting::FusionWeight | LabelWeighting::Posterior => {
                let (s, m) = (slot as usize, self.classes);
                let weighting = self.spec.weighting;
                match (
                    self.current.get_mut(s),
                    self.distribution.get_mut(s * m..(s + 1) * m),
                ) {
                    (Some(current), Some(cached)) => {
                        if !*current {
                            source.distribution(supervoxels, weighting, slot, cached);
                            *current = true;
                            if let Some(signature) = self.signature.get_mut(s) {
                                *signature = 0;
                            }
                        }
                        labels.copy_from_slice(cached);
                    }
                    // A slot beyond the builder's size (a larger arena): computed, not kept.
                    _ => source.distribution(supervoxels, weighting, slot, labels),
                }
            }
        }
    }
}

/// Where the label distributions are read from: the map the supervoxels were clustered on
/// (its labels and confidences) and its Bayes side arena, present when the engine fuses labels
/// by Bayes ([`LabelWeighting::Posterior`] needs it).
#[derive(Clone, Copy)]
pub struct LabelSource<'a> {
    /// The voxel map.
    pub map: &'a VoxelMap,
    /// The per-voxel Bayes distributions (`Engine::semantic`).
    pub semantic: Option<&'a SemanticArena>,
}

impl LabelSource<'_> {
    /// P(s) of `slot` by `weighting` (not [`LabelWeighting::VoxelCount`]) into `out`.
    fn distribution(
        self,
        supervoxels: &Supervoxels,
        weighting: LabelWeighting,
        slot: u32,
        out: &mut [f32],
    ) {
        match (weighting, self.semantic) {
            (LabelWeighting::Posterior, Some(semantic)) => {
                if !psf::fuse_supervoxel(supervoxels, semantic, slot, out) {
                    out.fill(0.0);
                }
            }
            _ => fusion_distribution(supervoxels, self.map, slot, out),
        }
    }
}

/// An order-free 64-bit hash of the map positions of `slot`'s members, never 0: equal
/// signatures mean the same members (up to a 2⁻⁶⁴ collision). O(members), no map reads.
fn membership_signature(supervoxels: &Supervoxels, slot: u32) -> u64 {
    let surface = supervoxels.surface();
    let mut sum = 0u64;
    for member in supervoxels.arena().members(slot) {
        let (block, local) = surface.map_position(member);
        sum = sum.wrapping_add(splitmix64((u64::from(block) << 9) | local as u64));
    }
    sum.max(1)
}

/// SplitMix64's finaliser: a bijective mix, so summed keys do not cancel by structure.
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// K is at most this (`SupervoxelConfig::validate`).
const MAX_K: usize = 64;

/// Fills `out` with the live slots nearest to `s0`'s centroid (excluding `s0`), nearest first;
/// unfilled entries keep `s0`. O(live slots · K), no allocation.
fn nearest_slots<'a>(arena: &SupervoxelArena, s0: u32, out: &'a mut [u32]) -> &'a [u32] {
    let c0 = arena.centroid_m(s0);
    let mut d2 = [f32::INFINITY; MAX_K];
    let n = out.len();
    for s in arena.live_slots().filter(|&s| s != s0) {
        let c = arena.centroid_m(s);
        let d: f32 = (0..3).map(|a| (c[a] - c0[a]) * (c[a] - c0[a])).sum();
        if n == 0 || d >= d2[n - 1] {
            continue;
        }
        let mut i = n - 1;
        while i > 0 && d < d2[i - 1] {
            d2[i] = d2[i - 1];
            out[i] = out[i - 1];
            i -= 1;
        }
        d2[i] = d;
        out[i] = s;
    }
    out
}

/// Writes P(s) with each labelled member voxel weighted by `1 + max(W, 0)` into `out` (all
/// zeros without labelled members). Summed as integers, so exact and independent of the
/// members' order.
fn fusion_distribution(supervoxels: &Supervoxels, map: &VoxelMap, slot: u32, out: &mut [f32]) {
    let (arena, surface) = (supervoxels.arena(), supervoxels.surface());
    let classes = supervoxels.classes();
    let mut sums = [0u64; 256];
    for member in arena.members(slot) {
        let (block, local) = surface.map_position(member);
        let voxel = &map.block(block).voxels[local];
        if let Some(c) = classes.index(voxel.label) {
            sums[c] += 1 + i64::from(voxel.label_confidence).max(0) as u64;
        }
    }
    let total: u64 = sums.iter().sum();
    let scale = if total > 0 { 1.0 / total as f32 } else { 0.0 };
    for (o, &s) in out.iter_mut().zip(&sums) {
        *o = s as f32 * scale;
    }
}
