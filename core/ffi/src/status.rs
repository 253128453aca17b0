//! Status codes, their static messages, the mapping from core errors, and the entry-point guard.

use core::ffi::c_char;
use svseg_core::Error;

/// What a call did: `SVSEG_OK` (0) or why it failed. Every function of the ABI returns one.
#[repr(i32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(non_camel_case_types)]
pub enum SvsegStatus {
    /// Success.
    SVSEG_OK = 0,
    /// A required pointer argument was NULL.
    SVSEG_ERR_NULL = 1,
    /// An argument outside its range: a non-finite query point, a misaligned buffer pointer,
    /// a length beyond the address space, confidences without labels.
    SVSEG_ERR_ARGUMENT = 2,
    /// An image buffer's length does not match `width * height` (colour: 3 bytes a pixel).
    SVSEG_ERR_IMAGE_SIZE = 3,
    /// Intrinsics with a non-finite or non-positive focal length or an empty image.
    SVSEG_ERR_INTRINSICS = 4,
    /// `T_W_C` is not finite, not rigid (rotation off orthonormal by more than 1e-3, a
    /// reflection, bottom row not 0 0 0 1) or translated by more than 1e4 m.
    SVSEG_ERR_POSE = 5,
    /// A configuration value outside its documented range (also a depth unit that is not
    /// finite and positive).
    SVSEG_ERR_CONFIG = 6,
    /// The allocator could not provide the engine's fixed storage or an export buffer.
    SVSEG_ERR_OUT_OF_MEMORY = 7,
    /// The configuration needs more fixed storage than `SvsegConfig::memory_limit_bytes`.
    SVSEG_ERR_MEMORY_BUDGET = 8,
    /// An internal buffer or batch of the engine has the wrong size (core `BufferSize`,
    /// `BatchTooLarge`).
    SVSEG_ERR_BUFFER_SIZE = 9,
    /// The weights bytes could not be decoded.
    SVSEG_ERR_WEIGHTS = 10,
    /// The mode needs weights and none were given, or they do not fit the configuration.
    SVSEG_ERR_MODEL = 11,
    /// A caller buffer holds fewer elements than the result; the needed count was written.
    SVSEG_ERR_CAPACITY = 12,
    /// The engine panicked (a bug); the handle refuses further calls except destroy.
    SVSEG_ERR_PANIC = 13,
    /// A core error this version of the ABI does not know.
    SVSEG_ERR_OTHER = 14,
    /// The engine has no camera pose yet: no frame with a surface was integrated.
    SVSEG_ERR_NO_POSE = 15,
    /// The block store could not write or read a block record (`SvsegConfig::evict`); the map
    /// lost nothing.
    SVSEG_ERR_STORE = 16,
}

use SvsegStatus::*;

impl From<Error> for SvsegStatus {
    fn from(e: Error) -> Self {
        match e {
            Error::ImageSize { .. } => SVSEG_ERR_IMAGE_SIZE,
            Error::InvalidIntrinsics => SVSEG_ERR_INTRINSICS,
            Error::NonFinitePose => SVSEG_ERR_POSE,
            Error::InvalidConfig(_) => SVSEG_ERR_CONFIG,
            Error::OutOfMemory => SVSEG_ERR_OUT_OF_MEMORY,
            Error::MemoryBudget { .. } => SVSEG_ERR_MEMORY_BUDGET,
            Error::BufferSize { .. } | Error::BatchTooLarge { .. } => SVSEG_ERR_BUFFER_SIZE,
            Error::Weights(_) => SVSEG_ERR_WEIGHTS,
            Error::ModelRequired(_) | Error::ModelMismatch(_) => SVSEG_ERR_MODEL,
            Error::Store(_) => SVSEG_ERR_STORE,
            _ => SVSEG_ERR_OTHER,
        }
    }
}

/// A static, NUL-terminated English message for a status code (also for unknown codes).
/// Never NULL; the caller must not free it.
#[no_mangle]
pub extern "C" fn svseg_error_message(code: i32) -> *const c_char {
    let message: &'static core::ffi::CStr = match code {
        0 => c"ok",
        1 => c"a required pointer argument was NULL",
        2 => c"an argument is outside its range",
        3 => c"an image buffer's length does not match the intrinsics' width * height",
        4 => c"intrinsics are not finite and positive",
        5 => c"T_W_C is not a finite rigid transform",
        6 => c"a configuration value is outside its range",
        7 => c"out of memory",
        8 => c"the configuration's fixed storage exceeds memory_limit_bytes",
        9 => c"an internal buffer has the wrong size",
        10 => c"the weights could not be decoded",
        11 => c"the mode needs weights, or the weights do not fit the configuration",
        12 => c"a caller buffer is too small; the needed count was written",
        13 => c"the engine panicked; destroy the handle",
        14 => c"an error this version of the ABI does not name",
        15 => c"the engine has no camera pose yet",
        16 => c"the block store could not write or read a block record",
        _ => c"unknown status code",
    };
    message.as_ptr()
}

/// Runs the body of an entry point: with `std`, a panic becomes `SVSEG_ERR_PANIC` (and does
/// not unwind into C); without it the body runs as is (it cannot panic).
pub(crate) fn guard(body: impl FnOnce() -> SvsegStatus) -> SvsegStatus {
    #[cfg(feature = "std")]
    {
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(body)).unwrap_or(SVSEG_ERR_PANIC)
    }
    #[cfg(not(feature = "std"))]
    body()
}

/// `Ok` as `SVSEG_OK`, an error as its code.
pub(crate) fn status(result: Result<(), SvsegStatus>) -> SvsegStatus {
    match result {
        Ok(()) => SVSEG_OK,
        Err(code) => code,
    }
}
