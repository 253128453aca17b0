//! `write_mesh_ply`: binary little-endian PLY that Open3D and MeshLab open. (Labelled point
//! clouds are written by `points::write_points_ply`.)
//!
//! Vertices carry `float x, y, z` (world metres), `uchar red, green, blue` and `int label`
//! (Open3D keeps `int`/`uchar` label properties but drops `ushort`/`uint` ones); faces are
//! `list uchar int vertex_indices`. Written by hand: the format is a text header and packed
//! little-endian records. The input is checked before the file is created, so a bad mesh
//! never leaves a partial file behind.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use svseg_core::extract::Mesh;

/// Why a PLY file could not be written; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum MeshIoError {
    /// Creating or writing the file failed.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A per-vertex array does not have one entry per position.
    #[error("{}: {what} has {actual} entries but there are {expected} vertices", path.display())]
    Length {
        /// The file that was to be written.
        path: PathBuf,
        /// Which array ("colours", "labels").
        what: &'static str,
        /// Number of positions.
        expected: usize,
        /// Entries in the array.
        actual: usize,
    },
    /// A triangle refers to a vertex that does not exist.
    #[error("{}: triangle {triangle} refers to vertex {vertex} of {count}", path.display())]
    VertexIndex {
        /// The file that was to be written.
        path: PathBuf,
        /// Index of the triangle.
        triangle: usize,
        /// The bad vertex index.
        vertex: u32,
        /// Number of vertices.
        count: usize,
    },
    /// More vertices than a PLY `int` index can address.
    #[error("{}: {count} vertices exceed the PLY int index range", path.display())]
    TooManyVertices {
        /// The file that was to be written.
        path: PathBuf,
        /// Number of vertices.
        count: usize,
    },
}

/// Writes `mesh` (positions, colours, labels, triangles) to `path`.
pub fn write_mesh_ply(path: &Path, mesh: &Mesh) -> Result<(), MeshIoError> {
    check_vertices(path, &mesh.positions, &mesh.colours, &mesh.labels)?;
    let count = mesh.positions.len();
    for (triangle, t) in mesh.triangles.iter().enumerate() {
        if let Some(&vertex) = t.iter().find(|&&v| v as usize >= count) {
            return Err(MeshIoError::VertexIndex {
                path: path.to_path_buf(),
                triangle,
                vertex,
                count,
            });
        }
    }
    write_file(path, |w| {
        write_header(w, count, Some(mesh.triangles.len()))?;
        write_vertices(w, &mesh.positions, &mesh.colours, &mesh.labels)?;
        for t in &mesh.triangles {
            w.write_all(&[3])?;
            for &v in t {
                // Checked above: v < count <= i32::MAX.
                w.write_all(&(v as i32).to_le_bytes())?;
            }
        }
        Ok(())
    })
}

fn check_vertices(
    path: &Path,
    positions: &[[f32; 3]],
    colours: &[[u8; 3]],
    labels: &[u8],
) -> Result<(), MeshIoError> {
    let expected = positions.len();
    for (what, actual) in [("colours", colours.len()), ("labels", labels.len())] {
        if actual != expected {
            return Err(MeshIoError::Length {
                path: path.to_path_buf(),
                what,
                expected,
                actual,
            });
        }
    }
    if expected > i32::MAX as usize {
        return Err(MeshIoError::TooManyVertices {
            path: path.to_path_buf(),
            count: expected,
        });
    }
    Ok(())
}

fn write_file(
    path: &Path,
    body: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> Result<(), MeshIoError> {
    let io = |source| MeshIoError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut w = BufWriter::new(File::create(path).map_err(io)?);
    body(&mut w).map_err(io)?;
    w.flush().map_err(io)
}

fn write_header(w: &mut impl Write, vertices: usize, faces: Option<usize>) -> std::io::Result<()> {
    write!(
        w,
        "ply\nformat binary_little_endian 1.0\ncomment svseg, world frame, metres\n\
         element vertex {vertices}\nproperty float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\nproperty int label\n"
    )?;
    if let Some(faces) = faces {
        write!(
            w,
            "element face {faces}\nproperty list uchar int vertex_indices\n"
        )?;
    }
    w.write_all(b"end_header\n")
}

fn write_vertices(
    w: &mut impl Write,
    positions: &[[f32; 3]],
    colours: &[[u8; 3]],
    labels: &[u8],
) -> std::io::Result<()> {
    for ((p, c), &label) in positions.iter().zip(colours).zip(labels) {
        let mut record = [0u8; 19];
        for (k, v) in p.iter().enumerate() {
            record[4 * k..4 * k + 4].copy_from_slice(&v.to_le_bytes());
        }
        record[12..15].copy_from_slice(c);
        record[15..19].copy_from_slice(&i32::from(label).to_le_bytes());
        w.write_all(&record)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ply_rs_bw::parser::Parser;
    use ply_rs_bw::ply::{DefaultElement, Encoding, Property, PropertyType, ScalarType};
    use svseg_core::config::MapConfig;
    use svseg_core::extract::marching_cubes;
    use svseg_core::map::{BlockSlot, VoxelMap, TSDF_SCALE};

    /// A marching-cubes sphere whose vertex colours and labels vary with position.
    fn sphere_mesh() -> Mesh {
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.02,
            max_blocks: 512,
        })
        .unwrap();
        for z in -3..3 {
            for y in -3..3 {
                for x in -3..3 {
                    assert!(matches!(
                        map.find_or_allocate([x, y, z]),
                        BlockSlot::Allocated(_)
                    ));
                }
            }
        }
        for z in -24..24 {
            for y in -24..24 {
                for x in -24..24 {
                    let p = [x, y, z].map(|c| c as f32 * 0.02);
                    let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                    let v = map.voxel_mut([x, y, z]).unwrap();
                    v.tsdf = (((r - 0.3) / 0.08).clamp(-1.0, 1.0) * TSDF_SCALE) as i16;
                    v.weight = 1;
                    v.rgb = [(x + 100) as u8, (y + 100) as u8, (z + 100) as u8];
                    v.label = (x.rem_euclid(40) + 1) as u8;
                }
            }
        }
        marching_cubes(&map, 1)
    }

    fn read(path: &Path) -> ply_rs_bw::ply::Ply<DefaultElement> {
        let mut f = File::open(path).unwrap();
        Parser::<DefaultElement>::new().read_ply(&mut f).unwrap()
    }

    fn vertex(e: &DefaultElement) -> ([f32; 3], [u8; 3], i32) {
        let float = |k: &str| match e.get(k) {
            Some(Property::Float(v)) => *v,
            other => panic!("{k}: {other:?}"),
        };
        let uchar = |k: &str| match e.get(k) {
            Some(Property::UChar(v)) => *v,
            other => panic!("{k}: {other:?}"),
        };
        let label = match e.get("label") {
            Some(Property::Int(v)) => *v,
            other => panic!("label: {other:?}"),
        };
        (
            [float("x"), float("y"), float("z")],
            [uchar("red"), uchar("green"), uchar("blue")],
            label,
        )
    }

    #[test]
    fn mesh_round_trips_through_an_independent_parser() {
        let mesh = sphere_mesh();
        assert!(mesh.triangles.len() > 1000);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mesh.ply");
        write_mesh_ply(&path, &mesh).unwrap();
        let ply = read(&path);
        assert_eq!(ply.header.encoding, Encoding::BinaryLittleEndian);
        let label_type = &ply.header.elements["vertex"].properties["label"].data_type;
        assert_eq!(*label_type, PropertyType::Scalar(ScalarType::Int));
        let vertices = &ply.payload["vertex"];
        assert_eq!(vertices.len(), mesh.positions.len());
        for (i, e) in vertices.iter().enumerate() {
            let (p, c, l) = vertex(e);
            assert_eq!(p.map(f32::to_bits), mesh.positions[i].map(f32::to_bits));
            assert_eq!(c, mesh.colours[i]);
            assert_eq!(l, mesh.labels[i] as i32);
        }
        let faces = &ply.payload["face"];
        assert_eq!(faces.len(), mesh.triangles.len());
        for (f, t) in faces.iter().zip(&mesh.triangles) {
            match f.get("vertex_indices") {
                Some(Property::ListInt(v)) => assert_eq!(*v, t.map(|i| i as i32).to_vec()),
                other => panic!("{other:?}"),
            }
        }
        // 19 bytes per vertex and 13 per face after the header.
        let size = std::fs::metadata(&path).unwrap().len() as usize;
        let header = std::fs::read(&path).unwrap();
        let body = size
            - (header
                .windows(11)
                .position(|w| w == b"end_header\n")
                .unwrap()
                + 11);
        assert_eq!(body, 19 * mesh.positions.len() + 13 * mesh.triangles.len());
    }

    #[test]
    fn bad_meshes_are_refused_before_a_file_exists() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.ply");
        let mut mesh = Mesh {
            positions: vec![[0.0; 3]; 3],
            colours: vec![[0; 3]; 3],
            labels: vec![0; 2],
            triangles: vec![[0, 1, 2]],
        };
        let err = write_mesh_ply(&path, &mesh).unwrap_err();
        assert!(matches!(
            err,
            MeshIoError::Length {
                what: "labels",
                expected: 3,
                actual: 2,
                ..
            }
        ));
        assert!(err.to_string().contains("bad.ply"), "{err}");
        mesh.labels.push(0);
        mesh.triangles.push([2, 3, 0]);
        let err = write_mesh_ply(&path, &mesh).unwrap_err();
        assert!(matches!(
            err,
            MeshIoError::VertexIndex {
                triangle: 1,
                vertex: 3,
                count: 3,
                ..
            }
        ));
        assert!(!path.exists());
        let missing = dir.path().join("no/such/dir/mesh.ply");
        mesh.triangles.pop();
        let err = write_mesh_ply(&missing, &mesh).unwrap_err();
        assert!(matches!(err, MeshIoError::Io { .. }));
        assert!(err.to_string().contains("no/such/dir/mesh.ply"), "{err}");
    }
}
