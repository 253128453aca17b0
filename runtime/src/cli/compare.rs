//! `svseg compare <dataset> --modes sf,psf,svconv,... --out DIR`: several modes on one stream,
//! one table (mAcc, mIoU, fps per mode, scored on the reconstructed part and on the whole GT)
//! as `compare.md`, `compare.csv`, `compare.json` and `compare.png`, and the labelled maps side
//! by side (`compare_map_top.png`, `compare_map_oblique.png`: GT, then each mode's prediction
//! above its errors) and the modes' curves over the stream overlaid
//! (`compare_miou_over_frames.png`: mIoU of the reconstructed part and per-frame fps); each
//! mode's own outputs go to `DIR/<mode>/`. The shape of the paper's Tables 1 and 4.

use super::run::{parse_mode, run_stream, stage_ms, StreamArgs};
use super::CliResult;
use crate::eval::pictures::{write_map_pictures, MapPanels};
use crate::eval::plots::{fps_per_frame, plot_miou_over_frames, plot_mode_comparison, StreamCurve};
use crate::eval::ClassList;
use crate::online::RunError;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use svseg_core::segment::Mode;

/// Arguments of `svseg compare`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub stream: StreamArgs,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Comma-separated modes (see `svseg run --mode`).
    #[arg(long, value_delimiter = ',', value_parser = parse_mode, default_value = "sf,psf,maxpool,svconv")]
    pub modes: Vec<Mode>,
}

/// One row of the comparison table.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ModeRow {
    /// Mode name.
    pub mode: String,
    /// mAcc / mIoU over the GT points of the reconstructed part.
    pub macc: f64,
    /// See `macc`.
    pub miou: f64,
    /// mAcc / mIoU over all GT points (never-seen points are misses).
    pub macc_all: f64,
    /// See `macc_all`.
    pub miou_all: f64,
    /// Share of all valid GT points that lie in the reconstructed part.
    pub reconstructed_share: f64,
    /// Median ms per frame of the whole loop and its fps.
    pub median_ms: f64,
    /// 1000 / median_ms.
    pub fps: f64,
    /// 99th percentile ms per frame.
    pub p99_ms: f64,
    /// Share of the reconstructed part's valid GT points predicted as the most frequent class
    /// in neither the GT nor the 2D input (`eval::Invented`).
    pub invented: f64,
    /// That class's name.
    pub invented_class: Option<String>,
    /// Where integration and the network ran (`compute: CPU`, `compute: GPU, <adapter>`).
    pub compute: String,
}

/// Runs every mode and writes the table; returns its rows.
pub fn compare_modes(args: &Args) -> Result<Vec<ModeRow>, RunError> {
    let mut rows = Vec::new();
    let mut pictures = Vec::new();
    let mut curves = Vec::new();
    for &mode in &args.modes {
        let outcome = run_stream(&args.stream.spec(mode), &args.out.join(mode.name()))?;
        let (Some(all), Some(seen)) = (&outcome.confusion, &outcome.confusion_observed) else {
            return Err(format!(
                "{}: no GT points to score against",
                args.stream.dataset.display()
            )
            .into());
        };
        let (median_ms, p99_ms) = stage_ms(&outcome.run.reports, |r| r.total_us);
        let (a, s) = (all.metrics(), seen.metrics());
        let invented = seen.invented(&s, &outcome.run.input_ids);
        let classes = seen.classes().classes();
        let invented_class = invented.class.map(|c| classes[c].name.clone());
        rows.push(ModeRow {
            mode: mode.name().into(),
            macc: s.macc,
            miou: s.miou,
            macc_all: a.macc,
            miou_all: a.miou,
            reconstructed_share: s.valid_points as f64 / a.valid_points.max(1) as f64,
            median_ms,
            fps: if median_ms > 0.0 {
                1e3 / median_ms
            } else {
                0.0
            },
            p99_ms,
            invented: invented.share,
            invented_class,
            compute: super::run::compute_line(outcome.run.engine.compute()),
        });
        pictures.push((mode.name(), outcome.pictures));
        let fps = fps_per_frame(outcome.run.reports.iter().map(|r| r.total_us));
        curves.push((mode.name(), outcome.run.miou_over_frames, fps));
    }
    write_table(&args.out, &rows)?;
    let columns: Vec<(&str, &MapPanels)> = pictures.iter().map(|(m, p)| (*m, p)).collect();
    write_map_pictures(&args.out, "compare_map", &columns, &ClassList::scannet20())?;
    let curves: Vec<StreamCurve> = curves
        .iter()
        .map(|(name, miou, fps)| StreamCurve { name, miou, fps })
        .collect();
    plot_miou_over_frames(
        &args.out.join("compare_miou_over_frames.png"),
        &curves,
        (1000, 500),
    )?;
    Ok(rows)
}

/// `compare.md`, `compare.csv`, `compare.json`, `compare.png`.
fn write_table(out: &Path, rows: &[ModeRow]) -> Result<(), RunError> {
    let mut md = String::from(
        "| mode | mAcc | mIoU | mAcc (all GT) | mIoU (all GT) | invented % | median ms | fps | p99 ms |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    let mut csv = String::from(
        "mode,macc,miou,macc_all,miou_all,invented,invented_class,median_ms,fps,p99_ms\n",
    );
    for r in rows {
        let class = r.invented_class.as_deref().unwrap_or("");
        writeln!(
            md,
            "| {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} {} | {:.2} | {:.1} | {:.2} |",
            r.mode,
            100.0 * r.macc,
            100.0 * r.miou,
            100.0 * r.macc_all,
            100.0 * r.miou_all,
            100.0 * r.invented,
            class,
            r.median_ms,
            r.fps,
            r.p99_ms
        )?;
        writeln!(
            csv,
            "{},{:.6},{:.6},{:.6},{:.6},{:.6},{},{:.3},{:.2},{:.3}",
            r.mode,
            r.macc,
            r.miou,
            r.macc_all,
            r.miou_all,
            r.invented,
            class,
            r.median_ms,
            r.fps,
            r.p99_ms
        )?;
    }
    md.push_str("\nmAcc/mIoU in %, on the GT points of the reconstructed part; \"all GT\" counts never-seen points as misses; \"invented\": the share of the reconstructed part's points predicted as the most frequent class in neither the GT nor the 2D input.\n");
    std::fs::write(out.join("compare.md"), md)?;
    std::fs::write(out.join("compare.csv"), csv)?;
    std::fs::write(
        out.join("compare.json"),
        serde_json::to_string_pretty(rows)?,
    )?;
    let plot: Vec<(String, f64, f64)> = rows
        .iter()
        .map(|r| (r.mode.clone(), r.miou, r.macc))
        .collect();
    plot_mode_comparison(
        &out.join("compare.png"),
        &plot,
        (800, 120 + 40 * rows.len() as u32),
    )?;
    Ok(())
}

/// Runs the command and prints the table.
pub fn run(args: &Args) -> CliResult {
    let rows = compare_modes(args)?;
    print!("{}", std::fs::read_to_string(args.out.join("compare.md"))?);
    for row in &rows {
        println!("{}: {}", row.mode, row.compute);
    }
    Ok(())
}
