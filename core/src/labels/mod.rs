//! Stage 2, label fusion: 2D label maps of keyframes land on the surface voxels their pixels
//! back-project to, either by the paper's max-pooling rule ([`maxpool`]) or by the
//! SemanticFusion Bayesian baseline ([`bayes`]). Both share [`project`], which picks at most one
//! pixel per voxel per frame (the first in raster order, as SemanticFusion's uniqueness search),
//! so a voxel's vote does not depend on how many pixels cover it.

pub mod bayes;
pub mod fuse;
pub mod keyframe;
pub mod maxpool;
pub mod project;

pub use fuse::{LabelConfig, LabelFuser, LabelFusionMode, LabelFusionReport};
pub use keyframe::KeyframePolicy;

use crate::error::{Error, Result};
use alloc::vec::Vec;

/// Label id meaning "no label" in label images and voxels.
pub const UNLABELLED: u8 = 0;

/// Borrowed 2D label map of one frame, at depth resolution.
#[derive(Debug, Clone, Copy)]
pub struct LabelImage<'a> {
    /// Class id per pixel in the dataset's id space (NYU40 for ScanNet); 0 = no label.
    pub ids: &'a [u8],
    /// Optional per-pixel confidence 0..255 of the segmenter (used by the Bayesian mode).
    pub confidence: Option<&'a [u8]>,
}

impl LabelImage<'_> {
    /// Checks both buffers hold `pixels` entries.
    pub fn validate(&self, pixels: usize) -> Result<()> {
        if self.ids.len() != pixels {
            return Err(Error::ImageSize {
                image: "labels",
                expected: pixels,
                actual: self.ids.len(),
            });
        }
        if let Some(c) = self.confidence {
            if c.len() != pixels {
                return Err(Error::ImageSize {
                    image: "label confidence",
                    expected: pixels,
                    actual: c.len(),
                });
            }
        }
        Ok(())
    }
}

/// The classes the engine predicts: their ids in order, and a 256-entry lookup from id to
/// class index. Ids not in the list count as unlabelled wherever they appear.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassMap {
    ids: Vec<u8>,
    index_of: [u8; 256],
}

/// Marks an id with no class in [`ClassMap::index`]'s table.
const NO_CLASS: u8 = u8::MAX;

/// NYU40 ids of the 20 ScanNet benchmark classes, in benchmark order.
pub const SCANNET20_NYU40: [u8; 20] = [
    1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 14, 16, 24, 28, 33, 34, 36, 39,
];

impl ClassMap {
    /// A class list from its ids (1..=254 each, distinct, at most 254 of them).
    pub fn new(ids: &[u8]) -> Result<Self> {
        let mut index_of = [NO_CLASS; 256];
        if ids.is_empty() || ids.len() >= NO_CLASS as usize {
            return Err(Error::InvalidConfig("labels.class_ids"));
        }
        for (i, &id) in ids.iter().enumerate() {
            if id == UNLABELLED || id == NO_CLASS || index_of[id as usize] != NO_CLASS {
                return Err(Error::InvalidConfig("labels.class_ids"));
            }
            index_of[id as usize] = i as u8;
        }
        Ok(ClassMap {
            ids: ids.to_vec(),
            index_of,
        })
    }

    /// ScanNet's 20 benchmark classes (NYU40 ids).
    pub fn scannet20() -> Self {
        // The constant list satisfies `new`'s rules, so this cannot fail.
        Self::new(&SCANNET20_NYU40).unwrap_or_else(|_| unreachable!())
    }

    /// Number of classes M.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Never true: a class map has at least one class.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Class ids in class-index order.
    pub fn ids(&self) -> &[u8] {
        &self.ids
    }

    /// Class index of `id`, or `None` for unlabelled and unknown ids.
    #[inline]
    pub fn index(&self, id: u8) -> Option<usize> {
        let i = self.index_of[id as usize];
        (i != NO_CLASS).then_some(i as usize)
    }
}
