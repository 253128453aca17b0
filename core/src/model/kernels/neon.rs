//! aarch64 NEON dense kernel: 4 rows × 16 columns per tile in 16 accumulators, one broadcast of
//! `A` and four loads of the packed panel per input. Per output element it performs the same
//! fused multiply-adds (`fmla`) in the same order as [`super::scalar`], so both give the same
//! bits.

use super::{Activation, PackedDense, PANEL};
use core::arch::aarch64::*;
use core::ops::Range;

/// Writes columns `panels` of `c = act(a · layer + bias)` for `rows` rows (see [`super`]).
///
/// # Safety
/// The CPU must support NEON (guaranteed by [`super::Kernel::neon`]); `a` holds
/// `rows × inputs` values; `c` is valid for writes of `rows × outputs` values (row stride
/// `outputs`) that no other thread touches during the call.
#[target_feature(enable = "neon")]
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
                tile::<4>(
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
                tile::<1>(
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
            r += 1;
        }
    }
}

/// `R` rows starting at `a` (row stride `k`) against one panel, into `c` (row stride `n`):
/// the accumulators of row `r` are `acc[r]`, four vectors of 4 columns.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn tile<const R: usize>(
    a: *const f32,
    k: usize,
    panel: &[f32],
    bias: &[f32],
    act: Activation,
    c: *mut f32,
    n: usize,
    width: usize,
) {
    // SAFETY: the caller's contract: NEON available; R rows of `k` inputs at `a`; `panel` holds
    // k × PANEL values and `bias` PANEL values; `c[r·n..r·n + width]` is writable for r < R.
    unsafe {
        let mut acc = [[vdupq_n_f32(0.0); 4]; R];
        let b = panel.as_ptr();
        for i in 0..k {
            let w: [float32x4_t; 4] = core::array::from_fn(|q| vld1q_f32(b.add(i * PANEL + 4 * q)));
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let x = vdupq_n_f32(*a.add(r * k + i));
                for (acc_q, &w_q) in acc_r.iter_mut().zip(&w) {
                    *acc_q = vfmaq_f32(*acc_q, x, w_q);
                }
            }
        }
        let zero = vdupq_n_f32(0.0);
        for (r, acc_r) in acc.iter().enumerate() {
            let mut out = [0.0f32; PANEL];
            for (q, &acc_q) in acc_r.iter().enumerate() {
                let mut v = vaddq_f32(acc_q, vld1q_f32(bias.as_ptr().add(4 * q)));
                if act == Activation::Relu {
                    // `x > 0 ? x : 0`, as `Activation::apply` (NaN and -0.0 become +0.0).
                    v = vbslq_f32(vcgtq_f32(v, zero), v, zero);
                }
                vst1q_f32(out.as_mut_ptr().add(4 * q), v);
            }
            core::ptr::copy_nonoverlapping(out.as_ptr(), c.add(r * n), width);
        }
    }
}
