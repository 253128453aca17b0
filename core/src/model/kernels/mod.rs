//! Batched dense layers `C = act(A·B + bias)` for the Supervoxel-CNN, shaped as a GEMM over a
//! batch of rows (supervoxels, or supervoxel × neighbour pairs for the weight net).
//!
//! The weights `B` are packed once at load into column panels of [`PANEL`] floats, so both the
//! AVX2+FMA kernel and its scalar twin stream one contiguous panel per output tile. Every output
//! element is accumulated by one fused multiply-add per input, in input order, starting from 0,
//! then the bias is added and the activation applied: the two kernels follow the same order and
//! give bit-identical results. Row blocks run in parallel through [`crate::par::for_each_index`]
//! and write disjoint parts of `C`, so the thread count never changes a bit.

#[cfg(target_arch = "x86_64")]
pub mod avx2;
pub mod scalar;

use crate::error::{Error, Result};
use alloc::vec::Vec;

/// Output columns per packed panel (two 8-lane AVX2 registers).
pub const PANEL: usize = 16;

/// Rows handed to one parallel task: large enough to reuse a weight panel from cache, small
/// enough that 1000 supervoxels split into 16 balanced tasks.
pub const ROW_BLOCK: usize = 64;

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

    /// The packed panels, each `inputs × PANEL`.
    pub(crate) fn panels(&self) -> core::slice::ChunksExact<'_, f32> {
        self.panels.chunks_exact((self.inputs * PANEL).max(1))
    }

    /// The bias, zero padded to whole panels.
    pub(crate) fn bias_panels(&self) -> core::slice::ChunksExact<'_, f32> {
        self.bias.chunks_exact(PANEL)
    }
}

/// The kernel a model runs. Only constructible for kernels the CPU supports, so dispatching to
/// the AVX2 code is always sound.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Kernel(Kind);

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Scalar,
    #[cfg(target_arch = "x86_64")]
    Avx2,
}

impl Kernel {
    /// The portable scalar kernel (always available).
    pub fn scalar() -> Self {
        Kernel(Kind::Scalar)
    }

    /// The AVX2+FMA kernel if this CPU has both (detected at run time with `std`, from the
    /// compile-time target features without it).
    pub fn avx2() -> Option<Self> {
        #[cfg(all(target_arch = "x86_64", feature = "std"))]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return Some(Kernel(Kind::Avx2));
        }
        #[cfg(all(
            target_arch = "x86_64",
            not(feature = "std"),
            target_feature = "avx2",
            target_feature = "fma"
        ))]
        return Some(Kernel(Kind::Avx2));
        #[allow(unreachable_code)]
        None
    }

    /// The fastest kernel available here.
    pub fn best() -> Self {
        Self::avx2().unwrap_or_else(Self::scalar)
    }

    /// Short name for reports ("scalar", "avx2").
    pub fn name(self) -> &'static str {
        match self.0 {
            Kind::Scalar => "scalar",
            #[cfg(target_arch = "x86_64")]
            Kind::Avx2 => "avx2",
        }
    }

    /// Computes `c = act(a · layer + bias)` for `rows = c.len() / outputs` rows on this thread.
    /// `a` holds `rows × inputs` values; extra values in either buffer are not touched.
    pub fn dense_rows(self, layer: &PackedDense, act: Activation, a: &[f32], c: &mut [f32]) {
        match self.0 {
            Kind::Scalar => scalar::dense_rows(layer, act, a, c),
            // SAFETY: a `Kind::Avx2` kernel exists only when AVX2 and FMA are available.
            #[cfg(target_arch = "x86_64")]
            Kind::Avx2 => unsafe { avx2::dense_rows(layer, act, a, c) },
        }
    }

    /// Computes `c = act(a · layer + bias)` for `rows` rows, parallel over row blocks.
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
        let out = SharedOut(c.as_mut_ptr());
        crate::par::for_each_index(rows.div_ceil(ROW_BLOCK), 1, &|block| {
            let r0 = block * ROW_BLOCK;
            let r1 = (r0 + ROW_BLOCK).min(rows);
            let a_block = a.get(r0 * k..r1 * k).unwrap_or(&[]);
            // SAFETY: rows r0..r1 lie inside `c` (checked above) and each block is written by
            // exactly one task, so the slices never overlap.
            let c_block = unsafe { core::slice::from_raw_parts_mut(out.at(r0 * n), (r1 - r0) * n) };
            self.dense_rows(layer, act, a_block, c_block);
        });
        Ok(())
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

/// A raw output pointer shared by parallel tasks that write disjoint ranges.
pub(crate) struct SharedOut(*mut f32);

// SAFETY: tasks only write disjoint ranges through it (see each use).
unsafe impl Sync for SharedOut {}

impl SharedOut {
    /// Wraps the start of an output buffer.
    pub(crate) fn new(ptr: *mut f32) -> Self {
        SharedOut(ptr)
    }

    /// Pointer to element `offset` (a method, so closures capture the whole `Sync` wrapper).
    pub(crate) fn at(&self, offset: usize) -> *mut f32 {
        self.0.wrapping_add(offset)
    }
}
