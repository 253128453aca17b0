//! A procedural walk through a space larger than a test map: three 6 m rooms in a row, joined
//! by doors in the walls between them, with a box in each room, all axis-aligned boxes with
//! their own colour and NYU40 id. The camera walks to the far room and back to the middle one,
//! so blocks it left behind are evicted and then read back. Depth is ray-cast exactly.

use crate::room::{look_at, K};
use nalgebra::{Isometry3, Vector3};

/// A box of the scene: corners, NYU40 id, colour.
struct Slab {
    lo: [f32; 3],
    hi: [f32; 3],
    id: u8,
    rgb: [u8; 3],
}

/// Rooms along x.
const ROOMS: usize = 3;
/// Room length along x, width along y and height, metres.
const LENGTH: f32 = 6.0;
const WIDTH: f32 = 2.4;
const HEIGHT: f32 = 2.4;
/// Wall thickness, metres.
const WALL: f32 = 0.1;
/// The door in each inner wall: y range and height.
const DOOR_Y: [f32; 2] = [0.8, 1.6];
const DOOR_H: f32 = 2.0;

fn slab(lo: [f32; 3], hi: [f32; 3], id: u8, rgb: [u8; 3]) -> Slab {
    Slab { lo, hi, id, rgb }
}

/// Every box of the scene; each room's walls have their own shade, so colour varies along
/// the walk.
fn slabs() -> Vec<Slab> {
    let end = ROOMS as f32 * LENGTH;
    let mut s = vec![
        slab([0.0, 0.0, -WALL], [end, WIDTH, 0.0], 2, [120, 100, 80]),
        slab(
            [0.0, 0.0, HEIGHT],
            [end, WIDTH, HEIGHT + WALL],
            39,
            [230, 230, 230],
        ),
        slab([-WALL, 0.0, 0.0], [0.0, WIDTH, HEIGHT], 1, [200, 190, 180]),
        slab(
            [end, 0.0, 0.0],
            [end + WALL, WIDTH, HEIGHT],
            1,
            [200, 190, 180],
        ),
    ];
    for r in 0..ROOMS {
        let x0 = r as f32 * LENGTH;
        let shade = 150 + 30 * r as u8;
        s.push(slab(
            [x0, -WALL, 0.0],
            [x0 + LENGTH, 0.0, HEIGHT],
            1,
            [shade, 200, 190],
        ));
        s.push(slab(
            [x0, WIDTH, 0.0],
            [x0 + LENGTH, WIDTH + WALL, HEIGHT],
            9,
            [shade, 170, 210],
        ));
        // A box per room, on alternating sides.
        let y = if r % 2 == 0 { 0.2 } else { WIDTH - 0.8 };
        let x = x0 + 2.5;
        s.push(slab(
            [x, y, 0.0],
            [x + 0.8, y + 0.6, 0.7],
            3 + r as u8,
            [150, 40 + 50 * r as u8, 40],
        ));
        if r > 0 {
            // The wall between rooms r - 1 and r, with its door.
            let (a, b) = (x0 - WALL / 2.0, x0 + WALL / 2.0);
            s.push(slab(
                [a, 0.0, 0.0],
                [b, DOOR_Y[0], HEIGHT],
                8,
                [90, 120, 90],
            ));
            s.push(slab(
                [a, DOOR_Y[1], 0.0],
                [b, WIDTH, HEIGHT],
                8,
                [90, 120, 90],
            ));
            s.push(slab(
                [a, DOOR_Y[0], DOOR_H],
                [b, DOOR_Y[1], HEIGHT],
                8,
                [90, 120, 90],
            ));
        }
    }
    s
}

/// Ray parameter of the first hit of `o + t d` with `b`, if any (slab test).
fn hit(b: &Slab, o: Vector3<f32>, d: Vector3<f32>) -> Option<f32> {
    let (mut t0, mut t1) = (f32::NEG_INFINITY, f32::INFINITY);
    for a in 0..3 {
        if d[a].abs() < 1e-9 {
            if o[a] < b.lo[a] || o[a] > b.hi[a] {
                return None;
            }
            continue;
        }
        let (ta, tb) = ((b.lo[a] - o[a]) / d[a], (b.hi[a] - o[a]) / d[a]);
        t0 = t0.max(ta.min(tb));
        t1 = t1.min(ta.max(tb));
    }
    (t0 <= t1 && t0 > 1e-4).then_some(t0)
}

/// The camera poses of the walk: `n` frames along the rooms' centre line to the far room and
/// back to the middle, panning left and right.
pub fn walk(n: usize) -> Vec<Isometry3<f32>> {
    let end = ROOMS as f32 * LENGTH - 1.0;
    let back = LENGTH * 1.5;
    let (out, total) = (end - 0.5, (end - 0.5) + (end - back));
    (0..n)
        .map(|i| {
            let s = total * i as f32 / (n.max(2) - 1) as f32;
            let (x, dir) = if s <= out {
                (0.5 + s, 1.0)
            } else {
                (end - (s - out), -1.0)
            };
            let pan = 0.6 * (i as f32 * 0.35).sin();
            let eye = [x, 0.5 * WIDTH, 1.4];
            let target = [x + dir * 2.0, 0.5 * WIDTH + 2.0 * pan, 0.6];
            look_at(eye, target)
        })
        .collect()
}

/// Depth (mm), colour and NYU40 labels seen from `T_W_C` through the room's test camera.
pub fn render(T_W_C: &Isometry3<f32>) -> (Vec<u16>, Vec<[u8; 3]>, Vec<u8>) {
    let scene = slabs();
    let n = K.pixel_count();
    let (mut depth, mut colour, mut labels) = (vec![0u16; n], vec![[0u8; 3]; n], vec![0u8; n]);
    let o = T_W_C.translation.vector;
    for v in 0..K.height {
        for u in 0..K.width {
            let d = T_W_C.rotation * K.ray_C(u as f32, v as f32);
            let first = scene
                .iter()
                .filter_map(|b| hit(b, o, d).map(|t| (t, b)))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            if let Some((t, b)) = first {
                let i = (v * K.width + u) as usize;
                depth[i] = (t * 1000.0).round().min(65535.0) as u16;
                colour[i] = b.rgb;
                labels[i] = b.id;
            }
        }
    }
    (depth, colour, labels)
}

/// The `n` frames of [`walk`]`(n)`, rendered.
pub fn shots(n: usize) -> Vec<crate::room::Shot> {
    walk(n)
        .into_iter()
        .map(|pose| {
            let (depth, colour, labels) = render(&pose);
            crate::room::Shot {
                pose,
                depth,
                colour,
                labels,
            }
        })
        .collect()
}

/// Ground-truth NYU40 id at world point `p`: the id of the nearest box.
pub fn gt_label(p: [f32; 3]) -> u8 {
    let distance = |b: &Slab| {
        let d2: f32 = (0..3)
            .map(|a| (b.lo[a] - p[a]).max(p[a] - b.hi[a]).max(0.0).powi(2))
            .sum();
        d2
    };
    slabs()
        .iter()
        .min_by(|a, b| distance(a).total_cmp(&distance(b)))
        .map_or(0, |b| b.id)
}
