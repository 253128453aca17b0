//! The opaque handle: create and destroy.

use crate::config::SvsegConfig;
use crate::status::{guard, status, SvsegStatus};
use alloc::boxed::Box;
use alloc::vec::Vec;
use svseg_core::extract::Mesh;
use svseg_core::{Clock, Engine, Model};

/// The stage clock: the caller's callback, else the system clock (`std`), else 0.
pub(crate) struct FfiClock {
    callback: Option<unsafe extern "C" fn() -> u64>,
    #[cfg(feature = "std")]
    system: svseg_core::StdClock,
}

impl Clock for FfiClock {
    fn now_us(&self) -> u64 {
        if let Some(f) = self.callback {
            // SAFETY: `SvsegConfig::clock_us` documents that it must be callable from the
            // handle's threads; it takes no arguments.
            return unsafe { f() };
        }
        #[cfg(feature = "std")]
        return self.system.now_us();
        #[cfg(not(feature = "std"))]
        0
    }
}

/// An engine and its map (opaque to C). Create with `svseg_engine_create`, free with
/// `svseg_engine_destroy`. One call at a time per handle (from any thread).
pub struct SvsegEngine {
    state: State,
    /// Set when a call panicked: the engine's state is unknown, so calls are refused.
    poisoned: bool,
    #[cfg(feature = "std")]
    driver: crate::driver::Driver,
}

/// What the calls work on.
pub(crate) struct State {
    pub(crate) engine: Engine<FfiClock>,
    /// Depth of `svseg_engine_process_f32` in `depth_f32_unit_m` units, sized on its first
    /// frame.
    pub(crate) depth_u16: Vec<u16>,
    pub(crate) depth_f32_unit_m: f32,
    /// The labelled surface of the last count or export, until the next frame.
    pub(crate) surface: Option<Mesh>,
}

impl SvsegEngine {
    /// Runs `f` on the handle's state (on the handle's pool worker with `std`), refusing a
    /// poisoned handle and poisoning it when `f` panics.
    pub(crate) fn call(
        &mut self,
        f: impl FnOnce(&mut State) -> Result<(), SvsegStatus> + Send,
    ) -> SvsegStatus {
        if self.poisoned {
            return SvsegStatus::SVSEG_ERR_PANIC;
        }
        #[cfg(feature = "std")]
        let code = {
            let (mut code, mut f, state) = (SvsegStatus::SVSEG_ERR_PANIC, Some(f), &mut self.state);
            self.driver.run(&mut || {
                if let Some(f) = f.take() {
                    code = guard(|| status(f(state)));
                }
            });
            code
        };
        #[cfg(not(feature = "std"))]
        let code = status(f(&mut self.state));
        if code == SvsegStatus::SVSEG_ERR_PANIC {
            self.poisoned = true;
        }
        code
    }
}

/// Creates an engine from `config` and, for the SVConv modes, the weights file bytes
/// `weights[0..weights_len]` (the core's postcard format; copied, so the caller may free
/// them after the call). `weights` may be NULL when `weights_len` is 0 (no network). Writes
/// the handle to `*out` (NULL on failure). Everything the per-frame loop needs is allocated
/// here, checked against `memory_limit_bytes` first.
///
/// # Safety
/// `config` is NULL or a valid `SvsegConfig`; `weights` is NULL or `weights_len` readable
/// bytes; `out` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn svseg_engine_create(
    config: *const SvsegConfig,
    weights: *const u8,
    weights_len: usize,
    out: *mut *mut SvsegEngine,
) -> SvsegStatus {
    guard(|| {
        if out.is_null() {
            return SvsegStatus::SVSEG_ERR_NULL;
        }
        // SAFETY: not NULL; the caller passes a writable pointer slot.
        unsafe { out.write(core::ptr::null_mut()) };
        // SAFETY: NULL (refused) or a valid SvsegConfig, as the caller promises.
        let Some(c) = (unsafe { config.as_ref() }) else {
            return SvsegStatus::SVSEG_ERR_NULL;
        };
        let weights = match (weights.is_null(), weights_len) {
            (_, 0) => None,
            (true, _) => return SvsegStatus::SVSEG_ERR_NULL,
            // SAFETY: not NULL, `weights_len` readable bytes (the caller's promise).
            (false, n) => Some(unsafe { core::slice::from_raw_parts(weights, n) }),
        };
        match create(c, weights) {
            Ok(handle) => {
                // SAFETY: checked not NULL above.
                unsafe { out.write(Box::into_raw(handle)) };
                SvsegStatus::SVSEG_OK
            }
            Err(code) => code,
        }
    })
}

fn create(c: &SvsegConfig, weights: Option<&[u8]>) -> Result<Box<SvsegEngine>, SvsegStatus> {
    let config = c.to_core()?;
    let model = weights.map(Model::from_bytes).transpose()?;
    let clock = FfiClock {
        callback: c.clock_us,
        #[cfg(feature = "std")]
        system: svseg_core::StdClock::default(),
    };
    let engine = Engine::new(config, model, clock)?;
    #[cfg(feature = "std")]
    let driver = crate::driver::Driver::new(c.threads as usize)
        .map_err(|_| SvsegStatus::SVSEG_ERR_OUT_OF_MEMORY)?;
    Ok(Box::new(SvsegEngine {
        state: State {
            engine,
            depth_u16: Vec::new(),
            depth_f32_unit_m: c.depth_f32_unit_m,
            surface: None,
        },
        poisoned: false,
        #[cfg(feature = "std")]
        driver,
    }))
}

/// Frees an engine and everything it allocated. NULL is accepted and ignored. The handle
/// must not be used afterwards.
///
/// # Safety
/// `engine` is NULL or a handle from `svseg_engine_create` not yet destroyed.
#[no_mangle]
pub unsafe extern "C" fn svseg_engine_destroy(engine: *mut SvsegEngine) {
    guard(|| {
        if !engine.is_null() {
            // SAFETY: a live handle from `Box::into_raw` in `svseg_engine_create`, freed once.
            drop(unsafe { Box::from_raw(engine) });
        }
        SvsegStatus::SVSEG_OK
    });
}

/// The handle behind a pointer, or `SVSEG_ERR_NULL`.
///
/// # Safety
/// `engine` is NULL or a live handle not used by another call meanwhile.
pub(crate) unsafe fn handle<'a>(
    engine: *mut SvsegEngine,
) -> Result<&'a mut SvsegEngine, SvsegStatus> {
    // SAFETY: the caller's promise.
    unsafe { engine.as_mut() }.ok_or(SvsegStatus::SVSEG_ERR_NULL)
}
