//! The online engine: one call per frame runs the stages in order and reports what each cost.
//!
//! `Engine::process` reads as the pipeline of `architecture.md`; stages not yet built into this
//! version (surface tracking, supervoxel clustering, SVConv, CRF) are not part of the loop, so
//! today the engine is TSDF fusion plus per-voxel label fusion (modes `maxpool` and `sf`).

use crate::camera::Frame;
use crate::config::Config;
use crate::error::Result;
use crate::integrate::{IntegrationReport, Integrator};
use crate::labels::{LabelFuser, LabelFusionReport, LabelImage};
use crate::map::VoxelMap;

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

/// What one frame cost and did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameReport {
    /// Index of the frame in the stream (0-based count of `process` calls).
    pub frame: u64,
    /// Microseconds in depth integration.
    pub integrate_us: u64,
    /// Microseconds in label fusion.
    pub labels_us: u64,
    /// Microseconds for the whole call.
    pub total_us: u64,
    /// Blocks in the map after the frame.
    pub map_blocks: u32,
    /// Depth integration counts (its `refused_blocks` is the block-capacity event count).
    pub integration: IntegrationReport,
    /// Label fusion counts (its `refused` is the semantic-arena capacity event count).
    pub labels: LabelFusionReport,
}

/// The engine: the map and every stage's reusable state, sized at construction.
pub struct Engine<C: Clock> {
    config: Config,
    map: VoxelMap,
    integrator: Integrator,
    labels: LabelFuser,
    clock: C,
    frames: u64,
}

impl<C: Clock> Engine<C> {
    /// Allocates everything the loop needs; `process` allocates nothing after its first frame.
    pub fn new(config: Config, clock: C) -> Result<Self> {
        config.validate()?;
        let map = VoxelMap::new(&config.map)?;
        let integrator = Integrator::new(map.capacity());
        let labels = LabelFuser::new(&config.labels)?;
        Ok(Engine {
            config,
            map,
            integrator,
            labels,
            clock,
            frames: 0,
        })
    }

    /// Fuses one frame and, on keyframes, its 2D labels. A bad frame returns an error and
    /// changes nothing.
    pub fn process(
        &mut self,
        frame: &Frame<'_>,
        labels: Option<&LabelImage<'_>>,
    ) -> Result<FrameReport> {
        frame.validate()?;
        if let Some(l) = labels {
            l.validate(frame.intrinsics.pixel_count())?;
        }
        let t0 = self.clock.now_us();
        let integration =
            self.integrator
                .integrate_depth(&mut self.map, frame, &self.config.integration)?;
        let t1 = self.clock.now_us();
        let label_report = self.labels.fuse_labels(
            &mut self.map,
            frame,
            labels,
            &self.config.labels,
            &self.config.integration,
        )?;
        let t2 = self.clock.now_us();
        let report = FrameReport {
            frame: self.frames,
            integrate_us: t1.saturating_sub(t0),
            labels_us: t2.saturating_sub(t1),
            total_us: t2.saturating_sub(t0),
            map_blocks: self.map.block_count() as u32,
            integration,
            labels: label_report,
        };
        self.frames += 1;
        Ok(report)
    }

    /// The voxel map (labels per voxel: `Voxel::label`).
    pub fn map(&self) -> &VoxelMap {
        &self.map
    }

    /// The configuration the engine was built with.
    pub fn config(&self) -> &Config {
        &self.config
    }
}
