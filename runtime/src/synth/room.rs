//! Procedural rooms: a seed names a room. The room shell (floor, four walls, ceiling), wall
//! items (door, window, curtain, picture) and furniture for all 20 ScanNet classes, built from
//! boxes and cylinders and placed without overlap against the walls or in the middle.
//! Rooms too small for every object leave out the ones that do not fit.

use super::primitive::{Primitive, Scene, Shape, Texture};
use super::rng::Rng;
use nalgebra::Vector3;

/// NYU40 ids used here.
pub(super) const WALL: u8 = 1;
pub(super) const FLOOR: u8 = 2;
pub(super) const CABINET: u8 = 3;
pub(super) const BED: u8 = 4;
pub(super) const CHAIR: u8 = 5;
pub(super) const SOFA: u8 = 6;
pub(super) const TABLE: u8 = 7;
pub(super) const DOOR: u8 = 8;
pub(super) const WINDOW: u8 = 9;
pub(super) const BOOKSHELF: u8 = 10;
pub(super) const PICTURE: u8 = 11;
pub(super) const COUNTER: u8 = 12;
pub(super) const DESK: u8 = 14;
pub(super) const CURTAIN: u8 = 16;
pub(super) const REFRIGERATOR: u8 = 24;
pub(super) const SHOWER_CURTAIN: u8 = 28;
pub(super) const TOILET: u8 = 33;
pub(super) const SINK: u8 = 34;
pub(super) const BATHTUB: u8 = 36;
pub(super) const OTHERFURNITURE: u8 = 39;

/// A floor rectangle already taken, `[x0, y0, x1, y1]`.
type Footprint = [f32; 4];

/// Builds the room named by `seed`.
pub fn generate_room(seed: u64) -> Scene {
    let mut b = Builder {
        rng: Rng::new(seed, 1),
        primitives: Vec::new(),
        taken: Vec::new(),
        next_instance: 1,
    };
    let size_m = Vector3::new(
        b.rng.range(4.5, 7.0),
        b.rng.range(4.5, 7.0),
        b.rng.range(2.5, 3.0),
    );
    b.shell(&size_m);
    b.wall_items(&size_m);
    // Large wall pieces first (shuffled, so different rooms leave out different ones when space
    // runs out), then the table group in the middle, then the small pieces.
    let mut large = vec![BED, SOFA, BATHTUB, COUNTER, DESK];
    let mut small = vec![
        CABINET,
        BOOKSHELF,
        REFRIGERATOR,
        TOILET,
        SINK,
        OTHERFURNITURE,
        CABINET,
        OTHERFURNITURE,
    ];
    for list in [&mut large, &mut small] {
        for i in (1..list.len()).rev() {
            list.swap(i, b.rng.below(i + 1));
        }
    }
    for class in large {
        b.against_wall(class, &size_m);
    }
    b.table_group(&size_m);
    for class in small {
        b.against_wall(class, &size_m);
    }
    Scene {
        seed,
        size_m,
        primitives: b.primitives,
    }
}

pub(super) struct Builder {
    pub(super) rng: Rng,
    primitives: Vec<Primitive>,
    pub(super) taken: Vec<Footprint>,
    next_instance: u16,
}

/// Class, instance and surface of the parts of one object.
#[derive(Clone, Copy)]
pub(super) struct Look {
    pub(super) label: u8,
    pub(super) instance: u16,
    pub(super) albedo: [u8; 3],
    pub(super) texture: Texture,
}

impl Look {
    fn primitive(&self, shape: Shape) -> Primitive {
        Primitive {
            shape,
            label: self.label,
            instance: self.instance,
            albedo: self.albedo,
            albedo2: self.albedo.map(|c| (c as f32 * 0.7) as u8),
            texture: self.texture,
        }
    }
}

/// An object's own frame: floor-level centre `origin_W`, facing `(c, s)` = its local +y turned.
#[derive(Clone, Copy)]
pub(super) struct Place {
    pub(super) origin_W: Vector3<f32>,
    pub(super) cos_sin: [f32; 2],
}

impl Place {
    pub(super) fn world(&self, local: Vector3<f32>) -> Vector3<f32> {
        let [c, s] = self.cos_sin;
        self.origin_W
            + Vector3::new(
                c * local.x - s * local.y,
                s * local.x + c * local.y,
                local.z,
            )
    }
}

impl Builder {
    pub(super) fn instance(&mut self) -> u16 {
        let id = self.next_instance;
        self.next_instance += 1;
        id
    }

    pub(super) fn colour(&mut self, base: [u8; 3], spread: f32) -> [u8; 3] {
        base.map(|c| {
            (c as f32 * self.rng.range(1.0 - spread, 1.0 + spread)).clamp(0.0, 255.0) as u8
        })
    }

    pub(super) fn texture(&mut self) -> Texture {
        match self.rng.below(4) {
            0 => Texture::Plain,
            1 => Texture::Stripes {
                axis: 2,
                period_m: self.rng.range(0.05, 0.2),
            },
            2 => Texture::Checker {
                cell_m: self.rng.range(0.1, 0.4),
            },
            _ => Texture::Wood,
        }
    }

    /// Adds one axis-aligned box by min and max corners.
    fn aabb(&mut self, lo: [f32; 3], hi: [f32; 3], look: &Look) {
        let at = Place {
            origin_W: Vector3::zeros(),
            cos_sin: [1.0, 0.0],
        };
        self.part(&at, lo, hi, look);
    }

    /// Adds a box given in an object's frame by local min and max corners.
    pub(super) fn part(&mut self, at: &Place, lo: [f32; 3], hi: [f32; 3], look: &Look) {
        let centre = Vector3::new(lo[0] + hi[0], lo[1] + hi[1], lo[2] + hi[2]) * 0.5;
        let half_m = Vector3::new(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) * 0.5;
        let shape = Shape::Box {
            centre_W: at.world(centre),
            half_m,
            cos_sin_yaw: at.cos_sin,
        };
        self.primitives.push(look.primitive(shape));
    }

    /// Adds a vertical cylinder of `radius_m` from `z[0]` to `z[1]` at local `(x, y)` of an object.
    pub(super) fn post(
        &mut self,
        at: &Place,
        x: f32,
        y: f32,
        radius_m: f32,
        z: [f32; 2],
        look: &Look,
    ) {
        let p = at.world(Vector3::new(x, y, 0.0));
        let shape = Shape::Cylinder {
            x_m: p.x,
            y_m: p.y,
            radius_m,
            z0_m: z[0],
            z1_m: z[1],
        };
        self.primitives.push(look.primitive(shape));
    }

    /// A new instance of `label` with a colour jittered around `base`.
    pub(super) fn look(&mut self, label: u8, base: [u8; 3], texture: Texture) -> Look {
        Look {
            label,
            instance: self.instance(),
            albedo: self.colour(base, 0.25),
            texture,
        }
    }

    fn shell(&mut self, size: &Vector3<f32>) {
        let (w, d, h, t) = (size.x, size.y, size.z, 0.1);
        let texture = self.texture();
        let floor = self.look(FLOOR, [150, 110, 80], texture);
        self.aabb([-t, -t, -t], [w + t, d + t, 0.0], &floor);
        let ceiling = self.look(0, [235, 235, 230], Texture::Plain);
        self.aabb([-t, -t, h], [w + t, d + t, h + t], &ceiling);
        let walls = [
            ([-t, -t, 0.0], [w + t, 0.0, h]),
            ([w, -t, 0.0], [w + t, d + t, h]),
            ([-t, d, 0.0], [w + t, d + t, h]),
            ([-t, -t, 0.0], [0.0, d + t, h]),
        ];
        let wall = self.look(WALL, [200, 195, 180], Texture::Plain);
        for (lo, hi) in walls {
            let look = Look {
                instance: self.instance(),
                ..wall
            };
            self.aabb(lo, hi, &look);
        }
    }

    /// The frame of a spot on wall `wall` (0: y = 0, 1: x = W, 2: y = D, 3: x = 0) at distance
    /// `along_m` from the wall's start, facing into the room.
    fn wall_place(size: &Vector3<f32>, wall: usize, along_m: f32) -> Place {
        let (origin_W, cos_sin) = match wall {
            0 => (Vector3::new(along_m, 0.0, 0.0), [1.0, 0.0]),
            1 => (Vector3::new(size.x, along_m, 0.0), [0.0, 1.0]),
            2 => (Vector3::new(size.x - along_m, size.y, 0.0), [-1.0, 0.0]),
            _ => (Vector3::new(0.0, size.y - along_m, 0.0), [0.0, -1.0]),
        };
        Place { origin_W, cos_sin }
    }

    /// World footprint of the local rectangle `[x0, y0, x1, y1]` of `at`.
    pub(super) fn footprint(at: &Place, r: [f32; 4]) -> Footprint {
        let corners = [[r[0], r[1]], [r[2], r[1]], [r[0], r[3]], [r[2], r[3]]]
            .map(|[x, y]| at.world(Vector3::new(x, y, 0.0)));
        let (xs, ys) = (corners.map(|p| p.x), corners.map(|p| p.y));
        let min = |v: [f32; 4]| v.iter().copied().fold(f32::INFINITY, f32::min);
        let max = |v: [f32; 4]| v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        [min(xs), min(ys), max(xs), max(ys)]
    }

    pub(super) fn is_free(&self, f: &Footprint) -> bool {
        self.taken
            .iter()
            .all(|t| f[2] <= t[0] || f[0] >= t[2] || f[3] <= t[1] || f[1] >= t[3])
    }

    /// Finds a free spot against a wall for a `width_m` × `depth_m` object and reserves it.
    pub(super) fn wall_spot(
        &mut self,
        size: &Vector3<f32>,
        width_m: f32,
        depth_m: f32,
    ) -> Option<Place> {
        for _ in 0..80 {
            let wall = self.rng.below(4);
            let length = if wall.is_multiple_of(2) {
                size.x
            } else {
                size.y
            };
            let slack = length - width_m - 0.1;
            if slack <= 0.0 {
                continue;
            }
            let at = Self::wall_place(
                size,
                wall,
                0.05 + width_m / 2.0 + self.rng.range(0.0, slack),
            );
            let f = Self::footprint(&at, [-width_m / 2.0, 0.0, width_m / 2.0, depth_m]);
            if self.is_free(&f) {
                self.taken.push(f);
                return Some(at);
            }
        }
        None
    }

    /// One object of `class` against a wall, if a free spot is found.
    fn against_wall(&mut self, class: u8, size: &Vector3<f32>) {
        let (w, d) = super::furniture::footprint_size(class, &mut self.rng);
        if let Some(at) = self.wall_spot(size, w, d) {
            let at = Place {
                origin_W: at.world(Vector3::new(0.0, d / 2.0, 0.0)),
                ..at
            };
            self.build(class, &at, w, d);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::points::SCANNET20_NYU40;

    #[test]
    fn rooms_are_seeded_and_cover_the_scannet_classes() {
        assert_eq!(generate_room(3), generate_room(3));
        assert_ne!(generate_room(3), generate_room(4));
        let mut seen = std::collections::BTreeSet::new();
        for seed in 0..30 {
            let room = generate_room(seed);
            let classes: std::collections::BTreeSet<u8> =
                room.primitives.iter().map(|p| p.label).collect();
            let scannet = SCANNET20_NYU40
                .iter()
                .filter(|&&c| classes.contains(&(c as u8)))
                .count();
            assert!(
                scannet >= 14,
                "room {seed} has only {scannet} of the 20 classes"
            );
            assert!((4.5..=7.0).contains(&room.size_m.x) && (2.5..=3.0).contains(&room.size_m.z));
            seen.extend(classes);
        }
        let missing: Vec<u32> = SCANNET20_NYU40
            .into_iter()
            .filter(|&c| !seen.contains(&(c as u8)))
            .collect();
        assert!(missing.is_empty(), "classes never placed: {missing:?}");
    }

    #[test]
    fn objects_do_not_overlap() {
        // Sample points of every object, shrunk 1 cm inwards, must not lie inside another object.
        for seed in 0..4 {
            let room = generate_room(seed);
            let points = crate::synth::sample::sample_surface(&room, 0.05);
            let owner: Vec<u16> = points
                .positions_m
                .iter()
                .map(|p| {
                    let p = Vector3::from(*p);
                    let inside = room
                        .primitives
                        .iter()
                        .filter(|q| q.label > 2 && q.shape.contains(&p, 0.0));
                    inside.map(|q| q.instance).min().unwrap_or(0)
                })
                .collect();
            for (p, &id) in points.positions_m.iter().zip(&owner) {
                let p = Vector3::from(*p);
                let clash = room
                    .primitives
                    .iter()
                    .filter(|q| q.label > 2 && q.instance != id && id != 0)
                    .any(|q| q.shape.contains(&p, -0.01));
                assert!(
                    !clash,
                    "room {seed}: point {p:?} of instance {id} inside another object"
                );
            }
        }
    }
}
