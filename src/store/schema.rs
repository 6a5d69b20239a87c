//! The store's schema: an ordered list of migrations, applied by `PRAGMA user_version`.
//!
//! Migration `n` takes a database at version `n - 1` to version `n`. Each runs in its own
//! transaction together with the `user_version` update, so a crash leaves the database at
//! either the old or the new version, never in between. To change the schema, append a
//! migration; never edit one that has shipped (databases in the field already ran it).

use rusqlite::{Connection, TransactionBehavior};

/// `PRAGMA application_id` of a sesc store: "SESC" in ASCII. Lets `open` tell a sesc store
/// from some other SQLite database.
pub const APPLICATION_ID: i32 = 0x5345_5343;

/// One schema step.
pub struct Migration {
    /// The `user_version` after this migration.
    pub version: u32,
    /// What it does, for logs.
    pub description: &'static str,
    pub sql: &'static str,
}

/// Every migration, in order; `MIGRATIONS[i].version == i + 1`.
pub const MIGRATIONS: &[Migration] = &[
    Migration {
        version: 1,
        description: "subjects, identifications, sessions",
        sql: r#"
CREATE TABLE subjects (
    id          TEXT PRIMARY KEY NOT NULL CHECK (length(id) > 0),
    height_m    REAL CHECK (height_m IS NULL OR height_m > 0),
    mass_kg     REAL CHECK (mass_kg IS NULL OR mass_kg > 0),
    sex         TEXT CHECK (sex IS NULL OR sex IN ('f', 'm')),
    birth_year  INTEGER,
    created_at  TEXT NOT NULL,
    updated_at  TEXT NOT NULL
);

CREATE TABLE identifications (
    id                INTEGER PRIMARY KEY AUTOINCREMENT,
    subject_id        TEXT NOT NULL REFERENCES subjects(id),
    created_at        TEXT NOT NULL,
    stored_at         TEXT NOT NULL,
    model             TEXT NOT NULL,
    board_offset      INTEGER NOT NULL CHECK (board_offset IN (0, 1)),
    parameters        TEXT NOT NULL CHECK (json_valid(parameters)),
    condition_number  REAL NOT NULL,
    postures          INTEGER NOT NULL CHECK (postures >= 0),
    residual_rmse_mm  REAL NOT NULL,
    recording         TEXT,
    profile           TEXT NOT NULL CHECK (json_valid(profile))
);
CREATE INDEX identifications_by_subject ON identifications (subject_id, id);

CREATE TABLE sessions (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    subject_id  TEXT REFERENCES subjects(id),
    started_at  TEXT NOT NULL,
    ended_at    TEXT,
    recording   TEXT,
    summary     TEXT CHECK (summary IS NULL OR json_valid(summary))
);
CREATE INDEX sessions_by_subject ON sessions (subject_id, id);
CREATE INDEX sessions_open ON sessions (id) WHERE ended_at IS NULL AND summary IS NULL;

PRAGMA application_id = 1397052227;
"#,
    },
    Migration {
        version: 2,
        description: "sessions.recording_pruned_at (recording retention)",
        sql: r#"
ALTER TABLE sessions ADD COLUMN recording_pruned_at TEXT;
"#,
    },
    Migration {
        version: 3,
        description: "calibrations and their accepted postures (calibration resume)",
        sql: r#"
CREATE TABLE calibrations (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    subject_id  TEXT NOT NULL REFERENCES subjects(id),
    started_at  TEXT NOT NULL,
    ended_at    TEXT,
    outcome     TEXT CHECK ((ended_at IS NULL) = (outcome IS NULL))
);
CREATE INDEX calibrations_open ON calibrations (subject_id, id) WHERE ended_at IS NULL;

CREATE TABLE calibration_postures (
    calibration_id  INTEGER NOT NULL REFERENCES calibrations(id),
    idx             INTEGER NOT NULL CHECK (idx >= 0),
    stored_at       TEXT NOT NULL,
    posture         TEXT NOT NULL CHECK (json_valid(posture)),
    PRIMARY KEY (calibration_id, idx)
);
"#,
    },
    Migration {
        version: 4,
        description: "assessments (guided balance assessments and their measures)",
        sql: r#"
CREATE TABLE assessments (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    subject_id  TEXT NOT NULL REFERENCES subjects(id),
    started_at  TEXT NOT NULL,
    ended_at    TEXT NOT NULL,
    kind        TEXT NOT NULL CHECK (length(kind) > 0),
    conditions  TEXT NOT NULL CHECK (json_valid(conditions)),
    measures    TEXT NOT NULL CHECK (json_valid(measures)),
    recording   TEXT,
    t_from_s    REAL NOT NULL,
    t_to_s      REAL NOT NULL CHECK (t_to_s >= t_from_s)
);
CREATE INDEX assessments_by_subject ON assessments (subject_id, kind, id);
"#,
    },
];

/// The schema version this code writes: the last migration's.
pub const LATEST_VERSION: u32 = MIGRATIONS[MIGRATIONS.len() - 1].version;

/// Why the schema could not be brought up to date (the caller adds the path).
#[derive(Debug)]
pub(crate) enum MigrateError {
    Sqlite(rusqlite::Error),
    /// `user_version` is above [`LATEST_VERSION`].
    Newer(u32),
    /// Not a sesc store: another application's database.
    Foreign(String),
    /// Migration `version` failed.
    Step(u32, rusqlite::Error),
}

impl From<rusqlite::Error> for MigrateError {
    fn from(e: rusqlite::Error) -> Self {
        MigrateError::Sqlite(e)
    }
}

pub(crate) fn user_version(conn: &Connection) -> rusqlite::Result<u32> {
    let v: i64 = conn.pragma_query_value(None, "user_version", |r| r.get(0))?;
    // user_version is a signed 32-bit header field; a negative one is nothing we wrote.
    Ok(u32::try_from(v).unwrap_or(u32::MAX))
}

/// Applies every pending migration, each in one IMMEDIATE transaction (so two processes opening
/// the same new database cannot both run migration 1: the second waits, then sees the new
/// version). Returns the versions applied.
pub(crate) fn migrate(conn: &mut Connection) -> Result<Vec<u32>, MigrateError> {
    migrate_with(conn, MIGRATIONS)
}

fn migrate_with(conn: &mut Connection, migrations: &[Migration]) -> Result<Vec<u32>, MigrateError> {
    let latest = migrations.last().map_or(0, |m| m.version);
    let mut applied = Vec::new();
    loop {
        let tx = conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        let current = user_version(&tx)?;
        if current > latest {
            return Err(MigrateError::Newer(current));
        }
        let app_id: i32 = tx.pragma_query_value(None, "application_id", |r| r.get(0))?;
        if app_id != 0 && app_id != APPLICATION_ID {
            return Err(MigrateError::Foreign(format!(
                "application_id is {app_id:#010x}, a sesc store has {APPLICATION_ID:#010x}"
            )));
        }
        if current == 0 {
            let tables: i64 = tx.query_row(
                "SELECT count(*) FROM sqlite_schema WHERE name NOT LIKE 'sqlite_%'",
                [],
                |r| r.get(0),
            )?;
            if tables > 0 {
                return Err(MigrateError::Foreign(format!(
                    "it has {tables} schema objects but no sesc schema version"
                )));
            }
        }
        let Some(m) = migrations.iter().find(|m| m.version == current + 1) else {
            // Up to date; the empty transaction just ends.
            tx.commit()?;
            return Ok(applied);
        };
        tx.execute_batch(m.sql)
            .and_then(|_| tx.pragma_update(None, "user_version", m.version))
            .map_err(|e| MigrateError::Step(m.version, e))?;
        tx.commit().map_err(|e| MigrateError::Step(m.version, e))?;
        tracing::info!(
            "store schema migrated to version {} ({})",
            m.version,
            m.description
        );
        applied.push(m.version);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn migrations_are_numbered_consecutively_from_one() {
        for (i, m) in MIGRATIONS.iter().enumerate() {
            assert_eq!(m.version as usize, i + 1, "migration {i}");
        }
        assert_eq!(LATEST_VERSION as usize, MIGRATIONS.len());
    }

    #[test]
    fn application_id_literal_in_migration_one_matches_the_constant() {
        assert!(MIGRATIONS[0]
            .sql
            .contains(&format!("application_id = {APPLICATION_ID};")));
    }

    #[test]
    fn migrate_runs_every_step_once_and_is_idempotent() {
        let mut conn = Connection::open_in_memory().unwrap();
        let applied = migrate(&mut conn).unwrap();
        assert_eq!(applied, (1..=LATEST_VERSION).collect::<Vec<_>>());
        assert_eq!(user_version(&conn).unwrap(), LATEST_VERSION);
        let app_id: i32 = conn
            .pragma_query_value(None, "application_id", |r| r.get(0))
            .unwrap();
        assert_eq!(app_id, APPLICATION_ID);
        assert!(migrate(&mut conn).unwrap().is_empty());
    }

    #[test]
    fn a_failed_step_rolls_back_to_the_previous_version() {
        let steps = [
            Migration {
                version: 1,
                description: "one table",
                sql: "CREATE TABLE a (x); PRAGMA application_id = 1397052227;",
            },
            Migration {
                version: 2,
                description: "fails after a first statement",
                sql: "CREATE TABLE b (x); INSERT INTO nowhere VALUES (1);",
            },
        ];
        let mut conn = Connection::open_in_memory().unwrap();
        match migrate_with(&mut conn, &steps) {
            Err(MigrateError::Step(2, _)) => {}
            other => panic!("expected step 2 to fail, got {other:?}"),
        }
        assert_eq!(user_version(&conn).unwrap(), 1);
        let tables: Vec<String> = conn
            .prepare("SELECT name FROM sqlite_schema ORDER BY name")
            .unwrap()
            .query_map([], |r| r.get(0))
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(tables, ["a"]);
    }

    #[test]
    fn a_database_with_foreign_tables_and_no_version_is_refused() {
        let mut conn = Connection::open_in_memory().unwrap();
        conn.execute_batch("CREATE TABLE sessions (x)").unwrap();
        assert!(matches!(migrate(&mut conn), Err(MigrateError::Foreign(_))));
        assert_eq!(user_version(&conn).unwrap(), 0);
    }

    #[test]
    fn newer_and_foreign_databases_are_refused() {
        let mut conn = Connection::open_in_memory().unwrap();
        conn.pragma_update(None, "user_version", LATEST_VERSION + 1)
            .unwrap();
        assert!(
            matches!(migrate(&mut conn), Err(MigrateError::Newer(v)) if v == LATEST_VERSION + 1)
        );

        let mut conn = Connection::open_in_memory().unwrap();
        conn.pragma_update(None, "application_id", 42).unwrap();
        assert!(matches!(migrate(&mut conn), Err(MigrateError::Foreign(_))));
    }
}
