//! PNG decoding with state kept from image to image, for the plain PNGs RGB-D datasets hold:
//! one non-interlaced 8- or 16-bit greyscale, 8-bit RGB or 8-bit RGBA image stored as IHDR,
//! IDAT..., IEND. The png crate builds a new decoder for every image (its inflater's tables,
//! chunk and row buffers) and cannot reset one for another image, so it allocates about six
//! blocks plus Huffman tables per image. Here the IDAT data goes through one kept
//! `flate2::Decompress` (miniz_oxide, reset per image, as the `.sens` reader does) straight into
//! the kept pixel buffer, and the rows are unfiltered in place: no allocation once the buffers
//! have grown. Anything else (other chunks, interlacing, palettes, a CRC that does not match, a
//! stream that does not inflate to exactly the image) is left to the png crate, which then
//! decodes it or names the error exactly as before; so this path only ever answers for images
//! the png crate decodes, with the same bytes (tests compare the two).

use super::MAX_IMAGE_PIXELS;
use flate2::{Decompress, FlushDecompress, Status};

const SIGNATURE: &[u8; 8] = b"\x89PNG\r\n\x1a\n";

/// Decoded PNG pixels and the state that fills them, kept across images.
#[derive(Debug, Default)]
pub(crate) struct PngScratch {
    /// Decoded pixel bytes as the png crate gives them (16-bit samples big-endian).
    pub(crate) pixels: Vec<u8>,
    /// The IDAT payloads joined, when an image splits its stream over several chunks.
    joined: Vec<u8>,
    /// Made with the first PNG, then reset (not rebuilt) for each image.
    inflater: Option<Decompress>,
}

impl Clone for PngScratch {
    /// Scratch carries nothing between images that a copy needs: a clone starts empty.
    fn clone(&self) -> Self {
        Self::default()
    }
}

/// Sample layouts the plain path decodes, by PNG colour type and bit depth.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Layout {
    Grey8,
    Grey16,
    Rgb8,
    Rgba8,
}

impl Layout {
    fn from_header(colour_type: u8, bit_depth: u8) -> Option<Self> {
        Some(match (colour_type, bit_depth) {
            (0, 8) => Self::Grey8,
            (0, 16) => Self::Grey16,
            (2, 8) => Self::Rgb8,
            (6, 8) => Self::Rgba8,
            _ => return None,
        })
    }

    /// Bytes per pixel, which is also the distance PNG filters look back.
    pub(crate) fn bytes_per_pixel(self) -> usize {
        match self {
            Self::Grey8 => 1,
            Self::Grey16 => 2,
            Self::Rgb8 => 3,
            Self::Rgba8 => 4,
        }
    }
}

impl PngScratch {
    /// Decodes `bytes` into `pixels` when it is a plain PNG of size `expected` with one of the
    /// `accepted` layouts, and returns that layout; `None` leaves the image to the png crate
    /// (`pixels` then holds nothing of use).
    pub(crate) fn decode_plain(
        &mut self,
        bytes: &[u8],
        expected: (u32, u32),
        accepted: &[Layout],
    ) -> Option<Layout> {
        let mut rest = bytes.strip_prefix(SIGNATURE)?;
        let (kind, ihdr) = next_chunk(&mut rest)?;
        if &kind != b"IHDR" || ihdr.len() != 13 {
            return None;
        }
        let size = (be_u32(&ihdr[0..4]), be_u32(&ihdr[4..8]));
        let layout = Layout::from_header(ihdr[9], ihdr[8])?;
        // Compression and filter method 0, no interlacing.
        let plain = ihdr[10..13] == [0, 0, 0];
        let pixel_count = (size.0 as usize).checked_mul(size.1 as usize)?;
        if !plain || size != expected || pixel_count == 0 || pixel_count > MAX_IMAGE_PIXELS {
            return None;
        }
        if !accepted.contains(&layout) {
            return None;
        }
        let compressed = self.idat_stream(rest)?;
        let row = size.0 as usize * layout.bytes_per_pixel();
        let height = size.1 as usize;
        let filtered_len = (row + 1) * height;
        self.pixels.clear();
        self.pixels.resize(filtered_len, 0);
        let zlib = match compressed {
            Idat::One(data) => data,
            Idat::Joined => &self.joined,
        };
        let deflate = zlib_body(zlib)?;
        let inflater = self.inflater.get_or_insert_with(|| Decompress::new(false));
        inflater.reset(false);
        // One call with `Finish` on a fresh stream inflates straight into the pixel buffer;
        // a stream longer or shorter than the image is left to the png crate.
        let status = inflater
            .decompress(deflate, &mut self.pixels, FlushDecompress::Finish)
            .ok()?;
        if status != Status::StreamEnd || inflater.total_out() != filtered_len as u64 {
            return None;
        }
        unfilter_rows(&mut self.pixels, row, height, layout.bytes_per_pixel())?;
        Some(layout)
    }

    /// Walks the chunks after IHDR: one run of IDAT chunks, then an empty IEND ending the file.
    /// Returns the IDAT stream, or `None` for any other chunk, a CRC mismatch or a truncated
    /// file.
    fn idat_stream<'a>(&mut self, mut rest: &'a [u8]) -> Option<Idat<'a>> {
        let (kind, first) = next_chunk(&mut rest)?;
        if &kind != b"IDAT" {
            return None;
        }
        let mut idat = Idat::One(first);
        loop {
            let (kind, data) = next_chunk(&mut rest)?;
            if &kind != b"IDAT" {
                let ends = &kind == b"IEND" && data.is_empty() && rest.is_empty();
                return ends.then_some(idat);
            }
            if let Idat::One(first) = idat {
                self.joined.clear();
                self.joined.extend_from_slice(first);
                idat = Idat::Joined;
            }
            self.joined.extend_from_slice(data);
        }
    }
}

/// Where the IDAT stream is: in the file bytes, or joined in the scratch.
enum Idat<'a> {
    One(&'a [u8]),
    Joined,
}

/// The next chunk of `rest` (type and data) once its CRC matches; `rest` moves past it.
fn next_chunk<'a>(rest: &mut &'a [u8]) -> Option<([u8; 4], &'a [u8])> {
    let len = be_u32(rest.get(..4)?);
    // The PNG limit on a chunk's length, which the png crate enforces too.
    if len > i32::MAX as u32 {
        return None;
    }
    let len = len as usize;
    let chunk = rest.get(4..len.checked_add(12)?)?;
    let (typed, crc) = chunk.split_at(4 + len);
    let mut sum = flate2::Crc::new();
    sum.update(typed);
    if sum.sum() != be_u32(crc) {
        return None;
    }
    *rest = &rest[len + 12..];
    let (kind, data) = typed.split_at(4);
    Some((kind.try_into().ok()?, data))
}

/// The deflate stream inside a zlib stream, after the header checks the png crate's inflater
/// (fdeflate) makes: deflate with a window of at most 32 KiB, no preset dictionary, header
/// check bits right. The Adler-32 at the end is not read, as the png crate does not by default.
fn zlib_body(zlib: &[u8]) -> Option<&[u8]> {
    let (&[cmf, flg], body) = zlib.split_first_chunk::<2>()?;
    let ok = cmf & 0x0f == 8
        && cmf >> 4 <= 7
        && flg & 0x20 == 0
        && (u16::from(cmf) << 8 | u16::from(flg)) % 31 == 0;
    ok.then_some(body)
}

/// A big-endian `u32` from the first four bytes (callers pass at least four).
fn be_u32(bytes: &[u8]) -> u32 {
    u32::from_be_bytes([bytes[0], bytes[1], bytes[2], bytes[3]])
}

/// Undoes the row filters in place and drops the filter bytes: row `i` moves from
/// `i * (row + 1) + 1` to `i * row`, then is unfiltered against row `i - 1` already in place.
/// `None` for a filter type PNG does not define.
fn unfilter_rows(buf: &mut Vec<u8>, row: usize, height: usize, bpp: usize) -> Option<()> {
    for i in 0..height {
        let start = i * (row + 1);
        let filter = buf[start];
        buf.copy_within(start + 1..start + 1 + row, i * row);
        let (done, rest) = buf.split_at_mut(i * row);
        let previous = i.checked_sub(1).map(|p| &done[p * row..]);
        let current = &mut rest[..row];
        match bpp {
            1 => unfilter_row::<1>(filter, previous, current),
            2 => unfilter_row::<2>(filter, previous, current),
            3 => unfilter_row::<3>(filter, previous, current),
            _ => unfilter_row::<4>(filter, previous, current),
        }?;
    }
    buf.truncate(row * height);
    Some(())
}

/// PNG filter types 0-4 (None, Sub, Up, Average, Paeth) on a row of `N`-byte pixels; the row
/// above the first is zeros. Each pixel's `N` bytes go together, so the loop carries only the
/// pixel to the left (and the one above it) and the compiler keeps them in registers.
fn unfilter_row<const N: usize>(filter: u8, previous: Option<&[u8]>, row: &mut [u8]) -> Option<()> {
    let pixels = row.chunks_exact_mut(N);
    let mut left = [0u8; N];
    match (filter, previous) {
        (0, _) | (2, None) => {}
        // Paeth with a zero row above picks the left byte, as Sub does.
        (1, _) | (4, None) => {
            for pixel in pixels {
                for (x, l) in pixel.iter_mut().zip(&mut left) {
                    *x = x.wrapping_add(*l);
                    *l = *x;
                }
            }
        }
        (2, Some(up)) => {
            for (x, &u) in row.iter_mut().zip(up) {
                *x = x.wrapping_add(u);
            }
        }
        (3, None) => {
            for pixel in pixels {
                for (x, l) in pixel.iter_mut().zip(&mut left) {
                    *x = x.wrapping_add(*l / 2);
                    *l = *x;
                }
            }
        }
        (3, Some(up)) => {
            for (pixel, above) in pixels.zip(up.chunks_exact(N)) {
                for ((x, l), &b) in pixel.iter_mut().zip(&mut left).zip(above) {
                    let mean = (u16::from(*l) + u16::from(b)) / 2;
                    *x = x.wrapping_add(mean as u8);
                    *l = *x;
                }
            }
        }
        (4, Some(up)) => {
            let (mut a, mut c) = ([0i16; N], [0i16; N]);
            for (pixel, above) in pixels.zip(up.chunks_exact(N)) {
                for i in 0..N {
                    let b = i16::from(above[i]);
                    let x = pixel[i].wrapping_add(paeth(a[i], b, c[i]));
                    pixel[i] = x;
                    a[i] = i16::from(x);
                    c[i] = b;
                }
            }
        }
        _ => return None,
    }
    Some(())
}

/// The PNG Paeth predictor: whichever of left `a`, above `b` and upper-left `c` is nearest to
/// `a + b - c`, ties going to `a`, then `b`. This is stb_image's equivalent form (public
/// domain, also the png crate's on x86-64): two selects on a threshold, free of branches and
/// with a short dependency on `a`, which carries from pixel to pixel.
fn paeth(a: i16, b: i16, c: i16) -> u8 {
    let threshold = c * 3 - (a + b);
    let (lo, hi) = (a.min(b), a.max(b));
    let t0 = if hi <= threshold { lo } else { c };
    let t1 = if threshold <= lo { hi } else { t0 };
    t1 as u8
}

#[cfg(test)]
mod tests;
