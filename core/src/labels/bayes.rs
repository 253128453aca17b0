//! SemanticFusion's Bayesian label fusion (McCormac et al. 2017), the baseline mode `sf`: each
//! labelled voxel keeps a class distribution, multiplied by every vote's likelihood and
//! renormalised.
//!
//! Memory stays bounded: distributions live in a fixed-capacity side arena, only for voxels that
//! received a vote (surface voxels), found through an open-addressing table. They are stored
//! quantised as negative log-probabilities relative to the most likely class, in 1/256 nat
//! steps (`u16`, so ratios below e^-256 saturate), which turns multiply-and-renormalise into
//! add-and-subtract-the-minimum.
//!
//! Simplification: our 2D input gives one label and a confidence per pixel, not a full
//! probability vector, so a vote's likelihood is `c` for its class and `(1 − c)/(M − 1)` for
//! the others, with `c` = confidence/255 clamped to [1/M + 0.01, 0.99].

use super::project::Vote;
use super::ClassMap;
use crate::error::{Error, Result};
use crate::map::VoxelMap;
use crate::mem::{bytes, filled};
use alloc::vec::Vec;

const EMPTY: u64 = u64::MAX;
/// Fixed-point steps per nat.
pub const STEPS_PER_NAT: f32 = 256.0;

/// Fixed-capacity per-voxel class distributions.
pub struct SemanticArena {
    classes: usize,
    keys: Vec<u64>,
    slot_of_entry: Vec<u32>,
    mask: usize,
    neg_log: Vec<u16>,
    /// Voxels holding a distribution.
    len: usize,
    /// Rows of `neg_log` ever used; rows below it not in use are in `free_rows`.
    rows_used: usize,
    /// Rows freed by [`SemanticArena::take_block`], reused first.
    free_rows: Vec<u32>,
    capacity: usize,
    /// Added to every class but the voted one, per confidence value.
    penalty: [u16; 256],
}

impl SemanticArena {
    /// Hash slots for `capacity` voxels: a power of two at least twice the capacity.
    fn slots(capacity: usize) -> usize {
        capacity.saturating_mul(2).next_power_of_two()
    }

    /// Bytes [`SemanticArena::new`] allocates for `capacity` voxels and `classes` classes.
    pub fn memory_bytes(capacity: usize, classes: usize) -> usize {
        let slots = Self::slots(capacity);
        bytes::<u64>(slots)
            + bytes::<u32>(slots)
            + bytes::<u16>(capacity.saturating_mul(classes))
            + bytes::<u32>(capacity)
    }

    /// An arena for `capacity` voxels and `classes.len()` classes.
    pub fn new(capacity: usize, classes: &ClassMap) -> Result<Self> {
        let m = classes.len();
        if capacity == 0 || m < 2 {
            return Err(Error::InvalidConfig("labels.sf_max_voxels"));
        }
        let slots = Self::slots(capacity);
        let mut penalty = [0u16; 256];
        for (c, p) in penalty.iter_mut().enumerate() {
            let conf = (c as f32 / 255.0).clamp(1.0 / m as f32 + 0.01, 0.99);
            let other = (1.0 - conf) / (m - 1) as f32;
            let delta = (libm::logf(conf) - libm::logf(other)) * STEPS_PER_NAT;
            *p = libm::roundf(delta).clamp(0.0, u16::MAX as f32) as u16;
        }
        Ok(SemanticArena {
            classes: m,
            keys: filled(slots, EMPTY)?,
            slot_of_entry: filled(slots, 0)?,
            mask: slots - 1,
            neg_log: filled(capacity.saturating_mul(m), 0)?,
            len: 0,
            rows_used: 0,
            free_rows: crate::mem::reserved(capacity)?,
            capacity,
            penalty,
        })
    }

    /// Voxels holding a distribution.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when no voxel holds a distribution yet.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The distribution of voxel (block, local) as probabilities, if it has one.
    pub fn probabilities(&self, block: u32, local: u16, out: &mut [f32]) -> Option<()> {
        let nl = self.neg_log_steps(block, local)?;
        let mut sum = 0.0;
        for (o, &v) in out.iter_mut().zip(nl) {
            *o = libm::expf(-(v as f32) / STEPS_PER_NAT);
            sum += *o;
        }
        out.iter_mut().for_each(|o| *o /= sum);
        Some(())
    }

    /// The stored distribution of voxel (block, local): per class `−ln p · STEPS_PER_NAT` up to
    /// a per-voxel constant (only differences between classes carry meaning), if it has one.
    pub fn neg_log_steps(&self, block: u32, local: u16) -> Option<&[u16]> {
        let slot = self.find(key(block, local)).ok()?;
        self.neg_log
            .get(slot * self.classes..(slot + 1) * self.classes)
    }

    /// Voxels that can still get a distribution.
    pub fn room(&self) -> usize {
        self.capacity - self.len
    }

    /// Classes per distribution.
    pub fn classes(&self) -> usize {
        self.classes
    }

    /// Gives every distribution of block `block` to `out` (local index, stored steps as in
    /// [`SemanticArena::neg_log_steps`]) and removes it, for eviction; returns how many.
    pub fn take_block(&mut self, block: u32, mut out: impl FnMut(u16, &[u16])) -> usize {
        let mut taken = 0;
        for local in 0..crate::map::VOXELS_PER_BLOCK as u16 {
            let Ok(row) = self.find(key(block, local)) else {
                continue;
            };
            out(local, &self.neg_log[row * self.classes..][..self.classes]);
            self.remove(key(block, local));
            self.free_rows.push(row as u32);
            self.len -= 1;
            taken += 1;
        }
        taken
    }

    /// Gives voxel (block, local) the stored distribution `steps` (as `take_block` gave it;
    /// `classes()` values), replacing any it has. False, and nothing stored, when the arena is
    /// full or `steps` has another length.
    pub fn restore(&mut self, block: u32, local: u16, steps: &[u16]) -> bool {
        if steps.len() != self.classes {
            return false;
        }
        let Some(row) = self.row_for(key(block, local)) else {
            return false;
        };
        self.neg_log[row * self.classes..][..self.classes].copy_from_slice(steps);
        true
    }

    /// The row of `k`, given one (a freed row first) when it has none; `None` when full.
    fn row_for(&mut self, k: u64) -> Option<usize> {
        match self.find(k) {
            Ok(row) => Some(row),
            Err(_) if self.len == self.capacity => None,
            Err(entry) => {
                let row = match self.free_rows.pop() {
                    Some(row) => row as usize,
                    None => {
                        self.rows_used += 1;
                        self.rows_used - 1
                    }
                };
                self.keys[entry] = k;
                self.slot_of_entry[entry] = row as u32;
                self.len += 1;
                // A freed row still holds its last voxel's steps; a new voxel starts uniform.
                self.neg_log[row * self.classes..][..self.classes].fill(0);
                Some(row)
            }
        }
    }

    /// Home table entry of key `k`.
    fn home(&self, k: u64) -> usize {
        (k.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 32) as usize & self.mask
    }

    /// Empties the table entry of `k` by backward-shift deletion (as `map::BlockHash`).
    fn remove(&mut self, k: u64) {
        let mut hole = self.home(k);
        while self.keys[hole] != k {
            if self.keys[hole] == EMPTY {
                return;
            }
            hole = (hole + 1) & self.mask;
        }
        let mut j = hole;
        loop {
            j = (j + 1) & self.mask;
            if self.keys[j] == EMPTY {
                break;
            }
            let home = self.home(self.keys[j]);
            let stays = if hole <= j {
                hole < home && home <= j
            } else {
                hole < home || home <= j
            };
            if !stays {
                self.keys[hole] = self.keys[j];
                self.slot_of_entry[hole] = self.slot_of_entry[j];
                hole = j;
            }
        }
        self.keys[hole] = EMPTY;
    }

    /// Slot of `k`, or the free table entry where it would go.
    fn find(&self, k: u64) -> core::result::Result<usize, usize> {
        let mut i = self.home(k);
        loop {
            if self.keys[i] == EMPTY {
                return Err(i);
            }
            if self.keys[i] == k {
                return Ok(self.slot_of_entry[i] as usize);
            }
            i = (i + 1) & self.mask;
        }
    }
}

fn key(block: u32, local: u16) -> u64 {
    ((block as u64) << 9) | local as u64
}

/// Applies the votes of one keyframe. Each voted voxel's label becomes its most likely class and
/// its confidence the log-odds margin to the runner-up (1/256 nat units, saturating). Returns
/// (voxels relabelled, votes refused because the arena was full).
pub fn fuse_votes_bayes(
    map: &mut VoxelMap,
    arena: &mut SemanticArena,
    votes: &[Vote],
    classes: &ClassMap,
) -> (u32, u32) {
    let (mut relabelled, mut refused) = (0, 0);
    let m = arena.classes;
    for v in votes {
        let Some(slot) = arena.row_for(key(v.block, v.local)) else {
            refused += 1;
            continue;
        };
        let penalty = arena.penalty[v.confidence as usize];
        let nl = &mut arena.neg_log[slot * m..][..m];
        let mut min = u16::MAX;
        for (c, x) in nl.iter_mut().enumerate() {
            if c != v.class as usize {
                *x = x.saturating_add(penalty);
            }
            min = min.min(*x);
        }
        nl.iter_mut().for_each(|x| *x -= min);
        // The most likely class is at zero; ties go to the lowest class index.
        let best = nl.iter().position(|&x| x == 0).unwrap_or(0);
        let second = nl
            .iter()
            .enumerate()
            .filter(|&(c, _)| c != best)
            .map(|(_, &x)| x)
            .min()
            .unwrap_or(u16::MAX);
        let id = classes.ids()[best];
        let voxel = &mut map.block_mut_keep_masks(v.block).voxels[v.local as usize];
        let changed = voxel.label != id;
        voxel.label = id;
        voxel.label_confidence = second.min(i16::MAX as u16) as i16;
        if changed {
            relabelled += 1;
            map.note_edit(v.block);
        }
    }
    (relabelled, refused)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MapConfig;

    #[test]
    fn bayesian_votes_multiply_and_renormalise() {
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.01,
            max_blocks: 1,
        })
        .unwrap();
        map.find_or_allocate([0, 0, 0]);
        let classes = ClassMap::scannet20();
        let mut arena = SemanticArena::new(4, &classes).unwrap();
        let vote = |class, confidence| Vote {
            block: 0,
            local: 3,
            class,
            confidence,
        };
        // Two votes for wall at confidence 200/255, one for floor at 255 (clamped to 0.99).
        // Penalties: ln(0.784/(0.216/19)) = 4.235 nats = 1084 steps; ln(0.99/(0.01/19)) =
        // 7.540 nats = 1930 steps. Wall ends at 0, floor at 2·1084 − 1930 = 238.
        // A relabelling is an edit of the block, for surface tracking: the first vote (none →
        // wall) only; wall stays the most likely after the floor vote.
        let mut edits = vec![];
        for (class, confidence) in [(0, 200), (0, 200), (1, 255)] {
            fuse_votes_bayes(&mut map, &mut arena, &[vote(class, confidence)], &classes);
            edits.push(map.block_edits(0));
        }
        assert_eq!(edits, [1, 1, 1]);
        let v = map.block(0).voxels[3];
        assert_eq!(v.label, 1);
        assert!(
            (v.label_confidence - 238).abs() <= 2,
            "{}",
            v.label_confidence
        );
        let mut p = [0.0; 20];
        arena.probabilities(0, 3, &mut p).unwrap();
        let ratio = p[0] / p[1];
        assert!((ratio - (238.0f32 / 256.0).exp()).abs() < 0.01, "{ratio}");
        assert!((p.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    }

    #[test]
    fn a_full_arena_refuses_new_voxels_and_keeps_the_old() {
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.01,
            max_blocks: 1,
        })
        .unwrap();
        map.find_or_allocate([0, 0, 0]);
        let classes = ClassMap::scannet20();
        let mut arena = SemanticArena::new(2, &classes).unwrap();
        let votes: Vec<Vote> = (0..4)
            .map(|local| Vote {
                block: 0,
                local,
                class: 2,
                confidence: 255,
            })
            .collect();
        assert_eq!(
            fuse_votes_bayes(&mut map, &mut arena, &votes, &classes),
            (2, 2)
        );
        assert_eq!(arena.len(), 2);
        let labels: Vec<u8> = (0..4).map(|i| map.block(0).voxels[i].label).collect();
        assert_eq!(labels, vec![3, 3, 0, 0]);
    }

    /// Distributions taken from one block and restored under another index come back equal;
    /// the other block's are untouched, and the freed rows are reused.
    #[test]
    fn a_block_s_distributions_survive_take_and_restore() {
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.01,
            max_blocks: 3,
        })
        .unwrap();
        for x in 0..3 {
            map.find_or_allocate([x, 0, 0]);
        }
        let classes = ClassMap::scannet20();
        let mut arena = SemanticArena::new(64, &classes).unwrap();
        // 24 voxels in block 0, 24 in block 1, each with its own vote history.
        let votes: Vec<Vote> = (0..48u16)
            .flat_map(|i| {
                (0..1 + i % 3).map(move |r| Vote {
                    block: (i / 24) as u32,
                    local: i * 19 % 512,
                    class: ((i + r) % 20) as u8,
                    confidence: 100 + (i * 7 % 150) as u8,
                })
            })
            .collect();
        fuse_votes_bayes(&mut map, &mut arena, &votes, &classes);
        let steps = |a: &SemanticArena, b: u32| -> Vec<(u16, Vec<u16>)> {
            (0..512)
                .filter_map(|l| a.neg_log_steps(b, l).map(|s| (l, s.to_vec())))
                .collect()
        };
        let (before0, before1) = (steps(&arena, 0), steps(&arena, 1));
        assert_eq!((before0.len(), before1.len()), (24, 24));
        let mut taken = vec![];
        let n = arena.take_block(0, |l, s| taken.push((l, s.to_vec())));
        assert_eq!((n, arena.len()), (24, 24));
        assert_eq!(taken, before0);
        assert!(steps(&arena, 0).is_empty());
        assert_eq!(steps(&arena, 1), before1);
        for (l, s) in &taken {
            assert!(arena.restore(2, *l, s));
        }
        assert_eq!(steps(&arena, 2), before0);
        assert_eq!(steps(&arena, 1), before1);
        assert_eq!((arena.len(), arena.rows_used), (48, 48));
        assert!(!arena.restore(2, 0, &[0; 3]));
    }
}
