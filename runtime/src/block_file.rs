//! `FileStore`: the block store of `--evict-to FILE`, evicted blocks' records appended to one
//! file, found through an in-memory index of (offset, length) by block coordinate. A block
//! evicted again is appended again (the file only grows, by every record written); the file is
//! a scratch file of one run, created empty.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::Path;
use svseg_core::evict::BlockStore;
use svseg_core::{BlockCoord, Error};

/// Evicted blocks in a file.
#[derive(Debug)]
pub struct FileStore {
    file: File,
    /// Per block: the offset and length of its latest record.
    index: BTreeMap<BlockCoord, (u64, usize)>,
    /// Bytes written so far (where the next record goes).
    end: u64,
}

impl FileStore {
    /// Creates (or empties) `path` for a run's evicted blocks.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let file = File::options()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(path)?;
        Ok(FileStore {
            file,
            index: BTreeMap::new(),
            end: 0,
        })
    }

    /// Bytes written to the file.
    pub fn file_bytes(&self) -> u64 {
        self.end
    }
}

impl BlockStore for FileStore {
    fn put(&mut self, coord: BlockCoord, record: &[u8]) -> svseg_core::Result<()> {
        let written = self
            .file
            .seek(SeekFrom::Start(self.end))
            .and_then(|_| self.file.write_all(record));
        written.map_err(|_| Error::Store("could not write the block file"))?;
        self.index.insert(coord, (self.end, record.len()));
        self.end += record.len() as u64;
        Ok(())
    }

    fn get(&mut self, coord: BlockCoord, buf: &mut [u8]) -> svseg_core::Result<Option<usize>> {
        let Some(&(offset, n)) = self.index.get(&coord) else {
            return Ok(None);
        };
        let out = buf
            .get_mut(..n)
            .ok_or(Error::Store("record longer than the read buffer"))?;
        let read = self
            .file
            .seek(SeekFrom::Start(offset))
            .and_then(|_| self.file.read_exact(out));
        read.map_err(|_| Error::Store("could not read the block file"))?;
        Ok(Some(n))
    }

    fn contains(&self, coord: BlockCoord) -> bool {
        self.index.contains_key(&coord)
    }

    fn remove(&mut self, coord: BlockCoord) -> svseg_core::Result<()> {
        self.index.remove(&coord);
        Ok(())
    }

    fn for_each_coord(&self, f: &mut dyn FnMut(BlockCoord)) {
        self.index.keys().for_each(|&c| f(c));
    }

    fn len(&self) -> usize {
        self.index.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip_and_the_latest_wins() {
        let dir = tempfile::tempdir().unwrap();
        let mut store = FileStore::create(&dir.path().join("blocks.bin")).unwrap();
        let mut buf = vec![0u8; 64];
        store.put([1, 2, 3], b"first").unwrap();
        store.put([-4, 0, 9], b"other block").unwrap();
        store.put([1, 2, 3], b"second, longer").unwrap();
        assert_eq!(store.len(), 2);
        assert_eq!(store.get([1, 2, 3], &mut buf).unwrap(), Some(14));
        assert_eq!(&buf[..14], b"second, longer");
        assert_eq!(store.get([-4, 0, 9], &mut buf).unwrap(), Some(11));
        assert_eq!(&buf[..11], b"other block");
        assert_eq!(store.get([0, 0, 0], &mut buf).unwrap(), None);
        assert!(store.contains([1, 2, 3]) && !store.contains([0, 0, 0]));
        let mut coords = vec![];
        store.for_each_coord(&mut |c| coords.push(c));
        assert_eq!(coords, vec![[-4, 0, 9], [1, 2, 3]]);
        store.remove([1, 2, 3]).unwrap();
        assert_eq!(store.get([1, 2, 3], &mut buf).unwrap(), None);
        assert!(!store.contains([1, 2, 3]));
        assert_eq!(store.file_bytes(), 30);
        let mut small = [0u8; 4];
        assert!(matches!(
            store.get([-4, 0, 9], &mut small),
            Err(Error::Store(_))
        ));
    }
}
