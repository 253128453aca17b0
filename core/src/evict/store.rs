//! Where evicted blocks go: a [`BlockStore`] keeps one postcard record per block coordinate
//! (`record.rs`). [`MemoryStore`] keeps them in memory; the runtime's file store and firmware
//! flash drivers implement the same trait.

use crate::error::Result;
use crate::map::BlockCoord;
use alloc::collections::BTreeMap;
use alloc::vec::Vec;

/// Keeps evicted blocks' records by block coordinate. Records are at most
/// [`crate::evict::max_record_bytes`] long. A store's own I/O may allocate; the engine calls
/// it only for blocks it evicts or reloads.
pub trait BlockStore: Send + Sync {
    /// Keeps `record` as block `coord`'s, replacing an earlier one.
    fn put(&mut self, coord: BlockCoord, record: &[u8]) -> Result<()>;
    /// Copies block `coord`'s record into `buf` (at least [`crate::evict::max_record_bytes`]
    /// long) and returns its length; `None` when the store holds none.
    fn get(&mut self, coord: BlockCoord, buf: &mut [u8]) -> Result<Option<usize>>;
    /// Whether the store holds a record of block `coord`; asked before reading one, so it
    /// should cost no I/O.
    fn contains(&self, coord: BlockCoord) -> bool;
    /// Forgets block `coord`'s record (nothing when there is none).
    fn remove(&mut self, coord: BlockCoord) -> Result<()>;
    /// Calls `f` with the coordinate of every record held, in an order fixed by the store.
    fn for_each_coord(&self, f: &mut dyn FnMut(BlockCoord));
    /// Records held.
    fn len(&self) -> usize;
    /// True when the store holds no record.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Records in memory, ordered by coordinate; the default store of eviction. Its memory grows
/// with the blocks evicted (about 3-9 KiB each): bounded map memory, not bounded process memory.
#[derive(Debug, Default)]
pub struct MemoryStore {
    records: BTreeMap<BlockCoord, Vec<u8>>,
}

impl MemoryStore {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// Bytes of record data held.
    pub fn record_bytes(&self) -> usize {
        self.records.values().map(Vec::len).sum()
    }
}

impl BlockStore for MemoryStore {
    fn put(&mut self, coord: BlockCoord, record: &[u8]) -> Result<()> {
        let kept = self.records.entry(coord).or_default();
        kept.clear();
        kept.extend_from_slice(record);
        Ok(())
    }

    fn get(&mut self, coord: BlockCoord, buf: &mut [u8]) -> Result<Option<usize>> {
        let Some(record) = self.records.get(&coord) else {
            return Ok(None);
        };
        let out = buf
            .get_mut(..record.len())
            .ok_or(crate::Error::Store("record longer than the read buffer"))?;
        out.copy_from_slice(record);
        Ok(Some(record.len()))
    }

    fn contains(&self, coord: BlockCoord) -> bool {
        self.records.contains_key(&coord)
    }

    fn remove(&mut self, coord: BlockCoord) -> Result<()> {
        self.records.remove(&coord);
        Ok(())
    }

    fn for_each_coord(&self, f: &mut dyn FnMut(BlockCoord)) {
        self.records.keys().for_each(|&c| f(c));
    }

    fn len(&self) -> usize {
        self.records.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;

    #[test]
    fn memory_records_round_trip_and_the_latest_wins() {
        let mut store = MemoryStore::new();
        let mut buf = vec![0u8; 32];
        store.put([1, 2, 3], b"first").unwrap();
        store.put([-4, 0, 9], b"other").unwrap();
        store.put([1, 2, 3], b"second one").unwrap();
        assert_eq!((store.len(), store.record_bytes()), (2, 15));
        assert_eq!(store.get([1, 2, 3], &mut buf).unwrap(), Some(10));
        assert_eq!(&buf[..10], b"second one");
        assert!(store.contains([-4, 0, 9]) && !store.contains([0, 0, 0]));
        assert_eq!(store.get([0, 0, 0], &mut buf).unwrap(), None);
        let mut coords = vec![];
        store.for_each_coord(&mut |c| coords.push(c));
        assert_eq!(coords, vec![[-4, 0, 9], [1, 2, 3]]);
        store.remove([1, 2, 3]).unwrap();
        assert!(!store.contains([1, 2, 3]));
        assert_eq!(
            store.get([-4, 0, 9], &mut [0u8; 2]),
            Err(crate::Error::Store("record longer than the read buffer"))
        );
    }
}
