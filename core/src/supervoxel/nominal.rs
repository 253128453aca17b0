//! The nominal supervoxel size s_nom that progressive calls aim at (`cluster.rs`'s module doc,
//! "Target count"): which kind a call is, what a progressive call asks for, and how a full
//! call fixes the nominal for the calls after it.

use super::cells::CellCounts;

/// Calls stay full clusterings until the map counts at least this many R-cells (about 1 m² at
/// R = 0.25 m). Why: a first view of a few voxels (its depth mostly invalid) fixed s_nom = 1
/// voxel, and every later frame then asked for one supervoxel per new voxel and filled the
/// arena (`core/tests/supervoxels.rs`). Of those full calls, one that clusters fewer voxels
/// than the nominal was fixed from, over at least a quarter of these cells, is a fringe: it
/// takes that nominal size for its size rule and only counts the nominal's cells anew.
const MIN_NOMINAL_CELLS: usize = 16;
/// A progressive call's λ cap, in units of the λ the full clustering stopped at: with 1,
/// frontier regions stop one or two doublings short of joining their neighbours (1.3-1.4× the
/// supervoxels of a full re-clustering); with 4, 0.98-1.23× at the same purity.
const LAMBDA_CAP: f32 = 4.0;

/// What a full clustering fixed for the later calls: the largest so far, or the latest while
/// none counted [`MIN_NOMINAL_CELLS`] cells (fringe calls excepted).
#[derive(Debug, Clone, Copy)]
pub(super) struct Nominal {
    /// Its working voxels.
    voxels: usize,
    /// s_nom: the map's clustered voxels over its supervoxels K (those the call asked for
    /// plus the ones that existed before it).
    size: f32,
    /// The λ its fusion stopped at.
    lambda: f32,
    /// Counted R-cells of the map's clustered voxels after it, then after each fringe call.
    cells: usize,
    /// ... after it alone.
    fixed_cells: usize,
    /// K per counted R-cell.
    per_cell: f32,
}

/// The kind of a clustering call.
#[derive(Debug, Clone, Copy)]
pub(super) enum Call {
    /// New voxels against the old supervoxels, sized by the nominal.
    Progressive(Nominal),
    /// A full call on a fringe of new voxels along old supervoxels, sized by the nominal.
    Fringe(Nominal),
    /// A full call that sizes itself (and may fix the nominal).
    Full,
}

/// What a call asks of its clusterer.
pub(super) struct Target {
    /// Target count K (new supervoxels; anchors are not counted).
    pub k: usize,
    /// Nominal size s_nom of the size rule, voxels.
    pub s_nom: f32,
    /// λ at which fusion stops.
    pub lambda_max: f32,
}

impl Nominal {
    /// The nominal of a progressive call on a map with `live` supervoxels, `None` while calls
    /// stay full.
    pub(super) fn progressive(nominal: Option<Nominal>, live: usize) -> Option<Nominal> {
        nominal.filter(|nom| live > 0 && nom.cells >= MIN_NOMINAL_CELLS)
    }

    /// s_nom of the map as it is now: its clustered voxels over the count a full clustering
    /// would ask for, estimated as `per_cell` times its counted R-cells; with the λ cap scaled
    /// alike (λ per nominal supervoxel stays as the full clustering set it).
    pub(super) fn now(&self, occupancy: &CellCounts) -> (f32, f32) {
        let k = self.per_cell * occupancy.counted() as f32;
        if k < 1.0 {
            return (self.size, self.lambda);
        }
        let size = occupancy.voxels() as f32 / k;
        (size, self.lambda * size / self.size)
    }

    /// After a full call of `n` working voxels that leaves `k_all` supervoxels: the largest
    /// full clustering so far (any while none counted enough cells) fixes s_nom, the λ cap
    /// and K per R-cell, over the whole map once its voxels are counted in their cells (a
    /// full call after a too-small one has old supervoxels). A fringe only counts the
    /// nominal's cells anew.
    pub(super) fn fix(
        nominal: &mut Option<Nominal>,
        call: Call,
        n: usize,
        k_all: usize,
        occupancy: &CellCounts,
        lambda_end: f32,
    ) {
        let replace = |nom: Nominal| nom.cells < MIN_NOMINAL_CELLS || n > nom.voxels;
        match call {
            Call::Progressive(_) => {}
            Call::Fringe(_) => {
                if let Some(nom) = nominal.as_mut() {
                    nom.cells = occupancy.counted();
                }
            }
            Call::Full if nominal.is_none_or(replace) => {
                let (cells, k_all) = (occupancy.counted(), k_all.max(1));
                *nominal = Some(Nominal {
                    voxels: n,
                    size: occupancy.voxels().max(1) as f32 / k_all as f32,
                    lambda: lambda_end,
                    cells,
                    fixed_cells: cells,
                    per_cell: k_all as f32 / cells.max(1) as f32,
                });
            }
            Call::Full => {}
        }
    }
}

impl Call {
    /// The kind of a call clustering `n` voxels on a map with `live` supervoxels.
    pub(super) fn of(nominal: Option<Nominal>, live: usize, n: usize) -> Call {
        if let Some(nominal) = Nominal::progressive(nominal, live) {
            return Call::Progressive(nominal);
        }
        // A full call on a map with live supervoxels (too small yet for progressive calls)
        // that clusters fewer voxels than fixed the nominal size, over a quarter of the cells
        // progressive calls need: a fringe of new voxels along the old surface. Its size rule
        // takes the nominal size for the map as it is, and it leaves the nominal as it is but
        // for its cells. Why: the fringe's own size, after a wide first view, is a few voxels;
        // fed back into s_nom it shrinks call after call. Other calls (after a first view of a
        // few voxels or cells) size and fix as a first one.
        let fringe = nominal
            .filter(|nom| live > 0 && n <= nom.voxels && 4 * nom.fixed_cells >= MIN_NOMINAL_CELLS);
        fringe.map_or(Call::Full, Call::Fringe)
    }
}

impl Target {
    /// A progressive call's ask: anchors below s_nom (`room` voxels short of it in all) take
    /// new voxels first, the rest of the `fresh` voxels form new supervoxels of s_nom, and each
    /// of the `dissolved` supervoxels is asked for again.
    pub(super) fn progressive(
        nominal: &Nominal,
        occupancy: &CellCounts,
        room_of: impl Fn(f32) -> f32,
        fresh: usize,
        dissolved: usize,
    ) -> Target {
        let (s_nom, lambda) = nominal.now(occupancy);
        let room = room_of(s_nom);
        let k = libm::roundf((fresh as f32 - room).max(0.0) / s_nom) as usize + dissolved;
        Target {
            k,
            s_nom,
            lambda_max: lambda * LAMBDA_CAP,
        }
    }

    /// A full call's ask: K from the call, no λ cap.
    pub(super) fn full(k: usize, s_nom: f32) -> Target {
        Target {
            k,
            s_nom,
            lambda_max: f32::INFINITY,
        }
    }
}
