//! Stage 8: commit. Each predicted supervoxel's class goes into its history (the last
//! `temporal_window` predictions) and its label becomes the majority of that history, ties to
//! the most recent; with a window of 1 this is the paper's "latest prediction". The label is
//! written back to every member voxel (`Voxel::output_label`), which keeps it when the voxel
//! later leaves its supervoxel (e.g. re-clustered while the arena is full), and is kept per
//! slot for per-supervoxel queries; members are rewritten only when the label changes.
//! Supervoxels that are not predicted this frame keep their label, but voxels that joined
//! them did not carry it yet: [`Committed::label_changed_voxels`]
//! gives every voxel the clustering re-assigned its supervoxel's label, so a member's output
//! label is always its supervoxel's; a slot's label is valid only for the arena generation it
//! was committed for, so a reused slot never shows its previous occupant's label.

use crate::error::Result;
use crate::map::VoxelMap;
use crate::mem::{bytes, filled};
use crate::supervoxel::Supervoxels;
use alloc::vec::Vec;

/// Longest temporal vote window.
pub const MAX_WINDOW: usize = 16;

/// Per-slot committed labels and prediction histories.
pub struct Committed {
    window: usize,
    /// NYU40 id per slot (0 = none).
    label: Vec<u8>,
    /// Arena generation the label belongs to.
    generation: Vec<u32>,
    /// Ring of class indices, `window` per slot.
    history: Vec<u8>,
    /// Predictions in the ring (≤ window) and the next write position.
    filled: Vec<u8>,
    head: Vec<u8>,
}

impl Committed {
    /// Storage for `slots` arena slots and a vote over `window` predictions.
    pub fn new(slots: usize, window: usize) -> Result<Self> {
        let window = window.clamp(1, MAX_WINDOW);
        Ok(Committed {
            window,
            label: filled(slots, 0)?,
            generation: filled(slots, u32::MAX)?,
            history: filled(slots * window, 0)?,
            filled: filled(slots, 0)?,
            head: filled(slots, 0)?,
        })
    }

    /// Bytes [`Committed::new`] allocates.
    pub fn memory_bytes(slots: usize, window: usize) -> usize {
        let window = window.clamp(1, MAX_WINDOW);
        3 * bytes::<u8>(slots) + bytes::<u32>(slots) + bytes::<u8>(slots * window)
    }

    /// Commits the argmax of each row of `probabilities` (`slots.len() × M`) for `slots` and
    /// writes it to their member voxels; rows whose `evidence` is false clear the slot's label
    /// and leave the voxels' labels as they were. Returns the slot labels that changed.
    pub fn commit_labels(
        &mut self,
        map: &mut VoxelMap,
        supervoxels: &Supervoxels,
        slots: &[u32],
        probabilities: &[f32],
        evidence: &[bool],
        class_ids: &[u8],
    ) -> u32 {
        let m = class_ids.len();
        let (arena, surface) = (supervoxels.arena(), supervoxels.surface());
        let mut changed = 0;
        for ((&s, row), &has) in slots
            .iter()
            .zip(probabilities.chunks_exact(m))
            .zip(evidence)
        {
            let i = s as usize;
            if i >= self.label.len() {
                continue;
            }
            let generation = arena.generation(s);
            if self.generation[i] != generation {
                self.generation[i] = generation;
                self.filled[i] = 0;
                self.head[i] = 0;
                self.label[i] = 0;
            }
            let before = self.label[i];
            self.label[i] = if has {
                let class = argmax(row) as u8;
                self.push(i, class);
                class_ids.get(self.vote(i)).copied().unwrap_or(0)
            } else {
                0
            };
            let label = self.label[i];
            changed += u32::from(before != label);
            // Members already carry an unchanged label: they got it when it was committed or,
            // if they joined later, from `label_changed_voxels`. Rewriting them all each time
            // was most of this stage.
            if label != 0 && label != before {
                for member in arena.members(s) {
                    let (block, local) = surface.map_position(member);
                    map.block_mut_keep_masks(block).voxels[local].output_label = label;
                }
            }
        }
        changed
    }

    /// Writes to every voxel the last clustering moved or added (the tracker's changes) the
    /// committed label of the supervoxel it belongs to now, where that has one: O(changes).
    pub fn label_changed_voxels(&self, map: &mut VoxelMap, supervoxels: &Supervoxels) {
        let (arena, surface) = (supervoxels.arena(), supervoxels.surface());
        for change in supervoxels.changes() {
            let (block, local) = surface.map_position(change.slot);
            let voxel = &mut map.block_mut_keep_masks(block).voxels[local];
            let Some(slot) = voxel.supervoxel.checked_sub(1) else {
                continue;
            };
            if arena.is_live(slot) {
                if let Some(label) = self.label(slot, arena.generation(slot)) {
                    voxel.output_label = label;
                }
            }
        }
    }

    /// The committed NYU40 label of `slot` if it was committed for the slot's current
    /// occupant (`generation`).
    pub fn label(&self, slot: u32, generation: u32) -> Option<u8> {
        let i = slot as usize;
        (self.generation.get(i) == Some(&generation) && self.label[i] != 0).then(|| self.label[i])
    }

    fn push(&mut self, i: usize, class: u8) {
        let w = self.window;
        self.history[i * w + self.head[i] as usize] = class;
        self.head[i] = ((self.head[i] as usize + 1) % w) as u8;
        self.filled[i] = (self.filled[i] as usize + 1).min(w) as u8;
    }

    /// Majority class index of slot `i`'s history; ties go to the most recent prediction.
    fn vote(&self, i: usize) -> usize {
        let w = self.window;
        let ring = &self.history[i * w..(i + 1) * w];
        let n = self.filled[i] as usize;
        let mut best = (0usize, 0usize);
        // Walk from the newest back, so among equal counts the newest class wins.
        for age in 0..n {
            let class = ring[(self.head[i] as usize + w - 1 - age) % w];
            let count = (0..n)
                .filter(|&a| ring[(self.head[i] as usize + w - 1 - a) % w] == class)
                .count();
            if count > best.1 {
                best = (class as usize, count);
            }
        }
        best.0
    }
}

/// Index of the largest value (first on ties).
pub fn argmax(row: &[f32]) -> usize {
    let mut best = 0;
    for (i, &v) in row.iter().enumerate() {
        if v > row[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vote_takes_the_majority_and_breaks_ties_by_recency() {
        let mut c = Committed::new(1, 3).unwrap();
        for class in [2u8, 1, 2] {
            c.push(0, class);
        }
        assert_eq!(c.vote(0), 2);
        c.push(0, 1); // ring now 1, 2, 1 (oldest 2 dropped)
        assert_eq!(c.vote(0), 1);
        let mut tie = Committed::new(1, 4).unwrap();
        for class in [3u8, 4, 3, 4] {
            tie.push(0, class);
        }
        assert_eq!(tie.vote(0), 4);
        let mut latest = Committed::new(1, 1).unwrap();
        latest.push(0, 5);
        latest.push(0, 6);
        assert_eq!(latest.vote(0), 6);
    }

    #[test]
    fn argmax_is_first_on_ties() {
        assert_eq!(argmax(&[0.1, 0.4, 0.4, 0.1]), 1);
        assert_eq!(argmax(&[1.0]), 0);
    }
}
