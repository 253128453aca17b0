//! The SIMD kernel the data-parallel stages run (TSDF integration and its allocation march, the
//! network's GEMM): one token for all of them, constructible only for instruction sets this CPU
//! has, so dispatching on it is always sound. Every kernel gives bit-identical results to the
//! scalar twin, which is always compiled.

#[cfg(target_arch = "x86_64")]
use crate::cpu::{self, Feature};

/// A kernel this CPU runs: [`Kernel::best`] by default, [`Kernel::scalar`] to compare.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Kernel(pub(crate) Kind);

/// The instruction set behind a [`Kernel`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Kind {
    Scalar,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Kernel {
    /// The portable scalar kernel (always available).
    pub fn scalar() -> Self {
        Kernel(Kind::Scalar)
    }

    /// The AVX2+FMA kernel (8 lanes) if this CPU has both (detected at run time with `std`,
    /// from the compile-time target features without it).
    pub fn avx2() -> Option<Self> {
        #[cfg(target_arch = "x86_64")]
        if cpu::has(Feature::Avx2) && cpu::has(Feature::Fma) {
            return Some(Kernel(Kind::Avx2));
        }
        None
    }

    /// The AVX-512F kernel (16 lanes) if this CPU has it (detected at run time with `std`,
    /// from the compile-time target features without it).
    pub fn avx512() -> Option<Self> {
        #[cfg(target_arch = "x86_64")]
        if cpu::has(Feature::Avx512f) {
            return Some(Kernel(Kind::Avx512));
        }
        None
    }

    /// The fastest kernel available here.
    pub fn best() -> Self {
        Self::avx512()
            .or_else(Self::avx2)
            .unwrap_or_else(Self::scalar)
    }

    /// Every kernel this CPU supports, fastest first (for tests and benches).
    pub fn available() -> impl Iterator<Item = Kernel> {
        [Self::avx512(), Self::avx2(), Some(Self::scalar())]
            .into_iter()
            .flatten()
    }

    /// Short name for reports ("scalar", "avx2", "avx512").
    pub fn name(self) -> &'static str {
        match self.0 {
            Kind::Scalar => "scalar",
            #[cfg(target_arch = "x86_64")]
            Kind::Avx2 => "avx2",
            #[cfg(target_arch = "x86_64")]
            Kind::Avx512 => "avx512",
        }
    }
}
