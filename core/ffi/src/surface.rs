//! Label queries and the labelled-surface export.

use crate::engine::{handle, State, SvsegEngine};
use crate::status::{guard, status, SvsegStatus};
use svseg_core::extract::Mesh;

use SvsegStatus::*;

/// The cached surface (dropped by every frame that changes the map), built if absent: of the
/// whole map, evicted blocks included, when the engine evicts.
fn surface(state: &mut State) -> Result<&Mesh, SvsegStatus> {
    let engine = &mut state.engine;
    match &mut state.surface {
        Some(mesh) => Ok(mesh),
        slot => {
            let mesh = match engine.config().eviction {
                Some(_) => {
                    let whole = engine.whole_map()?;
                    engine.labels_over(&whole).labelled_mesh()
                }
                None => engine.labelled_mesh(),
            };
            Ok(slot.insert(mesh))
        }
    }
}

/// Writes to `*count` the number of labelled surface points (marching-cubes vertices of the
/// map, as `svseg run` writes to `mesh.ply`). Builds the surface and keeps it in the handle
/// until the next frame, for `svseg_surface_export`; this allocates (an export path, not the
/// per-frame loop).
///
/// # Safety
/// `engine` is NULL or a live handle; `count` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn svseg_surface_count(
    engine: *mut SvsegEngine,
    count: *mut usize,
) -> SvsegStatus {
    guard(|| {
        status((|| {
            if count.is_null() {
                return Err(SVSEG_ERR_NULL);
            }
            // SAFETY: the caller's promise.
            let h = unsafe { handle(engine)? };
            let mut n = 0;
            to_result(h.call(|s| {
                n = surface(s)?.positions.len();
                Ok(())
            }))?;
            // SAFETY: not NULL, writable (the caller's promise).
            unsafe { count.write(n) };
            Ok(())
        })())
    })
}

/// Copies the labelled surface into the caller's buffers: `points_xyz` (3 floats a point,
/// world frame, metres), `colours_rgb` (3 bytes a point) and `labels` (1 byte a point, class
/// id, 0 = unlabelled), each with room for `capacity` points, in the order of `mesh.ply`. Writes
/// the number of points to `*written`; when it exceeds `capacity` nothing is copied, `*written`
/// is the count needed and the result is `SVSEG_ERR_CAPACITY`.
///
/// # Safety
/// `engine` is NULL or a live handle; each buffer is NULL or writable for `capacity` points;
/// `written` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn svseg_surface_export(
    engine: *mut SvsegEngine,
    points_xyz: *mut f32,
    colours_rgb: *mut u8,
    labels: *mut u8,
    capacity: usize,
    written: *mut usize,
) -> SvsegStatus {
    guard(|| {
        status((|| {
            if points_xyz.is_null()
                || colours_rgb.is_null()
                || labels.is_null()
                || written.is_null()
            {
                return Err(SVSEG_ERR_NULL);
            }
            let three = capacity.checked_mul(3).ok_or(SVSEG_ERR_ARGUMENT)?;
            // SAFETY: the buffers are writable for `capacity` points (the caller's promise);
            // `slice_mut` checks NULL, alignment and size.
            let (points, colours, labels) = unsafe {
                (
                    slice_mut(points_xyz, three)?,
                    slice_mut(colours_rgb, three)?,
                    slice_mut(labels, capacity)?,
                )
            };
            // SAFETY: the caller's promise.
            let h = unsafe { handle(engine)? };
            let mut n = 0;
            let code = h.call(|s| {
                let mesh = surface(s)?;
                n = mesh.positions.len();
                if n > capacity {
                    return Err(SVSEG_ERR_CAPACITY);
                }
                let (p, _) = points.as_chunks_mut::<3>();
                let (c, _) = colours.as_chunks_mut::<3>();
                p.iter_mut().zip(&mesh.positions).for_each(|(o, v)| *o = *v);
                c.iter_mut().zip(&mesh.colours).for_each(|(o, v)| *o = *v);
                labels
                    .iter_mut()
                    .zip(&mesh.labels)
                    .for_each(|(o, v)| *o = *v);
                Ok(())
            });
            if matches!(code, SVSEG_OK | SVSEG_ERR_CAPACITY) {
                // SAFETY: not NULL, writable (the caller's promise).
                unsafe { written.write(n) };
            }
            to_result(code)
        })())
    })
}

/// `len` writable elements at a non-NULL `ptr`.
///
/// # Safety
/// `ptr` is writable for `len` elements, not aliased for `'a`.
unsafe fn slice_mut<'a, T>(ptr: *mut T, len: usize) -> Result<&'a mut [T], SvsegStatus> {
    let too_long = len
        .checked_mul(core::mem::size_of::<T>())
        .is_none_or(|bytes| bytes > isize::MAX as usize);
    if ptr.is_null() || !ptr.is_aligned() || too_long {
        return Err(SVSEG_ERR_ARGUMENT);
    }
    // SAFETY: not NULL, aligned, at most isize::MAX bytes, writable and unaliased (the
    // caller's promise).
    Ok(unsafe { core::slice::from_raw_parts_mut(ptr, len) })
}

/// Writes to `*label` the output label at world point (`x_m`, `y_m`, `z_m`): that of the voxel
/// nearest to it (class id, 0 = unlabelled or unobserved; in the supervoxel modes an
/// unlabelled voxel takes the nearest committed label within `fill_radius_vox`). With
/// `SvsegConfig::evict`, a voxel of an evicted block reads 0 until the camera returns and the
/// block is read back (the exported surface covers it). `SVSEG_ERR_ARGUMENT` for a non-finite
/// point.
///
/// # Safety
/// `engine` is NULL or a live handle; `label` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn svseg_label_at(
    engine: *mut SvsegEngine,
    x_m: f32,
    y_m: f32,
    z_m: f32,
    label: *mut u8,
) -> SvsegStatus {
    if !label.is_null() && ![x_m, y_m, z_m].iter().all(|c| c.is_finite()) {
        return SVSEG_ERR_ARGUMENT;
    }
    // SAFETY: the caller's promise.
    unsafe { query_label(engine, label, |s| s.engine.label_at([x_m, y_m, z_m])) }
}

/// Writes to `*label` the output label of voxel (`x`, `y`, `z`) in global integer voxel
/// coordinates (voxel `i` is at `i * voxel_size_m`, world frame), as `svseg_label_at`.
///
/// # Safety
/// `engine` is NULL or a live handle; `label` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn svseg_voxel_label(
    engine: *mut SvsegEngine,
    x: i32,
    y: i32,
    z: i32,
    label: *mut u8,
) -> SvsegStatus {
    // SAFETY: the caller's promise.
    unsafe { query_label(engine, label, |s| s.engine.output_label([x, y, z])) }
}

/// Runs one label query on the engine's thread pool and writes its answer to `*label`.
///
/// # Safety
/// As the label queries: `engine` from `svseg_engine_create`, `label` NULL or writable.
unsafe fn query_label(
    engine: *mut SvsegEngine,
    label: *mut u8,
    query: impl Fn(&State) -> u8 + Sync,
) -> SvsegStatus {
    guard(|| {
        status((|| {
            if label.is_null() {
                return Err(SVSEG_ERR_NULL);
            }
            // SAFETY: the caller's promise.
            let h = unsafe { handle(engine)? };
            let mut out = 0;
            to_result(h.call(|s| {
                out = query(s);
                Ok(())
            }))?;
            // SAFETY: not NULL, writable (the caller's promise).
            unsafe { label.write(out) };
            Ok(())
        })())
    })
}

fn to_result(code: SvsegStatus) -> Result<(), SvsegStatus> {
    match code {
        SVSEG_OK => Ok(()),
        e => Err(e),
    }
}
