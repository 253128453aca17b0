//! Workspace integration tests: one binary, a module per area.

// Frames in names (`T_W_C`), as in the crates.
#![allow(non_snake_case)]

mod evict;
mod fusion;
mod guard;
mod pictures;
mod refresh;
mod semantic;
mod supervoxels_cli;
mod training;

use std::path::{Path, PathBuf};
use svseg::runtime::cli::synth::{run as synth, Args as SynthArgs};
use svseg::runtime::synth::segmenter::Profile;

/// Procedural room `seed` as a `frames`-frame stream with `typical` 2D labels and GT points
/// every 2 cm, written under `dir`.
fn room_stream(dir: &Path, seed: u64, frames: usize) -> PathBuf {
    let stream = dir.join(format!("room{seed}"));
    synth(&SynthArgs {
        seed,
        out: stream.clone(),
        frames,
        profile: Profile::Typical,
        gt_spacing_m: 0.02,
        path: None,
        fps: 30,
        width: 640,
        height: 480,
    })
    .unwrap();
    stream
}
