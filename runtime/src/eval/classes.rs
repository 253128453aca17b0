//! The list of evaluated classes, as data: NYU40 id, name and display colour per class.
//!
//! The default is ScanNet's 20 benchmark classes in benchmark order with the ScanNet/NYU40
//! palette (`create_color_palette` in ScanNet's `util.py`). Any other id — including 0
//! (unannotated) and ids ≥ 256 — is "not evaluated": ignored as ground truth, a miss as a
//! prediction.

use super::{io_error, EvalError, Result};
use std::path::Path;

/// One evaluated class.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClassInfo {
    /// Dataset id (NYU40 for ScanNet), 1..=255.
    pub id: u8,
    /// Display name.
    pub name: String,
    /// Display colour, sRGB.
    pub rgb: [u8; 3],
}

/// Why a list of classes cannot be a [`ClassList`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("class {index} (id {id}): {reason}")]
pub struct InvalidClass {
    /// Position of the offending class in the list.
    pub index: usize,
    /// Its id.
    pub id: u8,
    /// What is wrong with it.
    pub reason: &'static str,
}

/// Ordered evaluated classes with an O(1) id → class-index table.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClassList {
    classes: Vec<ClassInfo>,
    /// `index_of_id[id]` = class index, or [`NOT_EVALUATED`].
    index_of_id: [u8; 256],
}

/// Marker in the id table for ids that are not scored.
const NOT_EVALUATED: u8 = u8::MAX;

/// The NYU40 palette, indexed by NYU40 id (0 = unannotated, black).
#[rustfmt::skip]
const NYU40_PALETTE: [[u8; 3]; 41] = [
    [0, 0, 0], [174, 199, 232], [152, 223, 138], [31, 119, 180], [255, 187, 120],
    [188, 189, 34], [140, 86, 75], [255, 152, 150], [214, 39, 40], [197, 176, 213],
    [148, 103, 189], [196, 156, 148], [23, 190, 207], [178, 76, 76], [247, 182, 210],
    [66, 188, 102], [219, 219, 141], [140, 57, 197], [202, 185, 52], [51, 176, 203],
    [200, 54, 131], [92, 193, 61], [78, 71, 183], [172, 114, 82], [255, 127, 14],
    [91, 163, 138], [153, 98, 156], [140, 153, 101], [158, 218, 229], [100, 125, 154],
    [178, 127, 135], [120, 185, 128], [146, 111, 194], [44, 160, 44], [112, 128, 144],
    [96, 207, 209], [227, 119, 194], [213, 92, 176], [94, 106, 211], [82, 84, 163],
    [100, 85, 144],
];

/// ScanNet's 20 benchmark classes (NYU40 id, name), benchmark order.
#[rustfmt::skip]
const SCANNET20: [(u8, &str); 20] = [
    (1, "wall"), (2, "floor"), (3, "cabinet"), (4, "bed"),
    (5, "chair"), (6, "sofa"), (7, "table"), (8, "door"),
    (9, "window"), (10, "bookshelf"), (11, "picture"), (12, "counter"),
    (14, "desk"), (16, "curtain"), (24, "refrigerator"), (28, "shower curtain"),
    (33, "toilet"), (34, "sink"), (36, "bathtub"), (39, "otherfurniture"),
];

/// Colour of an id without one given: the NYU40 palette, grey beyond it.
fn default_rgb(id: u8) -> [u8; 3] {
    NYU40_PALETTE
        .get(usize::from(id))
        .copied()
        .unwrap_or([128, 128, 128])
}

impl ClassList {
    /// Builds a list; ids must be distinct and non-zero, at most 254 classes.
    pub fn new(classes: Vec<ClassInfo>) -> std::result::Result<Self, InvalidClass> {
        let mut index_of_id = [NOT_EVALUATED; 256];
        for (index, c) in classes.iter().enumerate() {
            let invalid = |reason| InvalidClass {
                index,
                id: c.id,
                reason,
            };
            if index >= usize::from(NOT_EVALUATED) {
                return Err(invalid("more than 254 classes"));
            }
            if c.id == 0 {
                return Err(invalid("id 0 means unannotated and cannot be a class"));
            }
            let slot = &mut index_of_id[usize::from(c.id)];
            if *slot != NOT_EVALUATED {
                return Err(invalid("id listed twice"));
            }
            *slot = index as u8;
        }
        Ok(ClassList {
            classes,
            index_of_id,
        })
    }

    /// ScanNet's 20 benchmark classes with the NYU40 palette.
    pub fn scannet20() -> Self {
        let mut index_of_id = [NOT_EVALUATED; 256];
        let mut classes = Vec::with_capacity(SCANNET20.len());
        for (i, &(id, name)) in SCANNET20.iter().enumerate() {
            index_of_id[usize::from(id)] = i as u8;
            classes.push(ClassInfo {
                id,
                name: name.into(),
                rgb: default_rgb(id),
            });
        }
        ClassList {
            classes,
            index_of_id,
        }
    }

    /// Reads a class list: one class per line, `id name [r g b]` separated by whitespace (the
    /// name may contain spaces; three trailing integers 0..255 after it are the colour, else
    /// the NYU40 palette colour is used). Blank lines and `#` comments are skipped. ScanNet's
    /// `classes_SemVoxLabel-nyu40id.txt` reads as is.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(io_error(path))?;
        let bad = |line: usize, message: String| EvalError::BadClassLine {
            path: path.into(),
            line,
            message,
        };
        let (mut classes, mut line_of_class) = (Vec::new(), Vec::new());
        for (n, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            classes.push(parse_class_line(line).map_err(|m| bad(n + 1, m))?);
            line_of_class.push(n + 1);
        }
        if classes.is_empty() {
            return Err(bad(0, "no classes".into()));
        }
        Self::new(classes).map_err(|e| {
            let line = line_of_class.get(e.index).copied().unwrap_or(0);
            bad(line, format!("id {}: {}", e.id, e.reason))
        })
    }

    /// The classes in order.
    pub fn classes(&self) -> &[ClassInfo] {
        &self.classes
    }

    /// Number of classes.
    pub fn len(&self) -> usize {
        self.classes.len()
    }

    /// True when there are no classes (never for a list built by this module's readers).
    pub fn is_empty(&self) -> bool {
        self.classes.is_empty()
    }

    /// Class index of a dataset id, `None` when the id is not evaluated.
    #[inline]
    pub fn index_of(&self, id: u32) -> Option<usize> {
        let slot = *self.index_of_id.get(usize::try_from(id).ok()?)?;
        (slot != NOT_EVALUATED).then_some(usize::from(slot))
    }
}

fn parse_class_line(line: &str) -> std::result::Result<ClassInfo, String> {
    let tokens: Vec<&str> = line.split_whitespace().collect();
    let id = match tokens.first().map(|t| t.parse::<u8>()) {
        Some(Ok(id)) => id,
        _ => return Err(format!("{line:?} does not start with an id in 1..=255")),
    };
    let rest = tokens.get(1..).unwrap_or(&[]);
    let colour: Option<Vec<u8>> = (rest.len() >= 4)
        .then(|| {
            rest[rest.len() - 3..]
                .iter()
                .map(|t| t.parse().ok())
                .collect()
        })
        .flatten();
    let (name, rgb) = match colour {
        Some(c) => (&rest[..rest.len() - 3], [c[0], c[1], c[2]]),
        None => (rest, default_rgb(id)),
    };
    if name.is_empty() {
        return Err(format!("{line:?} has no class name"));
    }
    Ok(ClassInfo {
        id,
        name: name.join(" "),
        rgb,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scannet20_maps_ids_to_benchmark_order() {
        let c = ClassList::scannet20();
        assert_eq!(c.len(), 20);
        assert_eq!(c.index_of(1), Some(0));
        assert_eq!(c.index_of(14), Some(12));
        assert_eq!(c.index_of(39), Some(19));
        for id in [0, 13, 15, 40, 41, 255, 256, u32::MAX] {
            assert_eq!(c.index_of(id), None, "id {id}");
        }
        assert_eq!(c.classes()[19].rgb, [82, 84, 163]);
        let ids: Vec<u32> = c.classes().iter().map(|c| u32::from(c.id)).collect();
        assert_eq!(ids, crate::points::SCANNET20_NYU40);
    }

    #[test]
    fn reads_the_scannet_meta_file_and_colours() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("classes.txt");
        std::fs::write(
            &path,
            "# mine\n5 chair\n28   shower curtain 1 2 3\n\n7 table\n",
        )
        .unwrap();
        let c = ClassList::read(&path).unwrap();
        assert_eq!(c.len(), 3);
        assert_eq!(c.classes()[0].rgb, [188, 189, 34]);
        assert_eq!(c.classes()[1].name, "shower curtain");
        assert_eq!(c.classes()[1].rgb, [1, 2, 3]);
        assert_eq!(c.index_of(7), Some(2));
        assert_eq!(c.index_of(1), None);

        if let Some(data) = crate::shared_data_dir() {
            let meta = data.join("scannet-meta/classes_SemVoxLabel-nyu40id.txt");
            let read = ClassList::read(&meta).unwrap();
            let ids: Vec<u8> = read.classes().iter().map(|c| c.id).collect();
            let default: Vec<u8> = ClassList::scannet20()
                .classes()
                .iter()
                .map(|c| c.id)
                .collect();
            assert_eq!(ids, default);
            assert_eq!(read.classes()[15].name, "shower curtain");
        } else {
            eprintln!("skipped the ScanNet meta file: ../shared/data not found");
        }
    }

    #[test]
    fn bad_class_files_name_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("classes.txt");
        for (text, line) in [
            ("1 wall\nx floor\n", 2),
            ("1 wall\n300 big\n", 2),
            ("1\n", 1),
        ] {
            std::fs::write(&path, text).unwrap();
            match ClassList::read(&path) {
                Err(EvalError::BadClassLine { line: l, .. }) => assert_eq!(l, line, "{text:?}"),
                other => panic!("{text:?}: {other:?}"),
            }
        }
        std::fs::write(&path, "1 wall\n\n1 again\n").unwrap();
        assert!(matches!(
            ClassList::read(&path),
            Err(EvalError::BadClassLine { line: 3, .. })
        ));
        std::fs::write(&path, "# nothing\n").unwrap();
        assert!(matches!(
            ClassList::read(&path),
            Err(EvalError::BadClassLine { line: 0, .. })
        ));
        let zero = ClassInfo {
            id: 0,
            name: "none".into(),
            rgb: [0; 3],
        };
        assert_eq!(ClassList::new(vec![zero]).unwrap_err().index, 0);
    }
}
