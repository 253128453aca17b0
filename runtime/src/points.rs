//! Labelled point clouds: the ground truth of scans and synthetic rooms, and the input of the
//! scan renderer. Readers for the layouts the field uses, and a binary PLY writer.
//!
//! Layouts read by [`read_points`]:
//! - ScanNet npy (mmdetection3d fixture): `<scene>_vert_all.npy` float32 (N, 6) = x y z r g b
//!   (colour 0..255) beside `<scene>_sem_label_all.npy` uint32 (N,) NYU40 ids. Pass either file.
//! - Pointcept: a folder with `coord.npy` (N, 3), `color.npy` (N, 3), optional `normal.npy`
//!   (N, 3) and `segment20.npy` (N,) with ScanNet-20 indices 0..19 (-1 = ignore), mapped to
//!   NYU40 ids. Arrays may be C- or Fortran-ordered, float32/float64 or any integer type.
//! - PLY (ASCII or binary) with `x y z`, optional `red green blue`, optional `nx ny nz`, and an
//!   integer `label` (NYU40 ids), e.g. ScanNet's `*_vh_clean_2.labels.ply`.
//!
//! Labels are ids, never coerced: a negative one is an ignore marker (Pointcept's -1, PyTorch's
//! -100) and reads as 0, unannotated; one beyond u32 (or a `segment20` index past 19) or a
//! float label that is not a finite integer is [`PointsError::Label`]. A coordinate that is
//! not finite as f32 is [`PointsError::NonFiniteCoordinate`]. Both name the file and row.

use npyz::{DType, NpyFile, Order};
use ply_rs_bw::parser::Parser;
use ply_rs_bw::ply::{DefaultElement, Property};
use std::io::Write;
use std::path::{Path, PathBuf};

/// NYU40 ids of the 20 ScanNet benchmark classes in benchmark order (Pointcept `segment20`).
pub const SCANNET20_NYU40: [u32; 20] = [
    1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 14, 16, 24, 28, 33, 34, 36, 39,
];

/// A labelled point cloud in world metres.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LabelledPoints {
    /// Point positions, metres.
    pub positions_m: Vec<[f32; 3]>,
    /// Colours 0..255.
    pub colours: Vec<[u8; 3]>,
    /// Unit normals when the source has them.
    pub normals: Option<Vec<[f32; 3]>>,
    /// NYU40 ids (0 = unannotated).
    pub labels: Vec<u32>,
}

/// Why a labelled point cloud could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum PointsError {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Not a valid npy file.
    #[error("{path}: not a valid .npy file: {message}")]
    Npy {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        message: String,
    },
    /// An array of a type the layout does not allow.
    #[error("{path}: dtype {found} not allowed here (expected {expected})")]
    Dtype {
        /// The file.
        path: PathBuf,
        /// What the layout allows.
        expected: &'static str,
        /// The file's dtype.
        found: String,
    },
    /// An array of the wrong shape.
    #[error("{path}: shape {found:?}, expected {expected}")]
    Shape {
        /// The file.
        path: PathBuf,
        /// What the layout needs.
        expected: String,
        /// The file's shape.
        found: Vec<u64>,
    },
    /// A PLY file that cannot be parsed.
    #[error("{path}: not a valid PLY file: {message}")]
    Ply {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        message: String,
    },
    /// A PLY file without a property the reader needs.
    #[error("{path}: PLY vertex element has no '{property}' property")]
    MissingProperty {
        /// The file.
        path: PathBuf,
        /// The missing property.
        property: &'static str,
    },
    /// A label that is not an id: beyond u32 (or its layout's range, e.g. a `segment20` index
    /// past 19), or a float label that is not a finite integer. Never truncated or rounded.
    #[error("{path}: row {row}: label {value} {reason}")]
    Label {
        /// The file.
        path: PathBuf,
        /// 0-based point index.
        row: usize,
        /// The value found.
        value: f64,
        /// Which rule it breaks.
        reason: &'static str,
    },
    /// A point coordinate that is NaN or infinite (also one beyond the f32 range).
    #[error("{path}: row {row}: coordinate {value} is not finite")]
    NonFiniteCoordinate {
        /// The file.
        path: PathBuf,
        /// 0-based point index.
        row: usize,
        /// The value found (after conversion to f32).
        value: f32,
    },
    /// No points.
    #[error("{path}: the scan has no points")]
    Empty {
        /// The file or folder.
        path: PathBuf,
    },
    /// A path that is none of the known layouts.
    #[error("{path}: not a known labelled-points layout (ScanNet npy, Pointcept folder, PLY)")]
    UnknownLayout {
        /// The path.
        path: PathBuf,
    },
}

type Result<T> = std::result::Result<T, PointsError>;

/// Reads a labelled point cloud from any layout in the module docs.
pub fn read_points(path: &Path) -> Result<LabelledPoints> {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let points = if path.is_dir() && path.join("coord.npy").is_file() {
        read_pointcept(path)?
    } else if name.ends_with("_vert_all.npy") || name.ends_with("_sem_label_all.npy") {
        read_scannet_npy(path)?
    } else if name.to_ascii_lowercase().ends_with(".ply") {
        read_ply(path)?
    } else {
        return Err(PointsError::UnknownLayout { path: path.into() });
    };
    if points.positions_m.is_empty() {
        return Err(PointsError::Empty { path: path.into() });
    }
    Ok(points)
}

fn read_scannet_npy(path: &Path) -> Result<LabelledPoints> {
    let name = path.to_string_lossy();
    let stem = name
        .strip_suffix("_vert_all.npy")
        .or_else(|| name.strip_suffix("_sem_label_all.npy"))
        .unwrap_or(&name)
        .to_string();
    let vert_path = PathBuf::from(format!("{stem}_vert_all.npy"));
    let label_path = PathBuf::from(format!("{stem}_sem_label_all.npy"));
    let verts = read_matrix_f32(&vert_path, 6)?;
    check_finite_rows(&vert_path, &verts, 6, 3)?;
    let labels = read_labels(&label_path)?;
    let n = verts.len() / 6;
    check_len(&label_path, labels.len(), n)?;
    let mut points = LabelledPoints {
        labels: label_ids(&label_path, &labels)?,
        ..Default::default()
    };
    for row in verts.chunks_exact(6) {
        points.positions_m.push([row[0], row[1], row[2]]);
        points
            .colours
            .push([to_u8(row[3]), to_u8(row[4]), to_u8(row[5])]);
    }
    Ok(points)
}

fn read_pointcept(dir: &Path) -> Result<LabelledPoints> {
    let coord_path = dir.join("coord.npy");
    let coord = read_matrix_f32(&coord_path, 3)?;
    check_finite_rows(&coord_path, &coord, 3, 3)?;
    let n = coord.len() / 3;
    let colour_path = dir.join("color.npy");
    let colour = read_matrix_f32(&colour_path, 3)?;
    check_len(&colour_path, colour.len() / 3, n)?;
    let normal_path = dir.join("normal.npy");
    let normals = if normal_path.is_file() {
        let v = read_matrix_f32(&normal_path, 3)?;
        check_len(&normal_path, v.len() / 3, n)?;
        Some(v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
    } else {
        None
    };
    let seg_path = dir.join("segment20.npy");
    let segments = read_labels(&seg_path)?;
    check_len(&seg_path, segments.len(), n)?;
    let labels = segments
        .iter()
        .enumerate()
        .map(|(row, &s)| match usize::try_from(s) {
            Err(_) => Ok(0),
            Ok(i) => SCANNET20_NYU40.get(i).copied().ok_or(PointsError::Label {
                path: seg_path.clone(),
                row,
                value: s as f64,
                reason: "is not a segment20 index (0..=19, negative = ignore)",
            }),
        })
        .collect::<Result<Vec<u32>>>()?;
    Ok(LabelledPoints {
        positions_m: coord.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        colours: colour
            .chunks_exact(3)
            .map(|c| [to_u8(c[0]), to_u8(c[1]), to_u8(c[2])])
            .collect(),
        normals,
        labels,
    })
}

/// Label ids of integer `values` read from `path`: negative ones (ignore markers) are 0, one
/// beyond u32 is a `Label` error at its row.
pub(crate) fn label_ids(path: &Path, values: &[i64]) -> Result<Vec<u32>> {
    values
        .iter()
        .enumerate()
        .map(|(row, &v)| {
            if v < 0 {
                return Ok(0);
            }
            u32::try_from(v).map_err(|_| PointsError::Label {
                path: path.into(),
                row,
                value: v as f64,
                reason: "does not fit u32",
            })
        })
        .collect()
}

/// The label id of a PLY `label` property at `row`: a finite integer (any PLY type), negative
/// ones (ignore markers) 0, within u32.
fn ply_label_id(path: &Path, row: usize, value: f64) -> Result<u32> {
    let error = |reason| PointsError::Label {
        path: path.into(),
        row,
        value,
        reason,
    };
    if !value.is_finite() || value.fract() != 0.0 {
        return Err(error("is not an integer"));
    }
    if value < 0.0 {
        return Ok(0);
    }
    if value > f64::from(u32::MAX) {
        return Err(error("does not fit u32"));
    }
    Ok(value as u32)
}

/// `NonFiniteCoordinate` for the first non-finite value among the first `coords` of each
/// `cols`-wide row of `values`.
fn check_finite_rows(path: &Path, values: &[f32], cols: usize, coords: usize) -> Result<()> {
    for (row, v) in values.chunks_exact(cols).enumerate() {
        if let Some(&value) = v[..coords].iter().find(|x| !x.is_finite()) {
            return Err(PointsError::NonFiniteCoordinate {
                path: path.into(),
                row,
                value,
            });
        }
    }
    Ok(())
}

fn to_u8(v: f32) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

fn check_len(path: &Path, found: usize, expected: usize) -> Result<()> {
    if found != expected {
        return Err(PointsError::Shape {
            path: path.into(),
            expected: format!("{expected} rows to match the coordinates"),
            found: vec![found as u64],
        });
    }
    Ok(())
}

fn open_npy(path: &Path) -> Result<NpyFile<std::io::Cursor<Vec<u8>>>> {
    let bytes = std::fs::read(path).map_err(|source| PointsError::Io {
        path: path.into(),
        source,
    })?;
    let data_offset = npy_data_offset(path, &bytes)?;
    let data_len = (bytes.len() - data_offset) as u64;
    let npy = NpyFile::new(std::io::Cursor::new(bytes)).map_err(|e| npy_error(path, e))?;
    // npyz sizes its output from the shape: a shape the file cannot hold is refused first.
    let needed = npy.dtype().num_bytes().and_then(|size| {
        let n = npy.shape().iter().try_fold(1u64, |n, &d| n.checked_mul(d));
        n.and_then(|n| n.checked_mul(size as u64))
    });
    match needed {
        Some(needed) if needed <= data_len => Ok(npy),
        _ => Err(npy_error(
            path,
            format!(
                "shape {:?} of {} needs more than the {data_len} data bytes in the file",
                npy.shape(),
                type_str(&npy.dtype())
            ),
        )),
    }
}

/// Offset of the data after an npy header, checked against the file: npyz allocates the header
/// length the file states before reading it, so a length past the end (up to 4 GiB in versions
/// 2 and 3) is refused here. Files that are not npy at all are left to npyz's own errors.
fn npy_data_offset(path: &Path, bytes: &[u8]) -> Result<usize> {
    if bytes.len() < 8 || !bytes.starts_with(b"\x93NUMPY") {
        return Ok(bytes.len().min(8));
    }
    let field = if bytes[6] == 1 { 2 } else { 4 };
    let Some(len_bytes) = bytes.get(8..8 + field) else {
        return Err(npy_error(path, "header length cut short"));
    };
    let header_len = len_bytes
        .iter()
        .rev()
        .fold(0usize, |n, &b| (n << 8) | usize::from(b));
    let end = 8 + field + header_len;
    if end > bytes.len() {
        let message = format!(
            "header of {header_len} bytes runs past the end of the {}-byte file",
            bytes.len()
        );
        return Err(npy_error(path, message));
    }
    Ok(end)
}

fn npy_error(path: &Path, e: impl std::fmt::Display) -> PointsError {
    PointsError::Npy {
        path: path.into(),
        message: e.to_string(),
    }
}

fn type_str(dtype: &DType) -> String {
    match dtype {
        DType::Plain(t) => t.to_string(),
        other => format!("{other:?}"),
    }
}

/// Reads an (N, cols) float array (float32 or float64, or an integer type for colours) in C order.
fn read_matrix_f32(path: &Path, cols: usize) -> Result<Vec<f32>> {
    let npy = open_npy(path)?;
    let shape = npy.shape().to_vec();
    if shape.len() != 2 || shape[1] != cols as u64 {
        return Err(PointsError::Shape {
            path: path.into(),
            expected: format!("(N, {cols})"),
            found: shape,
        });
    }
    let order = npy.order();
    let dtype = type_str(&npy.dtype());
    let kind = &dtype[1..];
    let values: Vec<f32> = match kind {
        "f4" => npy.into_vec::<f32>().map_err(|e| npy_error(path, e))?,
        "f8" => npy
            .into_vec::<f64>()
            .map_err(|e| npy_error(path, e))?
            .into_iter()
            .map(|v| v as f32)
            .collect(),
        "u1" => npy
            .into_vec::<u8>()
            .map_err(|e| npy_error(path, e))?
            .into_iter()
            .map(f32::from)
            .collect(),
        _ => {
            return Err(PointsError::Dtype {
                path: path.into(),
                expected: "float32, float64 or uint8",
                found: dtype,
            })
        }
    };
    Ok(to_c_order(values, shape[0] as usize, cols, order))
}

/// Reads an (N,) integer label array of any integer width (ids are checked by `label_ids`).
pub(crate) fn read_labels(path: &Path) -> Result<Vec<i64>> {
    let npy = open_npy(path)?;
    let shape = npy.shape().to_vec();
    if shape.len() != 1 {
        return Err(PointsError::Shape {
            path: path.into(),
            expected: "(N,)".into(),
            found: shape,
        });
    }
    let dtype = type_str(&npy.dtype());
    let err = |e| npy_error(path, e);
    let values = match &dtype[1..] {
        "u1" => npy
            .into_vec::<u8>()
            .map_err(err)?
            .into_iter()
            .map(i64::from)
            .collect(),
        "u2" => npy
            .into_vec::<u16>()
            .map_err(err)?
            .into_iter()
            .map(i64::from)
            .collect(),
        "u4" => npy
            .into_vec::<u32>()
            .map_err(err)?
            .into_iter()
            .map(i64::from)
            .collect(),
        "i1" => npy
            .into_vec::<i8>()
            .map_err(err)?
            .into_iter()
            .map(i64::from)
            .collect(),
        "i2" => npy
            .into_vec::<i16>()
            .map_err(err)?
            .into_iter()
            .map(i64::from)
            .collect(),
        "i4" => npy
            .into_vec::<i32>()
            .map_err(err)?
            .into_iter()
            .map(i64::from)
            .collect(),
        "i8" => npy.into_vec::<i64>().map_err(err)?,
        // Beyond i64::MAX is beyond u32 too: kept saturated so `label_ids` names its row.
        "u8" => npy
            .into_vec::<u64>()
            .map_err(err)?
            .into_iter()
            .map(|v| i64::try_from(v).unwrap_or(i64::MAX))
            .collect(),
        _ => {
            return Err(PointsError::Dtype {
                path: path.into(),
                expected: "an integer type",
                found: dtype,
            })
        }
    };
    Ok(values)
}

fn to_c_order(values: Vec<f32>, rows: usize, cols: usize, order: Order) -> Vec<f32> {
    match order {
        Order::C => values,
        Order::Fortran => (0..rows * cols)
            .map(|i| values[(i % cols) * rows + i / cols])
            .collect(),
    }
}

fn read_ply(path: &Path) -> Result<LabelledPoints> {
    let file = std::fs::File::open(path).map_err(|source| PointsError::Io {
        path: path.into(),
        source,
    })?;
    let mut reader = std::io::BufReader::new(file);
    let ply = Parser::<DefaultElement>::new()
        .read_ply(&mut reader)
        .map_err(|e| PointsError::Ply {
            path: path.into(),
            message: e.to_string(),
        })?;
    let vertices = ply
        .payload
        .get("vertex")
        .ok_or(PointsError::MissingProperty {
            path: path.into(),
            property: "vertex",
        })?;
    let get = |v: &DefaultElement, name: &'static str| {
        v.get(name)
            .and_then(property_f64)
            .ok_or(PointsError::MissingProperty {
                path: path.into(),
                property: name,
            })
    };
    let has = |name: &str| vertices.first().is_some_and(|v| v.contains_key(name));
    let (has_rgb, has_normal) = (has("red"), has("nx"));
    let mut points = LabelledPoints::default();
    let mut normals = Vec::new();
    for (row, v) in vertices.iter().enumerate() {
        let position = [
            get(v, "x")? as f32,
            get(v, "y")? as f32,
            get(v, "z")? as f32,
        ];
        check_finite_rows(path, &position, 3, 3).map_err(|e| match e {
            PointsError::NonFiniteCoordinate { path, value, .. } => {
                PointsError::NonFiniteCoordinate { path, row, value }
            }
            other => other,
        })?;
        points.positions_m.push(position);
        points
            .labels
            .push(ply_label_id(path, row, get(v, "label")?)?);
        points.colours.push(if has_rgb {
            [
                get(v, "red")? as u8,
                get(v, "green")? as u8,
                get(v, "blue")? as u8,
            ]
        } else {
            [0; 3]
        });
        if has_normal {
            normals.push([
                get(v, "nx")? as f32,
                get(v, "ny")? as f32,
                get(v, "nz")? as f32,
            ]);
        }
    }
    points.normals = has_normal.then_some(normals);
    Ok(points)
}

fn property_f64(p: &Property) -> Option<f64> {
    Some(match *p {
        Property::Char(v) => v as f64,
        Property::UChar(v) => v as f64,
        Property::Short(v) => v as f64,
        Property::UShort(v) => v as f64,
        Property::Int(v) => v as f64,
        Property::UInt(v) => v as f64,
        Property::Float(v) => v as f64,
        Property::Double(v) => v,
        _ => return None,
    })
}

/// Writes labelled points as binary little-endian PLY: `float x y z`, `float nx ny nz` when
/// normals exist, `uchar red green blue`, `int label` (Open3D drops ushort/uint labels).
pub fn write_points_ply(path: &Path, points: &LabelledPoints) -> Result<()> {
    let io = |source| PointsError::Io {
        path: path.into(),
        source,
    };
    let file = std::fs::File::create(path).map_err(io)?;
    let mut w = std::io::BufWriter::new(file);
    let normals = points.normals.as_deref();
    let mut header = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\n",
        points.positions_m.len()
    );
    if normals.is_some() {
        header.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    header.push_str(
        "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty int label\nend_header\n",
    );
    w.write_all(header.as_bytes()).map_err(io)?;
    for i in 0..points.positions_m.len() {
        let mut row = Vec::with_capacity(40);
        for c in points.positions_m[i] {
            row.extend_from_slice(&c.to_le_bytes());
        }
        if let Some(n) = normals {
            for c in n.get(i).copied().unwrap_or([0.0; 3]) {
                row.extend_from_slice(&c.to_le_bytes());
            }
        }
        row.extend_from_slice(&points.colours.get(i).copied().unwrap_or([0; 3]));
        let label = points.labels.get(i).copied().unwrap_or(0) as i32;
        row.extend_from_slice(&label.to_le_bytes());
        w.write_all(&row).map_err(io)?;
    }
    w.flush().map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A minimal .npy writer for test fixtures (version 1.0 header, padded to 64 bytes).
    fn write_npy(path: &Path, descr: &str, fortran: bool, shape: &str, data: &[u8]) {
        let mut header = format!(
            "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape}, }}",
            if fortran { "True" } else { "False" }
        );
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

    fn f32_bytes(v: &[f32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    /// Found by the fuzz harness: npyz allocated a header length or a shape's data the file
    /// does not hold (662 MB from a 1 KB file) before reading it. Both are typed errors now.
    #[test]
    fn npy_sizes_beyond_the_file_are_refused_before_allocation() {
        let dir = tempfile::tempdir().unwrap();
        let coord = dir.path().join("coord.npy");
        // Version 2: a 4-byte header length, here 0x2779_5a76 bytes claimed by a 30-byte file.
        let mut bytes = b"\x93NUMPY\x02\x00".to_vec();
        bytes.extend_from_slice(&0x2779_5a76u32.to_le_bytes());
        bytes.extend_from_slice(b"{'descr': '<f4', }\n");
        std::fs::write(&coord, &bytes).unwrap();
        let err = read_points(dir.path()).unwrap_err();
        assert!(
            matches!(&err, PointsError::Npy { message, .. } if message.contains("header of")),
            "{err}"
        );
        // A shape of 2^40 points on 12 bytes of data.
        write_npy(
            &coord,
            "<f4",
            false,
            "(1099511627776, 3)",
            &f32_bytes(&[0.0; 3]),
        );
        let err = read_points(dir.path()).unwrap_err();
        assert!(
            matches!(&err, PointsError::Npy { message, .. } if message.contains("needs more")),
            "{err}"
        );
        let labels = dir.path().join("x_sem_label_all.npy");
        write_npy(&labels, "<u4", false, "(4611686018427387904,)", &[0; 4]);
        assert!(matches!(
            crate::eval::label_files::read_label_npy(&labels),
            Err(crate::eval::EvalError::Points(PointsError::Npy { .. }))
        ));
    }

    #[test]
    fn reads_the_scannet_npy_fixture() {
        let Some(data) = crate::shared_data_dir() else {
            eprintln!("skipped: ../shared/data not found");
            return;
        };
        let path = data.join("scannet-scene0000/scene0000_00_vert_all.npy");
        let p = read_points(&path).unwrap();
        assert_eq!(p.positions_m.len(), 81_369);
        assert_eq!(p.labels.len(), 81_369);
        assert!(p.labels.iter().all(|&l| l <= 40));
        // Walls (1) and floors (2) dominate a room scan.
        let walls = p.labels.iter().filter(|&&l| l == 1).count();
        let floors = p.labels.iter().filter(|&&l| l == 2).count();
        assert!(
            walls > 5_000 && floors > 5_000,
            "walls {walls} floors {floors}"
        );
    }

    #[test]
    fn pointcept_fortran_order_matches_c_order() {
        let dir = tempfile::tempdir().unwrap();
        // Two points (0,1,2) and (10,11,12), stored column-major.
        let fortran = [0.0f32, 10.0, 1.0, 11.0, 2.0, 12.0];
        write_npy(
            &dir.path().join("coord.npy"),
            "<f4",
            true,
            "(2, 3)",
            &f32_bytes(&fortran),
        );
        write_npy(
            &dir.path().join("color.npy"),
            "|u1",
            false,
            "(2, 3)",
            &[1, 2, 3, 4, 5, 6],
        );
        let seg: Vec<u8> = [0i64, -1].iter().flat_map(|v| v.to_le_bytes()).collect();
        write_npy(
            &dir.path().join("segment20.npy"),
            "<i8",
            false,
            "(2,)",
            &seg,
        );
        let p = read_points(dir.path()).unwrap();
        assert_eq!(p.positions_m, vec![[0.0, 1.0, 2.0], [10.0, 11.0, 12.0]]);
        assert_eq!(p.colours, vec![[1, 2, 3], [4, 5, 6]]);
        assert_eq!(p.labels, vec![1, 0]); // index 0 = wall (NYU40 1); -1 = ignored
    }

    #[test]
    fn ply_round_trip_keeps_every_field() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gt.ply");
        let points = LabelledPoints {
            positions_m: vec![[0.5, -1.25, 3.0], [1.0, 2.0, 3.0]],
            colours: vec![[10, 20, 30], [255, 0, 7]],
            normals: Some(vec![[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
            labels: vec![5, 39],
        };
        write_points_ply(&path, &points).unwrap();
        assert_eq!(read_points(&path).unwrap(), points);
    }

    fn i64_bytes(v: &[i64]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    /// `(path, row, value)` of a `Label` error.
    fn label_error(r: Result<LabelledPoints>) -> (PathBuf, usize, f64) {
        match r {
            Err(PointsError::Label {
                path, row, value, ..
            }) => (path, row, value),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn labels_that_are_not_ids_are_errors_naming_file_and_row() {
        let dir = tempfile::tempdir().unwrap();
        let (verts, labels) = (
            dir.path().join("s_vert_all.npy"),
            dir.path().join("s_sem_label_all.npy"),
        );
        write_npy(&verts, "<f4", false, "(3, 6)", &f32_bytes(&[1.0; 18]));
        // int64 2^32 + 5 must not wrap to 5.
        let big = (1i64 << 32) + 5;
        write_npy(&labels, "<i8", false, "(3,)", &i64_bytes(&[3, 7, big]));
        assert_eq!(
            label_error(read_points(&verts)),
            (labels.clone(), 2, big as f64)
        );
        let huge: Vec<u8> = [1u64, u64::MAX, 2]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        write_npy(&labels, "<u8", false, "(3,)", &huge);
        assert_eq!(label_error(read_points(&verts)).1, 1);
        // Negative ids are ignore markers, unannotated.
        write_npy(&labels, "<i8", false, "(3,)", &i64_bytes(&[-1, -100, 40]));
        assert_eq!(read_points(&verts).unwrap().labels, [0, 0, 40]);
        let err = crate::eval::label_files::read_label_npy(&labels).unwrap();
        assert_eq!(err, [0, 0, 40]);
        write_npy(&labels, "<i8", false, "(3,)", &i64_bytes(&[1, big, 2]));
        assert!(crate::eval::label_files::read_label_npy(&labels).is_err());

        // PLY: a float label must be an integer; 3.0 is 3, 3.7 is an error.
        let ply = dir.path().join("gt.ply");
        let write_ply = |labels: [&str; 2]| {
            let header = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\n\
                          property float y\nproperty float z\nproperty double label\nend_header\n";
            let body = format!("0 0 0 {}\n1 1 1 {}\n", labels[0], labels[1]);
            std::fs::write(&ply, format!("{header}{body}")).unwrap();
        };
        write_ply(["3.0", "-1"]);
        assert_eq!(read_points(&ply).unwrap().labels, [3, 0]);
        for (bad, value) in [("3.7", 3.7), ("4294967301", 4294967301.0)] {
            write_ply(["5", bad]);
            assert_eq!(label_error(read_points(&ply)), (ply.clone(), 1, value));
        }
        write_ply(["1e400", "5"]); // infinite as f64
        assert_eq!(label_error(read_points(&ply)).1, 0);

        // Pointcept: a segment20 index past 19.
        let d = dir.path();
        write_npy(
            &d.join("coord.npy"),
            "<f4",
            false,
            "(2, 3)",
            &f32_bytes(&[0.0; 6]),
        );
        write_npy(&d.join("color.npy"), "|u1", false, "(2, 3)", &[0; 6]);
        write_npy(
            &d.join("segment20.npy"),
            "<i8",
            false,
            "(2,)",
            &i64_bytes(&[19, 20]),
        );
        let (path, row, value) = label_error(read_points(d));
        assert_eq!((path, row, value), (d.join("segment20.npy"), 1, 20.0));
    }

    #[test]
    fn non_finite_coordinates_are_errors_naming_file_and_row() {
        let dir = tempfile::tempdir().unwrap();
        let (verts, labels) = (
            dir.path().join("s_vert_all.npy"),
            dir.path().join("s_sem_label_all.npy"),
        );
        write_npy(&labels, "<i8", false, "(2,)", &i64_bytes(&[1, 2]));
        let mut v = [0.0f32; 12];
        v[7] = f32::NAN;
        write_npy(&verts, "<f4", false, "(2, 6)", &f32_bytes(&v));
        match read_points(&verts) {
            Err(PointsError::NonFiniteCoordinate {
                path,
                row: 1,
                value,
            }) => {
                assert_eq!(path, verts);
                assert!(value.is_nan());
            }
            other => panic!("{other:?}"),
        }
        // A colour that is NaN is not a coordinate: it clamps like any colour.
        let mut v = [0.0f32; 12];
        v[4] = f32::NAN;
        write_npy(&verts, "<f4", false, "(2, 6)", &f32_bytes(&v));
        read_points(&verts).unwrap();
        // float64 1e39 does not fit f32.
        let f64s: Vec<u8> = [0.0f64, 0.0, 1e39, 0.0, 0.0, 0.0]
            .iter()
            .chain(&[0.0; 6])
            .flat_map(|x| x.to_le_bytes())
            .collect();
        write_npy(&verts, "<f8", false, "(2, 6)", &f64s);
        assert!(matches!(
            read_points(&verts),
            Err(PointsError::NonFiniteCoordinate { row: 0, .. })
        ));
        let ply = dir.path().join("gt.ply");
        std::fs::write(
            &ply,
            "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
             property float z\nproperty int label\nend_header\n0 0 0 1\n0 1e39 0 1\n",
        )
        .unwrap();
        match read_points(&ply) {
            Err(e @ PointsError::NonFiniteCoordinate { row: 1, .. }) => {
                assert!(e.to_string().contains("row 1"), "{e}")
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn bad_inputs_give_typed_errors() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        // Wrong dtype for coordinates.
        write_npy(&d.join("coord.npy"), "<i4", false, "(1, 3)", &[0; 12]);
        write_npy(&d.join("color.npy"), "|u1", false, "(1, 3)", &[0; 3]);
        write_npy(&d.join("segment20.npy"), "<i4", false, "(1,)", &[0; 4]);
        assert!(matches!(read_points(d), Err(PointsError::Dtype { .. })));
        // Wrong shape.
        write_npy(&d.join("coord.npy"), "<f4", false, "(1, 2)", &[0; 8]);
        assert!(matches!(read_points(d), Err(PointsError::Shape { .. })));
        // Empty scan.
        write_npy(&d.join("coord.npy"), "<f4", false, "(0, 3)", &[]);
        write_npy(&d.join("color.npy"), "|u1", false, "(0, 3)", &[]);
        write_npy(&d.join("segment20.npy"), "<i4", false, "(0,)", &[]);
        assert!(matches!(read_points(d), Err(PointsError::Empty { .. })));
        // PLY without a label property.
        let ply = d.join("nolabel.ply");
        std::fs::write(
            &ply,
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
             property float z\nend_header\n0 0 0\n",
        )
        .unwrap();
        assert!(matches!(
            read_points(&ply),
            Err(PointsError::MissingProperty {
                property: "label",
                ..
            })
        ));
        // Garbage npy.
        std::fs::write(d.join("x_vert_all.npy"), b"not numpy").unwrap();
        assert!(matches!(
            read_points(&d.join("x_vert_all.npy")),
            Err(PointsError::Npy { .. })
        ));
        assert!(matches!(
            read_points(&d.join("file.xyz")),
            Err(PointsError::UnknownLayout { .. })
        ));
    }
}
