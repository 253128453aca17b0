//! The online engine: one call per frame runs the stages of `architecture.md` in order and
//! reports what each cost.
//!
//! `process`: track the camera (with `Config::tracking`) → integrate (reading evicted blocks
//! back) → fuse labels → write far blocks out (with `Config::eviction`) → track surface +
//! cluster supervoxels → select → predict (SVConv, or supervoxel Bayes for `psf`) → CRF →
//! commit → free the written blocks. The per-voxel modes (`maxpool`, `sf`) skip the
//! supervoxel stages. Every buffer is sized in [`Engine::new`]; after
//! the first frames `process` allocates nothing and its result does not depend on the rayon
//! thread count. With the `rayon` feature, run the loop inside the pool (`pool.install` around
//! it): a call from outside a pool hands its jobs to rayon's global injector queue, which
//! allocates a small block every 63 jobs.

use crate::budget::MemoryBudget;
use crate::camera::Frame;
use crate::config::{Compute, Config};
use crate::error::{Error, Result};
use crate::evict::{BlockStore, EvictionReport, Evictor};
use crate::extract::{marching_cubes, Mesh};
use crate::integrate::{IntegrationReport, Integrator, OnAllocate};
use crate::labels::{ClassMap, LabelFuser, LabelFusionReport, LabelImage};
use crate::map::{Voxel, VoxelIndex, VoxelMap};
use crate::mem::filled;
use crate::model::Model;
use crate::segment::commit::Committed;
use crate::segment::crf::{Crf, CrfParams};
use crate::segment::features::LabelSource;
use crate::segment::predict::Predictor;
use crate::segment::psf::{self, fuse_supervoxel_probabilities};
use crate::segment::select::{SelectReport, Selection};
use crate::segment::Mode;
use crate::supervoxel::{ClusterMethod, SupervoxelReport, Supervoxels};
use alloc::string::String;
use alloc::vec::Vec;

/// A monotonic clock in microseconds. The core has no clock of its own (no_std); the runtime
/// passes [`StdClock`], firmware its own timer.
pub trait Clock {
    /// Microseconds since an arbitrary fixed origin.
    fn now_us(&self) -> u64;
}

/// `std::time::Instant`-based clock.
#[cfg(feature = "std")]
#[derive(Debug, Clone, Copy)]
pub struct StdClock(std::time::Instant);

#[cfg(feature = "std")]
impl Default for StdClock {
    fn default() -> Self {
        StdClock(std::time::Instant::now())
    }
}

#[cfg(feature = "std")]
impl Clock for StdClock {
    fn now_us(&self) -> u64 {
        self.0.elapsed().as_micros() as u64
    }
}

/// What one frame cost and did. Stage times are 0 for stages the mode does not run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameReport {
    /// Index of the frame in the stream (0-based count of `process` calls).
    pub frame: u64,
    /// Microseconds tracking the camera (0 without `Config::tracking`).
    pub track_us: u64,
    /// ICP iterations over all pyramid levels.
    pub track_iterations: u32,
    /// RMS point-to-plane residual of the last iteration, micrometres.
    pub track_residual_um: u32,
    /// Why tracking lost this frame: then nothing was integrated and the pose stayed.
    pub track_lost: Option<crate::track::Lost>,
    /// Microseconds in depth integration.
    pub integrate_us: u64,
    /// Microseconds in label fusion.
    pub labels_us: u64,
    /// Microseconds in surface tracking and supervoxel clustering.
    pub supervoxels_us: u64,
    /// Microseconds selecting the supervoxels to predict.
    pub select_us: u64,
    /// Microseconds in features + SVConv (or the `psf` supervoxel fusion).
    pub predict_us: u64,
    /// Microseconds in the CRF.
    pub crf_us: u64,
    /// Microseconds committing labels.
    pub commit_us: u64,
    /// Microseconds for the whole call.
    pub total_us: u64,
    /// Blocks in the map after the frame.
    pub map_blocks: u32,
    /// Tracked surface voxels after the frame.
    pub surface_voxels: u32,
    /// Live supervoxels after the frame.
    pub supervoxels: u32,
    /// Supervoxel labels that changed at commit.
    pub relabelled_supervoxels: u32,
    /// Depth integration counts (its `refused_blocks` is the block-capacity event count).
    pub integration: IntegrationReport,
    /// Label fusion counts (its `refused` is the semantic-arena capacity event count).
    pub labels: LabelFusionReport,
    /// Tracking and clustering counts (capacity events: `track.refused`,
    /// `cluster.refused_clusters`, `cluster.skipped_voxels`, `cluster.uncounted_voxels`).
    pub supervoxel: SupervoxelReport,
    /// Supervoxels predicted (`selected`) and dirty ones deferred to the next frame.
    pub selection: SelectReport,
    /// Blocks evicted and reloaded (zero without `Config::eviction`).
    pub eviction: EvictionReport,
}

/// Stage timer: microseconds since the previous lap and since the start.
struct Laps {
    start_us: u64,
    last_us: u64,
}

impl Laps {
    fn start(clock: &impl Clock) -> Self {
        let now = clock.now_us();
        Laps {
            start_us: now,
            last_us: now,
        }
    }

    fn next(&mut self, clock: &impl Clock) -> u64 {
        let now = clock.now_us();
        let lap = now.saturating_sub(self.last_us);
        self.last_us = now;
        lap
    }

    fn total(&self, clock: &impl Clock) -> u64 {
        clock.now_us().saturating_sub(self.start_us)
    }
}

/// Where the engine runs TSDF integration and the Supervoxel-CNN forward, settled at
/// construction from [`Config::compute`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ComputeStatus {
    /// The CPU kernels, as configured.
    Cpu,
    /// The GPU adapter named (its name, backend and driver).
    Gpu {
        /// The adapter.
        adapter: String,
    },
    /// The CPU kernels, although [`Compute::Gpu`] was asked for: no adapter was found, it could
    /// not hold the map, or the core was built without the `gpu` feature.
    CpuFallback {
        /// Why, for the user.
        reason: String,
    },
}

/// State of the supervoxel stages (absent in the per-voxel modes).
struct SupervoxelStages {
    supervoxels: Supervoxels,
    selection: Selection,
    predictor: Option<Predictor>,
    crf: Option<Crf>,
    probabilities: Vec<f32>,
    refined: Vec<f32>,
    evidence: Vec<bool>,
    /// Classes M (the width of a probability row).
    classes: usize,
    committed: Committed,
}

/// The engine: the map and every stage's reusable state, sized at construction.
pub struct Engine<C: Clock> {
    config: Config,
    map: VoxelMap,
    integrator: Integrator,
    labels: LabelFuser,
    stages: Option<SupervoxelStages>,
    clock: C,
    frames: u64,
    compute: ComputeStatus,
    tracker: Option<crate::track::Tracker>,
    /// The pose of the last integrated frame.
    pose: Option<crate::camera::Pose>,
    /// Eviction of far blocks, with `Config::eviction`.
    evictor: Option<Evictor>,
    /// The blocks surface tracking scans: this frame's victims of eviction, then the touched.
    scan: Vec<u32>,
}

impl<C: Clock> Engine<C> {
    /// Allocates everything the loop needs for `config.segment.mode`, which picks the
    /// label-fusion rule ([`Config::label_fusion`]) and the clusterer; the SVConv modes need
    /// `model`. Refuses a configuration whose [`MemoryBudget`] exceeds
    /// `config.memory_limit_bytes` before allocating anything.
    pub fn new(config: Config, model: Option<Model>, clock: C) -> Result<Self> {
        let budget = MemoryBudget::of(&config, model.as_ref())?;
        budget.check(config.memory_limit_bytes)?;
        let map = VoxelMap::new(&config.map)?;
        let integrator = Integrator::new(map.capacity())?;
        let labels = LabelFuser::new(&config.labels, config.label_fusion(model.as_ref())?)?;
        let stages = match config.segment.mode.cluster_method() {
            Some(method) => Some(SupervoxelStages::new(
                &config,
                method,
                map.capacity(),
                labels.classes(),
                model,
            )?),
            None => None,
        };
        let evictor = match &config.eviction {
            Some(e) => {
                let classes = labels.arena().map_or(0, |a| a.classes());
                Some(Evictor::new(e, map.capacity(), classes)?)
            }
            None => None,
        };
        let scan = match (&evictor, &stages) {
            (Some(_), Some(_)) => crate::mem::reserved(map.capacity())?,
            _ => Vec::new(),
        };
        let mut engine = Engine {
            compute: ComputeStatus::Cpu,
            evictor,
            scan,
            tracker: config.tracking.is_some().then(crate::track::Tracker::new),
            pose: None,
            config,
            map,
            integrator,
            labels,
            stages,
            clock,
            frames: 0,
        };
        if engine.config.compute == Compute::Gpu {
            engine.compute = engine.open_gpu();
        }
        Ok(engine)
    }

    /// Moves integration and the network (if the mode runs one) to the first GPU adapter, or
    /// says why they stay on the CPU.
    #[cfg(feature = "gpu")]
    fn open_gpu(&mut self) -> ComputeStatus {
        use crate::gpu::{integrate::GpuIntegration, GpuDevice};
        let fallback = |reason: String| ComputeStatus::CpuFallback { reason };
        let failed = |device: &GpuDevice, e: Error| {
            let detail = device.last_error().unwrap_or_default();
            fallback(
                alloc::format!("{}: {e} {detail}", device.adapter())
                    .trim_end()
                    .into(),
            )
        };
        if self.evictor.is_some() {
            return fallback("eviction (Config::eviction) runs on the CPU path only".into());
        }
        let device = match GpuDevice::open() {
            Ok(device) => device,
            Err(reason) => return fallback(reason),
        };
        let integration = match GpuIntegration::new(&device, self.map.capacity()) {
            Ok(integration) => integration,
            Err(e) => return failed(&device, e),
        };
        let predictor = self.stages.as_mut().and_then(|s| s.predictor.as_mut());
        if let Some(Err(e)) = predictor.map(|p| p.use_gpu(&device)) {
            return failed(&device, e);
        }
        self.integrator.use_gpu(integration);
        ComputeStatus::Gpu {
            adapter: device.adapter().into(),
        }
    }

    /// Without the `gpu` feature the CPU path runs.
    #[cfg(not(feature = "gpu"))]
    fn open_gpu(&mut self) -> ComputeStatus {
        ComputeStatus::CpuFallback {
            reason: "svseg-core was built without the `gpu` feature".into(),
        }
    }

    /// Where integration and the network run.
    pub fn compute(&self) -> &ComputeStatus {
        &self.compute
    }

    /// Runs every stage of the mode on one frame and, on keyframes, its 2D labels. A frame that
    /// fails validation returns an error and changes nothing. The parallel stages run on a
    /// worker of the caller's rayon pool, or of the global one (`par::on_worker`).
    pub fn process(
        &mut self,
        frame: &Frame<'_>,
        labels: Option<&LabelImage<'_>>,
    ) -> Result<FrameReport> {
        frame.validate()?;
        if let Some(l) = labels {
            l.validate(frame.intrinsics.pixel_count())?;
        }
        let mut lap = Laps::start(&self.clock);
        let mut report = FrameReport {
            frame: self.frames,
            ..FrameReport::default()
        };
        if let Some(evictor) = &mut self.evictor {
            evictor.start_frame();
        }
        let tracked;
        let (tracker, pose) = (&mut self.tracker, self.pose);
        let frame = match track_frame(tracker, pose, &self.config, &self.map, frame, &mut report)? {
            Some(T_W_C) => {
                tracked = Frame { T_W_C, ..*frame };
                report.track_us = lap.next(&self.clock);
                &tracked
            }
            None if report.track_lost.is_some() => {
                report.track_us = lap.next(&self.clock);
                report.total_us = lap.total(&self.clock);
                self.finish_report(&mut report);
                return Ok(report);
            }
            None => frame,
        };
        // Each stage starts on a pool worker, so its parallel loops do not each hand
        // themselves to the pool from outside (`par::on_worker`).
        let (map, integration) = (&mut self.map, &self.config.integration);
        let mut reload = self.evictor.as_mut().map(|evictor| Reload {
            evictor,
            semantic: self.labels.arena_mut(),
        });
        let on_allocate = reload.as_mut().map(|r| r as &mut (dyn OnAllocate + Send));
        let integrator = &mut self.integrator;
        report.integration = crate::par::on_worker(|| {
            integrator.integrate_depth_with(map, frame, integration, on_allocate)
        })?;
        if let Some(evictor) = &mut self.evictor {
            let touched = self.integrator.touched_blocks();
            evictor.note_touched(touched);
            evictor.reload_around(&mut self.map, touched, self.labels.arena_mut());
        }
        report.integrate_us = lap.next(&self.clock);
        self.pose = Some(frame.T_W_C);
        report.labels = crate::par::on_worker(|| {
            let config = &self.config;
            self.labels.fuse_labels(
                &mut self.map,
                frame,
                labels,
                &config.labels,
                &config.integration,
            )
        })?;
        report.labels_us = lap.next(&self.clock);
        let camera_W = crate::evict::camera_centre_W(&frame.T_W_C);
        let victims = self.write_out_far_blocks(camera_W);
        if let Some(stages) = &mut self.stages {
            let touched = self.integrator.touched_blocks();
            let scan = match victims {
                0 => touched,
                _ => {
                    self.scan.clear();
                    let victims = self.evictor.as_ref().map_or(&[][..], |e| e.victims());
                    self.scan.extend_from_slice(victims);
                    self.scan.extend_from_slice(touched);
                    &self.scan[..]
                }
            };
            report.supervoxel = stages.supervoxels.update(&mut self.map, scan);
            report.supervoxels_us = lap.next(&self.clock);
            if stages.predicts() {
                report.selection = stages.select();
                report.select_us = lap.next(&self.clock);
                let fused = report.labels.keyframe;
                crate::par::on_worker(|| stages.predict(&self.labels, &self.map, fused))?;
                report.predict_us = lap.next(&self.clock);
                crate::par::on_worker(|| stages.smooth())?;
                report.crf_us = lap.next(&self.clock);
                let classes = self.labels.classes();
                report.relabelled_supervoxels = stages.commit(&mut self.map, classes);
                report.commit_us = lap.next(&self.clock);
            }
        }
        if let Some(evictor) = &mut self.evictor {
            let surface = self.stages.as_ref().map(|s| s.supervoxels.surface());
            let still_tracked = |b| surface.is_some_and(|s| s.tracked_rows(b) != [0; 64]);
            evictor.free_victims(&mut self.map, self.labels.arena_mut(), still_tracked);
        }
        report.total_us = lap.total(&self.clock);
        self.finish_report(&mut report);
        Ok(report)
    }

    /// Eviction's first half for this frame (see [`Evictor::write_out_far_blocks`]): in the
    /// supervoxel modes the victims' tracked voxels must all fit in one frame's changes, so
    /// they can leave their supervoxels before the blocks go. Returns how many were chosen.
    fn write_out_far_blocks(&mut self, camera_W: [f32; 3]) -> usize {
        let Some(evictor) = &mut self.evictor else {
            return 0;
        };
        let surface = self.stages.as_ref().map(|s| s.supervoxels.surface());
        let cost = |b: u32| {
            surface.map_or(0, |s| {
                s.tracked_rows(b)
                    .iter()
                    .map(|r| r.count_ones())
                    .sum::<u32>()
            })
        };
        let budget = match surface {
            Some(_) => self.config.supervoxel.max_changed_voxels / 2,
            None => u32::MAX,
        };
        let semantic = self.labels.arena_mut();
        evictor
            .write_out_far_blocks(&mut self.map, camera_W, semantic, cost, budget)
            .len()
    }

    /// Fills the map counts of `report` and counts the frame.
    fn finish_report(&mut self, report: &mut FrameReport) {
        report.map_blocks = self.map.live_block_count() as u32;
        if let Some(stages) = &self.stages {
            report.surface_voxels = stages.supervoxels.surface().len() as u32;
            report.supervoxels = stages.supervoxels.arena().live_count() as u32;
        }
        if let Some(evictor) = &self.evictor {
            report.eviction = evictor.report();
        }
        self.frames += 1;
    }

    /// The pose of the last integrated frame: the tracked estimate with tracking, else the
    /// frame's own.
    pub fn pose(&self) -> Option<crate::camera::Pose> {
        self.pose
    }

    /// The output label of a voxel of this map (NYU40 id, 0 = none): the label last committed
    /// to it by the supervoxel modes (its supervoxel's, see `segment::commit`), else
    /// (per-voxel modes, voxels never in a predicted supervoxel) its fused 2D label.
    pub fn voxel_label(&self, voxel: &Voxel) -> u8 {
        voxel_label(voxel)
    }

    /// The output label of the voxel at `index` (NYU40 id, 0 = none or unobserved): its
    /// [`Engine::voxel_label`] when that is a label; in the supervoxel modes a voxel with
    /// neither a committed nor a fused label takes the committed label of the nearest voxel
    /// within `segment.fill_radius_vox` voxel sizes that carries one (ties to the first in
    /// x-fastest order), else none. A label the voxel has is never replaced, so filling only
    /// turns unlabelled voxels into labelled ones. O((2r + 1)³) map look-ups, no allocation.
    pub fn output_label(&self, index: VoxelIndex) -> u8 {
        self.labels_over(&self.map).output_label(index)
    }

    /// The committed label of supervoxel `slot`, if it has one.
    pub fn supervoxel_label(&self, slot: u32) -> Option<u8> {
        let stages = self.stages.as_ref()?;
        let arena = stages.supervoxels.arena();
        if !arena.is_live(slot) {
            return None;
        }
        stages.committed.label(slot, arena.generation(slot))
    }

    /// The [`Engine::output_label`] at world point `p_W` (the voxel nearest to it; 0 when
    /// unobserved).
    pub fn label_at(&self, p_W: [f32; 3]) -> u8 {
        self.labels_over(&self.map).label_at(p_W)
    }

    /// The map's labelled surface, as `svseg run` writes it to `mesh.ply` and the C ABI exports
    /// it: marching-cubes vertices (weight ≥ 1), each labelled with the [`Engine::label_at`] of
    /// its position where that is a label, else the fused label marching cubes gave it. An
    /// export path: it allocates the mesh. With eviction it covers the resident blocks only;
    /// [`Engine::whole_map`] and [`LabelledMap::labelled_mesh`] cover the whole walk.
    pub fn labelled_mesh(&self) -> Mesh {
        self.labels_over(&self.map).labelled_mesh()
    }

    /// This engine's output labels ([`Engine::output_label`]) over `map`: its own map, or the
    /// [`Engine::whole_map`] of an evicting engine.
    pub fn labels_over<'m>(&self, map: &'m VoxelMap) -> LabelledMap<'m> {
        LabelledMap {
            map,
            fill_radius_vox: self
                .stages
                .as_ref()
                .map(|_| i32::from(self.config.segment.fill_radius_vox)),
        }
    }

    /// Every block of the walk in one new map: the resident ones and, with eviction, those in
    /// the block store (read, not removed), without their Bayes distributions. An export path:
    /// it allocates a map of all of them. Without eviction it is a copy of [`Engine::map`].
    pub fn whole_map(&mut self) -> Result<VoxelMap> {
        let mut stored = Vec::new();
        if let Some(e) = &self.evictor {
            e.store().for_each_coord(&mut |c| stored.push(c));
        }
        let blocks = self.map.live_block_count() + stored.len();
        let mut whole = VoxelMap::new(&crate::config::MapConfig {
            voxel_size_m: self.map.voxel_size_m(),
            max_blocks: (blocks.max(1)).min(u32::MAX as usize) as u32,
        })?;
        for b in (0..self.map.block_count() as u32).filter(|&b| self.map.is_live(b)) {
            if let crate::map::BlockSlot::Allocated(i) =
                whole.find_or_allocate(self.map.block_coord(b))
            {
                whole.block_mut(i).voxels = self.map.block(b).voxels;
            }
        }
        if let Some(e) = &mut self.evictor {
            e.read_into(&stored, &mut whole)?;
        }
        Ok(whole)
    }

    /// Puts evicted blocks into `store` (a file, flash) instead of the default
    /// [`crate::evict::MemoryStore`]; refused without `Config::eviction` or once blocks were
    /// evicted.
    pub fn set_block_store(&mut self, store: alloc::boxed::Box<dyn BlockStore>) -> Result<()> {
        match &mut self.evictor {
            Some(e) => e.set_store(store),
            None => Err(Error::InvalidConfig("eviction (set_block_store needs it)")),
        }
    }

    /// The block store, with eviction.
    pub fn block_store(&self) -> Option<&dyn BlockStore> {
        self.evictor.as_ref().map(|e| e.store())
    }

    /// The voxel map (fused 2D labels per voxel: `Voxel::label`; output labels:
    /// [`Engine::voxel_label`]).
    pub fn map(&self) -> &VoxelMap {
        &self.map
    }

    /// The per-voxel Bayes distributions, when the mode fuses labels by Bayes.
    pub fn semantic(&self) -> Option<&crate::labels::bayes::SemanticArena> {
        self.labels.arena()
    }

    /// The supervoxel stage, in the supervoxel modes.
    pub fn supervoxels(&self) -> Option<&Supervoxels> {
        self.stages.as_ref().map(|s| &s.supervoxels)
    }

    /// The configuration the engine runs (with the mode's derived choices applied).
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The classes the engine predicts (class index → NYU40 id).
    pub fn classes(&self) -> &ClassMap {
        self.labels.classes()
    }

    /// The mode.
    pub fn mode(&self) -> Mode {
        self.config.segment.mode
    }
}

impl SupervoxelStages {
    fn new(
        config: &Config,
        method: ClusterMethod,
        map_blocks: usize,
        classes: &ClassMap,
        model: Option<Model>,
    ) -> Result<Self> {
        let mode = config.segment.mode;
        let (k, m) = (config.supervoxel.k_neighbours, classes.len());
        let max_selected = config.segment.max_predicted as usize;
        let slots = config.supervoxel.max_supervoxels as usize;
        let predictor = match (config.runs_network(), model) {
            (false, _) => None,
            (true, None) => return Err(Error::ModelRequired(mode.name())),
            (true, Some(model)) => {
                check_model(&model, k, classes)?;
                let (neighbourhood, mask) = (mode.neighbourhood(), mode.features());
                Some(Predictor::new(
                    model,
                    config.batch(),
                    slots,
                    neighbourhood,
                    mask,
                )?)
            }
        };
        if mode == Mode::Psf && m > psf::MAX_CLASSES {
            return Err(Error::InvalidConfig("labels: psf fuses at most 64 classes"));
        }
        let crf_params = predictor
            .as_ref()
            .map_or_else(CrfParams::default, |p| p.model().crf_params());
        let crf = match config.runs_crf() {
            true => Some(Crf::new(crf_params, k, m, max_selected)?),
            false => None,
        };
        Ok(SupervoxelStages {
            supervoxels: Supervoxels::new(&config.supervoxel, method, map_blocks, classes)?,
            selection: Selection::new(max_selected, k, m, slots, config.segment.refresh)?,
            predictor,
            crf,
            probabilities: filled(max_selected * m, 0.0)?,
            refined: filled(max_selected * m, 0.0)?,
            evidence: filled(max_selected, true)?,
            classes: m,
            committed: Committed::new(slots, config.segment.temporal_window as usize)?,
        })
    }

    /// Stage 5: the dirty supervoxels and their neighbours.
    fn select(&mut self) -> SelectReport {
        let sv = &self.supervoxels;
        self.selection.select_supervoxels(sv.dirty(), sv.arena())
    }

    /// False for an SVConv mode run without its network (`SegmentConfig::run_network`).
    fn predicts(&self) -> bool {
        self.predictor.is_some() || self.crf.is_some()
    }

    /// Class probabilities of the selection into `probabilities`.
    fn predict(&mut self, labels: &LabelFuser, map: &VoxelMap, labels_fused: bool) -> Result<()> {
        let n = self.selection.slots().len();
        let m = self.classes;
        let (slots, probabilities) = (self.selection.slots(), &mut self.probabilities[..n * m]);
        match (&mut self.predictor, labels.arena()) {
            (Some(p), semantic) => {
                let source = LabelSource { map, semantic };
                let (sv, evidence) = (&self.supervoxels, &mut self.evidence[..n]);
                p.predict_svconv(sv, source, labels_fused, slots, probabilities, evidence)
            }
            (None, Some(semantic)) => {
                fuse_supervoxel_probabilities(
                    &self.supervoxels,
                    semantic,
                    slots,
                    m,
                    probabilities,
                    &mut self.evidence[..n],
                );
                Ok(())
            }
            (None, None) => Err(Error::InvalidConfig(
                "segment.mode (psf needs Bayes labels)",
            )),
        }
    }

    /// CRF over the selection into `refined` (a copy without CRF).
    fn smooth(&mut self) -> Result<()> {
        let n = self.selection.slots().len() * self.classes;
        match &mut self.crf {
            Some(crf) => crf.refine(
                &self.selection.crf_graph(),
                &self.probabilities[..n],
                &mut self.refined[..n],
            ),
            None => {
                self.refined[..n].copy_from_slice(&self.probabilities[..n]);
                Ok(())
            }
        }
    }

    fn commit(&mut self, map: &mut VoxelMap, classes: &ClassMap) -> u32 {
        let n = self.selection.slots().len();
        let relabelled = self.committed.commit_labels(
            map,
            &self.supervoxels,
            self.selection.slots(),
            &self.refined[..n * classes.len()],
            &self.evidence[..n],
            classes.ids(),
        );
        self.committed.label_changed_voxels(map, &self.supervoxels);
        relabelled
    }
}

/// The output label of `voxel` (see [`Engine::voxel_label`]).
fn voxel_label(voxel: &Voxel) -> u8 {
    match voxel.output_label {
        0 => voxel.label,
        l => l,
    }
}

/// An engine's output labels over a map ([`Engine::labels_over`]).
#[derive(Clone, Copy)]
pub struct LabelledMap<'m> {
    map: &'m VoxelMap,
    /// The supervoxel modes' fill radius; `None` in the per-voxel modes (no filling).
    fill_radius_vox: Option<i32>,
}

impl LabelledMap<'_> {
    /// The map.
    pub fn map(&self) -> &VoxelMap {
        self.map
    }

    /// The output label of the voxel at `index`, as [`Engine::output_label`].
    pub fn output_label(&self, index: VoxelIndex) -> u8 {
        let Some(voxel) = self.map.voxel(index).filter(|v| v.is_observed()) else {
            return 0;
        };
        let own = voxel_label(voxel);
        let Some(r) = self.fill_radius_vox.filter(|_| own == 0) else {
            return own;
        };
        let mut best: Option<(i32, u8)> = None;
        for dz in -r..=r {
            for dy in -r..=r {
                for dx in -r..=r {
                    let d2 = dx * dx + dy * dy + dz * dz;
                    if d2 > r * r || best.is_some_and(|(b, _)| d2 >= b) {
                        continue;
                    }
                    let at = [
                        index[0].saturating_add(dx),
                        index[1].saturating_add(dy),
                        index[2].saturating_add(dz),
                    ];
                    if let Some(v) = self.map.voxel(at).filter(|v| v.output_label != 0) {
                        best = Some((d2, v.output_label));
                    }
                }
            }
        }
        best.map_or(0, |(_, label)| label)
    }

    /// The output label at world point `p_W`, as [`Engine::label_at`].
    pub fn label_at(&self, p_W: [f32; 3]) -> u8 {
        let s = self.map.voxel_size_m();
        self.output_label(p_W.map(|c| libm::roundf(c / s) as i32))
    }

    /// The labelled surface, as [`Engine::labelled_mesh`].
    pub fn labelled_mesh(&self) -> Mesh {
        let mut mesh = marching_cubes(self.map, 1);
        for (label, p_W) in mesh.labels.iter_mut().zip(&mesh.positions) {
            match self.label_at(*p_W) {
                0 => {}
                l => *label = l,
            }
        }
        mesh
    }
}

/// Integration's hook into eviction: a block allocated where one was evicted is read back.
struct Reload<'a> {
    evictor: &'a mut Evictor,
    semantic: Option<&'a mut crate::labels::bayes::SemanticArena>,
}

impl OnAllocate for Reload<'_> {
    fn allocated(&mut self, map: &mut VoxelMap, index: u32) -> Result<()> {
        let semantic = self.semantic.as_deref_mut();
        self.evictor.reload_block(map, index, semantic)
    }
}

/// With tracking, the pose of `frame` estimated against `map` from the last pose `last`
/// (`None` while the map is empty, so the frame's own pose anchors it, and for a lost frame,
/// with `report.track_lost` set); without, `None`.
fn track_frame(
    tracker: &mut Option<crate::track::Tracker>,
    last: Option<crate::camera::Pose>,
    config: &Config,
    map: &VoxelMap,
    frame: &Frame<'_>,
    report: &mut FrameReport,
) -> Result<Option<crate::camera::Pose>> {
    let (Some(tracker), Some(last), Some(tracking)) = (tracker, last, &config.tracking) else {
        return Ok(None);
    };
    if map.block_count() == 0 {
        return Ok(None);
    }
    let integration = &config.integration;
    let r = crate::par::on_worker(|| tracker.track(map, frame, &last, integration, tracking))?;
    report.track_iterations = r.iterations;
    report.track_residual_um = libm::roundf(r.residual_m * 1e6) as u32;
    report.track_lost = r.lost;
    Ok(r.lost.is_none().then_some(r.T_W_C))
}

/// The model must predict the configured classes over K neighbours.
fn check_model(model: &Model, k: usize, classes: &ClassMap) -> Result<()> {
    if model.architecture().k() != k {
        return Err(Error::ModelMismatch(
            "K differs from supervoxel.k_neighbours",
        ));
    }
    if model.class_map_nyu40() != classes.ids() {
        return Err(Error::ModelMismatch(
            "class map differs from labels.class_ids",
        ));
    }
    Ok(())
}
