//! AVX2+FMA dense kernel: 4 rows × 16 columns per tile in 8 accumulators, one broadcast of `A`
//! and two loads of the packed panel per input. Per output element it performs the same fused
//! multiply-adds in the same order as [`super::scalar`], so both give the same bits.

use super::{Activation, PackedDense, PANEL};
use core::arch::x86_64::*;

/// Computes `c = act(a · layer + bias)` for `c.len() / outputs` rows (see [`super`]).
///
/// # Safety
/// The CPU must support AVX2 and FMA (guaranteed by [`super::Kernel::avx2`]).
#[target_feature(enable = "avx2,fma")]
pub unsafe fn dense_rows(layer: &PackedDense, act: Activation, a: &[f32], c: &mut [f32]) {
    let (k, n) = (layer.inputs(), layer.outputs());
    if k == 0 || n == 0 {
        return;
    }
    let rows = (a.len() / k).min(c.len() / n);
    let tiles = layer.panels().zip(layer.bias_panels()).enumerate();
    for (p, (panel, bias)) in tiles {
        let col = p * PANEL;
        let width = (n - col).min(PANEL);
        let mut r = 0;
        while r + 4 <= rows {
            // SAFETY: rows r..r+4 are inside `a` and `c`, columns col..col+width inside a row.
            unsafe {
                tile4(
                    a.as_ptr().add(r * k),
                    k,
                    panel,
                    bias,
                    act,
                    c,
                    r * n + col,
                    n,
                    width,
                )
            };
            r += 4;
        }
        while r < rows {
            // SAFETY: as above for one row.
            unsafe {
                tile1(
                    a.as_ptr().add(r * k),
                    k,
                    panel,
                    bias,
                    act,
                    c,
                    r * n + col,
                    width,
                )
            };
            r += 1;
        }
    }
}

/// Bias, activation and store of one 16-wide accumulator pair into `c[at..at + width]`.
#[inline(always)]
unsafe fn finish(
    lo: __m256,
    hi: __m256,
    bias: &[f32],
    act: Activation,
    c: &mut [f32],
    at: usize,
    width: usize,
) {
    // SAFETY (caller): AVX2 available; `bias` has PANEL values; `c[at..at + width]` exists.
    unsafe {
        let mut lo = _mm256_add_ps(lo, _mm256_loadu_ps(bias.as_ptr()));
        let mut hi = _mm256_add_ps(hi, _mm256_loadu_ps(bias.as_ptr().add(8)));
        if act == Activation::Relu {
            lo = _mm256_max_ps(lo, _mm256_setzero_ps());
            hi = _mm256_max_ps(hi, _mm256_setzero_ps());
        }
        if width == PANEL {
            _mm256_storeu_ps(c.as_mut_ptr().add(at), lo);
            _mm256_storeu_ps(c.as_mut_ptr().add(at + 8), hi);
        } else {
            let mut tmp = [0.0f32; PANEL];
            _mm256_storeu_ps(tmp.as_mut_ptr(), lo);
            _mm256_storeu_ps(tmp.as_mut_ptr().add(8), hi);
            c[at..at + width].copy_from_slice(&tmp[..width]);
        }
    }
}

/// Four rows starting at `a` (row stride `k`) against one panel.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn tile4(
    a: *const f32,
    k: usize,
    panel: &[f32],
    bias: &[f32],
    act: Activation,
    c: &mut [f32],
    at: usize,
    n: usize,
    width: usize,
) {
    // SAFETY (caller): 4 rows of `k` inputs at `a`; `panel` holds k × PANEL values.
    unsafe {
        let mut acc = [_mm256_setzero_ps(); 8];
        let b = panel.as_ptr();
        for i in 0..k {
            let b0 = _mm256_loadu_ps(b.add(i * PANEL));
            let b1 = _mm256_loadu_ps(b.add(i * PANEL + 8));
            for r in 0..4 {
                let x = _mm256_broadcast_ss(&*a.add(r * k + i));
                acc[2 * r] = _mm256_fmadd_ps(x, b0, acc[2 * r]);
                acc[2 * r + 1] = _mm256_fmadd_ps(x, b1, acc[2 * r + 1]);
            }
        }
        for r in 0..4 {
            finish(acc[2 * r], acc[2 * r + 1], bias, act, c, at + r * n, width);
        }
    }
}

/// One row at `a` against one panel.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn tile1(
    a: *const f32,
    k: usize,
    panel: &[f32],
    bias: &[f32],
    act: Activation,
    c: &mut [f32],
    at: usize,
    width: usize,
) {
    // SAFETY (caller): one row of `k` inputs at `a`; `panel` holds k × PANEL values.
    unsafe {
        let (mut lo, mut hi) = (_mm256_setzero_ps(), _mm256_setzero_ps());
        let b = panel.as_ptr();
        for i in 0..k {
            let x = _mm256_broadcast_ss(&*a.add(i));
            lo = _mm256_fmadd_ps(x, _mm256_loadu_ps(b.add(i * PANEL)), lo);
            hi = _mm256_fmadd_ps(x, _mm256_loadu_ps(b.add(i * PANEL + 8)), hi);
        }
        finish(lo, hi, bias, act, c, at, width);
    }
}

#[cfg(test)]
mod tests {
    use super::super::{scalar, Kernel};
    use super::*;
    use proptest::prelude::*;

    fn values(seed: u32, len: usize) -> alloc::vec::Vec<f32> {
        let mut s = seed.wrapping_mul(2_654_435_761).max(1);
        (0..len)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                (s as f32 / u32::MAX as f32) * 2.0 - 1.0
            })
            .collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// SIMD and scalar agree on random shapes, including partial tiles and panels.
        #[test]
        fn avx2_matches_scalar(rows in 0usize..23, k in 1usize..70, n in 1usize..50, seed in 1u32..1000, relu in any::<bool>()) {
            let Some(kernel) = Kernel::avx2() else { return Ok(()); };
            let layer = PackedDense::pack(k, n, &values(seed, k * n), &values(seed + 7, n)).unwrap();
            let a = values(seed + 13, rows * k);
            let act = if relu { Activation::Relu } else { Activation::Identity };
            let (mut c_simd, mut c_scalar) = (alloc::vec![0.0; rows * n], alloc::vec![0.0; rows * n]);
            kernel.dense_rows(&layer, act, &a, &mut c_simd);
            scalar::dense_rows(&layer, act, &a, &mut c_scalar);
            for (s, r) in c_simd.iter().zip(&c_scalar) {
                prop_assert!((s - r).abs() <= 1e-5 * r.abs().max(1e-30), "{s} vs {r}");
            }
            // Same fused multiply-adds in the same order: the bits agree too.
            prop_assert_eq!(c_simd, c_scalar);
        }
    }
}
