//! Whole-path tests on the analytic scenes: exact depth images fused by the real integrator,
//! then meshed and raycast, with errors measured against the true surfaces.

use super::marching_cubes::marching_cubes;
use super::raycast::{raycast, RaycastImage};
use super::test_scenes::{
    exact_map, fuse, fused_scenes, intrinsics, render, vertex_error_m, Scene, TRUNCATION_VOX,
};
use crate::camera::Pose;
use crate::map::VoxelMap;
use alloc::vec;
use alloc::vec::Vec;
use nalgebra::Vector3;

/// Every vertex within half a voxel of the true surface, except within one truncation of a
/// sharp edge, where projective fusion's chord bias is allowed up to one voxel (see
/// `test_scenes::TRUNCATION_VOX`).
fn check_fused_scenes(voxel_cm: usize) {
    let voxel_m = voxel_cm as f32 * 0.01;
    let edge_margin_m = TRUNCATION_VOX * voxel_m;
    for (scene, map) in fused_scenes(voxel_cm) {
        let mesh = marching_cubes(map, 1);
        let (faces, edges): (Vec<[f32; 3]>, Vec<[f32; 3]>) = mesh
            .positions
            .iter()
            .partition(|p| !scene.near_edge(Vector3::from(**p), edge_margin_m));
        let error = |points: Vec<[f32; 3]>| vertex_error_m(&points, |p| scene.sdf(p));
        let (n_faces, n_edges) = (faces.len(), edges.len());
        let (face_max_m, face_mean_m) = error(faces);
        let (edge_max_m, edge_mean_m) = error(edges);
        eprintln!(
            "{} @ {voxel_m} m: {} triangles; {n_faces} vertices away from edges: max {:.2} \
             mm, mean {:.3} mm; {n_edges} near edges: max {:.2} mm, mean {:.3} mm",
            scene.name,
            mesh.triangles.len(),
            face_max_m * 1e3,
            face_mean_m * 1e3,
            edge_max_m * 1e3,
            edge_mean_m * 1e3
        );
        assert!(n_faces > 1000, "{}: too few vertices", scene.name);
        assert!(face_max_m < 0.5 * voxel_m, "{}: {face_max_m}", scene.name);
        assert!(edge_max_m < voxel_m, "{}: edge {edge_max_m}", scene.name);
    }
}

#[test]
fn meshes_at_1cm_lie_within_half_a_voxel() {
    check_fused_scenes(1);
}

#[test]
fn meshes_at_2cm_lie_within_half_a_voxel() {
    check_fused_scenes(2);
}

fn percentile(mut v: Vec<f32>, q: f32) -> f32 {
    v.sort_by(f32::total_cmp);
    v.get(((v.len() as f32 - 1.0) * q) as usize)
        .copied()
        .unwrap_or(f32::NAN)
}

/// Error figures of a raycast against the exact render, on pixels that see shape 0.
struct Figures {
    hits: usize,
    missed: usize,
    normals: usize,
    depth_median_m: f32,
    depth_p95_m: f32,
    angle_median_deg: f32,
    angle_p95_deg: f32,
}

/// How the rays of a checked raycast start.
#[derive(Clone, Copy, Debug)]
enum Start {
    /// At each tile's range.
    Range,
    /// One truncation in front of the true surface, as a tracker's hint from the last depth.
    Hinted,
}

fn compare(scene: &Scene, map: &VoxelMap, mu_m: f32, pose: &Pose, start: Start) -> Figures {
    let k = intrinsics();
    let truth = render(scene, &k, pose);
    let mut out = RaycastImage::new(&k);
    if let Start::Hinted = start {
        for (s, &(d_true, _, _)) in out.starts_m_mut().iter_mut().zip(&truth) {
            *s = if d_true > 0.0 { d_true - mu_m } else { 0.0 };
        }
    }
    raycast(map, &k, pose, mu_m, 0.2, 3.0, &mut out).unwrap();
    let (mut depth_err_m, mut angle_deg, mut missed, mut hits) = (vec![], vec![], 0, 0);
    for (i, &(d_true, n_true, shape)) in truth.iter().enumerate() {
        let d = out.depth_m()[i];
        if shape != 0 {
            continue;
        }
        hits += 1;
        if d == 0.0 {
            missed += 1;
            continue;
        }
        depth_err_m.push((d - d_true).abs());
        let n = Vector3::from(out.normals_W()[i]);
        if n != Vector3::zeros() {
            angle_deg.push(n.dot(&n_true).clamp(-1.0, 1.0).acos().to_degrees());
        }
    }
    let f = Figures {
        hits,
        missed,
        normals: angle_deg.len(),
        depth_median_m: percentile(depth_err_m.clone(), 0.5),
        depth_p95_m: percentile(depth_err_m, 0.95),
        angle_median_deg: percentile(angle_deg.clone(), 0.5),
        angle_p95_deg: percentile(angle_deg, 0.95),
    };
    eprintln!(
        "{} ({start:?}): {} object pixels, {} missed; |depth error| median {:.2} mm, p95 {:.2} mm; {} \
         normals, angle median {:.2}°, p95 {:.2}°",
        scene.name,
        f.hits,
        f.missed,
        f.depth_median_m * 1e3,
        f.depth_p95_m * 1e3,
        f.normals,
        f.angle_median_deg,
        f.angle_p95_deg
    );
    assert!(f.hits > 5_000, "{}", scene.name);
    f
}

/// On an exact SDF the raycast itself is checked: sub-millimetre depth and normals within
/// half a degree, at both truncations the code is used with.
#[test]
fn exact_sphere_raycasts_to_exact_depth_and_normals() {
    let scene = &Scene::all()[1];
    let sphere = Scene {
        name: "exact sphere",
        shapes: scene.shapes[..1].to_vec(),
        poses: vec![],
    };
    for (mu_vox, start) in [2.0, 4.0]
        .map(|m| [(m, Start::Range), (m, Start::Hinted)])
        .concat()
    {
        let mu_m = mu_vox * 0.01;
        let map = exact_map(&sphere.shapes[0], 0.01, mu_m, 0.4);
        let f = compare(&sphere, &map, mu_m, &scene.poses[1], start);
        assert!(f.missed * 100 < f.hits, "{} missed", f.missed);
        assert!(f.depth_median_m < 0.0002, "median {}", f.depth_median_m);
        assert!(f.depth_p95_m < 0.0005, "p95 {}", f.depth_p95_m);
        assert!(f.angle_p95_deg < 0.5, "p95 angle {}", f.angle_p95_deg);
    }
}

/// A sphere fused from one view and raycast from that view gives its depth image back.
#[test]
fn single_view_fusion_raycasts_to_its_own_depth() {
    let scene = &Scene::all()[1];
    let one_view = Scene {
        name: "sphere, one view",
        shapes: scene.shapes[..1].to_vec(),
        poses: scene.poses[1..2].to_vec(),
    };
    let map = fuse(&one_view, 0.01);
    for start in [Start::Range, Start::Hinted] {
        let f = compare(
            &one_view,
            &map,
            TRUNCATION_VOX * 0.01,
            &one_view.poses[0],
            start,
        );
        // Near the limb one view leaves the voxels behind the surface unobserved, so ~6 % of
        // pixels miss and ~40 % have no normal; the rest must match closely.
        assert!(f.missed * 10 < f.hits, "{} missed", f.missed);
        assert!(f.normals * 2 > f.hits, "{} normals", f.normals);
        assert!(f.depth_median_m < 0.0005, "median {}", f.depth_median_m);
        assert!(f.angle_median_deg < 1.5, "angle {}", f.angle_median_deg);
    }
}

/// Fused scenes seen from their second fusion pose. Depth is within a fifth of a voxel
/// (median); normals are as good as the fused field allows: within 1° (median) on the plane,
/// but 6-7° on the sphere, whose 13 views meet each point at very different incidence. Each
/// view's projective distance is scaled by about 1/cos θ and stops at its own silhouette,
/// so neighbouring voxels average different mixtures and the gradient bends (one view gives
/// 0.7°, two 1.6°, three 3.4°); the exact-SDF test shows the raycast itself adds < 0.1°.
fn check_fused(voxel_cm: usize) {
    let voxel_m = voxel_cm as f32 * 0.01;
    let views = fused_scenes(voxel_cm)
        .iter()
        .flat_map(|sm| [(sm, Start::Range), (sm, Start::Hinted)]);
    for ((scene, map), start) in views {
        let f = compare(scene, map, TRUNCATION_VOX * voxel_m, &scene.poses[1], start);
        let name = scene.name;
        assert!(
            f.depth_median_m < 0.2 * voxel_m,
            "{name}: {}",
            f.depth_median_m
        );
        if name == "box" {
            // Rays along the box's edges meet the edge bias of the fused field (see the
            // marching-cubes test): about 3 % miss and the p95 error is about 2 voxels.
            assert!(f.missed * 20 < f.hits, "{name}: {} missed", f.missed);
            assert!(
                f.depth_p95_m < 3.0 * voxel_m,
                "{name}: p95 {}",
                f.depth_p95_m
            );
            continue;
        }
        assert!(f.missed * 100 < f.hits, "{name}: {} missed", f.missed);
        assert!(f.depth_p95_m < voxel_m, "{name}: p95 {}", f.depth_p95_m);
        assert!(f.normals * 10 > f.hits * 8, "{name}: {} normals", f.normals);
        let (median_deg, p95_deg) = if name == "plane" {
            (2.0, 5.0)
        } else {
            (8.0, 20.0)
        };
        assert!(
            f.angle_median_deg < median_deg,
            "{name}: {}",
            f.angle_median_deg
        );
        assert!(f.angle_p95_deg < p95_deg, "{name}: p95 {}", f.angle_p95_deg);
    }
}

#[test]
fn raycasts_at_1cm_match_depth_and_normals() {
    check_fused(1);
}

#[test]
fn raycasts_at_2cm_match_depth_and_normals() {
    check_fused(2);
}
