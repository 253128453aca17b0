//! Portable twin of the AVX2 kernel: same packed panels, same fused multiply-add per input in
//! input order, so it gives the same bits (it is also the kernel of MCUs and non-x86 CPUs).

use super::{Activation, PackedDense, PANEL};

/// Fused multiply-add `a * b + c` with one rounding, as `vfmadd` does.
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

/// Computes `c = act(a · layer + bias)` for `c.len() / outputs` rows (see [`super`]).
pub fn dense_rows(layer: &PackedDense, act: Activation, a: &[f32], c: &mut [f32]) {
    let (k, n) = (layer.inputs(), layer.outputs());
    if k == 0 || n == 0 {
        return;
    }
    for (a_row, c_row) in a.chunks_exact(k).zip(c.chunks_exact_mut(n)) {
        let tiles = layer.panels().zip(layer.bias_panels());
        for ((panel, bias), c_tile) in tiles.zip(c_row.chunks_mut(PANEL)) {
            let mut acc = [0.0f32; PANEL];
            for (&x, b) in a_row.iter().zip(panel.chunks_exact(PANEL)) {
                for (acc_l, &b_l) in acc.iter_mut().zip(b) {
                    *acc_l = fma(x, b_l, *acc_l);
                }
            }
            for ((out, &acc_l), &bias_l) in c_tile.iter_mut().zip(&acc).zip(bias) {
                *out = act.apply(acc_l + bias_l);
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
        dense_rows(&layer, Activation::Relu, &a, &mut c);
        // row 0: [2+3+0.5, -4+1, 1-1-4] -> relu; row 1: [-1+0.5, 2, -0.5-4] -> relu
        assert_eq!(c, [5.5, 0.0, 0.0, 0.0, 2.0, 0.0]);
        dense_rows(&layer, Activation::Identity, &a, &mut c);
        assert_eq!(c, [5.5, -3.0, -4.0, -0.5, 2.0, -4.5]);
    }
}
