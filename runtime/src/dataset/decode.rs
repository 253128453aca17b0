//! Image decoding into caller-owned buffers: 16-bit depth and 8-bit label PNGs (png crate) and
//! RGB colour from JPEG (zune-jpeg) or PNG. Buffers only grow, so a warmed-up reader does not
//! reallocate them (the decoders keep small internal tables of their own per call).

use super::error::DatasetError;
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

/// Width and height of a PNG or JPEG held in `bytes`, from its header only.
pub(crate) fn image_size(path: &Path, bytes: &[u8]) -> Result<(u32, u32), DatasetError> {
    if is_png(bytes) {
        let reader = png_reader(path, bytes, png::Transformations::IDENTITY)?;
        let info = reader.info();
        return Ok((info.width, info.height));
    }
    jpeg_headers(path, &mut jpeg_decoder(bytes))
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
/// `pixels` is scratch for the big-endian bytes.
pub(crate) fn decode_png_u16(
    path: &Path,
    bytes: &[u8],
    expected: (u32, u32),
    pixels: &mut Vec<u8>,
    out: &mut Vec<u16>,
) -> Result<(), DatasetError> {
    decode_png_grey(path, bytes, expected, png::BitDepth::Sixteen, pixels)?;
    out.clear();
    out.extend(
        pixels
            .chunks_exact(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]])),
    );
    Ok(())
}

/// Decodes an 8-bit greyscale PNG (class ids, confidences) of size `expected` into `out`.
pub(crate) fn decode_png_u8(
    path: &Path,
    bytes: &[u8],
    expected: (u32, u32),
    out: &mut Vec<u8>,
) -> Result<(), DatasetError> {
    decode_png_grey(path, bytes, expected, png::BitDepth::Eight, out)
}

/// Decodes an RGB colour image (JPEG, or PNG as in TUM) of size `expected` into `out`.
pub(crate) fn decode_colour(
    path: &Path,
    bytes: &[u8],
    expected: (u32, u32),
    pixels: &mut Vec<u8>,
    out: &mut Vec<[u8; 3]>,
) -> Result<(), DatasetError> {
    if is_png(bytes) {
        return decode_png_rgb(path, bytes, expected, pixels, out);
    }
    let mut decoder = jpeg_decoder(bytes);
    let (w, h) = jpeg_headers(path, &mut decoder)?;
    check_size(path, expected, (w, h))?;
    out.resize(w as usize * h as usize, [0; 3]);
    decoder
        .decode_into(out.as_flattened_mut())
        .map_err(|e| jpeg_error(path, e))
}

fn decode_png_rgb(
    path: &Path,
    bytes: &[u8],
    expected: (u32, u32),
    pixels: &mut Vec<u8>,
    out: &mut Vec<[u8; 3]>,
) -> Result<(), DatasetError> {
    let mut reader = png_reader(path, bytes, png::Transformations::normalize_to_color8())?;
    let info = reader.info();
    check_size(path, expected, (info.width, info.height))?;
    let channels = match reader.output_color_type().0 {
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        other => return Err(format_error(path, "8-bit RGB or RGBA PNG", other)),
    };
    next_frame(path, &mut reader, pixels)?;
    out.clear();
    out.extend(pixels.chunks_exact(channels).map(|p| [p[0], p[1], p[2]]));
    Ok(())
}

fn decode_png_grey(
    path: &Path,
    bytes: &[u8],
    expected: (u32, u32),
    depth: png::BitDepth,
    pixels: &mut Vec<u8>,
) -> Result<(), DatasetError> {
    let mut reader = png_reader(path, bytes, png::Transformations::IDENTITY)?;
    let info = reader.info();
    check_size(path, expected, (info.width, info.height))?;
    let found = (info.color_type, info.bit_depth);
    if found != (png::ColorType::Grayscale, depth) {
        let expected = match depth {
            png::BitDepth::Sixteen => "16-bit greyscale PNG",
            _ => "8-bit greyscale PNG",
        };
        return Err(format_error(path, expected, found));
    }
    next_frame(path, &mut reader, pixels)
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

fn check_size(path: &Path, expected: (u32, u32), actual: (u32, u32)) -> Result<(), DatasetError> {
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
