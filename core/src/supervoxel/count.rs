//! The target count of a full clustering: VCCS's count at the same R, i.e. one supervoxel per
//! seeded R-cell (Lin's GridSample, cells of at least VCCS's min_points voxels) plus one per
//! connected patch that VCCS's growth from those seeds does not reach (see `cluster.rs`).

use super::cluster::Clusterer;
use super::vccs::cell_seed;

impl Clusterer {
    /// Connected components of the working voxels farther than `rounds` graph steps from
    /// every seed (the voxel nearest the centroid of each R-cell of at least `min_points`
    /// voxels, as `vccs.rs` seeds): VCCS gives each its own supervoxel, since its growth is a
    /// breadth-first reach of `rounds` steps, and so must the BP count, or these patches would
    /// eat into the supervoxels of the seeded surface. Uses `labels` (0: unreached, 1:
    /// reached or visited) and `roots` (queue, then stack) as scratch; needs `cells` from
    /// [`Clusterer::grid_sample`].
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
