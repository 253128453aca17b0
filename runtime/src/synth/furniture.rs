//! The furniture of the procedural rooms: wall items, the table group in the middle, and one
//! recipe per class, a few boxes and cylinders in the object's own frame (x across, y from back
//! −d/2 to front +d/2, z up from the floor). Shapes are simplified to what a depth camera and a
//! 2D segmenter can tell apart.

use super::primitive::Texture;
use super::rng::Rng;
use super::room::*;
use nalgebra::Vector3;

/// Width (across) and depth (back to front) of an object of `class`, metres.
pub(super) fn footprint_size(class: u8, rng: &mut Rng) -> (f32, f32) {
    let (w, d) = match class {
        BED => (rng.range(1.3, 1.8), rng.range(1.9, 2.1)),
        SOFA => (rng.range(1.6, 2.2), rng.range(0.8, 0.95)),
        DESK => (rng.range(1.1, 1.5), rng.range(0.55, 0.7)),
        CABINET => (rng.range(0.6, 1.0), rng.range(0.4, 0.55)),
        BOOKSHELF => (rng.range(0.7, 1.0), rng.range(0.28, 0.35)),
        COUNTER => (rng.range(1.3, 2.0), rng.range(0.55, 0.65)),
        REFRIGERATOR => (rng.range(0.6, 0.8), rng.range(0.6, 0.7)),
        TOILET => (0.42, 0.7),
        SINK => (rng.range(0.5, 0.6), 0.45),
        BATHTUB => (rng.range(1.5, 1.7), rng.range(0.7, 0.8)),
        _ => (rng.range(0.4, 0.6), rng.range(0.35, 0.5)),
    };
    (w, d)
}

impl Builder {
    /// Door, window with a curtain beside it, and a picture: thin boxes flush with the walls,
    /// standing 3 cm into the room and 2 cm into the wall so the wall behind them is hidden.
    pub(super) fn wall_items(&mut self, size: &Vector3<f32>) {
        if let Some(at) = self.wall_spot(size, 1.2, 1.0) {
            let door = self.look(DOOR, [120, 80, 50], Texture::Wood);
            self.part(&at, [-0.45, -0.02, 0.0], [0.45, 0.03, 2.05], &door);
        }
        if let Some(at) = self.wall_spot(size, 2.3, 0.2) {
            let panes = Texture::Stripes {
                axis: 2,
                period_m: 0.6,
            };
            let window = self.look(WINDOW, [170, 200, 230], panes);
            self.part(&at, [-0.6, -0.02, 0.9], [0.6, 0.03, 2.1], &window);
            let folds = Texture::Stripes {
                axis: (at.cos_sin[0].abs() < 0.5) as usize,
                period_m: 0.08,
            };
            let curtain = self.look(CURTAIN, [160, 60, 70], folds);
            self.part(&at, [0.62, 0.0, 0.05], [1.12, 0.1, 2.3], &curtain);
        }
        for _ in 0..2 {
            if let Some(at) = self.wall_spot(size, 0.7, 0.05) {
                let z0 = self.rng.range(1.2, 1.5);
                let picture = self.look(PICTURE, [90, 140, 90], Texture::Checker { cell_m: 0.07 });
                self.part(&at, [-0.3, -0.02, z0], [0.3, 0.02, z0 + 0.45], &picture);
            }
        }
    }

    /// A table in the middle of the room, turned freely, with chairs around it.
    pub(super) fn table_group(&mut self, size: &Vector3<f32>) {
        let (w, d) = (self.rng.range(1.1, 1.6), self.rng.range(0.75, 0.9));
        for _ in 0..40 {
            let yaw = self.rng.range(0.0, core::f32::consts::PI);
            let origin_W = Vector3::new(
                self.rng.range(1.1, size.x - 1.1),
                self.rng.range(1.1, size.y - 1.1),
                0.0,
            );
            let at = Place {
                origin_W,
                cos_sin: [libm::cosf(yaw), libm::sinf(yaw)],
            };
            let f = Self::footprint(
                &at,
                [-w / 2.0 - 0.1, -d / 2.0 - 0.5, w / 2.0 + 0.1, d / 2.0 + 0.5],
            );
            if !self.is_free(&f) {
                continue;
            }
            self.taken.push(f);
            self.build(TABLE, &at, w, d);
            let chairs = 2 + self.rng.below(3);
            for k in 0..chairs {
                let side = if k % 2 == 0 { -1.0 } else { 1.0 };
                let x = if k < 2 { -w / 4.0 } else { w / 4.0 };
                let p = at.world(Vector3::new(x, side * (d / 2.0 + 0.2), 0.0));
                let [c, s] = at.cos_sin;
                let cos_sin = if side < 0.0 { [c, s] } else { [-c, -s] };
                self.build(
                    CHAIR,
                    &Place {
                        origin_W: p,
                        cos_sin,
                    },
                    0.45,
                    0.45,
                );
            }
            return;
        }
    }

    /// Adds one object of `class`, `w` × `d`, in frame `at`.
    pub(super) fn build(&mut self, class: u8, at: &Place, w: f32, d: f32) {
        let (x, y) = (w / 2.0, d / 2.0);
        match class {
            BED => {
                let bed = self.look(
                    BED,
                    [180, 170, 200],
                    Texture::Stripes {
                        axis: 2,
                        period_m: 0.12,
                    },
                );
                self.part(at, [-x, -y, 0.0], [x, y, 0.5], &bed);
                self.part(at, [-x, -y, 0.5], [x, -y + 0.08, 1.05], &bed);
            }
            SOFA => {
                let sofa = self.look(SOFA, [90, 100, 140], Texture::Plain);
                self.part(at, [-x, -y, 0.0], [x, y, 0.42], &sofa);
                self.part(at, [-x, -y, 0.42], [x, -y + 0.22, 0.85], &sofa);
                self.part(at, [-x, -y + 0.22, 0.42], [-x + 0.16, y, 0.62], &sofa);
                self.part(at, [x - 0.16, -y + 0.22, 0.42], [x, y, 0.62], &sofa);
            }
            TABLE => {
                let table = self.look(TABLE, [160, 120, 70], Texture::Wood);
                self.part(at, [-x, -y, 0.7], [x, y, 0.74], &table);
                for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
                    let (lx, ly) = (sx * (x - 0.06), sy * (y - 0.06));
                    self.part(
                        at,
                        [lx - 0.03, ly - 0.03, 0.0],
                        [lx + 0.03, ly + 0.03, 0.7],
                        &table,
                    );
                }
            }
            CHAIR => {
                let chair = self.look(CHAIR, [60, 60, 60], Texture::Plain);
                self.part(at, [-x, -y, 0.43], [x, y, 0.48], &chair);
                self.part(at, [-x, -y, 0.48], [x, -y + 0.05, 0.92], &chair);
                for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
                    self.post(
                        at,
                        sx * (x - 0.03),
                        sy * (y - 0.03),
                        0.018,
                        [0.0, 0.43],
                        &chair,
                    );
                }
            }
            DESK => {
                let desk = self.look(DESK, [200, 190, 170], Texture::Wood);
                self.part(at, [-x, -y, 0.72], [x, y, 0.76], &desk);
                self.part(at, [-x, -y, 0.0], [-x + 0.03, y, 0.72], &desk);
                self.part(at, [x - 0.03, -y, 0.0], [x, y, 0.72], &desk);
                self.part(
                    at,
                    [-x + 0.03, -y, 0.35],
                    [x - 0.03, -y + 0.02, 0.72],
                    &desk,
                );
            }
            CABINET => {
                let cabinet = self.look(
                    CABINET,
                    [140, 100, 60],
                    Texture::Stripes {
                        axis: 2,
                        period_m: 0.3,
                    },
                );
                self.part(at, [-x, -y, 0.0], [x, y, 0.85], &cabinet);
            }
            BOOKSHELF => {
                let shelf = self.look(BOOKSHELF, [110, 75, 45], Texture::Wood);
                self.part(at, [-x, -y, 0.0], [x, -y + 0.02, 1.8], &shelf);
                self.part(at, [-x, -y, 0.0], [-x + 0.02, y, 1.8], &shelf);
                self.part(at, [x - 0.02, -y, 0.0], [x, y, 1.8], &shelf);
                for k in 0..5 {
                    let z = k as f32 * 0.44;
                    self.part(
                        at,
                        [-x + 0.02, -y + 0.02, z],
                        [x - 0.02, y, z + 0.02],
                        &shelf,
                    );
                }
            }
            COUNTER => {
                let counter =
                    self.look(COUNTER, [120, 130, 125], Texture::Checker { cell_m: 0.05 });
                self.part(at, [-x, -y, 0.0], [x, y - 0.03, 0.86], &counter);
                self.part(at, [-x, -y, 0.86], [x, y, 0.9], &counter);
            }
            REFRIGERATOR => {
                let fridge = self.look(
                    REFRIGERATOR,
                    [225, 225, 225],
                    Texture::Stripes {
                        axis: 2,
                        period_m: 0.9,
                    },
                );
                self.part(at, [-x, -y, 0.0], [x, y, 1.8], &fridge);
            }
            TOILET => {
                let toilet = self.look(TOILET, [240, 240, 235], Texture::Plain);
                self.part(at, [-0.2, -y, 0.38], [0.2, -y + 0.18, 0.8], &toilet);
                self.post(at, 0.0, y - 0.22, 0.19, [0.0, 0.4], &toilet);
            }
            SINK => {
                let sink = self.look(SINK, [230, 230, 240], Texture::Plain);
                self.post(at, 0.0, -y + 0.15, 0.08, [0.0, 0.78], &sink);
                self.part(at, [-x, -y, 0.78], [x, y, 0.92], &sink);
            }
            BATHTUB => {
                let tub = self.look(BATHTUB, [235, 235, 245], Texture::Plain);
                self.part(at, [-x, -y, 0.0], [x, y, 0.12], &tub);
                self.part(at, [-x, -y, 0.12], [x, -y + 0.08, 0.55], &tub);
                self.part(at, [-x, y - 0.08, 0.12], [x, y, 0.55], &tub);
                self.part(at, [-x, -y + 0.08, 0.12], [-x + 0.08, y - 0.08, 0.55], &tub);
                self.part(at, [x - 0.08, -y + 0.08, 0.12], [x, y - 0.08, 0.55], &tub);
                let folds = Texture::Stripes {
                    axis: (at.cos_sin[0].abs() < 0.5) as usize,
                    period_m: 0.1,
                };
                let curtain = self.look(SHOWER_CURTAIN, [120, 190, 200], folds);
                self.part(at, [-x, y - 0.05, 0.6], [0.1 * x, y - 0.03, 2.0], &curtain);
            }
            _ => {
                let texture = self.texture();
                let other = self.look(OTHERFURNITURE, [170, 140, 110], texture);
                self.part(at, [-x, -y, 0.0], [x, y, 0.55], &other);
            }
        }
    }
}
