#![allow(non_snake_case)]
//! Supervoxel quality on the fused analytic room (exact per-voxel labels): boundary-preserving
//! clustering against VCCS at the same R, progressive against a full re-clustering of the final
//! map, and the size spread. Figures are printed with `--nocapture`.

#[path = "common/room.rs"]
mod room;

use svseg_core::config::Config;
use svseg_core::integrate::Integrator;
use svseg_core::labels::ClassMap;
use svseg_core::supervoxel::{ClusterMethod, Supervoxels};
use svseg_core::{Frame, VoxelMap};
use svseg_runtime::sv_metrics::{supervoxel_metrics, SupervoxelMetrics};

const VOXEL_M: f32 = 0.02;

fn config() -> Config {
    let mut c = Config::with_voxel_size(VOXEL_M);
    c.map.max_blocks = 1 << 14;
    c.supervoxel.max_surface_voxels = 1 << 18;
    c.supervoxel.max_working_voxels = 1 << 17;
    c.supervoxel.max_changed_voxels = 1 << 17;
    c.supervoxel.max_supervoxels = 4096;
    c
}

/// Fuses the room stream; with `progressive`, clusters after every frame.
fn fuse(config: &Config, frames: usize, progressive: bool) -> (VoxelMap, Supervoxels) {
    let mut map = VoxelMap::new(&config.map).unwrap();
    let mut integrator = Integrator::new(map.capacity());
    let classes = ClassMap::scannet20();
    let mut sv = Supervoxels::new(&config.supervoxel, map.capacity(), &classes).unwrap();
    for pose in room::trajectory(frames) {
        let (depth, colour) = room::render(&pose);
        let frame = Frame {
            depth: &depth,
            depth_unit_m: 0.001,
            colour: Some(&colour),
            T_W_C: pose,
            intrinsics: room::K,
        };
        integrator
            .integrate_depth(&mut map, &frame, &config.integration)
            .unwrap();
        room::label_map(&mut map);
        if progressive {
            sv.update(&mut map, integrator.touched_blocks());
        }
    }
    (map, sv)
}

/// Clusters the whole map at once with a fresh stage.
fn cluster_all(map: &mut VoxelMap, config: &Config) -> Supervoxels {
    for b in map.blocks_mut() {
        b.voxels.iter_mut().for_each(|v| v.supervoxel = 0);
    }
    let classes = ClassMap::scannet20();
    let mut sv = Supervoxels::new(&config.supervoxel, map.capacity(), &classes).unwrap();
    let all: Vec<u32> = (0..map.block_count() as u32).collect();
    let r = sv.update(map, &all);
    assert_eq!(
        (r.track.deferred, r.cluster.skipped_voxels),
        (0, 0),
        "{r:?}"
    );
    sv
}

fn metrics(map: &VoxelMap) -> SupervoxelMetrics {
    supervoxel_metrics(map, |_, v| v.label)
}

#[test]
fn boundary_preserving_beats_vccs_at_the_same_size() {
    let mut c = config();
    let (mut map, _) = fuse(&c, 5, false);
    cluster_all(&mut map, &c);
    let bp = metrics(&map);
    c.supervoxel.method = ClusterMethod::Vccs;
    cluster_all(&mut map, &c);
    let vccs = metrics(&map);
    eprintln!("BP   {bp:?}\nVCCS {vccs:?}");
    assert!(bp.count > 100 && vccs.count > 50);
    assert!(bp.label_purity >= vccs.label_purity, "purity");
    assert!(
        bp.boundary_recall >= vccs.boundary_recall,
        "boundary recall"
    );
    assert!(
        bp.undersegmentation_error <= vccs.undersegmentation_error,
        "UE"
    );
    assert!(bp.size_cv < 0.6, "size CV {}", bp.size_cv);
}

#[test]
fn progressive_purity_is_within_a_point_of_full_reclustering() {
    let c = config();
    let (mut map, _sv) = fuse(&c, 6, true);
    let progressive = metrics(&map);
    cluster_all(&mut map, &c);
    let full = metrics(&map);
    eprintln!("progressive {progressive:?}\nfull        {full:?}");
    assert!(
        progressive.label_purity >= full.label_purity - 0.01,
        "progressive {} vs full {}",
        progressive.label_purity,
        full.label_purity
    );
    assert!(progressive.size_cv < 0.7, "size CV {}", progressive.size_cv);
}
