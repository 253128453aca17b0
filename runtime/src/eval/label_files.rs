//! Label arrays on disk: the ScanNet benchmark txt (one id per line, one line per GT vertex;
//! the submission format) and npy arrays of any integer dtype.

use super::{io_error, EvalError, Result};
use std::io::Write;
use std::path::Path;

/// Reads a ScanNet benchmark prediction: one integer id per line. Negative ids read as 0; an
/// id beyond u32 is a bad line, never saturated.
pub fn read_benchmark_txt(path: &Path) -> Result<Vec<u32>> {
    let text = std::fs::read_to_string(path).map_err(io_error(path))?;
    text.lines()
        .enumerate()
        .map(|(n, line)| {
            let line = line.trim();
            let id = line.parse::<i64>().ok().and_then(|v| match v {
                ..0 => Some(0),
                _ => u32::try_from(v).ok(),
            });
            id.ok_or_else(|| EvalError::BadLabelLine {
                path: path.into(),
                line: n + 1,
                text: line.into(),
            })
        })
        .collect()
}

/// Writes a ScanNet benchmark prediction: one id per line.
pub fn write_benchmark_txt(path: &Path, labels: &[u32]) -> Result<()> {
    let file = std::fs::File::create(path).map_err(io_error(path))?;
    let mut w = std::io::BufWriter::new(file);
    for label in labels {
        writeln!(w, "{label}").map_err(io_error(path))?;
    }
    w.flush().map_err(io_error(path))
}

/// Reads an (N,) npy label array of any integer dtype. Negative ids (Pointcept's -1 = ignore)
/// read as 0, "no label"; an id beyond u32 is an error naming its row, never saturated.
pub fn read_label_npy(path: &Path) -> Result<Vec<u32>> {
    let values = crate::points::read_labels(path)?;
    Ok(crate::points::label_ids(path, &values)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn benchmark_txt_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("scene.txt");
        let labels = vec![0, 1, 39, 255, 4_000_000_000];
        write_benchmark_txt(&path, &labels).unwrap();
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            "0\n1\n39\n255\n4000000000\n"
        );
        assert_eq!(read_benchmark_txt(&path).unwrap(), labels);
        // Negative ids (Pointcept's -1 = ignore) read as unlabelled, surrounding spaces are fine.
        std::fs::write(&path, "-1\n 7 \n").unwrap();
        assert_eq!(read_benchmark_txt(&path).unwrap(), vec![0, 7]);
    }

    #[test]
    fn a_non_integer_line_is_a_typed_error_naming_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let txt = dir.path().join("bad.txt");
        for (text, line) in [("1\n2\nx3\n", 3), ("1\n\n2\n", 2), ("1.5\n", 1)] {
            std::fs::write(&txt, text).unwrap();
            let err = read_benchmark_txt(&txt).unwrap_err();
            assert!(
                matches!(err, EvalError::BadLabelLine { line: l, .. } if l == line),
                "{text:?}: {err}"
            );
            assert!(err.to_string().contains("bad.txt"), "{err}");
        }
    }
}
