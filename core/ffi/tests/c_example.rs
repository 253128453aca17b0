//! The C example against the Rust command line: the first frames of 7-Scenes decoded to raw
//! files (depth, registered colour and pose exactly as the 7-Scenes reader gives them, plus
//! synthetic 2D labels and confidences, as 7-Scenes has none), `examples/c/fuse_7scenes.c`
//! compiled with the system C compiler and `-Wall -Wextra -Werror` against the static library
//! and run on them, and `svseg run --mode psf --labels DIR` on the same frames with the same
//! labels as PNGs: the C program's labelled surface must equal the CLI's `mesh.ply`, point
//! for point (positions, colours, labels). The C run uses 1 thread, the CLI 2.

use clap::Parser;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use svseg_runtime::dataset::{self, FrameBuffers};

const FRAMES: usize = 10;
const VOXEL_SIZE_M: f32 = 0.02;
const MAX_BLOCKS: u32 = 8192;
const KEYFRAME_EVERY: u32 = 2;

/// The 7-Scenes frames; CI has them, so there a missing folder fails the test.
fn seven_scenes() -> Option<PathBuf> {
    let dir = svseg_runtime::shared_data_dir().map(|d| d.join("7scenes-redkitchen"));
    match dir.filter(|d| d.is_dir()) {
        Some(dir) => Some(dir),
        None if std::env::var_os("CI").is_some() => {
            panic!("../shared/data/7scenes-redkitchen is missing (CI has it)")
        }
        None => {
            eprintln!("skipped: ../shared/data/7scenes-redkitchen not found");
            None
        }
    }
}

/// Synthetic 2D labels: a ScanNet-20 class per 0.3 m depth band, a confidence per pixel.
fn synthetic_labels(depth: &[u16], width: usize) -> (Vec<u8>, Vec<u8>) {
    const CLASSES: [u8; 20] = [
        1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 14, 16, 24, 28, 33, 34, 36, 39,
    ];
    let ids = depth
        .iter()
        .map(|&d| match d {
            0 => 0,
            d => CLASSES[(d as usize / 300) % CLASSES.len()],
        })
        .collect();
    let confidence = (0..depth.len())
        .map(|i| 128 + ((i % width) * 7 + (i / width) * 3) as u8 % 127)
        .collect();
    (ids, confidence)
}

fn write_png8(path: &Path, width: u32, height: u32, values: &[u8]) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut encoder = png::Encoder::new(file, width, height);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Eight);
    encoder
        .write_header()
        .unwrap()
        .write_image_data(values)
        .unwrap();
}

/// Decodes the first frames into `raw` (the C program's input) and the labels into
/// `labels` (the CLI's `--labels DIR`).
fn decode(dataset: &Path, raw: &Path, labels: &Path) {
    let mut sequence = dataset::open(dataset, None).unwrap();
    let (k, unit) = (sequence.intrinsics(), sequence.depth_unit_m());
    let mut meta = std::fs::File::create(raw.join("stream.txt")).unwrap();
    writeln!(
        meta,
        "{} {} {} {} {} {} {} {FRAMES} {VOXEL_SIZE_M} {MAX_BLOCKS} {KEYFRAME_EVERY}",
        k.width, k.height, k.fx, k.fy, k.cx, k.cy, unit
    )
    .unwrap();
    let mut buffers = FrameBuffers::new();
    for i in 0..FRAMES {
        sequence.read_frame(i, &mut buffers).unwrap();
        let file = |ext: &str| raw.join(format!("{i:06}.{ext}"));
        let depth: Vec<u8> = buffers.depth.iter().flat_map(|d| d.to_le_bytes()).collect();
        std::fs::write(file("depth"), depth).unwrap();
        std::fs::write(file("rgb"), buffers.colour.as_flattened()).unwrap();
        let (ids, confidence) = synthetic_labels(&buffers.depth, k.width as usize);
        std::fs::write(file("labels"), &ids).unwrap();
        std::fs::write(file("conf"), &confidence).unwrap();
        write_png8(&labels.join(format!("{i}.png")), k.width, k.height, &ids);
        write_png8(
            &labels.join(format!("{i}-conf.png")),
            k.width,
            k.height,
            &confidence,
        );
        // The pose file's numbers as the reader parses them (f64), row-major.
        let text = std::fs::read_to_string(dataset.join(format!("frame-{i:06}.pose.txt"))).unwrap();
        let pose: Vec<u8> = text
            .split_whitespace()
            .flat_map(|t| t.parse::<f64>().unwrap().to_le_bytes())
            .collect();
        assert_eq!(pose.len(), 16 * 8, "frame {i}: a 4x4 pose");
        std::fs::write(file("pose"), pose).unwrap();
    }
}

/// The static library of this build: the newest `libsvseg_ffi*.a` in the test's `deps/`
/// folder (where `cargo test` leaves it) or beside it (where `cargo build` puts it).
fn static_library() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let deps = exe.parent().unwrap();
    let candidates = [deps, deps.parent().unwrap()]
        .into_iter()
        .flat_map(|dir| std::fs::read_dir(dir).unwrap())
        .map(|entry| entry.unwrap().path())
        .filter(|p| {
            let name = p.file_name().unwrap().to_string_lossy();
            name.starts_with("libsvseg_ffi") && name.ends_with(".a")
        });
    candidates
        .max_by_key(|p| p.metadata().unwrap().modified().unwrap())
        .expect("libsvseg_ffi.a is built with the tests")
}

/// Compiles the example; `None` (with a message) when there is no C compiler.
fn compile_example(out: &Path) -> Option<PathBuf> {
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    if Command::new(&cc).arg("--version").output().is_err() {
        eprintln!("skipped: no C compiler ({cc})");
        return None;
    }
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let exe = out.join("fuse_7scenes");
    let status = Command::new(&cc)
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-I"])
        .arg(crate_dir.join("include"))
        .arg(crate_dir.join("examples/c/fuse_7scenes.c"))
        .arg(static_library())
        .args(["-lpthread", "-ldl", "-lm", "-o"])
        .arg(&exe)
        .status()
        .unwrap();
    assert!(status.success(), "the C example does not compile");
    Some(exe)
}

/// The surface the C program wrote: positions, colours, labels.
fn read_c_surface(path: &Path) -> (Vec<[f32; 3]>, Vec<[u8; 3]>, Vec<u8>) {
    let bytes = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let (points, rest) = bytes[8..].split_at(12 * n);
    let (colours, labels) = rest.split_at(3 * n);
    assert_eq!(labels.len(), n, "file length");
    let points = points
        .chunks_exact(12)
        .map(|p| [0, 4, 8].map(|o| f32::from_le_bytes(p[o..o + 4].try_into().unwrap())))
        .collect();
    let colours = colours
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    (points, colours, labels.to_vec())
}

#[derive(Parser)]
struct Run {
    #[command(flatten)]
    args: svseg_runtime::cli::run::Args,
}

#[test]
fn c_example_matches_the_command_line() {
    let Some(dataset) = seven_scenes() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let (raw, labels, cli_out) = (
        tmp.path().join("raw"),
        tmp.path().join("labels"),
        tmp.path().join("cli"),
    );
    std::fs::create_dir_all(&raw).unwrap();
    std::fs::create_dir_all(&labels).unwrap();
    decode(&dataset, &raw, &labels);
    let Some(exe) = compile_example(tmp.path()) else {
        return;
    };
    let surface = tmp.path().join("surface.bin");
    let output = Command::new(&exe)
        .arg(&raw)
        .arg(&surface)
        .arg("1")
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "the C example failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let (points, colours, point_labels) = read_c_surface(&surface);

    let args = [
        "run".as_ref(),
        dataset.as_os_str(),
        "--out".as_ref(),
        cli_out.as_os_str(),
        "--mode".as_ref(),
        "psf".as_ref(),
        "--labels".as_ref(),
        labels.as_os_str(),
        "--voxel-size-m".as_ref(),
        VOXEL_SIZE_M.to_string().as_ref(),
        "--max-blocks".as_ref(),
        MAX_BLOCKS.to_string().as_ref(),
        "--keyframe-every".as_ref(),
        KEYFRAME_EVERY.to_string().as_ref(),
        "--frames".as_ref(),
        FRAMES.to_string().as_ref(),
        "--threads".as_ref(),
        "2".as_ref(),
    ]
    .map(std::ffi::OsStr::to_os_string);
    let run = Run::parse_from(args);
    svseg_runtime::cli::run::run(&run.args).unwrap();
    let mesh = svseg_runtime::points::read_points(&cli_out.join("mesh.ply")).unwrap();

    assert!(points.len() > 10_000, "{} surface points", points.len());
    assert_eq!(points.len(), mesh.positions_m.len(), "surface point counts");
    assert!(points == mesh.positions_m, "positions differ");
    assert!(colours == mesh.colours, "colours differ");
    let cli_labels: Vec<u8> = mesh.labels.iter().map(|&l| l as u8).collect();
    let labelled = point_labels.iter().filter(|&&l| l != 0).count();
    assert!(labelled > points.len() / 2, "{labelled} labelled points");
    assert!(point_labels == cli_labels, "labels differ");
    eprintln!(
        "{} surface points, {labelled} labelled, equal to svseg run's",
        points.len()
    );
}
