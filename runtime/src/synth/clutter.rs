//! Clutter: small props (boxes, bottles, bins, books) on the tops of tables, desks, counters,
//! low cabinets and shelves, and a few things on the free floor. Props are NYU40 40
//! "otherprop", not one of the 20 scored classes, or 39 "otherfurniture" when furniture-sized;
//! they break up the clean tops and floors a network would otherwise read a class from, as the
//! clutter of real scans does.

use super::room::{Builder, Look, Place, Top, OTHERFURNITURE, OTHERPROP};
use nalgebra::Vector3;

impl Builder {
    /// Up to three props on every top, up to four on the floor of a `size` room.
    pub(super) fn clutter(&mut self, size: &Vector3<f32>) {
        let tops = std::mem::take(&mut self.tops);
        for top in &tops {
            let count = self.rng.below(4);
            let mut used: Vec<[f32; 4]> = Vec::new();
            for _ in 0..count {
                self.prop_on(top, &mut used);
            }
        }
        let count = self.rng.below(5);
        for _ in 0..count {
            self.floor_prop(size);
        }
    }

    /// One prop on `top`, clear of the props already there (`used`, local rectangles).
    fn prop_on(&mut self, top: &Top, used: &mut Vec<[f32; 4]>) {
        let [x0, y0, x1, y1] = top.rect;
        for _ in 0..10 {
            let half = [
                self.rng.range(0.02, 0.15).min(0.5 * (x1 - x0)),
                self.rng.range(0.02, 0.15).min(0.5 * (y1 - y0)),
            ];
            let height = self.rng.range(0.03, 0.35).min(top.clear_m);
            if height < 0.02 || x1 - x0 < 2.0 * half[0] || y1 - y0 < 2.0 * half[1] {
                return;
            }
            let x = self.rng.range(x0 + half[0], x1 - half[0]);
            let y = self.rng.range(y0 + half[1], y1 - half[1]);
            let r = [x - half[0], y - half[1], x + half[0], y + half[1]];
            if used
                .iter()
                .any(|u| r[2] > u[0] && r[0] < u[2] && r[3] > u[1] && r[1] < u[3])
            {
                continue;
            }
            used.push(r);
            let look = self.look(OTHERPROP);
            self.prop(&top.at, [x, y], half, [top.z_m, top.z_m + height], &look);
            return;
        }
    }

    /// One box or bin on free floor, reserved like furniture.
    fn floor_prop(&mut self, size: &Vector3<f32>) {
        for _ in 0..20 {
            let half = [self.rng.range(0.08, 0.3), self.rng.range(0.08, 0.3)];
            let height = self.rng.range(0.1, 0.6);
            let x = self.rng.range(0.05 + half[0], size.x - 0.05 - half[0]);
            let y = self.rng.range(0.05 + half[1], size.y - 0.05 - half[1]);
            let f = [x - half[0], y - half[1], x + half[0], y + half[1]];
            if !self.is_free(&f) {
                continue;
            }
            self.taken.push(f);
            let furniture_sized = half[0].max(half[1]) >= 0.22 && height >= 0.4;
            let look = self.look(if furniture_sized {
                OTHERFURNITURE
            } else {
                OTHERPROP
            });
            let at = Place {
                origin_W: Vector3::zeros(),
                cos_sin: [1.0, 0.0],
            };
            self.prop(&at, [x, y], half, [0.0, height], &look);
            return;
        }
    }

    /// A box of half extents `half` or, half the time, a cylinder inside it, at local `xy` of
    /// `at` from `z[0]` to `z[1]`.
    fn prop(&mut self, at: &Place, xy: [f32; 2], half: [f32; 2], z: [f32; 2], look: &Look) {
        if self.rng.chance(0.5) {
            self.post(at, xy[0], xy[1], half[0].min(half[1]), z, look);
        } else {
            let (lo, hi) = (
                [xy[0] - half[0], xy[1] - half[1], z[0]],
                [xy[0] + half[0], xy[1] + half[1], z[1]],
            );
            self.part(at, lo, hi, look);
        }
    }
}
