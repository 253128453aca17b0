//! Batched dense layers `C = act(A·B + bias)` for the Supervoxel-CNN, shaped as a GEMM over a
//! batch of rows (supervoxels, or supervoxel × neighbour pairs for the weight net).
//!
//! The weights `B` are packed once at load into column panels of [`PANEL`] floats, so the
//! AVX-512, AVX2+FMA, NEON and scalar kernels all stream contiguous panels. Every output element is
//! accumulated by one fused multiply-add per input, in input order, starting from 0, then the
//! bias is added and the activation applied: all kernels follow that order and give
//! bit-identical results. The work is cut into tasks of [`ROW_BLOCK`] rows × [`TASK_PANELS`]
//! panels, run through `par::for_each_index`: a task's rows of `A` stay in L2 while
//! its panels are read once, small batches still split into enough tasks for every core, and
//! tasks write disjoint parts of `C`, so the thread count never changes a bit.

#[cfg(target_arch = "x86_64")]
pub mod avx2;
#[cfg(target_arch = "x86_64")]
pub mod avx512;
#[cfg(target_arch = "aarch64")]
pub mod neon;
pub mod scalar;

use crate::error::{Error, Result};
use crate::kernel::{Kernel, Kind};
use alloc::vec::Vec;

/// Output columns per packed panel (two 8-lane AVX2 registers).
pub const PANEL: usize = 16;

/// Rows of one parallel task: a block of `A` (128 × 1856 floats = 0.95 MB for the first MLP
/// layer) stays in L2 while the task's panels stream past it.
pub const ROW_BLOCK: usize = 128;

/// Panels (of [`PANEL`] columns) of one parallel task: the AVX-512 tile's width, so a batch of
/// 170 supervoxels still makes 2 × 32 tasks on the 1024-wide layer.
pub const TASK_PANELS: usize = 2;

/// Activation applied after the bias.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    /// No activation (the classifier layer).
    Identity,
    /// `max(x, 0)`, with NaN and `-0.0` mapped to `+0.0` exactly as `vmaxps(x, 0)` does.
    Relu,
}

impl Activation {
    /// Applies the activation to one value.
    #[inline(always)]
    pub fn apply(self, x: f32) -> f32 {
        match self {
            Activation::Identity => x,
            Activation::Relu => {
                if x > 0.0 {
                    x
                } else {
                    0.0
                }
            }
        }
    }
}

/// One dense layer packed for the kernels. `panels` holds, for each group of [`PANEL`] output
/// columns, the `inputs × PANEL` weights row by row (zero padded past `outputs`).
#[derive(Clone, Debug, PartialEq)]
pub struct PackedDense {
    inputs: usize,
    outputs: usize,
    panels: Vec<f32>,
    bias: Vec<f32>,
}

impl PackedDense {
    /// Packs `weight` (`inputs × outputs`, row-major: `weight[i * outputs + o]`) and `bias`.
    pub fn pack(inputs: usize, outputs: usize, weight: &[f32], bias: &[f32]) -> Result<Self> {
        if weight.len() != inputs * outputs {
            return Err(Error::BufferSize {
                buffer: "dense weight",
                expected: inputs * outputs,
                actual: weight.len(),
            });
        }
        if bias.len() != outputs {
            return Err(Error::BufferSize {
                buffer: "dense bias",
                expected: outputs,
                actual: bias.len(),
            });
        }
        let n_panels = outputs.div_ceil(PANEL);
        let mut panels = Vec::new();
        panels
            .try_reserve_exact(n_panels * inputs * PANEL)
            .map_err(|_| Error::OutOfMemory)?;
        for panel in 0..n_panels {
            for row in weight.chunks_exact(outputs.max(1)) {
                for lane in 0..PANEL {
                    panels.push(row.get(panel * PANEL + lane).copied().unwrap_or(0.0));
                }
            }
        }
        let mut padded_bias = Vec::new();
        padded_bias
            .try_reserve_exact(n_panels * PANEL)
            .map_err(|_| Error::OutOfMemory)?;
        padded_bias.extend_from_slice(bias);
        padded_bias.resize(n_panels * PANEL, 0.0);
        Ok(Self {
            inputs,
            outputs,
            panels,
            bias: padded_bias,
        })
    }

    /// Inputs per row of `A`.
    pub fn inputs(&self) -> usize {
        self.inputs
    }

    /// Outputs per row of `C`.
    pub fn outputs(&self) -> usize {
        self.outputs
    }

    /// Number of packed panels, `ceil(outputs / PANEL)`.
    pub fn panel_count(&self) -> usize {
        self.outputs.div_ceil(PANEL)
    }

    /// Every panel in order and the padded bias: the layout the GPU path uploads.
    #[cfg(feature = "gpu")]
    pub(crate) fn packed(&self) -> (&[f32], &[f32]) {
        (&self.panels, &self.bias)
    }

    /// Packed panel `p` (`inputs × PANEL`, row by row); empty past the last panel.
    pub(crate) fn panel(&self, p: usize) -> &[f32] {
        let len = self.inputs * PANEL;
        self.panels.get(p * len..(p + 1) * len).unwrap_or(&[])
    }

    /// The bias of panel `p`, zero padded to `PANEL` values; empty past the last panel.
    pub(crate) fn bias_panel(&self, p: usize) -> &[f32] {
        self.bias.get(p * PANEL..(p + 1) * PANEL).unwrap_or(&[])
    }
}

/// The network's GEMM on each kernel.
impl Kernel {
    /// Computes `c = act(a · layer + bias)` for `rows = c.len() / outputs` rows on this thread.
    /// `a` holds `rows × inputs` values; extra values in either buffer are not touched.
    pub fn dense_rows(self, layer: &PackedDense, act: Activation, a: &[f32], c: &mut [f32]) {
        let (k, n) = (layer.inputs, layer.outputs);
        if k == 0 || n == 0 {
            return;
        }
        let rows = (a.len() / k).min(c.len() / n);
        // SAFETY: `c` holds `rows × n` values and is borrowed mutably for the whole call.
        unsafe { self.dense_block(layer, act, a, rows, c.as_mut_ptr(), 0..layer.panel_count()) };
    }

    /// Computes `c = act(a · layer + bias)` for `rows` rows, parallel over tasks of
    /// [`ROW_BLOCK`] rows × [`TASK_PANELS`] panels.
    pub fn dense(
        self,
        layer: &PackedDense,
        act: Activation,
        a: &[f32],
        c: &mut [f32],
        rows: usize,
    ) -> Result<()> {
        check_len("dense input", rows * layer.inputs, a.len())?;
        check_len("dense output", rows * layer.outputs, c.len())?;
        let (k, n) = (layer.inputs, layer.outputs);
        if k == 0 || n == 0 {
            return Ok(());
        }
        let panels = layer.panel_count();
        let groups = panels.div_ceil(TASK_PANELS);
        let out = crate::par::Disjoint::new(c);
        crate::par::for_each_index(rows.div_ceil(ROW_BLOCK) * groups, 1, &|task| {
            let (block, group) = (task / groups, task % groups);
            let r0 = block * ROW_BLOCK;
            let r1 = (r0 + ROW_BLOCK).min(rows);
            let p0 = group * TASK_PANELS;
            let a_block = a.get(r0 * k..r1 * k).unwrap_or(&[]);
            // The task's rows share their elements with the other panel groups' tasks, so
            // they are not a claim: the task writes only its own panels' columns of them.
            let c_rows = out.raw_range(r0 * n..r1 * n);
            // SAFETY: `c_rows` holds rows r0..r1 (`raw_range` checked them); each (row block,
            // panel group) is one task, so tasks write disjoint elements.
            unsafe {
                self.dense_block(
                    layer,
                    act,
                    a_block,
                    r1 - r0,
                    c_rows,
                    p0..(p0 + TASK_PANELS).min(panels),
                )
            };
        });
        Ok(())
    }

    /// Writes the columns of `panels` for `rows` rows of `a` into `c` (row stride `outputs`).
    ///
    /// # Safety
    /// `c` must be valid for writes of `rows × outputs` values and no other thread may access
    /// those rows' columns of `panels` during the call.
    unsafe fn dense_block(
        self,
        layer: &PackedDense,
        act: Activation,
        a: &[f32],
        rows: usize,
        c: *mut f32,
        panels: core::ops::Range<usize>,
    ) {
        let rows = rows.min(a.len() / layer.inputs.max(1));
        match self.0 {
            // SAFETY: the caller's contract on `c`.
            Kind::Scalar => unsafe { scalar::dense_block(layer, act, a, rows, c, panels) },
            // SAFETY: the caller's contract on `c`; a `Kind::Avx2` kernel exists only when the
            // CPU has AVX2 and FMA.
            #[cfg(target_arch = "x86_64")]
            Kind::Avx2 => unsafe { avx2::dense_block(layer, act, a, rows, c, panels) },
            // SAFETY: the caller's contract on `c`; a `Kind::Avx512` kernel exists only when the
            // CPU has AVX-512F.
            #[cfg(target_arch = "x86_64")]
            Kind::Avx512 => unsafe { avx512::dense_block(layer, act, a, rows, c, panels) },
            // SAFETY: the caller's contract on `c`; a `Kind::Neon` kernel exists only when the
            // CPU has NEON.
            #[cfg(target_arch = "aarch64")]
            Kind::Neon => unsafe { neon::dense_block(layer, act, a, rows, c, panels) },
        }
    }
}

/// Fails unless a buffer has at least `expected` elements.
pub(crate) fn check_len(buffer: &'static str, expected: usize, actual: usize) -> Result<()> {
    if actual < expected {
        Err(Error::BufferSize {
            buffer,
            expected,
            actual,
        })
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn values(seed: u32, len: usize) -> Vec<f32> {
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
        #![proptest_config(ProptestConfig::with_cases(48))]
        /// Every kernel, on one thread and through the parallel tasks, gives the scalar
        /// kernel's bits on random shapes: partial register tiles, odd panel counts, padded
        /// last panels, more than one input block (k > 256) and row block (rows > 128).
        #[test]
        fn every_kernel_matches_scalar_bit_for_bit(
            rows in 0usize..300, k in 1usize..600, n in 1usize..70, seed in 1u32..1000,
            relu in any::<bool>(),
        ) {
            let layer = PackedDense::pack(k, n, &values(seed, k * n), &values(seed + 7, n)).unwrap();
            let a = values(seed + 13, rows * k);
            let act = if relu { Activation::Relu } else { Activation::Identity };
            let mut reference = alloc::vec![0.0; rows * n];
            Kernel::scalar().dense_rows(&layer, act, &a, &mut reference);
            for kernel in Kernel::available() {
                let (mut single, mut tasks) = (alloc::vec![7.0; rows * n], alloc::vec![7.0; rows * n]);
                kernel.dense_rows(&layer, act, &a, &mut single);
                kernel.dense(&layer, act, &a, &mut tasks, rows).unwrap();
                prop_assert_eq!(&single, &reference, "{}", kernel.name());
                prop_assert_eq!(&tasks, &reference, "{} tasks", kernel.name());
            }
        }
    }

    /// ReLU of NaN and of -0.0 is +0.0 in every kernel, bit for bit (a `fmax` would keep NaN
    /// and some `max` instructions keep -0.0); the identity keeps both.
    #[test]
    fn every_kernel_maps_nan_and_negative_zero_as_scalar() {
        let n = 2 * PANEL + 3;
        let weight: Vec<f32> = (0..n)
            .map(|o| match o % 3 {
                0 => f32::NAN,
                1 => -0.0,
                _ => 1.5,
            })
            .collect();
        let layer = PackedDense::pack(1, n, &weight, &alloc::vec![0.0; n]).unwrap();
        let a = [1.0f32; 5];
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for act in [Activation::Relu, Activation::Identity] {
            let mut reference = alloc::vec![7.0; 5 * n];
            Kernel::scalar().dense_rows(&layer, act, &a, &mut reference);
            if act == Activation::Relu {
                assert_eq!(&bits(&reference[..3]), &[0, 0, 1.5f32.to_bits()]);
            }
            for kernel in Kernel::available() {
                let mut c = alloc::vec![7.0; 5 * n];
                kernel.dense_rows(&layer, act, &a, &mut c);
                assert_eq!(bits(&c), bits(&reference), "{} {act:?}", kernel.name());
            }
        }
    }

    #[test]
    #[cfg(all(target_arch = "aarch64", feature = "std"))]
    fn this_cpu_runs_its_fastest_kernel() {
        let expected = if std::arch::is_aarch64_feature_detected!("neon") {
            "neon"
        } else {
            "scalar"
        };
        assert_eq!(Kernel::best().name(), expected);
        assert_eq!(Kernel::available().last().map(Kernel::name), Some("scalar"));
    }

    #[test]
    #[cfg(all(target_arch = "x86_64", feature = "std"))]
    fn this_cpu_runs_its_fastest_kernel() {
        let expected = if std::arch::is_x86_feature_detected!("avx512f") {
            "avx512"
        } else if std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
        {
            "avx2"
        } else {
            "scalar"
        };
        assert_eq!(Kernel::best().name(), expected);
        assert_eq!(Kernel::available().last().map(Kernel::name), Some("scalar"));
    }
}
