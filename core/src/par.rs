//! Deterministic parallel loops. With the `rayon` feature, index ranges are split in halves by
//! `rayon::join` (which made no allocation after warm-up here, unlike `par_chunks_mut`); without
//! it the same loop runs in order. Callers write disjoint outputs, so results never depend on the
//! thread count.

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

/// Runs `f(c, chunk)` for each `chunk`-long piece `c` of `out` (the last may be shorter),
/// splitting as [`for_each_index`] splits ranges. Why: most parallel per-frame loops write one
/// value or one fixed-size record per index, and this does it without a raw-pointer wrapper.
pub fn for_each_chunk<T, F>(out: &mut [T], chunk: usize, grain: usize, f: &F)
where
    T: Send,
    F: Fn(usize, &mut [T]) + Sync,
{
    chunks_from(0, out, chunk.max(1), grain.max(1), f);
}

/// Writes `out[i] = f(i)` for every index, in parallel as [`for_each_chunk`].
pub fn fill<T, F>(out: &mut [T], grain: usize, f: &F)
where
    T: Send,
    F: Fn(usize) -> T + Sync,
{
    for_each_chunk(out, 1, grain, &|i, o: &mut [T]| o[0] = f(i));
}

fn chunks_from<T, F>(first: usize, out: &mut [T], chunk: usize, grain: usize, f: &F)
where
    T: Send,
    F: Fn(usize, &mut [T]) + Sync,
{
    #[cfg(feature = "rayon")]
    {
        let count = out.len().div_ceil(chunk);
        if count > grain {
            let (a, b) = out.split_at_mut(count / 2 * chunk);
            let mid = first + count / 2;
            rayon::join(
                || chunks_from(first, a, chunk, grain, f),
                || chunks_from(mid, b, chunk, grain, f),
            );
            return;
        }
    }
    #[cfg(not(feature = "rayon"))]
    let _ = grain;
    for (c, piece) in out.chunks_mut(chunk).enumerate() {
        f(first + c, piece);
    }
}

#[cfg(test)]
mod tests {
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
}
