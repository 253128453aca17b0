//! The plain path against the png crate: the same bytes for every image it takes, `None` for
//! the rest.

use super::*;
use std::io::Cursor;

const LAYOUTS: [Layout; 4] = [Layout::Grey8, Layout::Grey16, Layout::Rgb8, Layout::Rgba8];
const FILTERS: [png::Filter; 7] = [
    png::Filter::NoFilter,
    png::Filter::Sub,
    png::Filter::Up,
    png::Filter::Avg,
    png::Filter::Paeth,
    png::Filter::Adaptive,
    png::Filter::MinEntropy,
];

fn colour_and_depth(layout: Layout) -> (png::ColorType, png::BitDepth) {
    match layout {
        Layout::Grey8 => (png::ColorType::Grayscale, png::BitDepth::Eight),
        Layout::Grey16 => (png::ColorType::Grayscale, png::BitDepth::Sixteen),
        Layout::Rgb8 => (png::ColorType::Rgb, png::BitDepth::Eight),
        Layout::Rgba8 => (png::ColorType::Rgba, png::BitDepth::Eight),
    }
}

/// Deterministic bytes: a gradient with noise, so that every filter has something to predict.
fn image_bytes(len: usize, seed: u64) -> Vec<u8> {
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..len)
        .map(|i| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (i as u64 / 3 + (state & 7)) as u8
        })
        .collect()
}

fn encode(
    (w, h): (u32, u32),
    layout: Layout,
    filter: png::Filter,
    compression: png::Compression,
    data: &[u8],
) -> Vec<u8> {
    let mut bytes = Vec::new();
    let mut encoder = png::Encoder::new(&mut bytes, w, h);
    let (colour, depth) = colour_and_depth(layout);
    encoder.set_color(colour);
    encoder.set_depth(depth);
    encoder.set_compression(compression);
    encoder.set_filter(filter);
    let mut writer = encoder.write_header().unwrap();
    writer.write_image_data(data).unwrap();
    writer.finish().unwrap();
    bytes
}

/// What the reader decoded with before: the png crate, with the transformations it used.
fn png_crate(bytes: &[u8], layout: Layout) -> Result<Vec<u8>, png::DecodingError> {
    let mut decoder = png::Decoder::new(Cursor::new(bytes));
    decoder.set_transformations(match layout {
        Layout::Grey8 | Layout::Grey16 => png::Transformations::IDENTITY,
        Layout::Rgb8 | Layout::Rgba8 => png::Transformations::normalize_to_color8(),
    });
    let mut reader = decoder.read_info()?;
    let mut out = vec![0; reader.output_buffer_size().unwrap()];
    let frame = reader.next_frame(&mut out)?;
    out.truncate(frame.buffer_size());
    Ok(out)
}

/// A chunk's type and data.
type Chunk = ([u8; 4], Vec<u8>);

/// The chunks of a PNG.
fn chunks(bytes: &[u8]) -> Vec<Chunk> {
    let mut rest = &bytes[8..];
    let mut out = Vec::new();
    while !rest.is_empty() {
        let len = be_u32(rest) as usize;
        out.push((rest[4..8].try_into().unwrap(), rest[8..8 + len].to_vec()));
        rest = &rest[12 + len..];
    }
    out
}

/// A PNG of `chunks`, with their CRCs.
fn assemble(chunks: &[Chunk]) -> Vec<u8> {
    let mut bytes = SIGNATURE.to_vec();
    for (kind, data) in chunks {
        bytes.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let start = bytes.len();
        bytes.extend_from_slice(kind);
        bytes.extend_from_slice(data);
        let mut crc = flate2::Crc::new();
        crc.update(&bytes[start..]);
        bytes.extend_from_slice(&crc.sum().to_be_bytes());
    }
    bytes
}

/// `bytes` with its IDAT stream split into chunks of at most `size` bytes.
fn split_idat(bytes: &[u8], size: usize) -> Vec<u8> {
    let all = chunks(bytes);
    let stream: Vec<u8> = all
        .iter()
        .filter(|(k, _)| k == b"IDAT")
        .flat_map(|(_, d)| d.clone())
        .collect();
    let mut out = vec![all[0].clone()];
    out.extend(stream.chunks(size).map(|c| (*b"IDAT", c.to_vec())));
    out.push((*b"IEND", Vec::new()));
    assemble(&out)
}

/// A PNG of `layout` holding `rows` as they are, each led by its filter byte.
fn png_of_rows((w, h): (u32, u32), layout: Layout, rows: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let (colour, depth) = colour_and_depth(layout);
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&w.to_be_bytes());
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[depth as u8, colour as u8, 0, 0, 0]);
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
    z.write_all(rows).unwrap();
    let idat = z.finish().unwrap();
    assemble(&[(*b"IHDR", ihdr), (*b"IDAT", idat), (*b"IEND", Vec::new())])
}

fn plain(bytes: &[u8], size: (u32, u32), layout: Layout) -> Option<Vec<u8>> {
    let mut scratch = PngScratch::default();
    let decoded = scratch.decode_plain(bytes, size, &LAYOUTS)?;
    assert_eq!(decoded, layout);
    Some(scratch.pixels)
}

#[test]
fn every_layout_filter_and_size_decodes_as_the_png_crate_does() {
    let compressions = [
        png::Compression::NoCompression,
        png::Compression::Fastest,
        png::Compression::High,
    ];
    let mut scratch = PngScratch::default();
    for layout in LAYOUTS {
        for size in [(1, 1), (3, 2), (17, 5), (64, 9)] {
            let len = (size.0 * size.1) as usize * layout.bytes_per_pixel();
            for (f, filter) in FILTERS.into_iter().enumerate() {
                for compression in compressions {
                    let data = image_bytes(len, f as u64 + len as u64);
                    let bytes = encode(size, layout, filter, compression, &data);
                    let what = format!("{layout:?} {size:?} {filter:?} {compression:?}");
                    // One scratch for all: a kept inflater must not carry state across images.
                    let got = scratch.decode_plain(&bytes, size, &LAYOUTS);
                    assert_eq!(got, Some(layout), "{what}");
                    assert_eq!(scratch.pixels, data, "{what}");
                    assert_eq!(png_crate(&bytes, layout).unwrap(), data, "{what}");
                }
            }
        }
    }
}

#[test]
fn a_stream_over_many_idat_chunks_is_joined() {
    let data = image_bytes(40 * 7 * 2, 3);
    let whole = encode(
        (40, 7),
        Layout::Grey16,
        png::Filter::Paeth,
        png::Compression::High,
        &data,
    );
    for size in [1, 7, 100] {
        let split = split_idat(&whole, size);
        assert!(chunks(&split).len() > 3);
        assert_eq!(plain(&split, (40, 7), Layout::Grey16), Some(data.clone()));
    }
}

#[test]
fn the_rows_above_and_left_of_the_image_are_zero_for_every_filter() {
    // Two 2x2 grey-16 rows per filter type, raw: filters read past the edges as zeros.
    for filter in 0..5u8 {
        let rows = [filter, 1, 2, 3, 4, filter, 250, 6, 7, 255];
        let bytes = png_of_rows((2, 2), Layout::Grey16, &rows);
        let expected = png_crate(&bytes, Layout::Grey16).unwrap();
        assert_eq!(plain(&bytes, (2, 2), Layout::Grey16), Some(expected));
    }
}

#[test]
fn what_the_plain_path_does_not_take_is_left_to_the_png_crate() {
    let size = (5, 3);
    let data = image_bytes(15, 1);
    let good = encode(
        size,
        Layout::Grey8,
        png::Filter::Sub,
        png::Compression::Fast,
        &data,
    );
    assert_eq!(plain(&good, size, Layout::Grey8), Some(data.clone()));
    let mut all = chunks(&good);
    let with = |f: &dyn Fn(&mut Vec<Chunk>)| {
        let mut c = all.clone();
        f(&mut c);
        assemble(&c)
    };
    // (what, bytes, whether the png crate decodes it to `data`)
    let cases: Vec<(&str, Vec<u8>, bool)> = vec![
        (
            "a text chunk",
            with(&|c| c.insert(1, (*b"tEXt", b"k\0v".to_vec()))),
            true,
        ),
        (
            "an unknown ancillary chunk after the data",
            with(&|c| c.insert(2, (*b"prVt", vec![1, 2]))),
            true,
        ),
        ("interlaced", with(&|c| c[0].1[12] = 1), false),
        // Without a PLTE chunk the png crate gives the indices.
        ("palette", with(&|c| c[0].1[9] = 3), true),
        ("no IEND", with(&|c| drop(c.pop())), false),
        ("IEND with data", with(&|c| c[2].1.push(0)), true),
        (
            "a second IDAT run",
            with(&|c| {
                let stream = c[1].1.clone();
                let (first, second) = stream.split_at(stream.len() / 2);
                c[1].1 = first.to_vec();
                c.insert(2, (*b"tEXt", b"k\0v".to_vec()));
                c.insert(3, (*b"IDAT", second.to_vec()));
            }),
            false,
        ),
        (
            "a stream short of the image",
            with(&|c| {
                let rows = [[1u8, 0, 0, 0, 0, 0]; 2].concat();
                c[1].1 = chunks(&png_of_rows((5, 2), Layout::Grey8, &rows))[1]
                    .1
                    .clone();
            }),
            false,
        ),
    ];
    for (what, bytes, png_decodes) in &cases {
        assert_eq!(plain(bytes, size, Layout::Grey8), None, "{what}");
        let by_png = png_crate(bytes, Layout::Grey8);
        assert_eq!(
            by_png.as_ref().ok() == Some(&data),
            *png_decodes,
            "{what}: {by_png:?}"
        );
    }
    let mut bad_crc = good.clone();
    *bad_crc.last_mut().unwrap() ^= 1;
    assert_eq!(plain(&bad_crc, size, Layout::Grey8), None, "IEND CRC");
    let mut trailing = good.clone();
    trailing.push(0);
    assert_eq!(
        plain(&trailing, size, Layout::Grey8),
        None,
        "bytes after IEND"
    );
    assert_eq!(
        plain(&good[..good.len() - 1], size, Layout::Grey8),
        None,
        "truncated"
    );
    assert_eq!(plain(&good, (3, 5), Layout::Grey8), None, "another size");
    let mut scratch = PngScratch::default();
    let rgb_only = [Layout::Rgb8];
    assert_eq!(
        scratch.decode_plain(&good, size, &rgb_only),
        None,
        "a layout not asked for"
    );
    // A stream longer than the image: the png crate ignores the rest.
    let rows = [[0u8, 9, 9, 9, 9, 9]; 4].concat();
    all[1].1 = chunks(&png_of_rows((5, 4), Layout::Grey8, &rows))[1]
        .1
        .clone();
    let long = assemble(&all);
    assert_eq!(plain(&long, size, Layout::Grey8), None, "a long stream");
    assert_eq!(png_crate(&long, Layout::Grey8).unwrap(), [9; 15]);
    // Filter type 5 does not exist.
    let rows = [[5u8, 1, 2, 3, 4, 5], [0; 6], [0; 6]].concat();
    let bytes = png_of_rows(size, Layout::Grey8, &rows);
    assert_eq!(plain(&bytes, size, Layout::Grey8), None, "filter 5");
    assert!(png_crate(&bytes, Layout::Grey8).is_err());
}

#[test]
fn the_zlib_header_is_checked_and_the_adler_32_ignored_as_by_the_png_crate() {
    let size = (4, 4);
    let data = image_bytes(16, 2);
    let good = encode(
        size,
        Layout::Grey8,
        png::Filter::Up,
        png::Compression::High,
        &data,
    );
    let with_stream = |f: &dyn Fn(&mut Vec<u8>)| {
        let mut all = chunks(&good);
        f(&mut all[1].1);
        assemble(&all)
    };
    let bad_adler = with_stream(&|z| *z.last_mut().unwrap() ^= 1);
    assert_eq!(plain(&bad_adler, size, Layout::Grey8), Some(data.clone()));
    assert_eq!(png_crate(&bad_adler, Layout::Grey8).unwrap(), data);
    // Header bytes (CMF, FLG) the png crate refuses: another method, a 64 KiB window, a
    // preset dictionary, wrong check bits.
    for (cmf, flg) in [(0x79, 0x18), (0x88, 0x1c), (0x78, 0xbb), (0x78, 0xdb)] {
        let bytes = with_stream(&|z| z[..2].copy_from_slice(&[cmf, flg]));
        assert_eq!(plain(&bytes, size, Layout::Grey8), None, "{cmf:x} {flg:x}");
        assert!(png_crate(&bytes, Layout::Grey8).is_err(), "{cmf:x} {flg:x}");
    }
}

#[test]
fn mutated_pngs_decode_as_the_png_crate_does_or_are_left_to_it() {
    // Bit flips in the IDAT stream, its CRC repaired, so that they reach the inflater and
    // the unfiltering: whenever the plain path answers, the png crate gives the same bytes.
    let mut seeds = Vec::new();
    for (i, layout) in LAYOUTS.into_iter().enumerate() {
        for (f, filter) in FILTERS.into_iter().enumerate() {
            let size = (9 + i as u32, 4);
            let data = image_bytes(
                (size.0 * size.1) as usize * layout.bytes_per_pixel(),
                f as u64,
            );
            let compression = [png::Compression::Fast, png::Compression::High][f % 2];
            seeds.push((
                size,
                layout,
                encode(size, layout, filter, compression, &data),
            ));
        }
    }
    let (mut answered, mut state) = (0, 0x2545_F491_4F6C_DD1Du64);
    let mut next = |n: usize| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % n as u64) as usize
    };
    let mut scratch = PngScratch::default();
    for case in 0..50_000 {
        let (size, layout, seed) = &seeds[case % seeds.len()];
        let mut all = chunks(seed);
        let stream = &mut all[1].1;
        for _ in 0..1 + next(3) {
            let at = next(stream.len());
            stream[at] ^= 1 << next(8);
        }
        let bytes = assemble(&all);
        if scratch.decode_plain(&bytes, *size, &LAYOUTS).is_some() {
            answered += 1;
            let by_png = png_crate(&bytes, *layout);
            assert_eq!(by_png.ok().as_ref(), Some(&scratch.pixels), "case {case}");
        }
    }
    // About three in five still decode (flips in literals and distances), the rest fail in both.
    assert!(answered > 25_000, "only {answered} mutated images decoded");
}

#[test]
fn the_dataset_pngs_decode_as_the_png_crate_does() {
    let Some(data) = crate::shared_data_dir() else {
        eprintln!("skipping: ../shared/data not found (set SVSEG_SHARED_DATA)");
        return;
    };
    let mut scratch = PngScratch::default();
    let mut count = 0;
    for folder in ["7scenes-redkitchen", "icl-livingroom/depth"] {
        let mut paths: Vec<_> = std::fs::read_dir(data.join(folder))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "png"))
            .collect();
        paths.sort();
        for path in paths {
            let bytes = std::fs::read(&path).unwrap();
            let size = (640, 480);
            let layout = scratch.decode_plain(&bytes, size, &LAYOUTS);
            assert_eq!(layout, Some(Layout::Grey16), "{}", path.display());
            let expected = png_crate(&bytes, Layout::Grey16).unwrap();
            assert!(scratch.pixels == expected, "{}", path.display());
            count += 1;
        }
    }
    assert_eq!(count, 105);
}
