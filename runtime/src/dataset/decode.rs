//! Image decoding into caller-owned buffers: 16-bit depth PNGs, 8- or 16-bit label and
//! confidence PNGs and RGB colour from JPEG (zune-jpeg) or PNG. Plain PNGs go through
//! [`PngScratch`], which keeps its inflater across images; other PNGs through the png crate.
//! Buffers only grow, so a warmed-up reader does not reallocate them (zune-jpeg still
//! allocates its component and row buffers inside each decode: it has no way to keep them).

use super::check_pixel_cap;
use super::error::DatasetError;
use super::plain_png::{Layout, PngScratch};
use std::io::{Cursor, Read};
use std::path::Path;
use zune_jpeg::zune_core::bytestream::ZCursor;
use zune_jpeg::zune_core::colorspace::ColorSpace;
use zune_jpeg::zune_core::options::DecoderOptions;
use zune_jpeg::JpegDecoder;

/// Reads the whole file into `bytes` (cleared first, capacity kept).
pub(crate) fn read_file_into(path: &Path, bytes: &mut Vec<u8>) -> Result<(), DatasetError> {
    bytes.clear();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(bytes))
        .map_err(|e| DatasetError::io(path, e))?;
    Ok(())
}

/// Width and height of a PNG or JPEG held in `bytes`, from its header only; more than
/// `MAX_IMAGE_PIXELS` is `ImageTooLarge`.
pub(crate) fn image_size(path: &Path, bytes: &[u8]) -> Result<(u32, u32), DatasetError> {
    let size = if is_png(bytes) {
        let reader = png_reader(path, bytes, png::Transformations::IDENTITY)?;
        let info = reader.info();
        (info.width, info.height)
    } else if bytes.starts_with(&[0xFF, 0xD8]) {
        jpeg_headers(path, &mut jpeg_decoder(bytes))?
    } else {
        return Err(DatasetError::PixelFormat {
            path: path.to_path_buf(),
            expected: "PNG or JPEG",
            found: "neither signature".into(),
        });
    };
    check_pixel_cap(path, size)?;
    Ok(size)
}

/// Decodes the JPEG headers and returns the image size.
fn jpeg_headers(
    path: &Path,
    decoder: &mut JpegDecoder<ZCursor<&[u8]>>,
) -> Result<(u32, u32), DatasetError> {
    decoder.decode_headers().map_err(|e| jpeg_error(path, e))?;
    let info = decoder
        .info()
        .ok_or_else(|| jpeg_error(path, "no frame header".into()))?;
    Ok((u32::from(info.width), u32::from(info.height)))
}

/// Decodes a 16-bit greyscale PNG (depth, ScanNet label ids) of size `expected` into `out`.
/// `scratch` keeps the big-endian bytes.
pub(crate) fn decode_png_u16(
    path: &Path,
    bytes: &[u8],
    expected: (u32, u32),
    scratch: &mut PngScratch,
    out: &mut Vec<u16>,
) -> Result<(), DatasetError> {
    decode_png_grey(path, bytes, expected, &[png::BitDepth::Sixteen], scratch)?;
    out.clear();
    out.extend(be_u16(&scratch.pixels));
    Ok(())
}

/// Decodes an 8- or 16-bit greyscale PNG of ids (a label map's keys, such as ScanNet's
/// `label-filt/`) of size `expected` into `out`, one `u16` per pixel whatever the bit depth.
pub(crate) fn decode_png_ids(
    path: &Path,
    bytes: &[u8],
    expected: (u32, u32),
    scratch: &mut PngScratch,
    out: &mut Vec<u16>,
) -> Result<(), DatasetError> {
    out.clear();
    match decode_png_grey_8_or_16(path, bytes, expected, scratch)? {
        png::BitDepth::Sixteen => out.extend(be_u16(&scratch.pixels)),
        _ => out.extend(scratch.pixels.iter().map(|&v| u16::from(v))),
    }
    Ok(())
}

/// Decodes an 8- or 16-bit greyscale PNG of class ids of size `expected` into `out`. Class ids
/// are bytes everywhere in the engine, so a 16-bit id above 255 is `LabelOutOfRange` naming the
/// file, never truncated; ids that need mapping go through [`decode_png_ids`] and a label map.
pub(crate) fn decode_png_labels(
    path: &Path,
    bytes: &[u8],
    expected: (u32, u32),
    scratch: &mut PngScratch,
    out: &mut Vec<u8>,
) -> Result<(), DatasetError> {
    out.clear();
    if decode_png_grey_8_or_16(path, bytes, expected, scratch)? != png::BitDepth::Sixteen {
        out.extend_from_slice(&scratch.pixels);
        return Ok(());
    }
    for id in be_u16(&scratch.pixels) {
        let id = u8::try_from(id).map_err(|_| DatasetError::LabelOutOfRange {
            path: path.to_path_buf(),
            id,
        })?;
        out.push(id);
    }
    Ok(())
}

/// Decodes an 8- or 16-bit greyscale confidence PNG of size `expected` into `out` as 0..=255:
/// 8-bit values are kept, 16-bit ones scaled by 255 / 65535 and rounded to nearest, so both
/// ends of the range map to both ends.
pub(crate) fn decode_png_confidence(
    path: &Path,
    bytes: &[u8],
    expected: (u32, u32),
    scratch: &mut PngScratch,
    out: &mut Vec<u8>,
) -> Result<(), DatasetError> {
    out.clear();
    match decode_png_grey_8_or_16(path, bytes, expected, scratch)? {
        png::BitDepth::Sixteen => out.extend(be_u16(&scratch.pixels).map(confidence_from_u16)),
        _ => out.extend_from_slice(&scratch.pixels),
    }
    Ok(())
}

/// A 16-bit confidence scaled to 0..=255, rounded to nearest.
fn confidence_from_u16(value: u16) -> u8 {
    ((u32::from(value) * 255 + 32767) / 65535) as u8
}

/// Big-endian 16-bit samples of PNG rows.
fn be_u16(pixels: &[u8]) -> impl Iterator<Item = u16> + '_ {
    pixels
        .chunks_exact(2)
        .map(|b| u16::from_be_bytes([b[0], b[1]]))
}

/// Decodes an RGB colour image (JPEG, or PNG as in TUM) of size `expected` into `out`.
pub(crate) fn decode_colour(
    path: &Path,
    bytes: &[u8],
    expected: (u32, u32),
    scratch: &mut PngScratch,
    out: &mut Vec<[u8; 3]>,
) -> Result<(), DatasetError> {
    if is_png(bytes) {
        return decode_png_rgb(path, bytes, expected, scratch, out);
    }
    let mut decoder = jpeg_decoder(bytes);
    let (w, h) = jpeg_headers(path, &mut decoder)?;
    check_size(path, expected, (w, h))?;
    out.resize(w as usize * h as usize, [0; 3]);
    decoder
        .decode_into(out.as_flattened_mut())
        .map_err(|e| jpeg_error(path, e))
}

/// An RGB or RGBA PNG (the png crate expands palettes and strips 16 bits) into `out`.
fn decode_png_rgb(
    path: &Path,
    bytes: &[u8],
    expected: (u32, u32),
    scratch: &mut PngScratch,
    out: &mut Vec<[u8; 3]>,
) -> Result<(), DatasetError> {
    let accepted = [Layout::Rgb8, Layout::Rgba8];
    let channels = match scratch.decode_plain(bytes, expected, &accepted) {
        Some(layout) => layout.bytes_per_pixel(),
        None => {
            let mut reader = png_reader(path, bytes, png::Transformations::normalize_to_color8())?;
            let info = reader.info();
            check_size(path, expected, (info.width, info.height))?;
            let channels = match reader.output_color_type().0 {
                png::ColorType::Rgb => 3,
                png::ColorType::Rgba => 4,
                other => return Err(format_error(path, "8-bit RGB or RGBA PNG", other)),
            };
            next_frame(path, &mut reader, &mut scratch.pixels)?;
            channels
        }
    };
    out.clear();
    out.extend(
        scratch
            .pixels
            .chunks_exact(channels)
            .map(|p| [p[0], p[1], p[2]]),
    );
    Ok(())
}

/// An 8- or 16-bit greyscale PNG into `scratch.pixels` (16-bit big-endian); returns its depth.
fn decode_png_grey_8_or_16(
    path: &Path,
    bytes: &[u8],
    expected: (u32, u32),
    scratch: &mut PngScratch,
) -> Result<png::BitDepth, DatasetError> {
    let depths = [png::BitDepth::Eight, png::BitDepth::Sixteen];
    decode_png_grey(path, bytes, expected, &depths, scratch)
}

/// A greyscale PNG of one of `depths` (the first names the error) into `scratch.pixels`, after
/// its header size is checked against `expected`; returns its bit depth.
fn decode_png_grey(
    path: &Path,
    bytes: &[u8],
    expected: (u32, u32),
    depths: &[png::BitDepth],
    scratch: &mut PngScratch,
) -> Result<png::BitDepth, DatasetError> {
    // A depth outside `depths` is an error, which the png crate path below names.
    let plain = scratch.decode_plain(bytes, expected, &[Layout::Grey8, Layout::Grey16]);
    let plain = plain.map(|layout| match layout {
        Layout::Grey16 => png::BitDepth::Sixteen,
        _ => png::BitDepth::Eight,
    });
    if let Some(depth) = plain.filter(|depth| depths.contains(depth)) {
        return Ok(depth);
    }
    let pixels = &mut scratch.pixels;
    let mut reader = png_reader(path, bytes, png::Transformations::IDENTITY)?;
    let info = reader.info();
    check_size(path, expected, (info.width, info.height))?;
    let (colour, depth) = (info.color_type, info.bit_depth);
    if colour != png::ColorType::Grayscale || !depths.contains(&depth) {
        let expected = match depths {
            [png::BitDepth::Sixteen] => "16-bit greyscale PNG",
            _ => "8- or 16-bit greyscale PNG",
        };
        return Err(format_error(path, expected, (colour, depth)));
    }
    next_frame(path, &mut reader, pixels)?;
    Ok(depth)
}

fn next_frame(
    path: &Path,
    reader: &mut png::Reader<Cursor<&[u8]>>,
    pixels: &mut Vec<u8>,
) -> Result<(), DatasetError> {
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| format_error(path, "an image small enough to address", "overflow"))?;
    pixels.resize(size, 0);
    let frame = reader.next_frame(pixels).map_err(|e| png_error(path, e))?;
    pixels.truncate(frame.buffer_size());
    Ok(())
}

fn png_reader<'a>(
    path: &Path,
    bytes: &'a [u8],
    transformations: png::Transformations,
) -> Result<png::Reader<Cursor<&'a [u8]>>, DatasetError> {
    let mut decoder = png::Decoder::new(Cursor::new(bytes));
    decoder.set_transformations(transformations);
    decoder.read_info().map_err(|e| png_error(path, e))
}

/// Strict mode turns zune-jpeg's silent zero-fill of truncated or corrupt scans into errors.
fn jpeg_decoder(bytes: &[u8]) -> JpegDecoder<ZCursor<&[u8]>> {
    let options = DecoderOptions::default()
        .jpeg_set_out_colorspace(ColorSpace::RGB)
        .set_strict_mode(true);
    JpegDecoder::new_with_options(ZCursor::new(bytes), options)
}

fn is_png(bytes: &[u8]) -> bool {
    bytes.starts_with(b"\x89PNG\r\n\x1a\n")
}

/// Checks a header's size against the pixel cap and the stream's size; every decode calls it
/// before its pixel buffer is sized.
fn check_size(path: &Path, expected: (u32, u32), actual: (u32, u32)) -> Result<(), DatasetError> {
    check_pixel_cap(path, actual)?;
    if expected != actual {
        return Err(DatasetError::ImageSize {
            path: path.to_path_buf(),
            expected,
            actual,
        });
    }
    Ok(())
}

fn format_error(path: &Path, expected: &'static str, found: impl std::fmt::Debug) -> DatasetError {
    DatasetError::PixelFormat {
        path: path.to_path_buf(),
        expected,
        found: format!("{found:?}"),
    }
}

fn png_error(path: &Path, source: png::DecodingError) -> DatasetError {
    DatasetError::Png {
        path: path.to_path_buf(),
        source,
    }
}

fn jpeg_error(path: &Path, source: zune_jpeg::errors::DecodeErrors) -> DatasetError {
    DatasetError::Jpeg {
        path: path.to_path_buf(),
        source,
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn bytes_with_neither_signature_are_named_as_such_not_as_a_bad_jpeg() {
        let path = std::path::Path::new("depth/0.png");
        let e = super::image_size(path, b"garbage, not an image").unwrap_err();
        assert_eq!(
            e.to_string(),
            "depth/0.png: expected a PNG or JPEG image, found neither signature"
        );
    }

    use super::*;
    use crate::dataset::test_support::forged_png16;

    /// A greyscale PNG of `w`x`h` holding `values` at `depth` (8 or 16 bits), in memory.
    fn grey_png(w: u32, h: u32, depth: png::BitDepth, values: &[u16]) -> Vec<u8> {
        let data: Vec<u8> = match depth {
            png::BitDepth::Sixteen => values.iter().flat_map(|v| v.to_be_bytes()).collect(),
            _ => values.iter().map(|&v| v as u8).collect(),
        };
        let mut bytes = Vec::new();
        let mut encoder = png::Encoder::new(&mut bytes, w, h);
        encoder.set_color(png::ColorType::Grayscale);
        encoder.set_depth(depth);
        let mut writer = encoder.write_header().unwrap();
        writer.write_image_data(&data).unwrap();
        writer.finish().unwrap();
        bytes
    }

    const P: &str = "labels.png";

    #[test]
    fn labels_read_from_8_and_16_bit_pngs_exactly() {
        let values = [0, 1, 2, 40, 254, 255];
        let (mut scratch, mut out) = (PngScratch::default(), Vec::new());
        for depth in [png::BitDepth::Eight, png::BitDepth::Sixteen] {
            let bytes = grey_png(3, 2, depth, &values);
            decode_png_labels(Path::new(P), &bytes, (3, 2), &mut scratch, &mut out).unwrap();
            assert_eq!(out, [0, 1, 2, 40, 254, 255], "{depth:?}");
        }
    }

    #[test]
    fn a_16_bit_label_above_255_is_an_error_naming_the_file() {
        let bytes = grey_png(2, 2, png::BitDepth::Sixteen, &[3, 7, 256, 1000]);
        let (mut scratch, mut out) = (PngScratch::default(), Vec::new());
        let err = decode_png_labels(Path::new(P), &bytes, (2, 2), &mut scratch, &mut out);
        match err {
            Err(e @ DatasetError::LabelOutOfRange { id: 256, .. }) => {
                assert!(e.to_string().starts_with(P), "{e}")
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn confidence_16_bit_is_scaled_to_0_255_and_8_bit_kept() {
        let values = [0, 65535, 32767, 32768, 257, 128];
        let (mut scratch, mut out) = (PngScratch::default(), Vec::new());
        let bytes = grey_png(6, 1, png::BitDepth::Sixteen, &values);
        decode_png_confidence(Path::new(P), &bytes, (6, 1), &mut scratch, &mut out).unwrap();
        assert_eq!(out, [0, 255, 127, 128, 1, 0]);
        let bytes = grey_png(6, 1, png::BitDepth::Eight, &[0, 255, 127, 128, 1, 9]);
        decode_png_confidence(Path::new(P), &bytes, (6, 1), &mut scratch, &mut out).unwrap();
        assert_eq!(out, [0, 255, 127, 128, 1, 9]);
    }

    #[test]
    fn ids_for_a_label_map_keep_all_16_bits() {
        let (mut scratch, mut ids) = (PngScratch::default(), Vec::new());
        let bytes = grey_png(2, 2, png::BitDepth::Sixteen, &[1, 2, 1357, 65535]);
        decode_png_ids(Path::new(P), &bytes, (2, 2), &mut scratch, &mut ids).unwrap();
        assert_eq!(ids, [1, 2, 1357, 65535]);
        let bytes = grey_png(2, 2, png::BitDepth::Eight, &[1, 2, 22, 255]);
        decode_png_ids(Path::new(P), &bytes, (2, 2), &mut scratch, &mut ids).unwrap();
        assert_eq!(ids, [1, 2, 22, 255]);
    }

    #[test]
    fn a_header_claiming_too_many_pixels_is_refused_before_decoding() {
        let bytes = forged_png16(40000, 40000);
        assert!(bytes.len() < 1024);
        let too_large = |e: &DatasetError| {
            matches!(e, DatasetError::ImageTooLarge { width: 40000, height: 40000, max_pixels, .. }
                if *max_pixels == super::super::MAX_IMAGE_PIXELS)
        };
        let err = image_size(Path::new(P), &bytes).unwrap_err();
        assert!(too_large(&err), "{err}");
        let (mut scratch, mut depth, mut out) = (PngScratch::default(), Vec::new(), Vec::new());
        let err = decode_png_u16(Path::new(P), &bytes, (640, 480), &mut scratch, &mut depth);
        assert!(too_large(&err.unwrap_err()));
        let err = decode_png_labels(Path::new(P), &bytes, (640, 480), &mut scratch, &mut out);
        assert!(too_large(&err.unwrap_err()));
        assert_eq!(
            scratch.pixels.capacity(),
            0,
            "nothing was allocated for the pixels"
        );
        // Within the cap but not the stream's size: ImageSize, still before decoding.
        let err = decode_png_u16(
            Path::new(P),
            &forged_png16(4, 4),
            (640, 480),
            &mut scratch,
            &mut depth,
        );
        assert!(matches!(
            err,
            Err(DatasetError::ImageSize { actual: (4, 4), .. })
        ));
        assert_eq!(scratch.pixels.capacity(), 0);
    }

    #[test]
    fn depth_stays_16_bit_only_and_sizes_are_checked() {
        let (mut scratch, mut depth, mut out) = (PngScratch::default(), Vec::new(), Vec::new());
        let bytes = grey_png(2, 2, png::BitDepth::Eight, &[1, 2, 3, 4]);
        let err = decode_png_u16(Path::new(P), &bytes, (2, 2), &mut scratch, &mut depth);
        assert!(
            matches!(err, Err(DatasetError::PixelFormat { .. })),
            "{err:?}"
        );
        let err = decode_png_labels(Path::new(P), &bytes, (4, 1), &mut scratch, &mut out);
        assert!(
            matches!(
                err,
                Err(DatasetError::ImageSize {
                    expected: (4, 1),
                    actual: (2, 2),
                    ..
                })
            ),
            "{err:?}"
        );
    }
}
