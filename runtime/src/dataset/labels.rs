//! ScanNet label ids to NYU40 classes. ScanNet's `label-filt/` images hold ScanNet's own
//! category ids (up to ~1400), not NYU40; the map comes from `scannetv2-labels.combined.tsv`
//! and is never guessed: an id missing from the file is an error.

use super::error::DatasetError;
use std::path::Path;

/// Sentinel for ids absent from the table.
const UNMAPPED: u16 = u16::MAX;

/// Lookup table from ScanNet label id to NYU40 id (0 stays 0, unannotated).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LabelMapping {
    /// `nyu40_of_id[id]` is the NYU40 id, or `UNMAPPED`.
    nyu40_of_id: Vec<u16>,
}

impl LabelMapping {
    /// Reads the `id` and `nyu40id` columns of ScanNet's `scannetv2-labels.combined.tsv`.
    pub fn from_scannet_tsv(path: &Path) -> Result<Self, DatasetError> {
        let text = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
        Self::parse_tsv(path, &text)
    }

    fn parse_tsv(path: &Path, text: &str) -> Result<Self, DatasetError> {
        let mut lines = text.lines().enumerate();
        let header = lines
            .next()
            .map(|(_, l)| l)
            .ok_or_else(|| DatasetError::parse(path, 1, "empty file"))?;
        let column = |name: &str| {
            header
                .split('\t')
                .position(|c| c.trim() == name)
                .ok_or_else(|| DatasetError::parse(path, 1, format!("no column {name:?}")))
        };
        let (id_col, nyu_col) = (column("id")?, column("nyu40id")?);
        let mut nyu40_of_id = vec![UNMAPPED; 1];
        nyu40_of_id[0] = 0;
        for (index, line) in lines.filter(|(_, l)| !l.trim().is_empty()) {
            let fields: Vec<&str> = line.split('\t').collect();
            let field = |col: usize, name: &str| -> Result<u16, DatasetError> {
                let value = fields.get(col).map(|f| f.trim()).unwrap_or("");
                value.parse().map_err(|_| {
                    DatasetError::parse(path, index + 1, format!("{name} {value:?} is not an id"))
                })
            };
            let (id, nyu40) = (field(id_col, "id")?, field(nyu_col, "nyu40id")?);
            if nyu40 > 40 || id == UNMAPPED {
                let msg = format!("id {id} -> nyu40id {nyu40} out of range");
                return Err(DatasetError::parse(path, index + 1, msg));
            }
            let slot = usize::from(id);
            if nyu40_of_id.len() <= slot {
                nyu40_of_id.resize(slot + 1, UNMAPPED);
            }
            nyu40_of_id[slot] = nyu40;
        }
        Ok(Self { nyu40_of_id })
    }

    /// NYU40 id of a ScanNet id, `None` when the table does not list it.
    pub fn nyu40(&self, scannet_id: u16) -> Option<u8> {
        match self.nyu40_of_id.get(usize::from(scannet_id)) {
            Some(&n) if n != UNMAPPED => u8::try_from(n).ok(),
            _ => None,
        }
    }

    /// Maps a label-id image into `out`; `path` names the image in the error.
    pub(crate) fn map_into(
        &self,
        path: &Path,
        ids: &[u16],
        out: &mut Vec<u8>,
    ) -> Result<(), DatasetError> {
        out.clear();
        for &id in ids {
            let nyu40 = self.nyu40(id).ok_or_else(|| DatasetError::UnmappedLabel {
                path: path.to_path_buf(),
                id,
            })?;
            out.push(nyu40);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn real_table_maps_known_ids() {
        let Some(data) = crate::shared_data_dir() else {
            eprintln!("skipping: ../shared/data not found");
            return;
        };
        let path = data.join("scannet-meta/scannetv2-labels.combined.tsv");
        let mapping = LabelMapping::from_scannet_tsv(&path).unwrap();
        // From the file: 1 wall -> 1, 2 chair -> 5, 22 books -> 23, 3 floor -> 2.
        assert_eq!(mapping.nyu40(1), Some(1));
        assert_eq!(mapping.nyu40(2), Some(5));
        assert_eq!(mapping.nyu40(22), Some(23));
        assert_eq!(mapping.nyu40(3), Some(2));
        assert_eq!(mapping.nyu40(0), Some(0));
        assert_eq!(mapping.nyu40(1358), None, "ids end at 1357");
    }

    #[test]
    fn unknown_ids_are_errors_not_guesses() {
        let p = Path::new("labels.tsv");
        let mapping = LabelMapping::parse_tsv(p, "nyu40id\tname\tid\n5\tchair\t2\n").unwrap();
        let mut out = Vec::new();
        mapping.map_into(p, &[0, 2, 2], &mut out).unwrap();
        assert_eq!(out, [0, 5, 5]);
        let err = mapping.map_into(Path::new("x.png"), &[2, 1], &mut out);
        assert!(matches!(
            err,
            Err(DatasetError::UnmappedLabel { id: 1, .. })
        ));
        let no_column = LabelMapping::parse_tsv(p, "id\tname\n1\twall\n");
        assert!(matches!(
            no_column,
            Err(DatasetError::Parse { line: 1, .. })
        ));
    }
}
