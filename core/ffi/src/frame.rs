//! One frame in: the plain frame struct, the pose conversion, the report out.

use crate::engine::{handle, State, SvsegEngine};
use crate::status::{guard, status, SvsegStatus};
use nalgebra::Matrix4;
use svseg_core::camera;
use svseg_core::track::Lost;
use svseg_core::{Frame, FrameReport, Intrinsics, LabelImage, Pose};

use SvsegStatus::*;

/// Pinhole intrinsics of the depth image (colour and labels are registered to it).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SvsegIntrinsics {
    /// Focal length along x, pixels.
    pub fx: f32,
    /// Focal length along y, pixels.
    pub fy: f32,
    /// Principal point x, pixels.
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

/// Everything of one frame except its depth. Images are row-major at depth resolution,
/// `width * height` pixels; an optional image is NULL with length 0.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct SvsegFrame {
    /// Intrinsics of the depth image.
    pub intrinsics: SvsegIntrinsics,
    /// Camera-to-world pose (`p_W = T_W_C * p_C`, camera axes x right, y down, z forward),
    /// row-major 4x4 doubles, metres. Must be rigid (see `SVSEG_ERR_POSE`); the rotation is
    /// re-orthonormalised as the dataset readers do.
    pub T_W_C: [f64; 16],
    /// RGB colour, 3 bytes a pixel, or NULL for depth-only input.
    pub colour_rgb: *const u8,
    /// Bytes at `colour_rgb`: `3 * width * height`, or 0 when it is NULL.
    pub colour_len: usize,
    /// 2D class ids per pixel (NYU40 for the shipped model; 0 = no label), or NULL. Fused on
    /// keyframes only.
    pub labels: *const u8,
    /// Bytes at `labels`: `width * height`, or 0 when it is NULL.
    pub labels_len: usize,
    /// The segmenter's confidence 0..255 per pixel (read by the Bayes modes), or NULL. Needs
    /// `labels`.
    pub confidence: *const u8,
    /// Bytes at `confidence`: `width * height`, or 0 when it is NULL.
    pub confidence_len: usize,
}

/// What one frame cost and did. Times are microseconds (0 for stages the mode does not run);
/// the `refused`/`skipped`/`uncounted` counts are capacity events: nonzero means an arena was
/// full and the frame was only partly taken in.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SvsegFrameReport {
    /// Index of the frame (0-based count of successful process calls).
    pub frame: u64,
    /// Depth integration, µs.
    pub integrate_us: u64,
    /// Label fusion, µs.
    pub labels_us: u64,
    /// Surface tracking and supervoxel clustering, µs.
    pub supervoxels_us: u64,
    /// Selection of the supervoxels to predict, µs.
    pub select_us: u64,
    /// Features and network (or supervoxel Bayes fusion), µs.
    pub predict_us: u64,
    /// CRF, µs.
    pub crf_us: u64,
    /// Label commit, µs.
    pub commit_us: u64,
    /// The whole call, µs.
    pub total_us: u64,
    /// Voxel updates of the integration.
    pub voxel_updates: u64,
    /// Pixels with a depth inside the configured range.
    pub valid_pixels: u32,
    /// Blocks in the map after the frame.
    pub map_blocks: u32,
    /// Blocks allocated by this frame.
    pub allocated_blocks: u32,
    /// Requests for new blocks the full block arena refused (capacity event).
    pub refused_blocks: u32,
    /// Nonzero when the frame was a keyframe with labels, so its labels were fused.
    pub keyframe: u32,
    /// Voxels that received a label vote.
    pub label_votes: u32,
    /// Label votes the full Bayes arena dropped (capacity event).
    pub labels_refused: u32,
    /// Tracked surface voxels after the frame.
    pub surface_voxels: u32,
    /// Surface voxels the full surface set refused (capacity event).
    pub surface_refused: u32,
    /// Live supervoxels after the frame.
    pub supervoxels: u32,
    /// Clusters the full supervoxel arena refused (capacity event).
    pub supervoxels_refused: u32,
    /// New voxels that did not fit the clustering working set, deferred (capacity event).
    pub cluster_skipped_voxels: u32,
    /// Voxels that joined a supervoxel uncounted because the size-cell table was full
    /// (capacity event).
    pub cluster_uncounted_voxels: u32,
    /// Supervoxels predicted this frame.
    pub predicted: u32,
    /// Dirty supervoxels deferred to the next frame (`max_predicted` reached).
    pub deferred: u32,
    /// Supervoxels whose label changed at commit.
    pub relabelled_supervoxels: u32,
    /// Camera tracking, µs (0 without `SvsegConfig::track`).
    pub track_us: u64,
    /// ICP iterations over all pyramid levels.
    pub track_iterations: u32,
    /// RMS point-to-plane residual of the last iteration, micrometres.
    pub track_residual_um: u32,
    /// 0 when tracked (or not tracking); else why the frame was lost and not integrated: 1 no
    /// model surface, 2 too few correspondences, 3 a degenerate system, 4 a large residual.
    pub track_lost: u32,
    /// Blocks written to the store this frame (`SvsegConfig::evict`).
    pub evicted_blocks: u32,
    /// Blocks read back from the store this frame.
    pub reloaded_blocks: u32,
    /// Blocks held by the store after the frame.
    pub stored_blocks: u32,
    /// Store reads or writes that failed this frame (the blocks stayed where they were).
    pub store_errors: u32,
}

impl From<&FrameReport> for SvsegFrameReport {
    fn from(r: &FrameReport) -> Self {
        SvsegFrameReport {
            frame: r.frame,
            integrate_us: r.integrate_us,
            labels_us: r.labels_us,
            supervoxels_us: r.supervoxels_us,
            select_us: r.select_us,
            predict_us: r.predict_us,
            crf_us: r.crf_us,
            commit_us: r.commit_us,
            total_us: r.total_us,
            voxel_updates: r.integration.voxel_updates,
            valid_pixels: r.integration.valid_pixels,
            map_blocks: r.map_blocks,
            allocated_blocks: r.integration.allocated_blocks,
            refused_blocks: r.integration.refused_blocks,
            keyframe: u32::from(r.labels.keyframe),
            label_votes: r.labels.votes,
            labels_refused: r.labels.refused,
            surface_voxels: r.surface_voxels,
            surface_refused: r.supervoxel.track.refused,
            supervoxels: r.supervoxels,
            supervoxels_refused: r.supervoxel.cluster.refused_clusters,
            cluster_skipped_voxels: r.supervoxel.cluster.skipped_voxels,
            cluster_uncounted_voxels: r.supervoxel.cluster.uncounted_voxels,
            predicted: r.selection.selected,
            deferred: r.selection.deferred,
            relabelled_supervoxels: r.relabelled_supervoxels,
            track_us: r.track_us,
            track_iterations: r.track_iterations,
            track_residual_um: r.track_residual_um,
            track_lost: r.track_lost.map_or(0, |lost| match lost {
                Lost::NoModel => 1,
                Lost::TooFewInliers => 2,
                Lost::Degenerate => 3,
                Lost::LargeResidual => 4,
            }),
            evicted_blocks: r.eviction.evicted_blocks,
            reloaded_blocks: r.eviction.reloaded_blocks,
            stored_blocks: r.eviction.stored_blocks,
            store_errors: r.eviction.store_errors,
        }
    }
}

/// A row-major 4x4 as a `Pose`, checked and converted as the dataset readers convert pose
/// files ([`camera::pose_from_matrix`]), so the same numbers give the same bits.
pub(crate) fn pose_from_rows(m: &[f64; 16]) -> Result<Pose, SvsegStatus> {
    camera::pose_from_matrix(&Matrix4::from_row_slice(m)).map_err(|_| SVSEG_ERR_POSE)
}

/// `len` elements at `ptr` as a slice: `None` for NULL with length 0, `SVSEG_ERR_NULL` for
/// NULL with a length, `SVSEG_ERR_ARGUMENT` for a misaligned pointer or an impossible length.
///
/// # Safety
/// A non-NULL `ptr` points to `len` readable elements that stay unchanged for `'a`.
pub(crate) unsafe fn slice<'a, T>(
    ptr: *const T,
    len: usize,
) -> Result<Option<&'a [T]>, SvsegStatus> {
    if ptr.is_null() {
        return match len {
            0 => Ok(None),
            _ => Err(SVSEG_ERR_NULL),
        };
    }
    let too_long = len
        .checked_mul(core::mem::size_of::<T>())
        .is_none_or(|bytes| bytes > isize::MAX as usize);
    if !ptr.is_aligned() || too_long {
        return Err(SVSEG_ERR_ARGUMENT);
    }
    // SAFETY: not NULL, aligned, at most isize::MAX bytes, readable for 'a (the caller's
    // promise).
    Ok(Some(unsafe { core::slice::from_raw_parts(ptr, len) }))
}

/// The frame's inputs other than depth, checked and borrowed.
#[derive(Clone, Copy)]
struct Inputs<'a> {
    colour: Option<&'a [[u8; 3]]>,
    labels: Option<LabelImage<'a>>,
    T_W_C: Pose,
    intrinsics: Intrinsics,
}

/// # Safety
/// `frame` is NULL or a valid `SvsegFrame` whose buffers hold the lengths it states.
unsafe fn inputs<'a>(frame: *const SvsegFrame) -> Result<Inputs<'a>, SvsegStatus> {
    // SAFETY: NULL (refused) or valid, as the caller promises.
    let f = unsafe { frame.as_ref() }.ok_or(SVSEG_ERR_NULL)?;
    // SAFETY: each buffer holds the length the frame states (the caller's promise).
    let (colour, labels, confidence) = unsafe {
        (
            slice(f.colour_rgb, f.colour_len)?,
            slice(f.labels, f.labels_len)?,
            slice(f.confidence, f.confidence_len)?,
        )
    };
    let colour = match colour {
        Some(bytes) => {
            let (pixels, rest) = bytes.as_chunks::<3>();
            if !rest.is_empty() {
                return Err(SVSEG_ERR_IMAGE_SIZE);
            }
            Some(pixels)
        }
        None => None,
    };
    let labels = match (labels, confidence) {
        (Some(ids), confidence) => Some(LabelImage { ids, confidence }),
        (None, Some(_)) => return Err(SVSEG_ERR_ARGUMENT),
        (None, None) => None,
    };
    let k = f.intrinsics;
    Ok(Inputs {
        colour,
        labels,
        T_W_C: pose_from_rows(&f.T_W_C)?,
        intrinsics: Intrinsics {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            width: k.width,
            height: k.height,
        },
    })
}

/// Runs the engine on one frame with its depth, and keeps the report.
fn process(
    state: &mut State,
    depth: &[u16],
    depth_unit_m: f32,
    inputs: &Inputs<'_>,
    report: &mut Option<SvsegFrameReport>,
) -> Result<(), SvsegStatus> {
    let frame = Frame {
        depth,
        depth_unit_m,
        colour: inputs.colour,
        T_W_C: inputs.T_W_C,
        intrinsics: inputs.intrinsics,
    };
    let r = state.engine.process(&frame, inputs.labels.as_ref())?;
    state.surface = None;
    *report = Some(SvsegFrameReport::from(&r));
    Ok(())
}

/// Writes the report when the caller asked for one.
///
/// # Safety
/// `out` is NULL or writable for one `SvsegFrameReport`.
unsafe fn write_report(out: *mut SvsegFrameReport, report: Option<SvsegFrameReport>) {
    if let (false, Some(r)) = (out.is_null(), report) {
        // SAFETY: not NULL and writable (the caller's promise).
        unsafe { out.write(r) };
    }
}

/// Writes the engine's camera pose to `T_W_C` (row-major 4x4 doubles, as `SvsegFrame::T_W_C`):
/// the tracked estimate with `SvsegConfig::track`, else the last frame's given pose.
/// `SVSEG_ERR_NO_POSE` before the first frame with a surface was integrated.
///
/// # Safety
/// `engine` is NULL or a live handle; `T_W_C` is NULL or writable for 16 doubles.
#[no_mangle]
pub unsafe extern "C" fn svseg_engine_pose(
    engine: *mut SvsegEngine,
    T_W_C: *mut [f64; 16],
) -> SvsegStatus {
    guard(|| {
        status((|| {
            if T_W_C.is_null() {
                return Err(SVSEG_ERR_NULL);
            }
            // SAFETY: the caller's promise.
            let h = unsafe { handle(engine)? };
            let mut rows = None;
            status_to_result(h.call(|s| {
                let pose = s.engine.pose().ok_or(SVSEG_ERR_NO_POSE)?;
                // Column-major storage of the transpose: the rows of the pose in order.
                let transposed = pose.to_homogeneous().cast::<f64>().transpose();
                let mut out = [0.0; 16];
                out.iter_mut()
                    .zip(transposed.iter())
                    .for_each(|(o, v)| *o = *v);
                rows = Some(out);
                Ok(())
            }))?;
            if let Some(rows) = rows {
                // SAFETY: not NULL, writable (the caller's promise).
                unsafe { T_W_C.write(rows) };
            }
            Ok(())
        })())
    })
}

/// Integrates one frame with depth in sensor units (`depth_unit_m` metres each, 0.001 for
/// millimetres; 0 = no measurement), `depth_len = width * height` values, then runs every stage
/// of the mode. On error nothing changes: the map is as before the call. `report` may be NULL.
///
/// # Safety
/// `engine` is NULL or a live handle; `depth` is NULL or `depth_len` readable values; `frame`
/// is NULL or valid with buffers of the lengths it states; `report` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn svseg_engine_process(
    engine: *mut SvsegEngine,
    depth: *const u16,
    depth_len: usize,
    depth_unit_m: f32,
    frame: *const SvsegFrame,
    report: *mut SvsegFrameReport,
) -> SvsegStatus {
    guard(|| {
        let mut out = None;
        let code = status((|| {
            // SAFETY: the caller's promises, passed on.
            let (h, inputs, depth) =
                unsafe { (handle(engine)?, inputs(frame)?, slice(depth, depth_len)?) };
            let depth = depth.ok_or(SVSEG_ERR_NULL)?;
            let code = h.call(|s| process(s, depth, depth_unit_m, &inputs, &mut out));
            status_to_result(code)
        })());
        // SAFETY: the caller's promise.
        unsafe { write_report(report, out) };
        code
    })
}

/// As `svseg_engine_process` with depth in metres (`depth_len = width * height` floats; 0,
/// negative or non-finite = no measurement), quantised to `SvsegConfig::depth_f32_unit_m`
/// into a buffer the handle owns (allocated on the first frame and when the image grows).
///
/// # Safety
/// As `svseg_engine_process`, with `depth_m` NULL or `depth_len` readable floats.
#[no_mangle]
pub unsafe extern "C" fn svseg_engine_process_f32(
    engine: *mut SvsegEngine,
    depth_m: *const f32,
    depth_len: usize,
    frame: *const SvsegFrame,
    report: *mut SvsegFrameReport,
) -> SvsegStatus {
    guard(|| {
        let mut out = None;
        let code = status((|| {
            // SAFETY: the caller's promises, passed on.
            let (h, inputs, depth_m) =
                unsafe { (handle(engine)?, inputs(frame)?, slice(depth_m, depth_len)?) };
            let depth_m = depth_m.ok_or(SVSEG_ERR_NULL)?;
            let code = h.call(|s| {
                quantise(depth_m, s.depth_f32_unit_m, &mut s.depth_u16)?;
                let (depth, unit_m) = (core::mem::take(&mut s.depth_u16), s.depth_f32_unit_m);
                let result = process(s, &depth, unit_m, &inputs, &mut out);
                s.depth_u16 = depth;
                result
            });
            status_to_result(code)
        })());
        // SAFETY: the caller's promise.
        unsafe { write_report(report, out) };
        code
    })
}

/// Metres to `unit_m` units (rounded; beyond u16 or not positive and finite: 0), into `out`,
/// which grows fallibly to the image's size.
fn quantise(
    depth_m: &[f32],
    unit_m: f32,
    out: &mut alloc::vec::Vec<u16>,
) -> Result<(), SvsegStatus> {
    if out.len() != depth_m.len() {
        out.clear();
        out.try_reserve_exact(depth_m.len())
            .map_err(|_| SVSEG_ERR_OUT_OF_MEMORY)?;
        out.resize(depth_m.len(), 0);
    }
    for (q, &d) in out.iter_mut().zip(depth_m) {
        let units = d / unit_m + 0.5;
        *q = match d > 0.0 && units < f32::from(u16::MAX) {
            true => units as u16,
            false => 0,
        };
    }
    Ok(())
}

fn status_to_result(code: SvsegStatus) -> Result<(), SvsegStatus> {
    match code {
        SVSEG_OK => Ok(()),
        e => Err(e),
    }
}
