//! No input makes the reader panic or loop: arbitrary bytes, and valid files mutated.

use proptest::prelude::*;
use sesc::recording::*;
use std::io::Cursor;

/// Reads everything; returns (records, error?) and checks the reader stays fused.
fn drain(r: Result<RecordingReader, RecordingError>) -> (usize, Option<RecordingError>) {
    let mut r = match r {
        Ok(r) => r,
        Err(e) => {
            // Every error names its file.
            assert!(!e.file().is_empty());
            assert!(!e.to_string().is_empty());
            return (0, Some(e));
        }
    };
    let mut n = 0;
    let mut err = None;
    for item in r.by_ref() {
        match item {
            Ok(_) => n += 1,
            Err(e) => {
                assert!(
                    e.line().is_some() || e.kind() == ErrorKind::Decompression,
                    "{e}"
                );
                err = Some(e);
            }
        }
        assert!(n < 1_000_000);
    }
    assert!(r.next().is_none(), "fused");
    (n, err)
}

/// Reads in file order, then again merged: the same records and the same error come out.
fn both(
    make: impl Fn() -> Result<RecordingReader, RecordingError>,
) -> (usize, Option<RecordingError>) {
    let (n, err) = drain(make());
    if let Ok(r) = make() {
        let mut merged = MergedRecords::with_window(r, 0.05);
        let (mut m, mut merr) = (0, None);
        for item in merged.by_ref() {
            match item {
                Ok(_) => m += 1,
                Err(e) => merr = Some(e.kind()),
            }
        }
        assert_eq!(m, n);
        assert_eq!(merr, err.as_ref().map(|e| e.kind()));
    }
    (n, err)
}

fn plain(bytes: Vec<u8>) -> (usize, Option<RecordingError>) {
    both(|| RecordingReader::from_reader(Cursor::new(bytes.clone()), "fuzz"))
}

fn zstd(bytes: Vec<u8>) -> (usize, Option<RecordingError>) {
    both(|| RecordingReader::from_zstd_reader(Cursor::new(bytes.clone()), "fuzz.zst"))
}

fn valid_file() -> Vec<u8> {
    let mut h = Header::new();
    h.subject.height_m = Some(1.7);
    h.subject.id = Some("p\u{e9}\"1".into());
    h.camera.pose_in_board = Some(CameraPose {
        rotation: [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]],
        translation_m: [0.0, 2.8, 0.8],
    });
    let tmp = tempfile::Builder::new()
        .suffix(".jsonl.zst")
        .tempfile()
        .unwrap();
    let mut w = RecordingWriter::create(tmp.path(), &h).unwrap();
    for i in 0..12 {
        let t = i as f64 * 0.033;
        let mut b = BoardSample::new(t, [20.0, 18.5, 19.25, -0.01]);
        b.raw = Some([1, 2, 3, 4]);
        w.write(&Record::Board(b)).unwrap();
        let mut s = SkeletonFrame::empty(t + 0.001);
        s.set_joint(Joint::Head, [0.01, 0.62, 2.71]);
        s.set_joint(Joint::RightFoot, [0.1, -0.9, 2.6]);
        s.confidence[Joint::Head.index()] = Some(0.75);
        w.write(&Record::Skeleton(Box::new(s))).unwrap();
        w.write(&Record::Accel(AccelSample {
            t,
            mps2: [0.08, -9.79, -0.61],
            device_t: Some(i as f64),
        }))
        .unwrap();
        w.write(&Record::Mark(Mark {
            t,
            label: format!("posture {i}"),
        }))
        .unwrap();
    }
    w.finish().unwrap();
    std::fs::read(tmp.path()).unwrap()
}

#[derive(Debug, Clone)]
enum Mutation {
    Truncate(usize),
    Flip(usize, u8),
    Insert(usize, Vec<u8>),
    Delete(usize, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let token = prop_oneof![
        Just(b"NaN".to_vec()),
        Just(b"-Infinity".to_vec()),
        Just(b"1e999".to_vec()),
        Just(b"\n".to_vec()),
        Just(b"\"".to_vec()),
        Just(b"{".to_vec()),
        Just(b"]".to_vec()),
        Just(b",".to_vec()),
        Just(b"null".to_vec()),
        Just(b"\xff\xfe".to_vec()),
        Just(b"[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[".to_vec()),
        proptest::collection::vec(any::<u8>(), 1..8),
    ];
    prop_oneof![
        any::<usize>().prop_map(Mutation::Truncate),
        (any::<usize>(), 1..=255u8).prop_map(|(i, x)| Mutation::Flip(i, x)),
        (any::<usize>(), token).prop_map(|(i, t)| Mutation::Insert(i, t)),
        (any::<usize>(), 1..40usize).prop_map(|(i, n)| Mutation::Delete(i, n)),
    ]
}

fn apply(bytes: &mut Vec<u8>, m: &Mutation) {
    let len = bytes.len().max(1);
    match m {
        Mutation::Truncate(i) => bytes.truncate(i % len),
        Mutation::Flip(i, x) => {
            if !bytes.is_empty() {
                bytes[i % len] ^= x;
            }
        }
        Mutation::Insert(i, t) => {
            let at = i % (bytes.len() + 1);
            bytes.splice(at..at, t.iter().copied());
        }
        Mutation::Delete(i, n) => {
            let at = i % len;
            let end = (at + n).min(bytes.len());
            bytes.drain(at.min(end)..end);
        }
    }
}

fn plain_text_of(valid: &[u8]) -> Vec<u8> {
    zstd::decode_all(valid).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        plain(bytes.clone());
        zstd(bytes);
    }

    #[test]
    fn arbitrary_lines_after_a_header_never_panic(
        lines in proptest::collection::vec("[ -~]{0,80}", 0..8),
    ) {
        let mut text = String::from("{\"type\":\"header\",\"format\":\"sesc-recording\",\"version\":1}\n");
        for l in &lines {
            text.push_str(l);
            text.push('\n');
        }
        plain(text.into_bytes());
    }

    #[test]
    fn mutated_valid_files_never_panic(muts in proptest::collection::vec(mutation(), 1..4)) {
        let valid = valid_file();
        let text = plain_text_of(&valid);
        let mut p = text.clone();
        for m in &muts {
            apply(&mut p, m);
        }
        let (n, err) = plain(p.clone());
        // Only a mutation can make it fail; a pure truncation never does.
        if muts.iter().all(|m| matches!(m, Mutation::Truncate(_))) {
            prop_assert!(err.is_none() || err.as_ref().unwrap().kind() == ErrorKind::NoHeader,
                "{:?}", err.map(|e| e.to_string()));
            prop_assert!(n <= 48);
        }
        let mut z = valid;
        for m in &muts {
            apply(&mut z, m);
        }
        zstd(z);
    }
}

#[test]
fn every_truncation_of_a_valid_file_keeps_a_prefix() {
    let text = plain_text_of(&valid_file());
    let header_len = text.iter().position(|&b| b == b'\n').unwrap() + 1;
    let mut last = 0;
    for cut in 0..=text.len() {
        let (n, err) = plain(text[..cut].to_vec());
        if cut < header_len - 1 {
            assert_eq!(
                err.map(|e| e.kind()),
                Some(ErrorKind::NoHeader),
                "cut {cut}"
            );
            continue;
        }
        assert!(err.is_none(), "cut {cut}: {}", err.unwrap());
        // Records are complete lines before the cut (a complete last line without `\n` counts).
        let complete = text[..cut]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            .saturating_sub(1);
        assert!(
            n == complete || n == complete + 1,
            "cut {cut}: {n} vs {complete}"
        );
        assert!(n >= last);
        last = n;
    }
    assert_eq!(last, 48);
}

#[test]
fn every_truncation_of_a_valid_zst_keeps_a_prefix() {
    let valid = valid_file();
    let mut last = 0;
    for cut in 0..=valid.len() {
        let (n, err) = zstd(valid[..cut].to_vec());
        if let Some(e) = err {
            assert_eq!(e.kind(), ErrorKind::NoHeader, "cut {cut}: {e}");
            assert_eq!(n, 0);
        }
        assert!(n >= last, "cut {cut}");
        last = n;
    }
    assert_eq!(last, 48);
}
