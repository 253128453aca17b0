//! The allocation march: which blocks each valid pixel's ray crosses within ±truncation.

use super::MAX_RAY_STEPS;
use crate::camera::Frame;
use crate::config::IntegrationConfig;
use crate::kernel::Kernel;
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
use crate::kernel::Kind;
use crate::map::{spatial_hash, BlockCoord};
use crate::num::floor_i32;

/// Frame-constant values of the allocation march.
pub(super) struct RayMarch<'a, 'f> {
    pub(super) frame: &'a Frame<'f>,
    pub(super) config: &'a IntegrationConfig,
    pub(super) inv_block: f32,
    pub(super) steps: usize,
    /// Read only on targets with a SIMD march.
    #[cfg_attr(
        not(any(target_arch = "x86_64", target_arch = "aarch64")),
        allow(dead_code)
    )]
    pub(super) kernel: Kernel,
}

/// A candidate that matches no block: marks "previous pixel had no valid depth".
pub(super) const NONE: BlockCoord = [i32::MIN; 3];

/// Scratch of an `L`-lane march pass: per ray step, the block coordinates of each lane and
/// which lanes emit them.
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
pub(super) struct LaneBlocks<const L: usize> {
    pub(super) coords: [[[i32; L]; 3]; MAX_RAY_STEPS],
    pub(super) emit: [u32; MAX_RAY_STEPS],
}

#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
impl<const L: usize> LaneBlocks<L> {
    fn new() -> Self {
        LaneBlocks {
            coords: [[[0; L]; 3]; MAX_RAY_STEPS],
            emit: [0; MAX_RAY_STEPS],
        }
    }
}

/// Entries of the table of recently kept candidates in [`drop_repeats`] (a power of two).
const RECENT: usize = 1024;

/// Removes, in place, every candidate of `list` equal to one kept before it in the list, as
/// far as a direct-mapped table of recently kept blocks sees (no false drops; a repeat it does
/// not see stays; no block has the coordinates `NONE`, the march clamps to ±1e9 blocks);
/// returns the kept count. Only repeats go, so the blocks' order of first
/// appearance, and with it the order blocks are allocated and touched in, does not change.
/// Why: the march dedups a ray's steps against the pixel to its left only, so each block
/// came out about once per image row it spans, and looking all of those up in the block hash
/// was serial work of its own (≈ 1.3 ms a frame at 1 cm).
pub(super) fn drop_repeats(list: &mut [BlockCoord]) -> usize {
    let mut recent = [NONE; RECENT];
    let mut kept = 0;
    for i in 0..list.len() {
        let c = list[i];
        let seen = &mut recent[spatial_hash(c) as usize & (RECENT - 1)];
        if *seen != c {
            *seen = c;
            list[kept] = c;
            kept += 1;
        }
    }
    kept
}

impl RayMarch<'_, '_> {
    /// Writes the blocks crossed by the rays of `rows` into `out`, pixel by pixel and step by
    /// step, skipping a block equal to the same step's block of the pixel just left of it;
    /// returns (written, valid pixels). All kernels write identical lists.
    pub(super) fn collect(
        &self,
        rows: core::ops::Range<usize>,
        out: &mut [BlockCoord],
    ) -> (u32, u32) {
        let (mut n, mut valid) = (0usize, 0u32);
        // Once per band, not per row (zeroing it was a memset of up to 12 KB a row), and only
        // the selected kernel's.
        #[cfg(target_arch = "x86_64")]
        let (mut lanes8, mut lanes16) = (
            (self.kernel.0 == Kind::Avx2).then(LaneBlocks::<8>::new),
            (self.kernel.0 == Kind::Avx512).then(LaneBlocks::<16>::new),
        );
        #[cfg(target_arch = "aarch64")]
        let mut lanes4 = (self.kernel.0 == Kind::Neon).then(LaneBlocks::<4>::new);
        for row in rows {
            let mut last = [NONE; MAX_RAY_STEPS];
            #[cfg(target_arch = "x86_64")]
            let col = match (&mut lanes8, &mut lanes16) {
                // SAFETY: a `Kernel` exists only for instruction sets this CPU has.
                (_, Some(lanes)) => unsafe {
                    self.collect_row_avx512(row, &mut last, lanes, out, &mut n, &mut valid)
                },
                // SAFETY: as above.
                (Some(lanes), _) => unsafe {
                    self.collect_row_avx2(row, &mut last, lanes, out, &mut n, &mut valid)
                },
                (None, None) => 0,
            };
            #[cfg(target_arch = "aarch64")]
            let col = match &mut lanes4 {
                // SAFETY: a `Kernel` exists only for instruction sets this CPU has.
                Some(lanes) => unsafe {
                    self.collect_row_neon(row, &mut last, lanes, out, &mut n, &mut valid)
                },
                None => 0,
            };
            #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
            let col = 0;
            self.collect_row_scalar(row, col, &mut last, out, &mut n, &mut valid);
        }
        (n as u32, valid)
    }

    /// Ray direction (block units per metre of camera depth) of every pixel of `row` is
    /// `(base + col0 · rx) · inv_block`; returns `base` and the per-frame constants.
    pub(super) fn row_setup(&self, row: usize) -> RowSetup {
        let k = &self.frame.intrinsics;
        let R = self.frame.T_W_C.rotation.to_rotation_matrix();
        let R = R.matrix();
        let ry = (row as f32 - k.cy) * (1.0 / k.fy);
        let base = R.column(1) * ry + R.column(2);
        RowSetup {
            base: [base.x, base.y, base.z],
            col0: [R[(0, 0)], R[(1, 0)], R[(2, 0)]],
            t: (self.frame.T_W_C.translation.vector * self.inv_block).into(),
            inv_fx: 1.0 / k.fx,
            step_scale: 1.0 / (self.steps - 1) as f32,
        }
    }

    fn collect_row_scalar(
        &self,
        row: usize,
        first_col: usize,
        last: &mut [BlockCoord; MAX_RAY_STEPS],
        out: &mut [BlockCoord],
        n: &mut usize,
        valid: &mut u32,
    ) {
        let k = &self.frame.intrinsics;
        let w = k.width as usize;
        let (cfg, mu) = (self.config, self.config.truncation_m);
        let r = self.row_setup(row);
        let depths = &self.frame.depth[row * w..][..w];
        for (col, &raw) in depths.iter().enumerate().skip(first_col) {
            let d = raw as f32 * self.frame.depth_unit_m;
            if raw == 0 || d < cfg.min_depth_m || d > cfg.max_depth_m {
                last[..self.steps].fill(NONE);
                continue;
            }
            *valid += 1;
            let rx = (col as f32 - k.cx) * r.inv_fx;
            let ray: [f32; 3] =
                core::array::from_fn(|a| (r.base[a] + r.col0[a] * rx) * self.inv_block);
            let near = (d - mu).max(0.0);
            let step = (d + mu - near) * r.step_scale;
            for (s, last_s) in last.iter_mut().enumerate().take(self.steps) {
                let z = near + step * s as f32;
                let c: BlockCoord = core::array::from_fn(|a| floor_i32(r.t[a] + ray[a] * z));
                if c != *last_s {
                    *last_s = c;
                    out[*n] = c;
                    *n += 1;
                }
            }
        }
    }
}

/// Per-row constants of the march.
pub(super) struct RowSetup {
    pub(super) base: [f32; 3],
    pub(super) col0: [f32; 3],
    pub(super) t: [f32; 3],
    pub(super) inv_fx: f32,
    pub(super) step_scale: f32,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use crate::config::Config;
    use alloc::vec;
    use alloc::vec::Vec;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

    #[test]
    fn drop_repeats_keeps_first_appearances_in_order() {
        // A pseudo-random walk over 40 blocks, 5000 candidates with many repeats.
        let mut list: Vec<BlockCoord> = (0..5000u32)
            .map(|i| {
                let h = i.wrapping_mul(2654435761) >> 20;
                [
                    (h % 5) as i32 - 2,
                    (h / 5 % 4) as i32,
                    (h / 20 % 2) as i32 - 7,
                ]
            })
            .collect();
        let mut firsts: Vec<BlockCoord> = Vec::new();
        for c in &list {
            if !firsts.contains(c) {
                firsts.push(*c);
            }
        }
        let kept = drop_repeats(&mut list);
        // Every block at most RECENT distinct: the table sees every repeat, so exactly the
        // first appearances stay, in their order.
        assert_eq!(firsts.len(), 40);
        assert_eq!(&list[..kept], &firsts[..]);
        // More blocks than the table holds, each in runs of 4: the table no longer sees the
        // repeats of a later lap (it keeps them), but every run shrinks to one entry and no
        // block is lost.
        let mut wide: Vec<BlockCoord> = (0..20_000).map(|i| [i / 4 % 3000, 0, 0]).collect();
        let kept = drop_repeats(&mut wide);
        let mut seen: Vec<BlockCoord> = wide[..kept].to_vec();
        assert_eq!(kept, 5000);
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen.len(), 3000);
    }

    /// The candidate list and valid-pixel count of a whole frame, 8 cm blocks.
    fn candidates(
        frame: &Frame<'_>,
        config: &IntegrationConfig,
        steps: usize,
        kernel: Kernel,
    ) -> (Vec<BlockCoord>, u32) {
        let march = RayMarch {
            frame,
            config,
            inv_block: 1.0 / 0.08,
            steps,
            kernel,
        };
        let k = &frame.intrinsics;
        let mut out: Vec<BlockCoord> = vec![[0; 3]; k.pixel_count() * steps];
        let (n, valid) = march.collect(0..k.height as usize, &mut out);
        out.truncate(n as usize);
        (out, valid)
    }

    #[test]
    fn every_kernel_writes_the_scalar_candidate_list() {
        // 37 columns: two 16-pixel passes (four 8-pixel ones, nine 4-pixel ones) and a scalar
        // tail.
        let k = Intrinsics {
            fx: 30.0,
            fy: 31.0,
            cx: 18.0,
            cy: 11.5,
            width: 37,
            height: 23,
        };
        let base = Config::with_voxel_size(0.01).integration;
        // Also no near cut and a truncation past the nearest depths, so `max(d − μ, 0)` clamps.
        let mut shallow = base.clone();
        (shallow.min_depth_m, shallow.truncation_m) = (0.0, 0.3);
        // Holes, too near, too far, both range ends exactly, and runs of equal depth (so
        // neighbours share blocks and the left-neighbour skip matters).
        let depth: Vec<u16> = (0..k.pixel_count() as u32)
            .map(|i| {
                let h = i.wrapping_mul(0x9e37_79b9) >> 22;
                match h % 11 {
                    0 => 0,
                    1 => 150,
                    2 => 3500,
                    3 => 200,
                    4 => 3000,
                    _ => 400 + (i / 5 % 40) as u16 * 60,
                }
            })
            .collect();
        let turn = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.4)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -0.3);
        let frame = Frame {
            depth: &depth,
            depth_unit_m: 0.001,
            colour: None,
            T_W_C: Isometry3::from_parts(Translation3::new(0.31, -0.77, 1.3), turn),
            intrinsics: k,
        };
        for (config, steps) in [(&base, 2), (&base, 4), (&base, 9), (&shallow, 3)] {
            let list = |kernel: Kernel| candidates(&frame, config, steps, kernel);
            let scalar = list(Kernel::scalar());
            let in_range = |&&raw: &&u16| {
                let d_m = raw as f32 * 0.001;
                raw != 0 && d_m >= config.min_depth_m && d_m <= config.max_depth_m
            };
            let valid = depth.iter().filter(in_range).count();
            assert!(valid > 300 && valid < depth.len() - 50, "{valid} valid");
            assert_eq!(scalar.1 as usize, valid);
            assert!(scalar.0.len() > valid, "{} candidates", scalar.0.len());
            for kernel in Kernel::available() {
                assert_eq!(list(kernel), scalar, "{kernel:?}, {steps} steps");
            }
        }
    }

    /// Full 640×480 frames at four poses: a one-ulp change in a block coordinate (e.g. an FMA
    /// in `t + ray·z`) moves a `floor` somewhere among their 2.8 M coordinates, which the
    /// small image above almost never shows (checked: such an FMA fails this test).
    #[test]
    fn every_kernel_writes_the_scalar_list_of_full_frames() {
        let k = Intrinsics {
            fx: 577.87,
            fy: 577.87,
            cx: 319.5,
            cy: 239.5,
            width: 640,
            height: 480,
        };
        let config = Config::with_voxel_size(0.01).integration;
        let depth: Vec<u16> = (0..k.pixel_count() as u32)
            .map(|i| 700 + (i.wrapping_mul(0x9e37_79b9) >> 20) as u16)
            .collect();
        for pose in 0..4 {
            let turn = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.4 + 0.1 * pose as f32)
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -0.3);
            let frame = Frame {
                depth: &depth,
                depth_unit_m: 0.001,
                colour: None,
                T_W_C: Isometry3::from_parts(
                    Translation3::new(0.31 + 0.07 * pose as f32, -0.77, 1.3),
                    turn,
                ),
                intrinsics: k,
            };
            let list = |kernel: Kernel| candidates(&frame, &config, 3, kernel);
            let scalar = list(Kernel::scalar());
            // Depths 0.7-4.8 m: the ones past `max_depth_m` are skipped, the rest march.
            assert!(scalar.1 > 150_000, "{} valid", scalar.1);
            for kernel in Kernel::available() {
                assert!(list(kernel) == scalar, "{kernel:?}, pose {pose}");
            }
        }
    }
}
