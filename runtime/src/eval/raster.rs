//! `rasterise`: draws a labelled mesh or labelled surface points into an RGB image through an
//! orthographic camera, nearest surface wins (z-buffer), shaded by Lambert's cosine law.
//!
//! Software only, so pictures of a map can be written on a headless machine (CI, a server)
//! without a GPU or a window. The camera is orthographic because the pictures are read like a
//! floor plan: sizes do not shrink with distance, and framing from the bounds is exact.
//!
//! Faces pointing away from the camera are culled. Marching cubes orients every triangle
//! towards free space, and surface points carry outward normals when the source has them, so a
//! room seen from above or outside shows its inside: the ceiling's underside and the back of
//! the near walls turn away and vanish (a "dollhouse" view). Geometry above a cut height is
//! dropped as well, for point sets without normals.

/// An RGB image with a depth per pixel; a pixel is drawn only where nothing nearer was.
#[derive(Debug, Clone, PartialEq)]
pub struct Canvas {
    width: u32,
    height: u32,
    rgb: Vec<[u8; 3]>,
    depth: Vec<f32>,
}

impl Canvas {
    /// A `width` × `height` canvas filled with `background`, nothing drawn yet.
    pub fn new(width: u32, height: u32, background: [u8; 3]) -> Self {
        let n = width as usize * height as usize;
        Canvas {
            width,
            height,
            rgb: vec![background; n],
            depth: vec![f32::INFINITY; n],
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Pixel colours, row-major from the top-left.
    pub fn pixels(&self) -> &[[u8; 3]] {
        &self.rgb
    }

    /// Whether something was drawn at pixel (x, y).
    pub fn is_drawn(&self, x: u32, y: u32) -> bool {
        self.index(x, y)
            .and_then(|i| self.depth.get(i))
            .is_some_and(|d| d.is_finite())
    }

    fn index(&self, x: u32, y: u32) -> Option<usize> {
        (x < self.width && y < self.height).then(|| y as usize * self.width as usize + x as usize)
    }

    /// Writes `rgb` at (x, y) when `depth` is nearer than what is there.
    fn plot(&mut self, x: u32, y: u32, depth: f32, rgb: [u8; 3]) {
        let Some(i) = self.index(x, y) else { return };
        if let (Some(d), Some(c)) = (self.depth.get_mut(i), self.rgb.get_mut(i)) {
            if depth < *d {
                *d = depth;
                *c = rgb;
            }
        }
    }
}

/// An axis-aligned box, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Lowest corner.
    pub min: [f32; 3],
    /// Highest corner.
    pub max: [f32; 3],
}

impl Bounds {
    /// The box around the finite points; `None` when there are none.
    pub fn of(points: &[[f32; 3]]) -> Option<Self> {
        let mut finite = points.iter().filter(|p| p.iter().all(|c| c.is_finite()));
        let first = *finite.next()?;
        Some(finite.fold(
            Bounds {
                min: first,
                max: first,
            },
            |b, p| Bounds {
                min: [0, 1, 2].map(|k| b.min[k].min(p[k])),
                max: [0, 1, 2].map(|k| b.max[k].max(p[k])),
            },
        ))
    }

    fn corners(&self) -> impl Iterator<Item = [f32; 3]> + '_ {
        (0..8).map(move |k| {
            [0, 1, 2].map(|a| {
                if k >> a & 1 == 0 {
                    self.min[a]
                } else {
                    self.max[a]
                }
            })
        })
    }
}

/// An orthographic camera: pixel x along `right`, pixel y against `up`, depth along `forward`
/// (the viewing direction), `px_per_m` pixels per metre, `centre` at the image centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrthoCamera {
    right: [f32; 3],
    up: [f32; 3],
    forward: [f32; 3],
    centre: [f32; 3],
    px_per_m: f32,
    width: u32,
    height: u32,
}

impl OrthoCamera {
    /// Looks along `forward` with `up_hint` as the image's up (it need not be orthogonal to
    /// `forward`, only not parallel); `None` for a degenerate direction or scale.
    pub fn new(
        forward: [f32; 3],
        up_hint: [f32; 3],
        centre: [f32; 3],
        px_per_m: f32,
        (width, height): (u32, u32),
    ) -> Option<Self> {
        let forward = normalised(forward)?;
        let right = normalised(cross(forward, up_hint))?;
        let up = cross(right, forward);
        (px_per_m.is_finite() && px_per_m > 0.0 && centre.iter().all(|c| c.is_finite())).then_some(
            OrthoCamera {
                right,
                up,
                forward,
                centre,
                px_per_m,
                width,
                height,
            },
        )
    }

    /// The camera along `forward` that fits `bounds` into the image with `margin` (a share of
    /// the image, e.g. 0.04) free on each side: framing from the bounds, so a room of any size
    /// fills the picture.
    pub fn framing(
        forward: [f32; 3],
        up_hint: [f32; 3],
        bounds: &Bounds,
        size: (u32, u32),
        margin: f32,
    ) -> Option<Self> {
        let centre = [0, 1, 2].map(|k| 0.5 * (bounds.min[k] + bounds.max[k]));
        let probe = OrthoCamera::new(forward, up_hint, centre, 1.0, size)?;
        let (mut half_x, mut half_y) = (0f32, 0f32);
        for c in bounds.corners() {
            let d = sub(c, centre);
            half_x = half_x.max(dot(d, probe.right).abs());
            half_y = half_y.max(dot(d, probe.up).abs());
        }
        let usable = (1.0 - 2.0 * margin).max(0.05);
        let fit = |pixels: u32, half: f32| usable * pixels as f32 / (2.0 * half.max(1e-3));
        let px_per_m = fit(size.0, half_x).min(fit(size.1, half_y));
        OrthoCamera::new(forward, up_hint, centre, px_per_m, size)
    }

    /// Pixel coordinates (continuous, y down) and depth of a world point.
    pub fn project(&self, p: [f32; 3]) -> [f32; 3] {
        let d = sub(p, self.centre);
        [
            0.5 * self.width as f32 + self.px_per_m * dot(d, self.right),
            0.5 * self.height as f32 - self.px_per_m * dot(d, self.up),
            dot(d, self.forward),
        ]
    }

    /// Pixels per metre.
    pub fn px_per_m(&self) -> f32 {
        self.px_per_m
    }

    /// `rgb` lit by a light from behind the camera's upper left: Lambert's cosine over a third
    /// of ambient, so faces facing the viewer are bright and slanted ones darker.
    pub fn shade(&self, rgb: [u8; 3], normal: [f32; 3]) -> [u8; 3] {
        let towards_light =
            [0, 1, 2].map(|k| -0.8 * self.forward[k] + 0.45 * self.up[k] - 0.35 * self.right[k]);
        let lambert = normalised(towards_light)
            .zip(normalised(normal))
            .map_or(1.0, |(l, n)| dot(l, n).max(0.0));
        let f = 0.35 + 0.65 * lambert;
        rgb.map(|c| (f32::from(c) * f).round().clamp(0.0, 255.0) as u8)
    }

    /// Whether a surface with this normal faces away from the camera (and is culled).
    fn faces_away(&self, normal: [f32; 3]) -> bool {
        dot(normal, self.forward) >= 0.0
    }
}

/// What to draw.
#[derive(Debug, Clone, Copy)]
pub enum Geometry<'a> {
    /// A triangle mesh, counter-clockwise seen from free space, a colour per vertex; each pixel
    /// takes the colour of the triangle's nearest vertex, so label borders stay sharp.
    Triangles {
        /// Vertex positions, metres.
        positions: &'a [[f32; 3]],
        /// Vertex indices; triangles naming a missing vertex are skipped.
        triangles: &'a [[u32; 3]],
        /// Vertex colours.
        colours: &'a [[u8; 3]],
    },
    /// Surface points drawn as squares of side 2 `radius_px` + 1 (squares of the points'
    /// spacing tile a surface without the holes discs leave between their diagonals), with
    /// outward normals when known (without them nothing is culled and points are shaded as
    /// facing the camera).
    Splats {
        /// Point positions, metres.
        positions: &'a [[f32; 3]],
        /// Outward unit normals, one per point, when known.
        normals: Option<&'a [[f32; 3]]>,
        /// Point colours.
        colours: &'a [[u8; 3]],
        /// Half the square's side less half a pixel, pixels (0: one pixel).
        radius_px: u32,
    },
}

/// Draws `geometry` into `canvas` through `camera`, dropping everything with a vertex (or
/// point) above `cut_z` (world z, metres; `f32::INFINITY` keeps all) and every face turned
/// away from the camera.
pub fn rasterise(canvas: &mut Canvas, camera: &OrthoCamera, geometry: &Geometry<'_>, cut_z: f32) {
    match *geometry {
        Geometry::Triangles {
            positions,
            triangles,
            colours,
        } => {
            for tri in triangles {
                let (Some(a), Some(b), Some(c)) = (
                    positions.get(tri[0] as usize),
                    positions.get(tri[1] as usize),
                    positions.get(tri[2] as usize),
                ) else {
                    continue;
                };
                if a[2] > cut_z || b[2] > cut_z || c[2] > cut_z {
                    continue;
                }
                let normal = cross(sub(*b, *a), sub(*c, *a));
                if camera.faces_away(normal) {
                    continue;
                }
                let rgb = tri.map(|v| colours.get(v as usize).copied().unwrap_or([0; 3]));
                let shaded = rgb.map(|c| camera.shade(c, normal));
                fill_triangle(canvas, [a, b, c].map(|p| camera.project(*p)), shaded);
            }
        }
        Geometry::Splats {
            positions,
            normals,
            colours,
            radius_px,
        } => {
            let r = radius_px as i64;
            for (i, (p, rgb)) in positions.iter().zip(colours).enumerate() {
                if p[2] > cut_z {
                    continue;
                }
                let normal = normals.and_then(|n| n.get(i)).copied();
                if normal.is_some_and(|n| camera.faces_away(n)) {
                    continue;
                }
                let toward_camera = camera.forward.map(|c| -c);
                let shaded = camera.shade(*rgb, normal.unwrap_or(toward_camera));
                let [x, y, z] = camera.project(*p);
                if !(x.is_finite() && y.is_finite() && z.is_finite()) {
                    continue;
                }
                let (cx, cy) = (x.floor() as i64, y.floor() as i64);
                for dy in -r..=r {
                    for dx in -r..=r {
                        if let (Ok(px), Ok(py)) = (u32::try_from(cx + dx), u32::try_from(cy + dy)) {
                            canvas.plot(px, py, z, shaded);
                        }
                    }
                }
            }
        }
    }
}

/// Fills the pixels whose centres lie inside the projected triangle `v` (either winding),
/// depth interpolated linearly, colour of the vertex with the largest barycentric weight.
fn fill_triangle(canvas: &mut Canvas, v: [[f32; 3]; 3], rgb: [[u8; 3]; 3]) {
    let area = edge(v[0], v[1], v[2]);
    if !area.is_finite() || area == 0.0 {
        return;
    }
    let lo = |k: usize| v.iter().map(|p| p[k]).fold(f32::INFINITY, f32::min);
    let hi = |k: usize| v.iter().map(|p| p[k]).fold(f32::NEG_INFINITY, f32::max);
    let clamp = |x: f32, n: u32| x.clamp(0.0, n as f32) as u32;
    let (x0, x1) = (
        clamp(lo(0).floor(), canvas.width),
        clamp(hi(0).ceil(), canvas.width),
    );
    let (y0, y1) = (
        clamp(lo(1).floor(), canvas.height),
        clamp(hi(1).ceil(), canvas.height),
    );
    for y in y0..y1 {
        for x in x0..x1 {
            let p = [x as f32 + 0.5, y as f32 + 0.5, 0.0];
            let w = [
                edge(v[1], v[2], p) / area,
                edge(v[2], v[0], p) / area,
                edge(v[0], v[1], p) / area,
            ];
            if w.iter().any(|&w| w < 0.0) {
                continue;
            }
            let depth = w[0] * v[0][2] + w[1] * v[1][2] + w[2] * v[2][2];
            let nearest = if w[0] >= w[1] && w[0] >= w[2] {
                0
            } else if w[1] >= w[2] {
                1
            } else {
                2
            };
            canvas.plot(x, y, depth, rgb[nearest]);
        }
    }
}

/// Twice the signed area of (a, b, p) in the image plane.
fn edge(a: [f32; 3], b: [f32; 3], p: [f32; 3]) -> f32 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalised(v: [f32; 3]) -> Option<[f32; 3]> {
    let n = dot(v, v).sqrt();
    (n.is_finite() && n > 1e-12).then(|| v.map(|c| c / n))
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOWN: [f32; 3] = [0.0, 0.0, -1.0];
    const NORTH: [f32; 3] = [0.0, 1.0, 0.0];

    /// A unit square at height z, counter-clockwise seen from above.
    fn square(z: f32) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let p = vec![[0.0, 0.0, z], [1.0, 0.0, z], [1.0, 1.0, z], [0.0, 1.0, z]];
        (p, vec![[0, 1, 2], [0, 2, 3]])
    }

    fn count(canvas: &Canvas, rgb: [u8; 3]) -> usize {
        canvas.pixels().iter().filter(|&&c| c == rgb).count()
    }

    /// Seen from above at 50 px/m, a unit square of one class covers exactly 50 × 50 pixels in
    /// its shaded class colour, and nothing else is drawn.
    #[test]
    fn a_unit_square_seen_top_down_covers_its_pixels_in_its_colour() {
        let camera = OrthoCamera::new(DOWN, NORTH, [0.5, 0.5, 0.0], 50.0, (100, 100)).unwrap();
        let mut canvas = Canvas::new(100, 100, [255; 3]);
        let (positions, triangles) = square(0.0);
        let chair = [188, 189, 34];
        let colours = vec![chair; 4];
        let mesh = Geometry::Triangles {
            positions: &positions,
            triangles: &triangles,
            colours: &colours,
        };
        rasterise(&mut canvas, &camera, &mesh, f32::INFINITY);
        let lit = camera.shade(chair, [0.0, 0.0, 1.0]);
        assert_eq!(count(&canvas, lit), 2500);
        assert_eq!(count(&canvas, [255; 3]), 100 * 100 - 2500);
        assert!(canvas.is_drawn(25, 25) && canvas.is_drawn(74, 74));
        assert!(!canvas.is_drawn(24, 50) && !canvas.is_drawn(75, 50));
        // North is up: the square's +y edge is near pixel row 25.
        assert_eq!(camera.project([0.0, 1.0, 0.0])[..2], [25.0, 25.0]);
    }

    /// Of two overlapping squares the nearer one (higher, seen from above) is drawn, in either
    /// drawing order; the same square turned to face down is culled; one above the cut is
    /// dropped.
    #[test]
    fn the_z_buffer_keeps_the_nearer_triangle_and_back_faces_are_culled() {
        let camera = OrthoCamera::new(DOWN, NORTH, [0.5, 0.5, 0.0], 50.0, (100, 100)).unwrap();
        let (low, tris) = square(0.0);
        let (high, _) = square(1.0);
        let (red, blue) = ([200, 0, 0], [0, 0, 200]);
        let up = [0.0, 0.0, 1.0];
        for high_first in [false, true] {
            let mut canvas = Canvas::new(100, 100, [255; 3]);
            let mut draw = |p: &[[f32; 3]], rgb| {
                let colours = vec![rgb; 4];
                let g = Geometry::Triangles {
                    positions: p,
                    triangles: &tris,
                    colours: &colours,
                };
                rasterise(&mut canvas, &camera, &g, f32::INFINITY);
            };
            if high_first {
                draw(&high, blue);
                draw(&low, red);
            } else {
                draw(&low, red);
                draw(&high, blue);
            }
            assert_eq!(count(&canvas, camera.shade(blue, up)), 2500);
            assert_eq!(count(&canvas, camera.shade(red, up)), 0);
        }
        let flipped: Vec<[u32; 3]> = tris.iter().map(|t| [t[0], t[2], t[1]]).collect();
        let colours = vec![red; 4];
        let mut canvas = Canvas::new(100, 100, [255; 3]);
        let g = Geometry::Triangles {
            positions: &low,
            triangles: &flipped,
            colours: &colours,
        };
        rasterise(&mut canvas, &camera, &g, f32::INFINITY);
        assert_eq!(count(&canvas, [255; 3]), 100 * 100, "a back face is culled");
        let g = Geometry::Triangles {
            positions: &high,
            triangles: &tris,
            colours: &colours,
        };
        rasterise(&mut canvas, &camera, &g, 0.5);
        assert_eq!(
            count(&canvas, [255; 3]),
            100 * 100,
            "above the cut is dropped"
        );
    }

    /// Splats: a square per point, the nearer point wins, points facing away are culled.
    #[test]
    fn splats_draw_squares_nearest_first_and_cull_back_facing_points() {
        let camera = OrthoCamera::new(DOWN, NORTH, [0.0, 0.0, 0.0], 10.0, (21, 21)).unwrap();
        let positions = [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.5, 0.5, 2.0]];
        let normals = [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]];
        let colours = [[200, 0, 0], [0, 0, 200], [0, 200, 0]];
        let mut canvas = Canvas::new(21, 21, [255; 3]);
        let g = Geometry::Splats {
            positions: &positions,
            normals: Some(&normals),
            colours: &colours,
            radius_px: 2,
        };
        rasterise(&mut canvas, &camera, &g, f32::INFINITY);
        let up = [0.0, 0.0, 1.0];
        // A radius-2 splat is 5 × 5 pixels; the blue point is above the red one.
        assert_eq!(count(&canvas, camera.shade([0, 0, 200], up)), 25);
        assert_eq!(count(&canvas, camera.shade([200, 0, 0], up)), 0);
        assert_eq!(count(&canvas, [255; 3]), 21 * 21 - 25);
    }

    /// Framing from the bounds puts the whole box inside the image, margin kept.
    #[test]
    fn framing_fits_the_bounds_into_the_image() {
        let bounds = Bounds::of(&[[-1.0, 2.0, 0.0], [5.0, 4.0, 3.0]]).unwrap();
        let oblique = [0.5, 0.6, -0.62];
        for (forward, up) in [(DOWN, NORTH), (oblique, [0.0, 0.0, 1.0])] {
            let camera = OrthoCamera::framing(forward, up, &bounds, (300, 200), 0.05).unwrap();
            for c in bounds.corners() {
                let [x, y, _] = camera.project(c);
                assert!(
                    (14.9..=285.1).contains(&x) && (9.9..=190.1).contains(&y),
                    "{x} {y}"
                );
            }
        }
        assert!(Bounds::of(&[[f32::NAN, 0.0, 0.0]]).is_none());
        assert!(OrthoCamera::new(DOWN, DOWN, [0.0; 3], 1.0, (1, 1)).is_none());
    }
}
