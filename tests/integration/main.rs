//! Workspace integration tests: one binary, a module per area.

// Frames in names (`T_W_C`), as in the crates.
#![allow(non_snake_case)]

mod fusion;
mod refresh;
mod semantic;
mod training;
