//! Session recordings: the raw streams in the recording format, flushed at a fixed interval so
//! that a killed daemon leaves a file readable up to its last flushed line.

use std::path::{Path, PathBuf};

use crate::daemon::sources::SourceEvent;
use crate::recording::{Header, Mark, Record, RecordingError, RecordingWriter, Source};

pub struct SessionRecorder {
    writer: RecordingWriter,
    path: PathBuf,
    /// Daemon time of the recording's t = 0.
    t0: f64,
    flush_interval_s: f64,
    last_flush_t: f64,
    /// Newest time written per source: the writer refuses time going back, we skip instead.
    last_t: [f64; 4],
    records: u64,
}

fn source_index(s: Source) -> usize {
    match s {
        Source::Board => 0,
        Source::Skeleton => 1,
        Source::Accel => 2,
        Source::Mark => 3,
    }
}

/// A file name for a session starting now: `session-20261213T190000Z[-subject].jsonl`.
fn file_name(subject: Option<&str>) -> String {
    let now = humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string();
    let stamp: String = now.chars().filter(|c| c.is_ascii_alphanumeric()).collect();
    let who: String = subject
        .unwrap_or("")
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .take(64)
        .collect();
    if who.is_empty() {
        format!("session-{stamp}.jsonl")
    } else {
        format!("session-{stamp}-{who}.jsonl")
    }
}

impl SessionRecorder {
    /// Creates a recording in `dir` (made if missing) whose t = 0 is daemon time `t0`.
    pub fn start(
        dir: &Path,
        subject: Option<&str>,
        header: &Header,
        t0: f64,
        flush_interval_s: f64,
    ) -> Result<SessionRecorder, RecordingError> {
        std::fs::create_dir_all(dir).map_err(|e| {
            RecordingError::io(
                &dir.display().to_string(),
                None,
                "cannot create the directory",
                e,
            )
        })?;
        let path = dir.join(file_name(subject));
        let mut header = header.clone();
        header.started_at =
            Some(humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string());
        let writer = RecordingWriter::create(&path, &header)?;
        tracing::info!("recording the session to {}", path.display());
        Ok(SessionRecorder {
            writer,
            path,
            t0,
            flush_interval_s,
            last_flush_t: t0,
            last_t: [f64::NEG_INFINITY; 4],
            records: 0,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn write(&mut self, mut record: Record) {
        let i = source_index(record.source());
        let t = record.t() - self.t0;
        if i != 3 && t < self.last_t[i] {
            return;
        }
        self.last_t[i] = t;
        match &mut record {
            Record::Board(b) => b.t = t,
            Record::Skeleton(s) => s.t = t,
            Record::Accel(a) => a.t = t,
            Record::Mark(m) => m.t = t,
        }
        match self.writer.write(&record) {
            Ok(()) => self.records += 1,
            Err(e) => tracing::warn!("recording {}: {e}", self.path.display()),
        }
    }

    /// Writes a raw sample (other events are not recorded).
    pub fn write_event(&mut self, event: &SourceEvent) {
        match event {
            SourceEvent::Board(b) => self.write(Record::Board(b.clone())),
            SourceEvent::Skeleton(s) => self.write(Record::Skeleton(s.clone())),
            SourceEvent::Accel(a) => self.write(Record::Accel(a.clone())),
            _ => {}
        }
    }

    pub fn mark(&mut self, t: f64, label: &str) {
        self.write(Record::Mark(Mark {
            t,
            label: label.to_string(),
        }));
    }

    /// Flushes when `flush_interval_s` has passed since the last flush (daemon time `now`).
    pub fn maybe_flush(&mut self, now: f64) {
        if now - self.last_flush_t >= self.flush_interval_s {
            self.last_flush_t = now;
            if let Err(e) = self.writer.flush() {
                tracing::warn!("recording {}: {e}", self.path.display());
            }
        }
    }

    /// Closes the file; returns its path and the number of records.
    pub fn finish(self) -> (PathBuf, u64) {
        let path = self.path.clone();
        if let Err(e) = self.writer.finish() {
            tracing::warn!("recording {}: {e}", path.display());
        }
        (path, self.records)
    }
}
