//! Where a run's 2D labels come from, per frame, into buffers reused across frames.

use crate::dataset::{self, FrameBuffers};
use crate::synth::recorded::simulate_on_recorded;
use crate::synth::segmenter::{Prediction, Profile};
use crate::synth::RenderedFrame;
use std::path::{Path, PathBuf};
use svseg_core::labels::LabelImage;
use svseg_core::Intrinsics;

/// The 2D label input of a run.
#[derive(Debug, Clone, PartialEq)]
pub enum LabelSource {
    /// The dataset's own `labels2d/` folder (as `svseg synth` writes), when present.
    Dataset,
    /// A folder of `<i>.png` class-id images and optional `<i>-conf.png` confidences.
    Folder(PathBuf),
    /// The per-pixel ground truth (`label-nyu40/`, or `label-filt/` through a label map): the
    /// `clean` case on real data.
    GroundTruth,
    /// The simulated 2D segmenter on each frame's per-pixel ground truth (`synth::recorded`).
    Simulate {
        /// Error profile.
        profile: Profile,
        /// Seed of its errors.
        seed: u64,
    },
}

/// Reusable buffers for every label source.
#[derive(Default)]
pub struct FrameLabels {
    ids: Vec<u8>,
    confidence: Vec<u8>,
    has_confidence: bool,
    scratch: Vec<u8>,
    png: dataset::PngScratch,
    path: dataset::FilePath,
    rendered: RenderedFrame,
    simulated: Prediction,
}

impl FrameLabels {
    /// The label image of frame `index` from `source`, if that frame has one.
    pub fn labels_for<'a>(
        &'a mut self,
        source: &LabelSource,
        index: usize,
        buffers: &'a FrameBuffers,
        intrinsics: Intrinsics,
        depth_unit_m: f32,
    ) -> Result<Option<LabelImage<'a>>, dataset::DatasetError> {
        Ok(match source {
            LabelSource::Folder(dir) => {
                if !self.read_folder(dir, index, (intrinsics.width, intrinsics.height))? {
                    return Ok(None);
                }
                Some(LabelImage {
                    ids: &self.ids,
                    confidence: self.has_confidence.then_some(self.confidence.as_slice()),
                })
            }
            LabelSource::Simulate { profile, seed } => match buffers.labels_gt.as_deref() {
                Some(gt) => {
                    let frame = buffers.frame(intrinsics, depth_unit_m);
                    simulate_on_recorded(
                        &frame,
                        gt,
                        *profile,
                        *seed,
                        index as u64,
                        &mut self.rendered,
                        &mut self.simulated,
                    );
                    Some(LabelImage {
                        ids: &self.simulated.label,
                        confidence: Some(&self.simulated.confidence),
                    })
                }
                None => None,
            },
            LabelSource::GroundTruth => buffers.labels_gt.as_deref().map(|ids| LabelImage {
                ids,
                confidence: None,
            }),
            LabelSource::Dataset => buffers.labels2d.as_deref().map(|ids| LabelImage {
                ids,
                confidence: buffers.labels2d_confidence.as_deref(),
            }),
        })
    }

    /// Reads `<dir>/<index>.png` (and its `-conf.png`), 8- or 16-bit; false when the frame has
    /// no labels.
    fn read_folder(
        &mut self,
        dir: &Path,
        index: usize,
        size: (u32, u32),
    ) -> Result<bool, dataset::DatasetError> {
        let ids_path = self.path.join(dir, format_args!("{index}.png"));
        if !ids_path.is_file() {
            return Ok(false);
        }
        dataset::read_file_into(ids_path, &mut self.scratch)?;
        let (bytes, png) = (&self.scratch, &mut self.png);
        dataset::decode_png_labels(ids_path, bytes, size, png, &mut self.ids)?;
        let conf_path = self.path.join(dir, format_args!("{index}-conf.png"));
        self.has_confidence = conf_path.is_file();
        if self.has_confidence {
            dataset::read_file_into(conf_path, &mut self.scratch)?;
            let (bytes, png) = (&self.scratch, &mut self.png);
            dataset::decode_png_confidence(conf_path, bytes, size, png, &mut self.confidence)?;
        }
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_png16(path: &Path, w: u32, h: u32, values: &[u16]) {
        let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
        let mut encoder = png::Encoder::new(file, w, h);
        encoder.set_color(png::ColorType::Grayscale);
        encoder.set_depth(png::BitDepth::Sixteen);
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_be_bytes()).collect();
        let mut writer = encoder.write_header().unwrap();
        writer.write_image_data(&bytes).unwrap();
        writer.finish().unwrap();
    }

    #[test]
    fn a_labels_folder_takes_16_bit_ids_and_confidences() {
        let dir = tempfile::tempdir().unwrap();
        write_png16(&dir.path().join("0.png"), 2, 2, &[0, 5, 40, 255]);
        write_png16(
            &dir.path().join("0-conf.png"),
            2,
            2,
            &[0, 257, 32768, 65535],
        );
        write_png16(&dir.path().join("1.png"), 2, 2, &[0, 5, 40, 4000]);
        let k = Intrinsics {
            fx: 2.0,
            fy: 2.0,
            cx: 1.0,
            cy: 1.0,
            width: 2,
            height: 2,
        };
        let (source, buffers) = (LabelSource::Folder(dir.path().into()), FrameBuffers::new());
        let mut labels = FrameLabels::default();
        let image = labels.labels_for(&source, 0, &buffers, k, 0.001).unwrap();
        let image = image.unwrap();
        assert_eq!(image.ids, [0, 5, 40, 255]);
        assert_eq!(image.confidence, Some(&[0, 1, 128, 255][..]));
        let err = labels.labels_for(&source, 1, &buffers, k, 0.001).err();
        assert!(
            matches!(&err, Some(dataset::DatasetError::LabelOutOfRange { path, id: 4000 }) if path.ends_with("1.png")),
            "{err:?}"
        );
    }
}
