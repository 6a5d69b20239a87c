//! MergedRecords: ordering by t across sources, stability, late records, errors, memory.

use proptest::prelude::*;
use sesc::recording::*;
use std::io::Cursor;

fn board(t: f64, tag: f64) -> Record {
    Record::Board(BoardSample::new(t, [tag, 0.0, 0.0, 0.0]))
}

fn skel(t: f64) -> Record {
    Record::Skeleton(Box::new(SkeletonFrame::empty(t)))
}

fn accel(t: f64) -> Record {
    Record::Accel(AccelSample {
        t,
        mps2: [0.0, -9.81, 0.0],
        device_t: None,
    })
}

fn mark(t: f64, label: &str) -> Record {
    Record::Mark(Mark {
        t,
        label: label.into(),
    })
}

fn some_error() -> RecordingError {
    RecordingReader::from_reader(Cursor::new(b"x\n".to_vec()), "bad")
        .err()
        .unwrap()
}

fn ok(v: Vec<Record>) -> Vec<Result<Record, RecordingError>> {
    v.into_iter().map(Ok).collect()
}

fn ts(v: &[Record]) -> Vec<f64> {
    v.iter().map(Record::t).collect()
}

/// Streams as they arrive at the host: each source in its own order, sources interleaved by
/// arrival time, which differs from `t` by a few milliseconds.
fn arrivals(jitter: &[f64]) -> Vec<Record> {
    let mut v: Vec<(f64, Record)> = Vec::new();
    let mut j = jitter.iter().cycle();
    for i in 0..300 {
        let t = i as f64 * 0.01;
        v.push((t + 0.004 * j.next().unwrap(), board(t, i as f64)));
    }
    for i in 0..90 {
        let t = i as f64 * 0.033 + 0.002;
        v.push((t + 0.02 + 0.005 * j.next().unwrap(), skel(t)));
    }
    for i in 0..30 {
        let t = i as f64 * 0.1 + 0.001;
        v.push((t + 0.003, accel(t)));
    }
    v.push((1.5, mark(1.5, "m")));
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    v.into_iter().map(|(_, r)| r).collect()
}

fn per_source(v: &[Record], s: Source) -> Vec<Record> {
    v.iter().filter(|r| r.source() == s).cloned().collect()
}

proptest! {
    #[test]
    fn interleaved_sources_come_out_sorted(jitter in proptest::collection::vec(0.0..1.0f64, 1..50),
                                           window in prop_oneof![Just(1.0), 0.03..2.0f64]) {
        let input = arrivals(&jitter);
        prop_assert!(input.windows(2).any(|w| w[1].t() < w[0].t()), "input has disorder");
        let mut m = MergedRecords::with_window(ok(input.clone()).into_iter(), window);
        let out: Vec<Record> = m.by_ref().map(Result::unwrap).collect();
        prop_assert_eq!(m.late(), 0);
        prop_assert_eq!(out.len(), input.len());
        let t = ts(&out);
        prop_assert!(t.windows(2).all(|w| w[0] <= w[1]), "sorted");
        for s in [Source::Board, Source::Skeleton, Source::Accel, Source::Mark] {
            prop_assert_eq!(per_source(&out, s), per_source(&input, s));
        }
    }
}

#[test]
fn equal_t_keeps_arrival_order() {
    let input = vec![
        board(1.0, 1.0),
        mark(1.0, "a"),
        skel(1.0),
        board(1.0, 2.0),
        mark(0.5, "b"),
        mark(1.0, "c"),
    ];
    let out: Vec<Record> = MergedRecords::new(ok(input.clone()).into_iter())
        .map(Result::unwrap)
        .collect();
    let mut expected = input.clone();
    expected.sort_by(|a, b| a.t().total_cmp(&b.t())); // stable sort
    assert_eq!(out, expected);
    assert_eq!(out[0], mark(0.5, "b"));
    assert_eq!(out[1], board(1.0, 1.0));
    assert_eq!(out[5], mark(1.0, "c"));
}

#[test]
fn a_record_older_than_the_window_is_emitted_late_and_counted() {
    let mut input: Vec<Record> = (0..100).map(|i| board(i as f64 * 0.1, i as f64)).collect();
    input.insert(60, mark(1.0, "late by 5 s"));
    input.insert(30, mark(2.5, "within the window"));
    let mut m = MergedRecords::with_window(ok(input.clone()).into_iter(), 1.0);
    let out: Vec<Record> = m.by_ref().map(Result::unwrap).collect();
    assert_eq!(out.len(), input.len());
    assert_eq!(m.late(), 1);
    let pos = out
        .iter()
        .position(|r| *r == mark(1.0, "late by 5 s"))
        .unwrap();
    // Emitted as soon as it arrives: right after what was already out of the window.
    assert!(
        out[pos - 1].t() > 4.0 && out[pos - 1].t() < 5.0,
        "{}",
        out[pos - 1].t()
    );
    let rest: Vec<f64> = out
        .iter()
        .filter(|r| r.source() == Source::Board)
        .map(Record::t)
        .collect();
    assert!(rest.windows(2).all(|w| w[0] <= w[1]));
    let within = out
        .iter()
        .position(|r| *r == mark(2.5, "within the window"))
        .unwrap();
    assert!(out[within - 1].t() <= 2.5 && out[within + 1].t() >= 2.5);

    // A wider window absorbs it.
    let mut m = MergedRecords::with_window(ok(input).into_iter(), 6.0);
    let t: Vec<f64> = m.by_ref().map(|r| r.unwrap().t()).collect();
    assert_eq!(m.late(), 0);
    assert!(t.windows(2).all(|w| w[0] <= w[1]));
}

#[test]
fn errors_pass_through_in_position() {
    let input = vec![
        Ok(board(1.0, 0.0)),
        Ok(mark(0.5, "a")),
        Err(some_error()),
        Ok(board(0.2, 1.0)),
    ];
    let mut m = MergedRecords::new(input.into_iter());
    let a = m.next().unwrap().unwrap();
    let b = m.next().unwrap().unwrap();
    assert_eq!((a.t(), b.t()), (0.5, 1.0));
    let e = m.next().unwrap().unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotJson);
    assert_eq!(m.next().unwrap().unwrap().t(), 0.2);
    assert_eq!(m.late(), 1);
    assert!(m.next().is_none());
}

#[test]
fn memory_is_bounded_by_the_window() {
    let input = (0..20_000).map(|i| Ok(board(i as f64 * 0.01, i as f64)));
    let mut m = MergedRecords::with_window(input, 0.5);
    let mut most = 0;
    let mut n = 0;
    while let Some(r) = m.next() {
        r.unwrap();
        n += 1;
        most = most.max(m.buffered());
    }
    assert_eq!(n, 20_000);
    // 0.5 s at 100 Hz, and the one that pushed it over.
    assert!(most <= 52, "held {most}");
    assert!(
        most >= 49,
        "held {most}: the window should hold records back"
    );
}

#[test]
fn window_is_settable() {
    let input = vec![
        board(1.0, 0.0),
        mark(1.0, "a"),
        mark(0.9, "b"),
        board(1.2, 0.0),
    ];
    let mut m = MergedRecords::new(ok(input.clone()).into_iter());
    assert_eq!(m.window(), DEFAULT_REORDER_WINDOW_S);
    m.set_window(0.0);
    assert_eq!(m.window(), 0.0);
    let out: Vec<f64> = m.map(|r| r.unwrap().t()).collect();
    assert_eq!(out, vec![0.9, 1.0, 1.0, 1.2]);
    // Negative windows mean zero.
    assert_eq!(
        MergedRecords::with_window(ok(input).into_iter(), -1.0).window(),
        0.0
    );
}

#[test]
fn a_reader_merges_its_file() {
    let text = [
        r#"{"type":"header","format":"sesc-recording","version":1}"#,
        r#"{"type":"board","t":0.010,"kg":[1,1,1,1]}"#,
        r#"{"type":"skeleton","t":0.004,"joints":{}}"#,
        r#"{"type":"board","t":0.020,"kg":[1,1,1,1]}"#,
        r#"{"type":"accel","t":0.015,"mps2":[0,-9.8,0]}"#,
        r#"{"type":"skeleton","t":0.037,"joints":{}}"#,
        r#"{"type":"board","t":0.030,"kg":[1,1,1,1]}"#,
        r#"{"type":"mark","t":0.0,"label":"start"}"#,
        r#"{"type":"board","t":0.029,"kg":[1,1,1,1]}"#,
    ]
    .join("\n")
        + "\n";
    let r = RecordingReader::from_reader(Cursor::new(text.into_bytes()), "m").unwrap();
    let mut m = r.merged();
    let out: Vec<Result<Record, RecordingError>> = m.by_ref().collect();
    // Board went back in time on line 9: every record before it, sorted, then the error.
    let (last, recs) = out.split_last().unwrap();
    let e = last.as_ref().unwrap_err();
    assert_eq!(
        (e.kind(), e.line()),
        (ErrorKind::TimeWentBackwards, Some(9))
    );
    let t: Vec<f64> = recs.iter().map(|r| r.as_ref().unwrap().t()).collect();
    assert_eq!(t, vec![0.0, 0.004, 0.010, 0.015, 0.020, 0.030, 0.037]);
    assert_eq!(m.late(), 0);
    assert_eq!(m.inner().stats().board, 3);
}
