//! What can go wrong with the store. Every message starts with the database's path.

use rusqlite::ErrorCode;

/// A store operation that failed.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// Any SQLite error not classified below (I/O, locking, constraint, …).
    #[error("{path}: {source}")]
    Sqlite {
        path: String,
        #[source]
        source: rusqlite::Error,
    },
    /// The file exists but is not an SQLite database.
    #[error("{path}: not an SQLite database (wrong file, or overwritten?)")]
    NotADatabase { path: String },
    /// An SQLite database that belongs to something else.
    #[error("{path}: an SQLite database, but not a sesc store: {message}")]
    NotAStore { path: String, message: String },
    /// Written by a newer sesc; refused rather than guessed at.
    #[error("{path}: the store's schema version is {found}, newer than this sesc knows ({known}); run the sesc that wrote it, or a newer one")]
    NewerSchema {
        path: String,
        found: u32,
        known: u32,
    },
    /// Migration `version` failed; the database stays at `version - 1`.
    #[error("{path}: migrating the schema to version {version} failed: {source}")]
    Migration {
        path: String,
        version: u32,
        #[source]
        source: rusqlite::Error,
    },
    /// SQLite reported a malformed database file.
    #[error("{path}: the database is corrupt: {message}")]
    Corrupt { path: String, message: String },
    /// A JSON column that does not parse (`what` names the row).
    #[error("{path}: {what}: {source}")]
    Json {
        path: String,
        what: String,
        #[source]
        source: serde_json::Error,
    },
    /// A profile refused on the way in, or one read back that `Profile::from_json` rejects.
    #[error("{path}: {what}: {message}")]
    InvalidProfile {
        path: String,
        what: String,
        message: String,
    },
    /// An argument the store will not write (empty id, a time that is not RFC 3339 UTC, …).
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
    #[error("{path}: no session {id}")]
    NoSuchSession { path: String, id: i64 },
    /// `end_session` on a session that has already ended or was interrupted.
    #[error("{path}: session {id} is not in progress ({state})")]
    SessionNotOpen {
        path: String,
        id: i64,
        state: &'static str,
    },
    #[error("{path}: no subject {id:?}")]
    NoSuchSubject { path: String, id: String },
    /// `create_subject` with an id already stored.
    #[error("{path}: subject {id:?} exists already")]
    SubjectExists { path: String, id: String },
}

impl StoreError {
    /// The database the error is about.
    pub fn path(&self) -> &str {
        match self {
            StoreError::Sqlite { path, .. }
            | StoreError::NotADatabase { path }
            | StoreError::NotAStore { path, .. }
            | StoreError::NewerSchema { path, .. }
            | StoreError::Migration { path, .. }
            | StoreError::Corrupt { path, .. }
            | StoreError::Json { path, .. }
            | StoreError::InvalidProfile { path, .. }
            | StoreError::Invalid { path, .. }
            | StoreError::NoSuchSession { path, .. }
            | StoreError::SessionNotOpen { path, .. }
            | StoreError::NoSuchSubject { path, .. }
            | StoreError::SubjectExists { path, .. } => path,
        }
    }

    /// Classifies an SQLite error: "not a database" and "malformed" get their own variants.
    pub(crate) fn sqlite(path: &str, source: rusqlite::Error) -> StoreError {
        let path = path.to_string();
        match source.sqlite_error_code() {
            Some(ErrorCode::NotADatabase) => StoreError::NotADatabase { path },
            Some(ErrorCode::DatabaseCorrupt) => StoreError::Corrupt {
                path,
                message: source.to_string(),
            },
            _ => StoreError::Sqlite { path, source },
        }
    }
}
