//! Evaluation reports: a per-class Markdown table, the confusion matrix as CSV and a JSON
//! summary, written side by side so a run's figures can be read, diffed and re-plotted.

use super::{io_error, ClassList, Confusion, Metrics, Result};
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// File names [`write_report`] uses inside the output folder.
pub const TABLE_FILE: &str = "classes.md";
/// Confusion matrix CSV file name.
pub const CONFUSION_FILE: &str = "confusion.csv";
/// JSON summary file name.
pub const SUMMARY_FILE: &str = "summary.json";

/// Figures of one scene, as Pointcept logs them (from that scene's own matrix).
#[derive(Debug, Clone, PartialEq)]
pub struct SceneMetrics {
    /// Scene name (the GT file stem).
    pub name: String,
    /// The scene's figures.
    pub metrics: Metrics,
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or_else(|| "n/a".into(), |v| format!("{v:.4}"))
}

/// The per-class table (IoU, accuracy, TP/FP/FN, GT points) and the summary lines, Markdown.
pub fn class_table(classes: &ClassList, metrics: &Metrics) -> String {
    let mut s = String::from(
        "| class | id | IoU | Acc | TP | FP | FN | GT points |\n\
         | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n",
    );
    for (c, m) in classes.classes().iter().zip(&metrics.per_class) {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} |",
            c.name,
            c.id,
            fmt_opt(m.iou),
            fmt_opt(m.acc),
            m.tp,
            m.fp,
            m.fn_,
            m.gt_points()
        );
    }
    let _ = write!(
        s,
        "\nmIoU {:.4} · mAcc {:.4} · fwIoU {:.4} · overall acc {:.4} · {} valid GT points, {} missed\n",
        metrics.miou,
        metrics.macc,
        metrics.fwiou,
        metrics.overall_acc,
        metrics.valid_points,
        metrics.missed_points
    );
    s
}

/// The confusion matrix as CSV: one row per GT class, one column per predicted class and a
/// last `unlabelled` column for predictions that are not evaluated classes.
pub fn confusion_csv(confusion: &Confusion) -> String {
    let classes = confusion.classes().classes();
    let mut s = String::from("gt\\pred");
    for c in classes {
        let _ = write!(s, ",{}", c.name);
    }
    s.push_str(",unlabelled\n");
    for (g, c) in classes.iter().enumerate() {
        s.push_str(&c.name);
        for p in 0..=classes.len() {
            let _ = write!(s, ",{}", confusion.count(g, p));
        }
        s.push('\n');
    }
    s
}

fn metrics_json(classes: &ClassList, m: &Metrics) -> Value {
    let per_class: Vec<Value> = classes
        .classes()
        .iter()
        .zip(&m.per_class)
        .map(|(c, k)| {
            json!({ "id": c.id, "name": c.name, "iou": k.iou, "acc": k.acc,
                    "tp": k.tp, "fp": k.fp, "fn": k.fn_, "gt_points": k.gt_points() })
        })
        .collect();
    // serde_json writes NaN (no valid GT point) as null.
    json!({
        "miou": m.miou, "macc": m.macc, "fwiou": m.fwiou, "overall_acc": m.overall_acc,
        "valid_points": m.valid_points, "missed_points": m.missed_points, "classes": per_class,
    })
}

/// JSON summary: the protocol, the figures over all scenes and each scene's own figures.
pub fn summary_json(confusion: &Confusion, scenes: &[SceneMetrics]) -> Value {
    let classes = confusion.classes();
    let scenes: Vec<Value> = scenes
        .iter()
        .map(|s| {
            json!({ "name": s.name, "overall_acc": s.metrics.overall_acc,
                    "miou": s.metrics.miou, "macc": s.metrics.macc,
                    "valid_points": s.metrics.valid_points })
        })
        .collect();
    json!({
        "protocol": "ScanNet evaluate_semantic_label.py: one confusion matrix over all scenes; \
                     FP only on valid GT; classes with an empty union excluded from the means",
        "all": metrics_json(classes, &confusion.metrics()),
        "scenes": scenes,
    })
}

/// Writes [`TABLE_FILE`], [`CONFUSION_FILE`] and [`SUMMARY_FILE`] into `dir` (created if
/// needed) and returns their paths.
pub fn write_report(
    dir: &Path,
    confusion: &Confusion,
    scenes: &[SceneMetrics],
) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    let metrics = confusion.metrics();
    let json = serde_json::to_string_pretty(&summary_json(confusion, scenes))
        .unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"));
    let files = [
        (TABLE_FILE, class_table(confusion.classes(), &metrics)),
        (CONFUSION_FILE, confusion_csv(confusion)),
        (SUMMARY_FILE, json + "\n"),
    ];
    let mut paths = Vec::with_capacity(files.len());
    for (name, text) in files {
        let path = dir.join(name);
        std::fs::write(&path, text).map_err(io_error(&path))?;
        paths.push(path);
    }
    Ok(paths)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_files_carry_the_hand_case() {
        let classes = ClassList::scannet20();
        let mut confusion = Confusion::new(&classes);
        // wall ×3 → wall, wall, floor; floor ×1 → unlabelled; id 0 ignored.
        confusion
            .accumulate(Path::new("p"), &[1, 1, 1, 2, 0], &[1, 1, 2, 0, 1])
            .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let scenes = [SceneMetrics {
            name: "s".into(),
            metrics: confusion.metrics(),
        }];
        let paths = write_report(dir.path(), &confusion, &scenes).unwrap();
        assert_eq!(paths.len(), 3);

        let table = std::fs::read_to_string(dir.path().join(TABLE_FILE)).unwrap();
        assert!(
            table.contains("| wall | 1 | 0.6667 | 0.6667 | 2 | 0 | 1 | 3 |"),
            "{table}"
        );
        assert!(
            table.contains("| floor | 2 | 0.0000 | 0.0000 | 0 | 1 | 1 | 1 |"),
            "{table}"
        );
        assert!(
            table.contains("| bed | 4 | n/a | n/a | 0 | 0 | 0 | 0 |"),
            "{table}"
        );

        let csv = std::fs::read_to_string(dir.path().join(CONFUSION_FILE)).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 21);
        assert!(lines[0].starts_with("gt\\pred,wall,floor,") && lines[0].ends_with(",unlabelled"));
        let zeros = ",0".repeat(18);
        assert_eq!(lines[1], format!("wall,2,1{zeros},0"));
        assert_eq!(lines[2], format!("floor,0,0{zeros},1"));

        let json: Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join(SUMMARY_FILE)).unwrap())
                .unwrap();
        assert_eq!(json["all"]["miou"], json!(1.0 / 3.0));
        assert_eq!(json["all"]["overall_acc"], json!(0.5));
        assert_eq!(json["all"]["classes"][3]["iou"], Value::Null);
        assert_eq!(json["scenes"][0]["valid_points"], json!(4));
    }
}
