//! Kill safety: a writer process SIGKILLed at random moments never corrupts the store and
//! loses at most the session it had in progress.
//!
//! The test re-executes its own binary (`--exact writer_child`) with `SESC_STORE_KILL_DB` set;
//! that child opens the store and writes subjects, identifications and sessions as fast as it
//! can until the parent kills it. After each kill the parent checks the database raw (before
//! any `Store::open` touches it), then through `Store::open`, against what the child can
//! have written (every value the child writes is derived from a tag the parent can parse).
//! The seed of the random kill times is printed; `SESC_STORE_KILL_SEED` replays one.

mod store_support;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rusqlite::Connection;
use sesc::body::ModelKind;
use sesc::store::{now_rfc3339, SessionRecord, Store, SubjectRecord, LATEST_VERSION};
use store_support::profile;

const DB_ENV: &str = "SESC_STORE_KILL_DB";
const ROUND_ENV: &str = "SESC_STORE_KILL_ROUND";
const SEED_ENV: &str = "SESC_STORE_KILL_SEED";
const CHILD_TEST: &str = "writer_child";
const READY: &str = "STORE-WRITER-READY";
const ROUNDS: u64 = 20;

/// Everything the child writes for iteration `k` of round `round`.
struct Step {
    subject: Option<String>,
    tag: String,
    seed: u64,
    kind: ModelKind,
    board_offset: bool,
}

fn step(round: u64, k: u64) -> Step {
    Step {
        subject: (k % 5 != 4).then(|| format!("s{}", k % 3)),
        tag: format!("r{round}-k{k}"),
        seed: round * 1_000_000 + k,
        kind: if k.is_multiple_of(2) {
            ModelKind::Reduced
        } else {
            ModelKind::PerSide
        },
        board_offset: k.is_multiple_of(3),
    }
}

fn parse_tag(tag: &str) -> (u64, u64) {
    let (r, k) = tag
        .strip_prefix('r')
        .and_then(|t| t.split_once("-k"))
        .unwrap_or_else(|| panic!("bad tag {tag:?}"));
    (r.parse().unwrap(), k.parse().unwrap())
}

fn summary(s: &Step, k: u64) -> serde_json::Value {
    serde_json::json!({
        "tag": s.tag,
        "subject": s.subject,
        "ticks": k * 15,
        "padding": "x".repeat((k % 7) as usize * 300),
    })
}

/// The child: runs only when the parent sets `SESC_STORE_KILL_DB`; a no-op otherwise.
#[test]
fn writer_child() {
    let Some(path) = std::env::var_os(DB_ENV) else {
        return;
    };
    let round: u64 = std::env::var(ROUND_ENV).unwrap().parse().unwrap();
    let mut store = Store::open(Path::new(&path)).unwrap();
    println!("{READY}");
    std::io::stdout().flush().unwrap();
    // Bounded, so an orphan (parent died before killing it) goes away by itself.
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut k = 0;
    while Instant::now() < deadline {
        let s = step(round, k);
        if let Some(subject) = &s.subject {
            store
                .upsert_subject(&SubjectRecord {
                    height_m: Some(1.5 + (k % 50) as f64 * 0.01),
                    birth_year: Some(1950 + (k % 60) as i64),
                    ..SubjectRecord::new(subject.clone())
                })
                .unwrap();
        }
        let session = store
            .start_session(s.subject.as_deref(), &now_rfc3339(), Some(&s.tag))
            .unwrap();
        if let Some(subject) = &s.subject {
            store
                .add_identification(
                    subject,
                    &profile(s.seed, s.kind, s.board_offset),
                    Some(&s.tag),
                )
                .unwrap();
        }
        store
            .end_session(session, &now_rfc3339(), &summary(&s, k))
            .unwrap();
        k += 1;
    }
}

/// Checks straight on the file, before `Store::open` marks anything: returns the number of
/// sessions in progress (started, neither ended nor marked).
fn check_raw(path: &Path) -> usize {
    if !path.exists() {
        return 0; // killed before it created the file
    }
    let conn = Connection::open(path).unwrap();
    let check: String = conn
        .query_row("PRAGMA integrity_check", [], |r| r.get(0))
        .unwrap();
    assert_eq!(check, "ok");
    let version: u32 = conn
        .pragma_query_value(None, "user_version", |r| r.get(0))
        .unwrap();
    assert!(
        version == 0 || version == LATEST_VERSION,
        "schema half migrated: {version}"
    );
    if version == 0 {
        let objects: i64 = conn
            .query_row("SELECT count(*) FROM sqlite_schema", [], |r| r.get(0))
            .unwrap();
        assert_eq!(objects, 0, "version 0 with a partial schema");
        return 0;
    }
    let fk_problems: i64 = conn
        .query_row("SELECT count(*) FROM pragma_foreign_key_check", [], |r| {
            r.get(0)
        })
        .unwrap();
    assert_eq!(fk_problems, 0);
    let open: i64 = conn
        .query_row(
            "SELECT count(*) FROM sessions WHERE ended_at IS NULL AND summary IS NULL",
            [],
            |r| r.get(0),
        )
        .unwrap();
    open as usize
}

fn check_session(s: &SessionRecord) {
    assert!(humantime::parse_rfc3339(&s.started_at).is_ok(), "{s:?}");
    let tag = s.recording.as_deref().expect("every session has a tag");
    let (round, k) = parse_tag(tag);
    let expected = step(round, k);
    assert_eq!(s.subject_id, expected.subject, "{s:?}");
    match &s.ended_at {
        Some(ended) => {
            assert!(humantime::parse_rfc3339(ended).is_ok(), "{s:?}");
            assert_eq!(s.summary.as_ref(), Some(&summary(&expected, k)), "{s:?}");
        }
        None => assert!(s.interrupted(), "open after Store::open: {s:?}"),
    }
}

#[test]
fn sigkill_at_random_moments_never_corrupts_and_loses_at_most_the_open_session() {
    let seed: u64 = match std::env::var(SEED_ENV) {
        Ok(s) => s.parse().unwrap(),
        Err(_) => std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as u64,
    };
    eprintln!("kill-safety seed: {seed} (replay with {SEED_ENV}={seed})");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("store.sqlite");
    let exe = std::env::current_exe().unwrap();

    let mut completed: BTreeMap<i64, SessionRecord> = BTreeMap::new();
    let mut identifications = 0usize;
    let mut interrupted = 0usize;
    let mut rounds_with_writes = 0;

    for round in 0..ROUNDS {
        let mut child = Command::new(&exe)
            .args(["--exact", CHILD_TEST, "--nocapture", "--test-threads=1"])
            .env(DB_ENV, &path)
            .env(ROUND_ENV, round.to_string())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        let reader = std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                // The harness prints "test writer_child ... " first, on the same line.
                if line.contains(READY) {
                    let _ = tx.send(());
                }
            }
        });
        // One round in four is killed while it starts up (opening, migrating, marking);
        // the others once it is writing.
        let delay = if round % 4 == 1 {
            Duration::from_micros(rng.random_range(0..20_000))
        } else {
            rx.recv_timeout(Duration::from_secs(20))
                .expect("the writer child never got ready");
            Duration::from_micros(rng.random_range(1_000..300_000))
        };
        std::thread::sleep(delay);
        child.kill().unwrap(); // SIGKILL
        let status = child.wait().unwrap();
        reader.join().unwrap();
        assert_eq!(
            status.signal(),
            Some(9),
            "round {round}: the child ended by itself ({status}); see its output above"
        );

        let open_before = check_raw(&path);
        assert!(
            open_before <= 1,
            "round {round}: {open_before} sessions in progress"
        );

        let store = Store::open(&path).unwrap();
        assert_eq!(store.integrity_check().unwrap(), "ok", "round {round}");
        assert_eq!(store.schema_version().unwrap(), LATEST_VERSION);
        let sessions = store.sessions(None).unwrap();
        let mut now_interrupted = 0;
        let mut this_round = 0;
        for s in &sessions {
            check_session(s);
            if s.interrupted() {
                now_interrupted += 1;
            }
            if parse_tag(s.recording.as_deref().unwrap()).0 == round {
                this_round += 1;
            }
        }
        assert_eq!(
            now_interrupted,
            interrupted + open_before,
            "round {round}: exactly the open sessions are marked"
        );
        interrupted = now_interrupted;
        // Nothing completed earlier was lost or changed.
        for (id, before) in &completed {
            let now = sessions.iter().find(|s| s.id == *id);
            assert_eq!(now, Some(before), "round {round}: session {id} changed");
        }
        completed = sessions
            .iter()
            .filter(|s| s.ended_at.is_some())
            .map(|s| (s.id, s.clone()))
            .collect();

        // Every identification reads back as the very profile the child stored.
        let mut count = 0;
        for subject in store.subjects().unwrap() {
            for r in store.identifications(&subject.id).unwrap() {
                let (round_k, k) = parse_tag(r.recording.as_deref().unwrap());
                let s = step(round_k, k);
                let expected = profile(s.seed, s.kind, s.board_offset);
                assert_eq!(store.profile(r.id).unwrap().as_ref(), Some(&expected));
                assert_eq!(Some(&r.subject_id), s.subject.as_ref());
                assert_eq!(r.postures, expected.report.postures.len());
                count += 1;
            }
            if let Some((_, latest)) = store.latest_profile(&subject.id).unwrap() {
                assert_eq!(latest.format, "sesc-profile");
            }
        }
        assert!(
            count >= identifications,
            "round {round}: identifications lost"
        );
        identifications = count;
        if this_round > 0 {
            rounds_with_writes += 1;
        }
        drop(store);
    }
    eprintln!(
        "{} completed sessions, {interrupted} interrupted, {identifications} identifications, \
         {rounds_with_writes}/{ROUNDS} rounds wrote something",
        completed.len()
    );
    assert!(
        rounds_with_writes >= ROUNDS as usize / 2,
        "too few rounds were killed while writing ({rounds_with_writes})"
    );
    assert!(
        interrupted >= 1,
        "no kill ever caught a session in progress"
    );
}
