//! `raycast`: renders the fused TSDF from any pose to a depth image and a world-normal image,
//! InfiniTAM's march (`castRay` in `ITMVisualisationEngine_Shared.h`): skip unallocated blocks,
//! step by the stored distance elsewhere, switch to trilinear samples within a voxel of the
//! surface, stop at the first + → − sign change and place the hit between the last two samples.
//!
//! Departures from InfiniTAM, both for robustness: an unallocated block is skipped to the exact
//! point where the ray leaves it (InfiniTAM steps a fixed block length and can clip an allocated
//! neighbour's corner), and the hit is refined by bisecting the bracket down to a quarter voxel
//! and interpolating linearly, rather than by one extra step of sdf·μ (kept as the fallback when
//! a sample in the bracket is unknown): a bracket that starts in the truncated, non-linear part
//! of the field is otherwise misplaced by millimetres.

use super::interpolate::{NearestSample, Sampler};
use super::ray_range::{bound_ray_ranges, tiles_across, TILE_PX};
use crate::camera::{Intrinsics, Pose};
use crate::error::{Error, Result};
use crate::map::{VoxelMap, BLOCK_SIDE};
use crate::par;
use alloc::vec;
use alloc::vec::Vec;

/// Bisections of a hit bracket; 5 halve a 4-voxel bracket to a quarter voxel.
const MAX_BISECTIONS: usize = 5;

/// Caller-owned raycast output, sized once for an image so `raycast` never allocates.
#[derive(Debug, Clone, PartialEq)]
pub struct RaycastImage {
    width: u32,
    height: u32,
    /// Camera-frame z of the hit per pixel, metres, row-major; 0 = no hit.
    depth_m: Vec<f32>,
    /// Unit TSDF gradient at the hit in the world frame (toward free space); 0 when there is no
    /// hit or a neighbouring voxel is unobserved.
    normals_W: Vec<[f32; 3]>,
    /// Camera-z interval of allocated blocks per 16×16 tile (see `ray_range`), scratch.
    range_m: Vec<[f32; 2]>,
    /// Camera z to start each ray at, metres (0: the tile range's start); empty when unset.
    starts_m: Vec<f32>,
    /// Luma of the fused colour at the hit, 0..1, −1 where unknown or not computed.
    intensity: Vec<f32>,
    /// What rays compute at their hit besides the depth (else `normals_W` stays zero,
    /// `intensity` −1).
    wanted: Wanted,
}

impl RaycastImage {
    /// Buffers for images of the given intrinsics' size.
    pub fn new(intrinsics: &Intrinsics) -> Self {
        let n = intrinsics.pixel_count();
        RaycastImage {
            width: intrinsics.width,
            height: intrinsics.height,
            depth_m: vec![0.0; n],
            normals_W: vec![[0.0; 3]; n],
            range_m: vec![
                [0.0; 2];
                tiles_across(intrinsics.width)
                    * intrinsics.height.div_ceil(TILE_PX) as usize
            ],
            starts_m: Vec::new(),
            intensity: vec![-1.0; n],
            wanted: Wanted {
                normal: true,
                intensity: false,
            },
        }
    }

    /// Bytes [`Self::new`] allocates for images of `intrinsics`' size (start depths, when
    /// set, add 4 per pixel).
    pub fn memory_bytes(intrinsics: &Intrinsics) -> usize {
        let n = intrinsics.pixel_count();
        let tiles = tiles_across(intrinsics.width) * intrinsics.height.div_ceil(TILE_PX) as usize;
        crate::mem::bytes::<f32>(n) * 2
            + crate::mem::bytes::<[f32; 3]>(n)
            + crate::mem::bytes::<[f32; 2]>(tiles)
    }

    /// An image for a tracker: depth, no normals (six trilinear samples a hit, a third of the
    /// raycast, where a tracker can take them from neighbouring depths), and room for start
    /// depths so that setting them does not allocate.
    pub fn for_tracking(intrinsics: &Intrinsics) -> Self {
        let mut image = Self::new(intrinsics);
        image.starts_m.reserve_exact(image.depth_m.len());
        image.wanted.normal = false;
        image
    }

    /// Whether the next raycasts compute [`Self::intensity`] (off by default: a trilinear
    /// colour sample per hit).
    pub fn set_intensity(&mut self, on: bool) {
        if self.wanted.intensity && !on {
            self.intensity.fill(-1.0);
        }
        self.wanted.intensity = on;
    }

    /// Luma (Rec. 601) of the fused colour at each hit, 0..1, row-major; −1 where there is no
    /// hit or no colour, and everywhere unless switched on by [`Self::set_intensity`].
    pub fn intensity(&self) -> &[f32] {
        &self.intensity
    }

    /// Per-pixel camera z at which the next raycasts start their rays, metres, row-major;
    /// 0 leaves a pixel at its tile range's start. Why: a tracker knows where the surface was
    /// from the same pose, and a ray started just before it skips the march through free
    /// space. A surface nearer than the start is missed; a ray that starts behind a surface
    /// (its first known sample is inside) or finds nothing marches again from the range's
    /// start. The buffer is allocated at the first call and kept until
    /// [`Self::clear_starts`].
    pub fn starts_m_mut(&mut self) -> &mut [f32] {
        let n = self.depth_m.len();
        self.starts_m.resize(n, 0.0);
        &mut self.starts_m
    }

    /// Rays march from their tile range's start again (the start buffer is kept).
    pub fn clear_starts(&mut self) {
        self.starts_m.truncate(0);
    }

    /// Depth image, metres (camera z), row-major; 0 = no hit.
    pub fn depth_m(&self) -> &[f32] {
        &self.depth_m
    }

    /// World-frame unit normals, row-major; zero where unknown or not computed
    /// ([`Self::for_tracking`]).
    pub fn normals_W(&self) -> &[[f32; 3]] {
        &self.normals_W
    }

    /// Image width, pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Image height, pixels.
    pub fn height(&self) -> u32 {
        self.height
    }
}

/// Renders `map` seen from `T_W_C` through `intrinsics` into `out`, rows in parallel (each
/// pixel is independent, so the result does not depend on the thread count). Rays start at
/// `min_depth_m`, or at `out`'s start depths when set ([`RaycastImage::starts_m_mut`]), and
/// end at `max_depth_m` (camera z); `truncation_m` must be the μ the map was fused with, as it
/// converts stored SDF to metres.
pub fn raycast(
    map: &VoxelMap,
    intrinsics: &Intrinsics,
    T_W_C: &Pose,
    truncation_m: f32,
    min_depth_m: f32,
    max_depth_m: f32,
    out: &mut RaycastImage,
) -> Result<()> {
    intrinsics.validate()?;
    let n = intrinsics.pixel_count();
    if out.width != intrinsics.width || out.height != intrinsics.height || out.depth_m.len() != n {
        return Err(Error::ImageSize {
            image: "raycast",
            expected: n,
            actual: out.depth_m.len(),
        });
    }
    let t = &T_W_C.translation.vector;
    if !(t.iter().all(|v| v.is_finite()) && T_W_C.rotation.coords.iter().all(|v| v.is_finite())) {
        return Err(Error::NonFinitePose);
    }
    if !(truncation_m.is_finite() && truncation_m > 0.0) {
        return Err(Error::InvalidConfig("raycast.truncation_m"));
    }
    if !(min_depth_m >= 0.0 && max_depth_m > min_depth_m && max_depth_m.is_finite()) {
        return Err(Error::InvalidConfig("raycast.min_depth_m/max_depth_m"));
    }
    bound_ray_ranges(
        map,
        intrinsics,
        T_W_C,
        min_depth_m,
        max_depth_m,
        &mut out.range_m,
    );
    let march = March {
        map,
        intrinsics,
        R_W_C: T_W_C.rotation.to_rotation_matrix().into_inner(),
        origin_W: [t.x, t.y, t.z],
        mu_m: truncation_m,
        trilinear_band: map.voxel_size_m() / truncation_m,
        range_m: &out.range_m,
        tiles_x: tiles_across(intrinsics.width),
        max_depth_m,
    };
    let width = intrinsics.width as usize;
    let wanted = out.wanted;
    let rows = (
        par::Chunks::new(&mut out.depth_m, width),
        par::Chunks::new(&mut out.normals_W, width),
        par::Chunks::new(&mut out.intensity, width),
    );
    let starts_m = &out.starts_m;
    par::for_each_part(rows, 4, &|row, (depth, normals, intensity)| {
        let mut sampler = Sampler::new(map);
        let starts = starts_m.get(row * width..(row + 1) * width);
        let pixels = depth
            .iter_mut()
            .zip(normals.iter_mut())
            .zip(intensity.iter_mut());
        for (col, ((d, n), i)) in pixels.enumerate() {
            let start_m = starts.map_or(0.0, |s| s[col]);
            let hit = march.pixel(&mut sampler, col as f32, row as f32, start_m, wanted);
            (*d, *n, *i) = (hit.depth_m, hit.normal_W, hit.intensity);
        }
    });
    Ok(())
}

/// What a ray computes at its hit besides the depth.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Wanted {
    normal: bool,
    intensity: bool,
}

/// One ray's result.
struct Hit {
    /// Camera z, metres; 0 = no hit.
    depth_m: f32,
    /// Zero when unknown or not wanted.
    normal_W: [f32; 3],
    /// −1 when unknown or not wanted.
    intensity: f32,
}

/// One pixel's ray: its length per unit of camera z, its world direction, and the world point
/// at a ray length.
struct Ray<F> {
    len: f32,
    dir_W: [f32; 3],
    at: F,
}

/// Frame-constant state of the march.
struct March<'a> {
    map: &'a VoxelMap,
    intrinsics: &'a Intrinsics,
    R_W_C: nalgebra::Matrix3<f32>,
    origin_W: [f32; 3],
    mu_m: f32,
    /// Nearest-voxel samples at or below this normalised SDF switch to trilinear: one voxel in
    /// metres, since the nearest voxel can be 0.87 voxel from the point. InfiniTAM uses a fixed
    /// 0.1, which is a fifth of a voxel at a 2-voxel truncation and lets the march overshoot.
    trilinear_band: f32,
    /// Per-tile camera-z interval where rays can meet allocated blocks.
    range_m: &'a [[f32; 2]],
    tiles_x: usize,
    max_depth_m: f32,
}

impl March<'_> {
    /// The first surface along pixel `(u, v)`, marching from camera z `start_m` when it lies
    /// in the tile's range (0: from its start).
    fn pixel(&self, sampler: &mut Sampler, u: f32, v: f32, start_m: f32, wanted: Wanted) -> Hit {
        let ray_C = self.intrinsics.ray_C(u, v);
        let len = ray_C.norm();
        let d = self.R_W_C * (ray_C / len);
        let dir_W = [d.x, d.y, d.z];
        let at = |t: f32| {
            let o = self.origin_W;
            [
                o[0] + dir_W[0] * t,
                o[1] + dir_W[1] * t,
                o[2] + dir_W[2] * t,
            ]
        };
        let tile = (v as usize / TILE_PX as usize) * self.tiles_x + u as usize / TILE_PX as usize;
        // Already clamped to [min_depth_m, max_depth_m]; empty tiles give t > t_far.
        let [near_m, far_m] = self.range_m[tile];
        let t_far = far_m * len;
        let ray = Ray { len, dir_W, at };
        let hinted = (start_m > near_m && start_m < far_m)
            .then(|| self.march(sampler, &ray, start_m * len, t_far, true))
            .flatten();
        let Some(t_hit) = hinted.or_else(|| self.march(sampler, &ray, near_m * len, t_far, false))
        else {
            return Hit {
                depth_m: 0.0,
                normal_W: [0.0; 3],
                intensity: -1.0,
            };
        };
        let p = (ray.at)(t_hit);
        let normal_W = wanted.normal.then(|| sampler.normal(p)).flatten();
        let intensity = wanted.intensity.then(|| sampler.intensity(p)).flatten();
        Hit {
            depth_m: t_hit / len,
            normal_W: normal_W.unwrap_or([0.0; 3]),
            intensity: intensity.unwrap_or(-1.0),
        }
    }

    /// Ray length of the first surface `ray` meets between ray lengths `t` and `t_far`, if any
    /// (and nearer than the depth range's end). With `hinted`, a first known sample inside a
    /// surface ends the march (`None`) instead of being stepped through.
    fn march(
        &self,
        sampler: &mut Sampler,
        ray: &Ray<impl Fn(f32) -> [f32; 3]>,
        mut t: f32,
        t_far: f32,
        hinted: bool,
    ) -> Option<f32> {
        let (len, dir_W, at) = (ray.len, ray.dir_W, &ray.at);
        let voxel_m = self.map.voxel_size_m();
        // Ray length of the last positive sample, reset whenever knowledge is lost.
        let mut last_free: Option<f32> = None;
        let mut known = false;
        while t < t_far {
            let p = at(t);
            let sdf = match sampler.nearest_sdf(p) {
                NearestSample::Unallocated(block) => {
                    last_free = None;
                    t = self.block_exit(block, dir_W, t).max(t + 0.01 * voxel_m);
                    continue;
                }
                NearestSample::Unobserved => {
                    last_free = None;
                    t += voxel_m;
                    continue;
                }
                NearestSample::Sdf(s) if s <= self.trilinear_band => {
                    sampler.trilinear_sdf(p).unwrap_or(s)
                }
                NearestSample::Sdf(s) => s,
            };
            let first_known = !known;
            known = true;
            if sdf > 0.0 {
                last_free = Some(t);
                t += (sdf * self.mu_m).max(voxel_m);
                continue;
            }
            let Some(t_free) = last_free else {
                if hinted && first_known {
                    return None;
                }
                // Inside or behind a surface without having seen its front: keep going.
                t += voxel_m;
                continue;
            };
            let t_hit = self
                .refine(sampler, at, t_free, t)
                .unwrap_or((t + sdf * self.mu_m).max(t_free));
            if t_hit / len > self.max_depth_m {
                break;
            }
            return Some(t_hit);
        }
        None
    }

    /// Zero crossing between a free sample at `t_free` and an occupied one at `t_occupied`:
    /// bisection on trilinear samples until the bracket is at most a quarter voxel (the bracket
    /// can start up to a few voxels wide, where the truncated field is not linear), then linear
    /// interpolation. `None` if a sample on the way is unknown.
    fn refine(
        &self,
        sampler: &mut Sampler,
        at: &impl Fn(f32) -> [f32; 3],
        t_free: f32,
        t_occupied: f32,
    ) -> Option<f32> {
        let (mut t0, mut t1) = (t_free, t_occupied);
        let mut f0 = sampler.trilinear_sdf(at(t0)).filter(|&f| f > 0.0)?;
        let mut f1 = sampler.trilinear_sdf(at(t1)).filter(|&f| f <= 0.0)?;
        let tolerance_m = 0.25 * self.map.voxel_size_m();
        for _ in 0..MAX_BISECTIONS {
            if t1 - t0 <= tolerance_m {
                break;
            }
            let t_mid = 0.5 * (t0 + t1);
            let f = sampler.trilinear_sdf(at(t_mid))?;
            if f > 0.0 {
                (t0, f0) = (t_mid, f);
            } else {
                (t1, f1) = (t_mid, f);
            }
        }
        Some(t0 + (t1 - t0) * f0 / (f0 - f1))
    }

    /// Ray length at which the ray leaves the region whose nearest voxels lie in `block`.
    fn block_exit(&self, block: [i32; 3], dir_W: [f32; 3], t: f32) -> f32 {
        let s = self.map.voxel_size_m();
        let side = BLOCK_SIDE as f32;
        let mut exit = f32::INFINITY;
        for k in 0..3 {
            let lo = (block[k] as f32 * side - 0.5) * s;
            let bound = if dir_W[k] > 0.0 {
                lo + side * s
            } else if dir_W[k] < 0.0 {
                lo
            } else {
                continue;
            };
            exit = exit.min((bound - self.origin_W[k]) / dir_W[k]);
        }
        exit.max(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MapConfig;
    use crate::extract::test_scenes::intrinsics;

    #[test]
    fn empty_map_gives_no_hits_and_bad_input_is_rejected() {
        let map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.01,
            max_blocks: 4,
        })
        .unwrap();
        let k = intrinsics();
        let pose = Pose::identity();
        let mut out = RaycastImage::new(&k);
        out.depth_m[5] = 1.0;
        raycast(&map, &k, &pose, 0.02, 0.2, 3.0, &mut out).unwrap();
        assert!(out.depth_m().iter().all(|&d| d == 0.0));
        assert!(out.normals_W().iter().all(|&n| n == [0.0; 3]));

        let mut small = RaycastImage::new(&Intrinsics { width: 10, ..k });
        assert_eq!(
            raycast(&map, &k, &pose, 0.02, 0.2, 3.0, &mut small),
            Err(Error::ImageSize {
                image: "raycast",
                expected: 320 * 240,
                actual: 10 * 240
            })
        );
        assert_eq!(
            raycast(&map, &k, &pose, 0.0, 0.2, 3.0, &mut out),
            Err(Error::InvalidConfig("raycast.truncation_m"))
        );
        assert_eq!(
            raycast(&map, &k, &pose, 0.02, 3.0, 3.0, &mut out),
            Err(Error::InvalidConfig("raycast.min_depth_m/max_depth_m"))
        );
        let mut nan_pose = pose;
        nan_pose.translation.vector.x = f32::NAN;
        assert_eq!(
            raycast(&map, &k, &nan_pose, 0.02, 0.2, 3.0, &mut out),
            Err(Error::NonFinitePose)
        );
        let bad_k = Intrinsics { fx: -1.0, ..k };
        assert_eq!(
            raycast(&map, &bad_k, &pose, 0.02, 0.2, 3.0, &mut out),
            Err(Error::InvalidIntrinsics)
        );
    }

    #[test]
    fn rays_started_inside_a_surface_march_again_and_depth_only_images_match() {
        use crate::extract::test_scenes::fused_scenes;
        let (scene, map) = &fused_scenes(2)[1];
        let (k, mu_m) = (intrinsics(), 0.04);
        let pose = &scene.poses[3];
        let mut full = RaycastImage::new(&k);
        raycast(map, &k, pose, mu_m, 0.2, 3.0, &mut full).unwrap();
        let hits = full.depth_m().iter().filter(|&&d| d > 0.0).count();
        assert!(hits > 10_000, "{hits}");
        let started = |offset_m: f32| {
            let mut out = RaycastImage::new(&k);
            let starts = out.starts_m_mut();
            for (s, &d) in starts.iter_mut().zip(full.depth_m()) {
                *s = if d > 0.0 { d + offset_m } else { 0.0 };
            }
            raycast(map, &k, pose, mu_m, 0.2, 3.0, &mut out).unwrap();
            out
        };
        // Behind it, inside the surface: rays march again from the range's start and find the
        // full march's hit bit for bit, except where the first voxel known behind the hit is
        // already free (silhouettes, thin parts): 344 of 76,800 pixels here.
        let behind = started(0.75 * mu_m);
        let pixels = behind.depth_m().iter().zip(full.depth_m());
        let same = pixels.filter(|(a, b)| a.to_bits() == b.to_bits()).count();
        assert!(same * 100 > 99 * full.depth_m().len(), "{same}");
        // A depth-only image has the same depths and no normals.
        let mut depth_only = RaycastImage::for_tracking(&k);
        raycast(map, &k, pose, mu_m, 0.2, 3.0, &mut depth_only).unwrap();
        assert_eq!(depth_only.depth_m(), full.depth_m());
        assert!(depth_only.normals_W().iter().all(|&n| n == [0.0; 3]));
        // Cleared starts give the full march's image bit for bit.
        let mut cleared = started(-mu_m);
        assert_ne!(cleared.depth_m(), full.depth_m());
        cleared.clear_starts();
        raycast(map, &k, pose, mu_m, 0.2, 3.0, &mut cleared).unwrap();
        assert_eq!(cleared, full);
    }

    #[cfg(feature = "rayon")]
    #[test]
    fn one_and_two_threads_give_identical_images() {
        use crate::extract::test_scenes::fused_scenes;
        let (scene, map) = &fused_scenes(2)[1];
        let k = intrinsics();
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut out = RaycastImage::new(&k);
            pool.install(|| raycast(map, &k, &scene.poses[3], 0.04, 0.2, 3.0, &mut out))
                .unwrap();
            out
        };
        let (a, b) = (run(1), run(2));
        assert!(a.depth_m().iter().filter(|&&d| d > 0.0).count() > 10_000);
        let bits = |img: &RaycastImage| -> Vec<u32> {
            let d = img.depth_m().iter().map(|v| v.to_bits());
            d.chain(img.normals_W().iter().flatten().map(|v| v.to_bits()))
                .collect()
        };
        assert_eq!(bits(&a), bits(&b));
    }
}
