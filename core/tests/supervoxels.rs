#![allow(non_snake_case)]
//! Supervoxel-stage behaviour on a fused analytic room: arena invariants, allocation-free
//! frames and thread-count independence (both clustering methods), id stability away from
//! new data and through re-clustering, and the full-arena policy. Tests share a counting allocator, so they run one at a time (SERIAL).

use svseg_test_support::room;

use nalgebra::Isometry3;
use std::collections::BTreeMap;
use svseg_core::config::Config;
use svseg_core::integrate::Integrator;
use svseg_core::labels::ClassMap;
use svseg_core::supervoxel::{ClusterMethod, SupervoxelReport, Supervoxels};
use svseg_core::{Frame, VoxelMap};

use svseg_test_support::counting_alloc::{self, CountingAlloc};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;
use counting_alloc::{allocations, counted_pool, serial};

/// The paper's clusterer.
const BP: ClusterMethod = ClusterMethod::BoundaryPreserving;

/// Map, integrator and supervoxel stage for the room at 2 cm.
struct Pipeline {
    config: Config,
    method: ClusterMethod,
    map: VoxelMap,
    integrator: Integrator,
    sv: Supervoxels,
}

fn pipeline(method: ClusterMethod, edit: impl FnOnce(&mut Config)) -> Pipeline {
    let mut config = Config::with_voxel_size(0.02);
    config.map.max_blocks = 1 << 14;
    config.supervoxel.max_surface_voxels = 1 << 18;
    config.supervoxel.max_working_voxels = 1 << 17;
    config.supervoxel.max_changed_voxels = 1 << 17;
    config.supervoxel.max_supervoxels = 4096;
    edit(&mut config);
    let map = VoxelMap::new(&config.map).unwrap();
    let integrator = Integrator::new(map.capacity()).unwrap();
    let classes = ClassMap::scannet20();
    let sv = Supervoxels::new(&config.supervoxel, method, map.capacity(), &classes).unwrap();
    Pipeline {
        config,
        method,
        map,
        integrator,
        sv,
    }
}

impl Pipeline {
    /// Integrates one rendered frame, labels the map exactly, and updates the supervoxels.
    fn step(
        &mut self,
        image: &(Vec<u16>, Vec<[u8; 3]>),
        T_W_C: Isometry3<f32>,
    ) -> SupervoxelReport {
        let frame = Frame {
            depth: &image.0,
            depth_unit_m: 0.001,
            colour: Some(&image.1),
            T_W_C,
            intrinsics: room::K,
        };
        self.integrator
            .integrate_depth(&mut self.map, &frame, &self.config.integration)
            .unwrap();
        self.sv
            .update(&mut self.map, self.integrator.touched_blocks())
    }

    /// Supervoxels 26-adjacent to the members `m` of slot `s`.
    fn adjacent(&self, s: u32, m: &[[i32; 3]]) -> std::collections::BTreeSet<u32> {
        let mut out = std::collections::BTreeSet::new();
        for v in m {
            for d in 0..27 {
                let w = [v[0] + d % 3 - 1, v[1] + (d / 3) % 3 - 1, v[2] + d / 9 - 1];
                let on_surface = self.sv.surface().slot_of(&self.map, w).is_some();
                match self.map.voxel(w) {
                    Some(x) if on_surface && x.supervoxel != 0 && x.supervoxel != s + 1 => {
                        out.insert(x.supervoxel - 1);
                    }
                    _ => {}
                }
            }
        }
        out
    }

    /// slot → sorted member voxel indices.
    fn memberships(&self) -> BTreeMap<u32, Vec<[i32; 3]>> {
        let arena = self.sv.arena();
        arena
            .live_slots()
            .map(|s| {
                let mut m: Vec<_> = self.sv.members(s).collect();
                m.sort();
                (s, m)
            })
            .collect()
    }
}

/// Depth (mm) and colour of one rendered frame.
type Image = (Vec<u16>, Vec<[u8; 3]>);
/// One arena slot's fingerprint: slot, count, generation, centroid bits, neighbours.
type SlotPrint = (u32, u32, u32, [u32; 3], Vec<u32>);

fn frames(n: usize) -> Vec<(Isometry3<f32>, Image)> {
    room::trajectory(n)
        .into_iter()
        .map(|p| (p, room::render(&p)))
        .collect()
}

#[test]
fn arena_matches_the_voxels_after_a_stream() {
    let _guard = serial();
    let reclustered = RECLUSTER.map(check_arena_after_a_stream);
    // The thickness test keeps some changed supervoxels that the ungated setting dissolves.
    assert!(reclustered[2] < reclustered[1], "{reclustered:?}");
}

/// Re-clustering settings the stage invariants are checked under, as (changes per member,
/// thickness m): off; every changed supervoxel at the default changes per member, thick or
/// not (these streams' supervoxels are mostly flat, so the defaults dissolve none here and the
/// dissolve path needs its own run); and thick ones only, with a threshold these streams pass
/// for some supervoxels. Both count changes per member alike, so only the gate differs.
const RECLUSTER: [(f32, f32); 3] = [(0.0, 0.0), (0.25, 0.0), (0.25, GATE_M)];
const GATE_M: f32 = 0.005;

fn recluster(c: &mut Config, (changes, thickness_m): (f32, f32)) {
    c.supervoxel.recluster_changes = changes;
    c.supervoxel.recluster_thickness_m = thickness_m;
}

/// The method and re-clustering settings the allocation and thread tests run: every setting
/// with boundary-preserving clustering, and VCCS with and without re-clustering.
fn methods() -> impl Iterator<Item = (ClusterMethod, (f32, f32))> {
    let vccs = [(0.0, 0.0), (0.25, 0.0)].map(|s| (ClusterMethod::Vccs, s));
    RECLUSTER
        .map(|s| (ClusterMethod::BoundaryPreserving, s))
        .into_iter()
        .chain(vccs)
}

/// The arena invariants after 5 frames with re-clustering `settings`; returns the voxels
/// re-clustered.
fn check_arena_after_a_stream(settings: (f32, f32)) -> u32 {
    let mut p = pipeline(BP, |c| recluster(c, settings));
    let mut reports = Vec::new();
    for (pose, image) in frames(5) {
        reports.push(p.step(&image, pose));
    }
    assert!(reports
        .iter()
        .all(|r| r.track.deferred == 0 && r.cluster.refused_clusters == 0));
    let reclustered: u32 = reports.iter().map(|r| r.cluster.reclustered).sum();
    assert_eq!(
        reclustered > 0,
        settings.0 > 0.0,
        "{reclustered} re-clustered with {settings:?}"
    );
    let arena = p.sv.arena();
    let members = p.memberships();
    assert!(members.len() > 20, "{} supervoxels", members.len());
    let (mut total, mut exact) = (0, 0);
    for (&s, m) in &members {
        assert_eq!(m.len() as u32, arena.count(s), "slot {s}");
        for v in m {
            assert_eq!(p.map.voxel(*v).unwrap().supervoxel, s + 1);
        }
        let k = arena.neighbour_count(s);
        let adjacent = p.adjacent(s, m);
        if k == 0 {
            assert!(
                adjacent.is_empty(),
                "slot {s} has no neighbour but touches {adjacent:?}"
            );
        }
        if k == adjacent.len().min(arena.k())
            && arena.neighbours(s)[..k]
                .iter()
                .all(|t| adjacent.contains(t))
        {
            exact += 1;
        }
        for (i, &t) in arena.neighbours(s).iter().enumerate() {
            if i < k {
                assert!(arena.is_live(t) && t != s, "slot {s} neighbour {t}");
            } else {
                assert_eq!(t, s, "padding repeats self");
            }
        }
        total += m.len();
    }
    assert_eq!(
        total,
        p.sv.surface().len(),
        "every surface voxel is in one supervoxel"
    );
    // Arrays away from re-clustered regions are refreshed incrementally (assign.rs), so a few
    // may list a former neighbour; the rest hold exactly the nearest adjacent supervoxels.
    let share = exact as f64 / members.len() as f64;
    eprintln!(
        "neighbour arrays exact: {exact} of {} ({share:.3})",
        members.len()
    );
    assert!(share > 0.9, "only {share:.3} of neighbour arrays are exact");
    reclustered
}

#[test]
fn frames_after_warm_up_allocate_nothing() {
    let _guard = serial();
    let stream = frames(5);
    // With and without re-clustering of changed supervoxels, for both methods.
    for (method, settings) in methods() {
        // In a pool: calls from outside one go through rayon's global injector queue, which
        // allocates a block every 63 jobs.
        let (working, reclustered, before, after) = counted_pool(2).install(|| {
            let mut p = pipeline(method, |c| recluster(c, settings));
            p.step(&stream[0].1, stream[0].0);
            let before = allocations();
            let (mut working, mut reclustered) = (0, 0);
            for (pose, image) in &stream[1..] {
                let r = p.step(image, *pose).cluster;
                (working, reclustered) = (working + r.working_voxels, reclustered + r.reclustered);
            }
            (working, reclustered, before, allocations())
        });
        assert!(
            working > 10_000,
            "frames must re-cluster something: {working}"
        );
        assert_eq!(
            reclustered > 0,
            settings.0 > 0.0,
            "{reclustered} re-clustered with {method:?} {settings:?}"
        );
        assert_eq!(
            after - before,
            0,
            "{} allocations in 4 frames ({method:?}, re-clustering {settings:?})",
            after - before
        );
    }
}

/// Fingerprint of the map (incl. `Voxel::supervoxel`) and of every arena slot.
fn fingerprint(p: &Pipeline) -> (u64, Vec<SlotPrint>) {
    let arena = p.sv.arena();
    let slots = arena
        .live_slots()
        .map(|s| {
            let c = arena.centroid_m(s).map(f32::to_bits);
            (
                s,
                arena.count(s),
                arena.generation(s),
                c,
                arena.neighbours(s).to_vec(),
            )
        })
        .collect();
    (p.map.content_hash(), slots)
}

#[test]
fn two_runs_give_identical_supervoxels() {
    let _guard = serial();
    let stream = frames(3);
    let run = || {
        let mut p = pipeline(BP, |_| {});
        for (pose, image) in &stream {
            p.step(image, *pose);
        }
        fingerprint(&p)
    };
    let (a, b) = (run(), run());
    assert!(a.1.len() > 20);
    assert_eq!(a, b);
}

#[cfg(feature = "rayon")]
#[test]
fn one_and_two_threads_give_identical_supervoxels() {
    let _guard = serial();
    let stream = frames(4);
    // `None`: the default settings.
    let run = |threads: usize, method: ClusterMethod, settings: Option<(f32, f32)>| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut p = pipeline(method, |c| {
                if let Some(settings) = settings {
                    recluster(c, settings)
                }
            });
            for (pose, image) in &stream {
                p.step(image, *pose);
            }
            fingerprint(&p)
        })
    };
    let defaults = [ClusterMethod::BoundaryPreserving, ClusterMethod::Vccs].map(|m| (m, None));
    let cases = defaults
        .into_iter()
        .chain(methods().map(|(m, s)| (m, Some(s))));
    for (method, settings) in cases {
        let (one, two) = (run(1, method, settings), run(2, method, settings));
        assert!(one.1.len() > 20);
        assert_eq!(one, two, "{method:?}, re-clustering {settings:?}");
    }
}

#[test]
fn a_frame_seeing_one_corner_leaves_far_supervoxels_alone() {
    let _guard = serial();
    let mut p = pipeline(BP, |_| {});
    for (pose, image) in frames(5) {
        p.step(&image, pose);
    }
    let before = p.memberships();
    let centroids: BTreeMap<u32, [f32; 3]> = before
        .keys()
        .map(|&s| (s, p.sv.arena().centroid_m(s)))
        .collect();
    // A close look at the cylinder in the corner x ≈ 2, y ≈ 0.7 from a new viewpoint.
    let pose = room::look_at([2.3, 1.5, 1.1], [2.0, 0.6, 0.3]);
    let report = p.step(&room::render(&pose), pose);
    assert!(report.track.changed > 100, "{report:?}");
    let after = p.memberships();
    let dirty: std::collections::BTreeSet<u32> = p.sv.dirty().iter().copied().collect();
    let (mut far, mut kept) = (0, 0);
    for (s, m) in &before {
        let c = centroids[s];
        if !dirty.contains(s) {
            assert_eq!(after.get(s), Some(m), "slot {s} not dirty but changed");
        }
        if ((c[0] - 2.0).powi(2) + (c[1] - 0.7).powi(2)).sqrt() > 1.5 {
            far += 1;
            kept += usize::from(after.get(s) == Some(m));
        }
    }
    eprintln!(
        "far supervoxels: {far}, unchanged: {kept}, dirty: {}",
        dirty.len()
    );
    assert!(far > 100, "{far} far supervoxels");
    assert_eq!(kept, far, "far supervoxels must keep id and members");
}

/// With changed supervoxels re-clustered often (0.02 changes per member, no thickness gate),
/// a dissolved supervoxel formed again from most of its members keeps its id: slot and
/// generation. Every slot whose generation survives a frame holds more than half of its
/// members from before that frame that are still on the surface; those that also lost some
/// of them can only be kept ids (anchors and refreshed supervoxels lose none), and there are
/// some.
#[test]
fn re_clustered_supervoxels_keep_their_id_where_most_members_stay_together() {
    let _guard = serial();
    let mut p = pipeline(BP, |c| recluster(c, (0.02, 0.0)));
    let (mut dissolved, mut kept, mut reformed) = (0, 0, 0);
    for (pose, image) in frames(8) {
        let before = p.memberships();
        let generations: BTreeMap<u32, u32> = before
            .keys()
            .map(|&s| (s, p.sv.arena().generation(s)))
            .collect();
        let r = p.step(&image, pose).cluster;
        (dissolved, kept) = (dissolved + r.reclustered_supervoxels, kept + r.kept_ids);
        let after = p.memberships();
        let mut lost_some = 0;
        for (s, old) in &before {
            let Some(new) = after.get(s) else { continue };
            if p.sv.arena().generation(*s) != generations[s] {
                continue;
            }
            let still: Vec<_> = old
                .iter()
                .filter(|&&w| p.sv.surface().slot_of(&p.map, w).is_some())
                .collect();
            let stayed = still
                .iter()
                .filter(|w| new.binary_search(w).is_ok())
                .count();
            assert!(
                2 * stayed > still.len(),
                "slot {s}: {stayed} of {}",
                still.len()
            );
            lost_some += usize::from(stayed < still.len());
        }
        assert!(lost_some <= r.kept_ids as usize, "{lost_some} vs {r:?}");
        reformed += lost_some;
    }
    eprintln!("dissolved {dissolved}, ids kept {kept}, of them with members lost {reformed}");
    assert!(dissolved > 50, "{dissolved} dissolved");
    // 70 of 169 when last measured (none before dissolved supervoxels could keep their ids).
    assert!(
        4 * kept > dissolved && reformed > 0,
        "{kept} of {dissolved} ids kept"
    );
}

#[test]
fn a_full_arena_refuses_clusters_and_keeps_running() {
    let _guard = serial();
    let mut p = pipeline(BP, |c| c.supervoxel.max_supervoxels = 8);
    let mut refused = 0;
    for (pose, image) in frames(3) {
        refused += p.step(&image, pose).cluster.refused_clusters;
    }
    let arena = p.sv.arena();
    assert!(refused > 0);
    assert_eq!(arena.live_count(), 8);
    let members: usize = p.memberships().values().map(Vec::len).sum();
    let (mut assigned, mut unassigned) = (0, 0);
    for b in p.map.blocks() {
        for v in &b.voxels {
            match v.supervoxel {
                0 => {}
                s => {
                    assert!(arena.is_live(s - 1), "voxel points to free slot {}", s - 1);
                    assigned += 1;
                }
            }
        }
    }
    for (c, b) in p.map.block_coords().iter().zip(p.map.blocks()) {
        for (i, v) in b.voxels.iter().enumerate() {
            let [x, y, z] = svseg_core::Block::local_coords(i);
            let w = [
                c[0] * 8 + x as i32,
                c[1] * 8 + y as i32,
                c[2] * 8 + z as i32,
            ];
            if v.supervoxel == 0 && p.sv.surface().slot_of(&p.map, w).is_some() {
                unassigned += 1;
            }
        }
    }
    assert_eq!(assigned, members);
    assert!(
        unassigned > 1000,
        "refused clusters leave voxels unassigned: {unassigned}"
    );
}

/// The nominal size progressive clustering aims at follows the map as it grows (`cells.rs`):
/// the first frame sees only a 40×30-pixel window (3 surface voxels), so its full clustering
/// fixes a size far from the room's; the next frame clusters in full again instead of asking
/// for one supervoxel per voxel (which filled the arena), and after the stream the size is
/// within 5 % of the voxels per supervoxel that a full clustering of the final map asks for.
#[test]
fn the_nominal_size_follows_the_map() {
    let _guard = serial();
    let mut p = pipeline(BP, |_| {});
    let mut first = None;
    for (i, (pose, mut image)) in frames(8).into_iter().enumerate() {
        if i == 0 {
            let w = room::K.width as usize;
            for (j, d) in image.0.iter_mut().enumerate() {
                let (x, y) = (j % w, j / w);
                if x.abs_diff(w / 2) > 20 || y.abs_diff(room::K.height as usize / 2) > 15 {
                    *d = 0;
                }
            }
        }
        let r = p.step(&image, pose);
        assert_eq!(r.cluster.refused_clusters, 0, "frame {i}: {:?}", r.cluster);
        first = first.or(p.sv.nominal_size_voxels());
    }
    let (first, now) = (first.unwrap(), p.sv.nominal_size_voxels().unwrap());
    for b in p.map.blocks_mut() {
        b.voxels.iter_mut().for_each(|v| v.supervoxel = 0);
    }
    let mut full = Supervoxels::new(
        &p.config.supervoxel,
        p.method,
        p.map.capacity(),
        &ClassMap::scannet20(),
    )
    .unwrap();
    let all: Vec<u32> = (0..p.map.block_count() as u32).collect();
    let r = full.update(&mut p.map, &all).cluster;
    let full_size = r.working_voxels as f32 / r.target_clusters as f32;
    eprintln!("nominal size: first frame {first:.1}, now {now:.1}, full clustering {full_size:.1}");
    assert!(
        (first / full_size - 1.0).abs() > 0.2,
        "first frame {first} vs full {full_size}"
    );
    assert!(
        (now / full_size - 1.0).abs() < 0.05,
        "now {now} vs full {full_size}"
    );
}

#[test]
fn bad_re_clustering_settings_are_refused() {
    for (changes, budget, thickness_m) in [
        (f32::NAN, 2.0, 0.02),
        (-1.0, 2.0, 0.02),
        (0.5, f32::INFINITY, 0.02),
        (0.5, 2.0, -0.01),
        (0.5, 2.0, f32::NAN),
    ] {
        let mut config = Config::with_voxel_size(0.02);
        config.supervoxel.recluster_changes = changes;
        config.supervoxel.recluster_budget = budget;
        config.supervoxel.recluster_thickness_m = thickness_m;
        let r = Supervoxels::new(&config.supervoxel, BP, 16, &ClassMap::scannet20());
        assert!(
            matches!(
                r,
                Err(svseg_core::Error::InvalidConfig(
                    "supervoxel.recluster_changes/recluster_budget/recluster_thickness_m"
                ))
            ),
            "{changes} {budget} {thickness_m}"
        );
    }
}
