//! The AVX2 visit pass of the block scan: eight visits at a time, with gathers for the eight
//! cube corners, the slot table, the snapshots and the visited voxels, and the change test
//! as lane-mask arithmetic.
//!
//! Why: the scalar pass ([`super::scan`]'s `visit_block`) cost about 300 thread-cycles a visit
//! on the 1 cm benches, and a cached second scan still cost 75-81 % of the first, so it is
//! bound by its work per visit (eight corner look-ups with a block choice each, a branchy
//! change test), not by memory. Here that work is branch-free and eight wide.
//!
//! It gives the scalar pass's bits: the gradient is summed in integers as `gradient_normal`
//! does, then the same IEEE operations in the same order (`vmulps`/`vaddps` without FMA,
//! `vsqrtps` and `vdivps` round as their scalar forms); the normal test and the SDF test
//! divide as `normal_turned` and `classify` do; the changes are written in visit order.
//! Lane masks are kept as bit sets (`movemask`), one bit per lane.

use super::scan::{BlockScan, ScanChange, Visit, CANDIDATE, LOCAL_MASK, TRACKED, UNTRACKED};
use super::surface::{Snapshot, NORMAL_SCALE};
use super::track::ChangeKind;
use crate::map::{Block, Voxel, TSDF_SCALE, VOXELS_PER_BLOCK};
use core::arch::x86_64::*;
use core::mem::{offset_of, size_of};

// The gathers read these 32-bit words: voxel word 0 the supervoxel, 1 the TSDF (low half),
// 2 and 3 the colour and label; snapshot words 0-2.
const _: () = {
    assert!(size_of::<Voxel>() == 16 && size_of::<Block>() == 16 * VOXELS_PER_BLOCK);
    assert!(offset_of!(Voxel, supervoxel) == 0 && offset_of!(Voxel, tsdf) == 4);
    assert!(offset_of!(Voxel, rgb) == 10 && offset_of!(Voxel, label) == 13);
    assert!(size_of::<Snapshot>() == 12 && offset_of!(Snapshot, normal_q) == 0);
    assert!(offset_of!(Snapshot, tsdf) == 6 && offset_of!(Snapshot, rgb) == 8);
    assert!(offset_of!(Snapshot, label) == 11);
};

/// 32-bit words per block.
const BLOCK_WORDS: i32 = (size_of::<Block>() / 4) as i32;

/// Visits per pass.
const LANES: usize = 8;

/// The bit set of the lanes of `v` whose sign bit is set (all-ones compare results).
#[target_feature(enable = "avx2")]
#[inline]
fn bits(v: __m256i) -> u32 {
    _mm256_movemask_ps(_mm256_castsi256_ps(v)) as u32
}

/// The all-ones lanes of bit set `m`, as a gather mask.
#[target_feature(enable = "avx2")]
#[inline]
fn lanes_of(m: u32) -> __m256i {
    let bit = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
    _mm256_cmpeq_epi32(_mm256_and_si256(_mm256_set1_epi32(m as i32), bit), bit)
}

/// 32-bit words `base[index]` of the lanes in bit set `m` (0 in the others; those are not
/// read).
///
/// # Safety
/// Every lane of `index` in `m` must index a readable word of `base`.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn gather(base: *const i32, index: __m256i, m: u32) -> __m256i {
    // SAFETY: by the caller; masked-off lanes are not accessed.
    unsafe { _mm256_mask_i32gather_epi32::<4>(_mm256_setzero_si256(), base, index, lanes_of(m)) }
}

/// The scalar pass's result for `visit`, eight visits at a time.
///
/// # Safety
/// The CPU must support AVX2, and `simd_fits` must hold for the visit's map and surface set
/// (every gather index is then a non-negative `i32`).
#[target_feature(enable = "avx2")]
pub(super) unsafe fn visit_block(visit: &Visit, scan: &mut BlockScan) {
    let (map, surface, config) = (visit.map, visit.surface, visit.config);
    let blocks = map.blocks();
    let b = visit.block as usize;
    let voxels = &blocks[b].voxels;
    let block_words = blocks.as_ptr() as *const i32;
    let table = surface.slot_table();
    let snapshots = &surface.snapshot;
    let snap_words = snapshots.as_ptr() as *const i32;
    // Tracked bits exist only for blocks the slot table covers; checked so that a gather can
    // never read past it.
    let table_covers = (b + 1) * VOXELS_PER_BLOCK <= table.len();
    let corner_index = visit.corner_blocks.map(|i| i.map_or(-1, |i| i as i32));
    // SAFETY: 8 i32 read from an 8-element array.
    let corner_index = unsafe { _mm256_loadu_si256(corner_index.as_ptr() as *const __m256i) };
    let zero = _mm256_setzero_si256();
    let seven = _mm256_set1_epi32(7);
    let byte = _mm256_set1_epi32(0xff);
    let one = _mm256_set1_epi32(1);
    let own_words = _mm256_set1_epi32(visit.block as i32 * BLOCK_WORDS);
    let table_base = _mm256_set1_epi32((b * VOXELS_PER_BLOCK) as i32);
    let cos_min = _mm256_set1_ps(config.normal_change_cos);
    let sdf_min = _mm256_set1_ps(config.sdf_change);
    let colour_min = _mm256_set1_epi32(i32::from(config.colour_change));
    let slot_count = _mm256_set1_epi32(snapshots.len() as i32);
    let (add, sub) = (_mm256_add_epi32, _mm256_sub_epi32);
    let low_half = |v: __m256i| _mm256_srai_epi32::<16>(_mm256_slli_epi32::<16>(v));
    let channel = |v: __m256i, shift: i32| {
        _mm256_and_si256(_mm256_srlv_epi32(v, _mm256_set1_epi32(shift)), byte)
    };
    for chunk in visit.visits.chunks(LANES) {
        let mut entries = [0u32; LANES];
        entries[..chunk.len()].copy_from_slice(chunk);
        let lanes = (1u32 << chunk.len()) - 1;
        // SAFETY: 8 u32 read from an 8-element array.
        let entry = unsafe { _mm256_loadu_si256(entries.as_ptr() as *const __m256i) };
        let has = |flag: u32| {
            let f = _mm256_set1_epi32(flag as i32);
            lanes & bits(_mm256_cmpeq_epi32(_mm256_and_si256(entry, f), f))
        };
        let (candidate, tracked) = (has(CANDIDATE), has(TRACKED));
        let local = _mm256_and_si256(entry, _mm256_set1_epi32(LOCAL_MASK as i32));
        let x = _mm256_and_si256(local, seven);
        let y = _mm256_and_si256(_mm256_srli_epi32::<3>(local), seven);
        let z = _mm256_srli_epi32::<6>(local);

        // The eight corners: block (dx + 2 dy + 4 dz of the block crossings) and TSDF word.
        let mut word = [zero; 8];
        let mut present = candidate;
        for (k, w) in word.iter_mut().enumerate() {
            let cx = add(x, _mm256_set1_epi32((k & 1) as i32));
            let cy = add(y, _mm256_set1_epi32((k >> 1 & 1) as i32));
            let cz = add(z, _mm256_set1_epi32((k >> 2 & 1) as i32));
            let kb = add(
                _mm256_srli_epi32::<3>(cx),
                add(
                    _mm256_slli_epi32::<1>(_mm256_srli_epi32::<3>(cy)),
                    _mm256_slli_epi32::<2>(_mm256_srli_epi32::<3>(cz)),
                ),
            );
            let l = _mm256_or_si256(
                _mm256_and_si256(cx, seven),
                _mm256_or_si256(
                    _mm256_slli_epi32::<3>(_mm256_and_si256(cy, seven)),
                    _mm256_slli_epi32::<6>(_mm256_and_si256(cz, seven)),
                ),
            );
            let block = _mm256_permutevar8x32_epi32(corner_index, kb);
            present &= !bits(block);
            // Word 1 of voxel l of the block.
            *w = add(
                _mm256_mullo_epi32(block, _mm256_set1_epi32(BLOCK_WORDS)),
                add(_mm256_slli_epi32::<2>(l), one),
            );
        }
        // SAFETY: gathered lanes have all eight corner blocks present (< 2^20 blocks, so the
        // word index fits an i32) and local indices < 512.
        let t: [__m256i; 8] = word.map(|w| low_half(unsafe { gather(block_words, w, present) }));
        let edges = |a: [usize; 4], b: [usize; 4]| {
            add(
                add(sub(t[a[0]], t[b[0]]), sub(t[a[1]], t[b[1]])),
                add(sub(t[a[2]], t[b[2]]), sub(t[a[3]], t[b[3]])),
            )
        };
        let g = [
            edges([1, 3, 5, 7], [0, 2, 4, 6]),
            edges([2, 3, 6, 7], [0, 1, 4, 5]),
            edges([4, 5, 6, 7], [0, 1, 2, 3]),
        ];
        let any = _mm256_or_si256(_mm256_or_si256(g[0], g[1]), g[2]);
        let on = present & !bits(_mm256_cmpeq_epi32(any, zero));
        let gf = g.map(|c| _mm256_cvtepi32_ps(c));
        let sum = _mm256_add_ps(
            _mm256_add_ps(_mm256_mul_ps(gf[0], gf[0]), _mm256_mul_ps(gf[1], gf[1])),
            _mm256_mul_ps(gf[2], gf[2]),
        );
        let len = _mm256_sqrt_ps(sum);
        let n = gf.map(|c| _mm256_div_ps(c, len));

        // Slots: the table holds slot + 1 at block · 512 + local.
        let tracked = if table_covers { tracked } else { 0 };
        // SAFETY: (b + 1) · 512 ≤ table.len() ≤ i32::MAX and local < 512.
        let slot1 = unsafe { gather(table.as_ptr() as *const i32, add(table_base, local), tracked) };
        let slotted = tracked & !bits(_mm256_cmpeq_epi32(slot1, zero));
        let slot = sub(slot1, one);
        let both = on & slotted & bits(_mm256_cmpgt_epi32(slot_count, slot));

        // The visited voxel's words 0, 2, 3 and its snapshot's three words.
        let own = add(own_words, _mm256_slli_epi32::<2>(local));
        let snap = add(add(slot, slot), slot);
        // SAFETY: `own` indexes block b's voxel words (b < 2^20); `snap` the three words of
        // a slot below `snapshots.len()` ≤ 2^28.
        let [supervoxel, w2, w3, s0, s1, s2] = unsafe {
            [
                gather(block_words, own, both),
                gather(block_words, add(own, _mm256_set1_epi32(2)), both),
                gather(block_words, add(own, _mm256_set1_epi32(3)), both),
                gather(snap_words, snap, both),
                gather(snap_words, add(snap, one), both),
                gather(snap_words, add(snap, _mm256_set1_epi32(2)), both),
            ]
        };
        let q = [low_half(s0), _mm256_srai_epi32::<16>(s0), low_half(s1)]
            .map(|c| _mm256_cvtepi32_ps(c));
        // `normal_turned`: ((n0 q0 + n1 q1) + n2 q2) / NORMAL_SCALE < cos.
        let cos = _mm256_div_ps(
            _mm256_add_ps(
                _mm256_add_ps(_mm256_mul_ps(n[0], q[0]), _mm256_mul_ps(n[1], q[1])),
                _mm256_mul_ps(n[2], q[2]),
            ),
            _mm256_set1_ps(NORMAL_SCALE),
        );
        let turned = both & bits(_mm256_castps_si256(_mm256_cmp_ps::<_CMP_LT_OQ>(cos, cos_min)));
        let unclustered = both & bits(_mm256_cmpeq_epi32(supervoxel, zero));
        let rest = both & !unclustered;
        // `classify`: |Δtsdf| / TSDF_SCALE > sdf_change, then the colour, then the label.
        let dsdf = _mm256_div_ps(
            _mm256_cvtepi32_ps(_mm256_abs_epi32(sub(t[0], _mm256_srai_epi32::<16>(s1)))),
            _mm256_set1_ps(TSDF_SCALE),
        );
        let moved = bits(_mm256_castps_si256(_mm256_cmp_ps::<_CMP_GT_OQ>(dsdf, sdf_min)));
        let geometry = rest & (turned | moved);
        let rgb = [channel(w2, 16), channel(w2, 24), channel(w3, 0)];
        let snap_rgb = [channel(s2, 0), channel(s2, 8), channel(s2, 16)];
        let dc = add(
            add(
                _mm256_abs_epi32(sub(rgb[0], snap_rgb[0])),
                _mm256_abs_epi32(sub(rgb[1], snap_rgb[1])),
            ),
            _mm256_abs_epi32(sub(rgb[2], snap_rgb[2])),
        );
        let colour = rest & !geometry & bits(_mm256_cmpgt_epi32(dc, colour_min));
        let label_same = bits(_mm256_cmpeq_epi32(channel(w3, 8), channel(s2, 24)));
        let relabelled = rest & !geometry & !colour & !label_same;
        let new = (on & !slotted) | unclustered;
        let removed = slotted & !on;
        let changed = new | removed | geometry | colour | relabelled;
        scan.on_surface += on.count_ones();
        if changed == 0 {
            continue;
        }
        let mut normal = [[0f32; LANES]; 3];
        for (out, v) in normal.iter_mut().zip(n) {
            // SAFETY: 8 f32 into an 8-element array.
            unsafe { _mm256_storeu_ps(out.as_mut_ptr(), v) };
        }
        let mut slots = [0u32; LANES];
        // SAFETY: 8 u32 into an 8-element array.
        unsafe { _mm256_storeu_si256(slots.as_mut_ptr() as *mut __m256i, slot) };
        let mut pending = changed;
        while pending != 0 {
            let i = pending.trailing_zeros() as usize;
            let bit = 1 << i;
            pending &= pending - 1;
            let kind = if new & bit != 0 {
                ChangeKind::New
            } else if removed & bit != 0 {
                ChangeKind::Removed
            } else if geometry & bit != 0 {
                ChangeKind::Geometry
            } else if colour & bit != 0 {
                ChangeKind::Colour
            } else {
                ChangeKind::Label
            };
            let local = (entries[i] & LOCAL_MASK) as usize;
            let voxel = &voxels[local];
            scan.push(ScanChange {
                local: local as u16,
                kind,
                slot: if slotted & bit != 0 { slots[i] } else { UNTRACKED },
                normal: (on & bit != 0).then(|| [normal[0][i], normal[1][i], normal[2][i]]),
                old_supervoxel: voxel.supervoxel,
                tsdf: voxel.tsdf,
                rgb: voxel.rgb,
                label: voxel.label,
                normal_moved: turned & geometry & bit != 0,
            });
        }
    }
}
