//! The SIMD kernel the data-parallel stages run (TSDF integration and its allocation march, the
//! network's GEMM: AVX2 and AVX-512 on x86_64, NEON on aarch64): one token for all of them, constructible only for instruction sets this CPU
//! has, so dispatching on it is always sound. Every kernel gives bit-identical results to the
//! scalar twin, which is always compiled.

#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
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
    #[cfg(target_arch = "aarch64")]
    Neon,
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

    /// The aarch64 NEON kernel (4 lanes, fused multiply-add) if this CPU has NEON (detected at
    /// run time with `std`, from the compile-time target features without it; every
    /// aarch64 Linux CPU has it).
    pub fn neon() -> Option<Self> {
        #[cfg(target_arch = "aarch64")]
        if cpu::has(Feature::Neon) {
            return Some(Kernel(Kind::Neon));
        }
        None
    }

    /// The fastest kernel available here.
    pub fn best() -> Self {
        Self::avx512()
            .or_else(Self::avx2)
            .or_else(Self::neon)
            .unwrap_or_else(Self::scalar)
    }

    /// Every kernel this CPU supports, fastest first (for tests and benches).
    pub fn available() -> impl Iterator<Item = Kernel> {
        [
            Self::avx512(),
            Self::avx2(),
            Self::neon(),
            Some(Self::scalar()),
        ]
        .into_iter()
        .flatten()
    }

    /// Short name for reports ("scalar", "avx2", "avx512", "neon").
    pub fn name(self) -> &'static str {
        match self.0 {
            Kind::Scalar => "scalar",
            #[cfg(target_arch = "x86_64")]
            Kind::Avx2 => "avx2",
            #[cfg(target_arch = "x86_64")]
            Kind::Avx512 => "avx512",
            #[cfg(target_arch = "aarch64")]
            Kind::Neon => "neon",
        }
    }
}
