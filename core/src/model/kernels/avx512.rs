//! AVX-512F dense kernel: tiles of `MR` rows × two panels (32 columns) in 24 zmm
//! accumulators, with the inputs cut into blocks of `KC` so a tile's two panel slices
//! (KC × 32 floats = 32 KB) are read from L1 by every row tile of the task. Partial sums wait
//! in a per-task buffer between input blocks; per output element the fused multiply-adds run
//! in input order from 0, exactly as in [`super::scalar`], so the bits agree.

use super::{Activation, PackedDense, PANEL, ROW_BLOCK, TASK_PANELS};
use core::arch::x86_64::*;
use core::ops::Range;

/// Rows per register tile: 12 rows × 2 panels = 24 accumulators, plus 2 panel registers and
/// a broadcast, within the 32 zmm registers; 14 loads per 24 FMAs. (Measured on the
/// 1000×1856×1024 layer: 8 rows ran about 1.3× slower, 14 rows no faster than 12.)
const MR: usize = 12;

/// Inputs per block: the two panel slices of a block fill 32 KB of the 48 KB L1.
const KC: usize = 256;

/// Columns of one task's partial-sum rows.
const TASK_COLS: usize = TASK_PANELS * PANEL;

/// Writes columns `panels` of `c = act(a · layer + bias)` for `rows` rows (see [`super`]).
///
/// # Safety
/// The CPU must support AVX-512F (guaranteed by [`super::Kernel::avx512`]); `a` holds
/// `rows × inputs` values; `c` is valid for writes of `rows × outputs` values (row stride
/// `outputs`) that no other thread touches during the call.
#[target_feature(enable = "avx512f")]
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
    let mut p = panels.start;
    while p < panels.end {
        if layer.panel(p).is_empty() {
            return;
        }
        let pair = p + 1 < panels.end && !layer.panel(p + 1).is_empty();
        let mut r0 = 0;
        while r0 < rows {
            let r1 = (r0 + ROW_BLOCK).min(rows);
            // SAFETY: rows r0..r1 of `a` and `c` exist; panels p (and p + 1) are packed.
            unsafe {
                if pair {
                    rows_x_panels::<2>(layer, act, &a[r0 * k..r1 * k], r1 - r0, c.add(r0 * n), p)
                } else {
                    rows_x_panels::<1>(layer, act, &a[r0 * k..r1 * k], r1 - r0, c.add(r0 * n), p)
                }
            };
            r0 = r1;
        }
        p += if pair { 2 } else { 1 };
    }
}

/// `rows ≤ ROW_BLOCK` rows against panels `p..p + NP`, input block by input block.
#[target_feature(enable = "avx512f")]
unsafe fn rows_x_panels<const NP: usize>(
    layer: &PackedDense,
    act: Activation,
    a: &[f32],
    rows: usize,
    c: *mut f32,
    p: usize,
) {
    let (k, n) = (layer.inputs(), layer.outputs());
    let mut panel = [core::ptr::null::<f32>(); NP];
    for (j, ptr) in panel.iter_mut().enumerate() {
        *ptr = layer.panel(p + j).as_ptr();
    }
    let mut partial = [[0.0f32; TASK_COLS]; ROW_BLOCK];
    let mut i0 = 0;
    while i0 < k {
        let i1 = (i0 + KC).min(k);
        let mut r = 0;
        // SAFETY: rows r..r+MR (or r) are inside `a` and `partial`; inputs i0..i1 < k.
        unsafe {
            while r + MR <= rows {
                tile::<MR, NP>(a.as_ptr().add(r * k), k, &panel, i0..i1, &mut partial[r..]);
                r += MR;
            }
            while r + 4 <= rows {
                tile::<4, NP>(a.as_ptr().add(r * k), k, &panel, i0..i1, &mut partial[r..]);
                r += 4;
            }
            while r < rows {
                tile::<1, NP>(a.as_ptr().add(r * k), k, &panel, i0..i1, &mut partial[r..]);
                r += 1;
            }
        }
        i0 = i1;
    }
    for (r, sums) in partial.iter().take(rows).enumerate() {
        for j in 0..NP {
            let col = (p + j) * PANEL;
            let width = n.saturating_sub(col).min(PANEL);
            let bias = layer.bias_panel(p + j);
            let mut out = [0.0f32; PANEL];
            for ((o, &s), &b) in out.iter_mut().zip(&sums[j * PANEL..]).zip(bias) {
                *o = act.apply(s + b);
            }
            // SAFETY: row r < rows and columns col..col + width < outputs (caller's contract).
            unsafe { core::ptr::copy_nonoverlapping(out.as_ptr(), c.add(r * n + col), width) };
        }
    }
}

/// Adds inputs `inputs` of `R` rows at `a` (row stride `k`) times `NP` panels into `partial`.
#[inline(always)]
unsafe fn tile<const R: usize, const NP: usize>(
    a: *const f32,
    k: usize,
    panel: &[*const f32; NP],
    inputs: Range<usize>,
    partial: &mut [[f32; TASK_COLS]],
) {
    // SAFETY: the caller's contract: AVX-512F; R rows of k inputs at `a`; panels hold k × PANEL values;
    // `partial` has at least R rows.
    unsafe {
        let mut acc = [[_mm512_setzero_ps(); NP]; R];
        for (acc_r, sums) in acc.iter_mut().zip(partial.iter()) {
            for (j, v) in acc_r.iter_mut().enumerate() {
                *v = _mm512_loadu_ps(sums.as_ptr().add(j * PANEL));
            }
        }
        for i in inputs {
            let mut b = [_mm512_setzero_ps(); NP];
            for (b_j, &panel_j) in b.iter_mut().zip(panel) {
                *b_j = _mm512_loadu_ps(panel_j.add(i * PANEL));
            }
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let x = _mm512_set1_ps(*a.add(r * k + i));
                for (v, &b_j) in acc_r.iter_mut().zip(&b) {
                    *v = _mm512_fmadd_ps(x, b_j, *v);
                }
            }
        }
        for (acc_r, sums) in acc.iter().zip(partial.iter_mut()) {
            for (j, v) in acc_r.iter().enumerate() {
                _mm512_storeu_ps(sums.as_mut_ptr().add(j * PANEL), *v);
            }
        }
    }
}
