//! The supervoxel arena: a fixed number of slots, each with the statistics later stages read
//! (centroid, mean normal and colour, voxel count, label histogram), a K-neighbour array and a
//! generation counter. `Voxel::supervoxel` = slot + 1.
//!
//! Ids: the slot is the stable id. A slot is reused only after it was freed, and then the
//! smallest free slot is taken (SVNet's rule); `generation` counts reuses so a later stage can
//! tell a reused slot from the supervoxel it held before.
//!
//! Members are an intrinsic doubly linked list through a side table indexed by surface slot
//! (links and owner in one record per member), so iterating a supervoxel's voxels is O(|s|), a
//! member joins or leaves in O(1), and nothing allocates. Statistics are kept as exact running
//! sums (`stats.rs`) and turned into means by `SupervoxelArena::finish_stats`.
//!
//! Neighbour padding rule [DESIGN, §1.12]: the first `neighbour_count` entries are adjacent
//! supervoxels by increasing centroid distance (ties by slot); the rest of the K entries repeat
//! the slot itself, so a fixed-size gather stays valid and adds the centre's own features.

use super::stats::{Contribution, Sums};
use crate::error::Result;
use crate::mem::{bytes, filled};
use alloc::vec::Vec;

const NONE: u32 = u32::MAX;

/// A surface slot's place in its supervoxel's member list, in one record: linking, unlinking
/// and the owner look-up read them together, at slots scattered over the set.
#[derive(Debug, Clone, Copy)]
struct MemberLinks {
    next: u32,
    prev: u32,
    owner: u32,
}

impl MemberLinks {
    const UNLINKED: MemberLinks = MemberLinks {
        next: NONE,
        prev: NONE,
        owner: NONE,
    };
}

/// Fixed-capacity supervoxel storage.
pub struct SupervoxelArena {
    k: usize,
    classes: usize,
    sums: Vec<Sums>,
    centroid_m: Vec<[f32; 3]>,
    normal: Vec<[f32; 3]>,
    rgb: Vec<[f32; 3]>,
    histogram: Vec<u32>,
    neighbours: Vec<u32>,
    neighbour_count: Vec<u8>,
    generation: Vec<u32>,
    head: Vec<u32>,
    /// Per surface slot: its member-list links and owner.
    links: Vec<MemberLinks>,
    free_bits: Vec<u64>,
    live: usize,
}

impl SupervoxelArena {
    /// `capacity` slots with `k` neighbours and `classes` histogram bins each, over a surface
    /// set of `surface_capacity` voxels.
    pub fn new(capacity: usize, k: usize, classes: usize, surface_capacity: usize) -> Result<Self> {
        let mut free_bits = filled(capacity.div_ceil(64), 0u64)?;
        for s in 0..capacity {
            free_bits[s / 64] |= 1 << (s % 64);
        }
        Ok(SupervoxelArena {
            k,
            classes,
            sums: filled(capacity, Sums::default())?,
            centroid_m: filled(capacity, [0.0; 3])?,
            normal: filled(capacity, [0.0; 3])?,
            rgb: filled(capacity, [0.0; 3])?,
            histogram: filled(capacity.saturating_mul(classes), 0)?,
            neighbours: filled(capacity.saturating_mul(k), 0)?,
            neighbour_count: filled(capacity, 0)?,
            generation: filled(capacity, 0)?,
            head: filled(capacity, NONE)?,
            links: filled(surface_capacity, MemberLinks::UNLINKED)?,
            free_bits,
            live: 0,
        })
    }

    /// Bytes [`SupervoxelArena::new`] allocates.
    pub fn memory_bytes(
        capacity: usize,
        k: usize,
        classes: usize,
        surface_capacity: usize,
    ) -> usize {
        bytes::<u64>(capacity.div_ceil(64))
            + bytes::<Sums>(capacity)
            + 3 * bytes::<[f32; 3]>(capacity)
            + bytes::<u32>(capacity.saturating_mul(classes))
            + bytes::<u32>(capacity.saturating_mul(k))
            + bytes::<u8>(capacity)
            + 2 * bytes::<u32>(capacity)
            + bytes::<MemberLinks>(surface_capacity)
    }

    /// Slots in total.
    pub fn capacity(&self) -> usize {
        self.sums.len()
    }

    /// Neighbours stored per slot (K).
    pub fn k(&self) -> usize {
        self.k
    }

    /// Histogram bins per slot (M, the class count).
    pub fn classes(&self) -> usize {
        self.classes
    }

    /// Slots in use.
    pub fn live_count(&self) -> usize {
        self.live
    }

    /// True when `slot` holds a supervoxel.
    #[inline]
    pub fn is_live(&self, slot: u32) -> bool {
        let s = slot as usize;
        s < self.capacity() && self.free_bits[s / 64] & (1 << (s % 64)) == 0
    }

    /// Live slots in ascending order.
    pub fn live_slots(&self) -> impl Iterator<Item = u32> + '_ {
        (0..self.capacity() as u32).filter(|&s| self.is_live(s))
    }

    /// Voxels in `slot`.
    pub fn count(&self, slot: u32) -> u32 {
        self.sums[slot as usize].count
    }

    /// Mean voxel position, metres, world frame.
    pub fn centroid_m(&self, slot: u32) -> [f32; 3] {
        self.centroid_m[slot as usize]
    }

    /// Normalised mean of the members' normals.
    pub fn normal(&self, slot: u32) -> [f32; 3] {
        self.normal[slot as usize]
    }

    /// Spread (standard deviation, m) of the members' positions along the mean normal.
    pub fn thickness_m(&self, slot: u32, voxel_size_m: f32) -> f32 {
        let s = slot as usize;
        self.sums[s].thickness_m(self.normal[s], voxel_size_m)
    }

    /// Mean colour, RGB 0..255.
    pub fn rgb(&self, slot: u32) -> [f32; 3] {
        self.rgb[slot as usize]
    }

    /// Members per class index (`ClassMap` order); unlabelled members are not counted.
    pub fn histogram(&self, slot: u32) -> &[u32] {
        let s = slot as usize * self.classes;
        &self.histogram[s..s + self.classes]
    }

    /// The K-entry neighbour array (padded, see the module doc).
    #[inline]
    pub fn neighbours(&self, slot: u32) -> &[u32] {
        let s = slot as usize * self.k;
        &self.neighbours[s..s + self.k]
    }

    /// Real (unpadded) neighbours in [`SupervoxelArena::neighbours`].
    #[inline]
    pub fn neighbour_count(&self, slot: u32) -> usize {
        self.neighbour_count[slot as usize] as usize
    }

    /// Times `slot` was (re)allocated.
    pub fn generation(&self, slot: u32) -> u32 {
        self.generation[slot as usize]
    }

    /// Surface slots of the members of `slot`.
    pub fn members(&self, slot: u32) -> Members<'_> {
        Members {
            links: &self.links,
            at: self.head.get(slot as usize).copied().unwrap_or(NONE),
        }
    }

    /// Takes `slot` if it is free.
    pub(crate) fn claim(&mut self, slot: u32) -> bool {
        let s = slot as usize;
        if s >= self.capacity() || self.is_live(slot) {
            return false;
        }
        self.free_bits[s / 64] &= !(1 << (s % 64));
        self.generation[s] = self.generation[s].wrapping_add(1);
        self.head[s] = NONE;
        self.sums[s] = Sums::default();
        let h = s * self.classes;
        self.histogram[h..h + self.classes].fill(0);
        self.neighbour_count[s] = 0;
        self.live += 1;
        true
    }

    /// Takes `slot` back if it is free, keeping its generation: the supervoxel it held before
    /// (dissolved in this call) formed again from most of its members.
    pub(crate) fn reclaim(&mut self, slot: u32) -> bool {
        let taken = self.claim(slot);
        if taken {
            let g = &mut self.generation[slot as usize];
            *g = g.wrapping_sub(1);
        }
        taken
    }

    /// Takes the smallest free slot.
    pub(crate) fn allocate(&mut self) -> Option<u32> {
        let w = self.free_bits.iter().position(|&w| w != 0)?;
        let slot = (w * 64) as u32 + self.free_bits[w].trailing_zeros();
        self.claim(slot).then_some(slot)
    }

    /// Frees `slot` and empties its member list (clustering frees only empty slots).
    pub(crate) fn release(&mut self, slot: u32) {
        let s = slot as usize;
        if self.is_live(slot) {
            let mut at = self.head[s];
            while at != NONE {
                let l = &mut self.links[at as usize];
                l.owner = NONE;
                at = l.next;
            }
            self.free_bits[s / 64] |= 1 << (s % 64);
            self.head[s] = NONE;
            self.sums[s] = Sums::default();
            self.live -= 1;
        }
    }

    /// Asks the cache for `member`'s list links (see [`SurfaceSet::prefetch_slot`]).
    ///
    /// [`SurfaceSet::prefetch_slot`]: super::surface::SurfaceSet::prefetch_slot
    #[inline]
    pub(crate) fn prefetch_links(&self, member: u32) {
        crate::cpu::prefetch_at(&self.links, member as usize);
    }

    /// The supervoxel whose member list holds surface slot `member`.
    #[inline]
    pub(crate) fn owner(&self, member: u32) -> Option<u32> {
        let o = self.links.get(member as usize)?.owner;
        (o != NONE).then_some(o)
    }

    /// Prepends surface slot `member` (owned by none) to `slot`'s list and adds `c` to its
    /// sums and histogram.
    pub(crate) fn link_member(&mut self, slot: u32, member: u32, c: &Contribution) {
        let (s, m) = (slot as usize, member as usize);
        let head = self.head[s];
        if head != NONE {
            self.links[head as usize].prev = member;
        }
        self.links[m] = MemberLinks {
            next: head,
            prev: NONE,
            owner: slot,
        };
        self.head[s] = member;
        self.add(slot, c, 1);
    }

    /// Unlinks `member` from its owner's list, subtracting `c` (what it contributed when
    /// linked or last restated); returns the former owner.
    pub(crate) fn unlink_member(&mut self, member: u32, c: &Contribution) -> Option<u32> {
        let slot = self.owner(member)?;
        let m = member as usize;
        let MemberLinks { prev, next, .. } = self.links[m];
        match prev {
            NONE => self.head[slot as usize] = next,
            p => self.links[p as usize].next = next,
        }
        if next != NONE {
            self.links[next as usize].prev = prev;
        }
        self.links[m].owner = NONE;
        self.add(slot, c, -1);
        Some(slot)
    }

    /// Replaces `member`'s contribution `old` by `new` in its owner's sums; returns the owner.
    pub(crate) fn restate_member(
        &mut self,
        member: u32,
        old: &Contribution,
        new: &Contribution,
    ) -> Option<u32> {
        let slot = self.owner(member)?;
        self.sums[slot as usize].restate(old, new);
        self.count_class(slot, old.class, -1);
        self.count_class(slot, new.class, 1);
        Some(slot)
    }

    /// [`Self::restate_member`] for a member whose label alone changed, from class `from` to
    /// `to`: only its supervoxel's histogram moves (the sums would subtract and add the same
    /// index, normal and colour).
    pub(crate) fn relabel_member(
        &mut self,
        member: u32,
        from: Option<usize>,
        to: Option<usize>,
    ) -> Option<u32> {
        let slot = self.owner(member)?;
        self.count_class(slot, from, -1);
        self.count_class(slot, to, 1);
        Some(slot)
    }

    fn add(&mut self, slot: u32, c: &Contribution, sign: i64) {
        self.sums[slot as usize].apply(c, sign);
        self.count_class(slot, c.class, sign);
    }

    /// Adds (`sign` > 0) or removes one voxel of `class` in `slot`'s histogram.
    fn count_class(&mut self, slot: u32, class: Option<usize>, sign: i64) {
        if let Some(k) = class.filter(|&k| k < self.classes) {
            let h = &mut self.histogram[slot as usize * self.classes + k];
            *h = if sign > 0 {
                h.wrapping_add(1)
            } else {
                h.wrapping_sub(1)
            };
        }
    }

    /// Turns `slot`'s sums into centroid, mean normal and mean colour (O(1)).
    pub(crate) fn finish_stats(&mut self, slot: u32, voxel_size_m: f32) {
        let s = slot as usize;
        let [centroid, normal, rgb] = self.sums[s].means(voxel_size_m);
        self.centroid_m[s] = centroid;
        self.normal[s] = normal;
        self.rgb[s] = rgb;
    }

    /// Stores the neighbour array of `slot` from `adjacent` (already sorted, at most K used).
    pub(crate) fn set_neighbours(&mut self, slot: u32, adjacent: &[u32]) {
        let n = adjacent.len().min(self.k);
        let s = slot as usize * self.k;
        self.neighbours[s..s + n].copy_from_slice(&adjacent[..n]);
        self.neighbours[s + n..s + self.k].fill(slot);
        self.neighbour_count[slot as usize] = n as u8;
    }
}

/// Iterator over a supervoxel's member surface slots.
pub struct Members<'a> {
    links: &'a [MemberLinks],
    at: u32,
}

impl Iterator for Members<'_> {
    type Item = u32;
    fn next(&mut self) -> Option<u32> {
        if self.at == NONE {
            return None;
        }
        let s = self.at;
        self.at = self.links.get(s as usize).map_or(NONE, |l| l.next);
        Some(s)
    }
}

/// Test support for later stages, which cannot build members through clustering.
#[cfg(test)]
impl SupervoxelArena {
    /// Links surface slot `member` to `slot` with these snapshot values (voxel index, normal
    /// × 32767, RGB, class index) and updates the means for 1 cm voxels.
    pub(crate) fn link_test_member(
        &mut self,
        slot: u32,
        member: u32,
        index: [i32; 3],
        normal_q: [i16; 3],
        rgb: [u8; 3],
        class: Option<usize>,
    ) {
        let c = Contribution {
            index,
            normal_q,
            rgb,
            class,
        };
        self.link_member(slot, member, &c);
        self.finish_stats(slot, 0.01);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec::Vec;

    #[test]
    fn freed_slots_are_reused_smallest_first_with_a_new_generation() {
        let mut a = SupervoxelArena::new(70, 3, 2, 16).unwrap();
        let slots: Vec<u32> = (0..70).map(|_| a.allocate().unwrap()).collect();
        assert_eq!(slots, (0..70).collect::<Vec<u32>>());
        assert_eq!((a.allocate(), a.live_count()), (None, 70), "full: refused");
        a.link_test_member(65, 3, [1, 2, 3], [0, 0, 32767], [10; 3], Some(1));
        a.link_test_member(65, 7, [3, 2, 1], [0, 0, 32767], [30; 3], Some(1));
        assert_eq!(a.members(65).collect::<Vec<u32>>(), [7, 3]);
        assert_eq!((a.owner(3), a.count(65)), (Some(65), 2));
        assert_eq!(a.centroid_m(65), [0.02, 0.02, 0.02]);
        // Freed: 65 (in the second word of the free bits), then 2; 2 comes back first.
        a.release(65);
        a.release(2);
        assert_eq!(
            (a.owner(3), a.members(65).count(), a.live_count()),
            (None, 0, 68)
        );
        assert!(
            !a.is_live(65) && !a.claim(3),
            "a live slot cannot be claimed"
        );
        assert_eq!([a.generation(2), a.generation(65)], [1, 1]);
        assert_eq!(a.allocate(), Some(2));
        assert_eq!(a.allocate(), Some(65));
        assert_eq!(
            [a.generation(2), a.generation(65), a.generation(0)],
            [2, 2, 1]
        );
        // A reused slot starts empty: no members, zero sums and histogram.
        assert_eq!((a.count(65), a.histogram(65)), (0, &[0, 0][..]));
        // Taken back (a dissolved supervoxel formed again), a slot keeps its generation; a
        // live one cannot be.
        a.release(65);
        assert!(a.reclaim(65) && !a.reclaim(65) && !a.reclaim(70));
        assert_eq!((a.generation(65), a.live_count()), (2, 70));
    }

    #[test]
    fn neighbour_arrays_are_padded_with_the_slot_itself() {
        let mut a = SupervoxelArena::new(8, 4, 1, 8).unwrap();
        for slot in 0..8 {
            assert_eq!(a.allocate(), Some(slot));
        }
        a.set_neighbours(5, &[1, 6]);
        assert_eq!(
            (a.neighbours(5), a.neighbour_count(5)),
            (&[1, 6, 5, 5][..], 2)
        );
        a.set_neighbours(0, &[1, 2, 3, 4, 5, 6]);
        assert_eq!(
            (a.neighbours(0), a.neighbour_count(0)),
            (&[1, 2, 3, 4][..], 4)
        );
    }
}
