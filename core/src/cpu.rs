//! Which SIMD instruction sets this CPU has, for the stages that pick a kernel (integration,
//! the network): detected at run time with `std`, from the compile-time target features without
//! it (a no_std build cannot ask the CPU).

/// An instruction set a SIMD kernel needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))] // the network asks on x86_64 only
pub(crate) enum Feature {
    Avx2,
    Fma,
    Avx512f,
}

/// True when this CPU (or, without `std`, the compilation target) has `feature`.
pub(crate) fn has(feature: Feature) -> bool {
    #[cfg(all(target_arch = "x86_64", feature = "std"))]
    return match feature {
        Feature::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
        Feature::Fma => std::arch::is_x86_feature_detected!("fma"),
        Feature::Avx512f => std::arch::is_x86_feature_detected!("avx512f"),
    };
    #[cfg(not(all(target_arch = "x86_64", feature = "std")))]
    match feature {
        Feature::Avx2 => cfg!(all(target_arch = "x86_64", target_feature = "avx2")),
        Feature::Fma => cfg!(all(target_arch = "x86_64", target_feature = "fma")),
        Feature::Avx512f => cfg!(all(target_arch = "x86_64", target_feature = "avx512f")),
    }
}
