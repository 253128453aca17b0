//! The record of one evicted block, `encode_block` and `decode_block`: a postcard
//! [`BlockRecord`] holding every voxel field the map keeps for the block (all but the
//! supervoxel id and the surface-tracking flags, which belong to the resident map and are
//! rebuilt) and the block's share of the Bayes side arena. All-zero voxels are left out by a
//! 512-bit mask: an evicted block is mostly free space.

use crate::error::{Error, Result};
use crate::labels::bayes::SemanticArena;
use crate::map::{BlockCoord, Voxel, VoxelMap, VOXELS_PER_BLOCK};
use serde::{Deserialize, Serialize};

/// Record format version: a record of another version is refused, not misread.
pub const RECORD_FORMAT: u16 = 1;

/// Bytes a voxel takes in a record: `tsdf`, `label_confidence` (i16 little-endian), `weight`,
/// `colour_weight`, `rgb`, `label`, `output_label`.
const VOXEL_BYTES: usize = 11;

/// Bytes of the present-voxel mask.
const MASK_BYTES: usize = VOXELS_PER_BLOCK / 8;

/// Postcard overhead of a record besides its byte fields (version, coordinates, lengths).
const HEADER_BYTES: usize = 32;

/// The longest record of a block whose Bayes distributions have `classes` classes (0 without
/// a side arena).
pub const fn max_record_bytes(classes: usize) -> usize {
    HEADER_BYTES + MASK_BYTES + VOXELS_PER_BLOCK * VOXEL_BYTES + semantic_bytes(classes)
}

/// Bytes of a block's side-arena share when every voxel has a distribution.
const fn semantic_bytes(classes: usize) -> usize {
    if classes == 0 {
        0
    } else {
        VOXELS_PER_BLOCK * (2 + 2 * classes)
    }
}

/// One block as the store keeps it.
#[derive(Debug, Serialize, Deserialize)]
struct BlockRecord<'a> {
    format: u16,
    coord: BlockCoord,
    /// Bit `i % 8` of byte `i / 8`: voxel `i` is in `voxels` (its fields are not all zero).
    present: &'a [u8],
    /// The present voxels in index order, [`VOXEL_BYTES`] each.
    voxels: &'a [u8],
    /// Classes of the distributions in `semantic` (0: none).
    classes: u16,
    /// Per distribution: the voxel's local index (u16 LE), then `classes` u16 LE steps.
    semantic: &'a [u8],
}

/// Reusable buffers for [`encode_block`] and [`decode_block`], sized once.
pub struct RecordBuffers {
    /// The encoded record.
    pub(crate) record: alloc::vec::Vec<u8>,
    voxels: alloc::vec::Vec<u8>,
    semantic: alloc::vec::Vec<u8>,
}

impl RecordBuffers {
    /// Buffers for blocks with `classes` Bayes classes (0 without a side arena).
    pub fn new(classes: usize) -> Result<Self> {
        Ok(RecordBuffers {
            record: crate::mem::filled(max_record_bytes(classes), 0)?,
            voxels: crate::mem::filled(VOXELS_PER_BLOCK * VOXEL_BYTES, 0)?,
            semantic: crate::mem::filled(semantic_bytes(classes), 0)?,
        })
    }

    /// Bytes [`RecordBuffers::new`] allocates.
    pub fn memory_bytes(classes: usize) -> usize {
        max_record_bytes(classes) + VOXELS_PER_BLOCK * VOXEL_BYTES + semantic_bytes(classes)
    }

    /// The read buffer for a store's `get`.
    pub(crate) fn read_buffer(&mut self) -> &mut [u8] {
        &mut self.record
    }
}

/// Encodes block `index` of `map` and its distributions in `semantic` into `buffers.record`;
/// returns the record's length. Reads only: the caller frees what a stored record holds.
pub fn encode_block(
    map: &VoxelMap,
    index: u32,
    semantic: Option<&SemanticArena>,
    buffers: &mut RecordBuffers,
) -> Result<usize> {
    let mut present = [0u8; MASK_BYTES];
    let mut n = 0;
    for (i, v) in map.block(index).voxels.iter().enumerate() {
        let bytes = voxel_bytes(v);
        if bytes != [0; VOXEL_BYTES] {
            present[i / 8] |= 1 << (i % 8);
            buffers.voxels[n..][..VOXEL_BYTES].copy_from_slice(&bytes);
            n += VOXEL_BYTES;
        }
    }
    let (mut s, mut classes) = (0, 0);
    if let Some(arena) = semantic {
        classes = arena.classes();
        let out = &mut buffers.semantic;
        for local in 0..VOXELS_PER_BLOCK as u16 {
            let Some(steps) = arena.neg_log_steps(index, local) else {
                continue;
            };
            out[s..][..2].copy_from_slice(&local.to_le_bytes());
            for (k, step) in steps.iter().enumerate() {
                out[s + 2 + 2 * k..][..2].copy_from_slice(&step.to_le_bytes());
            }
            s += 2 + 2 * steps.len();
        }
    }
    let record = BlockRecord {
        format: RECORD_FORMAT,
        coord: map.block_coord(index),
        present: &present,
        voxels: &buffers.voxels[..n],
        classes: classes as u16,
        semantic: &buffers.semantic[..s],
    };
    postcard::to_slice(&record, &mut buffers.record)
        .map(|bytes| bytes.len())
        .map_err(|_| Error::Store("record larger than its buffer"))
}

/// Writes the record `bytes` of block `coord` into block `index` of `map` (its supervoxel ids
/// and flags zero) and its distributions into `semantic` (`None`: they are not read back, as
/// for an export). Checks everything first: a record of another format, block, class count or
/// size is an error and changes nothing.
pub fn decode_block(
    bytes: &[u8],
    coord: BlockCoord,
    map: &mut VoxelMap,
    index: u32,
    semantic: Option<&mut SemanticArena>,
) -> Result<()> {
    let r: BlockRecord<'_> =
        postcard::from_bytes(bytes).map_err(|_| Error::Store("corrupt block record"))?;
    if r.format != RECORD_FORMAT {
        return Err(Error::Store("block record of another format version"));
    }
    if r.coord != coord {
        return Err(Error::Store("block record of another block"));
    }
    let count: usize = r.present.iter().map(|b| b.count_ones() as usize).sum();
    if r.present.len() != MASK_BYTES || r.voxels.len() != count * VOXEL_BYTES {
        return Err(Error::Store("block record with a wrong voxel count"));
    }
    let classes = r.classes as usize;
    let entry = 2 + 2 * classes;
    let other_classes = semantic
        .as_ref()
        .is_some_and(|a| !r.semantic.is_empty() && a.classes() != classes);
    if other_classes
        || (classes > 0 && !r.semantic.len().is_multiple_of(entry))
        || (classes == 0 && !r.semantic.is_empty())
    {
        return Err(Error::Store("block record with other label classes"));
    }
    let entries = r
        .semantic
        .chunks_exact(entry.max(1))
        .take(r.semantic.len() / entry.max(1));
    if entries
        .clone()
        .any(|e| u16::from_le_bytes([e[0], e[1]]) as usize >= VOXELS_PER_BLOCK)
    {
        return Err(Error::Store("block record with a voxel outside the block"));
    }
    if semantic.as_ref().is_some_and(|a| a.room() < entries.len()) {
        return Err(Error::Store(
            "the label side arena has no room for a reloaded block",
        ));
    }
    let block = map.block_mut(index);
    let mut voxels = r.voxels.chunks_exact(VOXEL_BYTES);
    for (i, v) in block.voxels.iter_mut().enumerate() {
        *v = match r.present[i / 8] & (1 << (i % 8)) {
            0 => Voxel::default(),
            _ => voxels.next().map_or_else(Voxel::default, voxel_of),
        };
    }
    if let (Some(arena), true) = (semantic, classes > 0) {
        let mut steps = [0u16; 256];
        for e in entries {
            let local = u16::from_le_bytes([e[0], e[1]]);
            for (k, s) in steps[..classes].iter_mut().enumerate() {
                *s = u16::from_le_bytes([e[2 + 2 * k], e[3 + 2 * k]]);
            }
            // Room and classes were checked above, so this stores.
            arena.restore(index, local, &steps[..classes]);
        }
    }
    Ok(())
}

/// The record bytes of one voxel.
fn voxel_bytes(v: &Voxel) -> [u8; VOXEL_BYTES] {
    let [t0, t1] = v.tsdf.to_le_bytes();
    let [c0, c1] = v.label_confidence.to_le_bytes();
    [
        t0,
        t1,
        c0,
        c1,
        v.weight,
        v.colour_weight,
        v.rgb[0],
        v.rgb[1],
        v.rgb[2],
        v.label,
        v.output_label,
    ]
}

/// The voxel of record bytes `b` ([`VOXEL_BYTES`] long).
fn voxel_of(b: &[u8]) -> Voxel {
    Voxel {
        supervoxel: 0,
        tsdf: i16::from_le_bytes([b[0], b[1]]),
        label_confidence: i16::from_le_bytes([b[2], b[3]]),
        weight: b[4],
        colour_weight: b[5],
        rgb: [b[6], b[7], b[8]],
        label: b[9],
        flags: 0,
        output_label: b[10],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MapConfig;
    use crate::labels::bayes::fuse_votes_bayes;
    use crate::labels::project::Vote;
    use crate::labels::ClassMap;

    /// A map of two blocks with varied voxels, and an arena with distributions in block 0.
    fn fixture() -> (VoxelMap, SemanticArena) {
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.01,
            max_blocks: 2,
        })
        .unwrap();
        map.find_or_allocate([3, -2, 7]);
        map.find_or_allocate([0, 0, 0]);
        for (i, v) in map.block_mut(0).voxels.iter_mut().enumerate().step_by(3) {
            let i16_of = |k: usize| (k as i32 * 97 % 65536 - 32768) as i16;
            *v = Voxel {
                supervoxel: 9,
                tsdf: i16_of(i),
                label_confidence: i16_of(i * 7),
                weight: (i % 255) as u8 + 1,
                colour_weight: (i % 7) as u8,
                rgb: [i as u8, (i * 3) as u8, (i * 5) as u8],
                label: (i % 40) as u8,
                flags: 3,
                output_label: (i % 11) as u8,
            };
        }
        let classes = ClassMap::scannet20();
        let mut arena = SemanticArena::new(64, &classes).unwrap();
        let votes: Vec<Vote> = (0..30u16)
            .map(|i| Vote {
                block: 0,
                local: i * 17,
                class: (i % 20) as u8,
                confidence: 200,
            })
            .collect();
        fuse_votes_bayes(&mut map, &mut arena, &votes, &classes);
        (map, arena)
    }

    #[test]
    fn a_block_comes_back_equal_but_for_its_supervoxel_ids_and_flags() {
        let (mut map, arena) = fixture();
        let mut buffers = RecordBuffers::new(arena.classes()).unwrap();
        let n = encode_block(&map, 0, Some(&arena), &mut buffers).unwrap();
        let record = buffers.record[..n].to_vec();
        // All-zero voxels are left out: the record holds the others and the distributions.
        let present = map.block(0).voxels.iter();
        let present = present
            .filter(|v| voxel_bytes(v) != [0; VOXEL_BYTES])
            .count();
        assert!(present < 200);
        let payload = MASK_BYTES + present * VOXEL_BYTES + 30 * 42;
        assert!(n > payload && n <= payload + HEADER_BYTES, "{n} {payload}");
        let mut restored = SemanticArena::new(64, &ClassMap::scannet20()).unwrap();
        decode_block(&record, [3, -2, 7], &mut map, 1, Some(&mut restored)).unwrap();
        let (a, b) = (map.block(0).voxels, map.block(1).voxels);
        for (x, y) in a.iter().zip(&b) {
            let cleared = Voxel {
                supervoxel: 0,
                flags: 0,
                ..*x
            };
            assert_eq!(cleared, *y);
        }
        for local in 0..512 {
            assert_eq!(
                arena.neg_log_steps(0, local),
                restored.neg_log_steps(1, local)
            );
        }
        assert_eq!(restored.len(), 30);
    }

    #[test]
    fn bad_records_are_refused_and_change_nothing() {
        let (mut map, arena) = fixture();
        let mut buffers = RecordBuffers::new(arena.classes()).unwrap();
        let n = encode_block(&map, 0, Some(&arena), &mut buffers).unwrap();
        let good = buffers.record[..n].to_vec();
        let before = map.block(1).clone();
        let mut target = SemanticArena::new(64, &ClassMap::scannet20()).unwrap();
        let mut other_version = good.clone();
        other_version[0] = 2;
        let mut small = SemanticArena::new(10, &ClassMap::scannet20()).unwrap();
        let five = ClassMap::new(&[1, 2, 3, 4, 5]).unwrap();
        let mut other_classes = SemanticArena::new(64, &five).unwrap();
        let cases: [(&[u8], BlockCoord, Option<&mut SemanticArena>, &str); 6] = [
            (&good[..n / 2], [3, -2, 7], Some(&mut target), "corrupt"),
            (&[], [3, -2, 7], None, "corrupt"),
            (&other_version, [3, -2, 7], None, "format"),
            (&good, [0, 0, 0], None, "another block"),
            (&good, [3, -2, 7], Some(&mut small), "no room"),
            (&good, [3, -2, 7], Some(&mut other_classes), "classes"),
        ];
        for (bytes, coord, semantic, what) in cases {
            match decode_block(bytes, coord, &mut map, 1, semantic) {
                Err(Error::Store(m)) => assert!(m.contains(what), "{what}: {m}"),
                other => panic!("{what}: {other:?}"),
            }
            assert_eq!(*map.block(1), before, "{what}");
        }
        assert!(target.is_empty() && small.is_empty());
    }
}
