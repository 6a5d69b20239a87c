//! The store against a real SQLite file: migrations and refusals at open, round trips of
//! subjects, identifications and sessions, and what a reopen does to sessions left open.

mod store_support;

use std::path::{Path, PathBuf};

use rusqlite::Connection;
use sesc::body::{ModelKind, SescModel};
use sesc::recording::Sex;
use sesc::store::{Store, StoreError, SubjectRecord, LATEST_VERSION};
use store_support::{profile, profile_of};

fn temp_db() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("store.sqlite");
    (dir, path)
}

fn raw(path: &Path) -> Connection {
    Connection::open(path).unwrap()
}

fn user_version(path: &Path) -> i64 {
    raw(path)
        .pragma_query_value(None, "user_version", |r| r.get(0))
        .unwrap()
}

fn open_err(path: &Path) -> StoreError {
    match Store::open(path) {
        Ok(_) => panic!("{} opened", path.display()),
        Err(e) => e,
    }
}

// ----- open and migrations -----

#[test]
fn a_fresh_database_gets_the_latest_schema_in_wal_mode() {
    let (_dir, path) = temp_db();
    let store = Store::open(&path).unwrap();
    assert_eq!(store.schema_version().unwrap(), LATEST_VERSION);
    assert_eq!(store.integrity_check().unwrap(), "ok");
    drop(store);

    let conn = raw(&path);
    let mode: String = conn
        .pragma_query_value(None, "journal_mode", |r| r.get(0))
        .unwrap();
    assert_eq!(mode, "wal");
    let mut names: Vec<String> = conn
        .prepare("SELECT name FROM sqlite_schema WHERE name NOT LIKE 'sqlite_%' ORDER BY name")
        .unwrap()
        .query_map([], |r| r.get(0))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    names.sort();
    assert_eq!(
        names,
        [
            "assessments",
            "assessments_by_subject",
            "calibration_postures",
            "calibrations",
            "calibrations_open",
            "identifications",
            "identifications_by_subject",
            "sessions",
            "sessions_by_subject",
            "sessions_open",
            "subjects"
        ]
    );
    assert_eq!(user_version(&path), LATEST_VERSION as i64);
}

#[test]
fn reopening_is_idempotent_and_keeps_the_data() {
    let (_dir, path) = temp_db();
    let mut store = Store::open(&path).unwrap();
    let id = store
        .add_identification("ana", &profile(1, ModelKind::Reduced, false), None)
        .unwrap();
    drop(store);
    for _ in 0..3 {
        let store = Store::open(&path).unwrap();
        assert_eq!(store.schema_version().unwrap(), LATEST_VERSION);
        assert_eq!(store.subjects().unwrap().len(), 1);
        assert_eq!(store.identifications("ana").unwrap().len(), 1);
        assert_eq!(store.latest_profile("ana").unwrap().unwrap().0, id);
    }
}

#[test]
fn a_newer_schema_is_refused_naming_both_versions_and_left_alone() {
    let (_dir, path) = temp_db();
    drop(Store::open(&path).unwrap());
    let newer = LATEST_VERSION + 3;
    raw(&path)
        .pragma_update(None, "user_version", newer)
        .unwrap();

    let e = open_err(&path);
    match &e {
        StoreError::NewerSchema { found, known, .. } => {
            assert_eq!((*found, *known), (newer, LATEST_VERSION));
        }
        other => panic!("expected NewerSchema, got {other:?}"),
    }
    let msg = e.to_string();
    assert!(msg.starts_with(&path.display().to_string()), "{msg}");
    assert!(msg.contains(&newer.to_string()), "{msg}");
    assert!(msg.contains(&format!("({LATEST_VERSION})")), "{msg}");
    assert_eq!(user_version(&path), newer as i64);
}

#[test]
fn a_file_that_is_not_sqlite_is_refused_naming_it_and_not_modified() {
    let (dir, path) = temp_db();
    let content = "t,load_kg\n0.0,61.2\n0.1,61.3\n".repeat(40);
    std::fs::write(&path, &content).unwrap();

    let e = open_err(&path);
    assert!(matches!(e, StoreError::NotADatabase { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(msg.starts_with(&path.display().to_string()), "{msg}");
    assert!(msg.contains("not an SQLite database"), "{msg}");
    assert_eq!(std::fs::read_to_string(&path).unwrap(), content);
    assert!(!dir.path().join("store.sqlite-wal").exists());
}

#[test]
fn another_applications_sqlite_database_is_refused_and_not_modified() {
    let (_dir, path) = temp_db();
    raw(&path)
        .execute_batch("CREATE TABLE photos (id INTEGER PRIMARY KEY, name TEXT)")
        .unwrap();
    let e = open_err(&path);
    assert!(matches!(e, StoreError::NotAStore { .. }), "{e:?}");
    assert!(e.to_string().starts_with(&path.display().to_string()));
    let n: i64 = raw(&path)
        .query_row("SELECT count(*) FROM sqlite_schema", [], |r| r.get(0))
        .unwrap();
    assert_eq!(n, 1, "tables were added to a foreign database");
    assert_eq!(user_version(&path), 0);

    let (_dir, path) = temp_db();
    raw(&path).pragma_update(None, "application_id", 7).unwrap();
    assert!(matches!(open_err(&path), StoreError::NotAStore { .. }));
}

#[test]
fn a_missing_directory_is_an_error_naming_the_path() {
    let (dir, _) = temp_db();
    let path = dir.path().join("no-such-dir").join("store.sqlite");
    let e = open_err(&path);
    assert!(
        e.to_string().starts_with(&path.display().to_string()),
        "{e}"
    );
}

#[test]
fn damaged_pages_are_reported_by_open_or_integrity_check() {
    let (_dir, path) = temp_db();
    let mut store = Store::open(&path).unwrap();
    for i in 0..200 {
        store
            .add_identification(
                &format!("s{i}"),
                &profile(i, ModelKind::PerSide, true),
                None,
            )
            .unwrap();
    }
    drop(store); // the last connection checkpoints: everything is in the main file now
    let mut bytes = std::fs::read(&path).unwrap();
    assert!(bytes.len() > 40_000);
    let page = 4096;
    for b in &mut bytes[3 * page..5 * page] {
        *b = 0x5a;
    }
    std::fs::write(&path, bytes).unwrap();

    let problems = match Store::open(&path) {
        Err(StoreError::Corrupt { .. }) => return,
        Err(other) => panic!("expected Corrupt, got {other:?}"),
        Ok(store) => match store.integrity_check() {
            Ok(s) => s,
            Err(StoreError::Corrupt { .. }) => return,
            Err(other) => panic!("integrity_check: {other:?}"),
        },
    };
    assert_ne!(problems, "ok");
}

// ----- subjects -----

#[test]
fn subjects_round_trip_and_upsert_updates_all_but_created_at() {
    let (_dir, path) = temp_db();
    let mut store = Store::open(&path).unwrap();
    let ana = SubjectRecord {
        id: "ana".into(),
        height_m: Some(1.68),
        mass_kg: Some(61.5),
        sex: Some(Sex::Female),
        birth_year: Some(1990),
        created_at: "2024-05-01T10:00:00Z".into(),
        updated_at: "2024-05-01T10:00:00Z".into(),
    };
    store.upsert_subject(&ana).unwrap();
    store.upsert_subject(&SubjectRecord::new("bob")).unwrap();
    assert_eq!(store.subject("ana").unwrap().as_ref(), Some(&ana));

    let bob = store.subject("bob").unwrap().unwrap();
    assert_eq!((bob.height_m, bob.sex, bob.birth_year), (None, None, None));
    assert!(
        humantime::parse_rfc3339(&bob.created_at).is_ok(),
        "{}",
        bob.created_at
    );
    assert_eq!(bob.created_at, bob.updated_at);

    let changed = SubjectRecord {
        height_m: Some(1.69),
        mass_kg: None,
        sex: Some(Sex::Male),
        birth_year: Some(1991),
        created_at: "2030-01-01T00:00:00Z".into(),
        updated_at: "2024-06-01T08:30:00.250Z".into(),
        ..ana.clone()
    };
    store.upsert_subject(&changed).unwrap();
    let got = store.subject("ana").unwrap().unwrap();
    assert_eq!(
        got,
        SubjectRecord {
            created_at: ana.created_at.clone(),
            ..changed
        }
    );

    let ids: Vec<String> = store
        .subjects()
        .unwrap()
        .into_iter()
        .map(|s| s.id)
        .collect();
    assert_eq!(ids, ["ana", "bob"]);
    assert_eq!(store.subject("nobody").unwrap(), None);
}

#[test]
fn invalid_subjects_are_refused_and_nothing_is_written() {
    let (_dir, path) = temp_db();
    let mut store = Store::open(&path).unwrap();
    let bad = [
        SubjectRecord::new(""),
        SubjectRecord {
            height_m: Some(-1.7),
            ..SubjectRecord::new("a")
        },
        SubjectRecord {
            mass_kg: Some(f64::NAN),
            ..SubjectRecord::new("a")
        },
        SubjectRecord {
            created_at: "1 May 2024".into(),
            ..SubjectRecord::new("a")
        },
        SubjectRecord {
            updated_at: "2024-05-01T12:00:00+02:00".into(),
            ..SubjectRecord::new("a")
        },
    ];
    for s in &bad {
        let e = store.upsert_subject(s).unwrap_err();
        assert!(matches!(e, StoreError::Invalid { .. }), "{s:?}: {e:?}");
        assert!(e.to_string().starts_with(&path.display().to_string()));
    }
    assert!(store.subjects().unwrap().is_empty());
}

// ----- identifications -----

#[test]
fn latest_profile_is_the_newest_and_equal_to_what_was_stored() {
    let (_dir, path) = temp_db();
    let mut store = Store::open(&path).unwrap();
    let p1 = profile(1, ModelKind::Reduced, false);
    let p2 = profile_of(
        2,
        SescModel::new(ModelKind::PerSide, true).with_trunk_terms(true),
    );
    let p3 = profile(3, ModelKind::Reduced, true);
    let other = profile(9, ModelKind::PerSide, false);
    // Stored out of created_at order: "latest" is the last stored, not the newest created_at.
    let i3 = store.add_identification("ana", &p3, None).unwrap();
    let i1 = store
        .add_identification("ana", &p1, Some("/data/ana-1.jsonl.zst"))
        .unwrap();
    let io = store.add_identification("bob", &other, None).unwrap();
    let i2 = store
        .add_identification("ana", &p2, Some("/data/ana-2.jsonl.zst"))
        .unwrap();
    assert!(i3 < i1 && i1 < io && io < i2);

    let (id, latest) = store.latest_profile("ana").unwrap().unwrap();
    assert_eq!(id, i2);
    assert_eq!(latest, p2);
    assert_eq!(store.latest_profile("bob").unwrap().unwrap(), (io, other));
    assert_eq!(store.latest_profile("carl").unwrap(), None);
    assert_eq!(store.profile(i1).unwrap(), Some(p1.clone()));
    assert_eq!(store.profile(12345).unwrap(), None);

    let list = store.identifications("ana").unwrap();
    assert_eq!(list.iter().map(|r| r.id).collect::<Vec<_>>(), [i3, i1, i2]);
    let r = &list[2];
    assert_eq!(r.subject_id, "ana");
    assert_eq!(r.created_at, p2.created_at);
    assert_eq!(r.model, "per-side");
    assert!(r.board_offset && r.trunk_terms);
    assert!(!list[0].trunk_terms);
    assert_eq!(r.postures, p2.report.postures.len());
    assert_eq!(r.condition_number, p2.report.condition_number);
    assert_eq!(r.residual_rmse_mm, p2.report.residual_rmse_mm);
    assert_eq!(r.recording.as_deref(), Some("/data/ana-2.jsonl.zst"));
    assert_eq!(list[0].model, "reduced");
    assert_eq!(list[0].recording, None);

    // The parameters column holds the named values, queryable without parsing the profile.
    let first: f64 = raw(&path)
        .query_row(
            "SELECT json_extract(parameters, '$[0].value_m') FROM identifications WHERE id = ?1",
            [i2],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(first, p2.parameters[0].value_m);
}

#[test]
fn an_identification_creates_its_subject_from_the_profile_but_never_overwrites_one() {
    let (_dir, path) = temp_db();
    let mut store = Store::open(&path).unwrap();
    let p = profile(4, ModelKind::Reduced, false);
    store.add_identification("new", &p, None).unwrap();
    let s = store.subject("new").unwrap().unwrap();
    assert_eq!(s.height_m, p.subject.height_m);
    assert_eq!(s.mass_kg, p.subject.mass_kg);
    assert_eq!(s.sex, Some(Sex::Female));

    let known = SubjectRecord {
        height_m: Some(1.91),
        ..SubjectRecord::new("known")
    };
    store.upsert_subject(&known).unwrap();
    store.add_identification("known", &p, None).unwrap();
    let s = store.subject("known").unwrap().unwrap();
    assert_eq!((s.height_m, s.mass_kg, s.sex), (Some(1.91), None, None));
}

#[test]
fn an_invalid_profile_is_refused_and_nothing_is_written() {
    let (_dir, path) = temp_db();
    let mut store = Store::open(&path).unwrap();
    let mut p = profile(5, ModelKind::PerSide, false);
    p.parameters.pop();
    let e = store.add_identification("ana", &p, None).unwrap_err();
    assert!(matches!(e, StoreError::InvalidProfile { .. }), "{e:?}");
    assert!(e.to_string().contains("needs 11 parameters"), "{e}");

    let mut p = profile(5, ModelKind::PerSide, false);
    p.created_at = "yesterday".into();
    let e = store.add_identification("ana", &p, None).unwrap_err();
    assert!(matches!(e, StoreError::Invalid { .. }), "{e:?}");

    assert!(store.subjects().unwrap().is_empty());
    assert!(store.identifications("ana").unwrap().is_empty());
}

#[test]
fn a_profile_damaged_in_the_database_is_reported_with_its_id() {
    let (_dir, path) = temp_db();
    let mut store = Store::open(&path).unwrap();
    let id = store
        .add_identification("ana", &profile(6, ModelKind::Reduced, false), None)
        .unwrap();
    raw(&path)
        .execute(
            "UPDATE identifications SET profile = json_set(profile, '$.format', 'other') WHERE id = ?1",
            [id],
        )
        .unwrap();
    let e = store.latest_profile("ana").unwrap_err();
    assert!(matches!(e, StoreError::InvalidProfile { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(msg.starts_with(&path.display().to_string()), "{msg}");
    assert!(msg.contains(&format!("identification {id}")), "{msg}");
    assert!(msg.contains("\"other\""), "{msg}");
}

// ----- sessions -----

#[test]
fn sessions_start_end_and_list_by_subject() {
    let (_dir, path) = temp_db();
    let mut store = Store::open(&path).unwrap();
    let a1 = store
        .start_session(Some("ana"), "2024-05-01T10:00:00Z", Some("/rec/a1.jsonl"))
        .unwrap();
    let anon = store
        .start_session(None, "2024-05-01T10:05:00Z", None)
        .unwrap();
    let b1 = store
        .start_session(Some("bob"), "2024-05-01T10:06:00Z", None)
        .unwrap();
    let a2 = store
        .start_session(Some("ana"), "2024-05-01T11:00:00.5Z", None)
        .unwrap();
    assert!(store.subject("ana").unwrap().is_some(), "subject created");

    let summary = serde_json::json!({ "ticks": 9000, "mean_load_kg": 61.25, "postures": [1, 2] });
    store
        .end_session(a1, "2024-05-01T10:10:00Z", &summary)
        .unwrap();
    store
        .end_session(anon, "2024-05-01T10:07:00Z", &serde_json::json!({}))
        .unwrap();

    let ana = store.sessions(Some("ana")).unwrap();
    assert_eq!(ana.len(), 2);
    assert_eq!(ana[0].id, a1);
    assert_eq!(ana[0].subject_id.as_deref(), Some("ana"));
    assert_eq!(ana[0].started_at, "2024-05-01T10:00:00Z");
    assert_eq!(ana[0].ended_at.as_deref(), Some("2024-05-01T10:10:00Z"));
    assert_eq!(ana[0].recording.as_deref(), Some("/rec/a1.jsonl"));
    assert_eq!(ana[0].summary.as_ref(), Some(&summary));
    assert!(!ana[0].in_progress());
    assert_eq!(ana[1].id, a2);
    assert!(ana[1].in_progress());

    let all: Vec<i64> = store.sessions(None).unwrap().iter().map(|s| s.id).collect();
    assert_eq!(all, [a1, anon, b1, a2]);
    assert_eq!(store.sessions(Some("bob")).unwrap()[0].id, b1);
    assert!(store.sessions(Some("carl")).unwrap().is_empty());

    // Ending twice, ending what does not exist, bad times.
    let e = store
        .end_session(a1, "2024-05-01T10:11:00Z", &summary)
        .unwrap_err();
    assert!(
        matches!(e, StoreError::SessionNotOpen { id, .. } if id == a1),
        "{e:?}"
    );
    assert!(e.to_string().contains("already ended"), "{e}");
    let e = store
        .end_session(999, "2024-05-01T10:11:00Z", &summary)
        .unwrap_err();
    assert!(
        matches!(e, StoreError::NoSuchSession { id: 999, .. }),
        "{e:?}"
    );
    let e = store
        .end_session(a2, "2024-05-01 10:11", &summary)
        .unwrap_err();
    assert!(matches!(e, StoreError::Invalid { .. }), "{e:?}");
    assert!(store.sessions(Some("ana")).unwrap()[1].in_progress());
    assert!(matches!(
        store.start_session(Some(""), "2024-05-01T10:00:00Z", None),
        Err(StoreError::Invalid { .. })
    ));
    assert!(matches!(
        store.start_session(None, "now", None),
        Err(StoreError::Invalid { .. })
    ));
    assert_eq!(store.sessions(None).unwrap().len(), 4);
}

#[test]
fn a_reopen_marks_sessions_left_open_as_interrupted_and_nothing_else() {
    let (_dir, path) = temp_db();
    let mut store = Store::open(&path).unwrap();
    let done = store
        .start_session(Some("ana"), "2024-05-01T10:00:00Z", None)
        .unwrap();
    let summary = serde_json::json!({ "ticks": 10 });
    store
        .end_session(done, "2024-05-01T10:01:00Z", &summary)
        .unwrap();
    let open = store
        .start_session(Some("ana"), "2024-05-01T10:02:00Z", Some("/rec/x.jsonl"))
        .unwrap();
    drop(store); // as if the daemon died: the session was never ended

    let mut store = Store::open(&path).unwrap();
    let s = store.sessions(Some("ana")).unwrap();
    assert_eq!(s[0].summary.as_ref(), Some(&summary));
    assert_eq!(s[0].ended_at.as_deref(), Some("2024-05-01T10:01:00Z"));
    let lost = &s[1];
    assert_eq!(lost.id, open);
    assert_eq!(lost.ended_at, None);
    assert!(lost.interrupted(), "{lost:?}");
    let detected = lost.summary.as_ref().unwrap()["detected_at"]
        .as_str()
        .unwrap();
    assert!(humantime::parse_rfc3339(detected).is_ok(), "{detected}");
    assert_eq!(lost.recording.as_deref(), Some("/rec/x.jsonl"));

    let e = store
        .end_session(open, "2024-05-01T10:03:00Z", &summary)
        .unwrap_err();
    assert!(e.to_string().contains("interrupted"), "{e}");

    // A later reopen leaves the mark as it was.
    drop(store);
    let store = Store::open(&path).unwrap();
    assert_eq!(store.sessions(None).unwrap()[1], *lost);
}

#[test]
fn a_read_only_open_changes_nothing_and_refuses_writes() {
    let (_dir, path) = temp_db();
    let mut daemon = Store::open(&path).unwrap();
    let id = daemon
        .start_session(Some("ana"), "2024-05-01T10:00:00Z", None)
        .unwrap();
    // a reader while the writer's session is open: it stays in progress
    let mut reader = Store::open_read_only(&path).unwrap();
    assert!(reader.sessions(None).unwrap()[0].in_progress());
    let e = reader
        .upsert_subject(&SubjectRecord::new("bob"))
        .unwrap_err();
    assert!(
        e.to_string().starts_with(&path.display().to_string())
            && e.to_string().contains("readonly"),
        "{e}"
    );
    drop(reader);
    daemon
        .end_session(id, "2024-05-01T10:05:00Z", &serde_json::json!({"ticks": 1}))
        .unwrap();
    drop(daemon);
    // an older schema is refused (the daemon migrates it), a missing file is not created
    raw(&path).pragma_update(None, "user_version", 1).unwrap();
    let e = Store::open_read_only(&path).unwrap_err();
    assert!(e.to_string().contains("older"), "{e}");
    let missing = path.with_file_name("missing.sqlite");
    assert!(Store::open_read_only(&missing).is_err());
    assert!(!missing.exists());
}
