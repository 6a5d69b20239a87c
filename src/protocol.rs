//! The daemon's local-socket protocol, version 1: JSON lines over a Unix domain socket.
//! The wire format lives here alone (like the recording format in `recording`), so the server,
//! the pipeline and `sesc watch` agree by construction. docs/protocol.md has examples.
//!
//! Server → client: one [`ServerMessage`] per line, tagged by `type`. Client → server: one
//! request per line, `{"id": <any JSON>, "cmd": "<name>", ...arguments}`; every request gets a
//! `reply` with the same `id`.

use serde::{Deserialize, Serialize};
use serde_json::Value;

pub use crate::model::Model;
/// The old name of [`Model`], until `server/` and its tests (being reworked concurrently) say
/// `Model`: an alias, not a second type.
pub use crate::model::Model as ModelName;

/// `protocol` field of the hello.
pub const PROTOCOL_NAME: &str = "sesc";
/// Bumped on any incompatible change of the messages below.
pub const PROTOCOL_VERSION: u32 = 1;
/// A client line longer than this closes that connection.
pub const MAX_REQUEST_BYTES: usize = 64 * 1024;

/// What a client can subscribe to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stream {
    /// The centre of mass at 15 Hz.
    Com,
    /// The centre of pressure and board load at 15 Hz.
    Cop,
    /// State changes of the identification state machine.
    State,
    /// Each static posture accepted during calibration.
    Posture,
    /// Calibration progress: how well each segment is identified so far.
    Quality,
    /// Raw samples as they arrive from the sources.
    Raw,
}

impl Stream {
    pub const ALL: [Stream; 6] = [
        Stream::Com,
        Stream::Cop,
        Stream::State,
        Stream::Posture,
        Stream::Quality,
        Stream::Raw,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stream::Com => "com",
            Stream::Cop => "cop",
            Stream::State => "state",
            Stream::Posture => "posture",
            Stream::Quality => "quality",
            Stream::Raw => "raw",
        }
    }

    pub fn from_name(s: &str) -> Option<Stream> {
        Stream::ALL.iter().copied().find(|x| x.name() == s)
    }
}

/// The states of the identification state machine (docs/state-machine.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DaemonState {
    /// Nobody on the board, or no skeleton.
    Idle,
    /// Someone stands on the board and is seen by the camera.
    SubjectPresent,
    /// Collecting static postures.
    Calibrating,
    /// A SESC passed the quality gate and was stored.
    Identified,
    /// Streaming the CoM.
    Tracking,
}

/// How well one parameter is identified so far, for the subject's feedback.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentQuality {
    /// `r2`, …
    pub parameter: String,
    /// `upper arms`, …
    pub segment: String,
    /// Spread of the segment's horizontal direction over the accepted postures (0: never moved,
    /// ~1: moved through large angles).
    pub excitation: f64,
    /// κ of the parameter once an identification is possible (None before).
    pub kappa: Option<f64>,
}

/// Messages from the daemon.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerMessage {
    /// First line on every connection.
    Hello {
        protocol: String,
        version: u32,
        daemon: String,
        streams: Vec<Stream>,
        state: DaemonState,
    },
    /// Stream `com`.
    Com {
        t: f64,
        com_m: [f64; 3],
        com_board_mm: [f64; 2],
        model: Model,
        /// True when the CoM comes from a literature table, not from the subject's SESC.
        literature: bool,
        subject: Option<String>,
    },
    /// Stream `cop`.
    Cop {
        t: f64,
        cop_board_mm: Option<[f64; 2]>,
        load_kg: Option<f64>,
    },
    /// Stream `state`.
    State {
        t: f64,
        state: DaemonState,
        subject: Option<String>,
        model: Option<Model>,
        /// Why, in words (e.g. why a calibration stopped).
        detail: Option<String>,
    },
    /// Stream `posture`: an accepted static posture.
    Posture {
        t: f64,
        index: usize,
        t_start: f64,
        t_end: f64,
        mean_cop_mm: [f64; 2],
        mean_load_kg: f64,
        /// Postures accepted so far and the number aimed at.
        accepted: usize,
        target: usize,
    },
    /// Stream `quality`: calibration progress.
    Quality {
        t: f64,
        accepted: usize,
        target: usize,
        condition_number: Option<f64>,
        segments: Vec<SegmentQuality>,
        /// What the subject should do next ("move your forearms: reach forward").
        suggestion: Option<String>,
    },
    /// Stream `raw`: one source sample, as it would be recorded.
    Raw {
        source: String,
        t: f64,
        sample: Value,
    },
    /// The answer to a request.
    Reply {
        id: Value,
        ok: bool,
        #[serde(skip_serializing_if = "Option::is_none")]
        result: Option<Value>,
        #[serde(skip_serializing_if = "Option::is_none")]
        error: Option<ProtocolError>,
    },
    /// This client's queue overflowed: `count` older messages were dropped.
    Dropped { count: u64 },
    /// The connection is being closed by the daemon (bad line, shutdown).
    Bye { reason: String },
}

impl ServerMessage {
    /// The stream a message belongs to (None: sent to one client, not broadcast).
    pub fn stream(&self) -> Option<Stream> {
        match self {
            ServerMessage::Com { .. } => Some(Stream::Com),
            ServerMessage::Cop { .. } => Some(Stream::Cop),
            ServerMessage::State { .. } => Some(Stream::State),
            ServerMessage::Posture { .. } => Some(Stream::Posture),
            ServerMessage::Quality { .. } => Some(Stream::Quality),
            ServerMessage::Raw { .. } => Some(Stream::Raw),
            _ => None,
        }
    }

    /// One JSON line, without the newline.
    pub fn to_line(&self) -> String {
        serde_json::to_string(self).expect("server messages always serialise")
    }
}

/// An error reply's body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProtocolError {
    /// `bad_request`, `unknown_command`, `bad_argument`, `wrong_state`, `internal`; from the
    /// server itself also `busy` (the pipeline's command queue is full) and `timeout` (no answer
    /// in time). docs/protocol.md lists them.
    pub code: String,
    pub message: String,
}

impl ProtocolError {
    pub fn new(code: &str, message: impl Into<String>) -> ProtocolError {
        ProtocolError {
            code: code.to_string(),
            message: message.into(),
        }
    }
}

/// A command for the pipeline (subscriptions are the server's own business).
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// The daemon's state, subject, model and counters.
    Status,
    StartCalibration,
    CancelCalibration,
    RestartCalibration,
    /// Choose whose profile to track with (and calibrate).
    SelectSubject {
        subject: String,
    },
    SetModel {
        model: Model,
    },
    StartRecording,
    StopRecording,
    /// Zero the Balance Board from a 2 s average of the empty board.
    Tare,
}

/// A parsed client request.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    Subscribe(Vec<Stream>),
    Unsubscribe(Vec<Stream>),
    Command(Command),
}

/// Parses one client line into its id and request. The id (Null when missing or unreadable) is
/// returned with the error too, so the error reply can carry it.
pub fn parse_request(line: &str) -> (Value, Result<Request, ProtocolError>) {
    let value: Value = match serde_json::from_str(line) {
        Ok(v) => v,
        Err(e) => {
            return (
                Value::Null,
                Err(ProtocolError::new("bad_request", format!("not JSON: {e}"))),
            )
        }
    };
    let Some(obj) = value.as_object() else {
        return (
            Value::Null,
            Err(ProtocolError::new(
                "bad_request",
                "a request is a JSON object",
            )),
        );
    };
    let id = obj.get("id").cloned().unwrap_or(Value::Null);
    let Some(cmd) = obj.get("cmd").and_then(Value::as_str) else {
        return (
            id,
            Err(ProtocolError::new(
                "bad_request",
                "field \"cmd\" (a string) is missing",
            )),
        );
    };
    let string_arg = |key: &str| -> Result<String, ProtocolError> {
        obj.get(key)
            .and_then(Value::as_str)
            .map(str::to_string)
            .ok_or_else(|| {
                ProtocolError::new(
                    "bad_argument",
                    format!("{cmd}: field \"{key}\" (a string) is missing"),
                )
            })
    };
    let streams = || -> Result<Vec<Stream>, ProtocolError> {
        let Some(list) = obj.get("streams").and_then(Value::as_array) else {
            return Err(ProtocolError::new(
                "bad_argument",
                format!("{cmd}: field \"streams\" (an array) is missing"),
            ));
        };
        list.iter()
            .map(|s| {
                s.as_str().and_then(Stream::from_name).ok_or_else(|| {
                    ProtocolError::new(
                        "bad_argument",
                        format!("{cmd}: unknown stream {s}; streams are com, cop, state, posture, quality, raw"),
                    )
                })
            })
            .collect()
    };
    let request = match cmd {
        "subscribe" => streams().map(Request::Subscribe),
        "unsubscribe" => streams().map(Request::Unsubscribe),
        "status" => Ok(Request::Command(Command::Status)),
        "start_calibration" => Ok(Request::Command(Command::StartCalibration)),
        "cancel_calibration" => Ok(Request::Command(Command::CancelCalibration)),
        "restart_calibration" => Ok(Request::Command(Command::RestartCalibration)),
        "start_recording" => Ok(Request::Command(Command::StartRecording)),
        "stop_recording" => Ok(Request::Command(Command::StopRecording)),
        "tare" => Ok(Request::Command(Command::Tare)),
        "select_subject" => string_arg("subject").and_then(|s| {
            if s.is_empty() || s.len() > 128 {
                Err(ProtocolError::new(
                    "bad_argument",
                    "select_subject: \"subject\" must be 1 to 128 characters",
                ))
            } else {
                Ok(Request::Command(Command::SelectSubject { subject: s }))
            }
        }),
        "set_model" => string_arg("model").and_then(|m| {
            // The daemon chooses a table's version for the subject's sex: clients name tables.
            let model = Model::from_name(&m)
                .filter(|m| m.is_generic())
                .ok_or_else(|| {
                    let models: Vec<&str> = Model::all()
                        .filter(|m| m.is_generic())
                        .map(Model::name)
                        .collect();
                    ProtocolError::new(
                        "bad_argument",
                        format!(
                            "set_model: unknown model \"{m}\"; models are {}",
                            models.join(", ")
                        ),
                    )
                })?;
            Ok(Request::Command(Command::SetModel { model }))
        }),
        other => Err(ProtocolError::new(
            "unknown_command",
            format!("unknown command \"{other}\""),
        )),
    };
    (id, request)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_parse_and_errors_keep_the_id() {
        let (id, r) = parse_request(r#"{"id":3,"cmd":"subscribe","streams":["com","state"]}"#);
        assert_eq!(id, Value::from(3));
        assert_eq!(r, Ok(Request::Subscribe(vec![Stream::Com, Stream::State])));
        let (id, r) = parse_request(r#"{"id":"a","cmd":"fly"}"#);
        assert_eq!(id, Value::from("a"));
        assert_eq!(r.unwrap_err().code, "unknown_command");
        let (_, r) = parse_request(r#"{"id":4,"cmd":"set_model","model":"magic"}"#);
        assert_eq!(r.unwrap_err().code, "bad_argument");
        let (id, r) = parse_request("not json");
        assert_eq!(id, Value::Null);
        assert_eq!(r.unwrap_err().code, "bad_request");
        let (_, r) = parse_request(r#"{"id":5,"cmd":"select_subject","subject":"p017"}"#);
        assert_eq!(
            r,
            Ok(Request::Command(Command::SelectSubject {
                subject: "p017".to_string()
            }))
        );
    }

    #[test]
    fn messages_are_tagged_lines() {
        let m = ServerMessage::Cop {
            t: 1.5,
            cop_board_mm: None,
            load_kg: Some(70.0),
        };
        assert_eq!(
            m.to_line(),
            r#"{"type":"cop","t":1.5,"cop_board_mm":null,"load_kg":70.0}"#
        );
        assert_eq!(m.stream(), Some(Stream::Cop));
        let back: ServerMessage = serde_json::from_str(&m.to_line()).unwrap();
        assert_eq!(back, m);
    }
}
