//! Session recordings: the raw streams in the recording format, flushed at a fixed interval so
//! that a killed daemon leaves a file readable up to its last flushed line.

use std::fs::{File, OpenOptions};
use std::io::ErrorKind;
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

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

/// Mode of recordings (health data): the daemon's user reads and writes, its group reads.
pub const RECORDING_MODE: u32 = 0o640;
/// Mode of the recordings directory.
pub const RECORDING_DIR_MODE: u32 = 0o750;
/// Names tried per second before giving up (`-2` … `-999`).
const MAX_SAME_SECOND: u32 = 999;

/// A file name for a session starting now: `session-20261213T190000Z[-subject][-n].jsonl`,
/// `n` from 2 for the second recording started in the same second.
fn file_name(subject: Option<&str>, n: u32) -> String {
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
    let mut name = format!("session-{stamp}");
    if !who.is_empty() {
        name = format!("{name}-{who}");
    }
    if n > 1 {
        name = format!("{name}-{n}");
    }
    name + ".jsonl"
}

/// Creates a new file in `dir` for a recording starting now, never truncating one that exists
/// (`create_new`), with mode [`RECORDING_MODE`] whatever the umask.
fn create_unique(dir: &Path, subject: Option<&str>) -> Result<(File, PathBuf), RecordingError> {
    for n in 1..=MAX_SAME_SECOND {
        let path = dir.join(file_name(subject, n));
        let opened = OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(RECORDING_MODE)
            .open(&path);
        match opened {
            Ok(file) => {
                let name = path.display().to_string();
                file.set_permissions(std::fs::Permissions::from_mode(RECORDING_MODE))
                    .map_err(|e| RecordingError::io(&name, None, "cannot set mode 0640", e))?;
                return Ok((file, path));
            }
            Err(e) if e.kind() == ErrorKind::AlreadyExists => continue,
            Err(e) => {
                return Err(RecordingError::io(
                    &path.display().to_string(),
                    None,
                    "cannot create",
                    e,
                ))
            }
        }
    }
    Err(RecordingError::io(
        &dir.display().to_string(),
        None,
        "cannot find a free recording name",
        std::io::Error::from(ErrorKind::AlreadyExists),
    ))
}

/// The recordings directory, made 0750 if missing.
fn make_dir(dir: &Path) -> Result<(), RecordingError> {
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(RECORDING_DIR_MODE)
        .create(dir)
        .map_err(|e| {
            RecordingError::io(
                &dir.display().to_string(),
                None,
                "cannot create the directory",
                e,
            )
        })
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
        make_dir(dir)?;
        let (file, path) = create_unique(dir, subject)?;
        let mut header = header.clone();
        header.started_at =
            Some(humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string());
        let writer = RecordingWriter::new(file, &header, &path.display().to_string())?;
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

/// Limits on the recordings directory: `[recording] max_age_days / max_total_gb`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Retention {
    pub max_age_s: Option<f64>,
    pub max_total_bytes: Option<u64>,
}

/// A recording the retention policy deleted.
#[derive(Debug, Clone, PartialEq)]
pub struct Pruned {
    pub path: PathBuf,
    pub bytes: u64,
    /// "older than 90 days" or "over the 20 GB total".
    pub reason: String,
}

/// One recording file as the policy sees it.
#[derive(Debug, Clone)]
struct RecordingFile {
    path: PathBuf,
    bytes: u64,
    modified: SystemTime,
}

/// A recording's name: the ones this daemon writes, plain or compressed by hand afterwards.
fn is_recording_name(name: &str) -> bool {
    name.starts_with("session-") && (name.ends_with(".jsonl") || name.ends_with(".jsonl.zst"))
}

fn list_recordings(dir: &Path) -> std::io::Result<Vec<RecordingFile>> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir)? {
        let entry = entry?;
        let name = entry.file_name();
        if !is_recording_name(&name.to_string_lossy()) {
            continue;
        }
        let meta = entry.metadata()?;
        if !meta.is_file() {
            continue;
        }
        files.push(RecordingFile {
            path: entry.path(),
            bytes: meta.len(),
            modified: meta.modified()?,
        });
    }
    Ok(files)
}

/// What to delete, oldest first: everything older than the age limit, then the oldest until
/// the rest fit in the size limit. Never `keep` (the recording in progress) nor the newest file
/// (a recording started after the request was made).
fn choose_pruned(
    mut files: Vec<RecordingFile>,
    limits: Retention,
    keep: Option<&Path>,
    now: SystemTime,
) -> Vec<(RecordingFile, String)> {
    files.sort_by_key(|f| f.modified);
    let newest = files.last().map(|f| f.path.clone());
    let protected =
        |f: &RecordingFile| Some(f.path.as_path()) == keep || Some(&f.path) == newest.as_ref();
    let mut total: u64 = files.iter().map(|f| f.bytes).sum();
    let mut chosen = Vec::new();
    for f in files {
        if protected(&f) {
            continue;
        }
        let age_s = now
            .duration_since(f.modified)
            .unwrap_or(Duration::ZERO)
            .as_secs_f64();
        let reason = match (limits.max_age_s, limits.max_total_bytes) {
            (Some(max), _) if age_s > max => {
                format!("older than {} days", max / 86_400.0)
            }
            (_, Some(max)) if total > max => format!("over the {} GB total", max as f64 / 1e9),
            _ => continue,
        };
        total -= f.bytes;
        chosen.push((f, reason));
    }
    chosen
}

/// Applies `limits` to the recordings in `dir` (a missing directory holds none); returns what
/// was deleted. A file that cannot be deleted is logged and skipped.
pub fn prune(
    dir: &Path,
    limits: Retention,
    keep: Option<&Path>,
    now: SystemTime,
) -> std::io::Result<Vec<Pruned>> {
    let files = match list_recordings(dir) {
        Ok(f) => f,
        Err(e) if e.kind() == ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e),
    };
    let mut pruned = Vec::new();
    for (f, reason) in choose_pruned(files, limits, keep, now) {
        match std::fs::remove_file(&f.path) {
            Ok(()) => pruned.push(Pruned {
                path: f.path,
                bytes: f.bytes,
                reason,
            }),
            Err(e) => tracing::warn!("retention: cannot delete {}: {e}", f.path.display()),
        }
    }
    Ok(pruned)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(name: &str, bytes: u64, age_days: f64, now: SystemTime) -> RecordingFile {
        RecordingFile {
            path: PathBuf::from(name),
            bytes,
            modified: now - Duration::from_secs_f64(age_days * 86_400.0),
        }
    }

    fn names(chosen: &[(RecordingFile, String)]) -> Vec<String> {
        chosen
            .iter()
            .map(|(f, _)| f.path.display().to_string())
            .collect()
    }

    #[test]
    fn age_then_size_oldest_first_never_the_kept_or_newest() {
        let now = SystemTime::now();
        let files = vec![
            file("d", 40, 0.5, now),
            file("a", 10, 100.0, now),
            file("b", 30, 20.0, now),
            file("c", 30, 10.0, now),
            file("e", 50, 0.0, now),
        ];
        let limits = Retention {
            max_age_s: Some(90.0 * 86_400.0),
            max_total_bytes: Some(100),
        };
        // 160 bytes: a (age) → 150, b → 120, c → 90 fits
        let chosen = choose_pruned(files.clone(), limits, None, now);
        assert_eq!(names(&chosen), ["a", "b", "c"]);
        assert!(
            chosen[0].1.contains("older than 90 days"),
            "{}",
            chosen[0].1
        );
        assert!(chosen[1].1.contains("GB total"), "{}", chosen[1].1);
        // keeping c: d goes instead
        let chosen = choose_pruned(files.clone(), limits, Some(Path::new("c")), now);
        assert_eq!(names(&chosen), ["a", "b", "d"]);
        // a limit of 0 bytes still never deletes the newest
        let all = Retention {
            max_age_s: None,
            max_total_bytes: Some(0),
        };
        assert_eq!(
            names(&choose_pruned(files, all, None, now)),
            ["a", "b", "c", "d"]
        );
    }

    #[test]
    fn same_second_names_are_distinct_and_nothing_is_truncated() {
        let dir = tempfile::tempdir().unwrap();
        let first = create_unique(dir.path(), Some("p1")).unwrap().1;
        std::fs::write(&first, "kept").unwrap();
        let others: Vec<PathBuf> = (0..3)
            .map(|_| create_unique(dir.path(), Some("p1")).unwrap().1)
            .collect();
        assert!(others.iter().all(|p| *p != first));
        assert_eq!(std::fs::read_to_string(&first).unwrap(), "kept");
        let mode = std::fs::metadata(&first).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, RECORDING_MODE);
    }
}
