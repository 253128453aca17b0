//! The target count of a full clustering: Lin's GridSample over R-cells, plus one supervoxel
//! per connected patch that no counted cell reaches (see `cluster.rs`).

use super::cluster::Clusterer;

impl Clusterer {
    /// Connected components of the working voxels without a voxel in an R-cell of at least
    /// `min_points` voxels: VCCS gives each its own supervoxel (no seed reaches it), and so
    /// must the BP count, or these would eat into the K supervoxels of the seeded surface.
    /// Uses `labels` (bit 0: in such a cell, bit 1: visited) and `roots` (stack) as scratch.
    pub(super) fn unseeded_components(&mut self, min_points: usize) -> usize {
        let n = self.graph.len();
        self.labels[..n].fill(0);
        let mut i = 0;
        while i < self.cells.len() {
            let mut j = i;
            while j < self.cells.len() && self.cells[j].0 == self.cells[i].0 {
                j += 1;
            }
            if j - i >= min_points.max(1) {
                self.cells[i..j]
                    .iter()
                    .for_each(|&(_, u)| self.labels[u as usize] = 1);
            }
            i = j;
        }
        let mut count = 0;
        for start in 0..n {
            if self.labels[start] & 2 != 0 {
                continue;
            }
            self.labels[start] |= 2;
            let (mut top, mut seeded) = (1, false);
            self.roots[0] = start as u32;
            while top > 0 {
                top -= 1;
                let u = self.roots[top] as usize;
                seeded |= self.labels[u] & 1 != 0;
                for &v in self.graph.neighbours(u) {
                    let v = v as usize;
                    if v < n && self.labels[v] & 2 == 0 {
                        self.labels[v] |= 2;
                        self.roots[top] = v as u32;
                        top += 1;
                    }
                }
            }
            count += usize::from(!seeded);
        }
        count
    }

    /// Lin's GridSample over the working voxels: the R-cells holding at least `min_points`
    /// of them (at least one). Leaves `cells` sorted by key for VCCS seeding.
    pub(super) fn grid_sample(&mut self, r_m: f32, min_points: usize) -> usize {
        self.cells.clear();
        let inv = 1.0 / r_m;
        for u in 0..self.graph.len() {
            let p = self.graph.pos_m[u];
            let key = p.iter().fold(0u64, |k, &x| {
                let c = (libm::floorf(x * inv) as i64 + (1 << 20)) as u64 & ((1 << 21) - 1);
                (k << 21) | c
            });
            self.cells.push((key, u as u32));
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
