//! The daemon's local-socket protocol, version 1: JSON lines over a Unix domain socket.
//! The wire format lives here alone (like the recording format in `recording`), so the server,
//! the pipeline and `sesc watch` agree by construction. docs/protocol.md has examples.
//!
//! Server → client: one [`ServerMessage`] per line, tagged by `type`. Client → server: one
//! request per line, `{"id": <any JSON>, "cmd": "<name>", ...arguments}`; every request gets a
//! `reply` with the same `id`.

use serde::{Deserialize, Serialize};
use serde_json::Value;

pub use crate::assessment::{
    AssessmentResult, Audience, Condition as AssessmentCondition, Cue, Kind as AssessmentKind,
    Options as AssessmentOptions, Phase as AssessmentPhase,
};
pub use crate::model::Model;

/// What an `assessment` message reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AssessmentEvent {
    Prompt,
    Phase,
    Finished,
    Cancelled,
    /// After `finished`: the store has written the result, `id` is its row.
    Stored,
    /// After `finished`: the store could not write the result, `text` says why.
    NotStored,
}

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
    /// A guided assessment's prompts, phases and result (docs/assessments.md).
    Assessment,
}

impl Stream {
    pub const ALL: [Stream; 7] = [
        Stream::Com,
        Stream::Cop,
        Stream::State,
        Stream::Posture,
        Stream::Quality,
        Stream::Raw,
        Stream::Assessment,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stream::Com => "com",
            Stream::Cop => "cop",
            Stream::State => "state",
            Stream::Posture => "posture",
            Stream::Quality => "quality",
            Stream::Raw => "raw",
            Stream::Assessment => "assessment",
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
    /// κ of the parameter once an identification is possible (None before): of the fit the
    /// gate tests (with `map-robust`, the prior fit's, where κ is not the flag; see
    /// `sd_ratio_to_prior`).
    pub kappa: Option<f64>,
    /// The fit with a prior (`map-robust`): the parameter's posterior std at the fit's posture
    /// misfit, m (absent with the paper's estimator and from daemons before it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub posterior_sd_m: Option<f64>,
    /// The prior's std, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior_sd_m: Option<f64>,
    /// Posterior std / prior std: 1 while the postures have taught nothing about it; the gate
    /// wants every body parameter at most `identification.prior_max_sd_ratio`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sd_ratio_to_prior: Option<f64>,
}

/// A static posture's mean pose in the board frame: the SESC's own quantities (docs/body.md),
/// not joint positions; a thumbnail draws the limbs along these directions with nominal
/// lengths.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PostureFigure {
    /// `d1`, the hip centre, metres.
    pub hip_centre_m: [f64; 3],
    /// `A1`'s columns: the trunk's right, anterior and upward (along the trunk) unit axes.
    pub torso_axes: [[f64; 3]; 3],
    /// Unit directions, proximal to distal: upper arm L, R, forearm L, R, thigh L, R, shank L,
    /// R (`body::Limb::ALL`'s order).
    pub limb_directions: [[f64; 3]; 8],
}

/// What a connection may do (its `hello` says which it has; `auth` may raise it).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Status and streams.
    #[default]
    ReadOnly,
    /// Also the commands that change the daemon's state.
    Control,
}

impl Role {
    pub fn name(self) -> &'static str {
        match self {
            Role::ReadOnly => "read_only",
            Role::Control => "control",
        }
    }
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
        /// The connection's role on connecting (`read_only` from a daemon before this field).
        #[serde(default)]
        role: Role,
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
        /// The standard deviation of `com_board_mm` per axis, mm: only with a profile that
        /// stores the parameters' covariance (absent from older daemons and profiles).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        com_sd_mm: Option<[f64; 2]>,
        /// True when a hand was absent and its forearm inferred along the upper arm
        /// (`BodyPose::from_joints_inferring_hands`); `com_sd_mm` then includes the inference's
        /// share. Absent (false) otherwise and from older daemons.
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        inferred: bool,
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
        /// With the stop rule (`map-robust`): the calibration may end from this many postures
        /// on, as soon as the fit is good; `target` is then not a number the subject must
        /// reach. Absent with the paper's gate and from daemons before it.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        min_postures: Option<usize>,
        /// The posture's mean pose (what the store keeps of it), for a thumbnail. Absent from
        /// daemons before it.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pose: Option<Box<PostureFigure>>,
    },
    /// Stream `quality`: calibration progress.
    Quality {
        t: f64,
        accepted: usize,
        target: usize,
        /// As in `posture`: where the stop rule starts to decide.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        min_postures: Option<usize>,
        condition_number: Option<f64>,
        segments: Vec<SegmentQuality>,
        /// What the subject should do next ("raise both arms forward").
        suggestion: Option<String>,
        /// The rms CoM error the fit so far predicts on postures it has not seen, mm
        /// (`map-robust`; absent before a fit and from daemons before it).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        predicted_rmse_mm: Option<f64>,
        /// Where the rmse a validation of 40 postures would measure lies with 90 % probability,
        /// mm (the quality report's range; absent with the prediction and from daemons before
        /// it).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        predicted_rmse_range_mm: Option<[f64; 2]>,
        /// The parameters' uncertainty's share of that prediction, mm: what more postures can
        /// still remove.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        parameter_rmse_mm: Option<f64>,
        /// The stop rule holds: the calibration is complete (the gate passes).
        #[serde(default)]
        complete: bool,
    },
    /// Stream `raw`: one source sample, as it would be recorded.
    Raw {
        source: String,
        t: f64,
        sample: Value,
    },
    /// Stream `assessment`: what a guided assessment says and where it stands. `event` is
    /// `prompt` (with `audience`, `text`, `cue`), `phase` (with `phase`, `remaining_s`),
    /// `finished` (with `result`), then `stored` (with `id`, the store's row, once the store
    /// thread has written it) or `not_stored` (with `text`, why), or `cancelled` (with `text`,
    /// the reason).
    Assessment {
        t: f64,
        event: AssessmentEvent,
        kind: AssessmentKind,
        subject: String,
        /// 0-based trial, of `trials`.
        trial: usize,
        trials: usize,
        condition: Option<AssessmentCondition>,
        #[serde(skip_serializing_if = "Option::is_none")]
        phase: Option<AssessmentPhase>,
        #[serde(skip_serializing_if = "Option::is_none")]
        remaining_s: Option<f64>,
        #[serde(skip_serializing_if = "Option::is_none")]
        audience: Option<Audience>,
        #[serde(skip_serializing_if = "Option::is_none")]
        text: Option<String>,
        #[serde(skip_serializing_if = "Option::is_none")]
        cue: Option<Cue>,
        #[serde(skip_serializing_if = "Option::is_none")]
        result: Option<Box<AssessmentResult>>,
        /// The stored row (`stored`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        id: Option<i64>,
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
            ServerMessage::Assessment { .. } => Some(Stream::Assessment),
            _ => None,
        }
    }

    /// One JSON line, without the newline.
    pub fn to_line(&self) -> String {
        serde_json::to_string(self).expect("server messages always serialise")
    }
}

/// Calibration progress in words (a `posture` or `quality` message's counts), as `sesc watch`
/// shows it and the daemon logs it: against the target with the paper's gate; with the stop
/// rule, the floor it decides from and the error it predicts so far, with its 90 % range.
pub fn posture_progress(
    accepted: usize,
    target: usize,
    min_postures: Option<usize>,
    predicted_rmse_mm: Option<f64>,
    predicted_range_mm: Option<[f64; 2]>,
    complete: bool,
) -> String {
    let noun = if accepted == 1 { "posture" } else { "postures" };
    match min_postures {
        None => format!("{accepted}/{target} {noun}"),
        Some(min) => {
            let range = predicted_range_mm.map_or(String::new(), |[lo, hi]| {
                format!(" (90 %: {lo:.1}–{hi:.1})")
            });
            let predicted = predicted_rmse_mm
                .map_or(String::new(), |p| format!(", predicted {p:.1} mm{range}"));
            if complete {
                format!("{accepted} {noun} (the fit is good{predicted})")
            } else if accepted < min {
                format!("{accepted} {noun} (at least {min}{predicted})")
            } else {
                format!("{accepted} {noun} (more until the fit is good{predicted})")
            }
        }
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

/// A command for the pipeline (subscriptions are the server's own business). On the wire:
/// `{"id": …, "cmd": "<name>", …arguments}`; the names are the variants' in snake case, and
/// [`CommandName`] lists them with their arguments.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "snake_case")]
pub enum Command {
    /// The daemon's state, subject, model and counters.
    Status,
    StartCalibration,
    CancelCalibration,
    RestartCalibration,
    /// Choose whose profile to track with (and calibrate).
    SelectSubject {
        subject: crate::subject_id::SubjectId,
    },
    SetModel {
        model: Model,
    },
    StartRecording,
    StopRecording,
    /// Zero the Balance Board from a 2 s average of the empty board.
    Tare,
    /// Add a subject to the store (refused when the id exists). Height and mass are what the
    /// literature tables scale by, sex chooses de Leva's table; each optional, each checked
    /// against [`SUBJECT_HEIGHT_RANGE_M`] / [`SUBJECT_MASS_RANGE_KG`].
    CreateSubject {
        subject: crate::subject_id::SubjectId,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        height_m: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        mass_kg: Option<f64>,
        /// `f` or `m`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        sex: Option<String>,
    },
    /// Delete a subject and everything stored about them: identifications, sessions,
    /// calibrations and the recordings those name (health data: nothing is kept). Refused for
    /// the subject the daemon has selected.
    DeleteSubject {
        subject: crate::subject_id::SubjectId,
    },
    /// The subject's stored identifications, oldest first, the one in use marked.
    Identifications {
        subject: crate::subject_id::SubjectId,
    },
    /// Start a guided assessment of the subject on the board.
    AssessStart {
        kind: AssessmentKind,
        #[serde(default)]
        options: AssessmentOptions,
    },
    /// The therapist confirms the next condition (e.g. the foam is in place).
    AssessConfirm,
    /// Stop the running assessment, keep no result.
    AssessCancel,
    /// The running assessment's progress (null when none runs).
    AssessStatus,
}

/// Heights a subject may be given: beyond them a typing slip is far likelier than a person.
pub const SUBJECT_HEIGHT_RANGE_M: std::ops::RangeInclusive<f64> = 0.5..=2.5;
/// Masses a subject may be given (the Balance Board's own limit is 150 kg).
pub const SUBJECT_MASS_RANGE_KG: std::ops::RangeInclusive<f64> = 10.0..=300.0;

/// Every request's name, without its arguments: the one table of names (`sesc ctl` offers these,
/// the server tells an unknown command from a bad argument with it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CommandName {
    Subscribe,
    Unsubscribe,
    Auth,
    Status,
    StartCalibration,
    CancelCalibration,
    RestartCalibration,
    SelectSubject,
    SetModel,
    StartRecording,
    StopRecording,
    Tare,
    CreateSubject,
    DeleteSubject,
    Identifications,
    AssessStart,
    AssessConfirm,
    AssessCancel,
    AssessStatus,
}

/// What a request takes besides its name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Argument {
    None,
    /// `"streams": [<stream>, …]`.
    Streams,
    /// A string under this key.
    Text(&'static str),
}

impl CommandName {
    pub const ALL: [CommandName; 19] = [
        CommandName::Subscribe,
        CommandName::Unsubscribe,
        CommandName::Auth,
        CommandName::Status,
        CommandName::StartCalibration,
        CommandName::CancelCalibration,
        CommandName::RestartCalibration,
        CommandName::SelectSubject,
        CommandName::SetModel,
        CommandName::StartRecording,
        CommandName::StopRecording,
        CommandName::Tare,
        CommandName::CreateSubject,
        CommandName::DeleteSubject,
        CommandName::Identifications,
        CommandName::AssessStart,
        CommandName::AssessConfirm,
        CommandName::AssessCancel,
        CommandName::AssessStatus,
    ];

    /// The wire name (`start_calibration`).
    pub fn name(self) -> &'static str {
        match self {
            CommandName::Subscribe => "subscribe",
            CommandName::Unsubscribe => "unsubscribe",
            CommandName::Auth => "auth",
            CommandName::Status => "status",
            CommandName::StartCalibration => "start_calibration",
            CommandName::CancelCalibration => "cancel_calibration",
            CommandName::RestartCalibration => "restart_calibration",
            CommandName::SelectSubject => "select_subject",
            CommandName::SetModel => "set_model",
            CommandName::StartRecording => "start_recording",
            CommandName::StopRecording => "stop_recording",
            CommandName::Tare => "tare",
            CommandName::CreateSubject => "create_subject",
            CommandName::DeleteSubject => "delete_subject",
            CommandName::Identifications => "identifications",
            CommandName::AssessStart => "assess_start",
            CommandName::AssessConfirm => "assess_confirm",
            CommandName::AssessCancel => "assess_cancel",
            CommandName::AssessStatus => "assess_status",
        }
    }

    pub fn from_name(s: &str) -> Option<CommandName> {
        CommandName::ALL.iter().copied().find(|c| c.name() == s)
    }

    /// Whether the request changes the daemon's state: only `control` connections may send it.
    pub fn changes_state(self) -> bool {
        match self {
            CommandName::Subscribe
            | CommandName::Unsubscribe
            | CommandName::Auth
            | CommandName::Status
            | CommandName::Identifications
            | CommandName::AssessStatus => false,
            CommandName::StartCalibration
            | CommandName::CancelCalibration
            | CommandName::RestartCalibration
            | CommandName::SelectSubject
            | CommandName::SetModel
            | CommandName::StartRecording
            | CommandName::StopRecording
            | CommandName::Tare
            | CommandName::CreateSubject
            | CommandName::DeleteSubject
            | CommandName::AssessStart
            | CommandName::AssessConfirm
            | CommandName::AssessCancel => true,
        }
    }

    pub fn argument(self) -> Argument {
        match self {
            CommandName::Subscribe | CommandName::Unsubscribe => Argument::Streams,
            CommandName::Auth => Argument::Text("token"),
            CommandName::SelectSubject
            | CommandName::CreateSubject
            | CommandName::DeleteSubject
            | CommandName::Identifications => Argument::Text("subject"),
            CommandName::SetModel => Argument::Text("model"),
            CommandName::AssessStart => Argument::Text("kind"),
            CommandName::Status
            | CommandName::StartCalibration
            | CommandName::CancelCalibration
            | CommandName::RestartCalibration
            | CommandName::StartRecording
            | CommandName::StopRecording
            | CommandName::Tare
            | CommandName::AssessConfirm
            | CommandName::AssessCancel
            | CommandName::AssessStatus => Argument::None,
        }
    }

    /// One line of help for `sesc ctl`.
    pub fn help(self) -> &'static str {
        match self {
            CommandName::Subscribe => "STREAMS: the streams to add",
            CommandName::Unsubscribe => "STREAMS: the streams to remove",
            CommandName::Auth => "ARG: the control token (server.token_file)",
            CommandName::Status => "the daemon's state, subject, model and counters",
            CommandName::StartCalibration => "start collecting static postures",
            CommandName::CancelCalibration => "stop the calibration, keep no result",
            CommandName::RestartCalibration => "start the calibration over",
            CommandName::SelectSubject => "ARG: the subject's id",
            CommandName::SetModel => "ARG: sesc, winter or deleva",
            CommandName::StartRecording => "record until stop_recording",
            CommandName::StopRecording => "close the recording started on demand",
            CommandName::Tare => "zero the Balance Board (it must be empty for 2 s)",
            CommandName::CreateSubject => {
                "ARG: the new subject's id (--height-m, --mass-kg, --sex: optional)"
            }
            CommandName::DeleteSubject => {
                "ARG: the subject's id; deletes their profiles, sessions and recordings"
            }
            CommandName::Identifications => "ARG: the subject's id: their stored identifications",
            CommandName::AssessStart => {
                "ARG: quiet_standing, mctsib, limits_of_stability or weight_bearing"
            }
            CommandName::AssessConfirm => "the therapist confirms the next condition",
            CommandName::AssessCancel => "stop the running assessment, keep no result",
            CommandName::AssessStatus => "the running assessment's progress",
        }
    }
}

impl Command {
    /// The command's name.
    pub fn name(&self) -> CommandName {
        match self {
            Command::Status => CommandName::Status,
            Command::StartCalibration => CommandName::StartCalibration,
            Command::CancelCalibration => CommandName::CancelCalibration,
            Command::RestartCalibration => CommandName::RestartCalibration,
            Command::SelectSubject { .. } => CommandName::SelectSubject,
            Command::SetModel { .. } => CommandName::SetModel,
            Command::StartRecording => CommandName::StartRecording,
            Command::StopRecording => CommandName::StopRecording,
            Command::Tare => CommandName::Tare,
            Command::CreateSubject { .. } => CommandName::CreateSubject,
            Command::DeleteSubject { .. } => CommandName::DeleteSubject,
            Command::Identifications { .. } => CommandName::Identifications,
            Command::AssessStart { .. } => CommandName::AssessStart,
            Command::AssessConfirm => CommandName::AssessConfirm,
            Command::AssessCancel => CommandName::AssessCancel,
            Command::AssessStatus => CommandName::AssessStatus,
        }
    }
}

/// A client request (without its id): what the server parses and what `sesc ctl`, `sesc watch`
/// and the dashboard send.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "snake_case")]
pub enum Request {
    Subscribe {
        streams: Vec<Stream>,
    },
    Unsubscribe {
        streams: Vec<Stream>,
    },
    /// Present the control token (docs/protocol.md, Roles).
    Auth {
        token: String,
    },
    /// Everything else goes to the pipeline.
    #[serde(untagged)]
    Command(Command),
}

/// A request line: `{"id": …, "cmd": …, …}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RequestLine {
    pub id: Value,
    #[serde(flatten)]
    pub request: Request,
}

impl RequestLine {
    /// One JSON line, without the newline.
    pub fn to_line(&self) -> String {
        serde_json::to_string(self).expect("requests always serialise")
    }
}

/// The models a client may name in `set_model`: the generic ones (the daemon picks a table's
/// version for the subject's sex).
fn settable_models() -> Vec<Model> {
    Model::all().filter(|m| m.is_generic()).collect()
}

fn names<T: Copy>(all: &[T], name: impl Fn(T) -> &'static str) -> String {
    all.iter().map(|x| name(*x)).collect::<Vec<_>>().join(", ")
}

/// Why the object of a known command does not deserialise, in the client's terms.
fn argument_error(name: CommandName, obj: &serde_json::Map<String, Value>) -> ProtocolError {
    let cmd = name.name();
    let bad = |m: String| ProtocolError::new("bad_argument", m);
    if name == CommandName::AssessStart {
        return match obj.get("kind").and_then(Value::as_str) {
            None => bad(format!("{cmd}: field \"kind\" (a string) is missing")),
            Some(k) if AssessmentKind::from_name(k).is_none() => bad(format!(
                "{cmd}: unknown kind \"{k}\"; kinds are {}",
                names(&AssessmentKind::ALL, AssessmentKind::name)
            )),
            Some(_) => match obj
                .get("options")
                .map(|o| serde_json::from_value::<AssessmentOptions>(o.clone()))
            {
                Some(Err(e)) => bad(format!("{cmd}: options: {e}")),
                _ => bad(format!("{cmd}: arguments not understood")),
            },
        };
    }
    match name.argument() {
        Argument::Streams => match obj.get("streams").and_then(Value::as_array) {
            None => bad(format!("{cmd}: field \"streams\" (an array) is missing")),
            Some(list) => {
                let unknown = list
                    .iter()
                    .find(|s| s.as_str().and_then(Stream::from_name).is_none())
                    .unwrap_or(&Value::Null);
                bad(format!(
                    "{cmd}: unknown stream {unknown}; streams are {}",
                    names(&Stream::ALL, Stream::name)
                ))
            }
        },
        Argument::Text(_) if name == CommandName::CreateSubject => create_subject_error(obj)
            .unwrap_or_else(|| bad(format!("{cmd}: arguments not understood"))),
        Argument::Text(key) => match obj.get(key).and_then(Value::as_str) {
            None => bad(format!("{cmd}: field \"{key}\" (a string) is missing")),
            Some(v) if name == CommandName::SetModel => bad(format!(
                "set_model: unknown model \"{v}\"; models are {}",
                names(&settable_models(), Model::name)
            )),
            Some(v)
                if matches!(
                    name,
                    CommandName::SelectSubject
                        | CommandName::CreateSubject
                        | CommandName::DeleteSubject
                        | CommandName::Identifications
                ) =>
            {
                match crate::subject_id::SubjectId::parse(v) {
                    Err(e) => bad(format!("{cmd}: {e}")),
                    Ok(_) => bad(format!("{cmd}: arguments not understood")),
                }
            }
            Some(v) => bad(format!("{cmd}: bad \"{key}\" {v:?}")),
        },
        Argument::None => bad(format!("{cmd}: arguments not understood")),
    }
}

/// Why `create_subject`'s fields do not deserialise, naming the first bad field.
fn create_subject_error(obj: &serde_json::Map<String, Value>) -> Option<ProtocolError> {
    let bad = |m: String| {
        Some(ProtocolError::new(
            "bad_argument",
            format!("create_subject: {m}"),
        ))
    };
    match obj.get("subject") {
        Some(Value::String(v)) => {
            if let Err(e) = crate::subject_id::SubjectId::parse(v) {
                return bad(e.to_string());
            }
        }
        Some(other) => return bad(format!("field \"subject\" must be a string, not {other}")),
        None => return bad("field \"subject\" (a string) is missing".into()),
    }
    for key in ["height_m", "mass_kg"] {
        match obj.get(key) {
            None | Some(Value::Null) | Some(Value::Number(_)) => {}
            Some(other) => return bad(format!("field \"{key}\" must be a number, not {other}")),
        }
    }
    match obj.get("sex") {
        None | Some(Value::Null) | Some(Value::String(_)) => {}
        Some(other) => return bad(format!("field \"sex\" must be \"f\" or \"m\", not {other}")),
    }
    let known = ["cmd", "subject", "height_m", "mass_kg", "sex"];
    if let Some(k) = obj.keys().find(|k| !known.contains(&k.as_str())) {
        return bad(format!(
            "unknown field \"{k}\"; the fields are subject, height_m, mass_kg, sex"
        ));
    }
    None
}

/// The first of a new subject's body fields out of range, as an error naming it.
fn check_subject_body(
    height_m: Option<f64>,
    mass_kg: Option<f64>,
    sex: Option<&str>,
) -> Result<(), ProtocolError> {
    let out_of = |key: &str, v: f64, r: &std::ops::RangeInclusive<f64>, unit: &str| {
        ProtocolError::new(
            "bad_argument",
            format!(
                "create_subject: field \"{key}\" is {v} {unit}, outside {}–{} {unit}",
                r.start(),
                r.end()
            ),
        )
    };
    if let Some(h) = height_m {
        if !SUBJECT_HEIGHT_RANGE_M.contains(&h) {
            return Err(out_of("height_m", h, &SUBJECT_HEIGHT_RANGE_M, "m"));
        }
    }
    if let Some(m) = mass_kg {
        if !SUBJECT_MASS_RANGE_KG.contains(&m) {
            return Err(out_of("mass_kg", m, &SUBJECT_MASS_RANGE_KG, "kg"));
        }
    }
    if let Some(s) = sex {
        if s != "f" && s != "m" {
            return Err(ProtocolError::new(
                "bad_argument",
                format!("create_subject: field \"sex\" is {s:?}; it is \"f\" or \"m\""),
            ));
        }
    }
    Ok(())
}

impl Request {
    /// Checks what serde cannot: a model a client may set (a subject id is checked as it is
    /// deserialised: [`SubjectId`](crate::subject_id::SubjectId)).
    fn validate(self) -> Result<Request, ProtocolError> {
        match &self {
            Request::Command(Command::SetModel { model }) if !model.is_generic() => {
                Err(ProtocolError::new(
                    "bad_argument",
                    format!(
                        "set_model: unknown model \"{}\"; models are {}",
                        model.name(),
                        names(&settable_models(), Model::name)
                    ),
                ))
            }
            Request::Command(Command::CreateSubject {
                height_m,
                mass_kg,
                sex,
                ..
            }) => check_subject_body(*height_m, *mass_kg, sex.as_deref()).map(|()| self),
            _ => Ok(self),
        }
    }

    /// A request from a command name and its argument, as `sesc ctl` takes them (the same
    /// checks and error replies as the server's).
    pub fn from_parts(name: CommandName, arg: Option<&str>) -> Result<Request, ProtocolError> {
        let mut obj = serde_json::Map::new();
        obj.insert("cmd".into(), Value::from(name.name()));
        match (name.argument(), arg) {
            (Argument::None, None) => {}
            (Argument::Text(key), Some(v)) => {
                obj.insert(key.into(), Value::from(v));
            }
            (Argument::Streams, Some(v)) => {
                let list: Vec<Value> = v.split(',').map(|s| Value::from(s.trim())).collect();
                obj.insert("streams".into(), Value::from(list));
            }
            (Argument::None, Some(v)) => {
                return Err(ProtocolError::new(
                    "bad_argument",
                    format!("{} takes no argument (got \"{v}\")", name.name()),
                ))
            }
            (Argument::Text(key), None) => {
                return Err(ProtocolError::new(
                    "bad_argument",
                    format!("{} needs an argument ({key})", name.name()),
                ))
            }
            (Argument::Streams, None) => {
                return Err(ProtocolError::new(
                    "bad_argument",
                    format!("{} needs an argument (streams)", name.name()),
                ))
            }
        }
        Request::from_object(name, obj)
    }

    fn from_object(
        name: CommandName,
        obj: serde_json::Map<String, Value>,
    ) -> Result<Request, ProtocolError> {
        // serde ignores unknown fields: a misspelt "height" must not create a subject without
        // their height.
        if name == CommandName::CreateSubject {
            if let Some(e) = create_subject_error(&obj) {
                return Err(e);
            }
        }
        match serde_json::from_value::<Request>(Value::Object(obj.clone())) {
            Ok(r) => r.validate(),
            Err(_) => Err(argument_error(name, &obj)),
        }
    }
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
    let Value::Object(mut obj) = value else {
        return (
            Value::Null,
            Err(ProtocolError::new(
                "bad_request",
                "a request is a JSON object",
            )),
        );
    };
    let id = obj.remove("id").unwrap_or(Value::Null);
    let Some(cmd) = obj.get("cmd").and_then(Value::as_str) else {
        return (
            id,
            Err(ProtocolError::new(
                "bad_request",
                "field \"cmd\" (a string) is missing",
            )),
        );
    };
    let Some(name) = CommandName::from_name(cmd) else {
        let e = ProtocolError::new("unknown_command", format!("unknown command \"{cmd}\""));
        return (id, Err(e));
    };
    (id, Request::from_object(name, obj))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn progress_names_the_floor_with_the_stop_rule_and_the_target_without() {
        assert_eq!(
            posture_progress(3, 40, None, None, None, false),
            "3/40 postures"
        );
        assert_eq!(
            posture_progress(1, 40, Some(12), None, None, false),
            "1 posture (at least 12)"
        );
        assert_eq!(
            posture_progress(14, 40, Some(12), Some(16.04), None, false),
            "14 postures (more until the fit is good, predicted 16.0 mm)"
        );
        assert_eq!(
            posture_progress(12, 40, Some(12), Some(6.6), Some([3.71, 10.26]), true),
            "12 postures (the fit is good, predicted 6.6 mm (90 %: 3.7–10.3))"
        );
    }

    #[test]
    fn requests_parse_and_errors_keep_the_id() {
        let (id, r) = parse_request(r#"{"id":3,"cmd":"subscribe","streams":["com","state"]}"#);
        assert_eq!(id, Value::from(3));
        assert_eq!(
            r,
            Ok(Request::Subscribe {
                streams: vec![Stream::Com, Stream::State]
            })
        );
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
                subject: crate::subject_id::SubjectId::parse("p017").unwrap()
            }))
        );
    }

    #[test]
    fn every_name_round_trips_and_requests_serialise_as_they_parse() {
        for name in CommandName::ALL {
            let arg = match name.argument() {
                Argument::None => None,
                Argument::Streams => Some("com,raw"),
                Argument::Text("model") => Some("winter"),
                Argument::Text("kind") => Some("mctsib"),
                Argument::Text(_) => Some("p017"),
            };
            let r = Request::from_parts(name, arg).unwrap();
            let line = RequestLine {
                id: Value::from(9),
                request: r.clone(),
            }
            .to_line();
            assert_eq!(
                parse_request(&line),
                (Value::from(9), Ok(r.clone())),
                "{line}"
            );
            assert!(
                line.contains(&format!("\"cmd\":\"{}\"", name.name())),
                "{line}"
            );
            if let Request::Command(c) = r {
                assert_eq!(c.name(), name);
            }
            let json_name = serde_json::to_value(name).unwrap();
            assert_eq!(json_name, Value::from(name.name()));
        }
        let (_, r) = parse_request(r#"{"id":1,"cmd":"subscribe","streams":["com","video"]}"#);
        assert_eq!(
            r.unwrap_err().message,
            "subscribe: unknown stream \"video\"; streams are com, cop, state, posture, quality, raw, \
             assessment"
        );
        let (_, r) = parse_request(r#"{"id":1,"cmd":"set_model","model":"magic"}"#);
        assert_eq!(
            r.unwrap_err().message,
            "set_model: unknown model \"magic\"; models are sesc, winter, deleva"
        );
        let (_, r) = parse_request(r#"{"id":1,"cmd":"select_subject"}"#);
        assert_eq!(
            r.unwrap_err().message,
            "select_subject: field \"subject\" (a string) is missing"
        );
        let (_, r) = parse_request(r#"{"id":1,"cmd":"select_subject","subject":""}"#);
        assert_eq!(
            r.unwrap_err().message,
            "select_subject: a subject id must not be empty"
        );
        // ids that would forge log lines or name other files are refused, saying where
        let (_, r) =
            parse_request(r#"{"id":1,"cmd":"select_subject","subject":"p01\nINFO sesc: forged"}"#);
        assert_eq!(
            r.unwrap_err().message,
            "select_subject: subject id \"p01\\nINFO sesc: forged\": character 4 is '\\n' \
             (U+000A); allowed are ASCII letters, digits, '-', '_' and '.'"
        );
    }

    #[test]
    fn create_subject_checks_each_field_by_name() {
        let (_, r) = parse_request(
            r#"{"id":1,"cmd":"create_subject","subject":"p017","height_m":1.75,"mass_kg":70.5,"sex":"f"}"#,
        );
        assert_eq!(
            r,
            Ok(Request::Command(Command::CreateSubject {
                subject: crate::subject_id::SubjectId::parse("p017").unwrap(),
                height_m: Some(1.75),
                mass_kg: Some(70.5),
                sex: Some("f".into()),
            }))
        );
        let message = |line: &str| parse_request(line).1.unwrap_err().message;
        assert_eq!(
            message(r#"{"cmd":"create_subject","subject":"p017","height_m":175}"#),
            "create_subject: field \"height_m\" is 175 m, outside 0.5–2.5 m"
        );
        assert_eq!(
            message(r#"{"cmd":"create_subject","subject":"p017","mass_kg":-3}"#),
            "create_subject: field \"mass_kg\" is -3 kg, outside 10–300 kg"
        );
        assert_eq!(
            message(r#"{"cmd":"create_subject","subject":"p017","height_m":"tall"}"#),
            "create_subject: field \"height_m\" must be a number, not \"tall\""
        );
        assert_eq!(
            message(r#"{"cmd":"create_subject","subject":"p017","sex":"x"}"#),
            "create_subject: field \"sex\" is \"x\"; it is \"f\" or \"m\""
        );
        // a misspelt field is refused, not ignored
        assert_eq!(
            message(r#"{"cmd":"create_subject","subject":"p017","height":1.7}"#),
            "create_subject: unknown field \"height\"; the fields are subject, height_m, \
             mass_kg, sex"
        );
        assert!(message(r#"{"cmd":"create_subject","subject":"../etc"}"#)
            .starts_with("create_subject: subject id \"../etc\""),);
        assert_eq!(
            message(r#"{"cmd":"create_subject"}"#),
            "create_subject: field \"subject\" (a string) is missing"
        );
        assert!(CommandName::CreateSubject.changes_state());
        assert!(CommandName::DeleteSubject.changes_state());
        assert!(!CommandName::Identifications.changes_state());
    }

    #[test]
    fn assessment_commands_parse_and_their_errors_name_the_field() {
        let (_, r) = parse_request(
            r#"{"id":1,"cmd":"assess_start","kind":"quiet_standing","options":{"trial_s":10}}"#,
        );
        assert_eq!(
            r,
            Ok(Request::Command(Command::AssessStart {
                kind: AssessmentKind::QuietStanding,
                options: AssessmentOptions {
                    trial_s: Some(10.0),
                    settle_s: None
                }
            }))
        );
        let (_, r) = parse_request(r#"{"id":1,"cmd":"assess_start","kind":"hop"}"#);
        assert_eq!(
            r.unwrap_err().message,
            "assess_start: unknown kind \"hop\"; kinds are quiet_standing, mctsib, \
             limits_of_stability, weight_bearing"
        );
        let (_, r) =
            parse_request(r#"{"id":1,"cmd":"assess_start","kind":"mctsib","options":{"trial":3}}"#);
        let e = r.unwrap_err().message;
        assert!(
            e.starts_with("assess_start: options: unknown field `trial`"),
            "{e}"
        );
        assert!(!CommandName::AssessStatus.changes_state());
        assert!(CommandName::AssessConfirm.changes_state());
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
