//! PNG charts of an evaluation: per-class IoU bars, and mIoU over frames (the online curve of
//! the paper's Fig. 7, sampled by the caller, e.g. every 100 frames on the partial map).
//!
//! Text is drawn with the bundled DejaVu Sans (`runtime/assets/`, Bitstream Vera licence,
//! redistributable), registered with plotters' `ab_glyph` support, so no system fonts are read.

use super::{ClassList, EvalError, Metrics, Result};
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};
use std::path::Path;
use std::sync::OnceLock;

/// Font family name the charts use.
pub(crate) const FONT_FAMILY: &str = "sans-serif";
static FONT_TTF: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Registers the bundled font once per process.
pub(crate) fn font_registered(path: &Path) -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok =
        *REGISTERED.get_or_init(|| register_font(FONT_FAMILY, FontStyle::Normal, FONT_TTF).is_ok());
    if ok {
        Ok(())
    } else {
        Err(plot_error(
            path,
            "the bundled DejaVuSans.ttf is not a valid font",
        ))
    }
}

fn plot_error(path: &Path, e: impl std::fmt::Display) -> EvalError {
    EvalError::Plot {
        path: path.into(),
        message: e.to_string(),
    }
}

/// Horizontal bars of IoU per class in class colours, first class on top; classes without an
/// IoU (empty union) get no bar and an "n/a" label.
pub fn plot_class_iou(
    path: &Path,
    classes: &ClassList,
    metrics: &Metrics,
    size_px: (u32, u32),
) -> Result<()> {
    if classes.is_empty() {
        return Err(plot_error(path, "the class list is empty"));
    }
    let bars: Vec<Bar> = classes
        .classes()
        .iter()
        .zip(&metrics.per_class)
        .map(|(c, m)| Bar {
            label: match m.iou {
                Some(iou) => format!("{} {:.2}", c.name, iou),
                None => format!("{} n/a", c.name),
            },
            value: m.iou,
            rgb: c.rgb,
        })
        .collect();
    let title = format!("Per-class IoU, mIoU {:.3}", metrics.miou);
    plot_bars(path, &title, "IoU", &bars, size_px)
}

/// Horizontal bars of mIoU per segmentation mode (the shape of the paper's Tables 1 and 4),
/// labelled with mIoU and mAcc; `rows` are (mode, mIoU, mAcc).
pub fn plot_mode_comparison(
    path: &Path,
    rows: &[(String, f64, f64)],
    size_px: (u32, u32),
) -> Result<()> {
    if rows.is_empty() {
        return Err(plot_error(path, "no modes to compare"));
    }
    let bars: Vec<Bar> = rows
        .iter()
        .map(|(name, miou, macc)| Bar {
            label: format!("{name} {miou:.3} / {macc:.3}"),
            value: Some(*miou),
            rgb: [70, 110, 180],
        })
        .collect();
    plot_bars(
        path,
        "mIoU per mode (label: mIoU / mAcc)",
        "mIoU",
        &bars,
        size_px,
    )
}

/// One row of a bar chart; `None` draws no bar.
struct Bar {
    label: String,
    value: Option<f64>,
    rgb: [u8; 3],
}

/// Horizontal bars on 0..1, first bar on top.
fn plot_bars(
    path: &Path,
    title: &str,
    x_desc: &str,
    bars: &[Bar],
    size_px: (u32, u32),
) -> Result<()> {
    font_registered(path)?;
    let err = |e: &dyn std::fmt::Display| plot_error(path, e);
    let n = bars.len() as i32;
    let root = BitMapBackend::new(path, size_px).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT_FAMILY, 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(170)
        .build_cartesian_2d(0f64..1f64, (0..n - 1).into_segmented())
        .map_err(|e| err(&e))?;
    // `0..n - 1` segments into n rows; row 0 is at the bottom, so bar i sits in row n - 1 - i.
    let label_of = |v: &SegmentValue<i32>| match v {
        SegmentValue::CenterOf(s) => usize::try_from(n - 1 - s)
            .ok()
            .and_then(|i| bars.get(i))
            .map(|b| b.label.clone())
            .unwrap_or_default(),
        _ => String::new(),
    };
    chart
        .configure_mesh()
        .disable_y_mesh()
        .y_labels(bars.len())
        .y_label_formatter(&label_of)
        .x_desc(x_desc)
        .label_style((FONT_FAMILY, 13))
        .draw()
        .map_err(|e| err(&e))?;
    let rects = bars.iter().enumerate().filter_map(|(i, b)| {
        let s = n - 1 - i as i32;
        let mut rect = Rectangle::new(
            [
                (0.0, SegmentValue::Exact(s)),
                (b.value?, SegmentValue::Exact(s + 1)),
            ],
            RGBColor(b.rgb[0], b.rgb[1], b.rgb[2]).filled(),
        );
        rect.set_margin(2, 2, 0, 0);
        Some(rect)
    });
    chart.draw_series(rects).map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))
}

/// mIoU (y, 0..1) against frame number (x) as a line; non-finite samples are skipped.
pub fn plot_miou_over_frames(
    path: &Path,
    series: &[(u32, f64)],
    size_px: (u32, u32),
) -> Result<()> {
    font_registered(path)?;
    let err = |e: &dyn std::fmt::Display| plot_error(path, e);
    let last_frame = series.iter().map(|&(f, _)| f).max().unwrap_or(0).max(1);
    let root = BitMapBackend::new(path, size_px).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption("mIoU over frames", (FONT_FAMILY, 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(0f64..f64::from(last_frame), 0f64..1f64)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("frame")
        .x_label_formatter(&|f| format!("{f:.0}"))
        .y_desc("mIoU")
        .label_style((FONT_FAMILY, 13))
        .draw()
        .map_err(|e| err(&e))?;
    let points = series
        .iter()
        .filter(|(_, m)| m.is_finite())
        .map(|&(f, m)| (f64::from(f), m));
    chart
        .draw_series(LineSeries::new(points, BLUE.stroke_width(2)))
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::Confusion;

    fn png_size(path: &Path) -> (u32, u32) {
        let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
        let reader = png::Decoder::new(file).read_info().unwrap();
        (reader.info().width, reader.info().height)
    }

    #[test]
    fn plots_decode_as_png_of_the_requested_size() {
        let dir = tempfile::tempdir().unwrap();
        let classes = ClassList::scannet20();
        let mut confusion = Confusion::new(&classes);
        confusion
            .accumulate(Path::new("p"), &[1, 1, 2, 5], &[1, 2, 2, 5])
            .unwrap();
        let bars = dir.path().join("iou.png");
        plot_class_iou(&bars, &classes, &confusion.metrics(), (800, 600)).unwrap();
        assert_eq!(png_size(&bars), (800, 600));

        let curve = dir.path().join("curve.png");
        let series = [(0, 0.1), (100, 0.35), (200, f64::NAN), (300, 0.6)];
        plot_miou_over_frames(&curve, &series, (640, 360)).unwrap();
        assert_eq!(png_size(&curve), (640, 360));

        let modes = dir.path().join("modes.png");
        let rows = [
            ("sf".to_string(), 0.42, 0.47),
            ("svconv".to_string(), 0.68, 0.79),
        ];
        plot_mode_comparison(&modes, &rows, (700, 300)).unwrap();
        assert_eq!(png_size(&modes), (700, 300));
        assert!(matches!(
            plot_mode_comparison(&modes, &[], (700, 300)),
            Err(EvalError::Plot { .. })
        ));

        let missing = dir.path().join("no/such/dir/x.png");
        assert!(matches!(
            plot_miou_over_frames(&missing, &series, (64, 64)),
            Err(EvalError::Plot { .. })
        ));
    }
}
