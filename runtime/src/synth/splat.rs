//! Renders a labelled scan by surfel splatting: every point is an oriented disc (normal from
//! the scan or PCA, radius from local spacing, see [`super::normals`]) rasterised into a
//! z-buffer by exact ray-disc intersection per covered pixel. Row bands render in parallel, each
//! visiting the points in the same order, so frames are identical for any thread count.
//! Simplification: no blending between overlapping discs; an ε-z-buffer picks one disc per pixel.

use super::normals::estimate_local_geometry;
use super::rng::hash;
use super::{RenderedFrame, SynthError};
use crate::points::{read_points, LabelledPoints};
use nalgebra::Vector3;
use rayon::prelude::*;
use std::path::Path;
use svseg_core::{Intrinsics, Pose};

/// Rows per parallel band.
const BAND_ROWS: usize = 16;

/// Pseudo-instance cell: real scans here carry no instance ids the reader exposes, so the
/// segmenter's per-instance errors act on (class, 1 m cell) groups, which are the same in
/// every view as real instances are.
const INSTANCE_CELL_M: f32 = 1.0;

/// The pseudo-instance of a surface point of class `label` at world position `p_W`.
pub fn pseudo_instance(label: u8, p_W: [f32; 3]) -> u16 {
    let cell = p_W.map(|c| libm::floorf(c / INSTANCE_CELL_M) as i64 as u64);
    1 + (hash(&[u64::from(label), cell[0], cell[1], cell[2]]) % 65_000) as u16
}

/// A scan prepared for splatting.
#[derive(Debug, Clone, PartialEq)]
pub struct SplatScene {
    /// Disc centres, world metres.
    pub positions_m: Vec<Vector3<f32>>,
    /// Disc normals (unit).
    pub normals: Vec<Vector3<f32>>,
    /// Disc radii, metres.
    pub radii_m: Vec<f32>,
    /// Colours.
    pub colours: Vec<[u8; 3]>,
    /// NYU40 ids (ids above 255 become 0).
    pub labels: Vec<u8>,
    /// Pseudo-instance per point.
    pub instances: Vec<u16>,
}

impl SplatScene {
    /// Reads a scan in any layout [`read_points`] knows and prepares it; bad input (wrong npy
    /// dtype or shape, a PLY without `label`, an empty scan) gives [`SynthError::Points`].
    pub fn read(path: &Path) -> Result<(LabelledPoints, Self), SynthError> {
        let points = read_points(path)?;
        let scene = Self::from_points(&points);
        Ok((points, scene))
    }

    /// Estimates radii (and missing normals) and pseudo-instances for `points`.
    pub fn from_points(points: &LabelledPoints) -> Self {
        let positions_m: Vec<Vector3<f32>> = points
            .positions_m
            .iter()
            .map(|p| Vector3::from(*p))
            .collect();
        let given: Option<Vec<Vector3<f32>>> = points
            .normals
            .as_ref()
            .map(|n| n.iter().map(|v| Vector3::from(*v)).collect());
        let geometry = estimate_local_geometry(&positions_m, given.as_deref());
        let labels: Vec<u8> = (0..positions_m.len())
            .map(|i| {
                points
                    .labels
                    .get(i)
                    .and_then(|&l| u8::try_from(l).ok())
                    .unwrap_or(0)
            })
            .collect();
        let instances = positions_m
            .iter()
            .zip(&labels)
            .map(|(p, &l)| pseudo_instance(l, [p.x, p.y, p.z]))
            .collect();
        SplatScene {
            colours: (0..positions_m.len())
                .map(|i| points.colours.get(i).copied().unwrap_or([128; 3]))
                .collect(),
            positions_m,
            normals: geometry.normals,
            radii_m: geometry.radii_m,
            labels,
            instances,
        }
    }
}

/// A disc in camera coordinates with its pixel bounding box.
struct Projected {
    index: usize,
    p_C: Vector3<f32>,
    n_C: Vector3<f32>,
    radius_m: f32,
    rows: (usize, usize),
    cols: (usize, usize),
}

/// Splats `scene` from `T_W_C` into `out` (resized to the intrinsics).
pub fn splat_frame(
    scene: &SplatScene,
    intrinsics: &Intrinsics,
    T_W_C: &Pose,
    out: &mut RenderedFrame,
) {
    out.resize(intrinsics);
    let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
    let T_C_W = T_W_C.inverse();
    let R_C_W = T_C_W.rotation.to_rotation_matrix();
    let projected: Vec<Projected> = (0..scene.positions_m.len())
        .into_par_iter()
        .filter_map(|index| {
            let p_C = T_C_W.translation.vector + R_C_W * scene.positions_m[index];
            let radius_m = scene.radii_m[index];
            if p_C.z <= 0.05 {
                return None;
            }
            let (u, v) = intrinsics.project(&p_C.into())?;
            let r_px = intrinsics.fx * radius_m / (p_C.z - radius_m).max(0.05);
            let (u0, u1) = ((u - r_px).floor(), (u + r_px).ceil());
            let (v0, v1) = ((v - r_px).floor(), (v + r_px).ceil());
            if u1 < 0.0 || v1 < 0.0 || u0 >= w as f32 || v0 >= h as f32 {
                return None;
            }
            let clamp = |a: f32, n: usize| a.clamp(0.0, n as f32 - 1.0) as usize;
            Some(Projected {
                index,
                p_C,
                n_C: R_C_W * scene.normals[index],
                radius_m,
                rows: (clamp(v0, h), clamp(v1, h)),
                cols: (clamp(u0, w), clamp(u1, w)),
            })
        })
        .collect();
    let bands = out
        .range_m
        .par_chunks_mut(BAND_ROWS * w)
        .zip(out.cos_incidence.par_chunks_mut(BAND_ROWS * w))
        .zip(out.colour.par_chunks_mut(BAND_ROWS * w))
        .zip(out.label.par_chunks_mut(BAND_ROWS * w))
        .zip(out.instance.par_chunks_mut(BAND_ROWS * w));
    bands
        .enumerate()
        .for_each(|(band, ((((range, cos_inc), colour), label), instance))| {
            let first_row = band * BAND_ROWS;
            let last_row = first_row + range.len() / w.max(1);
            // Squared distance of each pixel's ray hit from the winning disc's centre, over its radius².
            let mut centrality = vec![f32::INFINITY; range.len()];
            for disc in &projected {
                let (r0, r1) = (
                    disc.rows.0.max(first_row),
                    disc.rows.1.min(last_row.saturating_sub(1)),
                );
                for v in r0..=r1 {
                    if v < first_row || v >= last_row {
                        continue;
                    }
                    for u in disc.cols.0..=disc.cols.1 {
                        let ray = intrinsics.ray_C(u as f32, v as f32);
                        let n_dot_ray = disc.n_C.dot(&ray);
                        let cos_i = n_dot_ray.abs() / ray.norm();
                        // Depth where the ray meets the disc plane (ray z = 1, so t is depth).
                        let z = if cos_i > 0.05 {
                            disc.n_C.dot(&disc.p_C) / n_dot_ray
                        } else {
                            disc.p_C.z
                        };
                        let offset2 =
                            (ray * z - disc.p_C).norm_squared() / (disc.radius_m * disc.radius_m);
                        if z <= 0.0 || offset2 > 1.0 {
                            continue;
                        }
                        let i = (v - first_row) * w + u;
                        // ε-z-buffer: a disc clearly in front wins; among discs of the same surface
                        // (within ε in depth) the one centred nearest the pixel wins, so labels and
                        // colours follow the points rather than the drawing order.
                        let epsilon_m = (0.01 * z).max(0.01);
                        let in_front = range[i] == 0.0 || z < range[i] - epsilon_m;
                        let same_surface =
                            (z - range[i]).abs() <= epsilon_m && offset2 < centrality[i];
                        if in_front || same_surface {
                            centrality[i] = offset2;
                            range[i] = z;
                            cos_inc[i] = cos_i;
                            colour[i] = scene.colours[disc.index];
                            label[i] = scene.labels[disc.index];
                            instance[i] = scene.instances[disc.index];
                        }
                    }
                }
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::points::PointsError;

    /// A minimal version-1.0 .npy file.
    fn write_npy(path: &Path, descr: &str, shape: &str, data: &[u8]) {
        let mut header =
            format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
        while (10 + header.len() + 1) % 64 != 0 {
            header.push(' ');
        }
        header.push('\n');
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
        bytes.extend_from_slice(header.as_bytes());
        bytes.extend_from_slice(data);
        std::fs::write(path, bytes).unwrap();
    }

    #[test]
    fn bad_scans_give_typed_errors() {
        let dir = tempfile::tempdir().unwrap();
        let verts = dir.path().join("s_vert_all.npy");
        let labels = dir.path().join("s_sem_label_all.npy");
        write_npy(&labels, "<u4", "(2,)", &[0; 8]);
        write_npy(&verts, "<i8", "(2, 6)", &[0; 96]);
        let err = SplatScene::read(&verts).unwrap_err();
        assert!(
            matches!(err, SynthError::Points(PointsError::Dtype { .. })),
            "{err}"
        );
        write_npy(&verts, "<f4", "(2, 4)", &[0; 32]);
        let err = SplatScene::read(&verts).unwrap_err();
        assert!(
            matches!(err, SynthError::Points(PointsError::Shape { .. })),
            "{err}"
        );
        write_npy(&verts, "<f4", "(0, 6)", &[]);
        write_npy(&labels, "<u4", "(0,)", &[]);
        let err = SplatScene::read(&verts).unwrap_err();
        assert!(
            matches!(err, SynthError::Points(PointsError::Empty { .. })),
            "{err}"
        );
        let ply = dir.path().join("no_label.ply");
        let text = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n";
        std::fs::write(&ply, text).unwrap();
        let err = SplatScene::read(&ply).unwrap_err();
        assert!(
            matches!(
                err,
                SynthError::Points(PointsError::MissingProperty {
                    property: "label",
                    ..
                })
            ),
            "{err}"
        );
        assert!(err.to_string().contains("no_label.ply"));
    }
}
