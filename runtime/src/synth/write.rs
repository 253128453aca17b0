//! Writes a stream in the ScanNet exported-frames layout, so the dataset readers and the
//! evaluator take synthetic streams exactly like real ones: `color/<i>.jpg`, `depth/<i>.png`
//! (16-bit, mm), `pose/<i>.txt` (4x4 camera-to-world), `intrinsic/*.txt`, plus `label-nyu40/<i>.png`
//! (ground truth), `labels2d/<i>.png` and `labels2d/<i>-conf.png` (simulated prediction and
//! confidence), `gt_points.ply` and `stream.json`. Frames are numbered 0, 1, 2, ... unpadded.

use super::segmenter::{Prediction, Profile};
use super::{RenderedFrame, SynthError};
use crate::points::{write_points_ply, LabelledPoints};
use std::path::{Path, PathBuf};
use svseg_core::{Intrinsics, Pose};

type Result<T> = std::result::Result<T, SynthError>;

/// What `stream.json` records about a stream.
#[derive(Debug, Clone, serde::Serialize)]
pub struct StreamInfo {
    /// What was rendered: `procedural` or the scan's path.
    pub source: String,
    /// The seed naming scene, walk and noise.
    pub seed: u64,
    /// The simulated segmenter's profile.
    pub profile: Profile,
    /// Number of frames.
    pub frame_count: usize,
    /// Depth (and colour) intrinsics `[fx, fy, cx, cy]`.
    pub intrinsics: [f32; 4],
    /// Image size `[width, height]`.
    pub image_size: [u32; 2],
    /// The simulated segmenter's 2D mIoU over the 20 ScanNet classes, percent.
    pub miou_2d_percent: f64,
}

/// Writes the frames of one stream into a folder.
pub struct StreamWriter {
    dir: PathBuf,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SynthError + '_ {
    move |source| SynthError::Io {
        path: path.into(),
        source,
    }
}

fn matrix_text(m: &nalgebra::Matrix4<f32>) -> String {
    (0..4)
        .map(|r| format!("{} {} {} {}\n", m[(r, 0)], m[(r, 1)], m[(r, 2)], m[(r, 3)]))
        .collect()
}

impl StreamWriter {
    /// Creates the folder layout and the intrinsics files.
    pub fn create(dir: &Path, intrinsics: &Intrinsics) -> Result<Self> {
        for sub in [
            "color",
            "depth",
            "pose",
            "intrinsic",
            "label-nyu40",
            "labels2d",
        ] {
            let path = dir.join(sub);
            std::fs::create_dir_all(&path).map_err(io(&path))?;
        }
        let mut k = nalgebra::Matrix4::identity();
        k[(0, 0)] = intrinsics.fx;
        k[(1, 1)] = intrinsics.fy;
        k[(0, 2)] = intrinsics.cx;
        k[(1, 2)] = intrinsics.cy;
        let identity = nalgebra::Matrix4::<f32>::identity();
        for (name, m) in [
            ("intrinsic_depth.txt", &k),
            ("intrinsic_color.txt", &k),
            ("extrinsic_depth.txt", &identity),
            ("extrinsic_color.txt", &identity),
        ] {
            let path = dir.join("intrinsic").join(name);
            std::fs::write(&path, matrix_text(m)).map_err(io(&path))?;
        }
        Ok(StreamWriter { dir: dir.into() })
    }

    /// Writes frame `index`: colour, depth, pose, GT labels, prediction and confidence.
    pub fn write_frame(
        &self,
        index: usize,
        frame: &RenderedFrame,
        prediction: &Prediction,
        T_W_C: &Pose,
    ) -> Result<()> {
        let (w, h) = (frame.width, frame.height);
        let colour_path = self.dir.join(format!("color/{index}.jpg"));
        let rgb: Vec<u8> = frame.colour.iter().flatten().copied().collect();
        let encode = |message: String| SynthError::Encode {
            path: colour_path.clone(),
            message,
        };
        let (w16, h16) = (
            u16::try_from(w).map_err(|e| encode(e.to_string()))?,
            u16::try_from(h).map_err(|e| encode(e.to_string()))?,
        );
        jpeg_encoder::Encoder::new_file(&colour_path, 90)
            .map_err(|e| encode(e.to_string()))?
            .encode(&rgb, w16, h16, jpeg_encoder::ColorType::Rgb)
            .map_err(|e| encode(e.to_string()))?;
        let depth_bytes: Vec<u8> = frame
            .depth_mm
            .iter()
            .flat_map(|d| d.to_be_bytes())
            .collect();
        write_png(
            &self.dir.join(format!("depth/{index}.png")),
            w,
            h,
            png::BitDepth::Sixteen,
            &depth_bytes,
        )?;
        write_png(
            &self.dir.join(format!("label-nyu40/{index}.png")),
            w,
            h,
            png::BitDepth::Eight,
            &frame.label,
        )?;
        write_png(
            &self.dir.join(format!("labels2d/{index}.png")),
            w,
            h,
            png::BitDepth::Eight,
            &prediction.label,
        )?;
        write_png(
            &self.dir.join(format!("labels2d/{index}-conf.png")),
            w,
            h,
            png::BitDepth::Eight,
            &prediction.confidence,
        )?;
        let pose_path = self.dir.join(format!("pose/{index}.txt"));
        std::fs::write(&pose_path, matrix_text(&T_W_C.to_homogeneous())).map_err(io(&pose_path))
    }

    /// Writes the ground-truth points.
    pub fn write_gt_points(&self, points: &LabelledPoints) -> Result<()> {
        Ok(write_points_ply(&self.dir.join("gt_points.ply"), points)?)
    }

    /// Writes `stream.json`.
    pub fn finish(&self, info: &StreamInfo) -> Result<()> {
        let path = self.dir.join("stream.json");
        let text = serde_json::to_string_pretty(info).map_err(|e| SynthError::Encode {
            path: path.clone(),
            message: e.to_string(),
        })?;
        std::fs::write(&path, text).map_err(io(&path))
    }
}

/// Writes one grey PNG (`data` big-endian for 16 bits, as PNG stores it).
fn write_png(path: &Path, w: u32, h: u32, depth: png::BitDepth, data: &[u8]) -> Result<()> {
    let file = std::fs::File::create(path).map_err(io(path))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(depth);
    encoder.set_compression(png::Compression::Fast);
    let fail = |e: png::EncodingError| SynthError::Encode {
        path: path.into(),
        message: e.to_string(),
    };
    let mut writer = encoder.write_header().map_err(fail)?;
    writer.write_image_data(data).map_err(fail)?;
    writer.finish().map_err(fail)
}
