//! The one error type of the recording reader and writer.

use std::fmt;

/// What went wrong, for callers (and tests) that match on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ErrorKind {
    /// The underlying file or stream failed.
    Io,
    /// Line 1 is missing (empty file, incomplete line) or is not a header.
    NoHeader,
    /// The line is not valid UTF-8 JSON (including bare `NaN` / `Infinity`).
    NotJson,
    /// The line is JSON but not an object.
    NotAnObject,
    /// The header's `format` is not `"sesc-recording"`.
    WrongFormat,
    /// The header's `version` is newer than this code reads.
    NewerVersion,
    /// A required field is absent.
    MissingField,
    /// A field has the wrong JSON type or shape.
    WrongType,
    /// A number is not finite (out of the f64 range in the file, NaN/infinity given to the writer).
    NonFinite,
    /// `t` decreased within one source.
    TimeWentBackwards,
    /// A field has the right type but a value outside what the format allows.
    BadValue,
    /// A line longer than [`crate::recording::MAX_LINE_BYTES`].
    LineTooLong,
    /// The zstd stream is corrupt (a truncated stream is not an error: see the reader).
    Decompression,
}

/// An error of the recording reader or writer: always names the file, and the line where there
/// is one.
///
/// Displays as `session.jsonl:17: board record: field "kg" must be an array of 4 numbers`.
#[derive(Debug, thiserror::Error)]
#[error("{inner}")]
pub struct RecordingError {
    // Boxed: keeps `Result<Record, RecordingError>` small.
    inner: Box<Inner>,
    #[source]
    source: Option<std::io::Error>,
}

#[derive(Debug)]
struct Inner {
    kind: ErrorKind,
    file: String,
    line: Option<u64>,
    context: Option<String>,
    key: Option<String>,
    message: String,
}

impl RecordingError {
    pub(crate) fn new(kind: ErrorKind, file: &str, line: Option<u64>, message: String) -> Self {
        RecordingError {
            inner: Box::new(Inner {
                kind,
                file: file.to_string(),
                line,
                context: None,
                key: None,
                message,
            }),
            source: None,
        }
    }

    /// An I/O error on `file` while doing `what`.
    pub fn io(file: &str, line: Option<u64>, what: &str, e: std::io::Error) -> Self {
        let message = format!("{what}: {e}");
        let mut err = RecordingError::new(ErrorKind::Io, file, line, message);
        err.source = Some(e);
        err
    }

    pub(crate) fn with_context(mut self, context: impl Into<String>) -> Self {
        self.inner.context = Some(context.into());
        self
    }

    pub(crate) fn with_key(mut self, key: impl Into<String>) -> Self {
        self.inner.key = Some(key.into());
        self
    }

    /// A first line that is there but no header says so first: the file is likely not a
    /// recording at all. (An empty or cut-short file, or a bad header field, keeps its message.)
    pub(crate) fn not_a_recording(mut self) -> Self {
        let first_line_is_other = match self.inner.kind {
            ErrorKind::NotJson | ErrorKind::NotAnObject => true,
            ErrorKind::NoHeader => self.inner.line == Some(1),
            _ => false,
        };
        if first_line_is_other {
            self.inner.message = format!("not a sesc recording: {}", self.inner.message);
            self.inner.context = None;
        }
        self
    }

    /// What went wrong.
    pub fn kind(&self) -> ErrorKind {
        self.inner.kind
    }

    /// The file (or stream name) the error is about.
    pub fn file(&self) -> &str {
        &self.inner.file
    }

    /// The 1-based line number, when the error is about one line.
    pub fn line(&self) -> Option<u64> {
        self.inner.line
    }

    /// The key path of the offending field (`kg`, `camera.pose_in_board.rotation`), if any.
    pub fn key(&self) -> Option<&str> {
        self.inner.key.as_deref()
    }

    /// The reason alone, without file, line and record type.
    pub fn message(&self) -> &str {
        &self.inner.message
    }
}

impl fmt::Display for Inner {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(context) = &self.context {
            write!(f, ": {context}")?;
        }
        write!(f, ": {}", self.message)
    }
}
