//! Stages 3-4: surface tracking and progressive supervoxel clustering (algorithms.md §1).
//!
//! [`Supervoxels::update`] runs, per frame, [`track`] (on-surface test and change detection over
//! the blocks the frame touched) and then [`cluster`] (cluster the new voxels against the old
//! supervoxels they touch, refresh those whose members moved, keep ids, update the
//! [`SupervoxelArena`]). Every buffer is sized at
//! construction from [`SupervoxelConfig`]; a frame never allocates.

pub mod arena;
mod assign;
mod bp;
mod cells;
pub mod cluster;
mod config;
mod count;
mod exchange;
mod graph;
mod nominal;
mod record;
mod scan;
mod stats;
mod surface;
pub mod track;
mod vccs;

pub use arena::SupervoxelArena;
pub use cluster::ClusterReport;
pub use config::{
    ClusterMethod, SupervoxelConfig, MAX_SUPERVOXEL_SIZE_M, SUPERVOXEL_SIZE_RANGE_VOXELS,
};
pub use surface::SurfaceSet;
pub use track::TrackReport;

use crate::error::Result;
use crate::labels::ClassMap;
use crate::map::VoxelMap;

/// Stage state: the tracked surface, the per-frame scratch and the arena.
pub struct Supervoxels {
    config: SupervoxelConfig,
    classes: ClassMap,
    surface: SurfaceSet,
    tracker: track::SurfaceTracker,
    clusterer: cluster::Clusterer,
    arena: SupervoxelArena,
}

/// What one [`Supervoxels::update`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SupervoxelReport {
    /// Surface tracking.
    pub track: TrackReport,
    /// Clustering.
    pub cluster: ClusterReport,
}

impl Supervoxels {
    /// Allocates every buffer for clustering by `method` (the engine takes it from its mode,
    /// [`crate::Mode::cluster_method`]) on a map of `map_capacity_blocks` blocks. Histograms
    /// count the classes of `classes`.
    pub fn new(
        config: &SupervoxelConfig,
        method: ClusterMethod,
        map_capacity_blocks: usize,
        classes: &ClassMap,
    ) -> Result<Self> {
        config.validate()?;
        let surface = SurfaceSet::new(config.max_surface_voxels as usize, map_capacity_blocks)?;
        Ok(Supervoxels {
            tracker: track::SurfaceTracker::new(config, map_capacity_blocks)?,
            clusterer: cluster::Clusterer::new(config, method)?,
            arena: SupervoxelArena::new(
                config.max_supervoxels as usize,
                config.k_neighbours,
                classes.len(),
                config.max_surface_voxels as usize,
            )?,
            surface,
            classes: classes.clone(),
            config: config.clone(),
        })
    }

    /// Bytes [`Supervoxels::new`] allocates for `config`, a map of `map_capacity_blocks`
    /// blocks and `classes` classes.
    pub fn memory_bytes(
        config: &SupervoxelConfig,
        map_capacity_blocks: usize,
        classes: usize,
    ) -> usize {
        let surface = config.max_surface_voxels as usize;
        SurfaceSet::memory_bytes(surface, map_capacity_blocks)
            + track::SurfaceTracker::memory_bytes(config, map_capacity_blocks)
            + cluster::Clusterer::memory_bytes(config)
            + SupervoxelArena::memory_bytes(
                config.max_supervoxels as usize,
                config.k_neighbours,
                classes,
                surface,
            )
    }

    /// Tracks the surface over `touched_blocks` (e.g. `Integrator::touched_blocks()`) and
    /// re-clusters what changed. Writes `Voxel::supervoxel` (slot + 1, 0 = none). Runs on a
    /// worker of the caller's rayon pool, or of the global one (`par::on_worker`).
    pub fn update(&mut self, map: &mut VoxelMap, touched_blocks: &[u32]) -> SupervoxelReport {
        crate::par::on_worker(|| {
            let track =
                self.tracker
                    .track_surface(map, touched_blocks, &mut self.surface, &self.config);
            let cluster = self.clusterer.cluster(
                map,
                self.tracker.changes(),
                &mut self.surface,
                &mut self.arena,
                &self.classes,
                &self.config,
            );
            SupervoxelReport { track, cluster }
        })
    }

    /// The supervoxels.
    pub fn arena(&self) -> &SupervoxelArena {
        &self.arena
    }

    /// The nominal supervoxel size in voxels that progressive clustering aims at: the voxels
    /// per supervoxel of a full clustering of the map as it is now, estimated from the R-cells
    /// its clustered voxels occupy (`cells.rs`); `None` before the first clustering.
    pub fn nominal_size_voxels(&self) -> Option<f32> {
        self.clusterer.nominal_size_voxels()
    }

    /// The classes the histograms count.
    pub fn classes(&self) -> &ClassMap {
        &self.classes
    }

    /// The tracked surface voxels.
    pub fn surface(&self) -> &SurfaceSet {
        &self.surface
    }

    /// Slots whose members, statistics or neighbour arrays changed in the last update, each
    /// once, for the feature and SVConv stages.
    pub fn dirty(&self) -> &[u32] {
        self.clusterer.dirty()
    }

    /// The last frame's recorded changes (surface slot and kind), in block-scan order.
    pub fn changes(&self) -> &[track::Change] {
        self.tracker.changes()
    }

    /// World voxel indices of the members of supervoxel `slot` (empty for a free slot).
    pub fn members(&self, slot: u32) -> impl Iterator<Item = crate::map::VoxelIndex> + '_ {
        self.arena
            .members(slot)
            .map(|s| self.surface.voxel_index(s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MapConfig;
    use crate::map::{Block, TSDF_SCALE};
    use alloc::collections::BTreeMap;
    use alloc::vec::Vec;

    /// The paper's clusterer.
    const BP: ClusterMethod = ClusterMethod::BoundaryPreserving;

    /// 8×8 blocks of 2 cm voxels holding the plane z = 3.5 voxels, RGB 100.
    fn plane_map() -> VoxelMap {
        surface_map(|_| 3.5)
    }

    /// 8×8 blocks of 2 cm voxels holding the surface z = `height(x)` voxels, RGB 100 (TSDF
    /// measured along z, so only a plane's is a true distance; enough for the zero crossing).
    fn surface_map(height: impl Fn(i32) -> f32) -> VoxelMap {
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.02,
            max_blocks: 64,
        })
        .unwrap();
        for x in 0..8 {
            for y in 0..8 {
                map.find_or_allocate([x, y, 0]);
            }
        }
        for (c, b) in map.block_coords().to_vec().iter().zip(map.blocks_mut()) {
            for (i, v) in b.voxels.iter_mut().enumerate() {
                let [x, _, z] = Block::local_coords(i);
                let h = height(c[0] * 8 + x as i32);
                v.weight = 1;
                v.tsdf = libm::roundf((z as f32 - h) / 4.0 * TSDF_SCALE) as i16;
                v.rgb = [100, 100, 100];
            }
        }
        map
    }

    /// A stage for `map` with `config`, and every block of the map (a full update's list).
    fn stage_over(map: &VoxelMap, config: &SupervoxelConfig) -> (Supervoxels, Vec<u32>) {
        let sv = Supervoxels::new(config, BP, map.capacity(), &ClassMap::scannet20()).unwrap();
        (sv, (0..map.block_count() as u32).collect())
    }

    /// The R-cell table against a count over the map: voxels with a supervoxel per cell, cells
    /// of at least VCCS's min_points of them, and the arena's member total.
    fn check_occupancy(sv: &Supervoxels, map: &VoxelMap) {
        let (r_m, v_m) = (sv.config.supervoxel_size_m, map.voxel_size_m());
        let mut per_cell: BTreeMap<u64, usize> = BTreeMap::new();
        for (c, b) in map.block_coords().iter().zip(map.blocks()) {
            for (i, v) in b.voxels.iter().enumerate() {
                if v.supervoxel != 0 {
                    let [x, y, z] = Block::local_coords(i);
                    let w = [
                        c[0] * 8 + x as i32,
                        c[1] * 8 + y as i32,
                        c[2] * 8 + z as i32,
                    ];
                    *per_cell
                        .entry(cells::cell_key(w.map(|k| k as f32 * v_m), 1.0 / r_m))
                        .or_default() += 1;
                }
            }
        }
        let min_points = vccs::min_points(r_m, v_m).max(1);
        let counted = per_cell.values().filter(|&&n| n >= min_points).count();
        let voxels: usize = per_cell.values().sum();
        let members: u32 = sv.arena.live_slots().map(|s| sv.arena.count(s)).sum();
        let table = &sv.clusterer.occupancy;
        assert_eq!((table.counted(), table.voxels()), (counted, voxels));
        assert_eq!(members as usize, voxels);
        assert!(counted >= 16, "{counted} cells");
    }

    /// A first clustering over too few cells to fix the nominal size (2×2 blocks, 4 cells),
    /// then calls of one block each, all smaller than it: the calls are full clusterings only
    /// until the map counts 16 cells, then progressive (re-clustering, which only progressive
    /// calls do, dissolves a recoloured supervoxel). The nominal size then is within 5 % of
    /// the voxels per supervoxel a full clustering of the plane asks for.
    #[test]
    fn a_small_first_view_gives_way_to_a_later_nominal() {
        let mut map = plane_map();
        let config = SupervoxelConfig {
            recluster_changes: 0.5,
            recluster_thickness_m: 0.0,
            ..SupervoxelConfig::default()
        };
        let mut sv = Supervoxels::new(&config, BP, map.capacity(), &ClassMap::scannet20()).unwrap();
        let first = sv.update(&mut map, &[0, 1, 8, 9]).cluster;
        assert!(first.working_voxels > 64, "{first:?}");
        for b in (0..64).filter(|b| ![0, 1, 8, 9].contains(b)) {
            let r = sv.update(&mut map, &[b]).cluster;
            assert!(r.working_voxels < first.working_voxels, "{r:?}");
        }
        check_occupancy(&sv, &map);
        for b in map.blocks_mut() {
            b.voxels.iter_mut().for_each(|v| v.rgb = [200, 60, 100]);
        }
        let all: Vec<u32> = (0..map.block_count() as u32).collect();
        let r = sv.update(&mut map, &all).cluster;
        assert!(r.reclustered_supervoxels >= 1, "{r:?}");
        check_occupancy(&sv, &map);
        map.blocks_mut()
            .iter_mut()
            .for_each(|b| b.voxels.iter_mut().for_each(|v| v.supervoxel = 0));
        let (mut full, _) = stage_over(&map, &config);
        let f = full.update(&mut map, &all).cluster;
        let (nominal, full_size) = (
            sv.nominal_size_voxels().unwrap(),
            f.working_voxels as f32 / f.target_clusters as f32,
        );
        assert!(
            (nominal / full_size - 1.0).abs() < 0.05,
            "{nominal} vs {full_size}"
        );
    }

    #[test]
    fn the_cell_table_follows_members_through_moves_removals_and_re_clustering() {
        let mut map = plane_map();
        let config = SupervoxelConfig {
            recluster_changes: 0.5,
            recluster_thickness_m: 0.0,
            ..SupervoxelConfig::default()
        };
        let (mut sv, all) = stage_over(&map, &config);
        let r = sv.update(&mut map, &all);
        assert!(r.cluster.clusters > 16, "{:?}", r.cluster);
        check_occupancy(&sv, &map);
        // Recolour the half x < 32 (every member there changes colour) and unobserve a strip
        // at y = 20 (its voxels leave the surface).
        for (c, b) in map.block_coords().to_vec().iter().zip(map.blocks_mut()) {
            for (i, v) in b.voxels.iter_mut().enumerate() {
                let [x, y, _] = Block::local_coords(i);
                let (x, y) = (c[0] * 8 + x as i32, c[1] * 8 + y as i32);
                if x < 32 {
                    v.rgb = [200, 60, 100];
                }
                if y == 20 {
                    v.weight = 0;
                }
            }
        }
        let before = sv.surface().len();
        let r = sv.update(&mut map, &all);
        assert!(r.track.colour_moved > 500, "{:?}", r.track);
        // A strip of 64 voxels, and the cubes just below it in y, left the surface.
        assert!(
            before - sv.surface().len() >= 64,
            "{before} → {}",
            sv.surface().len()
        );
        // The budget, 2 × (0 new voxels + s_nom), lets one supervoxel of ≈ 140 dissolve.
        assert!(r.cluster.reclustered_supervoxels >= 1, "{:?}", r.cluster);
        assert_eq!(r.cluster.refused_clusters, 0);
        check_occupancy(&sv, &map);
    }

    /// With the default settings a recoloured flat plane keeps every supervoxel (too thin to
    /// redo); a recoloured comb, the plane corrugated by ±2 voxels (4 cm) every 4 voxels in x,
    /// far finer than R = 12.5 voxels, has supervoxels that span both layers (thick), and those
    /// are re-clustered (as many as the budget allows), unless the test is set above the
    /// thickest.
    #[test]
    fn only_thick_supervoxels_are_re_clustered() {
        let recoloured = |mut map: VoxelMap, thickness_m: f32| {
            let config = SupervoxelConfig {
                recluster_thickness_m: thickness_m,
                ..SupervoxelConfig::default()
            };
            let (mut sv, all) = stage_over(&map, &config);
            sv.update(&mut map, &all);
            let v_m = map.voxel_size_m();
            let thickest = sv
                .arena
                .live_slots()
                .map(|s| sv.arena.thickness_m(s, v_m))
                .fold(0.0f32, f32::max);
            for b in map.blocks_mut() {
                b.voxels.iter_mut().for_each(|v| v.rgb = [200, 60, 100]);
            }
            let r = sv.update(&mut map, &all);
            assert!(r.track.colour_moved > 2000, "{:?}", r.track);
            check_occupancy(&sv, &map);
            (thickest, r.cluster)
        };
        let default_m = SupervoxelConfig::default().recluster_thickness_m;
        let (flat, r) = recoloured(plane_map(), default_m);
        assert_eq!(flat, 0.0);
        assert_eq!(r.reclustered_supervoxels, 0, "{r:?}");
        let comb = || surface_map(|x| [3.5, 5.5, 3.5, 1.5][x.rem_euclid(4) as usize]);
        let (thick, r) = recoloured(comb(), default_m);
        assert!(thick > 1.25 * default_m, "{thick} m");
        assert!(r.reclustered_supervoxels >= 1, "{r:?}");
        assert_eq!(r.refused_clusters, 0);
        // Just above the thickest: the same stream dissolves nothing.
        let (_, r) = recoloured(comb(), thick + 1e-4);
        assert_eq!(r.reclustered_supervoxels, 0, "{r:?}");
    }

    /// A full R-cell table (its documented policy): voxels of cells it has no room for are
    /// clustered as usual but not counted, and the report says how many, once.
    #[test]
    fn a_full_cell_table_reports_the_voxels_it_did_not_count() {
        let mut map = plane_map();
        // 8192 surface slots: a table of 1024 cells, 768 usable; R = 2 voxels gives 1024.
        let config = SupervoxelConfig {
            supervoxel_size_m: 0.04,
            max_surface_voxels: 8192,
            ..SupervoxelConfig::default()
        };
        let (mut sv, all) = stage_over(&map, &config);
        let r = sv.update(&mut map, &all);
        let members: u32 = sv.arena.live_slots().map(|s| sv.arena.count(s)).sum();
        let counted = sv.clusterer.occupancy.voxels() as u32;
        assert_eq!(members, r.track.on_surface, "{:?}", r.cluster);
        assert!(r.cluster.uncounted_voxels > 0, "{:?}", r.cluster);
        assert_eq!(r.cluster.uncounted_voxels, members - counted);
        assert_eq!(r.cluster.refused_clusters, 0);
        // Nothing changed: nothing joins, nothing more is lost.
        let r = sv.update(&mut map, &all);
        assert_eq!((r.track.changed, r.cluster.uncounted_voxels), (0, 0));
    }
}
