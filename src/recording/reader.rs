//! Streaming reader of recording files (plain JSON Lines or zstd-compressed).

use super::error::{ErrorKind, RecordingError};
use super::fast::fast_record;
use super::json::{parse_line, ParseFailure};
use super::merge::MergedRecords;
use super::{monotonic_index, rotation_defect};
use memchr::memchr;
use serde_json::{Map, Value};
use sesc_types::*;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufRead, BufReader, Read};
use std::path::Path;

/// The longest line the reader accepts, `\n` included; longer is refused
/// ([`ErrorKind::LineTooLong`]) so that memory stays bounded whatever the input.
pub const MAX_LINE_BYTES: usize = 1 << 20;

const BUF_CAPACITY: usize = 64 * 1024;

/// What a reader has seen so far.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReaderStats {
    /// Lines read, the header, blank lines and a dropped partial line included.
    pub lines: u64,
    /// Records returned, per type.
    pub board: u64,
    pub skeleton: u64,
    pub accel: u64,
    pub mark: u64,
    /// Records of an unknown `type`, skipped, per type.
    pub unknown_types: BTreeMap<String, u64>,
    /// Fields not known to this version, ignored (header and records, at every level).
    pub unknown_fields: u64,
    /// Joint names not known, skipped (in `joints` and in `confidence`).
    pub unknown_joints: u64,
    /// Whitespace-only lines, skipped.
    pub blank_lines: u64,
    /// The file ended in an incomplete line, which was dropped.
    pub partial_last_line: bool,
    /// The zstd stream ended in the middle of a frame (the writer did not finish); every
    /// complete line before the cut was kept.
    pub truncated_stream: bool,
}

/// Reads a recording line by line, in constant memory.
///
/// The header is read by the constructor; records come from [`RecordingReader::next_record`]
/// or the `Iterator` implementation, in file order. After an error the reader is fused.
pub struct RecordingReader {
    input: Box<dyn BufRead + Send>,
    name: String,
    zstd: bool,
    header: Header,
    stats: ReaderStats,
    buf: Vec<u8>,
    line_no: u64,
    /// Last `t` and its line, per monotonic source.
    last_t: [Option<(f64, u64)>; 3],
    /// No more input (end, partial last line, or truncated stream).
    eof: bool,
    /// Fused: an error was returned or the end was reached.
    done: bool,
    /// The one warning about an incomplete end was given.
    warned: bool,
    /// A read error met by [`Self::fast_in_buffer`], for [`Self::read_line`] to report.
    read_error: Option<io::Error>,
}

/// One physical line as read.
#[derive(Clone, Copy)]
enum Line {
    Eof,
    /// Ended by `\n`.
    Complete,
    /// The last line, without `\n` (or cut by a truncated zstd stream).
    Unterminated,
}

/// Where a field error happened.
struct Ctx<'a> {
    file: &'a str,
    line: u64,
    what: &'a str,
}

impl Ctx<'_> {
    fn err(&self, kind: ErrorKind, key: &str, message: String) -> RecordingError {
        let e =
            RecordingError::new(kind, self.file, Some(self.line), message).with_context(self.what);
        if key.is_empty() {
            e
        } else {
            e.with_key(key)
        }
    }
    fn missing(&self, key: &str) -> RecordingError {
        self.err(
            ErrorKind::MissingField,
            key,
            format!("missing field \"{key}\""),
        )
    }
    fn wrong_type(&self, key: &str, expected: &str, got: &Value) -> RecordingError {
        self.err(
            ErrorKind::WrongType,
            key,
            format!("field \"{key}\" must be {expected}, got {}", describe(got)),
        )
    }
    fn bad_value(&self, key: &str, message: String) -> RecordingError {
        self.err(
            ErrorKind::BadValue,
            key,
            format!("field \"{key}\" {message}"),
        )
    }
}

fn describe(v: &Value) -> String {
    match v {
        Value::Null => "null".into(),
        Value::Bool(b) => format!("{b}"),
        Value::Number(n) => format!("the number {n}"),
        Value::String(_) => "a string".into(),
        Value::Array(a) if a.len() == 1 => "an array of 1 item".into(),
        Value::Array(a) => format!("an array of {} items", a.len()),
        Value::Object(_) => "an object".into(),
    }
}

fn join(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else {
        format!("{prefix}.{key}")
    }
}

/// An optional field: absent and `null` both mean "not given".
fn opt<'a>(obj: &'a Map<String, Value>, key: &str) -> Option<&'a Value> {
    obj.get(key).filter(|v| !v.is_null())
}

fn count_unknown(obj: &Map<String, Value>, known: &[&str]) -> u64 {
    obj.keys().filter(|k| !known.contains(&k.as_str())).count() as u64
}

fn number(ctx: &Ctx, key: &str, v: &Value) -> Result<f64, RecordingError> {
    match v.as_f64() {
        Some(x) if x.is_finite() => Ok(x),
        Some(_) => Err(ctx.err(
            ErrorKind::NonFinite,
            key,
            format!("field \"{key}\" is not a finite number"),
        )),
        None => Err(ctx.wrong_type(key, "a number", v)),
    }
}

fn numbers<const N: usize>(ctx: &Ctx, key: &str, v: &Value) -> Result<[f64; N], RecordingError> {
    let expected = format!("an array of {N} numbers");
    let items = match v.as_array() {
        Some(a) if a.len() == N => a,
        _ => return Err(ctx.wrong_type(key, &expected, v)),
    };
    let mut out = [0.0; N];
    for (slot, item) in out.iter_mut().zip(items) {
        *slot = match item.as_f64() {
            Some(x) if x.is_finite() => x,
            Some(_) => {
                return Err(ctx.err(
                    ErrorKind::NonFinite,
                    key,
                    format!("field \"{key}\" holds a number that is not finite"),
                ))
            }
            None => return Err(ctx.wrong_type(key, &expected, v)),
        };
    }
    Ok(out)
}

fn req<'a>(ctx: &Ctx, obj: &'a Map<String, Value>, key: &str) -> Result<&'a Value, RecordingError> {
    obj.get(key).ok_or_else(|| ctx.missing(key))
}

fn object<'a>(
    ctx: &Ctx,
    key: &str,
    v: &'a Value,
) -> Result<&'a Map<String, Value>, RecordingError> {
    v.as_object()
        .ok_or_else(|| ctx.wrong_type(key, "an object", v))
}

fn string<'a>(ctx: &Ctx, key: &str, v: &'a Value) -> Result<&'a str, RecordingError> {
    v.as_str().ok_or_else(|| ctx.wrong_type(key, "a string", v))
}

fn positive(ctx: &Ctx, key: &str, v: &Value) -> Result<f64, RecordingError> {
    let x = number(ctx, key, v)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(ctx.bad_value(key, format!("must be positive, got {x}")))
    }
}

impl RecordingReader {
    /// Opens a file; a name ending in `.zst` is zstd-decoded. Reads and checks the header.
    pub fn open(path: &Path) -> Result<Self, RecordingError> {
        let name = path.display().to_string();
        let file =
            File::open(path).map_err(|e| RecordingError::io(&name, None, "cannot open", e))?;
        if path.extension().is_some_and(|e| e == "zst") {
            Self::from_zstd_reader(file, &name)
        } else {
            Self::from_reader(file, &name)
        }
    }

    /// Reads plain JSON Lines from `r`; `name` is used in messages.
    pub fn from_reader(r: impl Read + Send + 'static, name: &str) -> Result<Self, RecordingError> {
        Self::start(
            Box::new(BufReader::with_capacity(BUF_CAPACITY, r)),
            name,
            false,
        )
    }

    /// Reads zstd-compressed JSON Lines from `r`; `name` is used in messages.
    pub fn from_zstd_reader(
        r: impl Read + Send + 'static,
        name: &str,
    ) -> Result<Self, RecordingError> {
        let decoder = zstd::stream::read::Decoder::new(r).map_err(|e| {
            RecordingError::new(
                ErrorKind::Decompression,
                name,
                None,
                format!("cannot start the zstd decoder: {e}"),
            )
        })?;
        Self::start(
            Box::new(BufReader::with_capacity(BUF_CAPACITY, decoder)),
            name,
            true,
        )
    }

    fn start(
        input: Box<dyn BufRead + Send>,
        name: &str,
        zstd: bool,
    ) -> Result<Self, RecordingError> {
        let mut reader = RecordingReader {
            input,
            name: name.to_string(),
            zstd,
            header: Header::new(),
            stats: ReaderStats::default(),
            buf: Vec::new(),
            line_no: 0,
            last_t: [None; 3],
            eof: false,
            done: false,
            warned: false,
            read_error: None,
        };
        reader.header = reader.read_header()?;
        Ok(reader)
    }

    /// The header (line 1), with defaults filled in.
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// Counts so far.
    pub fn stats(&self) -> &ReaderStats {
        &self.stats
    }

    /// The name used in messages.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The records ordered by `t` across sources (reorder window [`DEFAULT_REORDER_WINDOW_S`]).
    ///
    /// [`DEFAULT_REORDER_WINDOW_S`]: super::DEFAULT_REORDER_WINDOW_S
    pub fn merged(self) -> MergedRecords<Self> {
        MergedRecords::new(self)
    }

    /// The next record in file order, `Ok(None)` at the end (and after any error).
    pub fn next_record(&mut self) -> Result<Option<Record>, RecordingError> {
        if self.done {
            return Ok(None);
        }
        let result = self.next_inner();
        if !matches!(result, Ok(Some(_))) {
            self.done = true;
        }
        if matches!(result, Ok(None)) && self.stats.truncated_stream && !self.warned {
            self.warned = true;
            tracing::warn!(
                file = %self.name,
                "{}: the zstd stream ends mid-frame (the writer did not finish); kept all {} complete lines",
                self.name,
                self.line_no
            );
        }
        result
    }

    #[inline]
    fn next_inner(&mut self) -> Result<Option<Record>, RecordingError> {
        loop {
            // The common line goes straight into a record, parsed where it lies in the read
            // buffer; anything else (and every error) is read again on the precise path, which
            // names file, line and key.
            if let Some(record) = self.fast_in_buffer() {
                self.check_time(&record)?;
                self.count(&record);
                return Ok(Some(record));
            }
            let kind = self.read_line()?;
            if matches!(kind, Line::Eof) {
                return Ok(None);
            }
            if let Some(record) = self.fast_line() {
                self.check_time(&record)?;
                self.count(&record);
                return Ok(Some(record));
            }
            // `None`: blank, or a dropped partial line (then the next read is `Eof`).
            let Some(value) = self.line_value(kind)? else {
                continue;
            };
            if let Some(record) = self.record(&value)? {
                self.count(&record);
                return Ok(Some(record));
            }
        }
    }

    /// The line just read as a record by the fast path ([`fast_record`]), if it takes it.
    fn fast_line(&self) -> Option<Record> {
        fast_record(&self.buf)
    }

    /// The next line as a record by the fast path without copying it, when the read buffer
    /// holds the whole line and the fast path takes it; else `None` and nothing is consumed
    /// ([`read_line`](Self::read_line) then reads the line, and any read error, as before).
    #[inline]
    fn fast_in_buffer(&mut self) -> Option<Record> {
        if self.eof {
            return None;
        }
        // An error (with nothing buffered) is kept for `read_line`, which handles it as its
        // own read's (`Interrupted` is retried there).
        let available = match self.input.fill_buf() {
            Ok(available) => available,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => return None,
            Err(e) => {
                self.read_error = Some(e);
                return None;
            }
        };
        // A buffer is far shorter than `MAX_LINE_BYTES`: a line found in it is within the limit.
        let end = memchr(b'\n', available)?;
        let record = fast_record(&available[..end])?;
        self.input.consume(end + 1);
        self.line_no += 1;
        self.stats.lines += 1;
        Some(record)
    }

    /// Counts a record by kind.
    fn count(&mut self, record: &Record) {
        match record {
            Record::Board(_) => self.stats.board += 1,
            Record::Skeleton(_) => self.stats.skeleton += 1,
            Record::Accel(_) => self.stats.accel += 1,
            Record::Mark(_) => self.stats.mark += 1,
        }
    }

    /// Refuses a record whose `t` is earlier than its source's previous one; else remembers it.
    fn check_time(&mut self, record: &Record) -> Result<(), RecordingError> {
        let Some(i) = monotonic_index(record.source()) else {
            return Ok(());
        };
        let line = self.line_no;
        let t = record.t();
        if let Some((prev, prev_line)) = self.last_t[i] {
            if t < prev {
                let ty = record.source().name();
                let what = format!("{ty} record");
                let ctx = Ctx {
                    file: &self.name,
                    line,
                    what: &what,
                };
                return Err(ctx.err(
                    ErrorKind::TimeWentBackwards,
                    "t",
                    format!(
                        "t {t} is earlier than the previous {ty} record's t {prev} (line {prev_line}); t must not decrease within a source"
                    ),
                ));
            }
        }
        self.last_t[i] = Some((t, line));
        Ok(())
    }

    /// Reads one line into `self.buf` (without its `\n`).
    fn read_line(&mut self) -> Result<Line, RecordingError> {
        self.buf.clear();
        if self.eof {
            return Ok(Line::Eof);
        }
        let limit = MAX_LINE_BYTES as u64 + 1;
        let res = match self.read_error.take() {
            Some(e) => Err(e),
            None => (&mut self.input)
                .take(limit)
                .read_until(b'\n', &mut self.buf),
        };
        let line = self.line_no + 1;
        match res {
            Ok(_) => {}
            Err(e) if self.zstd && e.kind() == io::ErrorKind::UnexpectedEof => {
                // The writer did not finish the frame: keep what decoded, end here.
                self.stats.truncated_stream = true;
                self.eof = true;
                if self.buf.is_empty() {
                    return Ok(Line::Eof);
                }
                self.line_no = line;
                self.stats.lines += 1;
                return Ok(Line::Unterminated);
            }
            Err(e) if self.zstd && e.kind() == io::ErrorKind::Other => {
                return Err(RecordingError::new(
                    ErrorKind::Decompression,
                    &self.name,
                    Some(line),
                    format!("corrupt zstd stream: {e}"),
                ));
            }
            Err(e) => return Err(RecordingError::io(&self.name, Some(line), "read failed", e)),
        }
        if self.buf.is_empty() {
            self.eof = true;
            return Ok(Line::Eof);
        }
        self.line_no = line;
        self.stats.lines += 1;
        if self.buf.last() == Some(&b'\n') {
            self.buf.pop();
            Ok(Line::Complete)
        } else if self.buf.len() > MAX_LINE_BYTES {
            Err(RecordingError::new(
                ErrorKind::LineTooLong,
                &self.name,
                Some(line),
                format!("line longer than {MAX_LINE_BYTES} bytes"),
            ))
        } else {
            self.eof = true;
            Ok(Line::Unterminated)
        }
    }

    fn warn_partial(&mut self) {
        self.stats.partial_last_line = true;
        self.warned = true;
        tracing::warn!(
            file = %self.name,
            line = self.line_no,
            "{}:{}: dropping the incomplete last line ({} bytes; the writer was probably stopped mid-line){}",
            self.name,
            self.line_no,
            self.buf.len(),
            if self.stats.truncated_stream { "; the zstd stream ends mid-frame" } else { "" }
        );
    }

    /// The parsed value of the line just read; `None` for end of file, a blank line or a
    /// dropped partial line.
    fn line_value(&mut self, kind: Line) -> Result<Option<Value>, RecordingError> {
        if matches!(kind, Line::Eof) {
            return Ok(None);
        }
        let unterminated = matches!(kind, Line::Unterminated);
        let text = match std::str::from_utf8(&self.buf) {
            Ok(t) => t,
            Err(_) if unterminated => {
                self.warn_partial();
                return Ok(None);
            }
            Err(e) => {
                return Err(RecordingError::new(
                    ErrorKind::NotJson,
                    &self.name,
                    Some(self.line_no),
                    format!(
                        "not UTF-8 text (invalid byte at offset {})",
                        e.valid_up_to()
                    ),
                ))
            }
        };
        if text.trim_matches([' ', '\t', '\r', '\n']).is_empty() {
            self.stats.blank_lines += 1;
            return Ok(None);
        }
        match parse_line(text) {
            Ok(v) => Ok(Some(v)),
            Err(_) if unterminated => {
                self.warn_partial();
                Ok(None)
            }
            Err(f) => Err(self.parse_error(f)),
        }
    }

    fn parse_error(&self, f: ParseFailure) -> RecordingError {
        let context = if self.line_no == 1 {
            Some("header".to_string())
        } else {
            f.record_type.as_ref().map(|t| format!("{t} record"))
        };
        let err = if let Some(path) = f.out_of_range_at {
            let key = path.split('[').next().unwrap_or("").to_string();
            RecordingError::new(
                ErrorKind::NonFinite,
                &self.name,
                Some(self.line_no),
                format!("field \"{path}\" is out of range (not a finite f64)"),
            )
            .with_key(key)
        } else if let Some(token) = f.non_finite_token {
            RecordingError::new(
                ErrorKind::NotJson,
                &self.name,
                Some(self.line_no),
                format!(
                    "not JSON: found {token}, but NaN and infinity are not valid numbers in JSON"
                ),
            )
        } else {
            RecordingError::new(
                ErrorKind::NotJson,
                &self.name,
                Some(self.line_no),
                format!("not JSON: {} at column {}", f.message, f.column),
            )
        };
        match context {
            Some(c) => err.with_context(c),
            None => err,
        }
    }

    /// Line 1, the header: its line read as JSON, then each section in turn.
    fn read_header(&mut self) -> Result<Header, RecordingError> {
        let value = self
            .header_line()
            .map_err(RecordingError::not_a_recording)?;
        let ctx = Ctx {
            file: &self.name,
            line: 1,
            what: "header",
        };
        let obj = header_object(&ctx, &value).map_err(RecordingError::not_a_recording)?;
        let mut header = Header::new();
        header.version = header_version(&ctx, obj)?;
        let mut unknown = count_unknown(
            obj,
            &[
                "type",
                "format",
                "version",
                "started_at",
                "subject",
                "board",
                "camera",
            ],
        );
        if let Some(v) = opt(obj, "started_at") {
            header.started_at = Some(string(&ctx, "started_at", v)?.to_string());
        }
        if let Some(v) = opt(obj, "subject") {
            unknown += header_subject(&ctx, object(&ctx, "subject", v)?, &mut header.subject)?;
        }
        if let Some(v) = opt(obj, "board") {
            unknown += header_board(&ctx, object(&ctx, "board", v)?, &mut header.board)?;
        }
        if let Some(v) = opt(obj, "camera") {
            let c = object(&ctx, "camera", v)?;
            unknown += count_unknown(c, &["pose_in_board"]);
            if let Some(v) = opt(c, "pose_in_board") {
                let (pose, u) = header_camera_pose(&ctx, v)?;
                header.camera.pose_in_board = Some(pose);
                unknown += u;
            }
        }
        self.stats.unknown_fields += unknown;
        Ok(header)
    }

    /// Line 1 as JSON, or why there is no header.
    fn header_line(&mut self) -> Result<Value, RecordingError> {
        let no_header = |name: &str, message: &str| {
            RecordingError::new(ErrorKind::NoHeader, name, Some(1), message.to_string())
        };
        let kind = self.read_line()?;
        let blank_before = self.stats.blank_lines;
        let value = self.line_value(kind)?;
        value.ok_or_else(|| {
            if self.line_no == 0 && self.stats.truncated_stream {
                RecordingError::new(
                    ErrorKind::NoHeader,
                    &self.name,
                    None,
                    "the zstd stream ends before line 1 is complete: no header".to_string(),
                )
            } else if self.line_no == 0 {
                RecordingError::new(
                    ErrorKind::NoHeader,
                    &self.name,
                    None,
                    "empty file: no header".to_string(),
                )
            } else if self.stats.blank_lines > blank_before {
                no_header(&self.name, "line 1 is blank; the header must be line 1")
            } else {
                no_header(&self.name, "line 1 is incomplete: no header")
            }
        })
    }

    /// The record on the current line; `None` for a skipped unknown type.
    fn record(&mut self, value: &Value) -> Result<Option<Record>, RecordingError> {
        let line = self.line_no;
        let anon = Ctx {
            file: &self.name,
            line,
            what: "record",
        };
        let Some(obj) = value.as_object() else {
            return Err(RecordingError::new(
                ErrorKind::NotAnObject,
                &self.name,
                Some(line),
                format!("not a JSON object ({})", describe(value)),
            ));
        };
        let ty = string(&anon, "type", req(&anon, obj, "type")?)?;
        let what = format!("{ty} record");
        let ctx = Ctx {
            file: &self.name,
            line,
            what: &what,
        };
        let (record, unknown_fields, unknown_joints) =
            match ty {
                "board" => parse_board(&ctx, obj)?,
                "skeleton" => parse_skeleton(&ctx, obj)?,
                "accel" => parse_accel(&ctx, obj)?,
                "mark" => parse_mark(&ctx, obj)?,
                "header" => return Err(ctx.err(
                    ErrorKind::BadValue,
                    "type",
                    "field \"type\" is \"header\": a second header; only line 1 may be the header"
                        .to_string(),
                )),
                other => {
                    *self
                        .stats
                        .unknown_types
                        .entry(other.to_string())
                        .or_insert(0) += 1;
                    return Ok(None);
                }
            };
        self.check_time(&record)?;
        self.stats.unknown_fields += unknown_fields;
        self.stats.unknown_joints += unknown_joints;
        Ok(Some(record))
    }
}

type Parsed = (Record, u64, u64);

/// Line 1's object, if it says it is a header.
fn header_object<'a>(
    ctx: &Ctx,
    value: &'a Value,
) -> Result<&'a Map<String, Value>, RecordingError> {
    let no_header = |message: &str| {
        RecordingError::new(ErrorKind::NoHeader, ctx.file, Some(1), message.to_string())
    };
    let Some(obj) = value.as_object() else {
        return Err(ctx.err(
            ErrorKind::NotAnObject,
            "",
            format!("not a JSON object ({})", describe(value)),
        ));
    };
    match obj.get("type") {
        Some(Value::String(t)) if t == "header" => Ok(obj),
        Some(Value::String(t)) => Err(no_header(&format!(
            "line 1 is a \"{t}\" record, not the header"
        ))),
        Some(_) | None => Err(no_header(
            "line 1 has no \"type\":\"header\"; it is not a recording header",
        )),
    }
}

/// The header's `format` (this one) and `version` (one this reader knows).
fn header_version(ctx: &Ctx, obj: &Map<String, Value>) -> Result<u64, RecordingError> {
    let format = string(ctx, "format", req(ctx, obj, "format")?)?;
    if format != FORMAT_NAME {
        return Err(ctx.err(
            ErrorKind::WrongFormat,
            "format",
            format!("field \"format\" is \"{format}\", not \"{FORMAT_NAME}\""),
        ));
    }
    let v = req(ctx, obj, "version")?;
    let version = match (v.as_u64(), v.as_f64()) {
        (Some(n), _) if n >= 1 => n,
        (_, Some(_)) => {
            return Err(ctx.bad_value("version", format!("must be a positive integer, got {v}")))
        }
        _ => return Err(ctx.wrong_type("version", "a positive integer", v)),
    };
    if version > FORMAT_VERSION {
        return Err(ctx.err(
            ErrorKind::NewerVersion,
            "version",
            format!(
                "field \"version\" is {version}, newer than this reader's {FORMAT_VERSION}; upgrade sesc"
            ),
        ));
    }
    Ok(version)
}

/// The header's `subject` section into `subject`; returns how many fields were unknown.
fn header_subject(
    ctx: &Ctx,
    s: &Map<String, Value>,
    subject: &mut Subject,
) -> Result<u64, RecordingError> {
    if let Some(v) = opt(s, "id") {
        subject.id = Some(string(ctx, "subject.id", v)?.to_string());
    }
    if let Some(v) = opt(s, "height_m") {
        subject.height_m = Some(positive(ctx, "subject.height_m", v)?);
    }
    if let Some(v) = opt(s, "mass_kg") {
        subject.mass_kg = Some(positive(ctx, "subject.mass_kg", v)?);
    }
    if let Some(v) = opt(s, "sex") {
        subject.sex = Some(match string(ctx, "subject.sex", v)? {
            "f" => Sex::Female,
            "m" => Sex::Male,
            other => {
                return Err(ctx.bad_value(
                    "subject.sex",
                    format!("must be \"f\" or \"m\", got \"{other}\""),
                ))
            }
        });
    }
    if let Some(v) = opt(s, "birth_year") {
        subject.birth_year = Some(
            v.as_i64()
                .ok_or_else(|| ctx.wrong_type("subject.birth_year", "an integer", v))?,
        );
    }
    Ok(count_unknown(
        s,
        &["id", "height_m", "mass_kg", "sex", "birth_year"],
    ))
}

/// The header's `board` section into `board`; returns how many fields were unknown.
fn header_board(
    ctx: &Ctx,
    b: &Map<String, Value>,
    board: &mut BoardInfo,
) -> Result<u64, RecordingError> {
    if let Some(v) = opt(b, "sensor_spacing_mm") {
        let key = "board.sensor_spacing_mm";
        let s: [f64; 2] = numbers(ctx, key, v)?;
        if !(s[0] > 0.0 && s[1] > 0.0) {
            return Err(ctx.bad_value(key, format!("must be two positive numbers, got {v}")));
        }
        board.sensor_spacing_mm = s;
    }
    if let Some(v) = opt(b, "subject_faces") {
        board.subject_faces = match string(ctx, "board.subject_faces", v)? {
            "top" => SubjectFaces::Top,
            "bottom" => SubjectFaces::Bottom,
            other => {
                return Err(ctx.bad_value(
                    "board.subject_faces",
                    format!("must be \"top\" or \"bottom\", got \"{other}\""),
                ))
            }
        };
    }
    Ok(count_unknown(b, &["sensor_spacing_mm", "subject_faces"]))
}

/// The header's `camera.pose_in_board`, and how many of its fields were unknown.
fn header_camera_pose(ctx: &Ctx, v: &Value) -> Result<(CameraPose, u64), RecordingError> {
    let prefix = "camera.pose_in_board";
    let p = object(ctx, prefix, v)?;
    let unknown = count_unknown(p, &["rotation", "translation_m"]);
    let rkey = join(prefix, "rotation");
    let tkey = join(prefix, "translation_m");
    let rv = p.get("rotation").ok_or_else(|| ctx.missing(&rkey))?;
    let rows = match rv.as_array() {
        Some(rows) if rows.len() == 3 => rows,
        _ => return Err(ctx.wrong_type(&rkey, "3 rows of 3 numbers", rv)),
    };
    let mut rotation = [[0.0; 3]; 3];
    for (row, v) in rotation.iter_mut().zip(rows) {
        *row = numbers::<3>(ctx, &rkey, v)
            .map_err(|_| ctx.wrong_type(&rkey, "3 rows of 3 numbers", rv))?;
    }
    if let Some(why) = rotation_defect(&rotation) {
        return Err(ctx.bad_value(&rkey, why));
    }
    let tv = p.get("translation_m").ok_or_else(|| ctx.missing(&tkey))?;
    let translation_m = numbers::<3>(ctx, &tkey, tv)?;
    Ok((
        CameraPose {
            rotation,
            translation_m,
        },
        unknown,
    ))
}

fn time(ctx: &Ctx, obj: &Map<String, Value>) -> Result<f64, RecordingError> {
    number(ctx, "t", req(ctx, obj, "t")?)
}

fn opt_number(
    ctx: &Ctx,
    obj: &Map<String, Value>,
    key: &str,
) -> Result<Option<f64>, RecordingError> {
    opt(obj, key).map(|v| number(ctx, key, v)).transpose()
}

fn parse_board(ctx: &Ctx, obj: &Map<String, Value>) -> Result<Parsed, RecordingError> {
    let t = time(ctx, obj)?;
    let kg = numbers::<4>(ctx, "kg", req(ctx, obj, "kg")?)?;
    let mut sample = BoardSample::new(t, kg);
    if let Some(v) = opt(obj, "raw") {
        let expected = "an array of 4 integers";
        let items = match v.as_array() {
            Some(a) if a.len() == 4 => a,
            _ => return Err(ctx.wrong_type("raw", expected, v)),
        };
        let mut raw = [0u16; 4];
        for (slot, item) in raw.iter_mut().zip(items) {
            if !item.is_number() {
                return Err(ctx.wrong_type("raw", expected, v));
            }
            *slot = item
                .as_u64()
                .and_then(|n| u16::try_from(n).ok())
                .ok_or_else(|| {
                    ctx.bad_value(
                        "raw",
                        format!("must hold integers in 0..=65535, got {item}"),
                    )
                })?;
        }
        sample.raw = Some(raw);
    }
    sample.temp = opt_number(ctx, obj, "temp")?;
    sample.battery = opt_number(ctx, obj, "battery")?;
    sample.device_t = opt_number(ctx, obj, "device_t")?;
    let unknown = count_unknown(
        obj,
        &["type", "t", "kg", "raw", "temp", "battery", "device_t"],
    );
    Ok((Record::Board(sample), unknown, 0))
}

fn parse_skeleton(ctx: &Ctx, obj: &Map<String, Value>) -> Result<Parsed, RecordingError> {
    let t = time(ctx, obj)?;
    let mut frame = SkeletonFrame::empty(t);
    let mut unknown_joints = 0;
    let jv = req(ctx, obj, "joints")?;
    for (name, v) in object(ctx, "joints", jv)? {
        let key = format!("joints.{name}");
        match Joint::from_name(name) {
            Some(j) => frame.joints[j.index()] = Some(numbers::<3>(ctx, &key, v)?),
            None => unknown_joints += 1,
        }
    }
    if let Some(cv) = opt(obj, "confidence") {
        for (name, v) in object(ctx, "confidence", cv)? {
            let key = format!("confidence.{name}");
            match Joint::from_name(name) {
                Some(j) => {
                    let c = number(ctx, &key, v)?;
                    if !(0.0..=1.0).contains(&c) {
                        return Err(ctx.bad_value(&key, format!("must be in [0, 1], got {c}")));
                    }
                    frame.confidence[j.index()] = Some(c);
                }
                None => unknown_joints += 1,
            }
        }
    }
    frame.device_t = opt_number(ctx, obj, "device_t")?;
    let unknown = count_unknown(obj, &["type", "t", "joints", "confidence", "device_t"]);
    Ok((Record::Skeleton(Box::new(frame)), unknown, unknown_joints))
}

fn parse_accel(ctx: &Ctx, obj: &Map<String, Value>) -> Result<Parsed, RecordingError> {
    let t = time(ctx, obj)?;
    let mps2 = numbers::<3>(ctx, "mps2", req(ctx, obj, "mps2")?)?;
    let device_t = opt_number(ctx, obj, "device_t")?;
    let unknown = count_unknown(obj, &["type", "t", "mps2", "device_t"]);
    Ok((Record::Accel(AccelSample { t, mps2, device_t }), unknown, 0))
}

fn parse_mark(ctx: &Ctx, obj: &Map<String, Value>) -> Result<Parsed, RecordingError> {
    let t = time(ctx, obj)?;
    let label = string(ctx, "label", req(ctx, obj, "label")?)?.to_string();
    let unknown = count_unknown(obj, &["type", "t", "label"]);
    Ok((Record::Mark(Mark { t, label }), unknown, 0))
}

impl Iterator for RecordingReader {
    type Item = Result<Record, RecordingError>;
    fn next(&mut self) -> Option<Self::Item> {
        self.next_record().transpose()
    }
}

impl std::iter::FusedIterator for RecordingReader {}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The precise path alone on one record line: the record and its unknown counts.
    fn precise(text: &str) -> Option<(Record, u64, u64)> {
        let value = parse_line(text).ok()?;
        let obj = value.as_object()?;
        let ctx = Ctx {
            file: "f",
            line: 2,
            what: "record",
        };
        let parsed = match obj.get("type")?.as_str()? {
            "board" => parse_board(&ctx, obj),
            "skeleton" => parse_skeleton(&ctx, obj),
            "accel" => parse_accel(&ctx, obj),
            "mark" => parse_mark(&ctx, obj),
            _ => return None,
        };
        parsed.ok()
    }

    fn number() -> impl Strategy<Value = String> {
        prop_oneof![
            any::<f64>()
                .prop_filter("finite", |v| v.is_finite())
                .prop_map(|v| format!("{v:?}")),
            any::<f64>()
                .prop_filter("finite", |v| v.is_finite())
                .prop_map(|v| format!("{v:e}")),
            (-70000i64..70000).prop_map(|v| v.to_string()),
            Just("-0".to_string()),
            Just("1e999".to_string()),
            Just("18446744073709551616".to_string()),
            Just("0.30000000000000004".to_string()),
            Just("1e-400".to_string()),
            Just("-1e-400".to_string()),
            Just("5e-324".to_string()),
            Just("2.2250738585072011e-308".to_string()),
            Just("1.7976931348623157e308".to_string()),
            Just("1.8e308".to_string()),
            Just("123456789012345678901234567890".to_string()),
            Just("-9223372036854775809".to_string()),
            Just("9007199254740993".to_string()),
            Just("0.1E+2".to_string()),
            Just("-0.0e-0".to_string()),
            Just("1.5".to_string()),
            Just("2".to_string()),
        ]
    }

    fn joint_name() -> impl Strategy<Value = String> {
        prop_oneof![
            Just("head"),
            Just("neck"),
            Just("left_foot"),
            Just("nose"),
            Just("he\\u0061d")
        ]
        .prop_map(str::to_string)
    }

    fn value() -> impl Strategy<Value = String> {
        prop_oneof![
            number(),
            Just("null".to_string()),
            Just("\"x\"".to_string()),
            Just("\"posture 1: \\\"arms\\\"\"".to_string()),
            proptest::collection::vec(number(), 2..6).prop_map(|v| format!("[{}]", v.join(","))),
            proptest::collection::vec(
                (joint_name(), proptest::collection::vec(number(), 1..4)),
                0..4
            )
            .prop_map(|js| {
                let items: Vec<String> = js
                    .iter()
                    .map(|(j, v)| format!("\"{j}\":[{}]", v.join(",")))
                    .collect();
                format!("{{{}}}", items.join(","))
            }),
            proptest::collection::vec((joint_name(), number()), 0..4).prop_map(|js| {
                let items: Vec<String> = js.iter().map(|(j, v)| format!("\"{j}\":{v}")).collect();
                format!("{{{}}}", items.join(","))
            }),
        ]
    }

    fn key() -> impl Strategy<Value = String> {
        prop_oneof![
            Just("t"),
            Just("kg"),
            Just("raw"),
            Just("temp"),
            Just("battery"),
            Just("device_t"),
            Just("joints"),
            Just("confidence"),
            Just("mps2"),
            Just("label"),
            Just("extra"),
            Just("\\u0074"),
        ]
        .prop_map(str::to_string)
    }

    fn record_type() -> impl Strategy<Value = String> {
        prop_oneof![
            Just("\"board\""),
            Just("\"skeleton\""),
            Just("\"accel\""),
            Just("\"mark\""),
            Just("\"gyro\""),
            Just("\"b\\u006fard\""),
        ]
        .prop_map(str::to_string)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4000))]
        /// Whatever the fast path accepts, the precise path accepts as the same record, with no
        /// unknown fields or joints (which only the precise path counts).
        #[test]
        fn the_fast_path_agrees_with_the_precise_path(
            ty in record_type(),
            type_at in 0usize..6,
            fields in proptest::collection::vec((key(), value()), 0..6),
        ) {
            let mut items: Vec<String> =
                fields.iter().map(|(k, v)| format!("\"{k}\":{v}")).collect();
            items.insert(type_at.min(items.len()), format!("\"type\":{ty}"));
            let line = format!("{{{}}}", items.join(","));
            if let Some(fast) = fast_record(line.as_bytes()) {
                let slow = precise(&line);
                prop_assert_eq!(slow, Some((fast, 0, 0)), "{}", line);
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        /// Well-formed records with numbers written every way JSON allows: the fast path takes
        /// them (unless a number is out of range) and reads the same values.
        #[test]
        fn numbers_read_the_same_on_both_paths(
            kg in proptest::collection::vec(number(), 4),
            t in number(),
            joint in proptest::collection::vec(number(), 3),
            temp_null in any::<bool>(),
        ) {
            let temp = if temp_null { "null".to_string() } else { t.clone() };
            let lines = [
                format!(r#"{{"type":"board","t":{t},"kg":[{}],"temp":{temp}}}"#, kg.join(",")),
                format!(r#"{{"joints":{{"neck":[{}]}},"t":{t},"type":"skeleton"}}"#, joint.join(",")),
            ];
            for line in lines {
                // Only a number out of the f64 range stops either path on these lines.
                let fast = fast_record(line.as_bytes()).map(|r| (r, 0, 0));
                prop_assert_eq!(&fast, &precise(&line), "{}", &line);
            }
        }
    }

    /// The writer's own lines, with every optional field, all take the fast path (a label with
    /// escapes is left to the precise path).
    #[test]
    fn written_records_take_the_fast_path() {
        let mut b = BoardSample::new(0.125, [1.5, -0.25, 3e-5, 70.0]);
        b.raw = Some([1, 2, 3, 65535]);
        b.temp = Some(25.0);
        b.battery = Some(0.8);
        b.device_t = Some(1e9);
        let mut s = SkeletonFrame::empty(0.2);
        for j in Joint::ALL {
            s.set_joint(j, [0.1, -0.2, 2.5]);
            s.confidence[j.index()] = Some(0.75);
        }
        s.device_t = Some(3.0);
        let records = [
            Record::Board(b),
            Record::Skeleton(Box::new(s)),
            Record::Accel(AccelSample {
                t: 0.3,
                mps2: [0.1, -9.8, 0.2],
                device_t: None,
            }),
            Record::Mark(Mark {
                t: 0.4,
                label: "posture 0: standing, arms down".into(),
            }),
        ];
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.jsonl");
        let mut w = crate::recording::RecordingWriter::create(&path, &Header::new()).unwrap();
        for r in &records {
            w.write(r).unwrap();
        }
        w.finish().unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        for (line, want) in text.lines().skip(1).zip(&records) {
            assert_eq!(fast_record(line.as_bytes()).as_ref(), Some(want), "{line}");
        }
    }
}
