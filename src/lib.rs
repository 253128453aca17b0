//! Facade over the svseg crates so the workspace-level `tests/` and `benches/` can use them
//! together. Library users depend on `svseg-core` and `svseg-runtime` directly.

pub use svseg_core as core;
pub use svseg_runtime as runtime;
