//! The per-frame buffers every reader decodes into. They are reused from frame to frame: once
//! grown to the sequence's image sizes, reading a frame does not reallocate them.

use super::decode::{
    decode_colour, decode_png_confidence, decode_png_ids, decode_png_labels, decode_png_u16,
    read_file_into,
};
use super::error::DatasetError;
use super::labels::LabelMapping;
use super::plain_png::PngScratch;
use super::pose::read_pose_file;
use super::register::{register_colour, ColourCalibration};
use std::path::Path;
use svseg_core::{Frame, Intrinsics, Pose};

/// Depth value Kinect tools (7-Scenes) write for "no measurement"; stored as 0 like the others.
/// No supported format uses it as a real depth (65.5 m in millimetres, 13.1 m in TUM units).
const INVALID_DEPTH_MARKER: u16 = u16::MAX;

/// One decoded frame: depth, colour registered to the depth grid, pose, optional labels.
#[derive(Debug, Clone, Default)]
pub struct FrameBuffers {
    /// Depth in the sequence's units (`Sequence::depth_unit_m`), 0 = no measurement, row-major.
    pub depth: Vec<u16>,
    /// RGB colour on the depth pixel grid.
    pub colour: Vec<[u8; 3]>,
    /// Camera-to-world pose.
    pub T_W_C: Pose,
    /// Ground-truth NYU40 class per depth pixel (0 = unlabelled), when the sequence has it.
    pub labels_gt: Option<Vec<u8>>,
    /// NYU40 class per depth pixel from a 2D segmenter, when the sequence has it.
    pub labels2d: Option<Vec<u8>>,
    /// Confidence 0..=255 of `labels2d`, when the sequence has it.
    pub labels2d_confidence: Option<Vec<u8>>,
    scratch: Scratch,
}

/// Decode scratch kept between frames.
#[derive(Debug, Clone, Default)]
pub(crate) struct Scratch {
    /// Raw bytes of the file (or `.sens` blob) being decoded.
    pub(crate) file: Vec<u8>,
    /// Decoded PNG pixels and the inflater kept for them; its pixel buffer also holds the
    /// inflated `.sens` depth.
    pub(crate) png: PngScratch,
    /// Colour at its own resolution, before registration.
    pub(crate) colour_raw: Vec<[u8; 3]>,
    /// 16-bit ScanNet label ids before mapping to NYU40.
    pub(crate) label_ids: Vec<u16>,
    /// Text of pose files.
    pub(crate) text: String,
}

/// Which optional label image a file goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum LabelSlot {
    Gt,
    TwoD,
    Confidence,
}

impl FrameBuffers {
    /// Empty buffers; they grow on the first frame.
    pub fn new() -> Self {
        Self::default()
    }

    /// Borrowed core frame for integration. Colour is `None` only if the reader produced none.
    pub fn frame(&self, intrinsics: Intrinsics, depth_unit_m: f32) -> Frame<'_> {
        Frame {
            depth: &self.depth,
            depth_unit_m,
            colour: (!self.colour.is_empty()).then_some(self.colour.as_slice()),
            T_W_C: self.T_W_C,
            intrinsics,
        }
    }

    /// The depth buffer and the scratch together, for readers that decode their own blobs.
    pub(crate) fn depth_and_scratch_mut(&mut self) -> (&mut Vec<u16>, &mut Scratch) {
        (&mut self.depth, &mut self.scratch)
    }

    /// Reads a 16-bit depth PNG that must have the depth intrinsics' size.
    pub(crate) fn load_depth_png(
        &mut self,
        path: &Path,
        intrinsics: &Intrinsics,
    ) -> Result<(), DatasetError> {
        let s = &mut self.scratch;
        read_file_into(path, &mut s.file)?;
        let size = (intrinsics.width, intrinsics.height);
        decode_png_u16(path, &s.file, size, &mut s.png, &mut self.depth)?;
        self.finish_depth();
        Ok(())
    }

    /// Replaces the invalid-depth marker by 0 after any depth decode.
    pub(crate) fn finish_depth(&mut self) {
        for d in self
            .depth
            .iter_mut()
            .filter(|d| **d == INVALID_DEPTH_MARKER)
        {
            *d = 0;
        }
    }

    /// Reads a colour image file and registers it to the depth grid (call after the depth).
    pub(crate) fn load_colour(
        &mut self,
        path: &Path,
        depth_intrinsics: &Intrinsics,
        depth_unit_m: f32,
        calibration: &ColourCalibration,
    ) -> Result<(), DatasetError> {
        read_file_into(path, &mut self.scratch.file)?;
        self.decode_colour_file_bytes(path, depth_intrinsics, depth_unit_m, calibration)
    }

    /// Decodes the colour bytes already in the scratch file buffer (`path` names them in
    /// errors) and registers them to the depth grid.
    pub(crate) fn decode_colour_file_bytes(
        &mut self,
        path: &Path,
        depth_intrinsics: &Intrinsics,
        depth_unit_m: f32,
        calibration: &ColourCalibration,
    ) -> Result<(), DatasetError> {
        let s = &mut self.scratch;
        let k_c = &calibration.intrinsics;
        let size = (k_c.width, k_c.height);
        if calibration.is_identity_for(depth_intrinsics) {
            return decode_colour(path, &s.file, size, &mut s.png, &mut self.colour);
        }
        decode_colour(path, &s.file, size, &mut s.png, &mut s.colour_raw)?;
        register_colour(
            &self.depth,
            depth_unit_m,
            depth_intrinsics,
            &s.colour_raw,
            calibration,
            &mut self.colour,
        );
        Ok(())
    }

    /// Reads an 8- or 16-bit label PNG at the depth size into `slot`: class ids (a 16-bit id
    /// above 255 is an error) or confidences (16-bit scaled to 0..=255).
    pub(crate) fn load_labels(
        &mut self,
        path: &Path,
        intrinsics: &Intrinsics,
        slot: LabelSlot,
    ) -> Result<(), DatasetError> {
        read_file_into(path, &mut self.scratch.file)?;
        let size = (intrinsics.width, intrinsics.height);
        let Self {
            labels_gt,
            labels2d,
            labels2d_confidence,
            scratch,
            ..
        } = self;
        let target = match slot {
            LabelSlot::Gt => labels_gt,
            LabelSlot::TwoD => labels2d,
            LabelSlot::Confidence => labels2d_confidence,
        };
        let (bytes, png, out) = (
            &scratch.file,
            &mut scratch.png,
            target.get_or_insert_with(Vec::new),
        );
        match slot {
            LabelSlot::Confidence => decode_png_confidence(path, bytes, size, png, out),
            LabelSlot::Gt | LabelSlot::TwoD => decode_png_labels(path, bytes, size, png, out),
        }
    }

    /// Reads an 8- or 16-bit ScanNet label-id PNG and maps it to NYU40 ids into `labels_gt`
    /// (every id, 16-bit ones too, goes through the map; an unknown one is an error).
    pub(crate) fn load_mapped_labels(
        &mut self,
        path: &Path,
        intrinsics: &Intrinsics,
        mapping: &LabelMapping,
    ) -> Result<(), DatasetError> {
        let s = &mut self.scratch;
        read_file_into(path, &mut s.file)?;
        let size = (intrinsics.width, intrinsics.height);
        decode_png_ids(path, &s.file, size, &mut s.png, &mut s.label_ids)?;
        let out = self.labels_gt.get_or_insert_with(Vec::new);
        mapping.map_into(path, &s.label_ids, out)
    }

    /// Drops a label image the sequence does not provide.
    pub(crate) fn clear_labels(&mut self, slot: LabelSlot) {
        match slot {
            LabelSlot::Gt => self.labels_gt = None,
            LabelSlot::TwoD => self.labels2d = None,
            LabelSlot::Confidence => self.labels2d_confidence = None,
        }
    }

    /// Reads a 4x4 camera-to-world pose file.
    pub(crate) fn load_pose_file(&mut self, path: &Path) -> Result<(), DatasetError> {
        self.T_W_C = read_pose_file(path, &mut self.scratch.text)?;
        Ok(())
    }
}
