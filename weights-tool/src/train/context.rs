//! Context-conflict records for the label-only models (PointConv-Uniform, w/o 3D): copies of
//! records whose own label distribution is decisive and right, with the label distributions of
//! their neighbours taken from a record of another class.
//!
//! Why: those models see nothing but label distributions, and the training streams hold almost
//! no small region whose own 2D labels disagree with all its neighbours' (a wall strip between
//! curtains: 2-5 of ~25 000 records, ACCURACY.md). Without such records the network extrapolates
//! "the neighbours' class wins", which is right for a mislabelled instance but wrong for a thin
//! object seen with good 2D labels. [DESIGN; not in the paper, whose models also see geometry.]

use super::data::Dataset;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use svseg_core::model::architecture::GEOMETRY_CHANNELS;
use svseg_core::segment::commit::argmax;

/// Mixed into the seed so the conflicts draw their own stream.
const CONTEXT_STREAM: u64 = 0xc0e7_0000_0000_0004;

/// Appends, for each record whose own distribution has its label as argmax with a share of at
/// least ½, with probability `fraction`, a copy (same label and weight) whose real neighbour
/// entries (non-zero displacement; padding repeats the record itself) carry the label channels
/// of the same entries of a random record of another class. Returns the records added.
pub fn add_context_conflicts(dataset: &mut Dataset, fraction: f64, seed: u64) -> usize {
    let (k, m) = (dataset.header.k as usize, dataset.header.classes as usize);
    let f = dataset.header.features();
    let (nd, nx) = (
        dataset.header.displacement_len(),
        dataset.header.feature_len(),
    );
    let n = dataset.len();
    let mut rng = StdRng::seed_from_u64(seed ^ CONTEXT_STREAM);
    let mut added = 0;
    for i in 0..n {
        let label = usize::from(dataset.labels[i]);
        let own = &dataset.features[i * nx + GEOMETRY_CHANNELS..i * nx + GEOMETRY_CHANNELS + m];
        let decisive = own.iter().sum::<f32>() > 0.0 && argmax(own) == label && own[label] >= 0.5;
        if !decisive || !rng.random_bool(fraction.clamp(0.0, 1.0)) {
            continue;
        }
        // The first record of another class from a random start.
        let start = rng.random_range(0..n);
        let donor = (0..n)
            .map(|t| (start + t) % n)
            .find(|&j| dataset.labels[j] != dataset.labels[i]);
        let Some(j) = donor else {
            continue;
        };
        let d = dataset.displacements_m[i * nd..(i + 1) * nd].to_vec();
        let mut x = dataset.features[i * nx..(i + 1) * nx].to_vec();
        for e in 1..k {
            if d[e * 3..e * 3 + 3].iter().all(|&v| v == 0.0) {
                continue;
            }
            let at = e * f + GEOMETRY_CHANNELS;
            let from = j * nx + at;
            x[at..at + m].copy_from_slice(&dataset.features[from..from + m]);
        }
        dataset.displacements_m.extend_from_slice(&d);
        dataset.features.extend_from_slice(&x);
        dataset.labels.push(dataset.labels[i]);
        dataset.weights.push(dataset.weights[i]);
        added += 1;
    }
    added
}

#[cfg(test)]
mod tests {
    use super::*;
    use svseg_core::model::samples::SampleHeader;

    /// K = 3, M = 2: entry 1 a real neighbour, entry 2 padding (zero displacement).
    fn record(set: &mut Dataset, label: u16, own: [f32; 2], neighbour: [f32; 2]) {
        set.displacements_m
            .extend_from_slice(&[0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0]);
        for hist in [own, neighbour, own] {
            set.features.extend_from_slice(&[0.5; GEOMETRY_CHANNELS]);
            set.features.extend_from_slice(&hist);
        }
        set.labels.push(label);
        set.weights.push(0.75);
    }

    #[test]
    fn decisive_records_get_a_copy_with_the_other_class_as_context() {
        let mut set = Dataset {
            header: SampleHeader {
                k: 3,
                classes: 2,
                class_map_nyu40: vec![1, 16],
                label_weighting: svseg_core::model::LabelWeighting::VoxelCount,
            },
            displacements_m: Vec::new(),
            features: Vec::new(),
            labels: Vec::new(),
            weights: Vec::new(),
        };
        record(&mut set, 0, [0.7, 0.3], [0.9, 0.1]);
        record(&mut set, 1, [0.0, 1.0], [0.2, 0.8]);
        // Own argmax is class 0, label 1: not decisive, never copied.
        record(&mut set, 1, [0.6, 0.4], [0.0, 1.0]);
        assert_eq!(add_context_conflicts(&mut set, 1.0, 3), 2);
        assert_eq!(set.labels, [0, 1, 1, 0, 1]);
        assert_eq!(set.weights[3..], [0.75, 0.75]);
        let nx = set.header.feature_len();
        let hist = |r: usize, e: usize| {
            let at = r * nx + e * 11 + GEOMETRY_CHANNELS;
            [set.features[at], set.features[at + 1]]
        };
        // Record 0's copy: own and padding kept, neighbour from a class-1 record (1 or 2).
        assert_eq!(hist(3, 0), [0.7, 0.3]);
        assert_eq!(hist(3, 2), [0.7, 0.3]);
        assert!(hist(3, 1) == [0.2, 0.8] || hist(3, 1) == [0.0, 1.0]);
        // Record 1's copy: the only class-0 donor is record 0.
        assert_eq!(hist(4, 0), [0.0, 1.0]);
        assert_eq!(hist(4, 1), [0.9, 0.1]);
        assert_eq!(set.features[4 * nx..4 * nx + 9], [0.5; 9]);
        assert_eq!(add_context_conflicts(&mut set.clone(), 0.0, 3), 0);
    }
}
