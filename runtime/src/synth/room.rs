//! Procedural rooms: a seed names a room. The rule: a shell (floor, walls, ceiling) in one of
//! several layouts (rectangular of varying aspect, L-shaped, with a partition wall or a pillar),
//! wall items (door, window, curtain, pictures), a varying number of pieces of each furniture
//! class (a few classes left out at random, as real rooms lack some), then clutter on tops and
//! on the floor. Pieces stand against the walls or, for table groups, in the middle, without
//! overlap; pieces that find no free spot are left out. Appearance is drawn per instance from
//! one palette for every class (`palette`), so neither colour nor layout names a
//! class; room 4 is the demo, rooms 1-3 the test rooms.

use super::palette::{self, Appearance};
use super::primitive::{Primitive, Scene, Shape};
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
/// Small things (boxes, bottles, bins): not one of the 20 scored classes.
pub(super) const OTHERPROP: u8 = 40;

/// A floor rectangle already taken, `[x0, y0, x1, y1]`.
type Footprint = [f32; 4];

/// Builds the room named by `seed`.
pub fn generate_room(seed: u64) -> Scene {
    let mut b = Builder {
        rng: Rng::new(seed, 1),
        primitives: Vec::new(),
        taken: Vec::new(),
        tops: Vec::new(),
        next_instance: 1,
    };
    let size_m = Vector3::new(
        b.rng.range(4.5, 7.0),
        b.rng.range(4.5, 7.0),
        b.rng.range(2.5, 3.0),
    );
    let wall = b.shell(&size_m);
    b.structure(&size_m, &wall);
    b.wall_items(&size_m);
    // The table groups in the middle first, then large wall pieces (shuffled, so different rooms
    // leave out different ones when space runs out), then the small pieces. One of the
    // optional classes is left out on purpose in half the rooms.
    let mut optional = vec![
        BED,
        SOFA,
        BATHTUB,
        COUNTER,
        DESK,
        CABINET,
        BOOKSHELF,
        REFRIGERATOR,
        TOILET,
        SINK,
        OTHERFURNITURE,
    ];
    b.shuffle(&mut optional);
    let absent = b.rng.below(2);
    let present = &optional[absent..];
    let count = |b: &mut Builder, class: u8| match class {
        DESK | BOOKSHELF | CABINET | OTHERFURNITURE => 1 + usize::from(b.rng.chance(0.4)),
        _ => 1,
    };
    let (mut large, mut small) = (Vec::new(), Vec::new());
    for &class in present {
        let n = count(&mut b, class);
        let list = if [BED, SOFA, BATHTUB, COUNTER, DESK].contains(&class) {
            &mut large
        } else {
            &mut small
        };
        list.extend(std::iter::repeat_n(class, n));
    }
    b.shuffle(&mut large);
    b.shuffle(&mut small);
    let groups = 1 + usize::from(b.rng.chance(0.3));
    for _ in 0..groups {
        b.table_group(&size_m);
    }
    for class in large {
        b.against_wall(class, &size_m);
    }
    for class in small {
        b.against_wall(class, &size_m);
    }
    b.clutter(&size_m);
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
    /// Horizontal surfaces that clutter may stand on.
    pub(super) tops: Vec<Top>,
    next_instance: u16,
}

/// A free horizontal rectangle `[x0, y0, x1, y1]` at height `z_m` in an object's frame, with
/// `clear_m` of free height above it.
#[derive(Clone, Copy)]
pub(super) struct Top {
    pub(super) at: Place,
    pub(super) rect: [f32; 4],
    pub(super) z_m: f32,
    pub(super) clear_m: f32,
}

/// Class, instance and surface of the parts of one object.
#[derive(Clone, Copy)]
pub(super) struct Look {
    pub(super) label: u8,
    pub(super) instance: u16,
    pub(super) appearance: Appearance,
}

impl Look {
    fn primitive(&self, shape: Shape) -> Primitive {
        Primitive {
            shape,
            label: self.label,
            instance: self.instance,
            albedo: self.appearance.albedo,
            albedo2: self.appearance.albedo2,
            texture: self.appearance.texture,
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

    /// The frame at local `(x, y)` of this one, turned by `cos_sin` relative to it.
    pub(super) fn child(&self, x: f32, y: f32, cos_sin: [f32; 2]) -> Place {
        let [c, s] = self.cos_sin;
        Place {
            origin_W: self.world(Vector3::new(x, y, 0.0)),
            cos_sin: [
                c * cos_sin[0] - s * cos_sin[1],
                s * cos_sin[0] + c * cos_sin[1],
            ],
        }
    }
}

impl Builder {
    pub(super) fn instance(&mut self) -> u16 {
        let id = self.next_instance;
        self.next_instance += 1;
        id
    }

    pub(super) fn shuffle<T>(&mut self, list: &mut [T]) {
        for i in (1..list.len()).rev() {
            list.swap(i, self.rng.below(i + 1));
        }
    }

    /// A new instance of `label` with an appearance drawn from the shared palette.
    pub(super) fn look(&mut self, label: u8) -> Look {
        Look {
            label,
            instance: self.instance(),
            appearance: palette::draw(&mut self.rng),
        }
    }

    /// The same instance with its own appearance (metal legs under a wooden top), half the time.
    pub(super) fn maybe_restyled(&mut self, look: &Look) -> Look {
        if self.rng.chance(0.5) {
            Look {
                appearance: palette::draw(&mut self.rng),
                ..*look
            }
        } else {
            *look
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

    /// Floor, ceiling and four walls (one paint for all walls, as in most rooms). Returns the
    /// walls' look for partitions and pillars.
    fn shell(&mut self, size: &Vector3<f32>) -> Look {
        let (w, d, h, t) = (size.x, size.y, size.z, 0.1);
        let floor = self.look(FLOOR);
        self.aabb([-t, -t, -t], [w + t, d + t, 0.0], &floor);
        let ceiling = self.look(0);
        self.aabb([-t, -t, h], [w + t, d + t, h + t], &ceiling);
        let walls = [
            ([-t, -t, 0.0], [w + t, 0.0, h]),
            ([w, -t, 0.0], [w + t, d + t, h]),
            ([-t, d, 0.0], [w + t, d + t, h]),
            ([-t, -t, 0.0], [0.0, d + t, h]),
        ];
        let wall = self.look(WALL);
        for (lo, hi) in walls {
            let look = Look {
                instance: self.instance(),
                ..wall
            };
            self.aabb(lo, hi, &look);
        }
        wall
    }

    /// The layout inside the rectangle: nothing, a corner cut out (an L-shaped room), a
    /// partition wall from one wall into the room, and/or a pillar. Solid boxes with the walls'
    /// label whose floor rectangles are taken, so nothing is placed in or through them.
    fn structure(&mut self, size: &Vector3<f32>, wall: &Look) {
        let h = size.z;
        let kind = self.rng.below(4);
        let solid = |b: &mut Builder, lo: [f32; 2], hi: [f32; 2]| {
            let look = Look {
                instance: b.instance(),
                ..*wall
            };
            b.aabb([lo[0], lo[1], 0.0], [hi[0], hi[1], h], &look);
            b.taken.push([lo[0], lo[1], hi[0], hi[1]]);
        };
        match kind {
            1 => {
                let (cx, cy) = (
                    self.rng.range(0.25, 0.4) * size.x,
                    self.rng.range(0.25, 0.4) * size.y,
                );
                let corner = self.rng.below(4);
                let x = if corner.is_multiple_of(2) {
                    [0.0, cx]
                } else {
                    [size.x - cx, size.x]
                };
                let y = if corner < 2 {
                    [0.0, cy]
                } else {
                    [size.y - cy, size.y]
                };
                solid(self, [x[0], y[0]], [x[1], y[1]]);
            }
            2 => {
                // Along y from wall y = 0 or y = D, at 30-70 % of the width.
                let x = self.rng.range(0.3, 0.7) * size.x;
                let length = self.rng.range(0.3, 0.45) * size.y;
                let y = if self.rng.chance(0.5) {
                    [0.0, length]
                } else {
                    [size.y - length, size.y]
                };
                solid(self, [x - 0.05, y[0]], [x + 0.05, y[1]]);
            }
            _ => {}
        }
        if kind == 3 || self.rng.chance(0.2) {
            let half = self.rng.range(0.15, 0.3);
            for _ in 0..20 {
                let (x, y) = (
                    self.rng.range(1.3, size.x - 1.3),
                    self.rng.range(1.3, size.y - 1.3),
                );
                let f = [x - half, y - half, x + half, y + half];
                if self.is_free(&f) {
                    solid(self, [f[0], f[1]], [f[2], f[3]]);
                    break;
                }
            }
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
        for _ in 0..150 {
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

    /// One object of `class` against a wall, if a free spot is found (with the room in front
    /// of it that its recipe asks for, e.g. a desk's chair).
    fn against_wall(&mut self, class: u8, size: &Vector3<f32>) {
        let item = super::furniture::plan(class, &mut self.rng);
        if let Some(at) = self.wall_spot(size, item.width_m, item.depth_m + item.front_m) {
            let at = at.child(0.0, item.depth_m / 2.0, [1.0, 0.0]);
            self.build(&item, &at);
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

#[cfg(test)]
mod appearance_tests {
    use super::generate_room;
    use std::collections::BTreeMap;

    /// Per instance of rooms `seeds`: (NYU40 class, mean of its parts' two texture colours, RGB).
    fn instance_colours(seeds: std::ops::Range<u64>) -> Vec<(u8, [f32; 3])> {
        let mut out = Vec::new();
        for seed in seeds {
            let room = generate_room(seed);
            let mut sums: BTreeMap<u16, (u8, [f32; 3], f32)> = BTreeMap::new();
            for p in room.primitives.iter().filter(|p| p.label != 0) {
                let entry = sums.entry(p.instance).or_insert((p.label, [0.0; 3], 0.0));
                for c in 0..3 {
                    entry.1[c] += 0.5 * (p.albedo[c] as f32 + p.albedo2[c] as f32);
                }
                entry.2 += 1.0;
            }
            out.extend(sums.values().map(|&(l, s, n)| (l, s.map(|v| v / n))));
        }
        out
    }

    #[test]
    fn colour_does_not_name_the_class() {
        // A nearest-class-mean classifier on the instance colour, fitted on 100 rooms and scored
        // (mean per-class recall) on 100 others.
        let train = instance_colours(1000..1100);
        let test = instance_colours(1100..1200);
        let mut means: BTreeMap<u8, ([f32; 3], f32)> = BTreeMap::new();
        for (label, colour) in &train {
            let m = means.entry(*label).or_insert(([0.0; 3], 0.0));
            (0..3).for_each(|c| m.0[c] += colour[c]);
            m.1 += 1.0;
        }
        let means: Vec<(u8, [f32; 3])> = means
            .into_iter()
            .map(|(l, (s, n))| (l, s.map(|v| v / n)))
            .collect();
        let mut recall: BTreeMap<u8, (usize, usize)> = BTreeMap::new();
        for (label, colour) in &test {
            let distance = |m: &[f32; 3]| (0..3).map(|c| (m[c] - colour[c]).powi(2)).sum::<f32>();
            let predicted = means
                .iter()
                .min_by(|a, b| distance(&a.1).total_cmp(&distance(&b.1)))
                .map(|m| m.0);
            let r = recall.entry(*label).or_insert((0, 0));
            r.0 += usize::from(predicted == Some(*label));
            r.1 += 1;
        }
        let classes = recall.len() as f32;
        let balanced = recall
            .values()
            .map(|&(h, n)| h as f32 / n as f32)
            .sum::<f32>()
            / classes;
        let chance = 1.0 / classes;
        eprintln!(
            "nearest-class-mean on instance colour: {:.1} % balanced accuracy over {} classes (chance {:.1} %)",
            100.0 * balanced,
            classes,
            100.0 * chance
        );
        assert!(
            balanced < 2.0 * chance,
            "colour names the class: {balanced}"
        );
    }
}
