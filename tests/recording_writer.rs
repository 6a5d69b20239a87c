//! Writer: exact output, refusals, round trip through the reader (plain and .zst), flush.

use proptest::prelude::*;
use sesc::recording::*;
use std::io::Write;
use std::sync::{Arc, Mutex};

/// An in-memory sink that can be read while the writer still holds it.
#[derive(Clone, Default)]
struct SharedBuf(Arc<Mutex<Vec<u8>>>);

impl SharedBuf {
    fn bytes(&self) -> Vec<u8> {
        self.0.lock().unwrap().clone()
    }
    fn text(&self) -> String {
        String::from_utf8(self.bytes()).unwrap()
    }
}

impl Write for SharedBuf {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

fn read_back(bytes: Vec<u8>, zstd: bool) -> (Header, Vec<Record>, ReaderStats) {
    let cursor = std::io::Cursor::new(bytes);
    let mut r = if zstd {
        RecordingReader::from_zstd_reader(cursor, "mem.zst").unwrap()
    } else {
        RecordingReader::from_reader(cursor, "mem").unwrap()
    };
    let recs = r.by_ref().collect::<Result<Vec<_>, _>>().unwrap();
    (r.header().clone(), recs, r.stats().clone())
}

fn doc_header() -> Header {
    let mut h = Header::new();
    h.started_at = Some("2026-12-13T19:00:00Z".into());
    h.subject = Subject {
        id: Some("p017".into()),
        height_m: Some(1.72),
        mass_kg: Some(71.4),
        sex: Some(Sex::Female),
        birth_year: Some(1951),
    };
    h.camera.pose_in_board = Some(CameraPose {
        rotation: [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]],
        translation_m: [0.0, 2.8, 0.8],
    });
    h
}

#[test]
fn writes_the_documented_lines() {
    let buf = SharedBuf::default();
    let mut w = RecordingWriter::new(buf.clone(), &doc_header(), "mem").unwrap();
    w.write(&Record::Board(BoardSample::new(
        12.3456,
        [21.03, 18.77, 19.40, 17.02],
    )))
    .unwrap();
    let mut s = SkeletonFrame::empty(12.3489);
    s.set_joint(Joint::Neck, [0.01, 0.45, 2.73]);
    s.set_joint(Joint::Head, [0.01, 0.62, 2.71]);
    s.confidence[Joint::Head.index()] = Some(0.9);
    w.write(&Record::Skeleton(Box::new(s))).unwrap();
    w.write(&Record::Accel(AccelSample {
        t: 12.4,
        mps2: [0.08, -9.79, -0.61],
        device_t: None,
    }))
    .unwrap();
    w.write(&Record::Mark(Mark {
        t: 30.0,
        label: "posture 3: \"arms\" forward\n".into(),
    }))
    .unwrap();
    let mut b = BoardSample::new(31.0, [1.0, 2.0, 3.0, 4.0]);
    b.raw = Some([0, 1, 65535, 7]);
    b.temp = Some(20.0);
    b.battery = Some(0.5);
    b.device_t = Some(1e-7);
    w.write(&Record::Board(b)).unwrap();
    assert_eq!(w.lines(), 6);
    w.finish().unwrap();
    let expected = [
        r#"{"type":"header","format":"sesc-recording","version":1,"started_at":"2026-12-13T19:00:00Z","subject":{"id":"p017","height_m":1.72,"mass_kg":71.4,"sex":"f","birth_year":1951},"board":{"sensor_spacing_mm":[433.0,238.0],"subject_faces":"top"},"camera":{"pose_in_board":{"rotation":[[1.0,0.0,0.0],[0.0,0.0,-1.0],[0.0,1.0,0.0]],"translation_m":[0.0,2.8,0.8]}}}"#,
        r#"{"type":"board","t":12.3456,"kg":[21.03,18.77,19.4,17.02]}"#,
        r#"{"type":"skeleton","t":12.3489,"joints":{"head":[0.01,0.62,2.71],"neck":[0.01,0.45,2.73]},"confidence":{"head":0.9}}"#,
        r#"{"type":"accel","t":12.4,"mps2":[0.08,-9.79,-0.61]}"#,
        r#"{"type":"mark","t":30.0,"label":"posture 3: \"arms\" forward\n"}"#,
        r#"{"type":"board","t":31.0,"kg":[1.0,2.0,3.0,4.0],"raw":[0,1,65535,7],"temp":20.0,"battery":0.5,"device_t":1e-7}"#,
    ];
    assert_eq!(buf.text(), expected.join("\n") + "\n");
}

#[test]
fn a_default_header_has_only_what_is_set() {
    let buf = SharedBuf::default();
    RecordingWriter::new(buf.clone(), &Header::default(), "mem")
        .unwrap()
        .finish()
        .unwrap();
    assert_eq!(
        buf.text(),
        "{\"type\":\"header\",\"format\":\"sesc-recording\",\"version\":1,\"board\":{\"sensor_spacing_mm\":[433.0,238.0],\"subject_faces\":\"top\"}}\n"
    );
    let (h, recs, _) = read_back(buf.bytes(), false);
    assert_eq!(h, Header::new());
    assert!(recs.is_empty());
}

#[test]
fn refuses_non_finite_numbers_and_time_going_back() {
    let buf = SharedBuf::default();
    let mut w = RecordingWriter::new(buf.clone(), &Header::new(), "out.jsonl").unwrap();
    w.write(&Record::Board(BoardSample::new(1.0, [1.0; 4])))
        .unwrap();
    let cases: Vec<(Record, ErrorKind, &str)> = vec![
        (
            Record::Board(BoardSample::new(2.0, [1.0, f64::NAN, 1.0, 1.0])),
            ErrorKind::NonFinite,
            "kg",
        ),
        (
            Record::Board(BoardSample::new(f64::INFINITY, [1.0; 4])),
            ErrorKind::NonFinite,
            "t",
        ),
        (
            Record::Board(BoardSample::new(0.5, [1.0; 4])),
            ErrorKind::TimeWentBackwards,
            "t",
        ),
        (
            Record::Board(BoardSample {
                temp: Some(f64::NEG_INFINITY),
                ..BoardSample::new(2.0, [1.0; 4])
            }),
            ErrorKind::NonFinite,
            "temp",
        ),
        (
            Record::Accel(AccelSample {
                t: 2.0,
                mps2: [0.0, f64::NAN, 0.0],
                device_t: None,
            }),
            ErrorKind::NonFinite,
            "mps2",
        ),
        (
            Record::Skeleton({
                let mut s = SkeletonFrame::empty(2.0);
                s.set_joint(Joint::LeftKnee, [0.0, 0.0, f64::NAN]);
                Box::new(s)
            }),
            ErrorKind::NonFinite,
            "joints.left_knee",
        ),
        (
            Record::Skeleton({
                let mut s = SkeletonFrame::empty(2.0);
                s.confidence[Joint::Torso.index()] = Some(1.5);
                Box::new(s)
            }),
            ErrorKind::BadValue,
            "confidence.torso",
        ),
        (
            Record::Mark(Mark {
                t: f64::NAN,
                label: String::new(),
            }),
            ErrorKind::NonFinite,
            "t",
        ),
    ];
    for (record, kind, key) in &cases {
        let e = w.write(record).unwrap_err();
        assert_eq!(
            (e.kind(), e.line(), e.key()),
            (*kind, Some(3), Some(*key)),
            "{e}"
        );
        assert!(e.to_string().starts_with("out.jsonl:3: "), "{e}");
    }
    let e = w.write(&cases[0].0).unwrap_err();
    assert_eq!(
        e.to_string(),
        "out.jsonl:3: board record: field \"kg\" is NaN, not a finite number"
    );
    // Nothing refused was written; the writer goes on.
    w.write(&Record::Board(BoardSample::new(1.0, [2.0; 4])))
        .unwrap();
    w.write(&Record::Mark(Mark {
        t: 5.0,
        label: "a".into(),
    }))
    .unwrap();
    w.write(&Record::Mark(Mark {
        t: 0.0,
        label: "marks are free".into(),
    }))
    .unwrap();
    w.write(&Record::Accel(AccelSample {
        t: 0.0,
        mps2: [0.0; 3],
        device_t: None,
    }))
    .unwrap();
    w.flush().unwrap();
    let (_, recs, _) = read_back(buf.bytes(), false);
    assert_eq!(recs.len(), 5);
    assert_eq!(buf.text().lines().count(), 6);
}

#[test]
fn refuses_a_header_the_reader_would_refuse() {
    let mut cases: Vec<(Header, ErrorKind, &str)> = Vec::new();
    let mut h = Header::new();
    h.subject.height_m = Some(-1.0);
    cases.push((h, ErrorKind::BadValue, "subject.height_m"));
    let mut h = Header::new();
    h.subject.mass_kg = Some(f64::NAN);
    cases.push((h, ErrorKind::NonFinite, "subject.mass_kg"));
    let mut h = Header::new();
    h.board.sensor_spacing_mm = [433.0, 0.0];
    cases.push((h, ErrorKind::BadValue, "board.sensor_spacing_mm"));
    let mut h = doc_header();
    h.camera.pose_in_board.as_mut().unwrap().rotation[2][2] = 0.5;
    cases.push((h, ErrorKind::BadValue, "camera.pose_in_board.rotation"));
    let mut h = doc_header();
    h.camera.pose_in_board.as_mut().unwrap().rotation =
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]];
    cases.push((h, ErrorKind::BadValue, "camera.pose_in_board.rotation"));
    let mut h = doc_header();
    h.camera.pose_in_board.as_mut().unwrap().translation_m[1] = f64::INFINITY;
    cases.push((
        h,
        ErrorKind::NonFinite,
        "camera.pose_in_board.translation_m",
    ));
    for (h, kind, key) in cases {
        let buf = SharedBuf::default();
        let e = RecordingWriter::new(buf.clone(), &h, "out.jsonl")
            .err()
            .unwrap();
        assert_eq!(
            (e.kind(), e.line(), e.key()),
            (kind, Some(1), Some(key)),
            "{e}"
        );
        assert!(buf.bytes().is_empty());
    }
}

/// Fails every write after `ok` bytes.
struct FailAfter {
    ok: usize,
}

impl Write for FailAfter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if self.ok == 0 {
            return Err(std::io::Error::other("disk full"));
        }
        let n = buf.len().min(self.ok);
        self.ok -= n;
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn after_an_io_error_the_writer_refuses_everything() {
    let mut w = RecordingWriter::new(FailAfter { ok: 100 }, &Header::new(), "full.jsonl").unwrap();
    let rec = Record::Mark(Mark {
        t: 1.0,
        label: "x".repeat(10_000),
    });
    let e = w.write(&rec).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Io);
    assert!(std::error::Error::source(&e).is_some());
    let e = w.write(&rec).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Io);
    assert!(w.flush().is_err());
    assert!(w.finish().is_err());
}

// ---- round trip ----

fn finite() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => any::<f64>().prop_filter("finite", |x| x.is_finite()),
        1 => -10.0..10.0f64,
        1 => Just(0.0),
    ]
}

fn positive() -> impl Strategy<Value = f64> {
    finite().prop_filter("positive", |x| *x > 0.0)
}

fn rotation() -> impl Strategy<Value = [[f64; 3]; 3]> {
    prop_oneof![
        Just([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
        Just([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
        (-3.2..3.2f64, -3.2..3.2f64, -3.2..3.2f64).prop_map(|(a, b, c)| {
            let (sa, ca) = a.sin_cos();
            let (sb, cb) = b.sin_cos();
            let (sc, cc) = c.sin_cos();
            // Rz(a) · Ry(b) · Rx(c)
            [
                [ca * cb, ca * sb * sc - sa * cc, ca * sb * cc + sa * sc],
                [sa * cb, sa * sb * sc + ca * cc, sa * sb * cc - ca * sc],
                [-sb, cb * sc, cb * cc],
            ]
        }),
    ]
}

fn header() -> BoxedStrategy<Header> {
    let subject = (
        proptest::option::of(".*"),
        proptest::option::of(positive()),
        proptest::option::of(positive()),
        proptest::option::of(prop_oneof![Just(Sex::Female), Just(Sex::Male)]),
        proptest::option::of(any::<i64>()),
    )
        .prop_map(|(id, height_m, mass_kg, sex, birth_year)| Subject {
            id,
            height_m,
            mass_kg,
            sex,
            birth_year,
        });
    let board = (
        positive(),
        positive(),
        prop_oneof![Just(SubjectFaces::Top), Just(SubjectFaces::Bottom)],
    )
        .prop_map(|(x, y, f)| BoardInfo {
            sensor_spacing_mm: [x, y],
            subject_faces: f,
        });
    let pose = proptest::option::of((rotation(), [finite(), finite(), finite()]).prop_map(
        |(rotation, translation_m)| CameraPose {
            rotation,
            translation_m,
        },
    ));
    (proptest::option::of(".*"), subject, board, pose)
        .prop_map(|(started_at, subject, board, pose_in_board)| Header {
            version: FORMAT_VERSION,
            started_at,
            subject,
            board,
            camera: CameraInfo { pose_in_board },
        })
        .boxed()
}

fn record() -> BoxedStrategy<Record> {
    let board = (
        finite(),
        [finite(), finite(), finite(), finite()],
        proptest::option::of(any::<[u16; 4]>()),
        proptest::option::of(finite()),
        proptest::option::of(finite()),
        proptest::option::of(finite()),
    )
        .prop_map(|(t, kg, raw, temp, battery, device_t)| {
            Record::Board(BoardSample {
                t,
                kg,
                raw,
                temp,
                battery,
                device_t,
            })
        });
    let skeleton = (
        finite(),
        // Vecs, not `uniform21`: 21 value trees inline overflow a test thread's stack.
        proptest::collection::vec(
            proptest::option::of([finite(), finite(), finite()]),
            JOINT_COUNT,
        ),
        proptest::collection::vec(
            proptest::option::of(prop_oneof![0.0..=1.0f64, Just(1.0)]),
            JOINT_COUNT,
        ),
        proptest::option::of(finite()),
    )
        .prop_map(|(t, joints, confidence, device_t)| {
            let mut s = SkeletonFrame::empty(t);
            s.joints.copy_from_slice(&joints);
            s.confidence.copy_from_slice(&confidence);
            s.device_t = device_t;
            Record::Skeleton(Box::new(s))
        });
    let accel = (
        finite(),
        [finite(), finite(), finite()],
        proptest::option::of(finite()),
    )
        .prop_map(|(t, mps2, device_t)| Record::Accel(AccelSample { t, mps2, device_t }));
    let mark = (finite(), ".*").prop_map(|(t, label)| Record::Mark(Mark { t, label }));
    prop_oneof![board.boxed(), skeleton.boxed(), accel.boxed(), mark.boxed()].boxed()
}

/// Records whose `t` never decreases within a source.
fn records() -> impl Strategy<Value = Vec<Record>> {
    proptest::collection::vec(record(), 0..24).prop_map(|mut v| {
        v.sort_by(|a, b| a.t().total_cmp(&b.t()));
        v
    })
}

fn write_all(w: &mut RecordingWriter, records: &[Record]) {
    for r in records {
        w.write(r).unwrap();
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn round_trip_plain(h in header(), recs in records()) {
        let buf = SharedBuf::default();
        let mut w = RecordingWriter::new(buf.clone(), &h, "mem").unwrap();
        write_all(&mut w, &recs);
        w.finish().unwrap();
        let (h2, recs2, stats) = read_back(buf.bytes(), false);
        prop_assert_eq!(h2, h);
        prop_assert_eq!(recs2, recs);
        prop_assert_eq!(stats.unknown_fields, 0);
        prop_assert!(!stats.partial_last_line);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn round_trip_zst_file(h in header(), recs in records()) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.jsonl.zst");
        let mut w = RecordingWriter::create(&path, &h).unwrap();
        write_all(&mut w, &recs);
        w.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        prop_assert_eq!(&bytes[..4], &[0x28, 0xb5, 0x2f, 0xfd]); // zstd magic
        let mut r = RecordingReader::open(&path).unwrap();
        let recs2 = r.by_ref().collect::<Result<Vec<_>, _>>().unwrap();
        prop_assert_eq!(r.header(), &h);
        prop_assert_eq!(recs2, recs);
        prop_assert!(!r.stats().truncated_stream);
    }
}

// ---- flush ----

fn sample(i: usize) -> Record {
    match i % 3 {
        0 => Record::Board(BoardSample::new(i as f64 * 0.01, [i as f64, 1.0, 2.0, 3.0])),
        1 => {
            let mut s = SkeletonFrame::empty(i as f64 * 0.01);
            s.set_joint(Joint::Head, [0.0, 0.6, i as f64]);
            Record::Skeleton(Box::new(s))
        }
        _ => Record::Mark(Mark {
            t: i as f64,
            label: format!("mark {i}"),
        }),
    }
}

fn flush_is_readable(name: &str) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    let h = doc_header();
    let mut w = RecordingWriter::create(&path, &h).unwrap();
    let mut written = Vec::new();
    for round in 0..3 {
        for _ in 0..(50 + round * 700) {
            let rec = sample(written.len());
            w.write(&rec).unwrap();
            written.push(rec);
        }
        w.flush().unwrap();
        // Another reader, while the writer still holds the file (as if it died now).
        let mut r = RecordingReader::open(&path).unwrap();
        assert_eq!(r.header(), &h);
        let got = r.by_ref().collect::<Result<Vec<_>, _>>().unwrap();
        assert_eq!(got.len(), written.len(), "{name} round {round}");
        assert_eq!(got, written);
        assert!(!r.stats().partial_last_line);
    }
    // The process "dies": nothing more than the flushes reaches the file.
    std::mem::forget(w);
    let got = RecordingReader::open(&path)
        .unwrap()
        .collect::<Result<Vec<_>, _>>()
        .unwrap();
    assert_eq!(got, written);
}

#[test]
fn after_flush_a_reader_gets_every_record_plain() {
    flush_is_readable("live.jsonl");
}

#[test]
fn after_flush_a_reader_gets_every_record_zst() {
    flush_is_readable("live.jsonl.zst");
}

#[test]
fn finish_ends_the_zst_frame() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("done.jsonl.zst");
    let mut w = RecordingWriter::create(&path, &Header::new()).unwrap();
    w.write(&sample(0)).unwrap();
    w.flush().unwrap();
    let mut r = RecordingReader::open(&path).unwrap();
    assert_eq!(r.by_ref().count(), 1);
    assert!(r.stats().truncated_stream, "flushed but not finished");
    w.finish().unwrap();
    let mut r = RecordingReader::open(&path).unwrap();
    assert_eq!(r.by_ref().count(), 1);
    assert!(!r.stats().truncated_stream);
    // Dropping a writer finishes the file as well.
    let path = dir.path().join("dropped.jsonl.zst");
    {
        let mut w = RecordingWriter::create(&path, &Header::new()).unwrap();
        w.write(&sample(0)).unwrap();
    }
    let mut r = RecordingReader::open(&path).unwrap();
    assert_eq!(r.by_ref().count(), 1);
    assert!(!r.stats().truncated_stream);
}
