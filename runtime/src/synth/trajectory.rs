//! Camera paths through free floor space at 30 fps: the floor grid, the kinds of path
//! ([`PathKind`]; the default drawn from the seed) and the hand-held walk: a Catmull-Rom spline
//! through random waypoints (each reachable from the last in a straight free line), walked at
//! constant speed, with slow yaw sweeps around the walking direction, a downward pitch that
//! keeps furniture and floor in view, eye height 1.2-1.7 m and small smooth pitch/roll jitter.
//! The other kinds are in [`super::paths`].

use super::rng::Rng;
use core::f32::consts::TAU;
use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use svseg_core::Pose;

/// Walking speed, metres per second.
pub(super) const SPEED_M_S: f32 = 0.35;

/// Fastest turn of any path, radians per second (2.9° a frame at 30 fps): where a path doubles
/// back, the view turns round over a second instead of flipping between two frames.
pub(super) const MAX_YAW_RATE: f32 = 1.5;

/// `yaw` turned towards `want` by at most `limit` radians, the short way round.
pub(super) fn turn_towards(yaw: Option<f32>, want: f32, limit: f32) -> f32 {
    match yaw {
        None => want,
        Some(y) => {
            let d = want - y;
            y + (d - TAU * libm::roundf(d / TAU)).clamp(-limit, limit)
        }
    }
}

/// Floor cells where the camera may stand (with room for a person), world xy.
#[derive(Debug, Clone, PartialEq)]
pub struct FreeGrid {
    /// World xy of cell (0, 0)'s corner.
    pub origin_m: [f32; 2],
    /// Cell edge.
    pub cell_m: f32,
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    /// Row-major (x fastest) free flags.
    pub free: Vec<bool>,
}

impl FreeGrid {
    /// A grid over `[origin, origin + (nx, ny) * cell]` with `is_free(x_m, y_m)` at cell centres.
    pub fn from_fn(
        origin_m: [f32; 2],
        cell_m: f32,
        nx: usize,
        ny: usize,
        is_free: impl Fn(f32, f32) -> bool,
    ) -> Self {
        let free = (0..nx * ny)
            .map(|i| {
                let (x, y) = cell_centre(origin_m, cell_m, i % nx, i / nx);
                is_free(x, y)
            })
            .collect();
        FreeGrid {
            origin_m,
            cell_m,
            nx,
            ny,
            free,
        }
    }

    /// Whether world point `(x, y)` is in a free cell.
    pub fn is_free(&self, x_m: f32, y_m: f32) -> bool {
        let gx = libm::floorf((x_m - self.origin_m[0]) / self.cell_m);
        let gy = libm::floorf((y_m - self.origin_m[1]) / self.cell_m);
        if gx < 0.0 || gy < 0.0 || gx >= self.nx as f32 || gy >= self.ny as f32 {
            return false;
        }
        self.free
            .get(gy as usize * self.nx + gx as usize)
            .copied()
            .unwrap_or(false)
    }

    fn segment_is_free(&self, a: [f32; 2], b: [f32; 2]) -> bool {
        let length = libm::hypotf(b[0] - a[0], b[1] - a[1]);
        let steps = (length / 0.05).ceil() as usize + 1;
        (0..=steps).all(|k| {
            let t = k as f32 / steps as f32;
            self.is_free(a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t)
        })
    }
}

fn cell_centre(origin_m: [f32; 2], cell_m: f32, ix: usize, iy: usize) -> (f32, f32) {
    (
        origin_m[0] + (ix as f32 + 0.5) * cell_m,
        origin_m[1] + (iy as f32 + 0.5) * cell_m,
    )
}

/// `frames` camera-to-world poses (camera x right, y down, z forward; world z up) of a walk
/// through `grid` named by `seed`. `None` when the grid has no free cell.
pub fn walk(grid: &FreeGrid, seed: u64, frames: usize, fps: f32) -> Option<Vec<Pose>> {
    let mut rng = Rng::new(seed, 3);
    let free_cells: Vec<usize> = (0..grid.free.len()).filter(|&i| grid.free[i]).collect();
    let pick = |rng: &mut Rng| {
        let i = free_cells[rng.below(free_cells.len())];
        let (x, y) = cell_centre(grid.origin_m, grid.cell_m, i % grid.nx, i / grid.nx);
        [x, y]
    };
    if free_cells.is_empty() {
        return None;
    }
    let needed_m = frames as f32 / fps * SPEED_M_S + 1.0;
    let mut waypoints = vec![pick(&mut rng)];
    let mut length_m = 0.0;
    while length_m < needed_m && waypoints.len() < 10_000 {
        let last = waypoints[waypoints.len() - 1];
        let next = (0..60).map(|_| pick(&mut rng)).find(|p| {
            let d = libm::hypotf(p[0] - last[0], p[1] - last[1]);
            d > 0.8 && grid.segment_is_free(last, *p)
        });
        match next {
            Some(p) => {
                length_m += libm::hypotf(p[0] - last[0], p[1] - last[1]);
                waypoints.push(p);
            }
            // Nowhere to go: stand and look around.
            None => break,
        }
    }
    let path = ArcLengthPath::new(&densify(&waypoints));
    let phases: [f32; 6] = core::array::from_fn(|_| rng.range(0.0, TAU));
    let mut last_yaw = None;
    let poses = (0..frames)
        .map(|i| {
            let t = i as f32 / fps;
            let s = (t * SPEED_M_S).min(path.length_m);
            let p = path.at(s);
            let ahead = path.at((s + 0.4).min(path.length_m));
            let behind = path.at((s - 0.4).max(0.0));
            let heading = libm::atan2f(ahead[1] - behind[1], ahead[0] - behind[0]);
            let wave = |period_s: f32, k: usize| libm::sinf(TAU * t / period_s + phases[k]);
            let want = heading + 1.0 * wave(9.0, 0) + 0.3 * wave(3.1, 1);
            let yaw = turn_towards(last_yaw, want, MAX_YAW_RATE / fps);
            last_yaw = Some(yaw);
            let pitch = -0.35 + 0.15 * wave(6.3, 2) + 0.01 * wave(0.7, 3);
            let roll = 0.03 * wave(4.1, 4) + 0.008 * wave(0.9, 3);
            let height = 1.45 + 0.2 * wave(11.0, 5) + 0.01 * wave(0.55, 1);
            look_pose(Vector3::new(p[0], p[1], height), yaw, pitch, roll)
        })
        .collect();
    Some(poses)
}

/// The kinds of camera path through a room. Walks alone show every class from the few sides a
/// walk passes, so the kind is drawn from the seed ([`PathKind::for_seed`]) unless chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PathKind {
    /// Hand-held walk between random waypoints, looking around the walking direction.
    Walk,
    /// Slow 360° turns on the spot, from one or two standing spots.
    Pan,
    /// Along the walls, looking in towards the middle of the room.
    Perimeter,
    /// Back-and-forth rows across the room (lawnmower), looking ahead and aside.
    Lawnmower,
    /// Turns on standing spots that cover the floor, looking down and up (the demo's path; not
    /// among [`PathKind::ALL`], so no seed draws it).
    Survey,
}

impl PathKind {
    /// Every kind, in the order [`PathKind::for_seed`] draws from.
    pub const ALL: [PathKind; 4] = [
        PathKind::Walk,
        PathKind::Pan,
        PathKind::Perimeter,
        PathKind::Lawnmower,
    ];

    /// How far the camera keeps from walls and objects: 0.45 m, room for a person walking with
    /// it; 0.25 m for the survey (a person squeezing past furniture), so its spots reach every
    /// part of a room, which furniture can cut in two at 0.45 m.
    pub fn clearance_m(self) -> f32 {
        match self {
            PathKind::Survey => 0.25,
            _ => 0.45,
        }
    }

    /// The kind a stream of `seed` takes by default (uniform over [`PathKind::ALL`]).
    pub fn for_seed(seed: u64) -> PathKind {
        Self::ALL[Rng::new(seed, 4).below(Self::ALL.len())]
    }
}

/// `frames` poses of a path of `kind` through `grid` named by `seed`. `None` when the grid has
/// no free cell.
pub fn camera_path(
    kind: PathKind,
    grid: &FreeGrid,
    seed: u64,
    frames: usize,
    fps: f32,
) -> Option<Vec<Pose>> {
    match kind {
        PathKind::Walk => walk(grid, seed, frames, fps),
        PathKind::Pan => super::paths::pan(grid, seed, frames, fps),
        PathKind::Perimeter => super::paths::perimeter(grid, seed, frames, fps),
        PathKind::Lawnmower => super::paths::lawnmower(grid, seed, frames, fps),
        PathKind::Survey => super::paths::survey(grid, seed, frames, fps),
    }
}

impl FreeGrid {
    /// Centre of free cell `i`.
    pub(super) fn centre(&self, i: usize) -> [f32; 2] {
        let (x, y) = cell_centre(self.origin_m, self.cell_m, i % self.nx, i / self.nx);
        [x, y]
    }

    fn cell_of(&self, p: [f32; 2]) -> Option<usize> {
        let gx = libm::floorf((p[0] - self.origin_m[0]) / self.cell_m);
        let gy = libm::floorf((p[1] - self.origin_m[1]) / self.cell_m);
        if gx < 0.0 || gy < 0.0 || gx >= self.nx as f32 || gy >= self.ny as f32 {
            return None;
        }
        Some(gy as usize * self.nx + gx as usize)
    }

    /// Breadth-first search over 8-connected free cells from cell `start`: the parent of every
    /// reached cell (`usize::MAX` where unreached; `start` is its own parent).
    pub(super) fn reach(&self, start: usize) -> Vec<usize> {
        let mut parent = vec![usize::MAX; self.free.len()];
        if !self.free.get(start).copied().unwrap_or(false) {
            return parent;
        }
        parent[start] = start;
        let mut queue = std::collections::VecDeque::from([start]);
        while let Some(i) = queue.pop_front() {
            let (x, y) = ((i % self.nx) as isize, (i / self.nx) as isize);
            for (dx, dy) in [
                (1, 0),
                (-1, 0),
                (0, 1),
                (0, -1),
                (1, 1),
                (1, -1),
                (-1, 1),
                (-1, -1),
            ] {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= self.nx as isize || ny >= self.ny as isize {
                    continue;
                }
                let j = ny as usize * self.nx + nx as usize;
                // A diagonal step needs both cells beside it free, so it cuts no corner.
                let beside = |a: isize, b: isize| self.free[b as usize * self.nx + a as usize];
                if self.free[j] && parent[j] == usize::MAX && beside(nx, y) && beside(x, ny) {
                    parent[j] = i;
                    queue.push_back(j);
                }
            }
        }
        parent
    }

    /// The reached cell (per `parent` from [`FreeGrid::reach`]) nearest to `p`.
    pub(super) fn nearest_reached(&self, parent: &[usize], p: [f32; 2]) -> Option<usize> {
        (0..parent.len())
            .filter(|&i| parent[i] != usize::MAX)
            .min_by(|&a, &b| {
                let d = |i: usize| {
                    let c = self.centre(i);
                    (c[0] - p[0]).powi(2) + (c[1] - p[1]).powi(2)
                };
                d(a).total_cmp(&d(b))
            })
    }

    /// A free route from the search's start to reached cell `goal`, as few straight free
    /// segments as greedy string-pulling finds, ending at `goal`'s centre.
    pub(super) fn route(&self, parent: &[usize], goal: usize) -> Vec<[f32; 2]> {
        let mut cells = vec![goal];
        while let Some(&last) = cells.last() {
            let up = parent[last];
            if up == last || up == usize::MAX {
                break;
            }
            cells.push(up);
        }
        cells.reverse();
        let points: Vec<[f32; 2]> = cells.iter().map(|&i| self.centre(i)).collect();
        let mut out = vec![points[0]];
        let mut i = 0;
        while i + 1 < points.len() {
            let mut j = i + 1;
            while j + 1 < points.len() && self.segment_is_free(points[i], points[j + 1]) {
                j += 1;
            }
            out.push(points[j]);
            i = j;
        }
        out
    }

    /// Whether `p` lies within `margin_m` of a free cell's centre.
    pub fn near_free(&self, p: [f32; 2], margin_m: f32) -> bool {
        let reach = (margin_m / self.cell_m).ceil() as isize + 1;
        let Some(i) = self.cell_of(p) else {
            return false;
        };
        let (x, y) = ((i % self.nx) as isize, (i / self.nx) as isize);
        (-reach..=reach).any(|dy| {
            (-reach..=reach).any(|dx| {
                let (cx, cy) = (x + dx, y + dy);
                cx >= 0
                    && cy >= 0
                    && cx < self.nx as isize
                    && cy < self.ny as isize
                    && self.free[cy as usize * self.nx + cx as usize]
                    && {
                        let c = self.centre(cy as usize * self.nx + cx as usize);
                        libm::hypotf(c[0] - p[0], c[1] - p[1]) <= margin_m
                    }
            })
        })
    }
}

/// Camera-to-world pose at `position_W` looking along yaw/pitch (radians, pitch up positive),
/// rolled by `roll` about the viewing direction.
pub fn look_pose(position_W: Vector3<f32>, yaw: f32, pitch: f32, roll: f32) -> Pose {
    let (cy, sy, cp, sp) = (
        libm::cosf(yaw),
        libm::sinf(yaw),
        libm::cosf(pitch),
        libm::sinf(pitch),
    );
    let forward = Vector3::new(cp * cy, cp * sy, sp);
    let right0 = Vector3::new(sy, -cy, 0.0);
    let down0 = forward.cross(&right0);
    let (cr, sr) = (libm::cosf(roll), libm::sinf(roll));
    let right = right0 * cr + down0 * sr;
    let down = forward.cross(&right);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[right, down, forward]));
    Pose::from_parts(
        Translation3::from(position_W),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}

/// `points` with points added every 0.2 m or less along each straight segment: a spline through
/// them stays within a few centimetres of the (free) segments instead of swinging wide.
pub(super) fn densify(points: &[[f32; 2]]) -> Vec<[f32; 2]> {
    let mut dense = points[..1.min(points.len())].to_vec();
    for w in points.windows(2) {
        let pieces = (libm::hypotf(w[1][0] - w[0][0], w[1][1] - w[0][1]) / 0.2)
            .ceil()
            .max(1.0);
        for k in 1..=pieces as usize {
            let t = k as f32 / pieces;
            dense.push([
                w[0][0] + (w[1][0] - w[0][0]) * t,
                w[0][1] + (w[1][1] - w[0][1]) * t,
            ]);
        }
    }
    dense
}

/// A Catmull-Rom spline through waypoints, tabulated by arc length.
pub(super) struct ArcLengthPath {
    samples: Vec<[f32; 2]>,
    cumulative_m: Vec<f32>,
    pub(super) length_m: f32,
}

impl ArcLengthPath {
    pub(super) fn new(waypoints: &[[f32; 2]]) -> Self {
        let n = waypoints.len();
        let at = |i: isize| waypoints[i.clamp(0, n as isize - 1) as usize];
        let mut samples = vec![waypoints[0]];
        for seg in 0..n.saturating_sub(1) as isize {
            let (p0, p1, p2, p3) = (at(seg - 1), at(seg), at(seg + 1), at(seg + 2));
            for k in 1..=32 {
                let t = k as f32 / 32.0;
                let (t2, t3) = (t * t, t * t * t);
                let c = |i: usize| {
                    0.5 * (2.0 * p1[i]
                        + (p2[i] - p0[i]) * t
                        + (2.0 * p0[i] - 5.0 * p1[i] + 4.0 * p2[i] - p3[i]) * t2
                        + (3.0 * p1[i] - p0[i] - 3.0 * p2[i] + p3[i]) * t3)
                };
                samples.push([c(0), c(1)]);
            }
        }
        let mut cumulative_m = vec![0.0];
        for w in samples.windows(2) {
            let d = libm::hypotf(w[1][0] - w[0][0], w[1][1] - w[0][1]);
            cumulative_m.push(cumulative_m[cumulative_m.len() - 1] + d);
        }
        let length_m = cumulative_m[cumulative_m.len() - 1];
        ArcLengthPath {
            samples,
            cumulative_m,
            length_m,
        }
    }

    pub(super) fn at(&self, s_m: f32) -> [f32; 2] {
        let i = self
            .cumulative_m
            .partition_point(|&c| c <= s_m)
            .clamp(1, self.samples.len().max(2) - 1);
        let (Some(a), Some(b)) = (self.samples.get(i - 1), self.samples.get(i)) else {
            return self.samples[0];
        };
        let span = self.cumulative_m[i] - self.cumulative_m[i - 1];
        let t = if span > 0.0 {
            ((s_m - self.cumulative_m[i - 1]) / span).clamp(0.0, 1.0)
        } else {
            0.0
        };
        [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn look_pose_has_camera_axes_as_documented() {
        // Yaw 90° looks along world +y; camera x (right) is then world +x, camera y (down) is -z.
        let pose = look_pose(
            Vector3::new(1.0, 2.0, 1.5),
            core::f32::consts::FRAC_PI_2,
            0.0,
            0.0,
        );
        let ahead = pose * Point3::new(0.0, 0.0, 1.0);
        assert!((ahead.coords - Vector3::new(1.0, 3.0, 1.5)).norm() < 1e-5);
        let right = pose * Point3::new(1.0, 0.0, 0.0);
        assert!((right.coords - Vector3::new(2.0, 2.0, 1.5)).norm() < 1e-5);
        let below = pose * Point3::new(0.0, 1.0, 0.0);
        assert!((below.coords - Vector3::new(1.0, 2.0, 0.5)).norm() < 1e-5);
    }

    #[test]
    fn walk_stays_in_free_cells_and_moves_smoothly() {
        // A 4 x 4 m floor with a blocked 1 m square in the middle.
        let grid = FreeGrid::from_fn([0.0, 0.0], 0.1, 40, 40, |x, y| {
            (0.5..3.5).contains(&x)
                && (0.5..3.5).contains(&y)
                && !((1.5..2.5).contains(&x) && (1.5..2.5).contains(&y))
        });
        let poses = walk(&grid, 5, 300, 30.0).unwrap();
        assert_eq!(poses.len(), 300);
        for pair in poses.windows(2) {
            let step_m = (pair[1].translation.vector - pair[0].translation.vector).norm();
            assert!(step_m < 0.03, "jump of {step_m} m between frames");
        }
        let inside = poses
            .iter()
            .filter(|p| grid.is_free(p.translation.x, p.translation.y))
            .count();
        assert!(inside >= 297, "{inside} of 300 poses in free cells");
        assert!(poses.iter().all(|p| (1.2..=1.7).contains(&p.translation.z)));
    }

    /// Largest turn between consecutive poses, radians.
    fn largest_turn(poses: &[Pose]) -> f32 {
        poses
            .windows(2)
            .map(|w| w[0].rotation.angle_to(&w[1].rotation))
            .fold(0.0, f32::max)
    }

    #[test]
    fn every_path_kind_stays_in_free_space_and_moves_smoothly() {
        // The blocked-square floor, and the free grids of three procedural rooms.
        let square = FreeGrid::from_fn([0.0, 0.0], 0.1, 40, 40, |x, y| {
            (0.5..3.5).contains(&x)
                && (0.5..3.5).contains(&y)
                && !((1.5..2.5).contains(&x) && (1.5..2.5).contains(&y))
        });
        let rooms = [1u64, 2, 3].map(|seed| {
            crate::synth::stream::room_free_grid(
                &crate::synth::room::generate_room(seed),
                PathKind::Walk.clearance_m(),
            )
        });
        for grid in std::iter::once(&square).chain(&rooms) {
            for kind in PathKind::ALL {
                for seed in 0..3 {
                    let poses = camera_path(kind, grid, seed, 450, 30.0).unwrap();
                    assert_eq!(poses.len(), 450);
                    let step_m = poses
                        .windows(2)
                        .map(|w| (w[1].translation.vector - w[0].translation.vector).norm())
                        .fold(0.0, f32::max);
                    let turn = largest_turn(&poses);
                    assert!(step_m < 0.03, "{kind:?} {seed}: step {step_m} m");
                    assert!(turn < 0.06, "{kind:?} {seed}: turn {turn} rad");
                    let xy = |p: &Pose| [p.translation.x, p.translation.y];
                    let inside = poses
                        .iter()
                        .filter(|p| grid.is_free(p.translation.x, p.translation.y))
                        .count();
                    assert!(
                        inside >= 440,
                        "{kind:?} {seed}: {inside} of 450 in free cells"
                    );
                    assert!(
                        poses.iter().all(|p| grid.near_free(xy(p), 0.15)),
                        "{kind:?} {seed}: a pose more than 15 cm from free floor"
                    );
                    assert!(poses.iter().all(|p| (1.2..=1.7).contains(&p.translation.z)));
                }
            }
        }
    }

    #[test]
    fn path_kind_is_fixed_by_the_seed_and_all_kinds_occur() {
        let kinds: Vec<PathKind> = (1000..1040).map(PathKind::for_seed).collect();
        assert_eq!(
            kinds,
            (1000..1040).map(PathKind::for_seed).collect::<Vec<_>>()
        );
        for kind in PathKind::ALL {
            assert!(kinds.contains(&kind), "{kind:?} never drawn");
        }
        let grid = FreeGrid::from_fn([0.0, 0.0], 0.1, 40, 40, |x, y| {
            (0.5..3.5).contains(&x) && (0.5..3.5).contains(&y)
        });
        for kind in PathKind::ALL {
            assert_eq!(
                camera_path(kind, &grid, 9, 60, 30.0),
                camera_path(kind, &grid, 9, 60, 30.0)
            );
        }
    }

    #[test]
    fn a_pan_turns_a_full_circle() {
        let grid = FreeGrid::from_fn([0.0, 0.0], 0.1, 40, 40, |x, y| {
            (0.5..3.5).contains(&x) && (0.5..3.5).contains(&y)
        });
        // 20 s at one turn per 8-20 s: the viewing directions cover every 30° sector.
        let poses = camera_path(PathKind::Pan, &grid, 2, 600, 30.0).unwrap();
        let mut sectors = [false; 12];
        for p in &poses {
            let forward = p.rotation * Vector3::z();
            let a = libm::atan2f(forward.y, forward.x).rem_euclid(TAU);
            sectors[((a / TAU * 12.0) as usize).min(11)] = true;
        }
        assert!(sectors.iter().all(|&s| s), "{sectors:?}");
    }
}
