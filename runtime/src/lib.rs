//! svseg-runtime: everything around the core that needs `std`: dataset readers, mesh and
//! report writers, synthetic labelled streams, evaluation, and the `svseg` command line.
//!
//! Each area has its own typed error; only the CLI (`src/main.rs`, `src/cli/`) prints.
//!
//! Cargo feature `rerun` (off by default: the Rerun SDK is a large build and needs rustc
//! 1.95): `rerun_log`, the Rerun recording of `svseg run --rerun FILE.rrd`.

// Frames in names (`T_W_C`, `p_C`), as in svseg-core.
#![allow(non_snake_case)]

pub mod block_file;
pub mod cli;
pub mod collect;
pub mod dataset;
pub mod eval;
pub mod mesh_io;
pub mod online;
pub mod points;
#[cfg(feature = "rerun")]
pub mod rerun_log;
pub mod sv_metrics;
pub mod synth;

use std::path::PathBuf;

/// The shared data folder (`../shared/data` beside the repository), for tests, benches and the
/// demo. `SVSEG_SHARED_DATA` overrides it. `None` when it is not there.
pub fn shared_data_dir() -> Option<PathBuf> {
    if let Some(dir) = std::env::var_os("SVSEG_SHARED_DATA") {
        let dir = PathBuf::from(dir);
        return dir.is_dir().then_some(dir);
    }
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    manifest
        .ancestors()
        .map(|a| a.join("../shared/data"))
        .find(|d| d.is_dir())
}
