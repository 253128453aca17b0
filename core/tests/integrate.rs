#![allow(non_snake_case)]
//! Integration-stage behaviour on analytic frames: allocation-free steady state, capacity
//! policy, empty and invalid frames, and thread-count independence.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use svseg_core::config::Config;
use svseg_core::integrate::Integrator;
use svseg_core::{Error, Frame, Intrinsics, Kernel, VoxelMap};

use svseg_test_support::counting_alloc::{self, CountingAlloc};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;
use counting_alloc::{allocations, serial};

/// Runs `f` on a worker of a counted pool when the core has the rayon feature. Why: a stage
/// called from a thread outside the pool injects each parallel call into the pool's shared
/// queue, whose storage (crossbeam's `Injector`) allocates a new block every 63 injections,
/// wherever the injections of the tests before put that boundary; from a worker the calls go
/// to its own deque, which allocates nothing once warm.
fn on_a_worker<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    #[cfg(feature = "rayon")]
    return counting_alloc::counted_pool(2).install(f);
    #[cfg(not(feature = "rayon"))]
    f()
}

const K: Intrinsics = Intrinsics {
    fx: 290.0,
    fy: 290.0,
    cx: 159.5,
    cy: 119.5,
    width: 320,
    height: 240,
};

/// Depth (mm) of the plane z_W = 0 (a floor) seen from a camera 1.2 m above it, pitched down.
fn floor_depth(T_W_C: &Isometry3<f32>) -> Vec<u16> {
    let mut depth = vec![0u16; K.pixel_count()];
    for v in 0..K.height {
        for u in 0..K.width {
            let ray_W = T_W_C.rotation * K.ray_C(u as f32, v as f32);
            let o = T_W_C.translation.vector;
            if ray_W.z < -1e-6 {
                let s = -o.z / ray_W.z; // ray parameter = camera-frame depth (ray_C.z = 1)
                depth[(v * K.width + u) as usize] = (s * 1000.0).round().min(65535.0) as u16;
            }
        }
    }
    depth
}

fn pose(x: f32, yaw: f32) -> Isometry3<f32> {
    // Camera looks along world -z rotated to pitch 50° down from horizontal, then yawed.
    let look_down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f32::consts::PI - 0.7);
    let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
    Isometry3::from_parts(Translation3::new(x, 0.0, 1.2), yaw * look_down)
}

fn frame<'a>(depth: &'a [u16], colour: &'a [[u8; 3]], T_W_C: Isometry3<f32>) -> Frame<'a> {
    Frame {
        depth,
        depth_unit_m: 0.001,
        colour: Some(colour),
        T_W_C,
        intrinsics: K,
    }
}

#[test]
fn integration_allocates_nothing_after_the_first_frame() {
    let _guard = serial();
    let config = Config::with_voxel_size(0.02);
    let mut map = VoxelMap::new(&config.map).unwrap();
    let mut integrator = Integrator::new(map.capacity()).unwrap();
    let poses: Vec<_> = (0..6)
        .map(|i| pose(0.05 * i as f32, 0.1 * i as f32))
        .collect();
    let depths: Vec<_> = poses.iter().map(floor_depth).collect();
    let colour = vec![[200u8, 100, 50]; K.pixel_count()];
    let (before, after, updates) = on_a_worker(|| {
        // Warm-up: the first frame may grow the workers' deques.
        integrator
            .integrate_depth(
                &mut map,
                &frame(&depths[0], &colour, poses[0]),
                &config.integration,
            )
            .unwrap();
        let before = allocations();
        let mut updates = 0;
        for (d, p) in depths.iter().zip(&poses).skip(1) {
            let r = integrator
                .integrate_depth(&mut map, &frame(d, &colour, *p), &config.integration)
                .unwrap();
            updates += r.voxel_updates;
        }
        (before, allocations(), updates)
    });
    assert!(
        updates > 100_000,
        "frames must do real work: {updates} updates"
    );
    assert_eq!(
        after - before,
        0,
        "integration allocated {} times",
        after - before
    );
}

/// The floor fused at 2 cm from `frames` poses 10 cm apart, coloured (10, 20, 30).
fn fused_floor(frames: usize) -> (Config, VoxelMap) {
    let config = Config::with_voxel_size(0.02);
    let mut map = VoxelMap::new(&config.map).unwrap();
    let mut integrator = Integrator::new(map.capacity()).unwrap();
    let colour = vec![[10u8, 20, 30]; K.pixel_count()];
    for i in 0..frames {
        let p = pose(0.1 * i as f32, 0.0);
        let d = floor_depth(&p);
        integrator
            .integrate_depth(&mut map, &frame(&d, &colour, p), &config.integration)
            .unwrap();
    }
    (config, map)
}

#[test]
fn fused_floor_has_its_zero_crossing_at_z_zero() {
    let _guard = serial();
    let (config, map) = fused_floor(4);
    // Voxels straddling z = 0 near the point the camera looks at: sdf(z) ≈ z / μ along z.
    let mu = config.integration.truncation_m;
    let mut checked = 0;
    for (coord, block) in map.block_coords().iter().zip(map.blocks()) {
        for (i, v) in block.voxels.iter().enumerate() {
            if v.weight < 2 {
                continue;
            }
            let [_, _, z] = svseg_core::Block::local_coords(i);
            let z_m = (coord[2] * 8 + z as i32) as f32 * map.voxel_size_m();
            if z_m.abs() < mu * 0.9 {
                // Projective distance along the camera axis is never shorter than the true
                // distance and, at these viewing angles (under 65° from the normal), at most
                // 1/cos(65°) ≈ 2.4 times it; ±0.1 (8 mm) allows for mm depth quantisation and
                // nearest-pixel projection.
                let expected = z_m / mu;
                let bound_ok = v.sdf().abs() >= 0.8 * expected.abs() - 0.1
                    && v.sdf().abs() <= 2.4 * expected.abs() + 0.1;
                assert!(bound_ok, "z {z_m} m: sdf {} vs true {expected}", v.sdf());
                if z_m.abs() > 0.25 * map.voxel_size_m() {
                    assert_eq!(v.sdf() > 0.0, z_m > 0.0, "sign at z {z_m}: sdf {}", v.sdf());
                }
                checked += 1;
            }
            if z_m.abs() < 0.2 * mu {
                assert_eq!(v.rgb, [10, 20, 30], "colour only averaged near the surface");
            }
        }
    }
    assert!(checked > 1000, "checked {checked} voxels");
}

/// Surface tracking tests a block in full after an edit (`VoxelMap::block_edits`) and waits
/// for integration's drift: integration must not count, a public write must count for the
/// block and for the −x/−y/−z neighbours whose marching cubes reach into it, and for no other.
#[test]
fn integration_is_not_an_edit_and_a_public_write_is_one_of_the_blocks_it_reaches() {
    let _guard = serial();
    let (_, mut map) = fused_floor(2);
    let n = map.block_count() as u32;
    assert!(n > 100, "{n} blocks");
    assert!((0..n).all(|b| map.block_edits(b) == 0));
    // A block with all seven −x/−y/−z neighbours and its +x neighbour present.
    let find = |c: [i32; 3]| map.find_block(c);
    let b = (0..n)
        .find(|&b| {
            let c = map.block_coord(b);
            let minus = (1..8).all(|k: i32| {
                find([c[0] - (k & 1), c[1] - (k >> 1 & 1), c[2] - (k >> 2)]).is_some()
            });
            minus && find([c[0] + 1, c[1], c[2]]).is_some()
        })
        .expect("an inner block");
    let c = map.block_coord(b);
    let mut expected: Vec<u32> = (0..8)
        .map(|k: i32| find([c[0] - (k & 1), c[1] - (k >> 1 & 1), c[2] - (k >> 2)]).unwrap())
        .collect();
    expected.sort_unstable();
    map.block_mut(b).voxels[0].rgb = [1, 2, 3];
    let edited: Vec<u32> = (0..n).filter(|&i| map.block_edits(i) == 1).collect();
    assert_eq!(edited, expected);
    assert!((0..n).all(|i| map.block_edits(i) <= 1));
}

#[test]
fn a_tiny_capacity_refuses_and_counts_new_blocks() {
    let _guard = serial();
    let mut config = Config::with_voxel_size(0.02);
    config.map.max_blocks = 10;
    let mut map = VoxelMap::new(&config.map).unwrap();
    let mut integrator = Integrator::new(map.capacity()).unwrap();
    let colour = vec![[0u8; 3]; K.pixel_count()];
    let mut refused = 0;
    for i in 0..3 {
        let p = pose(0.2 * i as f32, 0.0);
        let d = floor_depth(&p);
        let r = integrator
            .integrate_depth(&mut map, &frame(&d, &colour, p), &config.integration)
            .unwrap();
        assert!(r.touched_blocks <= 10);
        refused += r.refused_blocks;
    }
    assert_eq!(map.block_count(), 10);
    assert!(refused > 100, "refused {refused}");
}

#[test]
fn empty_and_invalid_frames_leave_the_map_unchanged() {
    let _guard = serial();
    let config = Config::with_voxel_size(0.02);
    let mut map = VoxelMap::new(&config.map).unwrap();
    let mut integrator = Integrator::new(map.capacity()).unwrap();
    let colour = vec![[0u8; 3]; K.pixel_count()];
    let p = pose(0.0, 0.0);
    let d = floor_depth(&p);
    integrator
        .integrate_depth(&mut map, &frame(&d, &colour, p), &config.integration)
        .unwrap();
    let hash = map.content_hash();

    let zeros = vec![0u16; K.pixel_count()];
    let r = integrator
        .integrate_depth(&mut map, &frame(&zeros, &colour, p), &config.integration)
        .unwrap();
    assert_eq!(
        (r.valid_pixels, r.touched_blocks, r.voxel_updates),
        (0, 0, 0)
    );

    let short = &d[..100];
    let e = integrator.integrate_depth(&mut map, &frame(short, &colour, p), &config.integration);
    assert!(
        matches!(e, Err(Error::ImageSize { image: "depth", .. })),
        "{e:?}"
    );

    let mut nan_pose = p;
    nan_pose.translation.vector.x = f32::NAN;
    let e =
        integrator.integrate_depth(&mut map, &frame(&d, &colour, nan_pose), &config.integration);
    assert_eq!(e, Err(Error::NonFinitePose));
    assert_eq!(
        map.content_hash(),
        hash,
        "bad frames must not change the map"
    );
}

#[cfg(feature = "rayon")]
#[test]
fn one_and_two_threads_give_bit_identical_maps() {
    let _guard = serial();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let config = Config::with_voxel_size(0.01);
            let mut map = VoxelMap::new(&config.map).unwrap();
            let mut integrator = Integrator::new(map.capacity()).unwrap();
            let colour: Vec<[u8; 3]> = (0..K.pixel_count())
                .map(|i| [(i % 251) as u8, (i % 13) as u8, 7])
                .collect();
            for i in 0..5 {
                let p = pose(0.03 * i as f32, 0.05 * i as f32);
                let d = floor_depth(&p);
                integrator
                    .integrate_depth(&mut map, &frame(&d, &colour, p), &config.integration)
                    .unwrap();
            }
            (map.block_count(), map.content_hash())
        })
    };
    let one = run(1);
    assert!(one.0 > 100);
    assert_eq!(one, run(2));
}

mod labels {
    use super::*;
    use svseg_core::labels::{LabelFuser, LabelFusionMode, LabelImage};

    /// Fuses `n` floor frames with a label image, every frame a keyframe; returns the map, the
    /// fuser and the per-frame vote counts.
    fn fuse_floor(mode: LabelFusionMode, ids: &[u8], n: usize) -> (VoxelMap, Vec<u32>) {
        let mut config = Config::with_voxel_size(0.02);
        config.labels.keyframes.every_n_frames = 1;
        let mut map = VoxelMap::new(&config.map).unwrap();
        let mut integrator = Integrator::new(map.capacity()).unwrap();
        let mut fuser = LabelFuser::new(&config.labels, mode).unwrap();
        let colour = vec![[0u8; 3]; K.pixel_count()];
        let labels = LabelImage {
            ids,
            confidence: None,
        };
        let mut votes = vec![];
        for i in 0..n {
            let p = pose(0.05 * i as f32, 0.1 * i as f32);
            let d = floor_depth(&p);
            let f = frame(&d, &colour, p);
            integrator
                .integrate_depth(&mut map, &f, &config.integration)
                .unwrap();
            let r = fuser
                .fuse_labels(
                    &mut map,
                    &f,
                    Some(&labels),
                    &config.labels,
                    &config.integration,
                )
                .unwrap();
            votes.push(r.votes);
        }
        (map, votes)
    }

    #[test]
    fn every_voted_floor_voxel_carries_the_floor_label() {
        let _guard = serial();
        for mode in [LabelFusionMode::MaxPool, LabelFusionMode::Bayes] {
            let ids = vec![2u8; K.pixel_count()];
            let (map, votes) = fuse_floor(mode, &ids, 3);
            assert!(votes.iter().all(|&v| v > 1000), "{mode:?}: {votes:?}");
            let labelled: Vec<u8> = map
                .blocks()
                .iter()
                .flat_map(|b| b.voxels.iter())
                .filter(|v| v.label != 0)
                .map(|v| v.label)
                .collect();
            assert!(labelled.len() > 1000);
            assert!(labelled.iter().all(|&l| l == 2), "{mode:?}");
            // No voxel keeps the per-frame vote flag.
            let flagged = map
                .blocks()
                .iter()
                .flat_map(|b| b.voxels.iter())
                .filter(|v| v.flags != 0)
                .count();
            assert_eq!(flagged, 0);
        }
    }

    #[test]
    fn unknown_ids_count_as_unlabelled_and_bad_sizes_change_nothing() {
        let _guard = serial();
        let ids = vec![77u8; K.pixel_count()]; // not a ScanNet-20 class
        let (mut map, votes) = fuse_floor(LabelFusionMode::MaxPool, &ids, 2);
        assert_eq!(votes, vec![0, 0]);
        let config = Config::with_voxel_size(0.02);
        let mut fuser = LabelFuser::new(&config.labels, LabelFusionMode::MaxPool).unwrap();
        let p = pose(0.0, 0.0);
        let d = floor_depth(&p);
        let colour = vec![[0u8; 3]; K.pixel_count()];
        let hash = map.content_hash();
        let short = LabelImage {
            ids: &ids[..10],
            confidence: None,
        };
        let e = fuser.fuse_labels(
            &mut map,
            &frame(&d, &colour, p),
            Some(&short),
            &config.labels,
            &config.integration,
        );
        assert!(
            matches!(
                e,
                Err(Error::ImageSize {
                    image: "labels",
                    ..
                })
            ),
            "{e:?}"
        );
        assert_eq!(map.content_hash(), hash);
    }

    #[test]
    fn label_fusion_allocates_nothing_after_the_first_keyframe() {
        let _guard = serial();
        for mode in [LabelFusionMode::MaxPool, LabelFusionMode::Bayes] {
            let mut config = Config::with_voxel_size(0.02);
            config.labels.keyframes.every_n_frames = 1;
            let mut map = VoxelMap::new(&config.map).unwrap();
            let mut integrator = Integrator::new(map.capacity()).unwrap();
            let mut fuser = LabelFuser::new(&config.labels, mode).unwrap();
            let colour = vec![[0u8; 3]; K.pixel_count()];
            let ids: Vec<u8> = (0..K.pixel_count()).map(|i| [1, 2, 5][i % 3]).collect();
            let labels = LabelImage {
                ids: &ids,
                confidence: None,
            };
            let poses: Vec<_> = (0..5).map(|i| pose(0.05 * i as f32, 0.0)).collect();
            let depths: Vec<_> = poses.iter().map(floor_depth).collect();
            let (before, after) = super::on_a_worker(|| {
                let mut before = 0;
                for (i, (d, p)) in depths.iter().zip(&poses).enumerate() {
                    if i == 1 {
                        before = allocations();
                    }
                    let f = frame(d, &colour, *p);
                    integrator
                        .integrate_depth(&mut map, &f, &config.integration)
                        .unwrap();
                    fuser
                        .fuse_labels(
                            &mut map,
                            &f,
                            Some(&labels),
                            &config.labels,
                            &config.integration,
                        )
                        .unwrap();
                }
                (before, allocations())
            });
            assert_eq!(after - before, 0, "{mode:?} allocated");
        }
    }

    #[cfg(feature = "rayon")]
    #[test]
    fn label_fusion_is_identical_for_one_and_two_threads() {
        let _guard = serial();
        let ids: Vec<u8> = (0..K.pixel_count())
            .map(|i| [1, 2, 5, 7][(i / 7) % 4])
            .collect();
        for mode in [LabelFusionMode::MaxPool, LabelFusionMode::Bayes] {
            let run = |threads| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                pool.install(|| fuse_floor(mode, &ids, 4).0.content_hash())
            };
            assert_eq!(run(1), run(2), "{mode:?}");
        }
    }
}

#[test]
fn scalar_and_simd_kernels_give_bit_identical_maps() {
    let _guard = serial();
    let run = |kernel: Kernel| {
        let config = Config::with_voxel_size(0.01);
        let mut map = VoxelMap::new(&config.map).unwrap();
        let mut integrator = Integrator::new(map.capacity()).unwrap();
        integrator.set_kernel(kernel);
        let colour: Vec<[u8; 3]> = (0..K.pixel_count())
            .map(|i| [(i % 251) as u8, (i % 13) as u8, 7])
            .collect();
        let mut updates = 0;
        for i in 0..4 {
            let p = pose(0.04 * i as f32, 0.07 * i as f32);
            let d = floor_depth(&p);
            updates += integrator
                .integrate_depth(&mut map, &frame(&d, &colour, p), &config.integration)
                .unwrap()
                .voxel_updates;
        }
        (updates, map.content_hash())
    };
    let scalar = run(Kernel::scalar());
    assert!(scalar.0 > 100_000);
    for kernel in simd_kernels() {
        assert_eq!(run(kernel), scalar, "{kernel:?}");
    }
}

/// Settings no validation has seen (NaN depth cut-offs; a zero truncation, whose 1/μ is
/// infinite) give every kernel the scalar path's map: the kernels keep exactly the samples the
/// scalar tests keep, NaN included.
#[test]
fn every_kernel_follows_the_scalar_path_on_unvalidated_settings() {
    let _guard = serial();
    let config = Config::with_voxel_size(0.01);
    let base = config.integration.clone();
    let mut variants = [base.clone(), base.clone(), base];
    variants[0].min_depth_m = f32::NAN;
    variants[1].max_depth_m = f32::NAN;
    variants[2].truncation_m = 0.0;
    let colour = vec![[90u8, 120, 30]; K.pixel_count()];
    for integration in &variants {
        let run = |kernel: Kernel| {
            let mut map = VoxelMap::new(&config.map).unwrap();
            let mut integrator = Integrator::new(map.capacity()).unwrap();
            integrator.set_kernel(kernel);
            let mut updates = 0;
            for i in 0..3 {
                let p = pose(0.04 * i as f32, 0.07 * i as f32);
                let d = floor_depth(&p);
                updates += integrator
                    .integrate_depth(&mut map, &frame(&d, &colour, p), integration)
                    .unwrap()
                    .voxel_updates;
            }
            (updates, map.content_hash())
        };
        let scalar = run(Kernel::scalar());
        assert!(scalar.0 > 1000, "{integration:?}: {} updates", scalar.0);
        for kernel in simd_kernels() {
            assert_eq!(run(kernel), scalar, "{kernel:?}, {integration:?}");
        }
    }
}

/// The SIMD kernels this CPU runs (each reported when it is not).
fn simd_kernels() -> Vec<Kernel> {
    let named = [
        ("avx2", Kernel::avx2()),
        ("avx512", Kernel::avx512()),
        ("neon", Kernel::neon()),
    ];
    for (name, _) in named.iter().filter(|(_, k)| k.is_none()) {
        eprintln!("{name} not available on this CPU: not compared");
    }
    named.into_iter().filter_map(|(_, k)| k).collect()
}

#[test]
fn row_masks_kept_by_integration_match_the_voxels() {
    use svseg_core::map::RowMasks;
    let from_voxels = |map: &VoxelMap, b: u32| RowMasks::of(&map.block(b).voxels);
    let kernels = [Kernel::scalar()].into_iter().chain(simd_kernels());
    for kernel in kernels {
        let config = Config::with_voxel_size(0.01);
        let mut map = VoxelMap::new(&config.map).unwrap();
        let mut integrator = Integrator::new(map.capacity()).unwrap();
        integrator.set_kernel(kernel);
        let colour = vec![[90u8, 90, 90]; K.pixel_count()];
        let integrate = |map: &mut VoxelMap, integrator: &mut Integrator, i: usize| {
            let p = pose(0.05 * i as f32, 0.1 * i as f32);
            let d = floor_depth(&p);
            let f = frame(&d, &colour, p);
            integrator
                .integrate_depth(map, &f, &config.integration)
                .unwrap();
        };
        for i in 0..3 {
            integrate(&mut map, &mut integrator, i);
        }
        let blocks = map.block_count() as u32;
        let negative: u32 = (0..blocks)
            .map(|b| {
                map.row_masks(b)
                    .negative
                    .iter()
                    .map(|m| m.count_ones())
                    .sum::<u32>()
            })
            .sum();
        assert!(
            blocks > 100 && negative > 10_000,
            "{blocks} blocks, {negative} negative"
        );
        for b in 0..blocks {
            assert_eq!(
                map.row_masks(b),
                from_voxels(&map, b),
                "{kernel:?} block {b}"
            );
        }
        // A write through the public `&mut` path: the masks follow the voxels, also after the
        // next integration, which updates only some of the block's voxels.
        let b = (0..blocks)
            .find(|&b| map.row_masks(b).negative.iter().any(|&m| m != 0))
            .unwrap();
        for v in map.block_mut(b).voxels.iter_mut().step_by(3) {
            v.tsdf = -v.tsdf;
            v.weight = u8::from(v.weight == 0);
        }
        assert_eq!(map.row_masks(b), from_voxels(&map, b));
        integrate(&mut map, &mut integrator, 3);
        for b in 0..map.block_count() as u32 {
            assert_eq!(
                map.row_masks(b),
                from_voxels(&map, b),
                "{kernel:?} block {b}"
            );
        }
    }
}

/// [`floor_depth`] with ±15 mm of hashed noise and a hole at one pixel in seven, so that the
/// rows of a block see every count of accepted voxels and both signs of the SDF.
fn noisy_floor_depth(T_W_C: &Isometry3<f32>, seed: u32) -> Vec<u16> {
    let mut depth = floor_depth(T_W_C);
    for (i, d) in depth.iter_mut().enumerate() {
        let mut h = (i as u32 ^ seed.wrapping_mul(0x9e37_79b9)).wrapping_mul(0x85eb_ca6b);
        h ^= h >> 13;
        h = h.wrapping_mul(0xc2b2_ae35);
        h ^= h >> 16;
        if h.is_multiple_of(7) {
            *d = 0;
        } else if *d != 0 {
            *d = (*d as i32 + (h >> 8) as i32 % 31 - 15).max(1) as u16;
        }
    }
    depth
}

#[test]
fn scalar_and_simd_kernels_agree_on_every_branch() {
    let _guard = serial();
    let kernels = simd_kernels();
    if kernels.is_empty() {
        return;
    }
    let mut config = Config::with_voxel_size(0.01);
    config.integration.max_weight = 3;
    config.integration.colour_band = 0.3;
    let colour: Vec<[u8; 3]> = (0..K.pixel_count() as u32)
        .map(|i| {
            let h = i.wrapping_mul(0x2545_f491);
            [(h >> 24) as u8, (h >> 16) as u8, (h >> 8) as u8]
        })
        .collect();
    let poses: Vec<_> = (0..7)
        .map(|i| pose(0.02 * i as f32, 0.04 * i as f32))
        .collect();
    let depths: Vec<_> = (0..7)
        .map(|i| noisy_floor_depth(&poses[i], i as u32))
        .collect();
    // Returns the map and, for the frames before the weight cap (every update raises the
    // weight), how many rows had 0..=8 voxels updated and how many row pairs (the AVX-512
    // kernel's unit) 0..=16.
    let run = |kernel: Kernel| {
        let mut map = VoxelMap::new(&config.map).unwrap();
        let mut integrator = Integrator::new(map.capacity()).unwrap();
        integrator.set_kernel(kernel);
        let mut rows_with = [0u32; 9];
        let mut pairs_with = [0u32; 17];
        for (i, (d, p)) in depths.iter().zip(&poses).enumerate() {
            let weights: Vec<u8> = map
                .blocks()
                .iter()
                .flat_map(|b| b.voxels.map(|v| v.weight))
                .collect();
            let mut f = frame(d, &colour, *p);
            f.colour = if i % 3 == 1 { None } else { Some(&colour) };
            integrator
                .integrate_depth(&mut map, &f, &config.integration)
                .unwrap();
            if i < 2 {
                let after = map.blocks().iter().flat_map(|b| b.voxels.map(|v| v.weight));
                let changed: Vec<bool> = after
                    .enumerate()
                    .map(|(j, w)| w != weights.get(j).copied().unwrap_or(0))
                    .collect();
                for row in changed.chunks_exact(8) {
                    rows_with[row.iter().filter(|&&c| c).count()] += 1;
                }
                for pair in changed.chunks_exact(16) {
                    pairs_with[pair.iter().filter(|&&c| c).count()] += 1;
                }
            }
        }
        (map, rows_with, pairs_with)
    };
    let (scalar, rows_with, pairs_with) = run(Kernel::scalar());
    assert!(
        rows_with[1..].iter().all(|&n| n > 0) && pairs_with[1..].iter().all(|&n| n > 0),
        "rows by updated voxel count {rows_with:?}, row pairs {pairs_with:?}"
    );
    let voxels = || scalar.blocks().iter().flat_map(|b| b.voxels.iter());
    let count = |pred: &dyn Fn(&svseg_core::Voxel) -> bool| voxels().filter(|v| pred(v)).count();
    let capped = count(&|v| v.weight == 3);
    let negative = count(&|v| v.weight > 0 && v.tsdf < 0);
    let positive = count(&|v| v.weight > 0 && v.tsdf > 0);
    let out_of_band = count(&|v| v.weight > 0 && v.colour_weight == 0);
    let coloured = count(&|v| v.colour_weight > 0);
    let fewer_colours = count(&|v| v.colour_weight > 0 && v.colour_weight < v.weight);
    let seen = [
        capped,
        negative,
        positive,
        out_of_band,
        coloured,
        fewer_colours,
    ];
    assert!(seen.iter().all(|&n| n > 1000), "branch counts {seen:?}");

    for kernel in kernels {
        let (simd, _, _) = run(kernel);
        assert_eq!(simd.block_coords(), scalar.block_coords(), "{kernel:?}");
        for (b, (s, v)) in scalar.blocks().iter().zip(simd.blocks()).enumerate() {
            if let Some(i) = (0..512).find(|&i| s.voxels[i] != v.voxels[i]) {
                panic!(
                    "{kernel:?} block {b} voxel {i}: scalar {:?}, SIMD {:?}",
                    s.voxels[i], v.voxels[i]
                );
            }
        }
        assert_eq!(simd.content_hash(), scalar.content_hash(), "{kernel:?}");
    }
}
