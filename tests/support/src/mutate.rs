//! Mutations of a valid seed: bit flips, byte overwrites, truncation, insertion, removal,
//! duplication, header-field extremes (0, u32::MAX, NaN, ...) at the format's header offsets,
//! and text tokens (`nan`, `1e39`, huge integers, stray separators) for the text formats.
//! PNG seeds can have their chunk CRCs repaired afterwards, so mutations reach the decoder
//! instead of stopping at the checksum.

use proptest::prelude::*;

/// One edit; positions are taken modulo the input length.
#[derive(Debug, Clone)]
pub enum Mutation {
    Flip { at: u32, bit: u8 },
    Set { at: u32, byte: u8 },
    Truncate { at: u32 },
    Insert { at: u32, bytes: Vec<u8> },
    Remove { at: u32, len: u8 },
    Duplicate { at: u32, len: u8 },
    Extreme { at: u32, hot: bool, value: u8 },
    Token { at: u32, token: u8, replace: bool },
}

/// A case: a few edits, and whether to repair checksums after them.
pub type Case = (Vec<Mutation>, bool);

pub fn case_strategy() -> impl Strategy<Value = Case> {
    let mutation =
        prop_oneof![
            (any::<u32>(), 0u8..8).prop_map(|(at, bit)| Mutation::Flip { at, bit }),
            (any::<u32>(), any::<u8>()).prop_map(|(at, byte)| Mutation::Set { at, byte }),
            any::<u32>().prop_map(|at| Mutation::Truncate { at }),
            (any::<u32>(), prop::collection::vec(any::<u8>(), 1..16))
                .prop_map(|(at, bytes)| Mutation::Insert { at, bytes }),
            (any::<u32>(), any::<u8>()).prop_map(|(at, len)| Mutation::Remove { at, len }),
            (any::<u32>(), any::<u8>()).prop_map(|(at, len)| Mutation::Duplicate { at, len }),
            (any::<u32>(), any::<bool>(), any::<u8>())
                .prop_map(|(at, hot, value)| Mutation::Extreme { at, hot, value }),
            (any::<u32>(), any::<u8>(), any::<bool>())
                .prop_map(|(at, token, replace)| Mutation::Token { at, token, replace }),
        ];
    (prop::collection::vec(mutation, 1..6), any::<bool>())
}

/// Field values that break size and range assumptions, as bytes (both endiannesses).
fn extreme(value: u8) -> Vec<u8> {
    let v = [
        0u32.to_le_bytes().to_vec(),
        u32::MAX.to_le_bytes().to_vec(),
        (i32::MAX as u32).to_be_bytes().to_vec(),
        0x8000_0000u32.to_be_bytes().to_vec(),
        f32::NAN.to_le_bytes().to_vec(),
        f32::INFINITY.to_le_bytes().to_vec(),
        f32::NAN.to_be_bytes().to_vec(),
        65535u32.to_be_bytes().to_vec(),
        40000u32.to_be_bytes().to_vec(),
        u64::MAX.to_le_bytes().to_vec(),
        1u32.to_be_bytes().to_vec(),
        1u32.to_le_bytes().to_vec(),
        (1u64 << 40).to_le_bytes().to_vec(),
        1e30f32.to_le_bytes().to_vec(),
        (-1.0f32).to_le_bytes().to_vec(),
        f64::NAN.to_le_bytes().to_vec(),
    ];
    v[value as usize % v.len()].clone()
}

const TOKENS: &[&str] = &[
    "nan",
    "inf",
    "-inf",
    "1e39",
    "1e-45",
    "-0",
    "99999999999999999999999",
    " ",
    "\n",
    "\n\n",
    "0",
    "-1",
    "1e30",
    "1e-30",
    "18446744073709551616",
    "4294967301",
    "3.7",
    "#",
    "\t",
    "\u{feff}",
    "\0",
    "1 2 3 4",
    "\r\n",
    "é",
    "-9223372036854775809",
    "0x10",
    "{",
    "\"",
    "]",
];

/// The seed with `case` applied.
pub fn apply(seed: &[u8], case: &Case, hot: &[usize], repair: Repair) -> Vec<u8> {
    let mut b = seed.to_vec();
    for m in &case.0 {
        let at = |at: u32, len: usize| at as usize % (len + 1);
        match m {
            Mutation::Flip { at: a, bit } if !b.is_empty() => {
                let i = *a as usize % b.len();
                b[i] ^= 1 << bit;
            }
            Mutation::Set { at: a, byte } if !b.is_empty() => {
                let i = *a as usize % b.len();
                b[i] = *byte;
            }
            Mutation::Truncate { at: a } => {
                let i = at(*a, b.len());
                b.truncate(i);
            }
            Mutation::Insert { at: a, bytes } => {
                let i = at(*a, b.len());
                b.splice(i..i, bytes.iter().copied());
            }
            Mutation::Remove { at: a, len } => {
                let i = at(*a, b.len());
                let end = (i + *len as usize).min(b.len());
                b.drain(i..end);
            }
            Mutation::Duplicate { at: a, len } => {
                let i = at(*a, b.len());
                let end = (i + *len as usize).min(b.len());
                let chunk = b[i..end].to_vec();
                b.splice(i..i, chunk);
            }
            Mutation::Extreme {
                at: a,
                hot: h,
                value,
            } => {
                let i = if *h && !hot.is_empty() {
                    hot[*a as usize % hot.len()]
                } else {
                    at(*a, b.len())
                };
                for (k, v) in extreme(*value).into_iter().enumerate() {
                    if let Some(x) = b.get_mut(i + k) {
                        *x = v;
                    }
                }
            }
            Mutation::Token {
                at: a,
                token,
                replace,
            } => {
                let i = at(*a, b.len());
                let t = TOKENS[*token as usize % TOKENS.len()].as_bytes();
                if *replace {
                    // Replace the whitespace-separated word around `i`.
                    let ws = |c: &u8| c.is_ascii_whitespace();
                    let start = b[..i].iter().rposition(ws).map_or(0, |p| p + 1);
                    let end = b[i..].iter().position(ws).map_or(b.len(), |p| i + p);
                    b.splice(start..end, t.iter().copied());
                } else {
                    b.splice(i..i, t.iter().copied());
                }
            }
            _ => {}
        }
    }
    if case.1 && repair == Repair::Png {
        repair_png_crcs(&mut b);
    }
    b
}

/// Checksums a target can repair after mutation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Repair {
    None,
    Png,
}

/// Recomputes the CRC of every complete chunk after the PNG signature.
fn repair_png_crcs(b: &mut [u8]) {
    let mut at = 8;
    while at + 12 <= b.len() {
        let len = u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]) as usize;
        let Some(end) = (at + 8).checked_add(len) else {
            return;
        };
        if end + 4 > b.len() {
            return;
        }
        let crc = crc32(&b[at + 4..end]);
        b[end..end + 4].copy_from_slice(&crc.to_be_bytes());
        at = end + 4;
    }
}

/// CRC-32 (IEEE), as PNG chunks use.
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &byte in bytes {
        crc ^= u32::from(byte);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xedb8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}
