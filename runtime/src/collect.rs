//! Training samples the way the paper builds them (§4.3, "SV-SemanticFusion"): run the engine
//! without its network on a labelled stream and, every N frames and at the end, write one
//! sample per changed supervoxel: its K×3 displacements and K×(9+M) features from
//! `svseg_core::segment::features::build_inputs` (the inference code path itself), and the GT
//! label of its voxels. Streamed to disk, deterministic.
//!
//! GT label [DESIGN; the paper only says it is sought from the annotated mesh]: the majority
//! over the supervoxel's voxels of the GT label at each voxel, where the GT label of a voxel is
//! the majority label of the GT points in its cell of a grid of 2 voxels. The sample weight is
//! that majority's share, so supervoxels straddling objects count less.

use crate::online::{self, RunError, RunSpec};
use crate::points::LabelledPoints;
use std::collections::HashMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use svseg_core::engine::{Engine, FrameReport, StdClock};
use svseg_core::labels::ClassMap;
use svseg_core::model::samples::{SampleHeader, SampleWriter};
use svseg_core::model::LabelWeighting;
use svseg_core::segment::features::{InputBuilder, InputSpec, LabelSource};
use svseg_core::Config;

/// What `collect_samples` wrote.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CollectReport {
    /// Samples written.
    pub samples: u64,
    /// Supervoxels skipped because none of their voxels had a GT label.
    pub without_gt: u64,
    /// Samples per class index.
    pub per_class: Vec<u64>,
    /// Frames processed.
    pub frames: usize,
}

/// Runs `spec` (an SVConv mode; its network is not run) and writes samples with label
/// distributions weighted by `weighting` to `out`, via a temporary file renamed at the end, so
/// a failed run never leaves a partial file at `out`. `on_frame` is called after every frame
/// (the CLI's progress bar).
pub fn collect_samples(
    spec: &RunSpec,
    every_n_frames: usize,
    weighting: LabelWeighting,
    out: &Path,
    on_frame: &mut dyn FnMut(),
) -> Result<CollectReport, RunError> {
    if !spec.mode.needs_model() {
        return Err(format!("collect needs an SVConv mode, not {}", spec.mode.name()).into());
    }
    let mut spec = spec.clone();
    let gt_path = spec
        .gt
        .clone()
        .unwrap_or_else(|| spec.dataset.join("gt_points.ply"));
    let gt = crate::points::read_points(&gt_path)?;
    spec.gt = Some(gt_path);
    spec.weights = None;
    spec.run_network = false;
    let tmp = PathBuf::from(format!("{}.partial", out.display()));
    let file = std::fs::File::create(&tmp).map_err(|e| format!("{}: {e}", tmp.display()))?;
    let input_spec = InputSpec {
        neighbourhood: spec.mode.neighbourhood(),
        mask: spec.mode.features(),
        weighting,
    };
    spec.label_weighting = Some(weighting);
    let mut collector = Collector::new(&spec.config(), &gt, input_spec, BufWriter::new(file))?;
    let mut hook = |engine: &Engine<StdClock>,
                    index: usize,
                    report: &FrameReport,
                    _: &online::FrameInput<'_>|
     -> Result<(), RunError> {
        on_frame();
        let Some(sv) = engine.supervoxels() else {
            return Ok(());
        };
        collector
            .inputs
            .invalidate(sv.dirty(), report.labels.keyframe);
        match (index + 1).is_multiple_of(every_n_frames.max(1)) {
            true => collector.write_samples(engine, sv.dirty()),
            false => Ok(()),
        }
    };
    let run = online::run_stream(&spec, &mut hook)?;
    if let Some(sv) = run.engine.supervoxels() {
        let live: Vec<u32> = sv.arena().live_slots().collect();
        collector.write_samples(&run.engine, &live)?;
    }
    let mut report = collector.report;
    report.frames = run.reports.len();
    collector.writer.finish()?;
    std::fs::rename(&tmp, out).map_err(|e| format!("{}: {e}", out.display()))?;
    Ok(report)
}

/// The sample writer with its GT grid and per-sample buffers.
struct Collector {
    writer: SampleWriter<BufWriter<std::fs::File>>,
    gt: GtGrid,
    inputs: InputBuilder,
    displacements: Vec<f32>,
    features: Vec<f32>,
    votes: Vec<u32>,
    report: CollectReport,
}

impl Collector {
    fn new(
        config: &Config,
        gt: &LabelledPoints,
        input_spec: InputSpec,
        w: BufWriter<std::fs::File>,
    ) -> Result<Self, RunError> {
        let classes = ClassMap::new(&config.labels.class_ids)?;
        let k = config.supervoxel.k_neighbours;
        let m = classes.len();
        let header = SampleHeader {
            k: k as u32,
            classes: m as u32,
            class_map_nyu40: classes.ids().to_vec(),
            label_weighting: input_spec.weighting,
        };
        let slots = config.supervoxel.max_supervoxels as usize;
        Ok(Collector {
            inputs: InputBuilder::new(input_spec, slots, m)?,
            writer: SampleWriter::new(w, header)?,
            gt: GtGrid::new(gt, 2.0 * config.map.voxel_size_m, |id| {
                u8::try_from(id).ok().and_then(|id| classes.index(id))
            }),
            displacements: vec![0.0; k * 3],
            features: vec![0.0; k * (9 + m)],
            votes: vec![0; m],
            report: CollectReport {
                per_class: vec![0; m],
                ..CollectReport::default()
            },
        })
    }

    /// One sample per live supervoxel of `slots` that has GT.
    fn write_samples(&mut self, engine: &Engine<StdClock>, slots: &[u32]) -> Result<(), RunError> {
        let Some(sv) = engine.supervoxels() else {
            return Ok(());
        };
        let s = engine.map().voxel_size_m();
        for &slot in slots.iter().filter(|&&slot| sv.arena().is_live(slot)) {
            self.votes.fill(0);
            for v in sv.members(slot) {
                if let Some(class) = self.gt.class_at(v.map(|c| c as f32 * s)) {
                    self.votes[class] += 1;
                }
            }
            let total: u32 = self.votes.iter().sum();
            let Some((label, &count)) = self
                .votes
                .iter()
                .enumerate()
                .max_by_key(|&(i, c)| (*c, usize::MAX - i))
            else {
                continue;
            };
            if total == 0 {
                self.report.without_gt += 1;
                continue;
            }
            let source = LabelSource {
                map: engine.map(),
                semantic: engine.semantic(),
            };
            self.inputs.build_inputs(
                sv,
                source,
                &[slot],
                &mut self.displacements,
                &mut self.features,
            )?;
            let weight = count as f32 / total as f32;
            self.writer
                .write(&self.displacements, &self.features, label as u16, weight)?;
            self.report.samples += 1;
            self.report.per_class[label] += 1;
        }
        Ok(())
    }
}

/// Majority GT class index per cell of a uniform grid.
struct GtGrid {
    cell_m: f32,
    cells: HashMap<[i32; 3], usize>,
}

impl GtGrid {
    fn new(gt: &LabelledPoints, cell_m: f32, class_of: impl Fn(u32) -> Option<usize>) -> Self {
        let mut votes: HashMap<[i32; 3], HashMap<usize, u32>> = HashMap::new();
        for (p, &id) in gt.positions_m.iter().zip(&gt.labels) {
            if let Some(class) = class_of(id) {
                let key = p.map(|c| (c / cell_m).floor() as i32);
                *votes.entry(key).or_default().entry(class).or_default() += 1;
            }
        }
        let cells = votes
            .into_iter()
            .filter_map(|(key, v)| {
                let best = v
                    .into_iter()
                    .max_by_key(|&(class, n)| (n, usize::MAX - class))?;
                Some((key, best.0))
            })
            .collect();
        GtGrid { cell_m, cells }
    }

    /// The class of `p_m`'s cell, else of the first of its 26 neighbours (z, y, x order) that
    /// has one: surface voxels sit up to a voxel off the GT surface.
    fn class_at(&self, p_m: [f32; 3]) -> Option<usize> {
        let key = p_m.map(|c| (c / self.cell_m).floor() as i32);
        if let Some(&class) = self.cells.get(&key) {
            return Some(class);
        }
        let offsets =
            (-1..=1).flat_map(|z| (-1..=1).flat_map(move |y| (-1..=1).map(move |x| [x, y, z])));
        offsets
            .filter_map(|o: [i32; 3]| {
                let cell = [key[0] + o[0], key[1] + o[1], key[2] + o[2]];
                self.cells.get(&cell)
            })
            .copied()
            .next()
    }
}
