//! The camera paths besides the hand-held walk ([`super::trajectory::walk`]): slow 360° pans
//! from one or two standing spots, a sweep along the walls looking inwards, and lawnmower rows
//! across the room. Each routes through free floor cells around obstacles, moves at most at
//! walking speed and turns at a bounded rate, so frames stay as smooth as a person's hands;
//! together they show every class from the middle, from the walls and from above.

use super::rng::Rng;
use super::trajectory::{
    densify, look_pose, turn_towards, ArcLengthPath, FreeGrid, MAX_YAW_RATE, SPEED_M_S,
};
use core::f32::consts::TAU;
use nalgebra::Vector3;
use svseg_core::Pose;

/// A random free cell of `grid` and the search from it.
fn start(grid: &FreeGrid, rng: &mut Rng) -> Option<(usize, Vec<usize>)> {
    let free: Vec<usize> = (0..grid.free.len()).filter(|&i| grid.free[i]).collect();
    if free.is_empty() {
        return None;
    }
    let first = free[rng.below(free.len())];
    Some((first, grid.reach(first)))
}

/// Joins free routes from the start cell through the reached cells nearest to `targets`.
fn tour(grid: &FreeGrid, first: usize, targets: &[[f32; 2]]) -> Vec<[f32; 2]> {
    let mut points = vec![grid.centre(first)];
    let mut from = first;
    for &target in targets {
        let parent = grid.reach(from);
        let Some(goal) = grid.nearest_reached(&parent, target) else {
            continue;
        };
        if goal != from {
            points.extend(grid.route(&parent, goal).into_iter().skip(1));
            from = goal;
        }
    }
    points
}

/// Poses along `points` at constant speed; `view(t, p, heading)` gives (yaw, pitch) wanted at
/// time `t`, position `p`, walking direction `heading`; yaw is turned towards it at a bounded
/// rate. Height 1.3-1.6 m with a slow bob.
fn follow(
    points: &[[f32; 2]],
    rng: &mut Rng,
    frames: usize,
    fps: f32,
    speed_m_s: f32,
    view: &dyn Fn(f32, [f32; 2], f32) -> (f32, f32),
) -> Vec<Pose> {
    let path = ArcLengthPath::new(&densify(points));
    let (eye_m, phase) = (rng.range(1.3, 1.6), rng.range(0.0, TAU));
    let mut yaw: Option<f32> = None;
    (0..frames)
        .map(|i| {
            let t = i as f32 / fps;
            let s = (t * speed_m_s).min(path.length_m);
            let p = path.at(s);
            let (ahead, behind) = (
                path.at((s + 0.4).min(path.length_m)),
                path.at((s - 0.4).max(0.0)),
            );
            let heading = libm::atan2f(ahead[1] - behind[1], ahead[0] - behind[0]);
            let (want, pitch) = view(t, p, heading);
            let turned = turn_towards(yaw, want, MAX_YAW_RATE / fps);
            yaw = Some(turned);
            let height = eye_m + 0.03 * libm::sinf(TAU * t / 5.0 + phase);
            let roll = 0.02 * libm::sinf(TAU * t / 4.3 + phase);
            look_pose(Vector3::new(p[0], p[1], height), turned, pitch, roll)
        })
        .collect()
}

/// Turns on the spot at one or two standing spots (two for streams of 12 s or more, when a
/// second spot 1.5 m away is reachable), one turn per 8-20 s, with a walk between the spots
/// and a slow up-and-down look.
pub fn pan(grid: &FreeGrid, seed: u64, frames: usize, fps: f32) -> Option<Vec<Pose>> {
    let mut rng = Rng::new(seed, 5);
    let (first, parent) = start(grid, &mut rng)?;
    let a = grid.centre(first);
    let far: Vec<usize> = (0..parent.len())
        .filter(|&i| {
            let c = grid.centre(i);
            parent[i] != usize::MAX && libm::hypotf(c[0] - a[0], c[1] - a[1]) > 1.5
        })
        .collect();
    let duration_s = frames as f32 / fps;
    let points = if duration_s >= 12.0 && !far.is_empty() && rng.chance(0.7) {
        grid.route(&parent, far[rng.below(far.len())])
    } else {
        vec![a]
    };
    let path = ArcLengthPath::new(&points);
    // The move between the spots takes 1.5× its length at walking speed (smoothstep: the peak
    // speed is the walking speed), centred in the stream.
    let move_s = 1.5 * path.length_m / SPEED_M_S;
    let dwell_s = (duration_s - move_s).max(0.0) / if points.len() > 1 { 2.0 } else { 1.0 };
    let turn_rad_s = TAU / dwell_s.clamp(8.0, 20.0) * if rng.chance(0.5) { 1.0 } else { -1.0 };
    let (yaw0, phase) = (rng.range(0.0, TAU), rng.range(0.0, TAU));
    let (eye_m, pitch0) = (rng.range(1.3, 1.65), rng.range(-0.4, -0.2));
    let begin_s = 0.5 * (duration_s - move_s).max(0.0);
    let poses = (0..frames)
        .map(|i| {
            let t = i as f32 / fps;
            let u = if move_s > 0.0 {
                ((t - begin_s) / move_s).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let p = path.at(path.length_m * u * u * (3.0 - 2.0 * u));
            let wave = |period_s: f32, k: f32| libm::sinf(TAU * t / period_s + phase + k);
            let sway = Vector3::new(0.02 * wave(3.7, 0.0), 0.02 * wave(4.9, 1.0), 0.0);
            let position = Vector3::new(p[0], p[1], eye_m + 0.01 * wave(2.3, 2.0)) + sway;
            let pitch = pitch0 + 0.18 * wave(7.0, 3.0);
            look_pose(
                position,
                yaw0 + turn_rad_s * t,
                pitch,
                0.02 * wave(4.1, 4.0),
            )
        })
        .collect();
    Some(poses)
}

/// Rounds of the free cells' bounding rectangle, 0.2 m in from it (corners and side middles,
/// each routed to the nearest reachable cell), looking at the middle of the free floor.
pub fn perimeter(grid: &FreeGrid, seed: u64, frames: usize, fps: f32) -> Option<Vec<Pose>> {
    let mut rng = Rng::new(seed, 5);
    let (first, parent) = start(grid, &mut rng)?;
    let reached: Vec<[f32; 2]> = (0..parent.len())
        .filter(|&i| parent[i] != usize::MAX)
        .map(|i| grid.centre(i))
        .collect();
    let n = reached.len() as f32;
    let centre = reached
        .iter()
        .fold([0.0, 0.0], |c, p| [c[0] + p[0] / n, c[1] + p[1] / n]);
    let (lo, hi) = bounds(&reached, 0.2);
    let mid = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
    let mut ring = vec![
        [lo[0], lo[1]],
        [mid[0], lo[1]],
        [hi[0], lo[1]],
        [hi[0], mid[1]],
        [hi[0], hi[1]],
        [mid[0], hi[1]],
        [lo[0], hi[1]],
        [lo[0], mid[1]],
    ];
    if rng.chance(0.5) {
        ring.reverse();
    }
    let turn = rng.below(ring.len());
    ring.rotate_left(turn);
    let speed_m_s = 0.8 * SPEED_M_S;
    let needed_m = frames as f32 / fps * speed_m_s + 1.0;
    let mut targets = Vec::new();
    while targets.len() < 8 * 64 && rough_length(&targets) < needed_m {
        targets.extend_from_slice(&ring);
    }
    let points = tour(grid, first, &targets);
    let phase = rng.range(0.0, TAU);
    let pitch0 = rng.range(-0.4, -0.2);
    let view = |t: f32, p: [f32; 2], _heading: f32| {
        let inwards = libm::atan2f(centre[1] - p[1], centre[0] - p[0]);
        let sweep = 0.35 * libm::sinf(TAU * t / 8.0 + phase);
        (
            inwards + sweep,
            pitch0 + 0.1 * libm::sinf(TAU * t / 6.0 + phase),
        )
    };
    Some(follow(&points, &mut rng, frames, fps, speed_m_s, &view))
}

/// Rows 0.9 m apart along the longer side of the free cells' bounding rectangle, walked back
/// and forth (and back again when the stream outlasts them), looking ahead with sweeps to the
/// sides and further down than a walk.
pub fn lawnmower(grid: &FreeGrid, seed: u64, frames: usize, fps: f32) -> Option<Vec<Pose>> {
    let mut rng = Rng::new(seed, 5);
    let (first, parent) = start(grid, &mut rng)?;
    let reached: Vec<[f32; 2]> = (0..parent.len())
        .filter(|&i| parent[i] != usize::MAX)
        .map(|i| grid.centre(i))
        .collect();
    let (lo, hi) = bounds(&reached, 0.2);
    let along = usize::from(hi[1] - lo[1] > hi[0] - lo[0]);
    let across = 1 - along;
    let rows = (((hi[across] - lo[across]) / 0.9) as usize + 1).max(2);
    let mut targets = Vec::new();
    for k in 0..rows {
        let c = lo[across] + (hi[across] - lo[across]) * k as f32 / (rows - 1) as f32;
        let ends = if k.is_multiple_of(2) {
            [lo[along], hi[along]]
        } else {
            [hi[along], lo[along]]
        };
        for e in ends {
            let mut p = [0.0; 2];
            p[along] = e;
            p[across] = c;
            targets.push(p);
        }
    }
    if rng.chance(0.5) {
        targets.reverse();
    }
    let needed_m = frames as f32 / fps * SPEED_M_S + 1.0;
    let mut points = tour(grid, first, &targets);
    while ArcLengthPath::new(&points).length_m < needed_m && points.len() > 1 && points.len() < 4096
    {
        let back: Vec<[f32; 2]> = points.iter().rev().skip(1).copied().collect();
        points.extend(back);
    }
    let phase = rng.range(0.0, TAU);
    let view = |t: f32, _p: [f32; 2], heading: f32| {
        let sweep = 0.6 * libm::sinf(TAU * t / 6.0 + phase);
        (
            heading + sweep,
            -0.5 + 0.12 * libm::sinf(TAU * t / 5.0 + phase),
        )
    };
    Some(follow(&points, &mut rng, frames, fps, SPEED_M_S, &view))
}

/// Standing spots covering the largest connected region of `grid` (each new spot the cell
/// farthest from those chosen, until every cell is within `SURVEY_SPACING_M` of one; rooms use
/// the survey's clearance, [`super::trajectory::PathKind::clearance_m`]), visited nearest first;
/// at each the camera turns once round while looking from the floor near its feet up to the
/// walls, and walks to the next between turns. Made to see most of a room in few frames: the
/// demo's path (at a low frame rate), never drawn by [`super::trajectory::PathKind::for_seed`].
pub fn survey(grid: &FreeGrid, seed: u64, frames: usize, fps: f32) -> Option<Vec<Pose>> {
    let mut rng = Rng::new(seed, 5);
    let reached = largest_region(grid);
    let first = *reached.get(rng.below(reached.len().max(1)))?;
    let spots = survey_spots(grid, first, &reached);
    let dt = 1.0 / fps;
    let spin_s = TAU / MAX_YAW_RATE;
    let (eye_m, phase) = (rng.range(1.3, 1.6), rng.range(0.0, TAU));
    let turn = if rng.chance(0.5) { 1.0 } else { -1.0 };
    let mut yaw = rng.range(0.0, TAU);
    let (mut spot, mut position) = (0, grid.centre(spots[0]));
    let mut poses = Vec::with_capacity(frames);
    while poses.len() < frames {
        // One turn on the spot, the look going down and up twice: from 43° below the horizon
        // (the floor near the feet) to 17° above it (the walls up to the ceiling).
        let mut t = 0.0;
        while t < spin_s && poses.len() < frames {
            let pitch = -0.225 - 0.525 * libm::cosf(2.0 * TAU * t / spin_s);
            poses.push(survey_pose(
                position,
                eye_m,
                yaw,
                pitch,
                poses.len() as f32 * dt + phase,
            ));
            yaw += turn * MAX_YAW_RATE * dt;
            t += dt;
        }
        // The walk to the next spot (back to the first after the last), facing ahead.
        let from = spots[spot];
        spot = (spot + 1) % spots.len();
        let path = ArcLengthPath::new(&densify(&grid.route(&grid.reach(from), spots[spot])));
        let mut s_m = 0.0;
        while s_m < path.length_m && poses.len() < frames {
            let (ahead, here) = (path.at((s_m + 0.4).min(path.length_m)), path.at(s_m));
            if libm::hypotf(ahead[0] - here[0], ahead[1] - here[1]) > 1e-3 {
                let heading = libm::atan2f(ahead[1] - here[1], ahead[0] - here[0]);
                yaw = turn_towards(Some(yaw), heading, MAX_YAW_RATE * dt);
            }
            poses.push(survey_pose(
                here,
                eye_m,
                yaw,
                -0.35,
                poses.len() as f32 * dt + phase,
            ));
            s_m += SURVEY_SPEED_M_S * dt;
        }
        position = path.at(path.length_m);
    }
    Some(poses)
}

/// The free cells of the grid's largest connected region (the survey sees all of it).
fn largest_region(grid: &FreeGrid) -> Vec<usize> {
    let mut seen = vec![false; grid.free.len()];
    let mut best: Vec<usize> = Vec::new();
    for cell in 0..grid.free.len() {
        if !grid.free[cell] || seen[cell] {
            continue;
        }
        let parent = grid.reach(cell);
        let cells: Vec<usize> = (0..parent.len())
            .filter(|&i| parent[i] != usize::MAX)
            .collect();
        for &c in &cells {
            seen[c] = true;
        }
        if cells.len() > best.len() {
            best = cells;
        }
    }
    best
}

/// Walking speed between the survey's spots: a brisk walk, since the walks add few views.
const SURVEY_SPEED_M_S: f32 = 1.0;

/// Spacing of the survey's standing spots: from 1.6 m apart the turns' views overlap.
const SURVEY_SPACING_M: f32 = 1.6;

/// The survey's spots (free cells, the first being `first`), in nearest-next order.
fn survey_spots(grid: &FreeGrid, first: usize, reached: &[usize]) -> Vec<usize> {
    let distance = |a: usize, b: usize| {
        let (p, q) = (grid.centre(a), grid.centre(b));
        libm::hypotf(p[0] - q[0], p[1] - q[1])
    };
    let mut spots = vec![first];
    let mut nearest: Vec<f32> = reached.iter().map(|&c| distance(c, first)).collect();
    while let Some((i, &d)) = nearest.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)) {
        if d <= SURVEY_SPACING_M || spots.len() >= 32 {
            break;
        }
        let cell = reached[i];
        spots.push(cell);
        for (n, &c) in nearest.iter_mut().zip(reached) {
            *n = n.min(distance(c, cell));
        }
    }
    let mut ordered = vec![spots.swap_remove(0)];
    while !spots.is_empty() {
        let last = ordered[ordered.len() - 1];
        let next = (0..spots.len())
            .min_by(|&a, &b| distance(spots[a], last).total_cmp(&distance(spots[b], last)))
            .unwrap_or(0);
        ordered.push(spots.swap_remove(next));
    }
    ordered
}

/// A survey pose at floor point `p`, with a slow sway and bob (`t`: seconds plus a phase).
fn survey_pose(p: [f32; 2], eye_m: f32, yaw: f32, pitch: f32, t: f32) -> Pose {
    let sway = 0.02 * libm::sinf(TAU * t / 3.7);
    let height = eye_m + 0.02 * libm::sinf(TAU * t / 2.3);
    look_pose(
        Vector3::new(p[0] + sway, p[1], height),
        yaw,
        pitch,
        0.02 * libm::sinf(TAU * t / 4.1),
    )
}

/// Bounding rectangle of `points`, shrunk by `inset_m` on every side (not past its middle).
fn bounds(points: &[[f32; 2]], inset_m: f32) -> ([f32; 2], [f32; 2]) {
    let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
    for p in points {
        lo = [lo[0].min(p[0]), lo[1].min(p[1])];
        hi = [hi[0].max(p[0]), hi[1].max(p[1])];
    }
    for k in 0..2 {
        let inset = inset_m.min(0.5 * (hi[k] - lo[k]));
        (lo[k], hi[k]) = (lo[k] + inset, hi[k] - inset);
    }
    (lo, hi)
}

/// Length of the straight polyline through `points`.
fn rough_length(points: &[[f32; 2]]) -> f32 {
    points
        .windows(2)
        .map(|w| libm::hypotf(w[1][0] - w[0][0], w[1][1] - w[0][1]))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::room::generate_room;
    use crate::synth::stream::room_free_grid;
    use crate::synth::trajectory::PathKind;

    #[test]
    fn survey_stays_clear_and_reaches_the_whole_floor() {
        // Rooms 0 and 4: at the walk's 0.45 m clearance furniture splits their floor in parts.
        for seed in [0u64, 4] {
            let grid = room_free_grid(&generate_room(seed), PathKind::Survey.clearance_m());
            let (frames, fps) = (400, 5.0);
            let poses = survey(&grid, seed, frames, fps).unwrap();
            assert_eq!(poses, survey(&grid, seed, frames, fps).unwrap());
            assert_eq!(poses.len(), frames);
            let xy = |p: &Pose| [p.translation.x, p.translation.y];
            // Within 10 cm of a free cell's centre: at least 15 cm from every object.
            assert!(
                poses.iter().all(|p| grid.near_free(xy(p), 0.1)),
                "room {seed}: a pose more than 10 cm from free floor"
            );
            assert!(poses.iter().all(|p| (1.2..=1.7).contains(&p.translation.z)));
            let step_m = poses
                .windows(2)
                .map(|w| (w[1].translation.vector - w[0].translation.vector).norm())
                .fold(0.0, f32::max);
            assert!(
                step_m < SURVEY_SPEED_M_S / fps + 0.05,
                "room {seed}: step {step_m} m"
            );
            // Every cell of the largest region lies within a spot's spacing of the camera.
            let region = largest_region(&grid);
            let far = region.iter().filter(|&&c| {
                let p = grid.centre(c);
                poses.iter().all(|q| {
                    let q = xy(q);
                    libm::hypotf(q[0] - p[0], q[1] - p[1]) > SURVEY_SPACING_M + 0.1
                })
            });
            assert_eq!(
                far.count(),
                0,
                "room {seed}: cells the survey never comes near"
            );
        }
    }
}
