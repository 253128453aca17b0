//! Deterministic parallel loops. With the `rayon` feature, index ranges are split in halves by
//! `rayon::join` (which made no allocation after warm-up here, unlike `par_chunks_mut`); without
//! it the same loop runs in order. Callers write disjoint outputs, so results never depend on the
//! thread count.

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
