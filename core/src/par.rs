//! Deterministic parallel loops. With the `rayon` feature, index ranges are split in halves by
//! `rayon::join` (which made no allocation after warm-up here, unlike `par_chunks_mut`); without
//! it the same loop runs in order. Callers write disjoint outputs, so results never depend on the
//! thread count.
//!
//! Outputs split by index (a slice, fixed-size [`Chunks`] of one, or several of these zipped)
//! go through [`for_each_part`] and its shorthands [`for_each_chunk`] and [`fill`], in safe
//! code. Writes whose disjointness the indices alone do not show (indices from a de-duplicated
//! list, ranges from prefix sums, tiles of a matrix) go through [`Disjoint`], the one place
//! that shares a `&mut [T]` across threads.

use core::marker::PhantomData;
use core::ops::Range;
use core::ptr::NonNull;

/// Runs `f` on a worker thread of the rayon pool the caller is in (the global pool when it is
/// in none), so the parallel loops inside `f` start from a worker. Why: a loop started from a
/// thread outside the pool hands itself to the pool and waits for a worker to wake, about
/// 18 µs a loop here against 2 µs from a worker, and one stage update runs about twenty.
/// Without the `rayon` feature it just calls `f`.
pub fn on_worker<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    #[cfg(feature = "rayon")]
    return rayon::scope(|_| f());
    #[cfg(not(feature = "rayon"))]
    f()
}

/// Runs `f(i)` for every `i` in `0..n`. Ranges of at most `grain` indices run sequentially.
pub fn for_each_index<F>(n: usize, grain: usize, f: &F)
where
    F: Fn(usize) + Sync,
{
    split(0, n, grain.max(1), f);
}

#[cfg(feature = "rayon")]
fn split<F: Fn(usize) + Sync>(lo: usize, hi: usize, grain: usize, f: &F) {
    if hi - lo <= grain {
        (lo..hi).for_each(f);
    } else {
        let mid = lo + (hi - lo) / 2;
        rayon::join(|| split(lo, mid, grain, f), || split(mid, hi, grain, f));
    }
}

#[cfg(not(feature = "rayon"))]
fn split<F: Fn(usize) + Sync>(lo: usize, hi: usize, _grain: usize, f: &F) {
    (lo..hi).for_each(f);
}

/// Outputs that a parallel loop hands out by index, each index its own part: a slice (element
/// `i` to index `i`), [`Chunks`] of one, or a tuple of these, zipped (as long as the shortest,
/// like `Iterator::zip`). Why: the parts come from `split_at_mut` and slice iterators, so tasks
/// writing per-index outputs (rows of an image, a record per voxel in several arrays) need no
/// unsafe code, and a run of indices walks its outputs with one counter.
pub trait Parts: Send + Sized {
    /// What one index receives.
    type Part;
    /// The parts in index order.
    type Iter: Iterator<Item = Self::Part>;
    /// Number of indices.
    #[cfg_attr(not(feature = "rayon"), allow(dead_code, reason = "only rayon splits"))]
    fn count(&self) -> usize;
    /// The parts of indices `..index` and `index..` (`index <= count()`).
    #[cfg_attr(not(feature = "rayon"), allow(dead_code, reason = "only rayon splits"))]
    fn split_at(self, index: usize) -> (Self, Self);
    /// The parts in index order.
    fn into_parts(self) -> Self::Iter;
}

impl<'a, T: Send> Parts for &'a mut [T] {
    type Part = &'a mut T;
    type Iter = core::slice::IterMut<'a, T>;

    fn count(&self) -> usize {
        self.len()
    }

    fn split_at(self, index: usize) -> (Self, Self) {
        self.split_at_mut(index)
    }

    fn into_parts(self) -> Self::Iter {
        self.iter_mut()
    }
}

/// A slice cut into `len`-long chunks, one per index (the last may be shorter).
pub struct Chunks<'a, T> {
    slice: &'a mut [T],
    len: usize,
}

impl<'a, T> Chunks<'a, T> {
    /// `slice` in chunks of `len` (at least 1) elements.
    pub fn new(slice: &'a mut [T], len: usize) -> Self {
        Chunks {
            slice,
            len: len.max(1),
        }
    }
}

impl<'a, T: Send> Parts for Chunks<'a, T> {
    type Part = &'a mut [T];
    type Iter = core::slice::ChunksMut<'a, T>;

    fn count(&self) -> usize {
        self.slice.len().div_ceil(self.len)
    }

    fn split_at(self, index: usize) -> (Self, Self) {
        let at = index.saturating_mul(self.len).min(self.slice.len());
        let (a, b) = self.slice.split_at_mut(at);
        (Chunks::new(a, self.len), Chunks::new(b, self.len))
    }

    fn into_parts(self) -> Self::Iter {
        self.slice.chunks_mut(self.len)
    }
}

/// `Zip<Zip<A, B>, C>` and so on: the parts of a tuple, zipped left to right.
macro_rules! nested_zip {
    ($a:ty) => { $a };
    ($a:ty, $b:ty $(, $rest:ty)*) => { nested_zip!(core::iter::Zip<$a, $b> $(, $rest)*) };
}

/// `((a, b), c)` and so on: what [`nested_zip!`] yields, as a type or a pattern.
macro_rules! nested_tuple {
    ($a:ty) => { $a };
    ($a:ty, $b:ty $(, $rest:ty)*) => { nested_tuple!(($a, $b) $(, $rest)*) };
}
macro_rules! nested_pattern {
    ($a:pat) => { $a };
    ($a:pat, $b:pat $(, $rest:pat)*) => { nested_pattern!(($a, $b) $(, $rest)*) };
}

macro_rules! zipped_parts {
    ($first:ident $first_i:tt $(, $p:ident $i:tt)+) => {
        impl<$first: Parts $(, $p: Parts)+> Parts for ($first, $($p,)+) {
            type Part = ($first::Part, $($p::Part,)+);
            type Iter = core::iter::Map<
                nested_zip!($first::Iter $(, $p::Iter)+),
                fn(nested_tuple!($first::Part $(, $p::Part)+)) -> Self::Part,
            >;

            fn count(&self) -> usize {
                let n = self.$first_i.count();
                $(let n = n.min(self.$i.count());)+
                n
            }

            fn split_at(self, index: usize) -> (Self, Self) {
                let halves = (self.$first_i.split_at(index), $(self.$i.split_at(index),)+);
                (
                    (halves.$first_i.0, $(halves.$i.0,)+),
                    (halves.$first_i.1, $(halves.$i.1,)+),
                )
            }

            #[allow(non_snake_case)]
            fn into_parts(self) -> Self::Iter {
                self.$first_i.into_parts()
                    $(.zip(self.$i.into_parts()))+
                    .map(|nested_pattern!($first $(, $p)+)| ($first, $($p,)+))
            }
        }
    };
}

zipped_parts!(A 0, B 1);
zipped_parts!(A 0, B 1, C 2);
zipped_parts!(A 0, B 1, C 2, D 3);
zipped_parts!(A 0, B 1, C 2, D 3, E 4);
zipped_parts!(A 0, B 1, C 2, D 3, E 4, F 5);

/// Runs `f(i, part)` for every index of `parts`, splitting as [`for_each_index`] splits
/// ranges: runs of at most `grain` indices run sequentially.
pub fn for_each_part<P, F>(parts: P, grain: usize, f: &F)
where
    P: Parts,
    F: Fn(usize, P::Part) + Sync,
{
    parts_from(0, parts, grain.max(1), f);
}

fn parts_from<P, F>(first: usize, parts: P, grain: usize, f: &F)
where
    P: Parts,
    F: Fn(usize, P::Part) + Sync,
{
    #[cfg(feature = "rayon")]
    {
        let count = parts.count();
        if count > grain {
            let mid = count / 2;
            let (a, b) = parts.split_at(mid);
            rayon::join(
                || parts_from(first, a, grain, f),
                || parts_from(first + mid, b, grain, f),
            );
            return;
        }
    }
    #[cfg(not(feature = "rayon"))]
    let _ = grain;
    for (k, part) in parts.into_parts().enumerate() {
        f(first + k, part);
    }
}

/// Runs `f(c, chunk)` for each `chunk`-long piece `c` of `out` (the last may be shorter),
/// as [`for_each_part`] over [`Chunks`]. Why: most parallel per-frame loops write one value or
/// one fixed-size record per index.
pub fn for_each_chunk<T, F>(out: &mut [T], chunk: usize, grain: usize, f: &F)
where
    T: Send,
    F: Fn(usize, &mut [T]) + Sync,
{
    for_each_part(Chunks::new(out, chunk), grain, f);
}

/// Writes `out[i] = f(i)` for every index, in parallel as [`for_each_part`].
pub fn fill<T, F>(out: &mut [T], grain: usize, f: &F)
where
    T: Send,
    F: Fn(usize) -> T + Sync,
{
    for_each_part(out, grain, &|i, o: &mut T| *o = f(i));
}

/// A `&mut [T]` shared by parallel tasks that each claim their own elements, for splits the
/// indices alone do not show: an element of a de-duplicated index list, a range placed by
/// prefix sums (and, unclaimed, the tiles of [`Self::raw_range`]). Every access is
/// bounds-checked. A claim is meant to be taken once per writer: debug builds record the first
/// 64 claims inside the writer (atomics: no allocation, no lock) and panic when any claim
/// overlaps a recorded one, even one long released, which catches two tasks given the same
/// element whatever the timing; later claims are checked against those 64 only. Release builds
/// record nothing, so an access costs its bounds check.
pub struct Disjoint<'a, T> {
    ptr: NonNull<T>,
    len: usize,
    #[cfg(debug_assertions)]
    claims: Claims,
    borrow: PhantomData<&'a mut [T]>,
}

// SAFETY: a `Disjoint` stands for the `&'a mut [T]` it was made from, and its claims hand
// disjoint parts of that slice to other threads, as `split_at_mut` does for `rayon::join`:
// sound whenever `&mut T` may move between threads, that is for `T: Send`. Nothing reads
// through a shared `Disjoint` but the claims' owners, so `T: Sync` is not needed.
unsafe impl<T: Send> Send for Disjoint<'_, T> {}
// SAFETY: as for `Send` above: sharing the writer shares only the right to claim.
unsafe impl<T: Send> Sync for Disjoint<'_, T> {}

impl<'a, T> Disjoint<'a, T> {
    /// Shares `slice` for disjoint writes while the writer lives.
    pub fn new(slice: &'a mut [T]) -> Self {
        Disjoint {
            len: slice.len(),
            ptr: NonNull::from(slice).cast(),
            #[cfg(debug_assertions)]
            claims: Claims::new(),
            borrow: PhantomData,
        }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Claims the elements in `range`.
    ///
    /// # Safety
    /// No other reference to these elements (from another claim of this writer) may be live
    /// while the returned one is.
    ///
    /// # Panics
    /// When `range` does not lie inside the slice, and in debug builds when it overlaps a
    /// recorded claim.
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn range_mut(&self, range: Range<usize>) -> &mut [T] {
        assert!(
            range.start <= range.end && range.end <= self.len,
            "claim {range:?} outside 0..{}",
            self.len
        );
        #[cfg(debug_assertions)]
        self.claims.claim(&range);
        // SAFETY: `range` lies inside the slice (checked) and no other live reference reaches
        // its elements (the caller's contract).
        unsafe { core::slice::from_raw_parts_mut(self.ptr.as_ptr().add(range.start), range.len()) }
    }

    /// Claims element `index`.
    ///
    /// # Safety
    /// As [`Self::range_mut`] for `index..index + 1`.
    ///
    /// # Panics
    /// As [`Self::range_mut`].
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn get_mut(&self, index: usize) -> &mut T {
        assert!(index < self.len, "claim {index} outside 0..{}", self.len);
        #[cfg(debug_assertions)]
        self.claims.claim(&(index..index + 1));
        // SAFETY: `index` lies inside the slice (checked) and no other live reference reaches
        // its element (the caller's contract).
        unsafe { &mut *self.ptr.as_ptr().add(index) }
    }

    /// Pointer to the start of `range`, which must lie inside the slice; nothing is claimed or
    /// recorded. For writes the caller keeps disjoint without a claim (a tile of a row-major
    /// matrix, whose rows other tiles share) and for prefetches.
    ///
    /// # Panics
    /// When `range` does not lie inside the slice.
    pub fn raw_range(&self, range: Range<usize>) -> *mut T {
        assert!(
            range.start <= range.end && range.end <= self.len,
            "range {range:?} outside 0..{}",
            self.len
        );
        self.ptr.as_ptr().wrapping_add(range.start)
    }
}

/// Claims a debug build records per [`Disjoint`]: enough to check the tests' small inputs whole.
#[cfg(debug_assertions)]
const RECORDED_CLAIMS: usize = 64;

/// The first [`RECORDED_CLAIMS`] claims of a writer as `[start, end)` pairs (`end == 0`: not
/// recorded yet). A claim stores itself, then compares against all others: of two overlapping
/// claims made at once, the later store is seen by the other's comparison (sequentially
/// consistent atomics), so one of them panics.
#[cfg(debug_assertions)]
struct Claims {
    taken: core::sync::atomic::AtomicUsize,
    ranges: [[core::sync::atomic::AtomicUsize; 2]; RECORDED_CLAIMS],
}

#[cfg(debug_assertions)]
impl Claims {
    fn new() -> Self {
        use core::sync::atomic::AtomicUsize;
        Claims {
            taken: AtomicUsize::new(0),
            ranges: [const { [AtomicUsize::new(0), AtomicUsize::new(0)] }; RECORDED_CLAIMS],
        }
    }

    /// Records `range` if there is room and panics if it overlaps a recorded claim.
    fn claim(&self, range: &Range<usize>) {
        use core::sync::atomic::Ordering::SeqCst;
        if range.is_empty() {
            return;
        }
        let own = self.taken.fetch_add(1, SeqCst);
        if let Some([start, end]) = self.ranges.get(own) {
            start.store(range.start, SeqCst);
            end.store(range.end, SeqCst);
        }
        for (i, [start, end]) in self.ranges.iter().enumerate() {
            let end = end.load(SeqCst);
            if i == own || end == 0 {
                continue;
            }
            let start = start.load(SeqCst);
            assert!(
                range.end <= start || end <= range.start,
                "claim {range:?} overlaps claim {start}..{end}"
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fill_writes_every_index_once() {
        let mut out = [0usize; 1000];
        super::fill(&mut out, 7, &|i| 3 * i + 1);
        assert!(out.iter().enumerate().all(|(i, &v)| v == 3 * i + 1));
        let mut rows = [0usize; 3 * 101 + 2];
        super::for_each_chunk(&mut rows, 3, 5, &|c, row: &mut [usize]| {
            row.iter_mut()
                .enumerate()
                .for_each(|(j, v)| *v = 10 * c + j)
        });
        assert!(rows
            .iter()
            .enumerate()
            .all(|(i, &v)| v == 10 * (i / 3) + i % 3));
    }

    #[test]
    fn zipped_parts_stop_at_the_shortest() {
        let (mut rows, mut counts, mut spare) = ([0usize; 4 * 50], [0u8; 60], [0u16; 50]);
        let parts = (Chunks::new(&mut rows, 4), &mut counts[..], &mut spare[..]);
        assert_eq!(parts.count(), 50);
        for_each_part(parts, 3, &|i,
                                  (row, count, s): (
            &mut [usize],
            &mut u8,
            &mut u16,
        )| {
            row.fill(i);
            *count = i as u8 + 1;
            *s = 2 * i as u16;
        });
        assert!(rows.iter().enumerate().all(|(j, &v)| v == j / 4));
        assert!(counts[..50]
            .iter()
            .enumerate()
            .all(|(i, &c)| c as usize == i + 1));
        assert!(counts[50..].iter().all(|&c| c == 0));
        assert!(spare.iter().enumerate().all(|(i, &s)| s as usize == 2 * i));
    }

    #[test]
    fn disjoint_claims_write_their_own_elements() {
        // Ranges placed by prefix sums over lengths 0, 1, 2, ..., and single elements in a
        // permuted order: more claims than are recorded, none overlapping.
        let lengths: [usize; 20] = core::array::from_fn(|i| i);
        let starts: [usize; 20] = core::array::from_fn(|i| lengths[..i].iter().sum());
        let mut ranges = [0usize; 190];
        let writer = Disjoint::new(&mut ranges);
        for_each_index(20, 1, &|i| {
            // SAFETY: the prefix sums make the ranges disjoint.
            let part = unsafe { writer.range_mut(starts[i]..starts[i] + lengths[i]) };
            part.fill(i);
        });
        assert!((0..20).all(|i| ranges[starts[i]..][..i].iter().all(|&v| v == i)));
        let mut items = [0usize; 200];
        let writer = Disjoint::new(&mut items);
        for_each_index(200, 8, &|i| {
            // SAFETY: 7 is coprime to 200, so `7 i mod 200` visits each index once.
            *unsafe { writer.get_mut(7 * i % 200) } = i;
        });
        assert!((0..200).all(|i| items[7 * i % 200] == i));
    }

    #[test]
    #[should_panic(expected = "outside")]
    fn a_claim_past_the_end_panics() {
        let mut items = [0u8; 4];
        let writer = Disjoint::new(&mut items);
        // SAFETY: the only claim.
        let _ = unsafe { writer.range_mut(2..5) };
    }

    #[test]
    #[cfg(debug_assertions)]
    #[should_panic(expected = "overlaps")]
    fn debug_builds_catch_a_claim_overlapping_an_earlier_one() {
        let mut items = [0u8; 200];
        let writer = Disjoint::new(&mut items);
        for i in 0..100 {
            // SAFETY: each claim's reference is dropped before the next is taken.
            *unsafe { writer.get_mut(2 * i) } = 1;
        }
        // SAFETY: element 40's reference is gone, so this is sound; but a second claim of an
        // element is what debug builds catch.
        let _ = unsafe { writer.range_mut(39..42) };
    }
}
