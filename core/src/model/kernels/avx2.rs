//! AVX2+FMA dense kernel: 4 rows × 16 columns per tile in 8 accumulators, one broadcast of `A`
//! and two loads of the packed panel per input. Per output element it performs the same fused
//! multiply-adds in the same order as [`super::scalar`], so both give the same bits. (The
//! kernel of x86 CPUs without AVX-512; see [`super::avx512`].)

use super::{Activation, PackedDense, PANEL};
use core::arch::x86_64::*;
use core::ops::Range;

/// Writes columns `panels` of `c = act(a · layer + bias)` for `rows` rows (see [`super`]).
///
/// # Safety
/// The CPU must support AVX2 and FMA (guaranteed by [`super::Kernel::avx2`]); `a` holds
/// `rows × inputs` values; `c` is valid for writes of `rows × outputs` values (row stride
/// `outputs`) that no other thread touches during the call.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn dense_block(
    layer: &PackedDense,
    act: Activation,
    a: &[f32],
    rows: usize,
    c: *mut f32,
    panels: Range<usize>,
) {
    let (k, n) = (layer.inputs(), layer.outputs());
    if k == 0 || n == 0 || a.len() < rows * k {
        return;
    }
    for p in panels {
        let (panel, bias) = (layer.panel(p), layer.bias_panel(p));
        if panel.len() < k * PANEL || bias.len() < PANEL {
            return;
        }
        let col = p * PANEL;
        let width = n.saturating_sub(col).min(PANEL);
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
                    c.add(r * n + col),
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
                    c.add(r * n + col),
                    width,
                )
            };
            r += 1;
        }
    }
}

/// Bias, activation and store of one 16-wide accumulator pair into `c[0..width]`.
#[inline(always)]
unsafe fn finish(lo: __m256, hi: __m256, bias: &[f32], act: Activation, c: *mut f32, width: usize) {
    // SAFETY: the caller's contract: AVX2 available; `bias` has PANEL values; `c[0..width]` is writable.
    unsafe {
        let mut lo = _mm256_add_ps(lo, _mm256_loadu_ps(bias.as_ptr()));
        let mut hi = _mm256_add_ps(hi, _mm256_loadu_ps(bias.as_ptr().add(8)));
        if act == Activation::Relu {
            lo = _mm256_max_ps(lo, _mm256_setzero_ps());
            hi = _mm256_max_ps(hi, _mm256_setzero_ps());
        }
        if width == PANEL {
            _mm256_storeu_ps(c, lo);
            _mm256_storeu_ps(c.add(8), hi);
        } else {
            let mut tmp = [0.0f32; PANEL];
            _mm256_storeu_ps(tmp.as_mut_ptr(), lo);
            _mm256_storeu_ps(tmp.as_mut_ptr().add(8), hi);
            core::ptr::copy_nonoverlapping(tmp.as_ptr(), c, width);
        }
    }
}

/// Four rows starting at `a` (row stride `k`) against one panel, into `c` (row stride `n`).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn tile4(
    a: *const f32,
    k: usize,
    panel: &[f32],
    bias: &[f32],
    act: Activation,
    c: *mut f32,
    n: usize,
    width: usize,
) {
    // SAFETY: the caller's contract: 4 rows of `k` inputs at `a`; `panel` holds k × PANEL values.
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
            finish(acc[2 * r], acc[2 * r + 1], bias, act, c.add(r * n), width);
        }
    }
}

/// One row at `a` against one panel.
#[inline(always)]
unsafe fn tile1(
    a: *const f32,
    k: usize,
    panel: &[f32],
    bias: &[f32],
    act: Activation,
    c: *mut f32,
    width: usize,
) {
    // SAFETY: the caller's contract: one row of `k` inputs at `a`; `panel` holds k × PANEL values.
    unsafe {
        let (mut lo, mut hi) = (_mm256_setzero_ps(), _mm256_setzero_ps());
        let b = panel.as_ptr();
        for i in 0..k {
            let x = _mm256_broadcast_ss(&*a.add(i));
            lo = _mm256_fmadd_ps(x, _mm256_loadu_ps(b.add(i * PANEL)), lo);
            hi = _mm256_fmadd_ps(x, _mm256_loadu_ps(b.add(i * PANEL + 8)), hi);
        }
        finish(lo, hi, bias, act, c, width);
    }
}
