//! Fixtures the workspace's tests share. A test binary that counts or caps allocations installs
//! the allocator itself (`#[global_allocator] static A: CountingAlloc = CountingAlloc;`), so
//! linking this crate never changes another binary's allocator.
// Frame names such as `T_W_C` carry the coordinate frame in capitals on purpose.
#![allow(non_snake_case)]

pub mod capped_alloc;
pub mod corridor;
pub mod counting_alloc;
pub mod mutate;
pub mod room;
