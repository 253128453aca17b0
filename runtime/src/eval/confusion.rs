//! The confusion matrix of the ScanNet protocol and every figure derived from it.
//!
//! Follows ScanNet's `BenchmarkScripts/3d_evaluation/evaluate_semantic_label.py`: a point whose
//! GT id is not an evaluated class is ignored; a prediction of an id that is not evaluated
//! (0 = unlabelled, or any id outside the class list) on a valid GT point is a false negative
//! of the GT class and a false positive of nobody; IoU_c = TP / (TP + FP + FN) with FP counted
//! only on points whose GT is another evaluated class. One matrix may collect any number of
//! scenes.
//!
//! A class with TP + FP + FN = 0 (absent from GT and never predicted on valid GT) has no IoU:
//! ScanNet's script returns NaN for it; here it is `None` and left out of the means (numpy's
//! `nanmean`). On a full benchmark split every class is present, so this is the 20-class mean;
//! on one scene it is exactly Pointcept's per-scene mIoU (mean over classes with union > 0,
//! its union being pred area + target area − intersection over GT-valid points = TP + FP + FN).

use super::{ClassList, EvalError, Result};
use std::path::Path;

/// Counts of (GT class, predicted class or "not evaluated") over the points seen so far.
#[derive(Debug, Clone, PartialEq)]
pub struct Confusion {
    classes: ClassList,
    /// Row-major `n × (n + 1)`: row = GT class, column = predicted class, column `n` = the
    /// prediction was not an evaluated class (a miss).
    counts: Vec<u64>,
}

/// Figures of one class.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClassMetrics {
    /// Points of this class predicted as it.
    pub tp: u64,
    /// Points of another evaluated class predicted as this one.
    pub fp: u64,
    /// Points of this class predicted as anything else, misses included.
    pub fn_: u64,
    /// TP / (TP + FP + FN); `None` when the union is empty.
    pub iou: Option<f64>,
    /// TP / (TP + FN); `None` when the class is absent from GT.
    pub acc: Option<f64>,
}

impl ClassMetrics {
    /// Ground-truth points of the class.
    pub fn gt_points(&self) -> u64 {
        self.tp + self.fn_
    }
}

/// Every figure of a confusion matrix. Means are NaN when no GT point was valid.
#[derive(Debug, Clone, PartialEq)]
pub struct Metrics {
    /// Per class, in class-list order.
    pub per_class: Vec<ClassMetrics>,
    /// Mean IoU over classes with a non-empty union.
    pub miou: f64,
    /// Mean accuracy TP / (TP + FN) over classes present in GT (the 3DMV convention).
    pub macc: f64,
    /// Frequency-weighted IoU Σ_c (n_c / n) · IoU_c, n_c = GT points of c (SceneNN / PsF wIoU).
    pub fwiou: f64,
    /// Overall accuracy Σ TP / valid GT points (Pointcept's `allAcc`).
    pub overall_acc: f64,
    /// GT points of an evaluated class.
    pub valid_points: u64,
    /// Valid GT points whose prediction was not an evaluated class.
    pub missed_points: u64,
}

impl Confusion {
    /// An empty matrix over `classes`.
    pub fn new(classes: &ClassList) -> Self {
        let n = classes.len();
        Confusion {
            classes: classes.clone(),
            counts: vec![0; n * (n + 1)],
        }
    }

    /// The class list the matrix is over.
    pub fn classes(&self) -> &ClassList {
        &self.classes
    }

    /// Count of GT class `gt` predicted as class `pred` (`pred == len()` = not evaluated).
    pub fn count(&self, gt: usize, pred: usize) -> u64 {
        let n = self.classes.len();
        if gt >= n || pred > n {
            return 0;
        }
        self.counts[gt * (n + 1) + pred]
    }

    /// Adds one scene: `gt[i]` and `pred[i]` are the dataset ids of point `i`. `pred_path`
    /// names the prediction in the error when the lengths differ.
    pub fn accumulate(&mut self, pred_path: &Path, gt: &[u32], pred: &[u32]) -> Result<()> {
        if gt.len() != pred.len() {
            return Err(EvalError::LengthMismatch {
                path: pred_path.into(),
                gt: gt.len(),
                pred: pred.len(),
            });
        }
        let n = self.classes.len();
        for (&g, &p) in gt.iter().zip(pred) {
            let Some(g) = self.classes.index_of(g) else {
                continue;
            };
            let p = self.classes.index_of(p).unwrap_or(n);
            self.counts[g * (n + 1) + p] += 1;
        }
        Ok(())
    }

    /// The ScanNet figures and the means over them.
    pub fn metrics(&self) -> Metrics {
        let n = self.classes.len();
        let per_class: Vec<ClassMetrics> = (0..n)
            .map(|c| {
                let tp = self.count(c, c);
                let row: u64 = (0..=n).map(|p| self.count(c, p)).sum();
                let fp: u64 = (0..n).filter(|&g| g != c).map(|g| self.count(g, c)).sum();
                let fn_ = row - tp;
                let union = tp + fp + fn_;
                ClassMetrics {
                    tp,
                    fp,
                    fn_,
                    iou: (union > 0).then(|| tp as f64 / union as f64),
                    acc: (row > 0).then(|| tp as f64 / row as f64),
                }
            })
            .collect();
        let valid_points: u64 = per_class.iter().map(ClassMetrics::gt_points).sum();
        let tp_total: u64 = per_class.iter().map(|c| c.tp).sum();
        let missed_points: u64 = (0..n).map(|g| self.count(g, n)).sum();
        let fwiou = per_class
            .iter()
            .map(|c| c.gt_points() as f64 * c.iou.unwrap_or(0.0))
            .sum::<f64>()
            / valid_points as f64;
        Metrics {
            miou: mean(per_class.iter().filter_map(|c| c.iou)),
            macc: mean(per_class.iter().filter_map(|c| c.acc)),
            fwiou,
            overall_acc: tp_total as f64 / valid_points as f64,
            valid_points,
            missed_points,
            per_class,
        }
    }
}

/// The class predicted most often among those in neither the ground truth nor the 2D input,
/// and its share of the valid GT points: a network that invents a class the scene and its
/// label input lack shows here (each such class also adds a zero to the mean IoU).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Invented {
    /// Class index, `None` when no point was predicted as such a class.
    pub class: Option<usize>,
    /// Its predicted points over the valid GT points (0 when `class` is `None`).
    pub share: f64,
}

impl Confusion {
    /// [`Invented`] for a 2D input whose labels held the dataset ids with `in_input[id]` true;
    /// `m` is this matrix's [`Confusion::metrics`].
    pub fn invented(&self, m: &Metrics, in_input: &[bool; 256]) -> Invented {
        let n = self.classes.len();
        let mut best = Invented {
            class: None,
            share: 0.0,
        };
        for (c, info) in self.classes.classes().iter().enumerate() {
            if m.per_class[c].gt_points() > 0 || in_input[info.id as usize] {
                continue;
            }
            let predicted: u64 = (0..n).map(|g| self.count(g, c)).sum();
            let share = predicted as f64 / m.valid_points.max(1) as f64;
            if predicted > 0 && share > best.share {
                best = Invented {
                    class: Some(c),
                    share,
                };
            }
        }
        best
    }
}

/// Mean of the values, NaN for none.
fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, count) = values.fold((0.0, 0usize), |(s, k), v| (s + v, k + 1));
    sum / count as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::ClassInfo;

    /// wall (1), floor (2), chair (5), bed (4): bed never appears.
    fn classes() -> ClassList {
        let c = |id, name: &str| ClassInfo {
            id,
            name: name.into(),
            rgb: [0; 3],
        };
        ClassList::new(vec![
            c(1, "wall"),
            c(2, "floor"),
            c(5, "chair"),
            c(4, "bed"),
        ])
        .unwrap()
    }

    fn metrics(gt: &[u32], pred: &[u32]) -> Metrics {
        let mut m = Confusion::new(&classes());
        m.accumulate(Path::new("pred.txt"), gt, pred).unwrap();
        m.metrics()
    }

    fn close(a: f64, b: f64) {
        assert!((a - b).abs() < 1e-12, "{a} != {b}");
    }

    // GT 1 ×4: predicted 1, 1, 2, 0 (miss). GT 2 ×3: predicted 2, 2, 1. GT 5 ×1: predicted 5.
    // GT 0, 40 and 7 are not evaluated: their predictions (1, 2, 5) must not count as FP.
    const GT: [u32; 11] = [1, 1, 1, 1, 2, 2, 2, 5, 0, 40, 7];
    const PRED: [u32; 11] = [1, 1, 2, 0, 2, 2, 1, 5, 1, 2, 5];

    #[test]
    fn invented_counts_classes_in_neither_gt_nor_input() {
        // GT wall ×4, floor ×2; predicted wall, chair ×2, bed, floor ×2. Chair was in the 2D
        // input, bed was not: bed is invented on 1 of 6 points.
        let mut m = Confusion::new(&classes());
        let (gt, pred) = ([1, 1, 1, 1, 2, 2], [1, 5, 5, 4, 2, 2]);
        m.accumulate(Path::new("p"), &gt, &pred).unwrap();
        let mut input = [false; 256];
        input[5] = true;
        let invented = m.invented(&m.metrics(), &input);
        assert_eq!(invented.class, Some(3));
        close(invented.share, 1.0 / 6.0);
        input[4] = true;
        assert_eq!(m.invented(&m.metrics(), &input).class, None);
    }

    #[test]
    fn hand_case_follows_the_scannet_fp_rule() {
        let m = metrics(&GT, &PRED);
        let [wall, floor, chair, bed] = [0, 1, 2, 3].map(|i| m.per_class[i]);
        assert_eq!((wall.tp, wall.fp, wall.fn_), (2, 1, 2));
        assert_eq!((floor.tp, floor.fp, floor.fn_), (2, 1, 1));
        assert_eq!((chair.tp, chair.fp, chair.fn_), (1, 0, 0));
        assert_eq!(wall.iou, Some(2.0 / 5.0));
        assert_eq!(floor.iou, Some(2.0 / 4.0));
        assert_eq!(chair.iou, Some(1.0));
        // Bed: absent from GT and never predicted: no IoU, left out of the means.
        assert_eq!((bed.iou, bed.acc), (None, None));
        close(m.miou, (0.4 + 0.5 + 1.0) / 3.0);
        close(m.macc, (2.0 / 4.0 + 2.0 / 3.0 + 1.0) / 3.0);
        close(m.fwiou, 4.0 / 8.0 * 0.4 + 3.0 / 8.0 * 0.5 + 1.0 / 8.0 * 1.0);
        close(m.overall_acc, 5.0 / 8.0);
        assert_eq!((m.valid_points, m.missed_points), (8, 1));
    }

    #[test]
    fn a_predicted_class_absent_from_gt_scores_zero() {
        // One floor point predicted as bed: bed's union is 1, IoU 0, and it joins the mean.
        let m = metrics(&[1, 2, 2], &[1, 2, 4]);
        assert_eq!(m.per_class[3].iou, Some(0.0));
        assert_eq!(m.per_class[3].acc, None);
        close(m.miou, (1.0 + 0.5 + 0.0) / 3.0);
        close(m.macc, (1.0 + 0.5) / 2.0);
    }

    #[test]
    fn empty_predictions_score_zero_on_every_present_class() {
        let m = metrics(&GT, &[0; 11]);
        assert_eq!(
            m.per_class.iter().map(|c| c.iou).collect::<Vec<_>>(),
            vec![Some(0.0), Some(0.0), Some(0.0), None]
        );
        assert_eq!(
            (m.miou, m.macc, m.fwiou, m.overall_acc),
            (0.0, 0.0, 0.0, 0.0)
        );
        assert_eq!(m.missed_points, 8);
    }

    #[test]
    fn unknown_ids_are_misses_not_panics() {
        let m = metrics(&[1, 2, u32::MAX], &[300, u32::MAX, 1]);
        assert_eq!((m.per_class[0].fn_, m.per_class[1].fn_), (1, 1));
        assert_eq!(m.per_class[0].fp, 0);
        assert_eq!((m.valid_points, m.missed_points), (2, 2));
    }

    #[test]
    fn scenes_accumulate_into_one_matrix() {
        let mut two = Confusion::new(&classes());
        two.accumulate(Path::new("a"), &GT[..5], &PRED[..5])
            .unwrap();
        two.accumulate(Path::new("b"), &GT[5..], &PRED[5..])
            .unwrap();
        let mut one = Confusion::new(&classes());
        one.accumulate(Path::new("c"), &GT, &PRED).unwrap();
        assert_eq!(one, two);
        // Pointcept's per-scene figures of scene "a": GT 1,1,1,1,2 vs 1,1,2,0,2.
        let a = metrics(&GT[..5], &PRED[..5]);
        close(a.overall_acc, 3.0 / 5.0);
        close(a.miou, (2.0 / 4.0 + 1.0 / 2.0) / 2.0);
    }

    #[test]
    fn agrees_with_pointcept_intersection_and_union_on_random_labels() {
        // Pointcept: mask ignored GT, histogram intersection / output / target over K classes
        // (out-of-range predictions fall outside the histogram), union = out + target - inter.
        let list = classes();
        let ids = [0u32, 1, 2, 4, 5, 40];
        let mut state = 12345u64;
        let mut draw = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ids[(state >> 33) as usize % ids.len()]
        };
        let (gt, pred): (Vec<u32>, Vec<u32>) = (0..5000).map(|_| (draw(), draw())).unzip();
        let (mut inter, mut out, mut target) = ([0u64; 4], [0u64; 4], [0u64; 4]);
        for (&g, &p) in gt.iter().zip(&pred) {
            let Some(g) = list.index_of(g) else { continue };
            target[g] += 1;
            if let Some(p) = list.index_of(p) {
                out[p] += 1;
                inter[p] += u64::from(p == g);
            }
        }
        let m = metrics(&gt, &pred);
        for c in 0..4 {
            let union = out[c] + target[c] - inter[c];
            assert_eq!(
                m.per_class[c].iou,
                (union > 0).then(|| inter[c] as f64 / union as f64)
            );
        }
        let all_acc = inter.iter().sum::<u64>() as f64 / target.iter().sum::<u64>() as f64;
        assert_eq!(m.overall_acc, all_acc);
        assert!(
            m.per_class.iter().all(|c| c.iou.is_some()),
            "all classes drawn"
        );
    }

    #[test]
    fn different_lengths_are_a_typed_error() {
        let mut m = Confusion::new(&classes());
        let err = m.accumulate(Path::new("p.npy"), &[1, 2], &[1]).unwrap_err();
        assert!(matches!(
            err,
            EvalError::LengthMismatch { gt: 2, pred: 1, .. }
        ));
        assert!(err.to_string().contains("p.npy"));
        assert!(m.metrics().miou.is_nan());
    }
}
