//! Rerun logging of a run, for `svseg run --rerun FILE.rrd`: writes an `.rrd` recording to
//! open in the Rerun viewer (`rerun FILE.rrd`). Behind the cargo feature `rerun`, off by
//! default: the Rerun SDK takes the runtime from 160 to about 600 crates and needs rustc 1.95.
//!
//! Entities, on the `frame` timeline (the stream's frame index):
//! - `world`: z-up view coordinates (ScanNet's and `svseg synth`'s world frames) and the
//!   annotation context of ScanNet's 20 benchmark classes (names, benchmark colours);
//! - `world/camera`: the camera-to-world pose, every frame;
//! - `world/camera/image`: the pinhole intrinsics (camera x right, y down, z forward), so the
//!   images sit in the 3D view;
//! - `world/camera/image/colour`, `…/depth` (metres through its depth meter) and `…/labels`
//!   (the 2D labels the engine was given, a segmentation image in class colours), every frame
//!   that has them;
//! - `world/map`: the labelled mesh (marching cubes, vertices coloured by output class) every
//!   `map_every` frames and after the last one: the map is the bulk of the file;
//! - `world/supervoxels/centroids` (coloured by committed class) and
//!   `world/supervoxels/graph` (one segment per neighbour pair), in the supervoxel modes, with
//!   the map;
//! - `stages/<stage>_ms` and `stages/total_ms`: the `FrameReport` times, every frame.

use crate::eval::pictures::class_rgb;
use crate::eval::ClassList;
use crate::online::FrameInput;
use rerun::{
    AnnotationContext, ChannelDatatype, DepthImage, Image, ImageFormat, LineStrips3D, Mesh3D,
    Pinhole, Points3D, Quaternion, RecordingStream, RecordingStreamBuilder, Rgba32, Scalars,
    SegmentationImage, Transform3D, ViewCoordinates,
};
use std::path::{Path, PathBuf};
use svseg_core::engine::{Clock, Engine, FrameReport};
use svseg_core::Pose;

/// The timeline every per-frame entity is logged on.
pub const TIMELINE: &str = "frame";

/// Why a recording could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RerunLogError {
    /// The file could not be created (or the recording started).
    #[error("{}: cannot start the Rerun recording: {source}", path.display())]
    Open {
        /// The `.rrd` file.
        path: PathBuf,
        /// Rerun's error (boxed: it is large).
        source: Box<rerun::RecordingStreamError>,
    },
    /// An entity could not be logged.
    #[error("{}: cannot log {entity} to the Rerun recording: {source}", path.display())]
    Log {
        /// The `.rrd` file.
        path: PathBuf,
        /// The entity path.
        entity: String,
        /// Rerun's error (boxed: it is large).
        source: Box<rerun::RecordingStreamError>,
    },
    /// The recording could not be flushed to the file at the end.
    #[error("{}: cannot flush the Rerun recording: {source}", path.display())]
    Flush {
        /// The `.rrd` file.
        path: PathBuf,
        /// Rerun's error.
        source: rerun::sink::SinkFlushError,
    },
}

/// A Rerun recording written to an `.rrd` file as the run goes.
pub struct RerunLog {
    stream: RecordingStream,
    path: PathBuf,
    classes: ClassList,
    map_every: u32,
    /// Frame index of the last map logged (none yet: `None`).
    last_map: Option<usize>,
}

impl RerunLog {
    /// Creates `path` and logs the static entities (view coordinates, class annotations).
    /// The map is logged every `map_every` frames (0: only by [`RerunLog::finish`]).
    pub fn create(path: &Path, map_every: u32) -> Result<Self, RerunLogError> {
        let open = |source| RerunLogError::Open {
            path: path.to_path_buf(),
            source: Box::new(source),
        };
        // Enabled whatever `RERUN` says in the environment: the user asked for the file.
        let stream = RecordingStreamBuilder::new("svseg")
            .enabled(true)
            .save(path)
            .map_err(open)?;
        let log = RerunLog {
            stream,
            path: path.to_path_buf(),
            classes: ClassList::scannet20(),
            map_every,
            last_map: None,
        };
        log.log_static("world", &ViewCoordinates::RIGHT_HAND_Z_UP())?;
        let rgba = |[r, g, b]: [u8; 3]| Rgba32::from_rgb(r, g, b);
        let none = (0, "none", rgba(class_rgb(&log.classes, 0)));
        let annotations: Vec<(u16, &str, Rgba32)> = std::iter::once(none)
            .chain(
                log.classes
                    .classes()
                    .iter()
                    .map(|c| (u16::from(c.id), c.name.as_str(), rgba(c.rgb))),
            )
            .collect();
        log.log_static("world", &AnnotationContext::new(annotations))?;
        Ok(log)
    }

    /// The `.rrd` file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Logs frame `index`: pose, intrinsics, images, the stage times and, every `map_every`
    /// frames, the map and the supervoxels.
    pub fn log_frame<C: Clock>(
        &mut self,
        engine: &Engine<C>,
        index: usize,
        report: &FrameReport,
        input: &FrameInput<'_>,
    ) -> Result<(), RerunLogError> {
        self.stream.set_time_sequence(TIMELINE, index as i64);
        // With tracking the estimate, not the stream's pose (which then only scores the run).
        let T_W_C = engine.pose().unwrap_or(input.frame.T_W_C);
        self.log_camera(&T_W_C, input)?;
        self.log_stage_times(report)?;
        let due = self.map_every > 0 && (index + 1).is_multiple_of(self.map_every as usize);
        if due {
            self.log_map(engine, index)?;
        }
        Ok(())
    }

    /// Logs the map after the last frame `last_index` (unless the cadence just did) and
    /// flushes the file.
    pub fn finish<C: Clock>(
        mut self,
        engine: &Engine<C>,
        last_index: Option<usize>,
    ) -> Result<(), RerunLogError> {
        if let Some(index) = last_index.filter(|&i| self.last_map != Some(i)) {
            self.stream.set_time_sequence(TIMELINE, index as i64);
            self.log_map(engine, index)?;
        }
        self.stream
            .flush_blocking()
            .map_err(|source| RerunLogError::Flush {
                path: self.path.clone(),
                source,
            })
    }

    fn log_camera(&self, T_W_C: &Pose, input: &FrameInput<'_>) -> Result<(), RerunLogError> {
        let frame = input.frame;
        let k = frame.intrinsics;
        let t = T_W_C.translation.vector;
        let q = T_W_C.rotation.coords; // (i, j, k, w)
        self.log(
            "world/camera",
            &Transform3D::from_translation_rotation(
                [t.x, t.y, t.z],
                Quaternion::from_xyzw([q.x, q.y, q.z, q.w]),
            ),
        )?;
        let size = [k.width, k.height];
        self.log(
            "world/camera/image",
            &Pinhole::from_focal_length_and_resolution(
                [k.fx, k.fy],
                [k.width as f32, k.height as f32],
            )
            .with_principal_point([k.cx, k.cy]),
        )?;
        if let Some(colour) = frame.colour {
            let rgb = Image::from_rgb24(colour.as_flattened().to_vec(), size);
            self.log("world/camera/image/colour", &rgb)?;
        }
        let depth: Vec<u8> = frame.depth.iter().flat_map(|d| d.to_le_bytes()).collect();
        let depth = DepthImage::from_data_type_and_bytes(depth, size, ChannelDatatype::U16)
            .with_meter(1.0 / frame.depth_unit_m);
        self.log("world/camera/image/depth", &depth)?;
        if let Some(labels) = input.labels {
            let format = ImageFormat::segmentation(size, ChannelDatatype::U8);
            let image = SegmentationImage::new(labels.ids.to_vec(), format);
            self.log("world/camera/image/labels", &image)?;
        }
        Ok(())
    }

    fn log_stage_times(&self, report: &FrameReport) -> Result<(), RerunLogError> {
        let total = ("total", report.total_us);
        let stages = crate::cli::run::STAGES.iter().map(|(n, f)| (*n, f(report)));
        for (name, us) in stages.chain([total]) {
            let entity = format!("stages/{name}_ms");
            self.log(entity.as_str(), &Scalars::single(us as f64 / 1e3))?;
        }
        Ok(())
    }

    /// The labelled mesh and, in the supervoxel modes, the centroids and their graph.
    fn log_map<C: Clock>(&mut self, engine: &Engine<C>, index: usize) -> Result<(), RerunLogError> {
        self.last_map = Some(index);
        let mesh = engine.labelled_mesh();
        let colours = mesh
            .labels
            .iter()
            .map(|&l| self.rgba(u32::from(l)))
            .collect::<Vec<_>>();
        let mesh3d = Mesh3D::new(mesh.positions)
            .with_triangle_indices(mesh.triangles)
            .with_vertex_colors(colours)
            .with_class_ids(mesh.labels.iter().map(|&l| u16::from(l)));
        self.log("world/map", &mesh3d)?;
        let Some(supervoxels) = engine.supervoxels() else {
            return Ok(());
        };
        let arena = supervoxels.arena();
        let slots: Vec<u32> = arena.live_slots().collect();
        let centroids: Vec<[f32; 3]> = slots.iter().map(|&s| arena.centroid_m(s)).collect();
        let colours: Vec<Rgba32> = slots
            .iter()
            .map(|&s| self.rgba(engine.supervoxel_label(s).map_or(0, u32::from)))
            .collect();
        let radius = engine.config().map.voxel_size_m * 1.5;
        let points = Points3D::new(centroids)
            .with_colors(colours)
            .with_radii([radius]);
        self.log("world/supervoxels/centroids", &points)?;
        // Each neighbour pair once: the lists need not be symmetric.
        let mut edges: Vec<(u32, u32)> = slots
            .iter()
            .flat_map(|&a| {
                let real = &arena.neighbours(a)[..arena.neighbour_count(a)];
                real.iter()
                    .filter(move |&&b| b != a && arena.is_live(b))
                    .map(move |&b| (a.min(b), a.max(b)))
            })
            .collect();
        edges.sort_unstable();
        edges.dedup();
        let segments = edges
            .iter()
            .map(|&(a, b)| [arena.centroid_m(a), arena.centroid_m(b)]);
        let graph = LineStrips3D::new(segments).with_radii([radius * 0.3]);
        self.log("world/supervoxels/graph", &graph)
    }

    fn rgba(&self, id: u32) -> Rgba32 {
        let [r, g, b] = class_rgb(&self.classes, id);
        Rgba32::from_rgb(r, g, b)
    }

    fn log<A: rerun::AsComponents + ?Sized>(
        &self,
        entity: &str,
        value: &A,
    ) -> Result<(), RerunLogError> {
        self.stream
            .log(entity, value)
            .map_err(|source| self.log_error(entity, source))
    }

    fn log_static<A: rerun::AsComponents + ?Sized>(
        &self,
        entity: &str,
        value: &A,
    ) -> Result<(), RerunLogError> {
        self.stream
            .log_static(entity, value)
            .map_err(|source| self.log_error(entity, source))
    }

    fn log_error(&self, entity: &str, source: rerun::RecordingStreamError) -> RerunLogError {
        RerunLogError::Log {
            path: self.path.clone(),
            entity: entity.into(),
            source: Box::new(source),
        }
    }
}
