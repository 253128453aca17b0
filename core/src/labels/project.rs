//! Pixel → surface voxel association shared by both label-fusion modes.
//!
//! A labelled pixel with valid depth back-projects to the 3D point `T_W_C · (ray · depth)`; it
//! votes for the voxel nearest that point when that voxel has been observed. Each voxel takes
//! at most one vote per frame: the first labelled pixel in raster order.

use super::{ClassMap, LabelImage};
use crate::camera::Frame;
use crate::config::IntegrationConfig;
use crate::map::{VoxelMap, FLAG_LABEL_VOTED};
use crate::par;
use alloc::vec;
use alloc::vec::Vec;

/// One vote: voxel (block arena index, local index), class index, confidence 0..255.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Vote {
    /// Arena index of the voxel's block.
    pub block: u32,
    /// Local voxel index in the block.
    pub local: u16,
    /// Class index in the [`ClassMap`].
    pub class: u8,
    /// Pixel confidence (255 when the label image has none).
    pub confidence: u8,
}

const NO_TARGET: u32 = u32::MAX;

/// Reusable buffers of the association: a per-pixel target and the frame's vote list. Sized on
/// the first frame for its resolution; later frames of that size allocate nothing.
#[derive(Default)]
pub struct LabelProjector {
    targets: Vec<(u32, u16)>,
    votes: Vec<Vote>,
}

impl LabelProjector {
    /// Collects this frame's votes (one per voxel, raster order of the winning pixels).
    /// Frame and label image must have been validated by the caller.
    pub fn collect_votes(
        &mut self,
        map: &mut VoxelMap,
        frame: &Frame<'_>,
        labels: &LabelImage<'_>,
        classes: &ClassMap,
        config: &IntegrationConfig,
    ) -> &[Vote] {
        let n = frame.intrinsics.pixel_count();
        if self.targets.len() != n {
            self.targets = vec![(NO_TARGET, 0); n];
            self.votes = Vec::with_capacity(n);
        }
        self.find_targets(map, frame, labels, classes, config);
        self.votes.clear();
        for (pixel, &(block, local)) in self.targets.iter().enumerate() {
            if block == NO_TARGET {
                continue;
            }
            let voxel = &mut map.block_mut_keep_masks(block).voxels[local as usize];
            if voxel.flags & FLAG_LABEL_VOTED != 0 {
                continue;
            }
            voxel.flags |= FLAG_LABEL_VOTED;
            let class = classes.index(labels.ids[pixel]).unwrap_or(0) as u8;
            let confidence = labels.confidence.map_or(u8::MAX, |c| c[pixel]);
            self.votes.push(Vote {
                block,
                local,
                class,
                confidence,
            });
        }
        for v in &self.votes {
            map.block_mut_keep_masks(v.block).voxels[v.local as usize].flags &= !FLAG_LABEL_VOTED;
        }
        &self.votes
    }

    /// Per pixel (rows in parallel, disjoint writes): the observed voxel its labelled depth
    /// point falls in, or `NO_TARGET`.
    fn find_targets(
        &mut self,
        map: &VoxelMap,
        frame: &Frame<'_>,
        labels: &LabelImage<'_>,
        classes: &ClassMap,
        config: &IntegrationConfig,
    ) {
        let k = frame.intrinsics;
        let w = k.width as usize;
        let inv_voxel = 1.0 / map.voxel_size_m();
        let R = frame.T_W_C.rotation.to_rotation_matrix();
        let t = frame.T_W_C.translation.vector;
        par::for_each_chunk(&mut self.targets, w, 16, &|row, targets| {
            for (col, out) in targets.iter_mut().enumerate() {
                let pixel = row * w + col;
                let raw = frame.depth[pixel];
                let d = raw as f32 * frame.depth_unit_m;
                let mut target = (NO_TARGET, 0);
                if raw != 0
                    && d >= config.min_depth_m
                    && d <= config.max_depth_m
                    && classes.index(labels.ids[pixel]).is_some()
                {
                    let p = t + R * (k.ray_C(col as f32, row as f32) * d);
                    let v = [
                        libm::roundf(p.x * inv_voxel) as i32,
                        libm::roundf(p.y * inv_voxel) as i32,
                        libm::roundf(p.z * inv_voxel) as i32,
                    ];
                    let (b, l) = VoxelMap::split_voxel_index(v);
                    if let Some(block) = map.find_block(b) {
                        if map.block(block).voxels[l].is_observed() {
                            target = (block, l as u16);
                        }
                    }
                }
                *out = target;
            }
        });
    }
}
