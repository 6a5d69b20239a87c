//! Reader: every refusal (kind, line, key), what it counts, partial last lines.

use sesc::recording::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use tracing_subscriber::layer::SubscriberExt;

const HDR: &str = r#"{"type":"header","format":"sesc-recording","version":1}"#;

fn reader(text: &str) -> Result<RecordingReader, RecordingError> {
    RecordingReader::from_reader(std::io::Cursor::new(text.as_bytes().to_vec()), "mem")
}

/// All records, or the first error together with the records returned before it.
fn read_all(text: &str) -> (Vec<Record>, Result<ReaderStats, RecordingError>) {
    let mut r = match reader(text) {
        Ok(r) => r,
        Err(e) => return (Vec::new(), Err(e)),
    };
    let mut out = Vec::new();
    loop {
        match r.next_record() {
            Ok(Some(rec)) => out.push(rec),
            Ok(None) => return (out, Ok(r.stats().clone())),
            Err(e) => {
                // Fused after an error.
                assert!(matches!(r.next_record(), Ok(None)));
                assert!(r.next().is_none());
                return (out, Err(e));
            }
        }
    }
}

fn error(text: &str) -> RecordingError {
    match read_all(text).1 {
        Err(e) => e,
        Ok(stats) => panic!("accepted: {text:?} ({stats:?})"),
    }
}

#[track_caller]
fn refuses(text: &str, kind: ErrorKind, line: u64) -> RecordingError {
    let e = error(text);
    assert_eq!(e.kind(), kind, "{e}");
    assert_eq!(e.line(), Some(line), "{e}");
    assert_eq!(e.file(), "mem");
    assert!(e.to_string().starts_with(&format!("mem:{line}: ")), "{e}");
    e
}

#[track_caller]
fn refuses_key(text: &str, kind: ErrorKind, line: u64, key: &str) -> RecordingError {
    let e = refuses(text, kind, line);
    assert_eq!(e.key(), Some(key), "{e}");
    assert!(e.to_string().contains(&format!("\"{key}")), "{e}");
    e
}

fn with_header(lines: &[&str]) -> String {
    let mut s = String::from(HDR);
    s.push('\n');
    for l in lines {
        s.push_str(l);
        s.push('\n');
    }
    s
}

fn header_line(extra: &str) -> String {
    format!(
        "{{\"type\":\"header\",\"format\":\"sesc-recording\",\"version\":1,{extra}}}\n{}\n",
        r#"{"type":"mark","t":0,"label":"x"}"#
    )
}

#[test]
fn empty_file_has_no_header() {
    let e = error("");
    assert_eq!(e.kind(), ErrorKind::NoHeader);
    assert_eq!(e.line(), None);
    assert_eq!(e.to_string(), "mem: empty file: no header");
}

#[test]
fn line_one_must_be_the_header() {
    let e = refuses(
        "{\"type\":\"board\",\"t\":0,\"kg\":[1,2,3,4]}\n",
        ErrorKind::NoHeader,
        1,
    );
    assert_eq!(
        e.to_string(),
        "mem:1: not a sesc recording: line 1 is a \"board\" record, not the header"
    );
    refuses("\n".repeat(3).as_str(), ErrorKind::NoHeader, 1);
    refuses("{\"format\":\"sesc-recording\"}\n", ErrorKind::NoHeader, 1);
    refuses("hello\n", ErrorKind::NotJson, 1);
    refuses("[1,2]\n", ErrorKind::NotAnObject, 1);
    // An incomplete header alone: dropped as a partial line, so there is no header.
    refuses(r#"{"type":"header","form"#, ErrorKind::NoHeader, 1);
}

#[test]
fn header_format_and_version() {
    let e = refuses_key(
        "{\"type\":\"header\",\"format\":\"other\",\"version\":1}\n",
        ErrorKind::WrongFormat,
        1,
        "format",
    );
    assert_eq!(
        e.to_string(),
        "mem:1: header: field \"format\" is \"other\", not \"sesc-recording\""
    );
    refuses_key(
        "{\"type\":\"header\",\"version\":1}\n",
        ErrorKind::MissingField,
        1,
        "format",
    );
    refuses_key(
        "{\"type\":\"header\",\"format\":7,\"version\":1}\n",
        ErrorKind::WrongType,
        1,
        "format",
    );
    let e = refuses_key(
        "{\"type\":\"header\",\"format\":\"sesc-recording\",\"version\":2}\n",
        ErrorKind::NewerVersion,
        1,
        "version",
    );
    assert!(e.to_string().contains("\"version\" is 2, newer"), "{e}");
    for (v, kind) in [
        ("0", ErrorKind::BadValue),
        ("-1", ErrorKind::BadValue),
        ("1.5", ErrorKind::BadValue),
        ("\"1\"", ErrorKind::WrongType),
        ("null", ErrorKind::WrongType),
    ] {
        let text =
            format!("{{\"type\":\"header\",\"format\":\"sesc-recording\",\"version\":{v}}}\n");
        refuses_key(&text, kind, 1, "version");
    }
    refuses_key(
        "{\"type\":\"header\",\"format\":\"sesc-recording\"}\n",
        ErrorKind::MissingField,
        1,
        "version",
    );
}

#[test]
fn header_fields_are_checked_by_key_path() {
    use ErrorKind::*;
    let cases: &[(&str, ErrorKind, &str)] = &[
        (r#""started_at":5"#, WrongType, "started_at"),
        (r#""subject":[]"#, WrongType, "subject"),
        (r#""subject":{"id":17}"#, WrongType, "subject.id"),
        (
            r#""subject":{"height_m":-1.7}"#,
            BadValue,
            "subject.height_m",
        ),
        (r#""subject":{"height_m":0}"#, BadValue, "subject.height_m"),
        (
            r#""subject":{"height_m":"1.7"}"#,
            WrongType,
            "subject.height_m",
        ),
        (
            r#""subject":{"height_m":1e999}"#,
            NonFinite,
            "subject.height_m",
        ),
        (r#""subject":{"mass_kg":-70}"#, BadValue, "subject.mass_kg"),
        (r#""subject":{"sex":"x"}"#, BadValue, "subject.sex"),
        (r#""subject":{"sex":1}"#, WrongType, "subject.sex"),
        (
            r#""subject":{"birth_year":1951.5}"#,
            WrongType,
            "subject.birth_year",
        ),
        (
            r#""board":{"sensor_spacing_mm":[433]}"#,
            WrongType,
            "board.sensor_spacing_mm",
        ),
        (
            r#""board":{"sensor_spacing_mm":[0,238]}"#,
            BadValue,
            "board.sensor_spacing_mm",
        ),
        (
            r#""board":{"sensor_spacing_mm":[433,"a"]}"#,
            WrongType,
            "board.sensor_spacing_mm",
        ),
        (
            r#""board":{"subject_faces":"left"}"#,
            BadValue,
            "board.subject_faces",
        ),
        (
            r#""board":{"subject_faces":true}"#,
            WrongType,
            "board.subject_faces",
        ),
        (
            r#""camera":{"pose_in_board":5}"#,
            WrongType,
            "camera.pose_in_board",
        ),
        (
            r#""camera":{"pose_in_board":{"rotation":[[1,0,0],[0,1,0]],"translation_m":[0,0,0]}}"#,
            WrongType,
            "camera.pose_in_board.rotation",
        ),
        (
            r#""camera":{"pose_in_board":{"rotation":[[1,0,0],[0,1,0],[0,0]],"translation_m":[0,0,0]}}"#,
            WrongType,
            "camera.pose_in_board.rotation",
        ),
        (
            r#""camera":{"pose_in_board":{"rotation":[[1,0,0],[0,1,0],[0,0,1.01]],"translation_m":[0,0,0]}}"#,
            BadValue,
            "camera.pose_in_board.rotation",
        ),
        (
            r#""camera":{"pose_in_board":{"rotation":[[1,0,0],[0,1,0],[0,0,-1]],"translation_m":[0,0,0]}}"#,
            BadValue,
            "camera.pose_in_board.rotation",
        ),
        (
            r#""camera":{"pose_in_board":{"rotation":[[1,0,0],[0,1,0],[0,0,1]]}}"#,
            MissingField,
            "camera.pose_in_board.translation_m",
        ),
        (
            r#""camera":{"pose_in_board":{"translation_m":[0,0,0]}}"#,
            MissingField,
            "camera.pose_in_board.rotation",
        ),
        (
            r#""camera":{"pose_in_board":{"rotation":[[1,0,0],[0,1,0],[0,0,1]],"translation_m":[0,0]}}"#,
            WrongType,
            "camera.pose_in_board.translation_m",
        ),
    ];
    for (extra, kind, key) in cases {
        let e = refuses_key(&header_line(extra), *kind, 1, key);
        assert!(e.to_string().starts_with("mem:1: header: "), "{e}");
    }
    let e = error(&header_line(r#""subject":{"height_m":-1.7}"#));
    assert_eq!(
        e.to_string(),
        "mem:1: header: field \"subject.height_m\" must be positive, got -1.7"
    );
}

#[test]
fn header_values_and_defaults() {
    let r = reader(&header_line(
        r#""started_at":"2026-12-13T19:00:00Z","subject":{"id":"p017","height_m":1.72,"mass_kg":71.4,"sex":"f","birth_year":1951},"camera":{"pose_in_board":{"rotation":[[1,0,0],[0,0,-1],[0,1,0]],"translation_m":[0.0,2.8,0.8]}}"#,
    ))
    .unwrap();
    let h = r.header();
    assert_eq!(h.version, 1);
    assert_eq!(h.started_at.as_deref(), Some("2026-12-13T19:00:00Z"));
    assert_eq!(h.subject.id.as_deref(), Some("p017"));
    assert_eq!(h.subject.height_m, Some(1.72));
    assert_eq!(h.subject.mass_kg, Some(71.4));
    assert_eq!(h.subject.sex, Some(Sex::Female));
    assert_eq!(h.subject.birth_year, Some(1951));
    assert_eq!(h.board, BoardInfo::default());
    let pose = h.camera.pose_in_board.unwrap();
    assert_eq!(
        pose.rotation,
        [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]
    );
    assert_eq!(pose.translation_m, [0.0, 2.8, 0.8]);

    let r = reader(&header_line(
        r#""board":{"sensor_spacing_mm":[430,240],"subject_faces":"bottom"},"subject":{"height_m":null}"#,
    ))
    .unwrap();
    assert_eq!(r.header().board.sensor_spacing_mm, [430.0, 240.0]);
    assert_eq!(r.header().board.subject_faces, SubjectFaces::Bottom);
    assert_eq!(r.header().subject, Subject::default());
}

#[test]
fn lines_that_are_not_json_objects() {
    let e = refuses(
        &with_header(&["{\"type\":\"mark\",\"t\":1,\"label\":\"a\"}", "{oops"]),
        ErrorKind::NotJson,
        3,
    );
    assert!(e.to_string().starts_with("mem:3: not JSON: "), "{e}");
    let e = refuses(
        &with_header(&[r#"{"type":"board","t":1,"kg":[NaN,1,2,3]}"#]),
        ErrorKind::NotJson,
        2,
    );
    assert!(
        e.to_string()
            .contains("NaN and infinity are not valid numbers"),
        "{e}"
    );
    let e = refuses(
        &with_header(&[r#"{"type":"accel","t":1,"mps2":[-Infinity,1,2]}"#]),
        ErrorKind::NotJson,
        2,
    );
    assert!(e.to_string().contains("found -Infinity"), "{e}");
    refuses(&with_header(&["42"]), ErrorKind::NotAnObject, 2);
    refuses(&with_header(&["\"board\""]), ErrorKind::NotAnObject, 2);
    refuses(&with_header(&[r#"{"t":1}"#]), ErrorKind::MissingField, 2);
    refuses_key(
        &with_header(&[r#"{"type":3,"t":1}"#]),
        ErrorKind::WrongType,
        2,
        "type",
    );
    refuses_key(&with_header(&[HDR]), ErrorKind::BadValue, 2, "type");
    let mut bytes = with_header(&[]).into_bytes();
    bytes.extend_from_slice(b"{\"type\":\"mark\",\"t\":1,\"label\":\"\xff\"}\n");
    let e = RecordingReader::from_reader(std::io::Cursor::new(bytes), "mem")
        .unwrap()
        .next()
        .unwrap()
        .unwrap_err();
    assert_eq!((e.kind(), e.line()), (ErrorKind::NotJson, Some(2)));
}

#[test]
fn out_of_range_numbers_name_the_key() {
    let e = refuses_key(
        &with_header(&[r#"{"type":"board","t":1,"kg":[1,2,1e999,4]}"#]),
        ErrorKind::NonFinite,
        2,
        "kg",
    );
    assert_eq!(
        e.to_string(),
        "mem:2: board record: field \"kg[2]\" is out of range (not a finite f64)"
    );
    refuses_key(
        &with_header(&[r#"{"type":"skeleton","t":-1e999,"joints":{}}"#]),
        ErrorKind::NonFinite,
        2,
        "t",
    );
    refuses_key(
        &with_header(&[r#"{"type":"skeleton","t":1,"joints":{"head":[0,1e400,0]}}"#]),
        ErrorKind::NonFinite,
        2,
        "joints.head",
    );
}

#[test]
fn record_fields() {
    use ErrorKind::*;
    let cases: &[(&str, ErrorKind, &str)] = &[
        (r#"{"type":"board","kg":[1,2,3,4]}"#, MissingField, "t"),
        (r#"{"type":"board","t":"1","kg":[1,2,3,4]}"#, WrongType, "t"),
        (
            r#"{"type":"board","t":null,"kg":[1,2,3,4]}"#,
            WrongType,
            "t",
        ),
        (r#"{"type":"board","t":1}"#, MissingField, "kg"),
        (r#"{"type":"board","t":1,"kg":[1,2,3]}"#, WrongType, "kg"),
        (
            r#"{"type":"board","t":1,"kg":[1,2,3,"4"]}"#,
            WrongType,
            "kg",
        ),
        (r#"{"type":"board","t":1,"kg":{"tr":1}}"#, WrongType, "kg"),
        (
            r#"{"type":"board","t":1,"kg":[1,2,3,4],"raw":[1,2,3]}"#,
            WrongType,
            "raw",
        ),
        (
            r#"{"type":"board","t":1,"kg":[1,2,3,4],"raw":[1,2,3,"4"]}"#,
            WrongType,
            "raw",
        ),
        (
            r#"{"type":"board","t":1,"kg":[1,2,3,4],"raw":[1,2,3,65536]}"#,
            BadValue,
            "raw",
        ),
        (
            r#"{"type":"board","t":1,"kg":[1,2,3,4],"raw":[1,2,3,-1]}"#,
            BadValue,
            "raw",
        ),
        (
            r#"{"type":"board","t":1,"kg":[1,2,3,4],"raw":[1,2,3,1.5]}"#,
            BadValue,
            "raw",
        ),
        (
            r#"{"type":"board","t":1,"kg":[1,2,3,4],"temp":"hot"}"#,
            WrongType,
            "temp",
        ),
        (
            r#"{"type":"board","t":1,"kg":[1,2,3,4],"battery":[]}"#,
            WrongType,
            "battery",
        ),
        (
            r#"{"type":"board","t":1,"kg":[1,2,3,4],"device_t":true}"#,
            WrongType,
            "device_t",
        ),
        (r#"{"type":"skeleton","t":1}"#, MissingField, "joints"),
        (
            r#"{"type":"skeleton","t":1,"joints":[]}"#,
            WrongType,
            "joints",
        ),
        (
            r#"{"type":"skeleton","t":1,"joints":{"head":[1,2]}}"#,
            WrongType,
            "joints.head",
        ),
        (
            r#"{"type":"skeleton","t":1,"joints":{},"confidence":{"neck":1.5}}"#,
            BadValue,
            "confidence.neck",
        ),
        (
            r#"{"type":"skeleton","t":1,"joints":{},"confidence":{"neck":"high"}}"#,
            WrongType,
            "confidence.neck",
        ),
        (
            r#"{"type":"skeleton","t":1,"joints":{},"confidence":[]}"#,
            WrongType,
            "confidence",
        ),
        (r#"{"type":"accel","t":1}"#, MissingField, "mps2"),
        (
            r#"{"type":"accel","t":1,"mps2":[0,-9.8]}"#,
            WrongType,
            "mps2",
        ),
        (r#"{"type":"mark","t":1}"#, MissingField, "label"),
        (r#"{"type":"mark","t":1,"label":3}"#, WrongType, "label"),
        (r#"{"type":"mark","label":"x"}"#, MissingField, "t"),
    ];
    for (line, kind, key) in cases {
        let text = with_header(&[r#"{"type":"mark","t":0,"label":"ok"}"#, line]);
        let (before, res) = read_all(&text);
        assert_eq!(before.len(), 1, "{line}");
        let e = res.unwrap_err();
        assert_eq!(
            (e.kind(), e.line(), e.key()),
            (*kind, Some(3), Some(*key)),
            "{e}"
        );
    }
    let e = error(&with_header(&[r#"{"type":"board","t":1,"kg":[1,2,3]}"#]));
    assert_eq!(
        e.to_string(),
        "mem:2: board record: field \"kg\" must be an array of 4 numbers, got an array of 3 items"
    );
    let e = error(&with_header(&[r#"{"type":"board","t":1}"#]));
    assert_eq!(e.to_string(), "mem:2: board record: missing field \"kg\"");
}

#[test]
fn time_must_not_go_backwards_within_a_source() {
    let text = with_header(&[
        r#"{"type":"board","t":2,"kg":[1,2,3,4]}"#,
        r#"{"type":"skeleton","t":1.5,"joints":{}}"#,
        r#"{"type":"mark","t":9,"label":"a"}"#,
        r#"{"type":"mark","t":0,"label":"marks are free"}"#,
        r#"{"type":"accel","t":0.1,"mps2":[0,-9.8,0]}"#,
        r#"{"type":"board","t":2,"kg":[1,2,3,4]}"#,
        r#"{"type":"skeleton","t":1.5,"joints":{}}"#,
        r#"{"type":"board","t":1.999,"kg":[1,2,3,4]}"#,
        r#"{"type":"board","t":5,"kg":[1,2,3,4]}"#,
    ]);
    let (before, res) = read_all(&text);
    assert_eq!(before.len(), 7);
    let e = res.unwrap_err();
    assert_eq!(
        (e.kind(), e.line(), e.key()),
        (ErrorKind::TimeWentBackwards, Some(9), Some("t"))
    );
    assert_eq!(
        e.to_string(),
        "mem:9: board record: t 1.999 is earlier than the previous board record's t 2 (line 7); t must not decrease within a source"
    );
    let text = with_header(&[
        r#"{"type":"accel","t":3,"mps2":[0,-9.8,0]}"#,
        r#"{"type":"accel","t":2,"mps2":[0,-9.8,0]}"#,
    ]);
    refuses(&text, ErrorKind::TimeWentBackwards, 3);
}

#[test]
fn reads_the_documented_examples() {
    let text = "{\"type\":\"header\",\"format\":\"sesc-recording\",\"version\":1,\n";
    // The doc wraps its header over lines for reading; a real header is one line.
    assert_eq!(error(text).kind(), ErrorKind::NotJson);
    let text = with_header(&[
        r#"{"type":"board","t":12.3456,"kg":[21.03,18.77,19.40,17.02]}"#,
        r#"{"type":"skeleton","t":12.3489,"joints":{"head":[0.01,0.62,2.71],"neck":[0.01,0.45,2.73]},"confidence":{"head":0.9}}"#,
        r#"{"type":"accel","t":12.4000,"mps2":[0.08,-9.79,-0.61]}"#,
        r#"{"type":"mark","t":30.0,"label":"posture 3: arms forward"}"#,
    ]);
    let (recs, stats) = read_all(&text);
    let stats = stats.unwrap();
    assert_eq!(
        (stats.board, stats.skeleton, stats.accel, stats.mark),
        (1, 1, 1, 1)
    );
    assert_eq!(stats.lines, 5);
    assert_eq!(
        recs[0],
        Record::Board(BoardSample::new(12.3456, [21.03, 18.77, 19.40, 17.02]))
    );
    let Record::Skeleton(s) = &recs[1] else {
        panic!()
    };
    assert_eq!(s.joint(Joint::Head), Some([0.01, 0.62, 2.71]));
    assert_eq!(s.joint(Joint::Neck), Some([0.01, 0.45, 2.73]));
    assert_eq!(s.joint(Joint::Torso), None);
    assert_eq!(s.confidence[Joint::Head.index()], Some(0.9));
    assert_eq!(s.confidence[Joint::Neck.index()], None);
    assert_eq!(
        recs[2],
        Record::Accel(AccelSample {
            t: 12.4,
            mps2: [0.08, -9.79, -0.61],
            device_t: None
        })
    );
    assert_eq!(
        recs[3],
        Record::Mark(Mark {
            t: 30.0,
            label: "posture 3: arms forward".into()
        })
    );
}

#[test]
fn unknown_things_are_skipped_and_counted() {
    let lines = [
        r#"{"type":"header","format":"sesc-recording","version":1,"site":"lab 2","subject":{"id":"a","shoe":42},"board":{"model":"RVL-021"},"camera":{"model":"kinect","pose_in_board":{"rotation":[[1,0,0],[0,1,0],[0,0,1]],"translation_m":[0,0,0],"fit_rms":0.01}}}"#,
        r#"{"type":"board","t":1,"kg":[1,2,3,4],"raw":[1,2,3,65535],"temp":20,"battery":0.5,"device_t":99,"x":1}"#,
        "",
        "   \t\r",
        r#"{"type":"gyro","t":1,"rad_s":[0,0,0]}"#,
        r#"{"type":"gyro"}"#,
        r#"{"type":"audio","whatever":true}"#,
        r#"{"type":"skeleton","t":1,"joints":{"head":[0,0,1],"left_toe":[0,0,0],"pelvis":[1,1,1]},"confidence":{"head":1,"left_toe":0.5},"user":1,"device_t":3}"#,
        r#"{"type":"accel","t":1,"mps2":[0,-9.8,0],"temp":3}"#,
        r#"{"type":"mark","t":1,"label":"x","by":"therapist"}"#,
        r#"{"type":"board","t":2,"kg":[1,2,3,4],"raw":null,"temp":null}"#,
    ];
    let text = lines.join("\n") + "\n";
    let (recs, stats) = read_all(&text);
    let stats = stats.unwrap();
    assert_eq!(recs.len(), 5);
    assert_eq!(stats.lines, 11);
    assert_eq!(stats.blank_lines, 2);
    assert_eq!(stats.unknown_types.get("gyro"), Some(&2));
    assert_eq!(stats.unknown_types.get("audio"), Some(&1));
    assert_eq!(stats.unknown_types.len(), 2);
    // header: site, shoe, model, model, fit_rms; records: x, user, temp(accel), by.
    assert_eq!(stats.unknown_fields, 9);
    assert_eq!(stats.unknown_joints, 2);
    assert!(!stats.partial_last_line);
    let Record::Board(b) = &recs[0] else { panic!() };
    assert_eq!(b.raw, Some([1, 2, 3, 65535]));
    assert_eq!(
        (b.temp, b.battery, b.device_t),
        (Some(20.0), Some(0.5), Some(99.0))
    );
    let Record::Skeleton(s) = &recs[1] else {
        panic!()
    };
    assert_eq!(s.joint(Joint::Pelvis), Some([1.0, 1.0, 1.0]));
    assert_eq!(s.device_t, Some(3.0));
    assert_eq!(
        recs[4],
        Record::Board(BoardSample::new(2.0, [1.0, 2.0, 3.0, 4.0]))
    );
}

#[test]
fn too_long_a_line_is_refused() {
    let long = format!(
        "{{\"type\":\"mark\",\"t\":1,\"label\":\"{}\"}}",
        "x".repeat(MAX_LINE_BYTES)
    );
    refuses(&with_header(&[&long]), ErrorKind::LineTooLong, 2);
    let fits = format!(
        "{{\"type\":\"mark\",\"t\":1,\"label\":\"{}\"}}",
        "x".repeat(MAX_LINE_BYTES - 100)
    );
    assert_eq!(read_all(&with_header(&[&fits])).0.len(), 1);
}

#[test]
fn records_before_an_error_stay_returned_and_the_reader_is_fused() {
    let text = with_header(&[
        r#"{"type":"mark","t":1,"label":"a"}"#,
        r#"{"type":"mark","t":2,"label":"b"}"#,
        "garbage",
        r#"{"type":"mark","t":3,"label":"c"}"#,
    ]);
    let mut r = reader(&text).unwrap();
    assert!(matches!(r.next(), Some(Ok(_))));
    assert!(matches!(r.next(), Some(Ok(_))));
    let e = r.next().unwrap().unwrap_err();
    assert_eq!((e.kind(), e.line()), (ErrorKind::NotJson, Some(4)));
    assert!(r.next().is_none());
    assert!(r.next().is_none());
    assert_eq!(r.stats().mark, 2);
}

// ---- partial last line ----

struct WarnCounter(Arc<AtomicUsize>);

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for WarnCounter {
    fn on_event(&self, event: &tracing::Event<'_>, _: tracing_subscriber::layer::Context<'_, S>) {
        if *event.metadata().level() == tracing::Level::WARN {
            self.0.fetch_add(1, Ordering::SeqCst);
        }
    }
}

fn count_warnings<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let n = Arc::new(AtomicUsize::new(0));
    let subscriber = tracing_subscriber::registry().with(WarnCounter(n.clone()));
    let out = tracing::subscriber::with_default(subscriber, f);
    (out, n.load(Ordering::SeqCst))
}

#[test]
fn a_partial_last_line_is_dropped_with_one_warning() {
    let full = with_header(&[
        r#"{"type":"board","t":1,"kg":[1,2,3,4]}"#,
        r#"{"type":"board","t":2,"kg":[1,2,3,4]}"#,
    ]);
    let text = format!("{full}{}", r#"{"type":"board","t":3,"kg":[1,2"#);
    let ((recs, stats), warnings) = count_warnings(|| read_all(&text));
    let stats = stats.unwrap();
    assert_eq!(recs.len(), 2);
    assert!(stats.partial_last_line);
    assert!(!stats.truncated_stream);
    assert_eq!(stats.lines, 4);
    assert_eq!(warnings, 1);

    // Cut anywhere inside the last line: the first two records are kept.
    let last =
        r#"{"type":"skeleton","t":3,"joints":{"head":[0.1,0.2,3e0]},"confidence":{"head":0.5}}"#;
    for cut in 1..last.len() {
        let text = format!("{full}{}", &last[..cut]);
        let (recs, stats) = read_all(&text);
        let stats = stats.unwrap_or_else(|e| panic!("cut {cut}: {e}"));
        assert_eq!(recs.len(), 2, "cut {cut}");
        assert!(stats.partial_last_line, "cut {cut}");
    }
}

#[test]
fn a_complete_last_line_without_newline_is_accepted() {
    let text = format!("{HDR}\n{}", r#"{"type":"board","t":1,"kg":[1,2,3,4]}"#);
    let ((recs, stats), warnings) = count_warnings(|| read_all(&text));
    let stats = stats.unwrap();
    assert_eq!(recs.len(), 1);
    assert!(!stats.partial_last_line);
    assert_eq!(warnings, 0);
    // A header alone without newline is a file with no records.
    let (recs, stats) = read_all(HDR);
    assert!(recs.is_empty());
    assert!(!stats.unwrap().partial_last_line);
    // A complete but invalid last line is an error, not a partial line.
    let text = format!("{HDR}\n{}", r#"{"type":"board","t":1,"kg":[1,2,3]}"#);
    assert_eq!(error(&text).kind(), ErrorKind::WrongType);
}

#[test]
fn open_reads_plain_and_zst_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let text = with_header(&[r#"{"type":"mark","t":1,"label":"a"}"#]);
    let plain = dir.path().join("s.jsonl");
    std::fs::write(&plain, &text).unwrap();
    let zst = dir.path().join("s.jsonl.zst");
    std::fs::write(&zst, zstd::encode_all(text.as_bytes(), 3).unwrap()).unwrap();
    for p in [&plain, &zst] {
        let recs: Vec<_> = RecordingReader::open(p)
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(recs.len(), 1);
    }
    // A plain file named .zst is not zstd.
    let fake = dir.path().join("fake.zst");
    std::fs::write(&fake, &text).unwrap();
    let e = RecordingReader::open(&fake).err().unwrap();
    assert_eq!(e.kind(), ErrorKind::Decompression, "{e}");
    let missing = dir.path().join("missing.jsonl");
    let e = RecordingReader::open(&missing).err().unwrap();
    assert_eq!((e.kind(), e.line()), (ErrorKind::Io, None));
    assert!(e.to_string().starts_with(&missing.display().to_string()));
    // Error messages name the path.
    let bad = dir.path().join("bad.jsonl");
    std::fs::write(&bad, format!("{HDR}\nnope\n")).unwrap();
    let e = RecordingReader::open(&bad)
        .unwrap()
        .next()
        .unwrap()
        .unwrap_err();
    assert!(
        e.to_string()
            .starts_with(&format!("{}:2: not JSON", bad.display())),
        "{e}"
    );
}

#[test]
fn a_truncated_zst_keeps_every_complete_line_with_one_warning() {
    const N: usize = 20_000;
    let mut text = String::from(HDR);
    text.push('\n');
    // Enough for several zstd blocks (128 KiB of text each).
    for i in 0..N {
        text.push_str(&format!(
            "{{\"type\":\"board\",\"t\":{},\"kg\":[{},2,3,4]}}\n",
            i as f64 * 0.01,
            i
        ));
    }
    let packed = zstd::encode_all(text.as_bytes(), 3).unwrap();
    let mut seen_partial = false;
    for cut in [
        packed.len() - 1,
        packed.len() - 4,
        packed.len() / 2,
        packed.len() / 3,
        40,
    ] {
        let bytes = packed[..cut].to_vec();
        let ((n, stats, error), warnings) = count_warnings(|| {
            match RecordingReader::from_zstd_reader(std::io::Cursor::new(bytes), "mem.zst") {
                Err(e) => (0, None, Some(e)),
                Ok(mut r) => {
                    let mut n = 0;
                    let mut error = None;
                    for rec in r.by_ref() {
                        match rec {
                            Ok(Record::Board(b)) => {
                                assert_eq!(b.kg[0], n as f64);
                                n += 1
                            }
                            Ok(other) => panic!("{other:?}"),
                            Err(e) => error = Some(e),
                        }
                    }
                    (n, Some(r.stats().clone()), error)
                }
            }
        });
        if let Some(e) = error {
            // Cut so early that not even the header decoded.
            assert_eq!(e.kind(), ErrorKind::NoHeader, "cut {cut}: {e}");
            assert_eq!(cut, 40);
            assert_eq!(
                e.to_string(),
                "mem.zst: the zstd stream ends before line 1 is complete: no header"
            );
            continue;
        }
        let stats = stats.unwrap();
        assert!(stats.truncated_stream, "cut {cut}");
        assert!(n < N, "cut {cut}");
        if cut >= packed.len() / 3 {
            assert!(n > 1000, "cut {cut}: only {n}");
        }
        seen_partial |= stats.partial_last_line;
        assert_eq!(warnings, 1, "cut {cut}");
    }
    assert!(seen_partial);
    // The whole stream: no truncation, no warning.
    let ((n, stats), warnings) = count_warnings(|| {
        let mut r =
            RecordingReader::from_zstd_reader(std::io::Cursor::new(packed), "mem.zst").unwrap();
        let n = r.by_ref().filter(|x| x.is_ok()).count();
        (n, r.stats().clone())
    });
    assert_eq!(n, N);
    assert!(!stats.truncated_stream && !stats.partial_last_line);
    assert_eq!(warnings, 0);
}

#[test]
fn corrupt_zst_is_a_decompression_error() {
    let mut text = String::from(HDR);
    text.push('\n');
    for i in 0..3000 {
        text.push_str(&format!(
            "{{\"type\":\"mark\",\"t\":{i},\"label\":\"n{}\"}}\n",
            i * 7919 % 1000
        ));
    }
    let mut packed = zstd::encode_all(text.as_bytes(), 3).unwrap();
    let n = packed.len();
    for b in &mut packed[n / 2..n / 2 + 64] {
        *b ^= 0x5a;
    }
    let e = match RecordingReader::from_zstd_reader(std::io::Cursor::new(packed), "mem.zst") {
        Err(e) => e,
        Ok(mut r) => r
            .by_ref()
            .find_map(Result::err)
            .expect("corruption detected"),
    };
    assert!(
        matches!(e.kind(), ErrorKind::Decompression | ErrorKind::NotJson),
        "{e}"
    );
}
