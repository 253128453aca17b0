//! `write_map_pictures`: PNG pictures of a labelled map, so a run can be judged by looking at
//! it: an orthographic top-down view and one oblique view of the labelled mesh in the class
//! colours with a legend and, with ground truth, the same views of the GT points and of the
//! errors at them (correct / wrong / unlabelled) side by side. `compare` puts one column per
//! mode in the same picture.
//!
//! Panels are drawn by [`raster::rasterise`](super::raster::rasterise); every panel of a
//! picture shares one framing (from the GT points when there are some, else from the mesh), so
//! columns line up and modes can be compared pixel by pixel. World z is up, as in ScanNet and
//! the procedural rooms: geometry more than [`CUT_ABOVE_FLOOR_M`] above the floor is dropped
//! and faces turned away from the viewer are culled, so the ceiling does not hide the room.
//! Text uses the bundled font of [`plots`](super::plots).

use super::plots::{font_registered, FONT_FAMILY};
use super::raster::{rasterise, Bounds, Canvas, Geometry, OrthoCamera};
use super::{io_error, ClassList, EvalError, Result};
use crate::points::LabelledPoints;
use plotters::prelude::*;
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use svseg_core::extract::Mesh;

/// Geometry higher than this above the floor (metres) is left out of every view: about eye
/// height plus a little, so walls and tall furniture keep their shape while a ceiling, lamps
/// and anything hanging from it do not cover the room.
pub const CUT_ABOVE_FLOOR_M: f32 = 2.1;

/// Colour of a point or vertex with no label, or a GT point of a class that is not scored.
pub const NO_LABEL_RGB: [u8; 3] = [214, 214, 214];
/// Error panel: the predicted label equals the GT label.
pub const CORRECT_RGB: [u8; 3] = [46, 204, 113];
/// Error panel: another class was predicted.
pub const WRONG_RGB: [u8; 3] = [231, 60, 48];
/// Error panel: nothing was predicted there (never reconstructed, or no label yet).
pub const UNLABELLED_RGB: [u8; 3] = [90, 90, 90];

const BACKGROUND: [u8; 3] = [255, 255, 255];
/// Size of one panel, pixels.
const PANEL: (u32, u32) = (600, 480);
const TITLE_H: u32 = 34;
const CAPTION_H: u32 = 24;
const LEGEND_W: u32 = 200;
const ROW_H: i32 = 17;

/// The two views of every map picture.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    /// Straight down, north (+y) up: the floor plan.
    TopDown,
    /// From the −x −y corner, 40° below the horizon: walls and furniture in relief.
    Oblique,
}

impl View {
    /// Both views, in file order.
    pub const ALL: [View; 2] = [View::TopDown, View::Oblique];

    /// The file-name part (`map_top.png`, `map_oblique.png`).
    pub fn name(self) -> &'static str {
        match self {
            View::TopDown => "top",
            View::Oblique => "oblique",
        }
    }

    fn title(self) -> &'static str {
        match self {
            View::TopDown => "top-down view",
            View::Oblique => "oblique view",
        }
    }

    /// Viewing direction and image up hint.
    fn direction(self) -> ([f32; 3], [f32; 3]) {
        match self {
            View::TopDown => ([0.0, 0.0, -1.0], [0.0, 1.0, 0.0]),
            View::Oblique => {
                let (el, az) = (40f32.to_radians(), 45f32.to_radians());
                let h = el.cos();
                ([h * az.cos(), h * az.sin(), -el.sin()], [0.0, 0.0, 1.0])
            }
        }
    }
}

/// The framing every panel of a picture shares: the scene's extent (robust to a few stray
/// points) and the height above which geometry is dropped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Framing {
    bounds: Bounds,
    cut_z: f32,
}

impl Framing {
    /// Framing of a scene from its points: per axis the 0.2 % to 99.8 % quantiles, the floor
    /// at the lower z quantile; `None` without finite points.
    pub fn of(points: &[[f32; 3]]) -> Option<Self> {
        let finite: Vec<[f32; 3]> = points
            .iter()
            .filter(|p| p.iter().all(|c| c.is_finite()))
            .copied()
            .collect();
        Bounds::of(&finite)?;
        let quantiles = |k: usize| {
            let mut v: Vec<f32> = finite.iter().map(|p| p[k]).collect();
            let at = |v: &mut [f32], q: f64| {
                let i = ((v.len() - 1) as f64 * q).round() as usize;
                *v.select_nth_unstable_by(i, f32::total_cmp).1
            };
            (at(&mut v, 0.002), at(&mut v, 0.998))
        };
        let (x, y, z) = (quantiles(0), quantiles(1), quantiles(2));
        let cut_z = z.0 + CUT_ABOVE_FLOOR_M;
        Some(Framing {
            bounds: Bounds {
                min: [x.0, y.0, z.0],
                max: [x.1, y.1, z.1.min(cut_z)],
            },
            cut_z,
        })
    }

    fn camera(&self, view: View) -> Option<OrthoCamera> {
        let (forward, up) = view.direction();
        OrthoCamera::framing(forward, up, &self.bounds, PANEL, 0.03)
    }
}

/// Panels of one run, one per view: the labelled mesh and, with GT, the GT points and the
/// errors at them.
#[derive(Debug, Clone)]
pub struct MapPanels {
    /// The predicted labels on the mesh, per view of [`View::ALL`].
    pub prediction: Vec<Canvas>,
    /// GT labels and errors at the GT points, per view, when there is GT.
    pub truth: Option<(Vec<Canvas>, Vec<Canvas>)>,
}

/// The colour of a class id (see [`NO_LABEL_RGB`] for the rest).
pub fn class_rgb(classes: &ClassList, id: u32) -> [u8; 3] {
    classes
        .index_of(id)
        .and_then(|i| classes.classes().get(i))
        .map_or(NO_LABEL_RGB, |c| c.rgb)
}

/// The error colour of a GT point: not scored, correct, unlabelled or wrong.
pub fn error_rgb(classes: &ClassList, gt: u32, predicted: u32) -> [u8; 3] {
    match () {
        _ if classes.index_of(gt).is_none() => NO_LABEL_RGB,
        _ if predicted == gt => CORRECT_RGB,
        _ if predicted == 0 => UNLABELLED_RGB,
        _ => WRONG_RGB,
    }
}

/// Renders the panels of a run: `mesh` with its vertex labels and, with `truth` (GT points and
/// the predicted label at each), the GT and error views. Framed on the GT when given, else on
/// the mesh; `framing` overrides both (to line up several runs).
pub fn render_map_panels(
    mesh: &Mesh,
    truth: Option<(&LabelledPoints, &[u32])>,
    classes: &ClassList,
    framing: Option<Framing>,
) -> MapPanels {
    let framing = framing
        .or_else(|| truth.and_then(|(gt, _)| Framing::of(&gt.positions_m)))
        .or_else(|| Framing::of(&mesh.positions));
    let colours: Vec<[u8; 3]> = mesh
        .labels
        .iter()
        .map(|&l| class_rgb(classes, u32::from(l)))
        .collect();
    let triangles = |_: &OrthoCamera| Geometry::Triangles {
        positions: &mesh.positions,
        triangles: &mesh.triangles,
        colours: &colours,
    };
    let prediction = View::ALL
        .iter()
        .map(|&v| render(framing, v, triangles))
        .collect();
    let truth = truth.map(|(gt, predicted)| {
        let spacing = point_spacing_m(&gt.positions_m);
        let labels: Vec<[u8; 3]> = gt.labels.iter().map(|&l| class_rgb(classes, l)).collect();
        let errors: Vec<[u8; 3]> = gt
            .labels
            .iter()
            .enumerate()
            .map(|(i, &l)| error_rgb(classes, l, predicted.get(i).copied().unwrap_or(0)))
            .collect();
        let panels = |colours: &[[u8; 3]]| -> Vec<Canvas> {
            let splats = |camera: &OrthoCamera| Geometry::Splats {
                positions: &gt.positions_m,
                normals: gt.normals.as_deref(),
                colours,
                radius_px: splat_radius_px(spacing, camera.px_per_m()),
            };
            View::ALL
                .iter()
                .map(|&v| render(framing, v, splats))
                .collect()
        };
        (panels(&labels), panels(&errors))
    });
    MapPanels { prediction, truth }
}

/// One panel: `geometry` (which may depend on the camera's scale) in `view` of `framing`.
fn render<'a>(
    framing: Option<Framing>,
    view: View,
    geometry: impl Fn(&OrthoCamera) -> Geometry<'a>,
) -> Canvas {
    let mut canvas = Canvas::new(PANEL.0, PANEL.1, BACKGROUND);
    if let Some((f, camera)) = framing.and_then(|f| Some((f, f.camera(view)?))) {
        rasterise(&mut canvas, &camera, &geometry(&camera), f.cut_z);
    }
    canvas
}

/// Typical distance between neighbouring surface points, metres: a surface crossing a cell of
/// side c covers about c² of it, so n points in k occupied cells are √(k c² / n) apart.
fn point_spacing_m(points: &[[f32; 3]]) -> f32 {
    const CELL_M: f32 = 0.1;
    let cells: HashSet<[i32; 3]> = points
        .iter()
        .map(|p| p.map(|c| (c / CELL_M).floor() as i32))
        .collect();
    if points.is_empty() {
        return CELL_M;
    }
    (cells.len() as f32 * CELL_M * CELL_M / points.len() as f32).sqrt()
}

/// A square just wide enough that neighbouring points leave no holes.
fn splat_radius_px(spacing_m: f32, px_per_m: f32) -> u32 {
    (0.5 * spacing_m * px_per_m).ceil().clamp(0.0, 8.0) as u32
}

/// Writes one PNG per view, `<dir>/<stem>_<view>.png`, returns their paths. `columns` are
/// (title, panels) per run: one run with GT gives GT | prediction | errors side by side;
/// several runs give the GT and one prediction per run in the first row and each run's errors
/// under its prediction.
pub fn write_map_pictures(
    dir: &Path,
    stem: &str,
    columns: &[(&str, &MapPanels)],
    classes: &ClassList,
) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    for (v, view) in View::ALL.iter().enumerate() {
        let path = dir.join(format!("{stem}_{}.png", view.name()));
        let truth = columns
            .first()
            .and_then(|(_, p)| p.truth.as_ref())
            .and_then(|(gt, _)| gt.get(v));
        let mut rows: Vec<Vec<Option<(String, &Canvas)>>> = vec![Vec::new()];
        if let Some(gt) = truth {
            rows[0].push(Some(("ground truth".into(), gt)));
        }
        let single = columns.len() == 1;
        if !single && truth.is_some() {
            rows.push(vec![None]);
        }
        for (title, panels) in columns {
            let Some(prediction) = panels.prediction.get(v) else {
                continue;
            };
            rows[0].push(Some((format!("{title}: prediction"), prediction)));
            if let Some(errors) = panels.truth.as_ref().and_then(|(_, e)| e.get(v)) {
                let row = if single { 0 } else { 1 };
                if let Some(r) = rows.get_mut(row) {
                    r.push(Some((format!("{title}: errors"), errors)));
                }
            }
        }
        let title = format!("labelled map, {}", view.title());
        write_grid(&path, &title, &rows, classes, truth.is_some())?;
        written.push(path);
    }
    Ok(written)
}

/// Lays panels out in rows under a title, with the legend on the right, and writes the PNG.
fn write_grid(
    path: &Path,
    title: &str,
    rows: &[Vec<Option<(String, &Canvas)>>],
    classes: &ClassList,
    with_errors: bool,
) -> Result<()> {
    font_registered(path)?;
    let err = |e: &dyn std::fmt::Display| EvalError::Plot {
        path: path.into(),
        message: e.to_string(),
    };
    let columns = rows.iter().map(Vec::len).max().unwrap_or(0).max(1) as u32;
    let cell_h = CAPTION_H + PANEL.1;
    let width = columns * PANEL.0 + LEGEND_W;
    let legend_h = (classes.len() as u32 + 8) * ROW_H as u32 + 20;
    let height = TITLE_H + (rows.len().max(1) as u32 * cell_h).max(legend_h);
    let mut buffer = vec![255u8; width as usize * height as usize * 3];
    for (r, row) in rows.iter().enumerate() {
        for (c, cell) in row.iter().enumerate() {
            if let Some((_, canvas)) = cell {
                let x0 = c as u32 * PANEL.0;
                let y0 = TITLE_H + r as u32 * cell_h + CAPTION_H;
                blit(&mut buffer, width, canvas, x0, y0);
            }
        }
    }
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (width, height)).into_drawing_area();
        let text = |size: u32| (FONT_FAMILY, size).into_font().color(&BLACK);
        root.draw_text(title, &text(20), (10, 6))
            .map_err(|e| err(&e))?;
        for (r, row) in rows.iter().enumerate() {
            for (c, cell) in row.iter().enumerate() {
                if let Some((caption, _)) = cell {
                    let x = (c as u32 * PANEL.0 + 10) as i32;
                    let y = (TITLE_H + r as u32 * cell_h + 3) as i32;
                    root.draw_text(caption, &text(15), (x, y))
                        .map_err(|e| err(&e))?;
                }
            }
        }
        let x = (columns * PANEL.0 + 8) as i32;
        let mut y = TITLE_H as i32;
        let entry = |rgb: [u8; 3], label: &str, y: &mut i32| -> Result<()> {
            let swatch = Rectangle::new(
                [(x, *y + 2), (x + 14, *y + 15)],
                RGBColor(rgb[0], rgb[1], rgb[2]).filled(),
            );
            root.draw(&swatch).map_err(|e| err(&e))?;
            root.draw_text(label, &text(13), (x + 20, *y + 2))
                .map_err(|e| err(&e))?;
            *y += ROW_H;
            Ok(())
        };
        for c in classes.classes() {
            entry(c.rgb, &c.name, &mut y)?;
        }
        entry(NO_LABEL_RGB, "no label / not scored", &mut y)?;
        if with_errors {
            y += ROW_H / 2;
            root.draw_text("errors", &text(14), (x, y))
                .map_err(|e| err(&e))?;
            y += ROW_H;
            entry(CORRECT_RGB, "correct", &mut y)?;
            entry(WRONG_RGB, "wrong class", &mut y)?;
            entry(UNLABELLED_RGB, "unlabelled (not seen)", &mut y)?;
        }
        root.present().map_err(|e| err(&e))?;
    }
    let file = std::fs::File::create(path).map_err(io_error(path))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(|e| err(&e))?;
    writer.write_image_data(&buffer).map_err(|e| err(&e))?;
    writer.finish().map_err(|e| err(&e))
}

/// Copies `canvas` into the RGB `buffer` of row length `width` at (x0, y0), clipped.
fn blit(buffer: &mut [u8], width: u32, canvas: &Canvas, x0: u32, y0: u32) {
    let w = canvas.width() as usize;
    for (row, pixels) in canvas.pixels().chunks(w.max(1)).enumerate() {
        let start = ((y0 as usize + row) * width as usize + x0 as usize) * 3;
        let Some(dst) = buffer.get_mut(start..start + pixels.len() * 3) else {
            continue;
        };
        for (d, p) in dst.chunks_exact_mut(3).zip(pixels) {
            d.copy_from_slice(p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The legend shows every class colour exactly (unshaded), and the picture has the layout's
    /// size: one row of GT | prediction | errors for one run.
    #[test]
    fn a_picture_of_a_labelled_floor_has_its_legend_and_layout() {
        let dir = tempfile::tempdir().unwrap();
        let classes = ClassList::scannet20();
        // A 2 m × 2 m floor of two triangles labelled floor (2).
        let mesh = Mesh {
            positions: vec![
                [0.0, 0.0, 0.0],
                [2.0, 0.0, 0.0],
                [2.0, 2.0, 0.0],
                [0.0, 2.0, 0.0],
            ],
            colours: vec![[0; 3]; 4],
            labels: vec![2; 4],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        };
        let gt = LabelledPoints {
            positions_m: (0..400)
                .map(|i| {
                    [
                        0.05 + 0.1 * (i % 20) as f32,
                        0.05 + 0.1 * (i / 20) as f32,
                        0.0,
                    ]
                })
                .collect(),
            colours: vec![[0; 3]; 400],
            normals: Some(vec![[0.0, 0.0, 1.0]; 400]),
            labels: (0..400).map(|i| if i < 200 { 2 } else { 1 }).collect(),
        };
        let predicted = vec![2; 400];
        let panels = render_map_panels(&mesh, Some((&gt, &predicted)), &classes, None);
        let paths =
            write_map_pictures(dir.path(), "map", &[("maxpool", &panels)], &classes).unwrap();
        assert_eq!(paths.len(), 2);
        for path in &paths {
            let decoder =
                png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
            let mut reader = decoder.read_info().unwrap();
            let mut data = vec![0; reader.output_buffer_size().unwrap()];
            let info = reader.next_frame(&mut data).unwrap();
            assert_eq!(
                (info.width, info.height),
                (3 * PANEL.0 + LEGEND_W, TITLE_H + CAPTION_H + PANEL.1)
            );
            let colours: HashSet<[u8; 3]> =
                data.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
            for c in classes.classes() {
                assert!(colours.contains(&c.rgb), "{}: {:?}", c.name, c.rgb);
            }
            for rgb in [CORRECT_RGB, WRONG_RGB, UNLABELLED_RGB] {
                assert!(colours.contains(&rgb));
            }
        }
        // Top-down, the floor faces the light nearly head-on: most of the prediction panel is
        // the shaded floor colour.
        let top = &panels.prediction[0];
        let floor = classes.classes()[1].rgb;
        let drawn = top.pixels().iter().filter(|&&p| p != BACKGROUND).count();
        assert!(drawn > 100_000, "{drawn}");
        assert!(top
            .pixels()
            .iter()
            .filter(|&&p| p != BACKGROUND)
            .all(|p| p.iter().zip(floor).all(|(&a, b)| a <= b)));
        // Half the GT points are walls predicted as floor: wrong, the rest correct.
        let (_, errors) = panels.truth.as_ref().unwrap();
        let count = |rgb: [u8; 3]| {
            errors[0]
                .pixels()
                .iter()
                .filter(|&&p| p.iter().zip(rgb).all(|(&a, b)| a <= b) && p != BACKGROUND)
                .count()
        };
        assert!(count(CORRECT_RGB) > 10_000 && count(WRONG_RGB) > 10_000);
    }

    #[test]
    fn error_colours_follow_the_scoring() {
        let classes = ClassList::scannet20();
        assert_eq!(error_rgb(&classes, 0, 5), NO_LABEL_RGB);
        assert_eq!(
            error_rgb(&classes, 13, 13),
            NO_LABEL_RGB,
            "13 is not scored"
        );
        assert_eq!(error_rgb(&classes, 5, 5), CORRECT_RGB);
        assert_eq!(error_rgb(&classes, 5, 0), UNLABELLED_RGB);
        assert_eq!(error_rgb(&classes, 5, 7), WRONG_RGB);
        assert_eq!(class_rgb(&classes, 5), [188, 189, 34]);
        assert_eq!(class_rgb(&classes, 0), NO_LABEL_RGB);
        assert_eq!(splat_radius_px(0.02, 100.0), 1);
        assert_eq!(splat_radius_px(0.02, 80.0), 1);
        let grid: Vec<[f32; 3]> = (0..10_000)
            .map(|i| [0.02 * (i % 100) as f32, 0.02 * (i / 100) as f32, 0.0])
            .collect();
        let s = point_spacing_m(&grid);
        assert!((0.015..0.03).contains(&s), "{s}");
    }
}
