//! RGB-D dataset readers behind one [`Sequence`] interface.
//!
//! [`open`] detects the layout (or takes it from the caller) and returns a boxed sequence;
//! [`Sequence::read_frame`] decodes one frame into reusable [`FrameBuffers`], whose
//! [`FrameBuffers::frame`] is the core `Frame` the integrator takes:
//!
//! ```no_run
//! use svseg_runtime::dataset::{open, FrameBuffers};
//! let mut sequence = open("scene".as_ref(), None)?;
//! let mut buffers = FrameBuffers::new();
//! for i in 0..sequence.len() {
//!     sequence.read_frame(i, &mut buffers)?;
//!     let frame = buffers.frame(sequence.intrinsics(), sequence.depth_unit_m());
//!     # let _ = frame;
//! }
//! # Ok::<(), svseg_runtime::dataset::DatasetError>(())
//! ```
//!
//! Layouts: ScanNet exported frames and `.sens` files, 7-Scenes, ICL-NUIM (Open3D layout) and
//! TUM RGB-D. Colour is registered to the depth grid when the two differ. A stream without
//! poses opens too ([`Sequence::has_poses`]): its frames read with the identity pose.

// Frames and units in names (`T_W_C`, `p_C`), as in svseg-core.
#![allow(non_snake_case)]

mod buffers;
mod decode;
mod error;
mod icl;
mod labels;
mod plain_png;
mod pose;
mod register;
mod scannet_export;
mod sens;
mod sens_io;
mod seven_scenes;
pub(crate) mod tum;

#[cfg(test)]
pub(crate) mod test_support;

pub use buffers::FrameBuffers;
pub(crate) use decode::{decode_png_confidence, decode_png_labels, read_file_into};
pub use error::DatasetError;
pub use icl::IclNuim;
pub use labels::LabelMapping;
pub(crate) use plain_png::PngScratch;
pub use register::{register_colour, ColourCalibration};
pub use scannet_export::ScanNetExport;
pub use sens::ScanNetSens;
pub use seven_scenes::SevenScenes;
pub use svseg_core::camera::{MAX_TRANSLATION_M, ORTHONORMAL_TOLERANCE};
pub use tum::Tum;

use std::path::{Path, PathBuf};
use svseg_core::Intrinsics;

/// Most pixels an image (and so a stream) may have: 8192 × 8192, a 128 MiB depth frame, far
/// above any RGB-D camera. Every image header and every stream's size is checked against it
/// before a pixel buffer is allocated, so a small file cannot claim gigabytes.
pub const MAX_IMAGE_PIXELS: usize = 1 << 26;

/// Supported dataset layouts. The `clap` names (`scannet`, `sens`, `7scenes`, `icl`, `tum`) let
/// a command take `--format` to override detection.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum Format {
    /// ScanNet frames exported by SensReader: `color/`, `depth/`, `intrinsic/`, optional `pose/`.
    #[value(name = "scannet")]
    ScanNetExport,
    /// A ScanNet `.sens` file (version 4).
    #[value(name = "sens")]
    ScanNetSens,
    /// 7-Scenes: `frame-NNNNNN.{color.jpg,depth.png}`, optional `.pose.txt` and
    /// `camera-intrinsics.txt`.
    #[value(name = "7scenes")]
    SevenScenes,
    /// ICL-NUIM as shipped by Open3D: `color/`, `depth/`, camera json, optional `trajectory.log`.
    #[value(name = "icl")]
    IclNuim,
    /// TUM RGB-D: `rgb.txt`, `depth.txt`, optional `groundtruth.txt`.
    #[value(name = "tum")]
    Tum,
}

impl std::fmt::Display for Format {
    /// The `--format` name.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        use clap::ValueEnum;
        match self.to_possible_value() {
            Some(value) => f.write_str(value.get_name()),
            None => write!(f, "{self:?}"),
        }
    }
}

/// A finite RGB-D sequence with random access to its frames.
pub trait Sequence {
    /// The layout this sequence was read as.
    fn format(&self) -> Format;
    /// Number of frames.
    fn len(&self) -> usize;
    /// True when the sequence has no frames (readers refuse to open such sequences).
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Intrinsics of the depth image (colour is registered to it).
    fn intrinsics(&self) -> Intrinsics;
    /// Metres per depth unit.
    fn depth_unit_m(&self) -> f32;
    /// True when the stream brings camera poses, decided when it is opened (each reader says
    /// how). Without, every frame reads with the identity pose and the camera must be tracked.
    fn has_poses(&self) -> bool;
    /// Decodes frame `index` into `out`: depth, colour on the depth grid, pose (the identity
    /// when the sequence has no poses) and the label images the sequence has (the others set
    /// to `None`). Errors name the file; after an error the contents of `out` are unspecified.
    fn read_frame(&mut self, index: usize, out: &mut FrameBuffers) -> Result<(), DatasetError>;
}

/// Opens the dataset at `path` as `format`, or as the detected format when `None`.
pub fn open(path: &Path, format: Option<Format>) -> Result<Box<dyn Sequence>, DatasetError> {
    let format = match format {
        Some(f) => f,
        None => detect_format(path)?,
    };
    Ok(match format {
        Format::ScanNetExport => Box::new(ScanNetExport::open(path)?),
        Format::ScanNetSens => Box::new(ScanNetSens::open(path)?),
        Format::SevenScenes => Box::new(SevenScenes::open(path)?),
        Format::IclNuim => Box::new(IclNuim::open(path)?),
        Format::Tum => Box::new(Tum::open(path)?),
    })
}

/// Recognises the layout from the files present: a `.sens` file, or a folder holding each
/// layout's signature files. Pose files are not among them, so a stream without poses is
/// recognised too.
pub fn detect_format(path: &Path) -> Result<Format, DatasetError> {
    let has = |name: &str| path.join(name).exists();
    let icl_camera = has("trajectory.log") || has("camera_primesense.json");
    if path.is_file() && path.extension().is_some_and(|e| e == "sens") {
        Ok(Format::ScanNetSens)
    } else if has("intrinsic/intrinsic_depth.txt") && has("depth") {
        Ok(Format::ScanNetExport)
    } else if has("camera-intrinsics.txt") || has("frame-000000.depth.png") {
        Ok(Format::SevenScenes)
    } else if icl_camera && has("color") && has("depth") {
        Ok(Format::IclNuim)
    } else if has("rgb.txt") && has("depth.txt") {
        Ok(Format::Tum)
    } else {
        Err(DatasetError::UnknownFormat {
            path: path.to_path_buf(),
        })
    }
}

/// Error for a frame index past the end.
fn check_index(path: &Path, index: usize, len: usize) -> Result<(), DatasetError> {
    if index >= len {
        return Err(DatasetError::FrameIndex {
            path: path.to_path_buf(),
            index,
            len,
        });
    }
    Ok(())
}

/// A file path rebuilt in place, `<root>/<name>`, for each file a reader opens: kept by the
/// reader, so naming a frame's files allocates nothing once the buffers have grown.
#[derive(Debug, Clone, Default)]
pub(crate) struct FilePath {
    path: PathBuf,
    name: String,
}

impl FilePath {
    /// `root.join(name)`, with `name` formatted into the kept buffers.
    pub(crate) fn join(&mut self, root: &Path, name: std::fmt::Arguments<'_>) -> &Path {
        self.name.clear();
        // Writing to a `String` fails only if a formatted value's `Display` does; the readers
        // format numbers and strings.
        let _ = std::fmt::Write::write_fmt(&mut self.name, name);
        self.path.as_mut_os_string().clear();
        self.path.push(root);
        self.path.push(&self.name);
        &self.path
    }
}

/// Numbers `n` of the files `<prefix><n><suffix>` in `dir` (digits only, any padding), sorted;
/// `Empty` when there is none.
fn numbered_files(dir: &Path, prefix: &str, suffix: &str) -> Result<Vec<u64>, DatasetError> {
    let numbers = file_numbers(dir, prefix, suffix)?;
    if numbers.is_empty() {
        return Err(DatasetError::Empty {
            path: dir.to_path_buf(),
        });
    }
    Ok(numbers)
}

/// [`numbered_files`], empty when there is none.
fn file_numbers(dir: &Path, prefix: &str, suffix: &str) -> Result<Vec<u64>, DatasetError> {
    let entries = std::fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))?;
    let mut numbers = Vec::new();
    for entry in entries {
        let name = entry.map_err(|e| DatasetError::io(dir, e))?.file_name();
        let Some(name) = name.to_str() else { continue };
        let digits = name
            .strip_prefix(prefix)
            .and_then(|rest| rest.strip_suffix(suffix));
        if let Some(n) = digits
            .filter(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()))
            .and_then(|d| d.parse().ok())
        {
            numbers.push(n);
        }
    }
    numbers.sort_unstable();
    Ok(numbers)
}

/// Intrinsics from the top-left 3x3 of a (3x3 or 4x4) row-major camera matrix.
fn intrinsics_from_matrix(k: &[f64], row_len: usize, width: u32, height: u32) -> Intrinsics {
    let at = |r: usize, c: usize| k.get(r * row_len + c).copied().unwrap_or(f64::NAN) as f32;
    Intrinsics {
        fx: at(0, 0),
        fy: at(1, 1),
        cx: at(0, 2),
        cy: at(1, 2),
        width,
        height,
    }
}

/// Accepted focal lengths (fx and fy), in image widths: 0.1 w is a 157° field of view, 20 w a
/// 3° one; anything outside is a corrupt or mis-scaled calibration, not a camera.
pub const FOCAL_RANGE_WIDTHS: (f32, f32) = (0.1, 20.0);

/// Checks intrinsics read from `path`: the core's rules (finite, positive, non-empty), the
/// image size against [`MAX_IMAGE_PIXELS`], the principal point within the image
/// (`0 ≤ cx ≤ width`, `0 ≤ cy ≤ height`) and the focal lengths within
/// [`FOCAL_RANGE_WIDTHS`] of the width. Garbage intrinsics would otherwise run silently and
/// fuse nothing.
fn validate_intrinsics(path: &Path, k: &Intrinsics) -> Result<(), DatasetError> {
    let implausible = |reason| DatasetError::ImplausibleIntrinsics {
        path: path.to_path_buf(),
        intrinsics: *k,
        reason,
    };
    k.validate()
        .map_err(|_| implausible("not finite, or a focal length or the size is not positive"))?;
    check_pixel_cap(path, (k.width, k.height))?;
    let (w, h) = (k.width as f32, k.height as f32);
    if !((0.0..=w).contains(&k.cx) && (0.0..=h).contains(&k.cy)) {
        return Err(implausible("principal point outside the image"));
    }
    let (min, max) = (FOCAL_RANGE_WIDTHS.0 * w, FOCAL_RANGE_WIDTHS.1 * w);
    if !((min..=max).contains(&k.fx) && (min..=max).contains(&k.fy)) {
        return Err(implausible("focal length outside 0.1..20 image widths"));
    }
    Ok(())
}

/// `ImageTooLarge` when `(width, height)` has more than [`MAX_IMAGE_PIXELS`] pixels.
fn check_pixel_cap(path: &Path, (width, height): (u32, u32)) -> Result<(), DatasetError> {
    if width as usize * height as usize > MAX_IMAGE_PIXELS {
        return Err(DatasetError::ImageTooLarge {
            path: path.to_path_buf(),
            width,
            height,
            max_pixels: MAX_IMAGE_PIXELS,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_folder_is_unknown_format() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("notes.txt"), "hello").unwrap();
        match open(dir.path(), None) {
            Err(DatasetError::UnknownFormat { path }) => assert_eq!(path, dir.path()),
            Err(other) => panic!("{other}"),
            Ok(_) => panic!("opened an empty folder"),
        }
        let text = detect_format(dir.path()).unwrap_err().to_string();
        assert!(text.contains(&*dir.path().to_string_lossy()), "{text}");
    }

    #[test]
    fn format_names_round_trip() {
        use clap::ValueEnum;
        for format in Format::value_variants() {
            assert_eq!(Format::from_str(&format.to_string(), false), Ok(*format));
        }
        assert_eq!(Format::SevenScenes.to_string(), "7scenes");
        assert!(Format::from_str("kinect", false).is_err());
    }

    #[test]
    fn every_reader_refuses_a_header_claiming_too_many_pixels() {
        use test_support::forged_png16;
        let too_large = |e: &DatasetError, file: &Path| {
            matches!(e, DatasetError::ImageTooLarge { path, width: 40000, height: 40000, .. }
                if path == file)
        };
        let identity = "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
        // ScanNet export: the stream's size comes from the first depth header.
        let export = tempfile::tempdir().unwrap();
        let root = export.path();
        for sub in ["depth", "color", "pose", "intrinsic"] {
            std::fs::create_dir(root.join(sub)).unwrap();
        }
        std::fs::write(root.join("depth/0.png"), forged_png16(40000, 40000)).unwrap();
        std::fs::write(root.join("pose/0.txt"), identity).unwrap();
        let k = "585 0 320 0\n0 585 240 0\n0 0 1 0\n0 0 0 1\n";
        std::fs::write(root.join("intrinsic/intrinsic_depth.txt"), k).unwrap();
        let err = open(root, None).err().unwrap();
        assert!(too_large(&err, &root.join("depth/0.png")), "{err}");

        // 7-Scenes: a fixed 640x480 stream; the frame's header is refused before decoding.
        let seven = tempfile::tempdir().unwrap();
        let depth = seven.path().join("frame-000000.depth.png");
        std::fs::write(&depth, forged_png16(40000, 40000)).unwrap();
        std::fs::write(seven.path().join("frame-000000.pose.txt"), identity).unwrap();
        let mut sequence = open(seven.path(), Some(Format::SevenScenes)).unwrap();
        let err = sequence
            .read_frame(0, &mut FrameBuffers::new())
            .unwrap_err();
        assert!(too_large(&err, &depth), "{err}");

        // ICL-NUIM: the camera json gives the size.
        let icl = tempfile::tempdir().unwrap();
        for sub in ["depth", "color"] {
            std::fs::create_dir(icl.path().join(sub)).unwrap();
            std::fs::write(icl.path().join(sub).join("0.png"), forged_png16(1, 1)).unwrap();
        }
        std::fs::write(
            icl.path().join("trajectory.log"),
            format!("0 0 1\n{identity}"),
        )
        .unwrap();
        let json = icl.path().join("camera_primesense.json");
        let camera = r#"{"width": 40000, "height": 40000,
            "intrinsic_matrix": [525, 0, 0, 0, 525, 0, 20000, 20000, 1]}"#;
        std::fs::write(&json, camera).unwrap();
        let err = open(icl.path(), Some(Format::IclNuim)).err().unwrap();
        assert!(too_large(&err, &json), "{err}");
    }

    #[test]
    fn implausible_intrinsics_are_typed_errors() {
        let p = Path::new("intrinsic_depth.txt");
        let k = |fx: f32, fy: f32, cx: f32, cy: f32| Intrinsics {
            fx,
            fy,
            cx,
            cy,
            width: 640,
            height: 480,
        };
        for good in [
            k(585.0, 585.0, 320.0, 240.0),
            k(64.0, 12800.0, 0.0, 480.0),
            k(12800.0, 64.0, 640.0, 0.0),
        ] {
            validate_intrinsics(p, &good).unwrap();
        }
        for (bad, why) in [
            (k(585.0, 585.0, 1e30, 240.0), "principal point"),
            (k(585.0, 585.0, 320.0, -0.5), "principal point"),
            (k(585.0, 585.0, 641.0, 240.0), "principal point"),
            (k(1e-30, 585.0, 320.0, 240.0), "focal length"),
            (k(585.0, 63.9, 320.0, 240.0), "focal length"),
            (k(12801.0, 585.0, 320.0, 240.0), "focal length"),
            (k(f32::NAN, 585.0, 320.0, 240.0), "not finite"),
        ] {
            match validate_intrinsics(p, &bad) {
                Err(e @ DatasetError::ImplausibleIntrinsics { .. }) => {
                    let text = e.to_string();
                    assert!(
                        text.starts_with("intrinsic_depth.txt") && text.contains(why),
                        "{text}"
                    )
                }
                other => panic!("{bad:?}: {other:?}"),
            }
        }
    }

    #[test]
    fn a_stream_with_bad_intrinsics_does_not_open_and_a_far_pose_skips_its_frame() {
        let Some(src) = test_support::seven_scenes_dir() else {
            return;
        };
        let tmp = tempfile::tempdir().unwrap();
        test_support::copy_seven_scenes(&src, tmp.path(), 3);
        let intrinsics = tmp.path().join("camera-intrinsics.txt");
        std::fs::write(&intrinsics, "585 0 1e30\n0 585 240\n0 0 1\n").unwrap();
        let err = open(tmp.path(), None).err().unwrap();
        assert!(
            matches!(&err, DatasetError::ImplausibleIntrinsics { path, .. } if *path == intrinsics),
            "{err}"
        );
        std::fs::copy(src.join("camera-intrinsics.txt"), &intrinsics).unwrap();
        let pose = tmp.path().join("frame-000001.pose.txt");
        std::fs::write(&pose, "1 0 0 1e39\n0 1 0 0\n0 0 1 0\n0 0 0 1\n").unwrap();
        let mut sequence = open(tmp.path(), None).unwrap();
        let mut buffers = FrameBuffers::new();
        sequence.read_frame(0, &mut buffers).unwrap();
        let err = sequence.read_frame(1, &mut buffers).unwrap_err();
        assert!(
            matches!(&err, DatasetError::PoseOutOfRange { path, .. } if *path == pose),
            "{err}"
        );
        sequence.read_frame(2, &mut buffers).unwrap();
    }

    #[test]
    fn a_kept_file_path_equals_join() {
        let mut path = FilePath::default();
        for root in ["data/scene", "data/scene/", "/abs"] {
            for number in [0u64, 7, 123456] {
                let name = format!("depth/{number}.png");
                let joined = path.join(Path::new(root), format_args!("depth/{number}.png"));
                assert_eq!(joined, Path::new(root).join(name));
            }
        }
    }

    #[test]
    fn numbered_files_ignore_other_names() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["10.png", "2.png", "0.png", "0-conf.png", "x.png", "3.jpg"] {
            std::fs::write(dir.path().join(name), "").unwrap();
        }
        assert_eq!(numbered_files(dir.path(), "", ".png").unwrap(), [0, 2, 10]);
        let none = numbered_files(dir.path(), "frame-", ".png");
        assert!(matches!(none, Err(DatasetError::Empty { .. })));
    }
}
