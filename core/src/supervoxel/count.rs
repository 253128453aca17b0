//! The target count of a full clustering: VCCS's count at the same R, i.e. one supervoxel per
//! seeded R-cell (Lin's GridSample, cells of at least VCCS's min_points voxels) plus one per
//! connected patch that VCCS's growth from those seeds does not reach (see `cluster.rs`).

use super::cells::cell_key;
use super::cluster::Clusterer;
use super::vccs::cell_seed;

impl Clusterer {
    /// Connected components of the working voxels farther than `rounds` graph steps from
    /// every seed (the voxel nearest the centroid of each R-cell of at least `min_points`
    /// voxels, as `vccs.rs` seeds) and from every anchor: VCCS gives each its own supervoxel,
    /// since its growth is a breadth-first reach of `rounds` steps from its seeds and from the
    /// voxels next to an anchor, and so must the BP count, or these patches would eat into the
    /// supervoxels of the seeded surface. Why the anchors: a full call on a map with live
    /// supervoxels (one too small to fix the nominal size, `cluster.rs`) clusters only the new
    /// voxels, a fringe of small patches along the old surface; counted as unreached, each
    /// became a supervoxel of a few voxels. Uses `labels` (0: unreached, 1: reached or
    /// visited) and `roots` (queue, then stack) as scratch; needs `cells` from
    /// [`Clusterer::grid_sample`] and the anchors linked into the rows.
    pub(super) fn unreached_components(&mut self, min_points: usize, rounds: usize) -> usize {
        let n = self.graph.len();
        self.labels[..n].fill(0);
        let (mut i, mut tail) = (0, 0);
        while i < self.cells.len() {
            let mut j = i;
            while j < self.cells.len() && self.cells[j].0 == self.cells[i].0 {
                j += 1;
            }
            if j - i >= min_points.max(1) {
                let seed = cell_seed(&self.graph, &self.cells[i..j]);
                if self.labels[seed as usize] == 0 {
                    self.labels[seed as usize] = 1;
                    self.roots[tail] = seed;
                    tail += 1;
                }
            }
            i = j;
        }
        for u in 0..n {
            if self.labels[u] == 0 && self.graph.neighbours(u).iter().any(|&v| v as usize >= n) {
                self.labels[u] = 1;
                self.roots[tail] = u as u32;
                tail += 1;
            }
        }
        // Breadth-first reach, one ring per VCCS round.
        let mut head = 0;
        for _ in 0..rounds {
            let ring_end = tail;
            while head < ring_end {
                let u = self.roots[head] as usize;
                head += 1;
                for &v in self.graph.neighbours(u) {
                    let v = v as usize;
                    if v < n && self.labels[v] == 0 {
                        self.labels[v] = 1;
                        self.roots[tail] = v as u32;
                        tail += 1;
                    }
                }
            }
        }
        let mut count = 0;
        for start in 0..n {
            if self.labels[start] != 0 {
                continue;
            }
            self.labels[start] = 1;
            let mut top = 1;
            self.roots[0] = start as u32;
            while top > 0 {
                top -= 1;
                let u = self.roots[top] as usize;
                for &v in self.graph.neighbours(u) {
                    let v = v as usize;
                    if v < n && self.labels[v] == 0 {
                        self.labels[v] = 1;
                        self.roots[top] = v as u32;
                        top += 1;
                    }
                }
            }
            count += 1;
        }
        count
    }

    /// Lin's GridSample over the working voxels: the R-cells holding at least `min_points`
    /// of them (at least one). Leaves `cells` sorted by key for VCCS seeding.
    pub(super) fn grid_sample(&mut self, r_m: f32, min_points: usize) -> usize {
        self.cells.clear();
        let inv = 1.0 / r_m;
        for u in 0..self.graph.len() {
            self.cells
                .push((cell_key(self.graph.pos_m[u], inv), u as u32));
        }
        self.cells.sort_unstable();
        let (mut k, mut i) = (0, 0);
        while i < self.cells.len() {
            let mut j = i;
            while j < self.cells.len() && self.cells[j].0 == self.cells[i].0 {
                j += 1;
            }
            k += usize::from(j - i >= min_points.max(1));
            i = j;
        }
        k
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::supervoxel::graph::DEGREE;
    use crate::supervoxel::vccs::{
        cluster_vccs, expansion_rounds, min_points, VccsParams, VccsScratch,
    };
    use crate::supervoxel::{ClusterMethod, SupervoxelConfig};
    use alloc::vec;

    /// A chain of 60 voxels (2 cm voxels, R = 0.25 m: 23 VCCS rounds, 6 voxels to seed):
    /// voxels 0-8 share one R-cell (seed: voxel 4, at its centroid), voxels 9-59 lie one per
    /// cell; the link 40-41 is cut when `cut`.
    fn chain(cut: bool) -> Clusterer {
        let config = SupervoxelConfig {
            max_surface_voxels: 64,
            max_working_voxels: 64,
            max_supervoxels: 64,
            ..SupervoxelConfig::default()
        };
        let mut c = Clusterer::new(&config, ClusterMethod::BoundaryPreserving).unwrap();
        let g = &mut c.graph;
        g.clear();
        for u in 0..60usize {
            assert!(g.push(u as u32));
            let x = if u < 9 {
                0.05 + 0.01 * u as f32
            } else {
                1.0 + 0.3 * (u - 9) as f32
            };
            g.pos_m[u] = [x, 0.1, 0.1];
            g.normal[u] = [0.0, 0.0, 1.0];
            let mut d = 0;
            for v in [u.wrapping_sub(1), u + 1] {
                let broken = cut && u.min(v) == 40 && u.max(v) == 41;
                if v < 60 && !broken {
                    g.rows[u * DEGREE + d] = v as u32;
                    d += 1;
                }
            }
            g.degree[u] = d as u8;
        }
        c
    }

    #[test]
    fn unreached_patches_count_as_vccs_leftovers() {
        let (r_m, voxel_m) = (0.25, 0.02);
        let (pcl, rounds) = (min_points(r_m, voxel_m), expansion_rounds(r_m, voxel_m));
        assert_eq!((pcl, rounds), (6, 23));
        for (cut, unreached) in [(false, 1), (true, 2)] {
            let mut c = chain(cut);
            assert_eq!(c.grid_sample(r_m, pcl), 1);
            // Voxel 4 reaches 0-27 in 23 rounds; 28-59 (28-40 and 41-59 when cut) is left.
            assert_eq!(c.unreached_components(pcl, rounds), unreached);
            // Enough rounds reach the whole chain unless it is cut.
            assert_eq!(c.unreached_components(pcl, 60), usize::from(cut));
            // VCCS itself: one seed plus one supervoxel per unreached patch.
            let params = VccsParams {
                supervoxel_size_m: r_m,
                voxel_size_m: voxel_m,
                min_seed_points: pcl,
            };
            let mut sc = VccsScratch::new(64, 64).unwrap();
            let (mut labels, mut roots) = (vec![0; 64], vec![0; 64]);
            let m = cluster_vccs(
                &c.graph,
                &c.cells,
                &params,
                &mut sc,
                &mut labels,
                &mut roots,
            );
            assert_eq!(m, 1 + unreached);
        }
    }
}
