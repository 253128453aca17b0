//! The pictures and curves of a run, end to end on a short procedural stream: `run` and
//! `compare` write them, they decode as PNG and the legend's class colours are in them, and the
//! curve over the stream has a sample every `eval_every` frames.

use std::collections::HashSet;
use std::path::Path;
use svseg::core::segment::Mode;
use svseg::runtime::cli::run::run_stream;
use svseg::runtime::eval::ClassList;
use svseg::runtime::online::{observed_miou, score, RunSpec};

/// Width, height and the set of colours of a PNG.
fn read_png(path: &Path) -> (u32, u32, HashSet<[u8; 3]>) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap();
    let mut data = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut data).unwrap();
    let step = info.color_type.samples();
    let colours = data[..info.buffer_size()]
        .chunks_exact(step)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    (info.width, info.height, colours)
}

/// A 12-frame run scored every 5 frames: the map pictures with every legend colour, the
/// curves (samples after frames 5 and 10, and the final score at 12) and the stacked stage
/// times; the in-run samples score exactly what the final scoring does.
#[test]
fn a_run_writes_the_map_pictures_and_the_curves_over_the_stream() {
    let tmp = tempfile::tempdir().unwrap();
    let stream = crate::room_stream(tmp.path(), 2, 12);
    let mut spec = RunSpec::new(stream, Mode::MaxPool);
    spec.voxel_size_m = 0.04;
    spec.threads = Some(2);
    spec.eval_every = 5;
    let out = tmp.path().join("run");
    let outcome = run_stream(&spec, &out).unwrap();
    assert!(outcome.pictures.truth.is_some());
    let frames: Vec<u32> = outcome
        .run
        .miou_over_frames
        .iter()
        .map(|&(f, _)| f)
        .collect();
    assert_eq!(frames, [5, 10, 12]);
    assert_eq!(outcome.run.evaluations, 2);
    let classes = ClassList::scannet20();
    let (gt, labels) = (outcome.run.gt.as_ref().unwrap(), outcome.run.labels());
    let (_, seen) = score(&classes, gt, &labels).unwrap();
    let sampled = observed_miou(&classes, gt, &labels).unwrap();
    assert_eq!(sampled, seen.metrics().miou);
    assert_eq!(outcome.run.miou_over_frames[2].1, sampled);
    for plot in ["miou_over_frames.png", "stage_times.png"] {
        let (w, h, _) = read_png(&out.join(plot));
        assert_eq!((w, h), (900, 450), "{plot}");
    }
    for view in ["top", "oblique"] {
        let (w, h, colours) = read_png(&out.join(format!("map_{view}.png")));
        // GT | prediction | errors and the legend.
        assert!(w > 3 * 500 && h > 400, "{view}: {w} × {h}");
        for c in classes.classes() {
            assert!(colours.contains(&c.rgb), "{view}: {} missing", c.name);
        }
    }
}
