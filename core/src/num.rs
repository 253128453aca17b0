//! Exact float-to-integer helpers without libm's software routines: `core` has no `floor` or
//! `round` instruction wrappers, and libm's are calls with bit tests, which the per-voxel
//! passes (integration, snapshots, R-cell keys) pay millions of times a second.

/// `floor` as an integer without libm (a software routine on every target) and without the
/// saturating `as` conversion (a dozen instructions): the input is first bounded to ±1e9, which
/// also maps NaN to −1e9 (`f32::max` ignores NaN), so the unchecked conversion is always defined.
#[inline]
pub(crate) fn floor_i32(x: f32) -> i32 {
    #[allow(clippy::manual_clamp)] // clamp would keep NaN; max/min map it into range
    let x = x.max(-1e9).min(1e9);
    // SAFETY: x is finite and within i32 range.
    let i: i32 = unsafe { x.to_int_unchecked() };
    i - ((x < i as f32) as i32)
}

/// `libm::roundf` (half away from zero; a zero result may differ in sign), in a few
/// instructions: `x as i32` truncates, and `x - t` is exact for |x| < 2^31; larger values,
/// infinities and NaN are returned as they are, as `roundf` does.
#[inline]
pub(crate) fn round_half_away(x: f32) -> f32 {
    if x.is_nan() || x.abs() >= 2_147_483_648.0 {
        return x;
    }
    let t = x as i32 as f32;
    let f = x - t;
    t + f32::from(u8::from(f >= 0.5)) - f32::from(u8::from(f <= -0.5))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_matches_libm_within_its_bound() {
        for i in -100_000i32..100_000 {
            let x = i as f32 * 0.37;
            for y in [x, x.next_down(), x.next_up(), i as f32] {
                assert_eq!(floor_i32(y), libm::floorf(y) as i32, "{y}");
            }
        }
        // Large exact integers and halves below the bound.
        for y in [
            16_777_217.0f32,
            8_388_607.5,
            -8_388_607.5,
            999_999_936.0,
            -1e9,
        ] {
            assert_eq!(floor_i32(y), libm::floorf(y) as i32, "{y}");
        }
        // Beyond the bound, clamped; NaN to the lower bound.
        let clamped = [2e9, f32::INFINITY, -2e9, f32::NEG_INFINITY, f32::NAN].map(floor_i32);
        assert_eq!(
            clamped,
            [
                1_000_000_000,
                1_000_000_000,
                -1_000_000_000,
                -1_000_000_000,
                -1_000_000_000
            ]
        );
    }

    #[test]
    fn rounding_matches_libm_everywhere_near_the_halves() {
        let mut checked = 0;
        for i in -70_000i32..70_000 {
            let half = i as f32 * 0.5;
            let mut x = half;
            // Each half, its two float neighbours either side, and a value between halves.
            for _ in 0..2 {
                x = x.next_down();
            }
            for _ in 0..5 {
                // Equal as values (the sign of a zero may differ; `as i16` drops it).
                assert_eq!(round_half_away(x), libm::roundf(x), "{x}");
                x = x.next_up();
                checked += 1;
            }
            let y = half + 0.2;
            assert_eq!(round_half_away(y), libm::roundf(y), "{y}");
        }
        // Halves and their neighbours up to 2^23 (above it every float is an integer), the
        // bound 2^31 and its neighbours, and the extremes.
        let mut far = vec![0.0, -0.0, 1e-45, -1e-45, f32::MAX, f32::MIN, 3e9, -3e9];
        for h in [1_048_576.5f32, 4_194_303.5, 8_388_607.5, 2_147_483_648.0] {
            for y in [h, -h] {
                far.extend([y.next_down(), y, y.next_up()]);
            }
        }
        for x in far.into_iter().chain([f32::INFINITY, f32::NEG_INFINITY]) {
            assert_eq!(round_half_away(x), libm::roundf(x), "{x}");
            assert_eq!(round_half_away(x) as i16, libm::roundf(x) as i16, "{x}");
        }
        assert!(round_half_away(f32::NAN).is_nan());
        assert_eq!(round_half_away(f32::NAN) as i16, 0);
        assert!(checked > 500_000);
    }
}
