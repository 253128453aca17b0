//! The furniture of the procedural rooms: wall items, table groups in the middle, and several
//! recipes per class (chairs with or without back and arms, stools and office chairs; round or
//! rectangular tables; straight or L-shaped sofas; bookshelves of 3-7 shelves; cabinets from
//! sideboard to wardrobe height, ...), each a few boxes and cylinders in the object's own frame
//! (x across, y from back −d/2 to front +d/2, z up from the floor) with sizes drawn within
//! plausible ranges. Shape varies within a class so that no single silhouette names it.

use super::rng::Rng;
use super::room::*;
use core::f32::consts::TAU;
use nalgebra::Vector3;

/// One planned piece: class, recipe and size, drawn before a spot is looked for.
pub(super) struct Item {
    pub(super) class: u8,
    /// Which of the class's shapes.
    pub(super) recipe: usize,
    /// Across.
    pub(super) width_m: f32,
    /// Back to front.
    pub(super) depth_m: f32,
    /// Free floor kept in front (a desk's chair).
    pub(super) front_m: f32,
}

/// Draws the recipe and size of a piece of `class`.
pub(super) fn plan(class: u8, rng: &mut Rng) -> Item {
    let recipe = rng.below(3);
    let (w, d) = match class {
        BED => (rng.range(0.9, 1.9), rng.range(1.9, 2.15)),
        // The L-shaped sofa (recipe 2) has a chaise on one side reaching forward.
        SOFA if recipe == 2 => (rng.range(1.9, 2.6), rng.range(1.4, 1.7)),
        SOFA => (rng.range(1.2, 2.3), rng.range(0.75, 0.95)),
        DESK => (rng.range(0.9, 1.6), rng.range(0.5, 0.8)),
        CABINET => (rng.range(0.4, 1.2), rng.range(0.35, 0.6)),
        BOOKSHELF => (rng.range(0.5, 1.2), rng.range(0.25, 0.4)),
        COUNTER => (rng.range(1.0, 2.4), rng.range(0.55, 0.7)),
        REFRIGERATOR => (rng.range(0.55, 0.9), rng.range(0.6, 0.75)),
        TOILET => (rng.range(0.36, 0.45), rng.range(0.6, 0.75)),
        SINK => (rng.range(0.45, 0.9), rng.range(0.4, 0.55)),
        BATHTUB => (rng.range(1.4, 1.8), rng.range(0.7, 0.85)),
        _ => (rng.range(0.3, 1.2), rng.range(0.3, 0.6)),
    };
    let front_m = if class == DESK && recipe != 1 {
        0.65
    } else {
        0.0
    };
    Item {
        class,
        recipe,
        width_m: w,
        depth_m: d,
        front_m,
    }
}

impl Builder {
    /// Door, window with a curtain beside it, and pictures: thin boxes flush with the walls,
    /// standing 3 cm into the room and 2 cm into the wall so the wall behind them is hidden.
    pub(super) fn wall_items(&mut self, size: &Vector3<f32>) {
        let door_w = self.rng.range(0.75, 1.0);
        if let Some(at) = self.wall_spot(size, door_w + 0.3, 1.0) {
            let door = self.look(DOOR);
            let top = self.rng.range(1.95, 2.15);
            self.part(
                &at,
                [-door_w / 2.0, -0.02, 0.0],
                [door_w / 2.0, 0.03, top],
                &door,
            );
        }
        let windows = 1 + self.rng.below(2);
        for _ in 0..windows {
            let window_w = self.rng.range(0.6, 1.6);
            let curtain_w = self.rng.range(0.3, 0.6);
            if let Some(at) = self.wall_spot(size, window_w + 2.0 * curtain_w + 0.1, 0.2) {
                let (x, z0) = (window_w / 2.0, self.rng.range(0.7, 1.1));
                let z1 = (z0 + self.rng.range(0.9, 1.4)).min(size.z - 0.2);
                let window = self.look(WINDOW);
                self.part(&at, [-x, -0.02, z0], [x, 0.03, z1], &window);
                let sides = 1 + self.rng.below(2);
                for side in 0..sides {
                    let curtain = self.look(CURTAIN);
                    let x0 = x + 0.02;
                    let (a, b) = if side == 0 {
                        (x0, x0 + curtain_w)
                    } else {
                        (-x0 - curtain_w, -x0)
                    };
                    self.part(&at, [a, 0.0, 0.05], [b, 0.1, size.z - 0.1], &curtain);
                }
            }
        }
        let pictures = 1 + self.rng.below(3);
        for _ in 0..pictures {
            let (w, h) = (self.rng.range(0.25, 1.0), self.rng.range(0.2, 0.8));
            if let Some(at) = self.wall_spot(size, w + 0.1, 0.05) {
                let z0 = self.rng.range(1.1, 1.6).min(size.z - h - 0.15);
                let picture = self.look(PICTURE);
                self.part(
                    &at,
                    [-w / 2.0, -0.02, z0],
                    [w / 2.0, 0.02, z0 + h],
                    &picture,
                );
            }
        }
    }

    /// A table in the middle of the room, turned freely, with chairs of one model around it:
    /// along both long sides of a rectangular table, in a ring around a round one.
    pub(super) fn table_group(&mut self, size: &Vector3<f32>) {
        let round = self.rng.chance(0.35);
        let (w, d) = if round {
            let r = self.rng.range(0.4, 0.65);
            (2.0 * r, 2.0 * r)
        } else {
            (self.rng.range(0.9, 2.0), self.rng.range(0.7, 1.0))
        };
        let chair = plan(CHAIR, &mut self.rng);
        let (cw, cd) = (self.rng.range(0.4, 0.52), self.rng.range(0.4, 0.52));
        let chair = Item {
            width_m: cw,
            depth_m: cd,
            ..chair
        };
        let margin = cd + 0.05;
        for attempt in 0..150 {
            // Smaller tables after every 50 tries without a free spot.
            let shrink = 0.8f32.powi(attempt / 50);
            let (w, d) = (w * shrink, d * shrink);
            let yaw = self.rng.range(0.0, core::f32::consts::PI);
            let origin_W = Vector3::new(
                self.rng.range(1.0, size.x - 1.0),
                self.rng.range(1.0, size.y - 1.0),
                0.0,
            );
            let at = Place {
                origin_W,
                cos_sin: [libm::cosf(yaw), libm::sinf(yaw)],
            };
            let f = Self::footprint(
                &at,
                [
                    -w / 2.0 - margin,
                    -d / 2.0 - margin,
                    w / 2.0 + margin,
                    d / 2.0 + margin,
                ],
            );
            // 0.8 m kept along the walls for the pieces that stand there.
            let inside = f[0] >= 0.8 && f[1] >= 0.8 && f[2] <= size.x - 0.8 && f[3] <= size.y - 0.8;
            if !inside || !self.is_free(&f) {
                continue;
            }
            self.taken.push(f);
            let table = Item {
                class: TABLE,
                recipe: if round { 0 } else { 1 + self.rng.below(2) },
                width_m: w,
                depth_m: d,
                front_m: 0.0,
            };
            self.build(&table, &at);
            let radius = d / 2.0 + cd / 2.0 + 0.03;
            let seats: Vec<Place> = if round {
                // Chord between neighbouring chairs ≥ 0.72 m (more than a chair's diagonal).
                let most = (TAU / (2.0 * libm::asinf((0.36 / radius).min(1.0)))) as usize;
                let n = (2 + self.rng.below(4)).min(most.max(1));
                let phase = self.rng.range(0.0, TAU);
                (0..n)
                    .map(|k| {
                        let a = phase + TAU * k as f32 / n as f32;
                        let (c, s) = (libm::cosf(a), libm::sinf(a));
                        // The chair's +y (its front) faces the table's centre.
                        at.child(radius * c, radius * s, [s, -c])
                    })
                    .collect()
            } else {
                let per_side = ((w / (cw + 0.1)) as usize).clamp(1, 3);
                let mut seats = Vec::new();
                for side in [-1.0f32, 1.0] {
                    let n = 1 + self.rng.below(per_side);
                    for k in 0..n {
                        let x = w * ((k as f32 + 0.5) / n as f32 - 0.5);
                        let turn = if side < 0.0 { [1.0, 0.0] } else { [-1.0, 0.0] };
                        seats.push(at.child(x, side * radius, turn));
                    }
                }
                seats
            };
            let look = self.look(CHAIR);
            for seat in seats {
                let look = Look {
                    instance: self.instance(),
                    ..look
                };
                self.chair(&chair, &seat, &look);
            }
            return;
        }
    }

    /// Adds the piece `item` in frame `at`.
    pub(super) fn build(&mut self, item: &Item, at: &Place) {
        let look = self.look(item.class);
        match item.class {
            BED => self.bed(item, at, &look),
            SOFA => self.sofa(item, at, &look),
            TABLE => self.table(item, at, &look),
            CHAIR => self.chair(item, at, &look),
            DESK => self.desk(item, at, &look),
            CABINET | OTHERFURNITURE => self.cabinet(item, at, &look),
            BOOKSHELF => self.bookshelf(item, at, &look),
            COUNTER => self.counter(item, at, &look),
            REFRIGERATOR => self.refrigerator(item, at, &look),
            _ => self.bathroom(item, at, &look),
        }
    }

    fn bed(&mut self, item: &Item, at: &Place, look: &Look) {
        let (x, y) = (item.width_m / 2.0, item.depth_m / 2.0);
        let top = self.rng.range(0.4, 0.65);
        let frame = self.maybe_restyled(look);
        if item.recipe == 0 {
            self.part(at, [-x, -y, 0.0], [x, y, top], look);
        } else {
            // A frame on legs under the mattress.
            let base = top - self.rng.range(0.15, 0.25);
            self.part(at, [-x, -y, base - 0.08], [x, y, base], &frame);
            for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
                let (lx, ly) = (sx * (x - 0.04), sy * (y - 0.04));
                self.part(
                    at,
                    [lx - 0.04, ly - 0.04, 0.0],
                    [lx + 0.04, ly + 0.04, base - 0.08],
                    &frame,
                );
            }
            self.part(
                at,
                [-x + 0.02, -y + 0.02, base],
                [x - 0.02, y - 0.02, top],
                look,
            );
        }
        let head = top + self.rng.range(0.3, 0.7);
        self.part(at, [-x, -y, 0.0], [x, -y + 0.06, head], &frame);
        if item.recipe == 2 {
            self.part(at, [-x, y - 0.05, 0.0], [x, y, top + 0.1], &frame);
        }
        // Pillows belong to the bed.
        let pillow = self.maybe_restyled(look);
        self.part(
            at,
            [-x + 0.1, -y + 0.08, top],
            [x - 0.1, -y + 0.45, top + 0.12],
            &pillow,
        );
    }

    fn sofa(&mut self, item: &Item, at: &Place, look: &Look) {
        let (x, y) = (item.width_m / 2.0, item.depth_m / 2.0);
        let seat = self.rng.range(0.38, 0.48);
        let back = self.rng.range(0.75, 0.95);
        let seat_d = if item.recipe == 2 {
            self.rng.range(0.8, 0.95)
        } else {
            item.depth_m
        };
        let arm_w = self.rng.range(0.1, 0.22);
        let arm_h = seat + self.rng.range(0.15, 0.25);
        self.part(at, [-x, -y, 0.0], [x, -y + seat_d, seat], look);
        self.part(at, [-x, -y, seat], [x, -y + 0.22, back], look);
        match item.recipe {
            0 => {
                self.part(
                    at,
                    [-x, -y + 0.22, seat],
                    [-x + arm_w, -y + seat_d, arm_h],
                    look,
                );
                self.part(
                    at,
                    [x - arm_w, -y + 0.22, seat],
                    [x, -y + seat_d, arm_h],
                    look,
                );
            }
            2 => {
                // The chaise: one side reaches forward to the full depth.
                let chaise = self.rng.range(0.7, 0.9).min(item.width_m / 2.0);
                let side = if self.rng.chance(0.5) { 1.0 } else { -1.0 };
                let (a, b) = if side > 0.0 {
                    (x - chaise, x)
                } else {
                    (-x, -x + chaise)
                };
                self.part(at, [a, -y + seat_d, 0.0], [b, y, seat], look);
            }
            _ => {}
        }
    }

    fn table(&mut self, item: &Item, at: &Place, look: &Look) {
        let (x, y) = (item.width_m / 2.0, item.depth_m / 2.0);
        let h = self.rng.range(0.7, 0.78);
        let legs = self.maybe_restyled(look);
        match item.recipe {
            0 => {
                // Round: a disc on a pedestal with a foot.
                let (column, foot) = (self.rng.range(0.04, 0.07), self.rng.range(0.2, 0.3));
                self.post(at, 0.0, 0.0, x, [h - 0.04, h], look);
                self.post(at, 0.0, 0.0, column, [0.03, h - 0.04], &legs);
                self.post(at, 0.0, 0.0, foot, [0.0, 0.03], &legs);
            }
            1 => {
                self.part(at, [-x, -y, h - 0.04], [x, y, h], look);
                let leg = self.rng.range(0.02, 0.04);
                for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
                    let (lx, ly) = (sx * (x - 0.06), sy * (y - 0.06));
                    self.part(
                        at,
                        [lx - leg, ly - leg, 0.0],
                        [lx + leg, ly + leg, h - 0.04],
                        &legs,
                    );
                }
            }
            _ => {
                // Two panel ends (trestle).
                self.part(at, [-x, -y, h - 0.04], [x, y, h], look);
                for sx in [-1.0, 1.0] {
                    let lx = sx * (x - 0.15);
                    self.part(
                        at,
                        [lx - 0.03, -y + 0.1, 0.0],
                        [lx + 0.03, y - 0.1, h - 0.04],
                        &legs,
                    );
                }
            }
        }
        self.tops.push(Top {
            at: *at,
            rect: if item.recipe == 0 {
                [-x * 0.55, -y * 0.55, x * 0.55, y * 0.55]
            } else {
                [-x * 0.7, -y * 0.7, x * 0.7, y * 0.7]
            },
            z_m: h,
            clear_m: 0.35,
        });
    }

    pub(super) fn chair(&mut self, item: &Item, at: &Place, look: &Look) {
        let (x, y) = (item.width_m / 2.0, item.depth_m / 2.0);
        let seat = self.rng.range(0.42, 0.48);
        let back = seat + self.rng.range(0.35, 0.5);
        let legs = self.maybe_restyled(look);
        match item.recipe {
            0 | 1 => {
                self.part(at, [-x, -y, seat - 0.05], [x, y, seat], look);
                self.part(at, [-x, -y, seat], [x, -y + 0.05, back], look);
                for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
                    let (lx, ly) = (sx * (x - 0.03), sy * (y - 0.03));
                    self.post(at, lx, ly, 0.018, [0.0, seat - 0.05], &legs);
                }
                if item.recipe == 1 {
                    // Arms on posts, low enough to pass under a table top.
                    for sx in [-1.0, 1.0] {
                        let lx = sx * (x - 0.025);
                        self.part(
                            at,
                            [lx - 0.025, -y + 0.05, seat + 0.17],
                            [lx + 0.025, y - 0.02, seat + 0.2],
                            &legs,
                        );
                        self.post(at, lx, y - 0.06, 0.015, [seat, seat + 0.17], &legs);
                    }
                }
            }
            _ => {
                // An office chair or a stool: one column on a round foot; half have a back.
                self.post(at, 0.0, 0.0, x.min(y) * 0.9, [0.0, 0.06], &legs);
                self.post(at, 0.0, 0.0, 0.03, [0.06, seat - 0.06], &legs);
                self.part(
                    at,
                    [-x * 0.9, -y * 0.9, seat - 0.06],
                    [x * 0.9, y * 0.9, seat],
                    look,
                );
                if self.rng.chance(0.5) {
                    self.part(
                        at,
                        [-x * 0.8, -y * 0.9, seat + 0.08],
                        [x * 0.8, -y * 0.9 + 0.05, back + 0.08],
                        look,
                    );
                }
            }
        }
    }

    fn desk(&mut self, item: &Item, at: &Place, look: &Look) {
        let (x, y) = (item.width_m / 2.0, item.depth_m / 2.0);
        let h = self.rng.range(0.72, 0.78);
        let frame = self.maybe_restyled(look);
        self.part(at, [-x, -y, h - 0.04], [x, y, h], look);
        match item.recipe {
            0 => {
                self.part(at, [-x, -y, 0.0], [-x + 0.03, y, h - 0.04], &frame);
                self.part(at, [x - 0.03, -y, 0.0], [x, y, h - 0.04], &frame);
                self.part(
                    at,
                    [-x + 0.03, -y, 0.35],
                    [x - 0.03, -y + 0.02, h - 0.04],
                    &frame,
                );
            }
            1 => {
                for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
                    let (lx, ly) = (sx * (x - 0.04), sy * (y - 0.04));
                    self.part(
                        at,
                        [lx - 0.025, ly - 0.025, 0.0],
                        [lx + 0.025, ly + 0.025, h - 0.04],
                        &frame,
                    );
                }
            }
            _ => {
                // A drawer pedestal on one side, a panel on the other.
                let pedestal = self.rng.range(0.35, 0.45).min(item.width_m * 0.4);
                let side = if self.rng.chance(0.5) { 1.0 } else { -1.0 };
                let (a, b) = if side > 0.0 {
                    (x - pedestal, x)
                } else {
                    (-x, -x + pedestal)
                };
                self.part(at, [a, -y, 0.0], [b, y, h - 0.04], &frame);
                let (a, b) = if side > 0.0 {
                    (-x, -x + 0.03)
                } else {
                    (x - 0.03, x)
                };
                self.part(at, [a, -y, 0.0], [b, y, h - 0.04], &frame);
            }
        }
        self.tops.push(Top {
            at: *at,
            rect: [-x * 0.85, -y * 0.8, x * 0.85, y * 0.3],
            z_m: h,
            clear_m: 0.35,
        });
        if item.front_m > 0.0 {
            let chair = Item {
                class: CHAIR,
                recipe: self.rng.below(3),
                width_m: self.rng.range(0.4, 0.5),
                depth_m: self.rng.range(0.4, 0.5),
                front_m: 0.0,
            };
            let seat = at.child(
                self.rng.range(-0.2, 0.2) * x,
                y + 0.05 + chair.depth_m / 2.0,
                [-1.0, 0.0],
            );
            let look = self.look(CHAIR);
            self.chair(&chair, &seat, &look);
        }
    }

    /// Cabinets and other furniture (side tables, nightstands, stands): a box of any height
    /// from nightstand to wardrobe, on the floor, on a plinth or on legs.
    fn cabinet(&mut self, item: &Item, at: &Place, look: &Look) {
        let (x, y) = (item.width_m / 2.0, item.depth_m / 2.0);
        let h = if item.class == CABINET {
            self.rng.range(0.5, 2.0)
        } else {
            self.rng.range(0.35, 1.2)
        };
        let base = self.maybe_restyled(look);
        let foot = match item.recipe {
            0 => 0.0,
            1 => {
                self.part(at, [-x + 0.04, -y, 0.0], [x - 0.04, y - 0.05, 0.1], &base);
                0.1
            }
            _ => {
                let leg = self.rng.range(0.1, 0.25);
                for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
                    let (lx, ly) = (sx * (x - 0.03), sy * (y - 0.03));
                    self.post(at, lx, ly, 0.015, [0.0, leg], &base);
                }
                leg
            }
        };
        self.part(at, [-x, -y, foot], [x, y, h], look);
        if h < 1.3 {
            self.tops.push(Top {
                at: *at,
                rect: [-x * 0.8, -y * 0.8, x * 0.8, y * 0.8],
                z_m: h,
                clear_m: 0.35,
            });
        }
    }

    fn bookshelf(&mut self, item: &Item, at: &Place, look: &Look) {
        let (x, y) = (item.width_m / 2.0, item.depth_m / 2.0);
        let shelves = 3 + self.rng.below(5);
        let h = (shelves as f32 * self.rng.range(0.3, 0.4)).min(2.3);
        let board = self.rng.range(0.015, 0.03);
        if item.recipe != 1 {
            self.part(at, [-x, -y, 0.0], [x, -y + 0.02, h], look);
        }
        self.part(at, [-x, -y, 0.0], [-x + board, y, h], look);
        self.part(at, [x - board, -y, 0.0], [x, y, h], look);
        let gap = (h - board) / shelves as f32;
        for k in 0..=shelves {
            let z = k as f32 * gap;
            self.part(
                at,
                [-x + board, -y + 0.02, z],
                [x - board, y, z + board],
                look,
            );
            if k < shelves && item.recipe == 2 {
                // Rows of books: small props on the shelf.
                self.tops.push(Top {
                    at: *at,
                    rect: [-x + board, -y + 0.03, x - board, y - 0.02],
                    z_m: z + board,
                    clear_m: gap - board - 0.03,
                });
            }
        }
    }

    fn counter(&mut self, item: &Item, at: &Place, look: &Look) {
        let (x, y) = (item.width_m / 2.0, item.depth_m / 2.0);
        let h = self.rng.range(0.86, 0.95);
        let top = self.maybe_restyled(look);
        let overhang = if item.recipe == 0 { 0.0 } else { 0.03 };
        let kick = if item.recipe == 2 { 0.1 } else { 0.0 };
        if kick > 0.0 {
            self.part(at, [-x, -y, 0.0], [x, y - overhang - 0.06, kick], look);
        }
        self.part(at, [-x, -y, kick], [x, y - overhang, h - 0.04], look);
        self.part(at, [-x, -y, h - 0.04], [x, y, h], &top);
        self.tops.push(Top {
            at: *at,
            rect: [-x * 0.9, -y * 0.8, x * 0.9, y * 0.8],
            z_m: h,
            clear_m: 0.35,
        });
    }

    fn refrigerator(&mut self, item: &Item, at: &Place, look: &Look) {
        let (x, y) = (item.width_m / 2.0, item.depth_m / 2.0);
        let h = self.rng.range(1.3, 1.95);
        self.part(at, [-x, -y, 0.0], [x, y - 0.03, h], look);
        if item.recipe == 2 {
            // Freezer and fridge doors with a seam between them.
            let split = h * self.rng.range(0.3, 0.65);
            self.part(at, [-x, y - 0.03, 0.02], [x, y, split - 0.01], look);
            self.part(at, [-x, y - 0.03, split + 0.01], [x, y, h], look);
        } else {
            self.part(at, [-x, y - 0.03, 0.02], [x, y, h], look);
        }
        if item.recipe >= 1 {
            let handle = self.maybe_restyled(look);
            let hx = x - 0.08;
            self.part(
                at,
                [hx - 0.015, y, h * 0.45],
                [hx + 0.015, y + 0.04, h * 0.85],
                &handle,
            );
        }
    }

    /// Toilet, sink and bathtub (with its shower curtain).
    fn bathroom(&mut self, item: &Item, at: &Place, look: &Look) {
        let (x, y) = (item.width_m / 2.0, item.depth_m / 2.0);
        match item.class {
            TOILET => {
                let seat = self.rng.range(0.38, 0.45);
                let bowl = self.rng.range(0.17, 0.21);
                let tank_h = if item.recipe == 1 {
                    seat + 0.05
                } else {
                    seat + self.rng.range(0.3, 0.45)
                };
                self.part(at, [-x, -y, seat - 0.02], [x, -y + 0.18, tank_h], look);
                let z0 = if item.recipe == 1 { 0.15 } else { 0.0 };
                self.post(at, 0.0, y - bowl - 0.02, bowl, [z0, seat], look);
                if item.recipe == 2 {
                    self.part(
                        at,
                        [-0.12, -y + 0.18, 0.0],
                        [0.12, y - 0.2, seat - 0.05],
                        look,
                    );
                }
            }
            SINK => {
                let h = self.rng.range(0.78, 0.9);
                match item.recipe {
                    0 => self.post(at, 0.0, -y + 0.15, 0.08, [0.0, h - 0.14], look),
                    // A vanity: the sink on a cabinet of its own.
                    1 => self.part(
                        at,
                        [-x + 0.02, -y, 0.0],
                        [x - 0.02, y - 0.04, h - 0.14],
                        look,
                    ),
                    _ => {}
                }
                self.part(at, [-x, -y, h - 0.14], [x, y, h], look);
            }
            _ => {
                let rim = self.rng.range(0.45, 0.6);
                let wall = self.rng.range(0.06, 0.12);
                self.part(at, [-x, -y, 0.0], [x, y, 0.12], look);
                self.part(at, [-x, -y, 0.12], [x, -y + wall, rim], look);
                self.part(at, [-x, y - wall, 0.12], [x, y, rim], look);
                self.part(at, [-x, -y + wall, 0.12], [-x + wall, y - wall, rim], look);
                self.part(at, [x - wall, -y + wall, 0.12], [x, y - wall, rim], look);
                if self.rng.chance(0.8) {
                    let curtain = self.look(SHOWER_CURTAIN);
                    let reach = self.rng.range(-0.2, 0.8) * x;
                    self.part(
                        at,
                        [-x, y - 0.05, rim + 0.05],
                        [reach, y - 0.03, 2.0],
                        &curtain,
                    );
                }
            }
        }
    }
}
