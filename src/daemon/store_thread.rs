//! The store's own thread: the pipeline thread never waits for SQLite on a write.
//!
//! Writes (sessions, identifications, subjects, retention) are sent on a bounded channel and
//! applied in the order sent, each in its own transaction (`Store`'s durability is unchanged).
//! A failed write is logged and counted (`status.counters.store_errors`); the pipeline goes on.
//! The pipeline waits for the store only to load a subject (its profile is needed before the
//! next tick), and that request is answered after every write sent before it. Closing drains
//! the channel: everything sent before shutdown is written.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, Sender, TrySendError};

use crate::daemon::recorder::{prune, Retention};
use crate::posture::StaticPosture;
use crate::profile::Profile;
use crate::store::{
    now_rfc3339, DeletedSubject, IdentificationRecord, OpenCalibration, Store, StoreError,
    SubjectRecord,
};

/// Writes queued before the pipeline waits: far more than a session produces between two
/// commits, so a full queue means SQLite is stuck (then the pipeline waits, and says so, rather
/// than drop a session's end).
pub const QUEUE_CAPACITY: usize = 256;

/// A session or calibration as the pipeline names it before the store has given it a row id.
pub(crate) type SessionToken = u64;
pub(crate) type CalibrationToken = u64;

/// What a subject selection needs from the store.
#[derive(Debug, Default)]
pub(crate) struct LoadedSubject {
    pub record: Option<SubjectRecord>,
    pub profile: Option<Profile>,
    /// Their calibration cut short, to resume.
    pub calibration: Option<OpenCalibration>,
}

pub(crate) enum StoreCommand {
    UpsertSubject(SubjectRecord),
    StartSession {
        token: SessionToken,
        subject: Option<String>,
        started_at: String,
        recording: Option<String>,
    },
    EndSession {
        token: SessionToken,
        ended_at: String,
        summary: serde_json::Value,
    },
    AddIdentification {
        subject: String,
        profile: Box<Profile>,
        recording: Option<String>,
    },
    /// Apply the recording retention to `dir`, never deleting `keep`.
    Prune {
        dir: PathBuf,
        retention: Retention,
        keep: Option<PathBuf>,
    },
    LoadSubject {
        id: String,
        reply: Sender<LoadedSubject>,
    },
    StartCalibration {
        token: CalibrationToken,
        subject: String,
        started_at: String,
    },
    /// `token` continues the stored calibration `id` (resumed).
    AdoptCalibration {
        token: CalibrationToken,
        id: i64,
    },
    AddCalibrationPosture {
        token: CalibrationToken,
        index: usize,
        posture: Box<StaticPosture>,
    },
    EndCalibration {
        token: CalibrationToken,
        outcome: &'static str,
    },
    /// A subject created from a client (refused when the id exists).
    CreateSubject {
        record: SubjectRecord,
        reply: Sender<Result<(), StoreError>>,
    },
    /// The subject's rows deleted, then the recordings they named inside `recording_dir`.
    DeleteSubject {
        id: String,
        recording_dir: PathBuf,
        reply: Sender<Result<SubjectDeletion, StoreError>>,
    },
    Identifications {
        id: String,
        reply: Sender<Result<Vec<IdentificationRecord>, StoreError>>,
    },
    /// A finished guided assessment; `stored` is told its row id, or why it was not written.
    AddAssessment {
        assessment: Box<crate::store::NewAssessment>,
        stored: AssessmentStored,
    },
}

/// What the pipeline does once an assessment is written (it publishes `stored`).
pub(crate) type AssessmentStored = Box<dyn FnOnce(Result<i64, String>) + Send>;

/// A deleted subject: the rows, and the recording files deleted or left (with why).
#[derive(Debug, Default)]
pub(crate) struct SubjectDeletion {
    pub rows: DeletedSubject,
    pub files_deleted: Vec<String>,
    /// Recordings named by the rows but not deleted: outside the recording directory, or the
    /// deletion failed (the message says which).
    pub files_left: Vec<String>,
}

/// The pipeline's handle on the store thread; dropping it flushes and joins.
pub(crate) struct StoreThread {
    tx: Option<Sender<StoreCommand>>,
    thread: Option<JoinHandle<()>>,
    errors: Arc<AtomicU64>,
    next_token: SessionToken,
}

impl StoreThread {
    pub fn spawn(store: Store) -> std::io::Result<StoreThread> {
        let (tx, rx) = crossbeam_channel::bounded(QUEUE_CAPACITY);
        let errors = Arc::new(AtomicU64::new(0));
        let counted = errors.clone();
        let thread = std::thread::Builder::new()
            .name("store".into())
            .spawn(move || Writer::new(store, counted).run(rx))?;
        Ok(StoreThread {
            tx: Some(tx),
            thread: Some(thread),
            errors,
            next_token: 1,
        })
    }

    /// A token for the next `StartSession` or `StartCalibration`/`AdoptCalibration`.
    pub fn new_token(&mut self) -> SessionToken {
        let t = self.next_token;
        self.next_token += 1;
        t
    }

    /// Queues a write (waits only while the queue is full).
    pub fn send(&self, cmd: StoreCommand) {
        let Some(tx) = &self.tx else { return };
        let cmd = match tx.try_send(cmd) {
            Ok(()) => return,
            Err(TrySendError::Full(cmd)) => {
                tracing::warn!(
                    "store: {QUEUE_CAPACITY} writes queued; the pipeline waits for SQLite"
                );
                cmd
            }
            Err(TrySendError::Disconnected(_)) => return self.lost(),
        };
        if tx.send(cmd).is_err() {
            self.lost();
        }
    }

    /// The subject's stored data, after every write queued before.
    pub fn load_subject(&self, id: &str) -> LoadedSubject {
        let (reply, answer) = crossbeam_channel::bounded(1);
        self.send(StoreCommand::LoadSubject {
            id: id.to_string(),
            reply,
        });
        answer.recv().unwrap_or_default()
    }

    /// Sends `cmd` made with a reply channel and waits for the answer (after every write
    /// queued before it); None when the store thread has stopped.
    pub fn ask<T>(&self, make: impl FnOnce(Sender<T>) -> StoreCommand) -> Option<T> {
        let (reply, answer) = crossbeam_channel::bounded(1);
        self.send(make(reply));
        answer.recv().ok()
    }

    /// Writes that failed so far.
    pub fn errors(&self) -> u64 {
        self.errors.load(Ordering::Relaxed)
    }

    fn lost(&self) {
        self.errors.fetch_add(1, Ordering::Relaxed);
        tracing::error!("store: the store thread has stopped; a write is lost");
    }
}

impl Drop for StoreThread {
    fn drop(&mut self) {
        // The writer drains what is queued, then sees the channel closed.
        self.tx = None;
        if let Some(t) = self.thread.take() {
            if t.join().is_err() {
                tracing::error!("the store thread panicked");
            }
        }
    }
}

/// The store thread's side.
struct Writer {
    store: Store,
    errors: Arc<AtomicU64>,
    /// Session tokens to the store's row ids.
    sessions: HashMap<SessionToken, i64>,
    /// Calibration tokens to the store's row ids.
    calibrations: HashMap<CalibrationToken, i64>,
    /// Sessions and calibrations whose start could not be stored (the database locked by
    /// another process, say): tried again at their next write, so a passing failure loses only
    /// the writes made while it lasted, not the rest of the session or calibration.
    unstarted_sessions: HashMap<SessionToken, (Option<String>, String, Option<String>)>,
    unstarted_calibrations: HashMap<CalibrationToken, (String, String)>,
}

impl Writer {
    fn new(store: Store, errors: Arc<AtomicU64>) -> Writer {
        Writer {
            store,
            errors,
            sessions: HashMap::new(),
            calibrations: HashMap::new(),
            unstarted_sessions: HashMap::new(),
            unstarted_calibrations: HashMap::new(),
        }
    }

    fn run(mut self, rx: Receiver<StoreCommand>) {
        for cmd in rx {
            self.apply(cmd);
        }
    }

    fn failed(&self, what: &str, e: impl std::fmt::Display) {
        self.errors.fetch_add(1, Ordering::Relaxed);
        tracing::error!("store: {what}: {e}");
    }

    fn apply(&mut self, cmd: StoreCommand) {
        match cmd {
            StoreCommand::UpsertSubject(s) => {
                if let Err(e) = self.store.upsert_subject(&s) {
                    self.failed("subject not saved", e);
                }
            }
            StoreCommand::StartSession {
                token,
                subject,
                started_at,
                recording,
            } => self.start_session(token, subject, started_at, recording),
            StoreCommand::EndSession {
                token,
                ended_at,
                summary,
            } => {
                // A session whose start could not be stored even now has no row to end (counted)
                // and is forgotten: nothing more comes for it.
                let id = self.session_id(token);
                self.unstarted_sessions.remove(&token);
                let Some(id) = id else {
                    return;
                };
                self.sessions.remove(&token);
                match self.store.end_session(id, &ended_at, &summary) {
                    Ok(()) => tracing::info!("session {id} ended"),
                    Err(e) => self.failed("session end not stored", e),
                }
            }
            StoreCommand::AddIdentification {
                subject,
                profile,
                recording,
            } => match self
                .store
                .add_identification(&subject, &profile, recording.as_deref())
            {
                Ok(id) => tracing::info!("identification {id} of {subject} stored"),
                Err(e) => self.failed("the identification could not be stored", e),
            },
            StoreCommand::Prune {
                dir,
                retention,
                keep,
            } => self.prune(&dir, retention, keep),
            StoreCommand::AddAssessment { assessment, stored } => {
                match self.store.add_assessment(&assessment) {
                    Ok(id) => {
                        tracing::info!(
                            "assessment {id} ({}) of {} stored",
                            assessment.kind,
                            assessment.subject_id
                        );
                        stored(Ok(id));
                    }
                    Err(e) => {
                        stored(Err(format!("the assessment could not be stored: {e}")));
                        self.failed("the assessment could not be stored", e);
                    }
                }
            }
            StoreCommand::LoadSubject { id, reply } => {
                let _ = reply.send(self.load(&id));
            }
            StoreCommand::StartCalibration {
                token,
                subject,
                started_at,
            } => self.start_calibration(token, subject, started_at),
            StoreCommand::AdoptCalibration { token, id } => {
                tracing::info!("calibration {id} resumed");
                self.calibrations.insert(token, id);
            }
            StoreCommand::AddCalibrationPosture {
                token,
                index,
                posture,
            } => {
                let Some(id) = self.calibration_id(token) else {
                    return;
                };
                if let Err(e) = self.store.add_calibration_posture(id, index, &posture) {
                    self.failed("accepted posture not stored", e);
                }
            }
            StoreCommand::CreateSubject { record, reply } => {
                let r = self.store.create_subject(&record);
                match &r {
                    Ok(()) => tracing::info!("subject {} created", record.id),
                    Err(e) => tracing::warn!("subject {} not created: {e}", record.id),
                }
                let _ = reply.send(r);
            }
            StoreCommand::DeleteSubject {
                id,
                recording_dir,
                reply,
            } => {
                let _ = reply.send(self.delete_subject(&id, &recording_dir));
            }
            StoreCommand::Identifications { id, reply } => {
                let _ = reply.send(self.store.identifications(&id));
            }
            StoreCommand::EndCalibration { token, outcome } => {
                let id = self.calibration_id(token);
                self.unstarted_calibrations.remove(&token);
                let Some(id) = id else {
                    return;
                };
                self.calibrations.remove(&token);
                match self.store.end_calibration(id, &now_rfc3339(), outcome) {
                    Ok(()) => tracing::info!("calibration {id} ended: {outcome}"),
                    Err(e) => self.failed("calibration end not stored", e),
                }
            }
        }
    }

    /// The session's row id, its start stored again first if it could not be before.
    fn session_id(&mut self, token: SessionToken) -> Option<i64> {
        if let Some((subject, started_at, recording)) = self.unstarted_sessions.remove(&token) {
            self.start_session(token, subject, started_at, recording);
        }
        self.sessions.get(&token).copied()
    }

    /// The calibration's row id, its start stored again first if it could not be before.
    fn calibration_id(&mut self, token: CalibrationToken) -> Option<i64> {
        if let Some((subject, started_at)) = self.unstarted_calibrations.remove(&token) {
            self.start_calibration(token, subject, started_at);
        }
        self.calibrations.get(&token).copied()
    }

    fn start_session(
        &mut self,
        token: SessionToken,
        subject: Option<String>,
        started_at: String,
        recording: Option<String>,
    ) {
        match self
            .store
            .start_session(subject.as_deref(), &started_at, recording.as_deref())
        {
            Ok(id) => {
                tracing::info!(
                    "session {id} started ({})",
                    subject.as_deref().unwrap_or("no subject")
                );
                self.sessions.insert(token, id);
            }
            Err(e) => {
                self.failed("session not stored (tried again at its end)", e);
                self.unstarted_sessions
                    .insert(token, (subject, started_at, recording));
            }
        }
    }

    fn start_calibration(&mut self, token: CalibrationToken, subject: String, started_at: String) {
        match self.store.start_calibration(&subject, &started_at) {
            Ok(id) => {
                tracing::info!("calibration {id} of {subject} started");
                self.calibrations.insert(token, id);
            }
            Err(e) => {
                self.failed(
                    "calibration not stored (tried again at its next posture)",
                    e,
                );
                self.unstarted_calibrations
                    .insert(token, (subject, started_at));
            }
        }
    }

    fn delete_subject(
        &mut self,
        id: &str,
        recording_dir: &std::path::Path,
    ) -> Result<SubjectDeletion, StoreError> {
        let rows = self.store.delete_subject(id)?;
        let mut out = SubjectDeletion::default();
        for name in &rows.recordings {
            let path = std::path::Path::new(name);
            // Only what the daemon itself wrote: a row naming a file elsewhere (a replayed
            // recording) must not delete it.
            if !path.is_absolute() || !path.starts_with(recording_dir) {
                out.files_left
                    .push(format!("{name}: outside {}", recording_dir.display()));
                continue;
            }
            match std::fs::remove_file(path) {
                Ok(()) => out.files_deleted.push(name.clone()),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => {
                    self.failed(&format!("recording {name} of deleted subject {id}"), &e);
                    out.files_left.push(format!("{name}: {e}"));
                }
            }
        }
        tracing::info!(
            "subject {id} deleted: {} identifications, {} sessions, {} calibrations, {} assessments, \
             {} recordings",
            rows.identifications,
            rows.sessions,
            rows.calibrations,
            rows.assessments,
            out.files_deleted.len()
        );
        out.rows = rows;
        Ok(out)
    }

    fn load(&self, id: &str) -> LoadedSubject {
        let record = self.store.subject(id).unwrap_or_else(|e| {
            self.failed("subject not read", e);
            None
        });
        let profile = match self.store.latest_profile(id) {
            Ok(p) => p.map(|(_, p)| p),
            Err(e) => {
                self.failed("profile not read", e);
                None
            }
        };
        let calibration = self.store.open_calibration(id).unwrap_or_else(|e| {
            self.failed("calibration to resume not read", e);
            None
        });
        LoadedSubject {
            record,
            profile,
            calibration,
        }
    }

    fn prune(&mut self, dir: &std::path::Path, retention: Retention, keep: Option<PathBuf>) {
        let pruned = match prune(
            dir,
            retention,
            keep.as_deref(),
            std::time::SystemTime::now(),
        ) {
            Ok(p) => p,
            Err(e) => return self.failed(&format!("retention of {}", dir.display()), e),
        };
        let now = now_rfc3339();
        for p in pruned {
            let path = p.path.display().to_string();
            tracing::info!(
                "retention: deleted {path} ({:.1} MB, {})",
                p.bytes as f64 / 1e6,
                p.reason
            );
            if let Err(e) = self.store.mark_recording_pruned(&path, &now) {
                self.failed("pruned recording not noted", e);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A start that cannot be stored is tried again at the next write, and forgotten at the
    /// end: a store that refuses every write does not grow the writer's maps session after
    /// session.
    #[test]
    fn starts_never_stored_are_forgotten_at_their_end() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.sqlite");
        drop(Store::open(&path).unwrap());
        // Read-only: every write fails at once.
        let store = Store::open_read_only(&path).unwrap();
        let errors = Arc::new(AtomicU64::new(0));
        let mut w = Writer::new(store, errors.clone());
        for token in 1..=3 {
            w.apply(StoreCommand::StartSession {
                token,
                subject: None,
                started_at: now_rfc3339(),
                recording: None,
            });
            w.apply(StoreCommand::StartCalibration {
                token,
                subject: "p017".into(),
                started_at: now_rfc3339(),
            });
            assert!(w.unstarted_sessions.contains_key(&token));
            assert!(w.unstarted_calibrations.contains_key(&token));
            w.apply(StoreCommand::EndSession {
                token,
                ended_at: now_rfc3339(),
                summary: serde_json::json!({}),
            });
            w.apply(StoreCommand::EndCalibration {
                token,
                outcome: "cancelled",
            });
        }
        assert!(
            w.unstarted_sessions.is_empty(),
            "{:?}",
            w.unstarted_sessions
        );
        assert!(w.unstarted_calibrations.is_empty());
        assert!(w.sessions.is_empty() && w.calibrations.is_empty());
        // Each start failed twice (at its start and again at its end).
        assert_eq!(errors.load(Ordering::Relaxed), 12);
    }
}
