use super::*;
use alloc::vec;

fn header() -> SampleHeader {
    SampleHeader {
        k: 2,
        classes: 3,
        class_map_nyu40: vec![1, 5, 40],
        label_weighting: LabelWeighting::FusionWeight,
    }
}

/// Displacements, features, label, weight.
#[cfg(feature = "std")]
type Record = (Vec<f32>, Vec<f32>, u16, f32);

/// Record `i` of the test files: K = 2, F = 12.
#[cfg(feature = "std")]
fn record(i: usize) -> Record {
    let d = vec![0.0, 0.0, 0.0, 0.1 * i as f32, -0.2, 0.05];
    let x = (0..24).map(|j| (i * 24 + j) as f32 * 0.01).collect();
    (d, x, (i % 3) as u16, 0.5 + i as f32)
}

#[test]
fn header_bytes_are_the_documented_layout() {
    let bytes = header().encode().unwrap();
    let mut expected = b"SVSEGSMP".to_vec();
    for v in [2u32, 2, 12, 3, 1] {
        expected.extend_from_slice(&v.to_le_bytes());
    }
    expected.extend_from_slice(&[1, 5, 40]);
    assert_eq!(bytes, expected);
    assert_eq!(SampleHeader::decode(&bytes).unwrap(), (header(), 31));
    // 4 · (6 + 24) + 2 + 4 bytes per record.
    assert_eq!(header().record_len(), 126);
}

#[test]
fn fnv1a64_extends_like_the_whole_slice() {
    let whole = fnv1a64_extend(FNV1A64_EMPTY, b"hello world");
    let parts = fnv1a64_extend(fnv1a64_extend(FNV1A64_EMPTY, b"hello"), b" world");
    assert_eq!(whole, parts);
    assert_eq!(whole, crate::model::format::fnv1a64(b"hello world"));
    // Published FNV-1a 64 test vector.
    assert_eq!(fnv1a64_extend(FNV1A64_EMPTY, b"a"), 0xaf63_dc4c_8601_ec8c);
}

#[cfg(feature = "std")]
fn file(records: usize) -> Vec<u8> {
    let mut w = SampleWriter::new(Vec::new(), header()).unwrap();
    for i in 0..records {
        let (d, x, label, weight) = record(i);
        w.write(&d, &x, label, weight).unwrap();
    }
    assert_eq!(w.count(), records as u64);
    w.finish().unwrap()
}

#[cfg(feature = "std")]
fn read_all(bytes: &[u8]) -> Result<Vec<Record>, SamplesError> {
    let mut r = SampleReader::new(bytes)?;
    let (mut d, mut x) = (vec![0.0; 6], vec![0.0; 24]);
    let mut out = Vec::new();
    while let Some((label, weight)) = r.read(&mut d, &mut x)? {
        out.push((d.clone(), x.clone(), label, weight));
    }
    Ok(out)
}

#[cfg(feature = "std")]
#[test]
fn records_round_trip_bit_for_bit() {
    let bytes = file(5);
    assert_eq!(bytes.len(), 31 + 5 * 126 + 24);
    let records = read_all(&bytes).unwrap();
    assert_eq!(records, (0..5).map(record).collect::<Vec<_>>());
    let trailer = Trailer::decode(&bytes[bytes.len() - 24..]).unwrap();
    let hash = fnv1a64_extend(FNV1A64_EMPTY, &bytes[31..bytes.len() - 24]);
    assert_eq!(
        trailer,
        Trailer {
            count: 5,
            records_fnv1a64: hash
        }
    );
    assert_eq!(read_all(&file(0)).unwrap(), vec![]);
}

#[cfg(feature = "std")]
#[test]
fn every_truncation_is_a_typed_error() {
    let bytes = file(3);
    for cut in [
        0,
        5,
        20,
        26,
        31,
        60,
        31 + 126,
        31 + 3 * 126,
        bytes.len() - 1,
    ] {
        let result = read_all(&bytes[..cut]);
        assert!(
            matches!(result, Err(SamplesError::Truncated)),
            "cut at {cut}: {result:?}"
        );
    }
}

#[cfg(feature = "std")]
#[test]
fn corrupt_files_give_their_variant() {
    let good = file(3);
    let mut bad = good.clone();
    bad[0] = b'X';
    assert!(matches!(read_all(&bad), Err(SamplesError::BadMagic)));
    let mut bad = good.clone();
    bad[8] = 1;
    let version = read_all(&bad);
    assert!(matches!(
        version,
        Err(SamplesError::UnsupportedVersion {
            found: 1,
            expected: 2
        })
    ));
    let mut bad = good.clone();
    bad[24] = 7; // weighting
    assert!(matches!(read_all(&bad), Err(SamplesError::Malformed(_))));
    let mut bad = good.clone();
    bad[16] = 11; // F != 9 + M
    assert!(matches!(
        read_all(&bad),
        Err(SamplesError::HeaderMismatch {
            expected: 12,
            actual: 11,
            ..
        })
    ));
    // A feature byte flipped: values still finite, the checksum catches it.
    let mut bad = good.clone();
    bad[31 + 40] ^= 1;
    assert!(matches!(
        read_all(&bad),
        Err(SamplesError::BadChecksum { .. })
    ));
    let n = good.len();
    let mut bad = good.clone();
    bad[n - 16] = 4;
    let count = read_all(&bad);
    assert!(matches!(
        count,
        Err(SamplesError::CountMismatch {
            trailer: 4,
            records: 3
        })
    ));
    // Label of record 0 set to 3 with M = 3.
    let mut bad = good.clone();
    bad[31 + 120] = 3;
    assert!(matches!(
        read_all(&bad),
        Err(SamplesError::LabelOutOfRange {
            label: 3,
            classes: 3
        })
    ));
    let mut extra = good.clone();
    extra.push(0);
    assert!(matches!(read_all(&extra), Err(SamplesError::Malformed(_))));
}

#[cfg(feature = "std")]
#[test]
fn the_writer_rejects_bad_records() {
    let mut w = SampleWriter::new(Vec::new(), header()).unwrap();
    let (mut d, mut x, _, _) = record(1);
    assert!(matches!(
        w.write(&d, &x, 3, 1.0),
        Err(SamplesError::LabelOutOfRange { .. })
    ));
    assert!(matches!(
        w.write(&d, &x, 0, -1.0),
        Err(SamplesError::NonFinite("weight"))
    ));
    assert!(matches!(
        w.write(&d[1..], &x, 0, 1.0),
        Err(SamplesError::BufferSize {
            expected: 6,
            actual: 5,
            ..
        })
    ));
    x[7] = f32::NAN;
    assert!(matches!(
        w.write(&d, &x, 0, 1.0),
        Err(SamplesError::NonFinite("features"))
    ));
    x[7] = 0.0;
    d[1] = 0.5;
    assert!(matches!(
        w.write(&d, &x, 0, 1.0),
        Err(SamplesError::SelfDisplacementNotZero)
    ));
    assert_eq!(w.count(), 0);
    let bad_header = SampleHeader {
        class_map_nyu40: vec![1, 2],
        ..header()
    };
    assert!(matches!(
        SampleWriter::new(Vec::new(), bad_header),
        Err(SamplesError::HeaderMismatch { .. })
    ));
}

#[test]
fn header_is_checked_against_an_architecture() {
    let h = header();
    assert!(h.check_architecture(&Architecture::paper(2, 3)).is_ok());
    assert!(matches!(
        h.check_architecture(&Architecture::paper(10, 3)),
        Err(SamplesError::HeaderMismatch {
            what: "K",
            expected: 10,
            actual: 2
        })
    ));
    assert!(matches!(
        h.check_architecture(&Architecture::paper(2, 20)),
        Err(SamplesError::HeaderMismatch { what: "M", .. })
    ));
}
