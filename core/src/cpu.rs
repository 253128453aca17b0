//! Which SIMD instruction sets this CPU has, for the stages that pick a kernel (integration,
//! the network): detected at run time with `std`, from the compile-time target features without
//! it (a no_std build cannot ask the CPU). And the cache hint the passes over scattered tables
//! give ahead of their reads.

/// An aarch64 instruction set a SIMD kernel needs.
#[cfg(target_arch = "aarch64")]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Feature {
    Neon,
}

/// True when this CPU (or, without `std`, the compilation target) has `feature`.
#[cfg(target_arch = "aarch64")]
pub(crate) fn has(feature: Feature) -> bool {
    #[cfg(feature = "std")]
    return match feature {
        Feature::Neon => std::arch::is_aarch64_feature_detected!("neon"),
    };
    #[cfg(not(feature = "std"))]
    match feature {
        Feature::Neon => cfg!(target_feature = "neon"),
    }
}

/// An x86_64 instruction set a SIMD kernel needs.
#[cfg(target_arch = "x86_64")]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Feature {
    Avx2,
    Fma,
    Avx512f,
}

/// True when this CPU (or, without `std`, the compilation target) has `feature`.
#[cfg(target_arch = "x86_64")]
pub(crate) fn has(feature: Feature) -> bool {
    #[cfg(feature = "std")]
    return match feature {
        Feature::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
        Feature::Fma => std::arch::is_x86_feature_detected!("fma"),
        Feature::Avx512f => std::arch::is_x86_feature_detected!("avx512f"),
    };
    #[cfg(not(feature = "std"))]
    match feature {
        Feature::Avx2 => cfg!(target_feature = "avx2"),
        Feature::Fma => cfg!(target_feature = "fma"),
        Feature::Avx512f => cfg!(target_feature = "avx512f"),
    }
}

/// How many items ahead the passes over lists of scattered slots (changes, working voxels,
/// members, free slots) prefetch: enough to cover a miss to memory at their per-item cost,
/// few enough that the lines are still cached when used.
pub(crate) const PREFETCH_AHEAD: usize = 8;

/// [`prefetch`] of `items[i]`, nothing when `i` is out of range (a look-ahead past a list's
/// end, or a sentinel index).
#[inline(always)]
pub(crate) fn prefetch_at<T>(items: &[T], i: usize) {
    if let Some(r) = items.get(i) {
        prefetch(r);
    }
}

/// A hint to load the cache line of `r`; nothing on targets other than x86_64.
#[inline(always)]
pub(crate) fn prefetch<T>(r: &T) {
    prefetch_ptr(r as *const T);
}

/// [`prefetch`] of an address that may be written by another task meanwhile (a prefetch
/// reads nothing the program sees).
#[inline(always)]
pub(crate) fn prefetch_ptr<T>(p: *const T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE is part of x86_64; a prefetch never faults, whatever the address.
    unsafe {
        use core::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        _mm_prefetch::<_MM_HINT_T0>(p.cast::<i8>());
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}
