//! Portable twin of the SIMD kernels: same packed panels, same fused multiply-add per input in
//! input order, so it gives the same bits (it is also the kernel of MCUs and of CPUs with
//! neither x86 nor aarch64 SIMD).

use super::{Activation, PackedDense, PANEL};
use core::ops::Range;

/// Fused multiply-add `a * b + c` with one rounding, as `vfmadd` and `fmla` do.
#[inline(always)]
pub fn fma(a: f32, b: f32, c: f32) -> f32 {
    #[cfg(feature = "std")]
    {
        a.mul_add(b, c)
    }
    #[cfg(not(feature = "std"))]
    {
        libm::fmaf(a, b, c)
    }
}

/// Writes columns `panels` of `c = act(a · layer + bias)` for `rows` rows (see [`super`]).
///
/// # Safety
/// `a` holds `rows × inputs` values; `c` is valid for writes of `rows × outputs` values (row
/// stride `outputs`) that no other thread touches during the call.
pub unsafe fn dense_block(
    layer: &PackedDense,
    act: Activation,
    a: &[f32],
    rows: usize,
    c: *mut f32,
    panels: Range<usize>,
) {
    let (k, n) = (layer.inputs(), layer.outputs());
    for (r, a_row) in a.chunks_exact(k.max(1)).take(rows).enumerate() {
        for p in panels.clone() {
            let (panel, bias) = (layer.panel(p), layer.bias_panel(p));
            let mut acc = [0.0f32; PANEL];
            for (&x, b) in a_row.iter().zip(panel.chunks_exact(PANEL)) {
                for (acc_l, &b_l) in acc.iter_mut().zip(b) {
                    *acc_l = fma(x, b_l, *acc_l);
                }
            }
            let width = n.saturating_sub(p * PANEL).min(PANEL);
            for (l, (&acc_l, &bias_l)) in acc.iter().zip(bias).take(width).enumerate() {
                // SAFETY: row r < rows, column p·PANEL + l < outputs (caller's contract).
                unsafe { *c.add(r * n + p * PANEL + l) = act.apply(acc_l + bias_l) };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_two_by_three_layer() {
        // weight (inputs 2 × outputs 3) row-major, bias per output.
        let layer =
            PackedDense::pack(2, 3, &[1.0, -2.0, 0.5, 3.0, 1.0, -1.0], &[0.5, 0.0, -4.0]).unwrap();
        let a = [2.0, 1.0, -1.0, 0.0];
        let mut c = [9.0f32; 6];
        let kernel = super::super::Kernel::scalar();
        kernel.dense_rows(&layer, Activation::Relu, &a, &mut c);
        // row 0: [2+3+0.5, -4+1, 1-1-4] -> relu; row 1: [-1+0.5, 2, -0.5-4] -> relu
        assert_eq!(c, [5.5, 0.0, 0.0, 0.0, 2.0, 0.0]);
        kernel.dense_rows(&layer, Activation::Identity, &a, &mut c);
        assert_eq!(c, [5.5, -3.0, -4.0, -0.5, 2.0, -4.5]);
    }
}
