//! PNG charts of an evaluation: per-class IoU bars, mIoU per mode, the curves over a stream
//! (mIoU of the reconstructed part, sampled by the caller every few frames, with per-frame fps:
//! the paper's Fig. 7) and the per-stage time of every frame, stacked.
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

/// Line colours of the runs of a chart, then of the stages of a stacked chart (Tableau 10).
const SERIES_RGB: [(u8, u8, u8); 10] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
];

fn series_colour(i: usize) -> RGBColor {
    let (r, g, b) = SERIES_RGB[i % SERIES_RGB.len()];
    RGBColor(r, g, b)
}

/// One run's curves over its stream.
#[derive(Debug, Clone, Copy)]
pub struct StreamCurve<'a> {
    /// The run's name in the legend (its mode).
    pub name: &'a str,
    /// (frames processed, mIoU of the part reconstructed so far).
    pub miou: &'a [(u32, f64)],
    /// (frame, frames per second of that frame alone).
    pub fps: &'a [(u32, f64)],
}

/// Per-frame fps of a run's reports: frame i + 1 (frames processed) against 10⁶ / its
/// microseconds.
pub fn fps_per_frame(total_us: impl IntoIterator<Item = u64>) -> Vec<(u32, f64)> {
    total_us
        .into_iter()
        .enumerate()
        .map(|(i, us)| (i as u32 + 1, 1e6 / us.max(1) as f64))
        .collect()
}

/// mIoU of the reconstructed part (left axis, 0..1, thick lines with markers) and per-frame
/// fps (right axis, thin pale lines) against frames processed, one colour per run, so how
/// accuracy grows and what it costs read off one chart (the paper's Fig. 7 and its timing).
/// The fps axis ends at the 98th percentile (fast frames of a near-empty map would flatten the
/// rest); faster frames are drawn at the top. Non-finite samples are skipped.
pub fn plot_miou_over_frames(
    path: &Path,
    curves: &[StreamCurve<'_>],
    size_px: (u32, u32),
) -> Result<()> {
    font_registered(path)?;
    let err = |e: &dyn std::fmt::Display| plot_error(path, e);
    let last_frame = curves
        .iter()
        .flat_map(|c| c.miou.iter().chain(c.fps))
        .map(|&(f, _)| f)
        .max()
        .unwrap_or(0)
        .max(1);
    let mut fps: Vec<f64> = curves
        .iter()
        .flat_map(|c| c.fps.iter().map(|&(_, v)| v))
        .filter(|v| v.is_finite())
        .collect();
    fps.sort_unstable_by(f64::total_cmp);
    let fps_top = fps
        .get(((fps.len() as f64 - 1.0) * 0.98).round().max(0.0) as usize)
        .map_or(1.0, |&v| (v * 1.05).max(1.0));
    let root = BitMapBackend::new(path, size_px).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let x_range = 0f64..f64::from(last_frame);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "mIoU of the reconstructed part and fps over the stream",
            (FONT_FAMILY, 20),
        )
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .right_y_label_area_size(56)
        .build_cartesian_2d(x_range.clone(), 0f64..1f64)
        .map_err(|e| err(&e))?
        .set_secondary_coord(x_range, 0f64..fps_top);
    chart
        .configure_mesh()
        .x_desc("frame")
        .x_label_formatter(&|f| format!("{f:.0}"))
        .y_desc("mIoU (reconstructed part)")
        .label_style((FONT_FAMILY, 13))
        .draw()
        .map_err(|e| err(&e))?;
    chart
        .configure_secondary_axes()
        .y_desc("fps (per frame)")
        .label_style((FONT_FAMILY, 13))
        .draw()
        .map_err(|e| err(&e))?;
    for (i, curve) in curves.iter().enumerate() {
        let colour = series_colour(i);
        let fps = curve
            .fps
            .iter()
            .filter(|(_, v)| v.is_finite())
            .map(|&(f, v)| (f64::from(f), v.min(fps_top)));
        chart
            .draw_secondary_series(LineSeries::new(fps, colour.mix(0.35).stroke_width(1)))
            .map_err(|e| err(&e))?
            .label(format!("{} fps", curve.name))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour.mix(0.35).stroke_width(1))
            });
        let points: Vec<(f64, f64)> = curve
            .miou
            .iter()
            .filter(|(_, m)| m.is_finite())
            .map(|&(f, m)| (f64::from(f), m))
            .collect();
        chart
            .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))
            .map_err(|e| err(&e))?
            .label(format!("{} mIoU", curve.name))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
            });
        chart
            .draw_series(
                points
                    .into_iter()
                    .map(|p| Circle::new(p, 2, colour.filled())),
            )
            .map_err(|e| err(&e))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .label_font((FONT_FAMILY, 13))
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))
}

/// The time of every frame split into its stages, stacked (pipeline order from the bottom),
/// milliseconds against frame: where each frame's time went and how it grows with the map.
/// `per_frame_us[i][s]` is frame i's microseconds in stage `stages[s]`.
pub fn plot_stage_times(
    path: &Path,
    title: &str,
    stages: &[&str],
    per_frame_us: &[Vec<u64>],
    size_px: (u32, u32),
) -> Result<()> {
    font_registered(path)?;
    let err = |e: &dyn std::fmt::Display| plot_error(path, e);
    let totals: Vec<f64> = per_frame_us
        .iter()
        .map(|f| f.iter().sum::<u64>() as f64 / 1e3)
        .collect();
    let top = totals.iter().copied().fold(0.0, f64::max).max(0.1) * 1.05;
    let frames = per_frame_us.len().max(1) as f64;
    let root = BitMapBackend::new(path, size_px).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT_FAMILY, 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(0f64..frames, 0f64..top)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("frame")
        .x_label_formatter(&|f| format!("{f:.0}"))
        .y_desc("ms per frame")
        .label_style((FONT_FAMILY, 13))
        .draw()
        .map_err(|e| err(&e))?;
    let mut below = vec![0f64; per_frame_us.len()];
    for (s, name) in stages.iter().enumerate() {
        let colour = series_colour(s);
        let rects: Vec<Rectangle<(f64, f64)>> = per_frame_us
            .iter()
            .zip(below.iter_mut())
            .enumerate()
            .map(|(i, (frame, y0))| {
                let ms = frame.get(s).copied().unwrap_or(0) as f64 / 1e3;
                let rect = Rectangle::new(
                    [(i as f64, *y0), (i as f64 + 1.0, *y0 + ms)],
                    colour.filled(),
                );
                *y0 += ms;
                rect
            })
            .collect();
        chart
            .draw_series(rects)
            .map_err(|e| err(&e))?
            .label(*name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled()));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .label_font((FONT_FAMILY, 13))
        .draw()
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
        let fps = fps_per_frame([5000, 0, 20_000, 7000]);
        assert_eq!(fps[0], (1, 200.0));
        assert_eq!(fps[1], (2, 1e6), "a 0 µs frame counts as 1 µs");
        let curves = [
            StreamCurve {
                name: "sf",
                miou: &series,
                fps: &fps,
            },
            StreamCurve {
                name: "svconv",
                miou: &series[1..],
                fps: &fps[2..],
            },
        ];
        plot_miou_over_frames(&curve, &curves, (640, 360)).unwrap();
        assert_eq!(png_size(&curve), (640, 360));
        let stacked = dir.path().join("stages.png");
        let times = vec![vec![1000, 2000, 0], vec![1500, 2500, 300], vec![]];
        plot_stage_times(&stacked, "t", &["a", "b", "c"], &times, (640, 360)).unwrap();
        assert_eq!(png_size(&stacked), (640, 360));
        plot_stage_times(&stacked, "t", &["a"], &[], (640, 360)).unwrap();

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
            plot_miou_over_frames(&missing, &curves, (64, 64)),
            Err(EvalError::Plot { .. })
        ));
    }
}
