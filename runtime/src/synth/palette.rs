//! Appearance of the procedural rooms: every instance (furniture, walls, floor alike) draws its
//! two colours and its texture from one palette shared by all classes, so that colour and
//! pattern never name the class. A fixed colour per class is a shortcut a network learns on
//! synthetic rooms and real rooms break (`evaluation.md`); real furniture of any class comes in
//! woods, greys, whites and saturated paints alike.

use super::primitive::Texture;
use super::rng::Rng;

/// Two colours and the pattern that mixes them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Appearance {
    /// Base colour.
    pub(super) albedo: [u8; 3],
    /// Second colour of the pattern.
    pub(super) albedo2: [u8; 3],
    /// Pattern.
    pub(super) texture: Texture,
}

/// Draws one appearance, independently of what it will cover.
pub(super) fn draw(rng: &mut Rng) -> Appearance {
    let hsv = colour_hsv(rng);
    let albedo = hsv_to_rgb(hsv);
    // The second colour is a darker or lighter shade of the first (grain, shadows between
    // boards) or, less often, an unrelated colour (two-tone pieces, printed fabric).
    let albedo2 = if rng.chance(0.65) {
        let value = (hsv[2] * rng.range(0.5, 1.3)).clamp(0.03, 1.0);
        hsv_to_rgb([hsv[0] + rng.range(-0.03, 0.03), hsv[1], value])
    } else {
        hsv_to_rgb(colour_hsv(rng))
    };
    Appearance {
        albedo,
        albedo2,
        texture: texture(rng),
    }
}

/// Hue, saturation and value in [0, 1]: a mixture of material families, each broad.
fn colour_hsv(rng: &mut Rng) -> [f32; 3] {
    match rng.below(4) {
        // Woods and browns.
        0 => [
            rng.range(0.03, 0.12),
            rng.range(0.3, 0.8),
            rng.range(0.15, 0.85),
        ],
        // Greys, whites and blacks.
        1 => [rng.unit(), rng.range(0.0, 0.12), rng.range(0.05, 0.97)],
        // Saturated paints and fabrics.
        2 => [rng.unit(), rng.range(0.45, 1.0), rng.range(0.25, 1.0)],
        // Muted and pastel tones.
        _ => [rng.unit(), rng.range(0.1, 0.45), rng.range(0.35, 0.95)],
    }
}

/// A pattern with its scale, metres.
fn texture(rng: &mut Rng) -> Texture {
    match rng.below(6) {
        0 | 1 => Texture::Plain,
        2 => Texture::Stripes {
            axis: rng.below(3),
            period_m: rng.range(0.03, 0.5),
        },
        3 => Texture::Checker {
            cell_m: rng.range(0.05, 0.6),
        },
        4 => Texture::Wood {
            period_m: rng.range(0.03, 0.2),
        },
        _ => Texture::Mottled {
            cell_m: rng.range(0.01, 0.15),
        },
    }
}

/// HSV (hue wrapping at 1) to 8-bit RGB.
fn hsv_to_rgb([h, s, v]: [f32; 3]) -> [u8; 3] {
    let h6 = (h - libm::floorf(h)) * 6.0;
    let sector = libm::floorf(h6);
    let f = h6 - sector;
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
    let rgb = match sector as i32 {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    };
    rgb.map(|c| (c * 255.0).round().clamp(0.0, 255.0) as u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hsv_primaries_and_greys() {
        assert_eq!(hsv_to_rgb([0.0, 1.0, 1.0]), [255, 0, 0]);
        assert_eq!(hsv_to_rgb([1.0 / 3.0, 1.0, 1.0]), [0, 255, 0]);
        assert_eq!(hsv_to_rgb([2.0 / 3.0, 1.0, 1.0]), [0, 0, 255]);
        assert_eq!(hsv_to_rgb([0.7, 0.0, 0.5]), [128, 128, 128]);
    }

    #[test]
    fn palette_spans_dark_bright_grey_and_saturated() {
        let mut rng = Rng::new(1, 0);
        let draws: Vec<[u8; 3]> = (0..2000).map(|_| draw(&mut rng).albedo).collect();
        let luma = |c: &[u8; 3]| (c[0] as f32 + c[1] as f32 + c[2] as f32) / 765.0;
        let chroma = |c: &[u8; 3]| {
            (*c.iter().max().unwrap_or(&0) as f32 - *c.iter().min().unwrap_or(&0) as f32) / 255.0
        };
        let share = |f: &dyn Fn(&[u8; 3]) -> bool| {
            draws.iter().filter(|c| f(c)).count() as f32 / draws.len() as f32
        };
        assert!(share(&|c| luma(c) < 0.15) > 0.05);
        assert!(share(&|c| luma(c) > 0.8) > 0.05);
        assert!(share(&|c| chroma(c) < 0.08) > 0.15);
        assert!(share(&|c| chroma(c) > 0.5) > 0.1);
    }
}
