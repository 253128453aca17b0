//! The paper's per-voxel label max-pooling (§3.2): a vote for the voxel's label raises its
//! confidence W by one; a vote for another label lowers it by one, and when W drops below zero
//! the voxel takes the new label with W = 0.

use super::project::Vote;
use super::ClassMap;
use crate::map::VoxelMap;

/// Applies the votes of one keyframe; returns how many voxels changed label.
pub fn fuse_votes_maxpool(map: &mut VoxelMap, votes: &[Vote], classes: &ClassMap) -> u32 {
    let mut relabelled = 0;
    for v in votes {
        let id = classes.ids()[v.class as usize];
        let voxel = &mut map.block_mut_keep_masks(v.block).voxels[v.local as usize];
        if voxel.label == id {
            voxel.label_confidence = voxel.label_confidence.saturating_add(1);
        } else {
            voxel.label_confidence -= 1;
            if voxel.label_confidence < 0 {
                voxel.label = id;
                voxel.label_confidence = 0;
                relabelled += 1;
                map.note_edit(v.block);
            }
        }
    }
    relabelled
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MapConfig;
    use crate::map::BlockSlot;

    #[test]
    fn max_pooling_follows_the_paper_rule() {
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.01,
            max_blocks: 1,
        })
        .unwrap();
        assert_eq!(map.find_or_allocate([0, 0, 0]), BlockSlot::Allocated(0));
        let classes = ClassMap::scannet20(); // index 0 = wall (1), 4 = chair (5)
        let vote = |class| Vote {
            block: 0,
            local: 7,
            class,
            confidence: 255,
        };
        let mut trace = vec![];
        for class in [0, 0, 4, 4, 4, 4] {
            fuse_votes_maxpool(&mut map, &[vote(class)], &classes);
            let v = map.block(0).voxels[7];
            trace.push((v.label, v.label_confidence, map.block_edits(0)));
        }
        // wall: new (0), +1; chair: -1 -> 0, -1 -> replaced (0), +1, +1. Each relabelling is
        // an edit of the block (surface tracking then tests it in full).
        let expected = [
            (1, 0, 1),
            (1, 1, 1),
            (1, 0, 1),
            (5, 0, 2),
            (5, 1, 2),
            (5, 2, 2),
        ];
        assert_eq!(trace, expected);
    }
}
