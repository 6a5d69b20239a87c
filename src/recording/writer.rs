//! Writer of recording files (plain JSON Lines or zstd-compressed).

use super::error::{ErrorKind, RecordingError};
use super::{monotonic_index, rotation_defect};
use sesc_types::*;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// zstd level used for `.zst` files.
pub const ZSTD_LEVEL: i32 = 3;

type Out = BufWriter<Box<dyn Write + Send>>;

enum Sink {
    Plain(Out),
    Zstd(zstd::stream::write::Encoder<'static, Out>),
}

impl Sink {
    fn writer(&mut self) -> &mut dyn Write {
        match self {
            Sink::Plain(w) => w,
            Sink::Zstd(w) => w,
        }
    }
}

/// Writes a recording: the header on creation, then one line per record.
///
/// Every line it writes is one the reader accepts: it refuses (and does not write) a record
/// with a non-finite number, a `t` that goes backwards within its source, or a value the reader
/// would refuse. After an I/O error it refuses everything (the file may end in a partial line).
/// Dropping it without [`RecordingWriter::finish`] finishes the file as well as it can.
pub struct RecordingWriter {
    sink: Option<Sink>,
    name: String,
    /// Lines written so far (the header included).
    lines: u64,
    last_t: [Option<f64>; 3],
    buf: Vec<u8>,
    failed: bool,
}

/// Where a value is, for messages.
struct At<'a> {
    name: &'a str,
    line: u64,
    what: &'a str,
}

impl At<'_> {
    fn err(&self, kind: ErrorKind, key: &str, message: String) -> RecordingError {
        RecordingError::new(kind, self.name, Some(self.line), message)
            .with_context(self.what)
            .with_key(key)
    }
    fn finite(&self, key: &str, x: f64) -> Result<(), RecordingError> {
        if x.is_finite() {
            Ok(())
        } else {
            Err(self.err(
                ErrorKind::NonFinite,
                key,
                format!("field \"{key}\" is {x}, not a finite number"),
            ))
        }
    }
    fn all_finite(&self, key: &str, xs: &[f64]) -> Result<(), RecordingError> {
        xs.iter().try_for_each(|&x| self.finite(key, x))
    }
    fn positive(&self, key: &str, x: f64) -> Result<(), RecordingError> {
        self.finite(key, x)?;
        if x > 0.0 {
            Ok(())
        } else {
            Err(self.err(
                ErrorKind::BadValue,
                key,
                format!("field \"{key}\" must be positive, got {x}"),
            ))
        }
    }
}

fn push_f64(buf: &mut Vec<u8>, x: f64) {
    // Writing a finite f64 into a Vec cannot fail; shortest round-trip form.
    let _ = serde_json::to_writer(&mut *buf, &x);
}

fn push_str(buf: &mut Vec<u8>, s: &str) {
    let _ = serde_json::to_writer(&mut *buf, s);
}

fn push_array(buf: &mut Vec<u8>, xs: &[f64]) {
    buf.push(b'[');
    for (i, &x) in xs.iter().enumerate() {
        if i > 0 {
            buf.push(b',');
        }
        push_f64(buf, x);
    }
    buf.push(b']');
}

fn push_key(buf: &mut Vec<u8>, key: &str) {
    buf.extend_from_slice(b",\"");
    buf.extend_from_slice(key.as_bytes());
    buf.extend_from_slice(b"\":");
}

impl RecordingWriter {
    /// Creates (truncates) `path` and writes the header; zstd (level [`ZSTD_LEVEL`]) when the
    /// name ends in `.zst`.
    pub fn create(path: &Path, header: &Header) -> Result<Self, RecordingError> {
        let name = path.display().to_string();
        let file =
            File::create(path).map_err(|e| RecordingError::io(&name, None, "cannot create", e))?;
        if path.extension().is_some_and(|e| e == "zst") {
            Self::new_zstd(file, header, &name)
        } else {
            Self::new(file, header, &name)
        }
    }

    /// Writes plain JSON Lines to `w`; `name` is used in messages.
    pub fn new(
        w: impl Write + Send + 'static,
        header: &Header,
        name: &str,
    ) -> Result<Self, RecordingError> {
        let out: Out = BufWriter::new(Box::new(w));
        Self::start(Sink::Plain(out), header, name)
    }

    /// Writes zstd-compressed JSON Lines (level [`ZSTD_LEVEL`]) to `w`.
    pub fn new_zstd(
        w: impl Write + Send + 'static,
        header: &Header,
        name: &str,
    ) -> Result<Self, RecordingError> {
        let out: Out = BufWriter::new(Box::new(w));
        let enc = zstd::stream::write::Encoder::new(out, ZSTD_LEVEL).map_err(|e| {
            RecordingError::new(
                ErrorKind::Io,
                name,
                None,
                format!("cannot start the zstd encoder: {e}"),
            )
        })?;
        Self::start(Sink::Zstd(enc), header, name)
    }

    fn start(sink: Sink, header: &Header, name: &str) -> Result<Self, RecordingError> {
        let mut w = RecordingWriter {
            sink: Some(sink),
            name: name.to_string(),
            lines: 0,
            last_t: [None; 3],
            buf: Vec::with_capacity(1024),
            failed: false,
        };
        w.encode_header(header)?;
        w.emit()?;
        Ok(w)
    }

    /// Lines written so far, the header included.
    pub fn lines(&self) -> u64 {
        self.lines
    }

    fn encode_header(&mut self, h: &Header) -> Result<(), RecordingError> {
        let at = At {
            name: &self.name,
            line: 1,
            what: "header",
        };
        let s = &h.subject;
        if let Some(x) = s.height_m {
            at.positive("subject.height_m", x)?;
        }
        if let Some(x) = s.mass_kg {
            at.positive("subject.mass_kg", x)?;
        }
        let [sx, sy] = h.board.sensor_spacing_mm;
        at.positive("board.sensor_spacing_mm", sx)?;
        at.positive("board.sensor_spacing_mm", sy)?;
        if let Some(p) = &h.camera.pose_in_board {
            let rkey = "camera.pose_in_board.rotation";
            for row in &p.rotation {
                at.all_finite(rkey, row)?;
            }
            if let Some(why) = rotation_defect(&p.rotation) {
                return Err(at.err(ErrorKind::BadValue, rkey, format!("field \"{rkey}\" {why}")));
            }
            at.all_finite("camera.pose_in_board.translation_m", &p.translation_m)?;
        }

        let b = &mut self.buf;
        b.clear();
        b.extend_from_slice(b"{\"type\":\"header\",\"format\":");
        push_str(b, FORMAT_NAME);
        b.extend_from_slice(format!(",\"version\":{FORMAT_VERSION}").as_bytes());
        if let Some(t) = &h.started_at {
            push_key(b, "started_at");
            push_str(b, t);
        }
        if *s != Subject::default() {
            b.extend_from_slice(b",\"subject\":{");
            let mut first = true;
            let mut key = |b: &mut Vec<u8>, k: &str| {
                if !first {
                    b.push(b',');
                }
                first = false;
                b.push(b'"');
                b.extend_from_slice(k.as_bytes());
                b.extend_from_slice(b"\":");
            };
            if let Some(id) = &s.id {
                key(b, "id");
                push_str(b, id);
            }
            if let Some(x) = s.height_m {
                key(b, "height_m");
                push_f64(b, x);
            }
            if let Some(x) = s.mass_kg {
                key(b, "mass_kg");
                push_f64(b, x);
            }
            if let Some(sex) = s.sex {
                key(b, "sex");
                push_str(b, sex.code());
            }
            if let Some(y) = s.birth_year {
                key(b, "birth_year");
                b.extend_from_slice(y.to_string().as_bytes());
            }
            b.push(b'}');
        }
        b.extend_from_slice(b",\"board\":{\"sensor_spacing_mm\":");
        push_array(b, &h.board.sensor_spacing_mm);
        b.extend_from_slice(b",\"subject_faces\":");
        push_str(b, h.board.subject_faces.code());
        b.push(b'}');
        if let Some(p) = &h.camera.pose_in_board {
            b.extend_from_slice(b",\"camera\":{\"pose_in_board\":{\"rotation\":[");
            for (i, row) in p.rotation.iter().enumerate() {
                if i > 0 {
                    b.push(b',');
                }
                push_array(b, row);
            }
            b.extend_from_slice(b"],\"translation_m\":");
            push_array(b, &p.translation_m);
            b.extend_from_slice(b"}}");
        }
        b.extend_from_slice(b"}\n");
        Ok(())
    }

    /// Writes one record. Refused (nothing written) when a number is not finite, when `t` is
    /// earlier than the previous record of the same source, or a confidence is outside [0, 1].
    pub fn write(&mut self, record: &Record) -> Result<(), RecordingError> {
        self.check_usable()?;
        let source = record.source();
        let what = format!("{} record", source.name());
        let at = At {
            name: &self.name,
            line: self.lines + 1,
            what: &what,
        };
        let t = record.t();
        at.finite("t", t)?;
        let slot = monotonic_index(source);
        if let Some(prev) = slot.and_then(|i| self.last_t[i]) {
            if t < prev {
                return Err(at.err(
                    ErrorKind::TimeWentBackwards,
                    "t",
                    format!(
                        "t {t} is earlier than the previous {} record's t {prev}",
                        source.name()
                    ),
                ));
            }
        }
        let b = &mut self.buf;
        b.clear();
        b.extend_from_slice(b"{\"type\":");
        push_str(b, source.name());
        push_key(b, "t");
        push_f64(b, t);
        match record {
            Record::Board(r) => {
                at.all_finite("kg", &r.kg)?;
                push_key(b, "kg");
                push_array(b, &r.kg);
                if let Some(raw) = r.raw {
                    push_key(b, "raw");
                    let s = format!("[{},{},{},{}]", raw[0], raw[1], raw[2], raw[3]);
                    b.extend_from_slice(s.as_bytes());
                }
                for (key, v) in [
                    ("temp", r.temp),
                    ("battery", r.battery),
                    ("device_t", r.device_t),
                ] {
                    if let Some(x) = v {
                        at.finite(key, x)?;
                        push_key(b, key);
                        push_f64(b, x);
                    }
                }
            }
            Record::Skeleton(r) => {
                b.extend_from_slice(b",\"joints\":{");
                let mut first = true;
                for j in Joint::ALL {
                    if let Some(p) = r.joints[j.index()] {
                        let key = format!("joints.{}", j.name());
                        at.all_finite(&key, &p)?;
                        if !first {
                            b.push(b',');
                        }
                        first = false;
                        push_str(b, j.name());
                        b.push(b':');
                        push_array(b, &p);
                    }
                }
                b.push(b'}');
                if r.confidence.iter().any(Option::is_some) {
                    b.extend_from_slice(b",\"confidence\":{");
                    let mut first = true;
                    for j in Joint::ALL {
                        if let Some(c) = r.confidence[j.index()] {
                            let key = format!("confidence.{}", j.name());
                            if !(0.0..=1.0).contains(&c) {
                                return Err(at.err(
                                    ErrorKind::BadValue,
                                    &key,
                                    format!("field \"{key}\" must be in [0, 1], got {c}"),
                                ));
                            }
                            if !first {
                                b.push(b',');
                            }
                            first = false;
                            push_str(b, j.name());
                            b.push(b':');
                            push_f64(b, c);
                        }
                    }
                    b.push(b'}');
                }
                if let Some(x) = r.device_t {
                    at.finite("device_t", x)?;
                    push_key(b, "device_t");
                    push_f64(b, x);
                }
            }
            Record::Accel(r) => {
                at.all_finite("mps2", &r.mps2)?;
                push_key(b, "mps2");
                push_array(b, &r.mps2);
                if let Some(x) = r.device_t {
                    at.finite("device_t", x)?;
                    push_key(b, "device_t");
                    push_f64(b, x);
                }
            }
            Record::Mark(r) => {
                push_key(b, "label");
                push_str(b, &r.label);
            }
        }
        b.extend_from_slice(b"}\n");
        self.emit()?;
        if let Some(i) = slot {
            self.last_t[i] = Some(t);
        }
        Ok(())
    }

    fn check_usable(&self) -> Result<(), RecordingError> {
        if self.failed || self.sink.is_none() {
            return Err(RecordingError::new(
                ErrorKind::Io,
                &self.name,
                None,
                "the writer failed earlier; nothing more is written".to_string(),
            ));
        }
        Ok(())
    }

    /// Writes the encoded line in `self.buf`.
    fn emit(&mut self) -> Result<(), RecordingError> {
        let line = self.lines + 1;
        let result = match self.sink.as_mut() {
            Some(sink) => sink.writer().write_all(&self.buf),
            None => return self.check_usable(),
        };
        match result {
            Ok(()) => {
                self.lines = line;
                Ok(())
            }
            Err(e) => {
                self.failed = true;
                Err(RecordingError::io(
                    &self.name,
                    Some(line),
                    "write failed",
                    e,
                ))
            }
        }
    }

    /// Pushes everything written so far to the file (for `.zst`, ends the current zstd block),
    /// so that a reader opening the file now gets every record, even if this process dies.
    pub fn flush(&mut self) -> Result<(), RecordingError> {
        self.check_usable()?;
        let result = match self.sink.as_mut() {
            Some(sink) => sink.writer().flush(),
            None => Ok(()),
        };
        result.map_err(|e| {
            self.failed = true;
            RecordingError::io(&self.name, None, "flush failed", e)
        })
    }

    /// Ends the file (for `.zst`, the zstd frame) and flushes it.
    pub fn finish(mut self) -> Result<(), RecordingError> {
        self.check_usable()?;
        let result = match self.sink.take() {
            Some(sink) => finish_sink(sink),
            None => Ok(()),
        };
        result.map_err(|e| RecordingError::io(&self.name, None, "finish failed", e))
    }
}

fn finish_sink(sink: Sink) -> std::io::Result<()> {
    match sink {
        Sink::Plain(mut w) => w.flush(),
        Sink::Zstd(enc) => enc.finish()?.flush(),
    }
}

impl Drop for RecordingWriter {
    fn drop(&mut self) {
        if let Some(sink) = self.sink.take() {
            if !self.failed {
                let _ = finish_sink(sink);
            }
        }
    }
}
