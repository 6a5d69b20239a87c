//! The daemon's persistent store: subjects, their identifications (whole profiles) and the
//! sessions on the board, in one SQLite database in the daemon's state directory.
//!
//! Durability, the schema and the migration mechanism are described in `docs/store.md`. In short:
//! WAL journal, `synchronous = FULL`, every write in one IMMEDIATE transaction, so a process
//! killed at any instant leaves the database as of its last commit; a session in progress at
//! that instant keeps `ended_at` NULL and is marked `{"interrupted": true, …}` by the next
//! [`Store::open`].
//!
//! The store assumes one writing process (the daemon, which holds the state directory's lock:
//! `daemon::lock`). Other processes read it with [`Store::open_read_only`], which changes
//! nothing: no migration, no session marked interrupted.

mod assessment;
mod calibration;
mod error;
pub mod schema;

use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use rusqlite::{params, Connection, OpenFlags, OptionalExtension, Row, TransactionBehavior};

use crate::profile::{Profile, ProfileError};
use crate::recording::Sex;

pub use assessment::{AssessmentRecord, NewAssessment};
pub use calibration::OpenCalibration;
pub use error::StoreError;
pub use schema::LATEST_VERSION;

/// How long a statement waits for another connection's lock before failing with "busy".
pub const BUSY_TIMEOUT: Duration = Duration::from_secs(5);

/// Mode of the database file (health data): owner read-write, group read. SQLite gives its
/// `-wal` and `-shm` files the database's mode.
pub const STORE_MODE: u32 = 0o640;

/// The summary key `open` sets on sessions a crash left open.
pub const INTERRUPTED_KEY: &str = "interrupted";

/// A subject as the store keeps it.
#[derive(Debug, Clone, PartialEq)]
pub struct SubjectRecord {
    /// Non-empty; the key.
    pub id: String,
    pub height_m: Option<f64>,
    pub mass_kg: Option<f64>,
    pub sex: Option<Sex>,
    pub birth_year: Option<i64>,
    /// RFC 3339 UTC. On upsert: empty means "now"; kept from the first insert on later upserts.
    pub created_at: String,
    /// RFC 3339 UTC. On upsert: empty means "now".
    pub updated_at: String,
}

impl SubjectRecord {
    /// A subject with only an id; the store stamps the times.
    pub fn new(id: impl Into<String>) -> SubjectRecord {
        SubjectRecord {
            id: id.into(),
            height_m: None,
            mass_kg: None,
            sex: None,
            birth_year: None,
            created_at: String::new(),
            updated_at: String::new(),
        }
    }
}

impl SubjectRecord {
    /// The subject as the socket's replies and the web API give it.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "id": self.id,
            "height_m": self.height_m,
            "mass_kg": self.mass_kg,
            "sex": self.sex.map(Sex::code),
            "birth_year": self.birth_year,
            "created_at": self.created_at,
            "updated_at": self.updated_at,
        })
    }
}

/// The key fields of one stored identification (the whole profile: [`Store::latest_profile`]).
#[derive(Debug, Clone, PartialEq)]
pub struct IdentificationRecord {
    pub id: i64,
    pub subject_id: String,
    /// The profile's own `created_at` (when it was identified), RFC 3339 UTC.
    pub created_at: String,
    /// `reduced` or `per-side`.
    pub model: String,
    pub board_offset: bool,
    /// The model's trunk-orientation terms (from the stored profile: false before version 3).
    pub trunk_terms: bool,
    pub postures: usize,
    pub condition_number: f64,
    pub residual_rmse_mm: f64,
    pub recording: Option<String>,
}

/// What [`Store::delete_subject`] deleted.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DeletedSubject {
    pub identifications: usize,
    pub sessions: usize,
    pub calibrations: usize,
    pub calibration_postures: usize,
    pub assessments: usize,
    /// The recordings the deleted rows named (not yet pruned, and named by no other
    /// subject's row), as stored.
    pub recordings: Vec<String>,
}

/// A subject's identifications as the socket and the web API give them: oldest first, the
/// latest marked `in_use` (the one the daemon tracks this subject with: `latest_profile`).
pub fn identifications_json(subject: &str, list: &[IdentificationRecord]) -> serde_json::Value {
    let latest = list.last().map(|r| r.id);
    let list: Vec<serde_json::Value> = list
        .iter()
        .map(|r| {
            serde_json::json!({
                "id": r.id,
                "created_at": r.created_at,
                "model": r.model,
                "board_offset": r.board_offset,
                "trunk_terms": r.trunk_terms,
                "postures": r.postures,
                "condition_number": r.condition_number,
                "residual_rmse_mm": r.residual_rmse_mm,
                "recording": r.recording,
                "in_use": Some(r.id) == latest,
            })
        })
        .collect();
    serde_json::json!({ "subject": subject, "identifications": list })
}

/// One time a subject was on the board.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionRecord {
    pub id: i64,
    pub subject_id: Option<String>,
    pub started_at: String,
    /// None: in progress, or lost to a crash (then `summary` is `{"interrupted": true, …}`).
    pub ended_at: Option<String>,
    pub recording: Option<String>,
    pub summary: Option<serde_json::Value>,
    /// When the recording retention deleted `recording` (the row itself is kept).
    pub recording_pruned_at: Option<String>,
}

impl SessionRecord {
    /// Started and neither ended nor marked interrupted.
    pub fn in_progress(&self) -> bool {
        self.ended_at.is_none() && self.summary.is_none()
    }

    /// Left open by a process that died, and marked so by a later [`Store::open`].
    pub fn interrupted(&self) -> bool {
        self.ended_at.is_none()
            && self
                .summary
                .as_ref()
                .and_then(|s| s.get(INTERRUPTED_KEY))
                .and_then(|v| v.as_bool())
                == Some(true)
    }
}

/// The persistent store. One connection; not `Sync` (wrap it in a `Mutex` or give it a thread).
pub struct Store {
    conn: Connection,
    path: PathBuf,
    name: String,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store").field("path", &self.path).finish()
    }
}

/// Now, RFC 3339 UTC with microseconds.
pub fn now_rfc3339() -> String {
    humantime::format_rfc3339_micros(SystemTime::now()).to_string()
}

impl Store {
    /// Creates or opens the database at `path` (its directory must exist), sets WAL,
    /// `synchronous = FULL`, `foreign_keys = ON` and a busy timeout, applies every pending
    /// migration (one transaction each), then marks sessions a previous process left open as
    /// interrupted. Refuses a file that is not SQLite, an SQLite database of another application,
    /// and a schema newer than [`LATEST_VERSION`].
    /// The file (and its `-wal`, `-shm`) get mode [`STORE_MODE`] whatever the umask.
    pub fn open(path: &Path) -> Result<Store, StoreError> {
        let name = path.display().to_string();
        let err = |e| StoreError::sqlite(&name, e);
        let mode_err = |e: std::io::Error| StoreError::Invalid {
            path: name.clone(),
            message: format!("cannot give it mode 0640: {e}"),
        };
        create_if_missing(path).map_err(mode_err)?;
        let mut conn = Connection::open(path).map_err(err)?;
        conn.busy_timeout(BUSY_TIMEOUT).map_err(err)?;
        // The first statement that reads the file: a non-SQLite file fails here.
        let mode: String = conn
            .pragma_update_and_check(None, "journal_mode", "WAL", |r| r.get(0))
            .map_err(err)?;
        if !mode.eq_ignore_ascii_case("wal") {
            // E.g. a file system without shared memory; the rollback journal is still safe.
            tracing::warn!("{name}: journal_mode is {mode}, not WAL (file system without shared-memory support?)");
        }
        conn.pragma_update(None, "synchronous", "FULL")
            .map_err(err)?;
        conn.pragma_update(None, "foreign_keys", true)
            .map_err(err)?;
        schema::migrate(&mut conn).map_err(|e| match e {
            schema::MigrateError::Sqlite(e) => StoreError::sqlite(&name, e),
            schema::MigrateError::Newer(found) => StoreError::NewerSchema {
                path: name.clone(),
                found,
                known: LATEST_VERSION,
            },
            schema::MigrateError::Foreign(message) => StoreError::NotAStore {
                path: name.clone(),
                message,
            },
            schema::MigrateError::Step(version, source) => {
                match StoreError::sqlite(&name, source) {
                    StoreError::Sqlite { path, source } => StoreError::Migration {
                        path,
                        version,
                        source,
                    },
                    other => other,
                }
            }
        })?;
        // Only now that it is known to be a sesc store: an existing file made before this rule.
        restrict_mode(path).map_err(mode_err)?;
        let mut store = Store {
            conn,
            path: path.to_path_buf(),
            name,
        };
        store.mark_interrupted_sessions()?;
        Ok(store)
    }

    /// Opens an existing store for reading only (`SQLITE_OPEN_READ_ONLY`): for `sesc` commands
    /// and any process but the daemon. Nothing is written: no migration (a store at an older
    /// version is refused, as is a newer one), no session marked interrupted; every write
    /// method fails with SQLite's "readonly" error.
    pub fn open_read_only(path: &Path) -> Result<Store, StoreError> {
        let name = path.display().to_string();
        let err = |e| StoreError::sqlite(&name, e);
        let flags = OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX;
        let conn = Connection::open_with_flags(path, flags).map_err(err)?;
        conn.busy_timeout(BUSY_TIMEOUT).map_err(err)?;
        let app_id: i32 = conn
            .pragma_query_value(None, "application_id", |r| r.get(0))
            .map_err(err)?;
        if app_id != schema::APPLICATION_ID {
            return Err(StoreError::NotAStore {
                path: name,
                message: format!(
                    "application_id is {app_id:#010x}, a sesc store has {:#010x}",
                    schema::APPLICATION_ID
                ),
            });
        }
        let version = schema::user_version(&conn).map_err(err)?;
        if version > LATEST_VERSION {
            return Err(StoreError::NewerSchema {
                path: name,
                found: version,
                known: LATEST_VERSION,
            });
        }
        if version < LATEST_VERSION {
            return Err(StoreError::Invalid {
                path: name,
                message: format!(
                    "the store's schema version is {version}, older than this sesc's \
                     ({LATEST_VERSION}); the daemon migrates it when it next starts"
                ),
            });
        }
        Ok(Store {
            conn,
            path: path.to_path_buf(),
            name,
        })
    }

    /// The database file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `PRAGMA user_version`: the last migration applied.
    pub fn schema_version(&self) -> Result<u32, StoreError> {
        schema::user_version(&self.conn).map_err(|e| self.err(e))
    }

    /// Inserts the subject, or updates every field but `created_at` of an existing one.
    pub fn upsert_subject(&mut self, s: &SubjectRecord) -> Result<(), StoreError> {
        self.check_id(&s.id)?;
        for (what, v) in [("height_m", s.height_m), ("mass_kg", s.mass_kg)] {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    return Err(self.invalid(format!(
                        "subject {:?}: {what} must be a positive number, not {v}",
                        s.id
                    )));
                }
            }
        }
        let now = now_rfc3339();
        let created = self.time_or_now(&s.created_at, &now, "created_at")?;
        let updated = self.time_or_now(&s.updated_at, &now, "updated_at")?;
        self.write(|tx| {
            tx.execute(
                "INSERT INTO subjects (id, height_m, mass_kg, sex, birth_year, created_at, updated_at)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)
                 ON CONFLICT (id) DO UPDATE SET
                    height_m = excluded.height_m, mass_kg = excluded.mass_kg, sex = excluded.sex,
                    birth_year = excluded.birth_year, updated_at = excluded.updated_at",
                params![
                    s.id,
                    s.height_m,
                    s.mass_kg,
                    s.sex.map(Sex::code),
                    s.birth_year,
                    created,
                    updated
                ],
            )?;
            Ok(())
        })
    }

    /// Inserts a new subject; refused ([`StoreError::SubjectExists`]) when the id is stored,
    /// so a typing slip in the page cannot overwrite another person's height and mass.
    pub fn create_subject(&mut self, s: &SubjectRecord) -> Result<(), StoreError> {
        if self.subject(&s.id)?.is_some() {
            return Err(StoreError::SubjectExists {
                path: self.name.clone(),
                id: s.id.clone(),
            });
        }
        self.upsert_subject(s)
    }

    /// Deletes the subject and every row about them (calibrations and their postures,
    /// identifications, sessions, assessments) in one transaction: health data is not kept once its person
    /// is deleted. Returns what was deleted, with the recordings the rows named, for the
    /// caller to delete from disk (the store holds their names, not the files).
    pub fn delete_subject(&mut self, id: &str) -> Result<DeletedSubject, StoreError> {
        self.check_id(id)?;
        let deleted = self.write(|tx| {
            let exists: Option<i64> = tx
                .query_row("SELECT 1 FROM subjects WHERE id = ?1", [id], |r| r.get(0))
                .optional()?;
            if exists.is_none() {
                return Ok(None);
            }
            let mut recordings: Vec<String> = Vec::new();
            for sql in [
                "SELECT recording FROM sessions WHERE subject_id = ?1 AND recording IS NOT NULL
                    AND recording_pruned_at IS NULL",
                "SELECT recording FROM identifications WHERE subject_id = ?1
                    AND recording IS NOT NULL",
                "SELECT recording FROM assessments WHERE subject_id = ?1
                    AND recording IS NOT NULL",
            ] {
                let mut st = tx.prepare(sql)?;
                for r in st.query_map([id], |r| r.get::<_, String>(0))? {
                    let r = r?;
                    if !recordings.contains(&r) {
                        recordings.push(r);
                    }
                }
            }
            let calibration_postures = tx.execute(
                "DELETE FROM calibration_postures WHERE calibration_id IN
                    (SELECT id FROM calibrations WHERE subject_id = ?1)",
                [id],
            )?;
            let calibrations =
                tx.execute("DELETE FROM calibrations WHERE subject_id = ?1", [id])?;
            let identifications =
                tx.execute("DELETE FROM identifications WHERE subject_id = ?1", [id])?;
            let sessions = tx.execute("DELETE FROM sessions WHERE subject_id = ?1", [id])?;
            let assessments = tx.execute("DELETE FROM assessments WHERE subject_id = ?1", [id])?;
            tx.execute("DELETE FROM subjects WHERE id = ?1", [id])?;
            // A recording another subject's row still names (one on demand across two
            // people) stays.
            let mut shared = tx.prepare(
                "SELECT EXISTS (SELECT 1 FROM sessions WHERE recording = ?1)
                     OR EXISTS (SELECT 1 FROM identifications WHERE recording = ?1)
                     OR EXISTS (SELECT 1 FROM assessments WHERE recording = ?1)",
            )?;
            let mut own = Vec::new();
            for r in recordings {
                if !shared.query_row([&r], |row| row.get::<_, bool>(0))? {
                    own.push(r);
                }
            }
            drop(shared);
            let recordings = own;
            Ok(Some(DeletedSubject {
                identifications,
                sessions,
                calibrations,
                calibration_postures,
                assessments,
                recordings,
            }))
        })?;
        deleted.ok_or_else(|| StoreError::NoSuchSubject {
            path: self.name.clone(),
            id: id.to_string(),
        })
    }

    pub fn subject(&self, id: &str) -> Result<Option<SubjectRecord>, StoreError> {
        self.conn
            .query_row(
                "SELECT id, height_m, mass_kg, sex, birth_year, created_at, updated_at
                 FROM subjects WHERE id = ?1",
                [id],
                subject_row,
            )
            .optional()
            .map_err(|e| self.err(e))
    }

    /// Every subject, by id.
    pub fn subjects(&self) -> Result<Vec<SubjectRecord>, StoreError> {
        self.collect(
            "SELECT id, height_m, mass_kg, sex, birth_year, created_at, updated_at
             FROM subjects ORDER BY id",
            [],
            subject_row,
        )
    }

    /// Stores an identification: the whole profile as JSON and its key fields in columns.
    /// The profile must pass `Profile::from_json` (so it reads back) and its `created_at` must be
    /// RFC 3339 UTC. A subject not yet in the store is created, with the height, mass and sex the
    /// profile records; an existing subject is left as it is.
    pub fn add_identification(
        &mut self,
        subject_id: &str,
        profile: &Profile,
        recording: Option<&str>,
    ) -> Result<i64, StoreError> {
        self.check_id(subject_id)?;
        let json = profile.to_json();
        self.checked_profile(&json, format!("profile for subject {subject_id:?} refused"))?;
        self.check_time(&profile.created_at, "the profile's created_at")?;
        let parameters =
            serde_json::to_string(&profile.parameters).map_err(|source| StoreError::Json {
                path: self.name.clone(),
                what: "parameters".to_string(),
                source,
            })?;
        let now = now_rfc3339();
        let ps = &profile.subject;
        let positive = |v: Option<f64>| v.filter(|x| x.is_finite() && *x > 0.0);
        let sex = ps.sex.as_deref().filter(|s| *s == "f" || *s == "m");
        self.write(|tx| {
            tx.execute(
                "INSERT INTO subjects (id, height_m, mass_kg, sex, created_at, updated_at)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?5) ON CONFLICT (id) DO NOTHING",
                params![
                    subject_id,
                    positive(ps.height_m),
                    positive(ps.mass_kg),
                    sex,
                    now
                ],
            )?;
            tx.execute(
                "INSERT INTO identifications (subject_id, created_at, stored_at, model,
                    board_offset, parameters, condition_number, postures, residual_rmse_mm,
                    recording, profile)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
                params![
                    subject_id,
                    profile.created_at,
                    now,
                    profile.model.kind.name(),
                    profile.model.board_offset,
                    parameters,
                    profile.report.condition_number,
                    profile.report.postures.len() as i64,
                    profile.report.residual_rmse_mm,
                    recording,
                    json
                ],
            )?;
            Ok(tx.last_insert_rowid())
        })
    }

    /// The subject's most recently stored identification (highest id), checked with
    /// `Profile::from_json`.
    pub fn latest_profile(&self, subject_id: &str) -> Result<Option<(i64, Profile)>, StoreError> {
        let row: Option<(i64, String)> = self
            .conn
            .query_row(
                "SELECT id, profile FROM identifications WHERE subject_id = ?1
                 ORDER BY id DESC LIMIT 1",
                [subject_id],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()
            .map_err(|e| self.err(e))?;
        match row {
            None => Ok(None),
            Some((id, text)) => Ok(Some((id, self.profile_from_json(id, &text)?))),
        }
    }

    /// The profile of identification `id`, if there is one.
    pub fn profile(&self, id: i64) -> Result<Option<Profile>, StoreError> {
        let text: Option<String> = self
            .conn
            .query_row(
                "SELECT profile FROM identifications WHERE id = ?1",
                [id],
                |r| r.get(0),
            )
            .optional()
            .map_err(|e| self.err(e))?;
        text.map(|t| self.profile_from_json(id, &t)).transpose()
    }

    /// The subject's identifications, oldest first.
    pub fn identifications(
        &self,
        subject_id: &str,
    ) -> Result<Vec<IdentificationRecord>, StoreError> {
        self.collect(
            "SELECT id, subject_id, created_at, model, board_offset, postures, condition_number,
                    residual_rmse_mm, recording,
                    COALESCE(json_extract(profile, '$.model.trunk_terms'), 0)
             FROM identifications WHERE subject_id = ?1 ORDER BY id",
            [subject_id],
            |r| {
                Ok(IdentificationRecord {
                    id: r.get(0)?,
                    subject_id: r.get(1)?,
                    created_at: r.get(2)?,
                    model: r.get(3)?,
                    board_offset: r.get(4)?,
                    postures: r.get::<_, i64>(5)?.max(0) as usize,
                    condition_number: r.get(6)?,
                    residual_rmse_mm: r.get(7)?,
                    recording: r.get(8)?,
                    trunk_terms: r.get::<_, i64>(9)? != 0,
                })
            },
        )
    }

    /// Records that a session began; a subject not yet in the store is created (id only).
    pub fn start_session(
        &mut self,
        subject_id: Option<&str>,
        started_at: &str,
        recording: Option<&str>,
    ) -> Result<i64, StoreError> {
        if let Some(id) = subject_id {
            self.check_id(id)?;
        }
        self.check_time(started_at, "started_at")?;
        let now = now_rfc3339();
        self.write(|tx| {
            if let Some(id) = subject_id {
                ensure_subject(tx, id, &now)?;
            }
            tx.execute(
                "INSERT INTO sessions (subject_id, started_at, recording) VALUES (?1, ?2, ?3)",
                params![subject_id, started_at, recording],
            )?;
            Ok(tx.last_insert_rowid())
        })
    }

    /// Ends a session in progress with its summary (any JSON value).
    pub fn end_session(
        &mut self,
        session_id: i64,
        ended_at: &str,
        summary: &serde_json::Value,
    ) -> Result<(), StoreError> {
        self.check_time(ended_at, "ended_at")?;
        let text = summary.to_string();
        let outcome = self.write(|tx| {
            let n = tx.execute(
                "UPDATE sessions SET ended_at = ?2, summary = ?3
                 WHERE id = ?1 AND ended_at IS NULL AND summary IS NULL",
                params![session_id, ended_at, text],
            )?;
            if n == 1 {
                return Ok(None);
            }
            let ended: Option<bool> = tx
                .query_row(
                    "SELECT ended_at IS NOT NULL FROM sessions WHERE id = ?1",
                    [session_id],
                    |r| r.get(0),
                )
                .optional()?;
            Ok(Some(ended))
        })?;
        match outcome {
            None => Ok(()),
            Some(None) => Err(StoreError::NoSuchSession {
                path: self.name.clone(),
                id: session_id,
            }),
            Some(Some(ended)) => Err(StoreError::SessionNotOpen {
                path: self.name.clone(),
                id: session_id,
                state: if ended {
                    "already ended"
                } else {
                    "interrupted by a crash"
                },
            }),
        }
    }

    /// Sessions, oldest first: the subject's, or every session with `None`.
    pub fn sessions(&self, subject_id: Option<&str>) -> Result<Vec<SessionRecord>, StoreError> {
        let rows: Vec<(SessionRecord, Option<String>)> = self.collect(
            "SELECT id, subject_id, started_at, ended_at, recording, summary, recording_pruned_at
             FROM sessions
             WHERE ?1 IS NULL OR subject_id = ?1 ORDER BY id",
            [subject_id],
            |r| {
                Ok((
                    SessionRecord {
                        id: r.get(0)?,
                        subject_id: r.get(1)?,
                        started_at: r.get(2)?,
                        ended_at: r.get(3)?,
                        recording: r.get(4)?,
                        summary: None,
                        recording_pruned_at: r.get(6)?,
                    },
                    r.get(5)?,
                ))
            },
        )?;
        rows.into_iter()
            .map(|(mut s, text)| {
                if let Some(text) = text {
                    s.summary =
                        Some(
                            serde_json::from_str(&text).map_err(|source| StoreError::Json {
                                path: self.name.clone(),
                                what: format!("session {} summary", s.id),
                                source,
                            })?,
                        );
                }
                Ok(s)
            })
            .collect()
    }

    /// Notes that the retention policy deleted `recording`: sessions that name it keep their row,
    /// with `recording_pruned_at` set. Returns how many sessions named it.
    pub fn mark_recording_pruned(
        &mut self,
        recording: &str,
        pruned_at: &str,
    ) -> Result<usize, StoreError> {
        self.check_time(pruned_at, "pruned_at")?;
        self.write(|tx| {
            tx.execute(
                "UPDATE sessions SET recording_pruned_at = ?2
                 WHERE recording = ?1 AND recording_pruned_at IS NULL",
                params![recording, pruned_at],
            )
        })
    }

    /// `PRAGMA integrity_check`: `"ok"`, or the problems found, one per line.
    pub fn integrity_check(&self) -> Result<String, StoreError> {
        let lines: Vec<String> = self.collect("PRAGMA integrity_check", [], |r| r.get(0))?;
        Ok(lines.join("\n"))
    }

    // ----- internals -----

    /// Sessions a dead process left open: `ended_at` stays NULL (nobody knows when it ended),
    /// the summary becomes `{"interrupted": true, "detected_at": <now>}`.
    fn mark_interrupted_sessions(&mut self) -> Result<(), StoreError> {
        let summary =
            serde_json::json!({ INTERRUPTED_KEY: true, "detected_at": now_rfc3339() }).to_string();
        let marked = self.write(|tx| {
            let mut ids: Vec<i64> = Vec::new();
            {
                let mut st = tx.prepare(
                    "UPDATE sessions SET summary = ?1
                     WHERE ended_at IS NULL AND summary IS NULL RETURNING id",
                )?;
                let rows = st.query_map([&summary], |r| r.get(0))?;
                for id in rows {
                    ids.push(id?);
                }
            }
            Ok(ids)
        })?;
        if !marked.is_empty() {
            tracing::warn!(
                "{}: session(s) {marked:?} were still open (the daemon stopped without ending them); marked interrupted",
                self.name
            );
        }
        Ok(())
    }

    /// Runs `f` in one IMMEDIATE transaction (the write lock taken up front, so a concurrent
    /// reader can never make the commit fail half way) and commits; rolls back on error.
    fn write<T>(
        &mut self,
        f: impl FnOnce(&rusqlite::Transaction<'_>) -> rusqlite::Result<T>,
    ) -> Result<T, StoreError> {
        let name = &self.name;
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(|e| StoreError::sqlite(name, e))?;
        let out = f(&tx).map_err(|e| StoreError::sqlite(name, e))?;
        tx.commit().map_err(|e| StoreError::sqlite(name, e))?;
        Ok(out)
    }

    fn collect<T, P: rusqlite::Params>(
        &self,
        sql: &str,
        params: P,
        f: impl FnMut(&Row<'_>) -> rusqlite::Result<T>,
    ) -> Result<Vec<T>, StoreError> {
        let run = || -> rusqlite::Result<Vec<T>> {
            let mut st = self.conn.prepare(sql)?;
            let rows = st.query_map(params, f)?;
            rows.collect()
        };
        run().map_err(|e| self.err(e))
    }

    fn profile_from_json(&self, id: i64, text: &str) -> Result<Profile, StoreError> {
        self.checked_profile(text, format!("identification {id}"))
    }

    /// `text` read by `Profile::from_json`, its origin being `what` in this store.
    fn checked_profile(&self, text: &str, what: String) -> Result<Profile, StoreError> {
        Profile::from_json(text, &format!("{}: {what}", self.name)).map_err(|e| {
            StoreError::InvalidProfile {
                path: self.name.clone(),
                what,
                message: profile_message(e),
            }
        })
    }

    fn err(&self, e: rusqlite::Error) -> StoreError {
        StoreError::sqlite(&self.name, e)
    }

    fn invalid(&self, message: String) -> StoreError {
        StoreError::Invalid {
            path: self.name.clone(),
            message,
        }
    }

    fn check_id(&self, id: &str) -> Result<(), StoreError> {
        if id.is_empty() {
            return Err(self.invalid("a subject id must not be empty".to_string()));
        }
        Ok(())
    }

    fn check_time(&self, t: &str, what: &str) -> Result<(), StoreError> {
        check_rfc3339(t).map_err(|m| self.invalid(format!("{what}: {m}")))
    }

    fn time_or_now(&self, t: &str, now: &str, what: &str) -> Result<String, StoreError> {
        if t.is_empty() {
            return Ok(now.to_string());
        }
        self.check_time(t, what)?;
        Ok(t.to_string())
    }
}

/// A new database file is created empty with mode [`STORE_MODE`] (SQLite then initialises it).
fn create_if_missing(path: &Path) -> std::io::Result<()> {
    match std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(STORE_MODE)
        .open(path)
    {
        Ok(file) => file.set_permissions(std::fs::Permissions::from_mode(STORE_MODE)),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(()),
        Err(e) => Err(e),
    }
}

/// Brings the database file and its `-wal`, `-shm` to mode [`STORE_MODE`]: health data,
/// whatever the umask or an older daemon left.
fn restrict_mode(path: &Path) -> std::io::Result<()> {
    let mode = std::fs::Permissions::from_mode(STORE_MODE);
    std::fs::set_permissions(path, mode.clone())?;
    for suffix in ["-wal", "-shm"] {
        let mut side = path.as_os_str().to_owned();
        side.push(suffix);
        match std::fs::set_permissions(&side, mode.clone()) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
            _ => {}
        }
    }
    Ok(())
}

/// `Ok` for an RFC 3339 time in UTC (`2024-05-01T12:00:00Z`, fractions allowed).
fn check_rfc3339(t: &str) -> Result<(), String> {
    humantime::parse_rfc3339(t)
        .map(|_| ())
        .map_err(|e| format!("{t:?} is not an RFC 3339 UTC time ({e})"))
}

/// Creates the subject `id` (no details) unless it exists.
pub(crate) fn ensure_subject(
    tx: &rusqlite::Transaction<'_>,
    id: &str,
    now: &str,
) -> rusqlite::Result<()> {
    tx.execute(
        "INSERT INTO subjects (id, created_at, updated_at) VALUES (?1, ?2, ?2)
         ON CONFLICT (id) DO NOTHING",
        params![id, now],
    )?;
    Ok(())
}

/// The message of a profile refused by `Profile::from_json`, without its origin: the store's
/// error names the store and the row itself (`{path}: {what}: {message}`).
fn profile_message(e: ProfileError) -> String {
    match e {
        ProfileError::Invalid { message, .. } => format!("not a valid profile: {message}"),
        other => other.to_string(),
    }
}

fn subject_row(r: &Row<'_>) -> rusqlite::Result<SubjectRecord> {
    let sex: Option<String> = r.get(3)?;
    Ok(SubjectRecord {
        id: r.get(0)?,
        height_m: r.get(1)?,
        mass_kg: r.get(2)?,
        sex: match sex.as_deref() {
            None => None,
            Some("f") => Some(Sex::Female),
            Some("m") => Some(Sex::Male),
            // The CHECK constraint keeps anything else out.
            Some(_) => None,
        },
        birth_year: r.get(4)?,
        created_at: r.get(5)?,
        updated_at: r.get(6)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc3339_utc_is_accepted_and_other_forms_refused() {
        assert!(check_rfc3339("2024-05-01T12:00:00Z").is_ok());
        assert!(check_rfc3339("2024-05-01T12:00:00.123456Z").is_ok());
        assert!(check_rfc3339(&now_rfc3339()).is_ok());
        for bad in [
            "",
            "2024-05-01",
            "2024-05-01 12:00:00",
            "2024-05-01T12:00:00+02:00",
            "yesterday",
        ] {
            assert!(check_rfc3339(bad).is_err(), "{bad:?} accepted");
        }
    }

    #[test]
    fn session_state_helpers() {
        let mut s = SessionRecord {
            id: 1,
            subject_id: None,
            started_at: "2024-05-01T12:00:00Z".into(),
            ended_at: None,
            recording: None,
            summary: None,
            recording_pruned_at: None,
        };
        assert!(s.in_progress() && !s.interrupted());
        s.summary = Some(serde_json::json!({ "interrupted": true }));
        assert!(!s.in_progress() && s.interrupted());
        s.ended_at = Some("2024-05-01T12:01:00Z".into());
        s.summary = Some(serde_json::json!({ "ticks": 3 }));
        assert!(!s.in_progress() && !s.interrupted());
    }

    #[test]
    fn a_deleted_subject_leaves_no_row_and_others_keep_theirs() {
        let dir = tempfile::tempdir().unwrap();
        let mut store = Store::open(&dir.path().join("s.sqlite")).unwrap();
        let mut s = SubjectRecord::new("p017");
        s.height_m = Some(1.7);
        store.create_subject(&s).unwrap();
        assert!(matches!(
            store.create_subject(&SubjectRecord::new("p017")),
            Err(StoreError::SubjectExists { .. })
        ));
        // the refused create changed nothing
        assert_eq!(store.subject("p017").unwrap().unwrap().height_m, Some(1.7));
        let t = "2024-05-01T12:00:00Z";
        let a = store
            .start_session(Some("p017"), t, Some("/rec/a.jsonl"))
            .unwrap();
        store.end_session(a, t, &serde_json::json!({})).unwrap();
        store
            .start_session(Some("p017"), t, Some("/rec/shared.jsonl"))
            .unwrap();
        let other = store
            .start_session(Some("p018"), t, Some("/rec/shared.jsonl"))
            .unwrap();
        let cal = store.start_calibration("p017", t).unwrap();
        assert!(cal > 0);
        let assessment = |subject: &str, recording: &str| NewAssessment {
            subject_id: subject.into(),
            started_at: t.into(),
            ended_at: t.into(),
            kind: "quiet_standing".into(),
            conditions: serde_json::json!({}),
            measures: serde_json::json!({}),
            recording: Some(recording.into()),
            t_from_s: 0.0,
            t_to_s: 30.0,
        };
        store
            .add_assessment(&assessment("p017", "/rec/assess.jsonl"))
            .unwrap();
        store
            .add_assessment(&assessment("p018", "/rec/shared.jsonl"))
            .unwrap();

        // the assessments table references the subject: a delete that forgot it would fail
        let gone = store.delete_subject("p017").unwrap();
        assert_eq!(gone.sessions, 2);
        assert_eq!(gone.calibrations, 1);
        assert_eq!(gone.assessments, 1);
        // the recording p018's rows name too is not offered for deletion
        assert_eq!(gone.recordings, ["/rec/a.jsonl", "/rec/assess.jsonl"]);
        assert!(store.subject("p017").unwrap().is_none());
        assert!(store.sessions(Some("p017")).unwrap().is_empty());
        assert!(store.open_calibration("p017").unwrap().is_none());
        assert_eq!(store.sessions(Some("p018")).unwrap()[0].id, other);
        assert!(store.subject("p018").unwrap().is_some());
        match store.delete_subject("p017") {
            Err(e @ StoreError::NoSuchSubject { .. }) => {
                assert!(e.to_string().ends_with("no subject \"p017\""), "{e}")
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn every_error_message_names_the_database() {
        let path = "/var/lib/sescd/store.sqlite";
        let errors = [
            StoreError::NotADatabase { path: path.into() },
            StoreError::NewerSchema {
                path: path.into(),
                found: 9,
                known: 1,
            },
            StoreError::Corrupt {
                path: path.into(),
                message: "x".into(),
            },
            StoreError::NoSuchSession {
                path: path.into(),
                id: 3,
            },
            StoreError::sqlite(path, rusqlite::Error::QueryReturnedNoRows),
        ];
        for e in errors {
            assert!(e.to_string().starts_with(path), "{e}");
            assert_eq!(e.path(), path);
        }
    }
}
