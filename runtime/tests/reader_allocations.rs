//! Readers decode into buffers kept across frames: reading a frame again allocates only what
//! the image decoders allocate inside each call, which their APIs give no way to keep
//! (counted by a global allocator, so this binary holds only these tests, serialised by a
//! mutex).

use std::path::Path;
use svseg_runtime::dataset::{self, FrameBuffers, Sequence};

#[path = "../../tests/common/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::{allocations, serial};

/// Allocations of one png 0.18 decode: its zlib state (three boxes), chunk buffer and row
/// buffer, which grows once.
const PNG_DECODER: usize = 6;
/// Huffman tables the inflater (fdeflate) allocates for the long codes of a frame's
/// compressed blocks: 7 for 7-Scenes frame 0, with a margin of one.
const INFLATE_TABLES: usize = 8;
/// Allocations of one zune-jpeg 0.5 decode of a 4:2:0 colour JPEG (components, coefficient
/// rows, four upsampling rows per component, upsampler scratch); fewer without subsampling.
const JPEG_DECODE: usize = 17;

/// Reads `index` once to grow the buffers, then again counting; returns the second count.
fn allocations_of_a_second_read(sequence: &mut dyn Sequence, index: usize) -> usize {
    let mut buffers = FrameBuffers::new();
    sequence.read_frame(index, &mut buffers).unwrap();
    let before = allocations();
    sequence.read_frame(index, &mut buffers).unwrap();
    allocations() - before
}

#[test]
fn a_seven_scenes_frame_read_again_allocates_only_inside_the_decoders() {
    let _serial = serial();
    let Some(data) = svseg_runtime::shared_data_dir() else {
        eprintln!("skipping: ../shared/data not found (set SVSEG_SHARED_DATA)");
        return;
    };
    let mut sequence = dataset::open(&data.join("7scenes-redkitchen"), None).unwrap();
    // One depth PNG, one colour JPEG; paths, file bytes, pose text and pixels are reused.
    let n = allocations_of_a_second_read(sequence.as_mut(), 0);
    assert!(
        n <= PNG_DECODER + INFLATE_TABLES + JPEG_DECODE,
        "{n} allocations"
    );
}

#[test]
fn a_labelled_frame_read_again_allocates_only_inside_the_decoders() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let stream = dir.path().join("stream");
    write_labelled_stream(&stream);
    let mut sequence = dataset::open(&stream, None).unwrap();
    assert!(sequence.len() >= 2);
    // Depth, GT labels, 2D labels and confidences are PNGs; colour is a JPEG.
    let n = allocations_of_a_second_read(sequence.as_mut(), 1);
    assert!(
        n <= 4 * PNG_DECODER + INFLATE_TABLES + JPEG_DECODE,
        "{n} allocations"
    );
}

/// A small ScanNet-export stream with every label folder, as `svseg synth` writes it.
fn write_labelled_stream(out: &Path) {
    let args = svseg_runtime::cli::synth::Args {
        seed: 1,
        out: out.to_path_buf(),
        frames: 2,
        profile: svseg_runtime::synth::segmenter::Profile::Typical,
        gt_spacing_m: 0.5,
        path: None,
        fps: 30,
        width: 64,
        height: 48,
    };
    svseg_runtime::cli::synth::run(&args).unwrap();
}
