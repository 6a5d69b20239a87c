//! The external-tracker bridge: a [`SkeletonSource`] fed by any body tracker (NiTE/OpenNI2,
//! Kinect v2, Azure Kinect Body Tracking, MediaPipe lifted with depth, one's own) as JSON lines
//! over a Unix socket or a loopback UDP socket. docs/bridge.md is the wire format (version 1).
//!
//! The bridge converts each tracker's joint names, units and axes to the recording's canonical
//! joints in the camera frame in metres, stamps every frame on arrival with the daemon's clock
//! and keeps the tracker's own time in `device_t`. Bad input is counted and logged (rate
//! limited) and never costs the good part of a line: an unknown joint or a non-finite
//! coordinate drops that joint only.
//!
//! The socket work runs on a small current-thread tokio runtime owned by the source, driven only
//! inside [`BridgeSource::poll`] (so poll it from a plain thread, as [`SkeletonSourceTask`] does,
//! never from inside another tokio runtime); the decoding ([`BridgeCore`]) is plain code, tested
//! without sockets.
//!
//! [`SkeletonSourceTask`]: crate::daemon::skeleton::SkeletonSourceTask

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde_json::{Map, Value};
use tokio::io::AsyncReadExt;
use tokio::sync::mpsc;

use crate::daemon::clock::Clock;
use crate::daemon::skeleton::{SkeletonEvent, SkeletonSource};
use crate::recording::{Joint, SkeletonFrame};

/// The wire format's version; a `hello` with a newer one is refused.
pub const WIRE_VERSION: u64 = 1;
/// Where the bridge listens unless configured otherwise.
pub const DEFAULT_LISTEN: &str = "unix:/run/sescd/tracker.sock";
/// Owner and group may connect.
pub const DEFAULT_SOCKET_MODE: u32 = 0o660;

/// Bad lines logged one by one per sender before the rest are only counted and summarised.
const LOGGED_BAD_LINES: u32 = 5;
/// How often the count of unlogged bad lines is logged.
const BAD_SUMMARY_INTERVAL_S: f64 = 10.0;
/// UDP senders remembered at once; the longest silent is forgotten first.
const MAX_UDP_SENDERS: usize = 64;
/// Frames checked for a subject facing away before the mirroring warning is decided.
const FACING_CHECK_FRAMES: u32 = 15;
/// Inputs queued between the socket tasks and the decoder.
const INPUT_CAPACITY: usize = 256;
/// A tracker name longer than this is cut (it is logged and shown in status).
const MAX_TRACKER_NAME: usize = 64;

// ---------------------------------------------------------------------------------------------
// Settings

/// The bridge's part of the daemon's configuration (the `[bridge]` table; every key optional).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeSettings {
    /// `unix:/path/to.sock` or `udp:127.0.0.1:7789` (loopback addresses only).
    pub listen: String,
    /// File mode of the Unix socket (TOML: `socket_mode = 0o660`).
    pub socket_mode: u32,
    /// Joint names of a sender that says nothing else (`canonical`, `nite2`, `kinect_v2`,
    /// `azure_kinect`, `mediapipe`).
    pub mapping: Mapping,
    /// Units of a sender that says nothing else; `native` = the mapping's own (docs/bridge.md).
    pub units: Units,
    /// Axes of a sender that says nothing else; `native` = the mapping's own.
    pub axes: Axes,
    /// Relabel left joints as right and right as left (a tracker naming sides from the
    /// camera's view instead of the subject's).
    pub swap_left_right: bool,
    /// A longer line is refused (counted) and the connection carries on after it.
    pub max_line_bytes: usize,
    /// Unix clients at once; more are refused (closed at once).
    pub max_clients: usize,
    /// No frame from any sender for this long gives `Disconnected`.
    pub silence_timeout_s: f64,
}

impl Default for BridgeSettings {
    fn default() -> Self {
        BridgeSettings {
            listen: DEFAULT_LISTEN.to_string(),
            socket_mode: DEFAULT_SOCKET_MODE,
            mapping: Mapping::Canonical,
            units: Units::Native,
            axes: Axes::Native,
            swap_left_right: false,
            max_line_bytes: 64 * 1024,
            max_clients: 8,
            silence_timeout_s: 1.0,
        }
    }
}

impl BridgeSettings {
    /// Checks every value; the error names the key.
    pub fn validate(&self) -> Result<Listen, BridgeError> {
        let listen = Listen::parse(&self.listen)?;
        if !(256..=16 * 1024 * 1024).contains(&self.max_line_bytes) {
            return Err(BridgeError::Setting(format!(
                "bridge.max_line_bytes = {}: must be 256 ..= 16777216",
                self.max_line_bytes
            )));
        }
        if self.max_clients == 0 {
            return Err(BridgeError::Setting(
                "bridge.max_clients = 0: at least one client must be allowed".into(),
            ));
        }
        if !(self.silence_timeout_s.is_finite() && self.silence_timeout_s > 0.0) {
            return Err(BridgeError::Setting(format!(
                "bridge.silence_timeout_s = {}: must be a positive number of seconds",
                self.silence_timeout_s
            )));
        }
        if self.socket_mode > 0o777 {
            return Err(BridgeError::Setting(format!(
                "bridge.socket_mode = {:o}: not a file mode",
                self.socket_mode
            )));
        }
        Ok(listen)
    }
}

/// Where the bridge listens.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Listen {
    Unix(PathBuf),
    /// Always a loopback address ([`Listen::parse`] refuses others).
    Udp(SocketAddr),
}

impl Listen {
    /// Parses `unix:/path` or `udp:<loopback ip>:<port>`. A UDP address off the loopback is
    /// refused: the daemon must not take skeletons from the network.
    pub fn parse(s: &str) -> Result<Listen, BridgeError> {
        let bad = |why: String| BridgeError::Listen(format!("bridge.listen = {s:?}: {why}"));
        if let Some(path) = s.strip_prefix("unix:") {
            if path.is_empty() {
                return Err(bad("no socket path after `unix:`".into()));
            }
            return Ok(Listen::Unix(PathBuf::from(path)));
        }
        if let Some(addr) = s.strip_prefix("udp:") {
            let addr: SocketAddr = addr.parse().map_err(|_| {
                bad("expected `udp:<ip>:<port>` with a numeric IP (127.0.0.1 or [::1])".into())
            })?;
            if !addr.ip().is_loopback() {
                return Err(bad(format!(
                    "{} is not a loopback address: the bridge only listens on 127.0.0.1 or ::1, \
                     the daemon must not take skeletons from the network",
                    addr.ip()
                )));
            }
            return Ok(Listen::Udp(addr));
        }
        Err(bad(
            "expected `unix:/path/to.sock` or `udp:127.0.0.1:<port>`".into(),
        ))
    }
}

impl fmt::Display for Listen {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Listen::Unix(p) => write!(f, "unix:{}", p.display()),
            Listen::Udp(a) => write!(f, "udp:{a}"),
        }
    }
}

/// Why the bridge cannot start.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error("{0}")]
    Listen(String),
    #[error("{0}")]
    Setting(String),
    #[error("bridge: {what}: {source}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
}

// ---------------------------------------------------------------------------------------------
// Conventions: joint names, units, axes

/// A tracker's joint naming (docs/bridge.md has the tables).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mapping {
    /// The recording's names (`left_shoulder`).
    Canonical,
    /// NiTE2 `nite::JointType` (`LEFT_SHOULDER`, or `JOINT_LEFT_SHOULDER`).
    Nite2,
    /// Kinect for Windows SDK 2.0 `JointType` (`ShoulderLeft`).
    KinectV2,
    /// Azure Kinect Body Tracking `k4abt_joint_id_t` (`SHOULDER_LEFT`, or with `K4ABT_JOINT_`).
    AzureKinect,
    /// MediaPipe Pose landmarks by index (`"11"`) or name (`left_shoulder`).
    Mediapipe,
}

impl Mapping {
    pub const ALL: [Mapping; 5] = [
        Mapping::Canonical,
        Mapping::Nite2,
        Mapping::KinectV2,
        Mapping::AzureKinect,
        Mapping::Mediapipe,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Mapping::Canonical => "canonical",
            Mapping::Nite2 => "nite2",
            Mapping::KinectV2 => "kinect_v2",
            Mapping::AzureKinect => "azure_kinect",
            Mapping::Mediapipe => "mediapipe",
        }
    }

    pub fn from_name(s: &str) -> Option<Mapping> {
        Mapping::ALL.iter().copied().find(|m| m.name() == s)
    }

    /// The units the tracker itself reports in.
    pub fn native_units(self) -> Units {
        match self {
            Mapping::Nite2 | Mapping::AzureKinect => Units::Mm,
            Mapping::Canonical | Mapping::KinectV2 | Mapping::Mediapipe => Units::M,
        }
    }

    /// The axes the tracker itself reports in. NiTE2: OpenNI2's default mirrored depth stream
    /// (docs/bridge.md); MediaPipe: the image convention the client lifted the landmarks in.
    pub fn native_axes(self) -> Axes {
        match self {
            Mapping::Canonical | Mapping::Nite2 | Mapping::KinectV2 => Axes::Camera,
            Mapping::AzureKinect | Mapping::Mediapipe => Axes::XRightYDown,
        }
    }
}

/// Length units of the coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Units {
    /// The mapping's own ([`Mapping::native_units`]).
    Native,
    M,
    Cm,
    Mm,
}

impl Units {
    pub const ALL: [Units; 4] = [Units::Native, Units::M, Units::Cm, Units::Mm];

    pub fn name(self) -> &'static str {
        match self {
            Units::Native => "native",
            Units::M => "m",
            Units::Cm => "cm",
            Units::Mm => "mm",
        }
    }

    pub fn from_name(s: &str) -> Option<Units> {
        Units::ALL.iter().copied().find(|u| u.name() == s)
    }

    /// Metres per unit; `Native` resolves through the mapping.
    pub fn metres_per_unit(self, mapping: Mapping) -> f64 {
        match self {
            Units::Native => mapping.native_units().metres_per_unit(mapping),
            Units::M => 1.0,
            Units::Cm => 0.01,
            Units::Mm => 0.001,
        }
    }
}

/// Axis conventions. Ours (`camera`): +z along the optical axis into the scene, +y up,
/// +x = y × z (the subject's right for a subject facing the sensor).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Axes {
    /// The mapping's own ([`Mapping::native_axes`]).
    Native,
    /// Ours: `(x, y, z)` unchanged.
    Camera,
    /// Image convention (Azure Kinect, OpenCV): x right, y down, z forward → `(−x, −y, z)`.
    XRightYDown,
    /// x right, y up, z forward (a mirrored x, left-handed) → `(−x, y, z)`.
    XRightYUp,
}

impl Axes {
    pub const ALL: [Axes; 4] = [
        Axes::Native,
        Axes::Camera,
        Axes::XRightYDown,
        Axes::XRightYUp,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Axes::Native => "native",
            Axes::Camera => "camera",
            Axes::XRightYDown => "x_right_y_down",
            Axes::XRightYUp => "x_right_y_up",
        }
    }

    pub fn from_name(s: &str) -> Option<Axes> {
        Axes::ALL.iter().copied().find(|a| a.name() == s)
    }

    /// A point in these axes, in our camera frame; `Native` resolves through the mapping.
    pub fn to_camera(self, mapping: Mapping, p: [f64; 3]) -> [f64; 3] {
        match self {
            Axes::Native => mapping.native_axes().to_camera(mapping, p),
            Axes::Camera => p,
            Axes::XRightYDown => [-p[0], -p[1], p[2]],
            Axes::XRightYUp => [-p[0], p[1], p[2]],
        }
    }
}

/// Points some trackers give that are no joint of ours but derive one (MediaPipe's head).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Aux {
    Nose,
    LeftEar,
    RightEar,
}

const AUX_COUNT: usize = 3;

/// What a tracker's joint name stands for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Target {
    Joint(Joint),
    Aux(Aux),
    /// A name of the scheme that we have no use for (eyes, finger tips): skipped, not counted.
    Ignored,
}

const NITE2: [(&str, Joint); 15] = [
    ("HEAD", Joint::Head),
    ("NECK", Joint::Neck),
    ("TORSO", Joint::Torso),
    ("LEFT_SHOULDER", Joint::LeftShoulder),
    ("LEFT_ELBOW", Joint::LeftElbow),
    ("LEFT_HAND", Joint::LeftHand),
    ("RIGHT_SHOULDER", Joint::RightShoulder),
    ("RIGHT_ELBOW", Joint::RightElbow),
    ("RIGHT_HAND", Joint::RightHand),
    ("LEFT_HIP", Joint::LeftHip),
    ("LEFT_KNEE", Joint::LeftKnee),
    ("LEFT_FOOT", Joint::LeftFoot),
    ("RIGHT_HIP", Joint::RightHip),
    ("RIGHT_KNEE", Joint::RightKnee),
    ("RIGHT_FOOT", Joint::RightFoot),
];

const KINECT_V2: [(&str, Target); 25] = [
    ("SpineBase", Target::Joint(Joint::Pelvis)),
    ("SpineMid", Target::Joint(Joint::Torso)),
    // The head-side neck point; our neck (NiTE's, between the shoulders) is SpineShoulder.
    ("Neck", Target::Ignored),
    ("Head", Target::Joint(Joint::Head)),
    ("ShoulderLeft", Target::Joint(Joint::LeftShoulder)),
    ("ElbowLeft", Target::Joint(Joint::LeftElbow)),
    ("WristLeft", Target::Joint(Joint::LeftWrist)),
    ("HandLeft", Target::Joint(Joint::LeftHand)),
    ("ShoulderRight", Target::Joint(Joint::RightShoulder)),
    ("ElbowRight", Target::Joint(Joint::RightElbow)),
    ("WristRight", Target::Joint(Joint::RightWrist)),
    ("HandRight", Target::Joint(Joint::RightHand)),
    ("HipLeft", Target::Joint(Joint::LeftHip)),
    ("KneeLeft", Target::Joint(Joint::LeftKnee)),
    ("AnkleLeft", Target::Joint(Joint::LeftAnkle)),
    ("FootLeft", Target::Joint(Joint::LeftFoot)),
    ("HipRight", Target::Joint(Joint::RightHip)),
    ("KneeRight", Target::Joint(Joint::RightKnee)),
    ("AnkleRight", Target::Joint(Joint::RightAnkle)),
    ("FootRight", Target::Joint(Joint::RightFoot)),
    ("SpineShoulder", Target::Joint(Joint::Neck)),
    ("HandTipLeft", Target::Ignored),
    ("ThumbLeft", Target::Ignored),
    ("HandTipRight", Target::Ignored),
    ("ThumbRight", Target::Ignored),
];

const AZURE_KINECT: [(&str, Target); 32] = [
    ("PELVIS", Target::Joint(Joint::Pelvis)),
    // At the navel, below the trunk's middle: torso is derived from shoulders and hips.
    ("SPINE_NAVEL", Target::Ignored),
    ("SPINE_CHEST", Target::Joint(Joint::SpineChest)),
    ("NECK", Target::Joint(Joint::Neck)),
    ("CLAVICLE_LEFT", Target::Ignored),
    ("SHOULDER_LEFT", Target::Joint(Joint::LeftShoulder)),
    ("ELBOW_LEFT", Target::Joint(Joint::LeftElbow)),
    ("WRIST_LEFT", Target::Joint(Joint::LeftWrist)),
    ("HAND_LEFT", Target::Joint(Joint::LeftHand)),
    ("HANDTIP_LEFT", Target::Ignored),
    ("THUMB_LEFT", Target::Ignored),
    ("CLAVICLE_RIGHT", Target::Ignored),
    ("SHOULDER_RIGHT", Target::Joint(Joint::RightShoulder)),
    ("ELBOW_RIGHT", Target::Joint(Joint::RightElbow)),
    ("WRIST_RIGHT", Target::Joint(Joint::RightWrist)),
    ("HAND_RIGHT", Target::Joint(Joint::RightHand)),
    ("HANDTIP_RIGHT", Target::Ignored),
    ("THUMB_RIGHT", Target::Ignored),
    ("HIP_LEFT", Target::Joint(Joint::LeftHip)),
    ("KNEE_LEFT", Target::Joint(Joint::LeftKnee)),
    ("ANKLE_LEFT", Target::Joint(Joint::LeftAnkle)),
    ("FOOT_LEFT", Target::Joint(Joint::LeftFoot)),
    ("HIP_RIGHT", Target::Joint(Joint::RightHip)),
    ("KNEE_RIGHT", Target::Joint(Joint::RightKnee)),
    ("ANKLE_RIGHT", Target::Joint(Joint::RightAnkle)),
    ("FOOT_RIGHT", Target::Joint(Joint::RightFoot)),
    ("HEAD", Target::Joint(Joint::Head)),
    ("NOSE", Target::Ignored),
    ("EYE_LEFT", Target::Ignored),
    ("EAR_LEFT", Target::Ignored),
    ("EYE_RIGHT", Target::Ignored),
    ("EAR_RIGHT", Target::Ignored),
];

/// MediaPipe Pose's 33 landmarks in index order. Hands and feet are derived (from the wrists
/// and ankles); fingers, heels and toes are not used.
const MEDIAPIPE: [(&str, Target); 33] = [
    ("nose", Target::Aux(Aux::Nose)),
    ("left_eye_inner", Target::Ignored),
    ("left_eye", Target::Ignored),
    ("left_eye_outer", Target::Ignored),
    ("right_eye_inner", Target::Ignored),
    ("right_eye", Target::Ignored),
    ("right_eye_outer", Target::Ignored),
    ("left_ear", Target::Aux(Aux::LeftEar)),
    ("right_ear", Target::Aux(Aux::RightEar)),
    ("mouth_left", Target::Ignored),
    ("mouth_right", Target::Ignored),
    ("left_shoulder", Target::Joint(Joint::LeftShoulder)),
    ("right_shoulder", Target::Joint(Joint::RightShoulder)),
    ("left_elbow", Target::Joint(Joint::LeftElbow)),
    ("right_elbow", Target::Joint(Joint::RightElbow)),
    ("left_wrist", Target::Joint(Joint::LeftWrist)),
    ("right_wrist", Target::Joint(Joint::RightWrist)),
    ("left_pinky", Target::Ignored),
    ("right_pinky", Target::Ignored),
    ("left_index", Target::Ignored),
    ("right_index", Target::Ignored),
    ("left_thumb", Target::Ignored),
    ("right_thumb", Target::Ignored),
    ("left_hip", Target::Joint(Joint::LeftHip)),
    ("right_hip", Target::Joint(Joint::RightHip)),
    ("left_knee", Target::Joint(Joint::LeftKnee)),
    ("right_knee", Target::Joint(Joint::RightKnee)),
    ("left_ankle", Target::Joint(Joint::LeftAnkle)),
    ("right_ankle", Target::Joint(Joint::RightAnkle)),
    ("left_heel", Target::Ignored),
    ("right_heel", Target::Ignored),
    ("left_foot_index", Target::Ignored),
    ("right_foot_index", Target::Ignored),
];

/// What `name` stands for in `mapping`; None for a name the scheme does not have.
fn lookup(mapping: Mapping, name: &str) -> Option<Target> {
    match mapping {
        Mapping::Canonical => Joint::from_name(name).map(Target::Joint),
        Mapping::Nite2 => {
            let name = name.strip_prefix("JOINT_").unwrap_or(name);
            NITE2
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, j)| Target::Joint(*j))
        }
        Mapping::KinectV2 => {
            let name = name.strip_prefix("JointType_").unwrap_or(name);
            KINECT_V2.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
        }
        Mapping::AzureKinect => {
            let name = name.strip_prefix("K4ABT_JOINT_").unwrap_or(name);
            AZURE_KINECT
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, t)| *t)
        }
        Mapping::Mediapipe => match name.parse::<usize>() {
            Ok(i) if name.bytes().all(|b| b.is_ascii_digit()) => MEDIAPIPE.get(i).map(|(_, t)| *t),
            _ => MEDIAPIPE.iter().find(|(n, _)| *n == name).map(|(_, t)| *t),
        },
    }
}

/// The other side's joint (left ↔ right); the midline joints are their own.
fn mirror_joint(j: Joint) -> Joint {
    use Joint::*;
    match j {
        LeftShoulder => RightShoulder,
        RightShoulder => LeftShoulder,
        LeftElbow => RightElbow,
        RightElbow => LeftElbow,
        LeftHand => RightHand,
        RightHand => LeftHand,
        LeftHip => RightHip,
        RightHip => LeftHip,
        LeftKnee => RightKnee,
        RightKnee => LeftKnee,
        LeftFoot => RightFoot,
        RightFoot => LeftFoot,
        LeftWrist => RightWrist,
        RightWrist => LeftWrist,
        LeftAnkle => RightAnkle,
        RightAnkle => LeftAnkle,
        Head | Neck | Torso | Pelvis | SpineChest => j,
    }
}

// ---------------------------------------------------------------------------------------------
// Wire messages

/// Why a line, or a part of one, was refused. Counted under [`BadReason::name`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum BadReason {
    // whole lines
    NotUtf8,
    NotJson,
    NotObject,
    TooLong,
    MissingType,
    UnknownType,
    UnsupportedVersion,
    UnknownMapping,
    UnknownUnits,
    UnknownAxes,
    BadField,
    NotLoopback,
    // parts of a line (the rest of the line is kept)
    UnknownJoint,
    BadCoordinate,
    BadConfidence,
    BadTime,
}

impl BadReason {
    pub fn name(self) -> &'static str {
        match self {
            BadReason::NotUtf8 => "not_utf8",
            BadReason::NotJson => "not_json",
            BadReason::NotObject => "not_object",
            BadReason::TooLong => "too_long",
            BadReason::MissingType => "missing_type",
            BadReason::UnknownType => "unknown_type",
            BadReason::UnsupportedVersion => "unsupported_version",
            BadReason::UnknownMapping => "unknown_mapping",
            BadReason::UnknownUnits => "unknown_units",
            BadReason::UnknownAxes => "unknown_axes",
            BadReason::BadField => "bad_field",
            BadReason::NotLoopback => "not_loopback",
            BadReason::UnknownJoint => "unknown_joint",
            BadReason::BadCoordinate => "bad_coordinate",
            BadReason::BadConfidence => "bad_confidence",
            BadReason::BadTime => "bad_time",
        }
    }
}

/// A refused line (or part of one) and what was wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct BadLine {
    pub reason: BadReason,
    pub detail: String,
}

impl BadLine {
    fn new(reason: BadReason, detail: impl Into<String>) -> BadLine {
        BadLine {
            reason,
            detail: detail.into(),
        }
    }
}

/// Per-sender or per-message choices; None = not said.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Conventions {
    pub mapping: Option<Mapping>,
    pub units: Option<Units>,
    pub axes: Option<Axes>,
    pub swap_left_right: Option<bool>,
}

impl Conventions {
    /// `self` where said, else `fallback`.
    fn or(&self, fallback: &Conventions) -> Conventions {
        Conventions {
            mapping: self.mapping.or(fallback.mapping),
            units: self.units.or(fallback.units),
            axes: self.axes.or(fallback.axes),
            swap_left_right: self.swap_left_right.or(fallback.swap_left_right),
        }
    }
}

/// One joint's value as sent.
#[derive(Debug, Clone, PartialEq)]
pub enum Coordinate {
    Point([f64; 3]),
    /// `null`: the tracker lost the joint (not an error).
    Lost,
    /// Not three finite numbers (why).
    Bad(String),
}

/// A parsed `skeleton` message, names still the tracker's.
#[derive(Debug, Clone, PartialEq)]
pub struct SkeletonMessage {
    pub device_t: Option<f64>,
    pub joints: Vec<(String, Coordinate)>,
    /// Confidences as sent (checked when the frame is built).
    pub confidence: Vec<(String, Value)>,
    pub conventions: Conventions,
    /// Parts of the line already refused (a bad `t`).
    pub issues: Vec<BadLine>,
}

/// A parsed line.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    Hello {
        tracker: Option<String>,
        conventions: Conventions,
    },
    Skeleton(SkeletonMessage),
}

/// Writes bare `NaN`/`Infinity`/`-Infinity` (Python's `json.dumps` default) as strings, so the
/// line parses and only the joints that carry them are refused.
fn quote_non_finite(line: &str) -> std::borrow::Cow<'_, str> {
    if !line.contains("NaN") && !line.contains("Infinity") {
        return std::borrow::Cow::Borrowed(line);
    }
    let b = line.as_bytes();
    let mut out = String::with_capacity(line.len() + 8);
    let mut in_string = false;
    let mut i = 0;
    let mut start = 0;
    while i < b.len() {
        let c = b[i];
        if in_string {
            match c {
                b'\\' => i += 1,
                b'"' => in_string = false,
                _ => {}
            }
            i += 1;
            continue;
        }
        if c == b'"' {
            in_string = true;
            i += 1;
            continue;
        }
        let token = ["-Infinity", "Infinity", "NaN"]
            .into_iter()
            .find(|t| b[i..].starts_with(t.as_bytes()));
        if let Some(t) = token {
            // the tokens are ASCII: i and i + len are char boundaries
            out.push_str(&line[start..i]);
            out.push('"');
            out.push_str(t);
            out.push('"');
            i += t.len();
            start = i;
        } else {
            i += 1;
        }
    }
    out.push_str(&line[start.min(line.len())..]);
    std::borrow::Cow::Owned(out)
}

/// A short, printable excerpt of a line for the logs.
fn excerpt(s: &str) -> String {
    let mut e: String = s.chars().take(80).flat_map(char::escape_debug).collect();
    if s.chars().count() > 80 {
        e.push('…');
    }
    e
}

fn name_field<T>(
    obj: &Map<String, Value>,
    key: &str,
    parse: fn(&str) -> Option<T>,
    reason: BadReason,
    known: &str,
) -> Result<Option<T>, BadLine> {
    match obj.get(key) {
        None | Some(Value::Null) => Ok(None),
        Some(Value::String(s)) => parse(s).map(Some).ok_or_else(|| {
            BadLine::new(reason, format!("{key} {:?} unknown ({known})", excerpt(s)))
        }),
        Some(v) => Err(BadLine::new(
            BadReason::BadField,
            format!("{key} must be a string, not {}", type_name(v)),
        )),
    }
}

fn type_name(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

fn conventions(obj: &Map<String, Value>) -> Result<Conventions, BadLine> {
    let swap_left_right = match obj.get("swap_left_right") {
        None | Some(Value::Null) => None,
        Some(Value::Bool(b)) => Some(*b),
        Some(v) => {
            return Err(BadLine::new(
                BadReason::BadField,
                format!(
                    "swap_left_right must be true or false, not {}",
                    type_name(v)
                ),
            ))
        }
    };
    Ok(Conventions {
        mapping: name_field(
            obj,
            "mapping",
            Mapping::from_name,
            BadReason::UnknownMapping,
            "canonical, nite2, kinect_v2, azure_kinect, mediapipe",
        )?,
        units: name_field(
            obj,
            "units",
            Units::from_name,
            BadReason::UnknownUnits,
            "native, m, cm, mm",
        )?,
        axes: name_field(
            obj,
            "axes",
            Axes::from_name,
            BadReason::UnknownAxes,
            "native, camera, x_right_y_down, x_right_y_up",
        )?,
        swap_left_right,
    })
}

fn coordinate(v: &Value) -> Coordinate {
    match v {
        Value::Null => Coordinate::Lost,
        Value::Array(a) if a.len() == 3 => {
            let mut p = [0.0; 3];
            for (k, c) in a.iter().enumerate() {
                match c.as_f64() {
                    Some(x) if x.is_finite() => p[k] = x,
                    _ => {
                        return Coordinate::Bad(format!(
                            "coordinate {k} is not a finite number ({})",
                            excerpt(&c.to_string())
                        ))
                    }
                }
            }
            Coordinate::Point(p)
        }
        Value::Array(a) => Coordinate::Bad(format!("{} coordinates, expected 3", a.len())),
        v => Coordinate::Bad(format!("expected [x, y, z], got {}", type_name(v))),
    }
}

/// Parses one line (without its newline). Never panics.
pub fn parse_line(line: &[u8]) -> Result<Message, BadLine> {
    let line = std::str::from_utf8(line)
        .map_err(|e| BadLine::new(BadReason::NotUtf8, format!("not UTF-8 ({e})")))?;
    let text = quote_non_finite(line);
    let value: Value = serde_json::from_str(&text).map_err(|e| {
        BadLine::new(
            BadReason::NotJson,
            format!("not JSON ({e}): {}", excerpt(line)),
        )
    })?;
    let Value::Object(obj) = value else {
        return Err(BadLine::new(
            BadReason::NotObject,
            format!("a line must be a JSON object, not {}", type_name(&value)),
        ));
    };
    let kind = match obj.get("type") {
        None => return Err(BadLine::new(BadReason::MissingType, "no \"type\"")),
        Some(Value::String(s)) => s.as_str(),
        Some(v) => {
            return Err(BadLine::new(
                BadReason::MissingType,
                format!("\"type\" must be a string, not {}", type_name(v)),
            ))
        }
    };
    match kind {
        "hello" => {
            match obj.get("version") {
                None => {}
                Some(v) => match v.as_u64() {
                    Some(n) if n <= WIRE_VERSION => {}
                    _ => {
                        return Err(BadLine::new(
                            BadReason::UnsupportedVersion,
                            format!(
                                "hello version {} unsupported: this daemon speaks version {WIRE_VERSION}",
                                excerpt(&v.to_string())
                            ),
                        ))
                    }
                },
            }
            let tracker = match obj.get("tracker") {
                None | Some(Value::Null) => None,
                Some(Value::String(s)) => Some(
                    s.chars()
                        .filter(|c| !c.is_control())
                        .take(MAX_TRACKER_NAME)
                        .collect::<String>(),
                ),
                Some(v) => {
                    return Err(BadLine::new(
                        BadReason::BadField,
                        format!("tracker must be a string, not {}", type_name(v)),
                    ))
                }
            };
            Ok(Message::Hello {
                tracker,
                conventions: conventions(&obj)?,
            })
        }
        "skeleton" => {
            let conventions = conventions(&obj)?;
            let joints = match obj.get("joints") {
                Some(Value::Object(j)) => j
                    .iter()
                    .map(|(name, v)| (name.clone(), coordinate(v)))
                    .collect(),
                None => return Err(BadLine::new(BadReason::BadField, "no \"joints\" object")),
                Some(v) => {
                    return Err(BadLine::new(
                        BadReason::BadField,
                        format!("joints must be an object, not {}", type_name(v)),
                    ))
                }
            };
            let mut issues = Vec::new();
            let device_t = match obj.get("t") {
                None | Some(Value::Null) => None,
                Some(v) => match v.as_f64() {
                    Some(t) if t.is_finite() => Some(t),
                    _ => {
                        issues.push(BadLine::new(
                            BadReason::BadTime,
                            format!(
                                "t is not a finite number ({}): the frame is kept without it",
                                excerpt(&v.to_string())
                            ),
                        ));
                        None
                    }
                },
            };
            let confidence = match obj.get("confidence") {
                None | Some(Value::Null) => Vec::new(),
                Some(Value::Object(c)) => c.iter().map(|(k, v)| (k.clone(), v.clone())).collect(),
                Some(v) => {
                    issues.push(BadLine::new(
                        BadReason::BadConfidence,
                        format!("confidence must be an object, not {}", type_name(v)),
                    ));
                    Vec::new()
                }
            };
            Ok(Message::Skeleton(SkeletonMessage {
                device_t,
                joints,
                confidence,
                conventions,
                issues,
            }))
        }
        other => Err(BadLine::new(
            BadReason::UnknownType,
            format!("unknown type {:?} (hello, skeleton)", excerpt(other)),
        )),
    }
}

/// Fully resolved conventions of one message.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Resolved {
    mapping: Mapping,
    metres_per_unit: f64,
    axes: Axes,
    swap: bool,
}

fn mid(a: Option<[f64; 3]>, b: Option<[f64; 3]>) -> Option<[f64; 3]> {
    let (a, b) = (a?, b?);
    Some([
        (a[0] + b[0]) / 2.0,
        (a[1] + b[1]) / 2.0,
        (a[2] + b[2]) / 2.0,
    ])
}

/// Builds the frame: names mapped, units and axes converted, sides swapped if asked, missing
/// canonical joints derived. Refused parts go to `issues`.
fn build_frame(
    msg: &SkeletonMessage,
    conv: Resolved,
    t: f64,
    issues: &mut Vec<BadLine>,
) -> SkeletonFrame {
    let mut frame = SkeletonFrame::empty(t);
    frame.device_t = msg.device_t;
    let mut aux: [Option<[f64; 3]>; AUX_COUNT] = [None; AUX_COUNT];
    let side = |j: Joint| if conv.swap { mirror_joint(j) } else { j };
    for (name, value) in &msg.joints {
        let target = match lookup(conv.mapping, name) {
            None => {
                issues.push(BadLine::new(
                    BadReason::UnknownJoint,
                    format!(
                        "joint {:?} unknown in mapping {}",
                        excerpt(name),
                        conv.mapping.name()
                    ),
                ));
                continue;
            }
            Some(Target::Ignored) => continue,
            Some(t) => t,
        };
        let p = match value {
            Coordinate::Lost => continue,
            Coordinate::Bad(why) => {
                issues.push(BadLine::new(
                    BadReason::BadCoordinate,
                    format!("joint {:?} dropped: {why}", excerpt(name)),
                ));
                continue;
            }
            Coordinate::Point(p) => {
                let s = conv.metres_per_unit;
                conv.axes
                    .to_camera(conv.mapping, [p[0] * s, p[1] * s, p[2] * s])
            }
        };
        match target {
            Target::Joint(j) => frame.set_joint(side(j), p),
            Target::Aux(a) => aux[a as usize] = Some(p),
            Target::Ignored => {}
        }
    }
    for (name, v) in &msg.confidence {
        let Some(Target::Joint(j)) = lookup(conv.mapping, name) else {
            // confidences of unknown or unused names are not worth a count of their own
            continue;
        };
        match v.as_f64() {
            Some(c) if (0.0..=1.0).contains(&c) => frame.confidence[side(j).index()] = Some(c),
            _ => issues.push(BadLine::new(
                BadReason::BadConfidence,
                format!(
                    "confidence of {:?} is not a number in 0..1 ({})",
                    excerpt(name),
                    excerpt(&v.to_string())
                ),
            )),
        }
    }
    // a confidence without its joint says nothing
    for j in Joint::ALL {
        if frame.joints[j.index()].is_none() {
            frame.confidence[j.index()] = None;
        }
    }
    derive_missing(&mut frame, &aux);
    frame
}

/// Fills canonical joints the tracker does not give from those it does; the extras (wrists,
/// ankles, pelvis, spine_chest) are never invented. A derived joint's confidence is the lowest
/// of its sources' where all of them have one.
fn derive_missing(frame: &mut SkeletonFrame, aux: &[Option<[f64; 3]>; AUX_COUNT]) {
    fn fill(frame: &mut SkeletonFrame, j: Joint, p: Option<[f64; 3]>, from: &[Joint]) {
        if frame.joint(j).is_some() {
            return;
        }
        if let Some(p) = p {
            frame.set_joint(j, p);
            let c: Option<Vec<f64>> = from.iter().map(|s| frame.confidence[s.index()]).collect();
            frame.confidence[j.index()] = c.and_then(|c| c.into_iter().reduce(f64::min));
        }
    }
    use Joint::*;
    let head =
        mid(aux[Aux::LeftEar as usize], aux[Aux::RightEar as usize]).or(aux[Aux::Nose as usize]);
    fill(frame, Head, head, &[]);
    let shoulders = mid(frame.joint(LeftShoulder), frame.joint(RightShoulder));
    let hips = mid(frame.joint(LeftHip), frame.joint(RightHip));
    fill(frame, Neck, shoulders, &[LeftShoulder, RightShoulder]);
    fill(
        frame,
        Torso,
        mid(shoulders, hips),
        &[LeftShoulder, RightShoulder, LeftHip, RightHip],
    );
    for (hand, wrist) in [(LeftHand, LeftWrist), (RightHand, RightWrist)] {
        let p = frame.joint(wrist);
        fill(frame, hand, p, &[wrist]);
    }
    for (foot, ankle) in [(LeftFoot, LeftAnkle), (RightFoot, RightAnkle)] {
        let p = frame.joint(ankle);
        fill(frame, foot, p, &[ankle]);
    }
}

/// Whether the subject seems to face away from the camera (None: too few joints to tell).
/// Trackers see subjects from the front, so this usually means swapped sides or a mirrored x.
fn faces_away(frame: &SkeletonFrame) -> Option<bool> {
    use Joint::*;
    let (ls, rs) = (frame.joint(LeftShoulder)?, frame.joint(RightShoulder)?);
    let (lh, rh) = (frame.joint(LeftHip)?, frame.joint(RightHip)?);
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let right = {
        let (a, b) = (sub(rs, ls), sub(rh, lh));
        [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
    };
    let up = sub(mid(Some(ls), Some(rs))?, mid(Some(lh), Some(rh))?);
    // forward = up × right; facing the camera means forward along −z
    let f = [
        up[1] * right[2] - up[2] * right[1],
        up[2] * right[0] - up[0] * right[2],
        up[0] * right[1] - up[1] * right[0],
    ];
    let n = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
    if n.is_nan() || n <= 1e-9 {
        return None;
    }
    Some(f[2] / n > 0.5)
}

// ---------------------------------------------------------------------------------------------
// Line framing

/// Splits a byte stream into lines of at most `max` bytes. A longer line is reported once and
/// skipped up to its newline, so the stream carries on after it; memory stays bounded.
#[derive(Debug)]
pub struct LineFramer {
    buf: Vec<u8>,
    max: usize,
    /// Bytes of an overlong line skipped so far (None: not skipping).
    skipping: Option<usize>,
}

/// One framed line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Framed {
    /// A line without its `\n` (and `\r`).
    Line(Vec<u8>),
    /// A line longer than the limit (its length so far, in bytes): refused.
    TooLong(usize),
}

impl LineFramer {
    pub fn new(max: usize) -> LineFramer {
        LineFramer {
            buf: Vec::new(),
            max: max.max(1),
            skipping: None,
        }
    }

    pub fn push(&mut self, mut data: &[u8], out: &mut Vec<Framed>) {
        while !data.is_empty() {
            let nl = data.iter().position(|&b| b == b'\n');
            let (chunk, rest, ended) = match nl {
                Some(i) => (&data[..i], &data[i + 1..], true),
                None => (data, &data[data.len()..], false),
            };
            data = rest;
            if let Some(skipped) = self.skipping.as_mut() {
                *skipped += chunk.len();
                if ended {
                    self.skipping = None;
                }
                continue;
            }
            if self.buf.len() + chunk.len() > self.max {
                out.push(Framed::TooLong(self.buf.len() + chunk.len()));
                self.buf.clear();
                if !ended {
                    self.skipping = Some(0);
                }
                continue;
            }
            self.buf.extend_from_slice(chunk);
            if ended {
                let mut line = std::mem::take(&mut self.buf);
                if line.last() == Some(&b'\r') {
                    line.pop();
                }
                out.push(Framed::Line(line));
            }
        }
    }

    /// The end of the stream: a last line without a newline is still a line.
    pub fn finish(&mut self, out: &mut Vec<Framed>) {
        if self.skipping.take().is_none() && !self.buf.is_empty() {
            let mut line = std::mem::take(&mut self.buf);
            if line.last() == Some(&b'\r') {
                line.pop();
            }
            out.push(Framed::Line(line));
        }
        self.buf.clear();
    }
}

// ---------------------------------------------------------------------------------------------
// Decoding (no sockets)

/// What the bridge counted, for status (`BridgeSource::stats_handle`).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct BridgeStats {
    /// Frames emitted.
    pub frames: u64,
    /// Lines read (blank ones not counted).
    pub lines: u64,
    /// Lines refused whole, by reason ([`BadReason::name`]).
    pub bad_lines: BTreeMap<&'static str, u64>,
    /// Parts of kept lines refused (joints, confidences, times), by reason.
    pub dropped: BTreeMap<&'static str, u64>,
    /// Unix clients connected now plus UDP senders remembered.
    pub senders: usize,
    /// Senders that sent a frame within the silence timeout.
    pub streaming: usize,
    /// Unix clients refused (over `max_clients`).
    pub refused_clients: u64,
    /// Frames in which the subject seemed to face away from the camera.
    pub facing_away_frames: u64,
}

/// Who sent a line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SenderKey {
    /// A Unix-socket connection, numbered from 1 in accept order.
    Unix(u64),
    Udp(SocketAddr),
}

#[derive(Debug)]
struct Sender {
    desc: String,
    tracker: Option<String>,
    hello: Conventions,
    framer: LineFramer,
    line_no: u64,
    streaming: bool,
    last_frame_t: f64,
    last_input_t: f64,
    logged_bad: u32,
    unlogged_bad: u64,
    last_summary_t: f64,
    facing_checked: u32,
    facing_away: u32,
    warned_facing: bool,
    warned_range: bool,
}

impl Sender {
    fn new(desc: String, max_line_bytes: usize, now: f64) -> Sender {
        Sender {
            desc,
            tracker: None,
            hello: Conventions::default(),
            framer: LineFramer::new(max_line_bytes),
            line_no: 0,
            streaming: false,
            last_frame_t: now,
            last_input_t: now,
            logged_bad: 0,
            unlogged_bad: 0,
            last_summary_t: now,
            facing_checked: 0,
            facing_away: 0,
            warned_facing: false,
            warned_range: false,
        }
    }

    fn who(&self) -> String {
        match &self.tracker {
            Some(t) => format!("{t} over {}", self.desc),
            None => format!("a tracker over {}", self.desc),
        }
    }

    fn flush_summary(&mut self, now: f64) {
        if self.unlogged_bad > 0 {
            tracing::warn!(
                "bridge: {}: {} more bad lines or parts (see status for the reasons)",
                self.desc,
                self.unlogged_bad
            );
            self.unlogged_bad = 0;
        }
        self.last_summary_t = now;
    }
}

/// The bridge's decoding and bookkeeping: senders, their defaults and line buffers, the
/// counts, `Connected`/`Disconnected`. Fed by [`BridgeSource`] (or tests) with bytes.
#[derive(Debug)]
pub struct BridgeCore {
    settings: BridgeSettings,
    /// The listening address for messages (`unix:/run/sescd/tracker.sock`).
    listen: String,
    senders: HashMap<SenderKey, Sender>,
    stats: BridgeStats,
    connected: bool,
}

impl BridgeCore {
    pub fn new(settings: BridgeSettings, listen: &Listen) -> BridgeCore {
        BridgeCore {
            settings,
            listen: listen.to_string(),
            senders: HashMap::new(),
            stats: BridgeStats::default(),
            connected: false,
        }
    }

    pub fn stats(&self) -> &BridgeStats {
        &self.stats
    }

    /// Whether a sender streams now (a frame within the silence timeout).
    pub fn is_connected(&self) -> bool {
        self.connected
    }

    fn desc(&self, key: SenderKey) -> String {
        match key {
            SenderKey::Unix(id) => format!("{} (client {id})", self.listen),
            SenderKey::Udp(peer) => format!("{} from {peer}", self.listen),
        }
    }

    /// A Unix client connected.
    pub fn opened(&mut self, key: SenderKey, now: f64) {
        let s = Sender::new(self.desc(key), self.settings.max_line_bytes, now);
        tracing::debug!("bridge: {} connected", s.desc);
        self.senders.insert(key, s);
        self.update_counts();
    }

    /// Bytes from a Unix client (any split of its stream).
    pub fn data(&mut self, key: SenderKey, bytes: &[u8], now: f64, out: &mut Vec<SkeletonEvent>) {
        let Some(mut s) = self.senders.remove(&key) else {
            return;
        };
        s.last_input_t = now;
        let mut framed = Vec::new();
        s.framer.push(bytes, &mut framed);
        for f in framed {
            self.framed(&mut s, f, now, out);
        }
        self.senders.insert(key, s);
        self.update_counts();
    }

    /// A Unix client closed (or its read failed: `error`).
    pub fn closed(
        &mut self,
        key: SenderKey,
        error: Option<&str>,
        now: f64,
        out: &mut Vec<SkeletonEvent>,
    ) {
        let Some(mut s) = self.senders.remove(&key) else {
            return;
        };
        let mut framed = Vec::new();
        s.framer.finish(&mut framed);
        for f in framed {
            self.framed(&mut s, f, now, out);
        }
        s.flush_summary(now);
        match error {
            Some(e) => tracing::info!("bridge: {}: read failed: {e}", s.who()),
            None => tracing::debug!("bridge: {} closed the connection", s.who()),
        }
        if s.streaming {
            let reason = match error {
                Some(e) => format!("{}: read failed: {e}", s.who()),
                None => format!("{} closed the connection", s.who()),
            };
            self.stop_streaming(&mut s, reason, out);
        }
        self.update_counts();
    }

    /// One UDP datagram: one or more lines.
    pub fn datagram(
        &mut self,
        peer: SocketAddr,
        bytes: &[u8],
        now: f64,
        out: &mut Vec<SkeletonEvent>,
    ) {
        if !peer.ip().is_loopback() {
            // cannot happen on a loopback socket; refused anyway
            *self
                .stats
                .bad_lines
                .entry(BadReason::NotLoopback.name())
                .or_default() += 1;
            tracing::warn!("bridge: datagram from {peer} refused: not from this machine");
            return;
        }
        let key = SenderKey::Udp(peer);
        let mut s = match self.senders.remove(&key) {
            Some(s) => s,
            None => {
                self.forget_old_udp_senders();
                let s = Sender::new(self.desc(key), self.settings.max_line_bytes, now);
                tracing::debug!("bridge: new sender {}", s.desc);
                s
            }
        };
        s.last_input_t = now;
        let mut lines: Vec<&[u8]> = bytes.split(|&b| b == b'\n').collect();
        if lines.last().is_some_and(|l| l.is_empty()) {
            lines.pop();
        }
        for line in lines {
            let f = if line.len() > self.settings.max_line_bytes {
                Framed::TooLong(line.len())
            } else {
                let line = line.strip_suffix(b"\r").unwrap_or(line);
                Framed::Line(line.to_vec())
            };
            self.framed(&mut s, f, now, out);
        }
        self.senders.insert(key, s);
        self.update_counts();
    }

    /// Time passed: silent senders stop streaming, summaries of unlogged bad lines are due.
    pub fn tick(&mut self, now: f64, out: &mut Vec<SkeletonEvent>) {
        let timeout = self.settings.silence_timeout_s;
        let silent: Vec<SenderKey> = self
            .senders
            .iter()
            .filter(|(_, s)| s.streaming && now - s.last_frame_t >= timeout)
            .map(|(k, _)| *k)
            .collect();
        for key in silent {
            if let Some(mut s) = self.senders.remove(&key) {
                let reason = format!("no frames from {} for {timeout} s", s.who());
                self.stop_streaming(&mut s, reason, out);
                self.senders.insert(key, s);
            }
        }
        for s in self.senders.values_mut() {
            if s.unlogged_bad > 0 && now - s.last_summary_t >= BAD_SUMMARY_INTERVAL_S {
                s.flush_summary(now);
            }
        }
        self.update_counts();
    }

    fn forget_old_udp_senders(&mut self) {
        let udp: Vec<(SenderKey, f64, bool)> = self
            .senders
            .iter()
            .filter(|(k, _)| matches!(k, SenderKey::Udp(_)))
            .map(|(k, s)| (*k, s.last_input_t, s.streaming))
            .collect();
        if udp.len() < MAX_UDP_SENDERS {
            return;
        }
        if let Some((key, _, _)) = udp
            .iter()
            .filter(|(_, _, streaming)| !streaming)
            .min_by(|a, b| a.1.total_cmp(&b.1))
        {
            self.senders.remove(key);
        }
    }

    fn update_counts(&mut self) {
        self.stats.senders = self.senders.len();
        self.stats.streaming = self.senders.values().filter(|s| s.streaming).count();
    }

    fn stop_streaming(&mut self, s: &mut Sender, reason: String, out: &mut Vec<SkeletonEvent>) {
        s.streaming = false;
        let others = self.senders.values().any(|o| o.streaming);
        if others {
            tracing::info!("bridge: {reason} (other senders still streaming)");
        } else if self.connected {
            self.connected = false;
            out.push(SkeletonEvent::Disconnected(reason));
        }
    }

    /// Counts and (rate limited) logs a refused line or part of one.
    fn bad(&mut self, s: &mut Sender, bad: &BadLine, whole_line: bool) {
        let map = if whole_line {
            &mut self.stats.bad_lines
        } else {
            &mut self.stats.dropped
        };
        *map.entry(bad.reason.name()).or_default() += 1;
        if s.logged_bad < LOGGED_BAD_LINES {
            s.logged_bad += 1;
            let more = if s.logged_bad == LOGGED_BAD_LINES {
                "; further ones are counted and summarised"
            } else {
                ""
            };
            tracing::warn!(
                "bridge: {} line {}: {}: {}{more}",
                s.desc,
                s.line_no,
                bad.reason.name(),
                bad.detail
            );
        } else {
            s.unlogged_bad += 1;
        }
    }

    fn framed(&mut self, s: &mut Sender, f: Framed, now: f64, out: &mut Vec<SkeletonEvent>) {
        match f {
            Framed::TooLong(n) => {
                s.line_no += 1;
                self.stats.lines += 1;
                let bad = BadLine::new(
                    BadReason::TooLong,
                    format!(
                        "line of {n}+ bytes refused (max_line_bytes = {}); the stream carries on after it",
                        self.settings.max_line_bytes
                    ),
                );
                self.bad(s, &bad, true);
            }
            Framed::Line(line) => {
                if line.iter().all(u8::is_ascii_whitespace) {
                    return;
                }
                s.line_no += 1;
                self.stats.lines += 1;
                match parse_line(&line) {
                    Err(bad) => self.bad(s, &bad, true),
                    Ok(Message::Hello {
                        tracker,
                        conventions,
                    }) => {
                        if tracker.is_some() {
                            s.tracker = tracker;
                        }
                        s.hello = conventions;
                        tracing::info!(
                            "bridge: hello from {} (mapping {}, units {}, axes {})",
                            s.who(),
                            s.hello.mapping.unwrap_or(self.settings.mapping).name(),
                            s.hello.units.unwrap_or(self.settings.units).name(),
                            s.hello.axes.unwrap_or(self.settings.axes).name()
                        );
                    }
                    Ok(Message::Skeleton(msg)) => self.skeleton(s, &msg, now, out),
                }
            }
        }
    }

    fn skeleton(
        &mut self,
        s: &mut Sender,
        msg: &SkeletonMessage,
        now: f64,
        out: &mut Vec<SkeletonEvent>,
    ) {
        let defaults = Conventions {
            mapping: Some(self.settings.mapping),
            units: Some(self.settings.units),
            axes: Some(self.settings.axes),
            swap_left_right: Some(self.settings.swap_left_right),
        };
        let c = msg.conventions.or(&s.hello).or(&defaults);
        let mapping = c.mapping.unwrap_or(Mapping::Canonical);
        let conv = Resolved {
            mapping,
            metres_per_unit: c.units.unwrap_or(Units::Native).metres_per_unit(mapping),
            axes: c.axes.unwrap_or(Axes::Native),
            swap: c.swap_left_right.unwrap_or(false),
        };
        let mut issues = msg.issues.clone();
        let frame = build_frame(msg, conv, now, &mut issues);
        for bad in &issues {
            self.bad(s, bad, false);
        }
        self.check_plausible(s, &frame);
        self.stats.frames += 1;
        s.last_frame_t = now;
        if !s.streaming {
            s.streaming = true;
            if self.senders.values().any(|o| o.streaming) {
                tracing::warn!(
                    "bridge: {} streams while another sender does: their frames interleave",
                    s.who()
                );
            }
            self.connected = true;
            out.push(SkeletonEvent::Connected(s.who()));
        }
        out.push(SkeletonEvent::Skeleton(frame));
    }

    /// Warns once per sender when the frames look like wrong units or axes.
    fn check_plausible(&mut self, s: &mut Sender, frame: &SkeletonFrame) {
        if !s.warned_range {
            let far = frame
                .joints
                .iter()
                .flatten()
                .any(|p| p.iter().any(|c| c.abs() > 20.0));
            let behind = frame.joints.iter().flatten().any(|p| p[2] < 0.0);
            if far || behind {
                s.warned_range = true;
                tracing::warn!(
                    "bridge: {}: joints {} the camera: check units and axes (docs/bridge.md)",
                    s.who(),
                    if far { "more than 20 m from" } else { "behind" }
                );
            }
        }
        if let Some(away) = faces_away(frame) {
            if away {
                self.stats.facing_away_frames += 1;
                s.facing_away += 1;
            }
            s.facing_checked += 1;
            if !s.warned_facing
                && s.facing_checked >= FACING_CHECK_FRAMES
                && s.facing_away * 2 > s.facing_checked
            {
                s.warned_facing = true;
                tracing::warn!(
                    "bridge: {}: the subject seems to face away from the camera in most frames; \
                     if they face it, left and right are swapped (swap_left_right) or x is \
                     mirrored (axes)",
                    s.who()
                );
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The source: sockets

/// What the socket tasks hand to the decoder.
enum Input {
    Opened(u64),
    Data(u64, Vec<u8>),
    Closed(u64, Option<String>),
    Datagram(SocketAddr, Vec<u8>),
    Refused(String),
}

/// Shared, readable counts for status while the source runs on its thread.
#[derive(Debug, Clone, Default)]
pub struct BridgeStatsHandle(Arc<Mutex<BridgeStats>>);

impl BridgeStatsHandle {
    pub fn snapshot(&self) -> BridgeStats {
        self.0.lock().map(|s| s.clone()).unwrap_or_default()
    }
}

/// The external-tracker bridge as a skeleton source.
pub struct BridgeSource {
    core: BridgeCore,
    listen: Listen,
    clock: Box<dyn Clock>,
    runtime: Option<tokio::runtime::Runtime>,
    rx: mpsc::Receiver<Input>,
    // keeps `rx` open whatever the tasks do
    _tx: mpsc::Sender<Input>,
    socket_path: Option<PathBuf>,
    shared: BridgeStatsHandle,
}

impl BridgeSource {
    /// Binds the socket of `settings.listen`: a Unix socket (its directory created, a stale
    /// socket file replaced, a live one refused, mode `socket_mode`) or a loopback UDP socket.
    pub fn bind(
        settings: &BridgeSettings,
        clock: impl Clock + 'static,
    ) -> Result<BridgeSource, BridgeError> {
        let listen = settings.validate()?;
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_io()
            .enable_time()
            .build()
            .map_err(|e| BridgeError::Io {
                what: "cannot start the socket runtime".into(),
                source: e,
            })?;
        let (tx, rx) = mpsc::channel(INPUT_CAPACITY);
        let _guard = runtime.enter();
        let (listen, socket_path) = match listen {
            Listen::Unix(path) => {
                let std_listener =
                    crate::server::bind(&path, settings.socket_mode).map_err(|e| {
                        BridgeError::Io {
                            what: "cannot listen".into(),
                            source: e,
                        }
                    })?;
                let listener = tokio::net::UnixListener::from_std(std_listener).map_err(|e| {
                    BridgeError::Io {
                        what: format!("{}: cannot register the socket", path.display()),
                        source: e,
                    }
                })?;
                runtime.spawn(accept_loop(
                    listener,
                    tx.clone(),
                    Arc::new(AtomicUsize::new(0)),
                    settings.max_clients,
                ));
                (Listen::Unix(path.clone()), Some(path))
            }
            Listen::Udp(addr) => {
                let io = |what: String| move |e| BridgeError::Io { what, source: e };
                let sock = std::net::UdpSocket::bind(addr)
                    .map_err(io(format!("cannot bind udp:{addr}")))?;
                sock.set_nonblocking(true)
                    .map_err(io(format!("udp:{addr}: cannot set non-blocking")))?;
                let local = sock
                    .local_addr()
                    .map_err(io(format!("udp:{addr}: no local address")))?;
                let sock = tokio::net::UdpSocket::from_std(sock)
                    .map_err(io(format!("udp:{addr}: cannot register the socket")))?;
                runtime.spawn(udp_loop(sock, tx.clone()));
                (Listen::Udp(local), None)
            }
        };
        drop(_guard);
        tracing::info!("bridge: listening on {listen}");
        Ok(BridgeSource {
            core: BridgeCore::new(settings.clone(), &listen),
            listen,
            clock: Box::new(clock),
            runtime: Some(runtime),
            rx,
            _tx: tx,
            socket_path,
            shared: BridgeStatsHandle::default(),
        })
    }

    /// Where it listens (for UDP with port 0: the port the system chose).
    pub fn local_addr(&self) -> &Listen {
        &self.listen
    }

    pub fn stats(&self) -> BridgeStats {
        self.core.stats().clone()
    }

    /// The counts, readable from another thread while the source runs.
    pub fn stats_handle(&self) -> BridgeStatsHandle {
        self.shared.clone()
    }

    fn handle(&mut self, input: Input, out: &mut Vec<SkeletonEvent>) {
        let now = self.clock.now_s();
        match input {
            Input::Opened(id) => self.core.opened(SenderKey::Unix(id), now),
            Input::Data(id, bytes) => self.core.data(SenderKey::Unix(id), &bytes, now, out),
            Input::Closed(id, err) => {
                self.core
                    .closed(SenderKey::Unix(id), err.as_deref(), now, out)
            }
            Input::Datagram(peer, bytes) => self.core.datagram(peer, &bytes, now, out),
            Input::Refused(why) => {
                self.core.stats.refused_clients += 1;
                tracing::warn!("bridge: {why}");
            }
        }
    }
}

fn remove_socket(path: &Path) {
    use std::os::unix::fs::FileTypeExt;
    if std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_socket()) {
        if let Err(e) = std::fs::remove_file(path) {
            tracing::debug!("bridge: {}: cannot remove the socket: {e}", path.display());
        }
    }
}

impl SkeletonSource for BridgeSource {
    fn name(&self) -> String {
        "bridge".to_string()
    }

    fn poll(&mut self, timeout: Duration, out: &mut Vec<SkeletonEvent>) -> bool {
        // a huge timeout waits for events, it does not overflow
        let deadline = Instant::now()
            .checked_add(timeout)
            .unwrap_or_else(|| Instant::now() + Duration::from_secs(365 * 86_400));
        loop {
            let Some(runtime) = self.runtime.as_ref() else {
                return false;
            };
            let remaining = deadline.saturating_duration_since(Instant::now());
            let rx = &mut self.rx;
            let first =
                runtime.block_on(async { tokio::time::timeout(remaining, rx.recv()).await });
            if let Ok(Some(input)) = first {
                self.handle(input, out);
                while let Ok(input) = self.rx.try_recv() {
                    self.handle(input, out);
                }
            }
            let now = self.clock.now_s();
            self.core.tick(now, out);
            if let Ok(mut shared) = self.shared.0.lock() {
                shared.clone_from(&self.core.stats);
            }
            if !out.is_empty() || Instant::now() >= deadline {
                return true;
            }
        }
    }

    fn close(&mut self) {
        // dropping the runtime drops the listener, the connections and their tasks
        self.runtime.take();
        if let Some(path) = self.socket_path.take() {
            remove_socket(&path);
        }
    }
}

impl Drop for BridgeSource {
    fn drop(&mut self) {
        self.close();
    }
}

async fn accept_loop(
    listener: tokio::net::UnixListener,
    tx: mpsc::Sender<Input>,
    live: Arc<AtomicUsize>,
    max_clients: usize,
) {
    let mut next_id = 1u64;
    loop {
        match listener.accept().await {
            Ok((stream, _)) => {
                if live.load(Ordering::Acquire) >= max_clients {
                    drop(stream);
                    let why = format!("a client refused: {max_clients} connected (max_clients)");
                    if tx.send(Input::Refused(why)).await.is_err() {
                        return;
                    }
                    continue;
                }
                live.fetch_add(1, Ordering::AcqRel);
                let id = next_id;
                next_id += 1;
                if tx.send(Input::Opened(id)).await.is_err() {
                    return;
                }
                tokio::spawn(read_loop(stream, id, tx.clone(), Arc::clone(&live)));
            }
            Err(e) => {
                // EMFILE and the like: wait instead of spinning
                tracing::warn!("bridge: accept failed: {e}");
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
    }
}

async fn read_loop(
    mut stream: tokio::net::UnixStream,
    id: u64,
    tx: mpsc::Sender<Input>,
    live: Arc<AtomicUsize>,
) {
    let mut buf = vec![0u8; 16 * 1024];
    let error = loop {
        match stream.read(&mut buf).await {
            Ok(0) => break None,
            Ok(n) => {
                if tx.send(Input::Data(id, buf[..n].to_vec())).await.is_err() {
                    break None;
                }
            }
            Err(e) => break Some(e.to_string()),
        }
    };
    live.fetch_sub(1, Ordering::AcqRel);
    let _ = tx.send(Input::Closed(id, error)).await;
}

async fn udp_loop(sock: tokio::net::UdpSocket, tx: mpsc::Sender<Input>) {
    let mut buf = vec![0u8; 64 * 1024];
    loop {
        match sock.recv_from(&mut buf).await {
            Ok((n, peer)) => {
                if tx
                    .send(Input::Datagram(peer, buf[..n].to_vec()))
                    .await
                    .is_err()
                {
                    return;
                }
            }
            Err(e) => {
                tracing::debug!("bridge: udp receive failed: {e}");
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::io::Write;
    use std::os::unix::net::UnixStream;

    use proptest::prelude::*;

    use super::*;
    use crate::daemon::clock::MonotonicClock;
    use crate::daemon::skeleton::SkeletonSourceTask;
    use crate::daemon::source::{spawn_source, SampleSink, SourceEvent, StopFlag};

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9)
    }

    fn unix_settings(dir: &Path) -> BridgeSettings {
        BridgeSettings {
            listen: format!("unix:{}", dir.join("run/sesc/tracker.sock").display()),
            ..BridgeSettings::default()
        }
    }

    fn socket_path(src: &BridgeSource) -> PathBuf {
        match src.local_addr() {
            Listen::Unix(p) => p.clone(),
            Listen::Udp(_) => unreachable!(),
        }
    }

    /// Polls until `done` holds for what came out, or `limit` passes.
    fn collect(
        src: &mut BridgeSource,
        limit: Duration,
        done: impl Fn(&[SkeletonEvent]) -> bool,
    ) -> Vec<SkeletonEvent> {
        let end = Instant::now() + limit;
        let mut got = Vec::new();
        while !done(&got) && Instant::now() < end {
            assert!(src.poll(Duration::from_millis(50), &mut got));
        }
        got
    }

    fn frames(events: &[SkeletonEvent]) -> Vec<&SkeletonFrame> {
        events
            .iter()
            .filter_map(|e| match e {
                SkeletonEvent::Skeleton(f) => Some(f),
                _ => None,
            })
            .collect()
    }

    fn count_frames(events: &[SkeletonEvent]) -> usize {
        frames(events).len()
    }

    const NITE_FRAME: &str = r#"{"type":"skeleton","t":12.5,"joints":{"HEAD":[10,620,2500],"NECK":[0,420,2500],"TORSO":[0,150,2500],"LEFT_SHOULDER":[-190,400,2500],"LEFT_ELBOW":[-220,120,2500],"LEFT_HAND":[-230,-180,2480],"RIGHT_SHOULDER":[190,400,2500],"RIGHT_ELBOW":[220,120,2500],"RIGHT_HAND":[230,-180,2480],"LEFT_HIP":[-100,-80,2500],"LEFT_KNEE":[-100,-520,2480],"LEFT_FOOT":[-100,-970,2450],"RIGHT_HIP":[100,-80,2500],"RIGHT_KNEE":[100,-520,2480],"RIGHT_FOOT":[100,-970,2450]},"confidence":{"HEAD":0.9,"LEFT_HAND":0.5}}"#;

    // --- settings and addresses

    #[test]
    fn listen_addresses_parse_and_non_loopback_udp_is_refused() {
        assert_eq!(
            Listen::parse("unix:/run/sescd/tracker.sock").unwrap(),
            Listen::Unix("/run/sescd/tracker.sock".into())
        );
        assert_eq!(
            Listen::parse("udp:127.0.0.1:7789").unwrap(),
            Listen::Udp("127.0.0.1:7789".parse().unwrap())
        );
        assert!(Listen::parse("udp:[::1]:7789").is_ok());
        for bad in ["udp:0.0.0.0:7789", "udp:192.168.1.20:7789", "udp:[::]:7789"] {
            let e = Listen::parse(bad).unwrap_err().to_string();
            assert!(e.contains("not a loopback address"), "{bad}: {e}");
        }
        for bad in [
            "udp:localhost:7789",
            "tcp:127.0.0.1:1",
            "unix:",
            "",
            "udp:127.0.0.1",
        ] {
            assert!(Listen::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn settings_from_toml_default_and_refuse_unknown_keys() {
        let s: BridgeSettings = toml::from_str("").unwrap();
        assert_eq!(s, BridgeSettings::default());
        assert_eq!(s.listen, "unix:/run/sescd/tracker.sock");
        let s: BridgeSettings = toml::from_str(
            "listen = \"udp:127.0.0.1:7789\"\nmapping = \"azure_kinect\"\nunits = \"mm\"\n\
             axes = \"x_right_y_down\"\nmax_line_bytes = 4096\nsilence_timeout_s = 0.5\n",
        )
        .unwrap();
        assert_eq!(s.mapping, Mapping::AzureKinect);
        assert_eq!(s.axes, Axes::XRightYDown);
        assert!(s.validate().is_ok());
        assert!(toml::from_str::<BridgeSettings>("listne = \"x\"").is_err());
        assert!(toml::from_str::<BridgeSettings>("mapping = \"openpose\"").is_err());
        let bad = BridgeSettings {
            silence_timeout_s: 0.0,
            ..BridgeSettings::default()
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("silence_timeout_s"));
    }

    #[test]
    fn a_non_loopback_address_is_refused_at_bind() {
        let settings = BridgeSettings {
            listen: "udp:0.0.0.0:0".into(),
            ..BridgeSettings::default()
        };
        let e = BridgeSource::bind(&settings, MonotonicClock::new())
            .err()
            .expect("refused");
        assert!(matches!(e, BridgeError::Listen(_)));
        assert!(e
            .to_string()
            .contains("must not take skeletons from the network"));
    }

    // --- the line parser and the conversions

    fn core() -> BridgeCore {
        BridgeCore::new(
            BridgeSettings::default(),
            &Listen::Unix("/test.sock".into()),
        )
    }

    fn feed(core: &mut BridgeCore, lines: &str) -> Vec<SkeletonEvent> {
        let mut out = Vec::new();
        core.opened(SenderKey::Unix(1), 0.0);
        core.data(SenderKey::Unix(1), lines.as_bytes(), 1.0, &mut out);
        out
    }

    #[test]
    fn nite2_millimetres_become_canonical_metres() {
        let mut c = core();
        let out = feed(
            &mut c,
            &format!("{{\"type\":\"hello\",\"version\":1,\"tracker\":\"NiTE 2.2\",\"mapping\":\"nite2\"}}\n{NITE_FRAME}\n"),
        );
        assert_eq!(
            out[0],
            SkeletonEvent::Connected("NiTE 2.2 over unix:/test.sock (client 1)".into())
        );
        let f = frames(&out)[0];
        assert_eq!(f.t, 1.0);
        assert_eq!(f.device_t, Some(12.5));
        assert!(close(f.joint(Joint::Head).unwrap(), [0.01, 0.62, 2.5]));
        assert!(close(
            f.joint(Joint::LeftShoulder).unwrap(),
            [-0.19, 0.40, 2.5]
        ));
        assert_eq!(f.confidence[Joint::Head.index()], Some(0.9));
        assert_eq!(f.confidence[Joint::LeftHand.index()], Some(0.5));
        // NiTE has no wrists or ankles: none are invented
        assert_eq!(f.joint(Joint::LeftWrist), None);
        assert_eq!(f.joint(Joint::Pelvis), None);
        assert_eq!(faces_away(f), Some(false));
        assert_eq!(c.stats().frames, 1);
        assert!(c.stats().bad_lines.is_empty() && c.stats().dropped.is_empty());
    }

    #[test]
    fn azure_axes_and_derived_torso() {
        let mut c = core();
        let out = feed(
            &mut c,
            "{\"type\":\"skeleton\",\"mapping\":\"azure_kinect\",\"joints\":{\
             \"SHOULDER_LEFT\":[200,-400,2500],\"SHOULDER_RIGHT\":[-200,-400,2500],\
             \"HIP_LEFT\":[100,80,2500],\"HIP_RIGHT\":[-100,80,2500],\"PELVIS\":[0,60,2500],\
             \"K4ABT_JOINT_WRIST_LEFT\":[250,100,2400],\"EYE_LEFT\":[30,-600,2400]}}\n",
        );
        let f = frames(&out)[0];
        // x right, y down (mm) → ours: −x, −y, metres
        assert!(close(
            f.joint(Joint::LeftShoulder).unwrap(),
            [-0.2, 0.4, 2.5]
        ));
        assert!(close(f.joint(Joint::Pelvis).unwrap(), [0.0, -0.06, 2.5]));
        assert!(close(
            f.joint(Joint::LeftWrist).unwrap(),
            [-0.25, -0.1, 2.4]
        ));
        // derived: neck from the shoulders, torso from shoulders and hips, hand from the wrist
        assert!(close(f.joint(Joint::Neck).unwrap(), [0.0, 0.4, 2.5]));
        assert!(close(f.joint(Joint::Torso).unwrap(), [0.0, 0.16, 2.5]));
        assert!(close(f.joint(Joint::LeftHand).unwrap(), [-0.25, -0.1, 2.4]));
        assert_eq!(faces_away(f), Some(false));
        assert!(c.stats().dropped.is_empty(), "{:?}", c.stats());
    }

    #[test]
    fn kinect_v2_and_mediapipe_mappings() {
        let mut c = core();
        let out = feed(
            &mut c,
            "{\"type\":\"skeleton\",\"mapping\":\"kinect_v2\",\"joints\":{\"SpineShoulder\":[0,0.4,2],\
             \"Neck\":[0,0.5,2],\"SpineBase\":[0,-0.1,2],\"AnkleLeft\":[-0.1,-0.9,2],\"HandTipLeft\":[0,0,1]}}\n\
             {\"type\":\"skeleton\",\"mapping\":\"mediapipe\",\"units\":\"m\",\"joints\":{\"7\":[0.08,-0.6,2],\
             \"right_ear\":[-0.08,-0.6,2],\"0\":[0,-0.58,1.9],\"11\":[0.19,-0.4,2],\"12\":[-0.19,-0.4,2],\
             \"left_wrist\":[0.23,0.12,2],\"27\":[0.1,0.92,2],\"31\":[0.1,0.97,1.9],\"33\":[0,0,0]}}\n",
        );
        let f = frames(&out);
        assert!(close(f[0].joint(Joint::Neck).unwrap(), [0.0, 0.4, 2.0]));
        assert!(close(f[0].joint(Joint::Pelvis).unwrap(), [0.0, -0.1, 2.0]));
        assert!(close(
            f[0].joint(Joint::LeftFoot).unwrap(),
            [-0.1, -0.9, 2.0]
        ));
        // mediapipe: image axes; head = mid-ears; hand ← wrist; foot ← ankle
        let m = f[1];
        assert!(close(m.joint(Joint::Head).unwrap(), [0.0, 0.6, 2.0]));
        assert!(close(
            m.joint(Joint::LeftShoulder).unwrap(),
            [-0.19, 0.4, 2.0]
        ));
        assert!(close(m.joint(Joint::Neck).unwrap(), [0.0, 0.4, 2.0]));
        assert!(close(
            m.joint(Joint::LeftHand).unwrap(),
            [-0.23, -0.12, 2.0]
        ));
        assert!(close(
            m.joint(Joint::LeftAnkle).unwrap(),
            [-0.1, -0.92, 2.0]
        ));
        assert!(close(m.joint(Joint::LeftFoot).unwrap(), [-0.1, -0.92, 2.0]));
        // "33" is no MediaPipe landmark: counted, the rest kept
        assert_eq!(c.stats().dropped.get("unknown_joint"), Some(&1));
    }

    #[test]
    fn swapped_sides_and_mirrored_axes() {
        let mut c = core();
        let out = feed(
            &mut c,
            "{\"type\":\"skeleton\",\"swap_left_right\":true,\"axes\":\"x_right_y_up\",\"joints\":\
             {\"left_shoulder\":[0.2,0.4,2],\"left_hand\":[0.3,-0.2,2],\"head\":[0.01,0.6,2]}}\n",
        );
        let f = frames(&out)[0];
        assert!(close(
            f.joint(Joint::RightShoulder).unwrap(),
            [-0.2, 0.4, 2.0]
        ));
        assert!(close(f.joint(Joint::RightHand).unwrap(), [-0.3, -0.2, 2.0]));
        assert!(close(f.joint(Joint::Head).unwrap(), [-0.01, 0.6, 2.0]));
        assert_eq!(f.joint(Joint::LeftShoulder), None);
    }

    #[test]
    fn bad_parts_of_a_line_cost_only_those_parts() {
        let mut c = core();
        let out = feed(
            &mut c,
            "{\"type\":\"skeleton\",\"t\":\"soon\",\"joints\":{\"head\":[0,0.6,2],\"left_hand\":[NaN,0,2],\
             \"right_hand\":[1,2],\"tail\":[0,0,2],\"neck\":null,\"left_knee\":[1e308,0,-Infinity]},\
             \"confidence\":{\"head\":7}}\n",
        );
        let f = frames(&out)[0];
        assert!(close(f.joint(Joint::Head).unwrap(), [0.0, 0.6, 2.0]));
        assert_eq!(f.joint(Joint::LeftHand), None);
        assert_eq!(f.joint(Joint::RightHand), None);
        assert_eq!(f.joint(Joint::LeftKnee), None);
        assert_eq!(f.confidence[Joint::Head.index()], None);
        assert_eq!(f.device_t, None);
        let d = &c.stats().dropped;
        assert_eq!(d.get("bad_coordinate"), Some(&3), "{d:?}");
        assert_eq!(d.get("unknown_joint"), Some(&1));
        assert_eq!(d.get("bad_confidence"), Some(&1));
        assert_eq!(d.get("bad_time"), Some(&1));
        assert!(c.stats().bad_lines.is_empty());
    }

    #[test]
    fn whole_bad_lines_are_counted_by_reason() {
        let cases: [(&[u8], BadReason); 10] = [
            (b"not json", BadReason::NotJson),
            (b"[1,2,3]", BadReason::NotObject),
            (b"{\"joints\":{}}", BadReason::MissingType),
            (b"{\"type\":\"pose\"}", BadReason::UnknownType),
            (
                b"{\"type\":\"hello\",\"version\":2}",
                BadReason::UnsupportedVersion,
            ),
            (
                b"{\"type\":\"skeleton\",\"mapping\":\"openpose\",\"joints\":{}}",
                BadReason::UnknownMapping,
            ),
            (
                b"{\"type\":\"skeleton\",\"units\":\"in\",\"joints\":{}}",
                BadReason::UnknownUnits,
            ),
            (
                b"{\"type\":\"skeleton\",\"axes\":\"up\",\"joints\":{}}",
                BadReason::UnknownAxes,
            ),
            (
                b"{\"type\":\"skeleton\",\"joints\":[]}",
                BadReason::BadField,
            ),
            (b"{\"type\":\"skeleton\",\xff}", BadReason::NotUtf8),
        ];
        for (line, reason) in cases {
            assert_eq!(parse_line(line).unwrap_err().reason, reason, "{line:?}");
        }
        // NaN inside strings is left alone
        assert!(matches!(
            parse_line(br#"{"type":"hello","tracker":"NaN Infinity"}"#),
            Ok(Message::Hello { tracker: Some(t), .. }) if t == "NaN Infinity"
        ));
    }

    #[test]
    fn the_framer_refuses_long_lines_and_carries_on() {
        let mut f = LineFramer::new(10);
        let mut out = Vec::new();
        f.push(b"short\r\n0123456789ab", &mut out);
        f.push(b"cdef\nok\n", &mut out);
        f.push(b"tail", &mut out);
        f.finish(&mut out);
        assert_eq!(
            out,
            [
                Framed::Line(b"short".to_vec()),
                Framed::TooLong(12),
                Framed::Line(b"ok".to_vec()),
                Framed::Line(b"tail".to_vec()),
            ]
        );
    }

    #[test]
    fn a_mirrored_skeleton_is_noticed() {
        let mut c = core();
        let mut lines = String::new();
        for _ in 0..20 {
            // right and left exchanged: the subject seems to face away
            lines.push_str("{\"type\":\"skeleton\",\"joints\":{\"left_shoulder\":[0.2,0.4,2],\
                \"right_shoulder\":[-0.2,0.4,2],\"left_hip\":[0.1,-0.1,2],\"right_hip\":[-0.1,-0.1,2]}}\n");
        }
        feed(&mut c, &lines);
        assert_eq!(c.stats().facing_away_frames, 20);
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(chunks in proptest::collection::vec(
            proptest::collection::vec(any::<u8>(), 0..200), 0..8)) {
            let mut c = BridgeCore::new(
                BridgeSettings { max_line_bytes: 256, ..BridgeSettings::default() },
                &Listen::Unix("/p.sock".into()),
            );
            let mut out = Vec::new();
            c.opened(SenderKey::Unix(1), 0.0);
            for (i, ch) in chunks.iter().enumerate() {
                let _ = parse_line(ch);
                c.data(SenderKey::Unix(1), ch, i as f64, &mut out);
                c.datagram("127.0.0.1:9".parse().unwrap(), ch, i as f64, &mut out);
                c.tick(i as f64 * 0.7, &mut out);
            }
            c.closed(SenderKey::Unix(1), None, 100.0, &mut out);
        }

        #[test]
        fn arbitrary_json_like_lines_never_panic(
            line in "\\{(\"(type|joints|t|mapping|units|axes|confidence|version|tracker|swap_left_right)\":(\"(hello|skeleton|nite2|mediapipe|mm|x_right_y_down|[a-zA-Z_0-9]{0,8})\"|-?[0-9]{1,4}(\\.[0-9]+)?(e[0-9]{1,3})?|NaN|-?Infinity|null|true|\\[[-0-9.,eNaI ]{0,20}\\]|\\{(\"[a-zA-Z_0-9]{1,14}\":\\[[-0-9.,eNaI ]{0,20}\\],?){0,4}\\}),?){0,6}\\}"
        ) {
            let _ = parse_line(line.as_bytes());
            let mut c = core();
            let _ = feed(&mut c, &format!("{line}\n"));
        }
    }

    // --- real sockets

    #[test]
    fn unix_client_nite_frames_come_out_in_metres() {
        let dir = tempfile::tempdir().unwrap();
        let mut src =
            BridgeSource::bind(&unix_settings(dir.path()), MonotonicClock::new()).unwrap();
        let path = socket_path(&src);
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o660);
        }
        let mut client = UnixStream::connect(&path).unwrap();
        writeln!(
            client,
            r#"{{"type":"hello","version":1,"tracker":"NiTE2","mapping":"nite2","units":"mm"}}"#
        )
        .unwrap();
        for _ in 0..3 {
            writeln!(client, "{NITE_FRAME}").unwrap();
        }
        let got = collect(&mut src, Duration::from_secs(5), |e| count_frames(e) == 3);
        assert!(
            matches!(&got[0], SkeletonEvent::Connected(d) if d.starts_with("NiTE2 over unix:"))
        );
        let f = frames(&got);
        assert_eq!(f.len(), 3);
        for w in f.windows(2) {
            assert!(w[1].t >= w[0].t);
        }
        assert_eq!(f[0].device_t, Some(12.5));
        assert!(close(
            f[0].joint(Joint::RightFoot).unwrap(),
            [0.1, -0.97, 2.45]
        ));
        assert_eq!(src.stats().frames, 3);
        src.close();
        assert!(!path.exists(), "the socket file is removed on close");
    }

    #[test]
    fn udp_on_loopback_with_azure_axes() {
        let settings = BridgeSettings {
            listen: "udp:127.0.0.1:0".into(),
            mapping: Mapping::AzureKinect,
            ..BridgeSettings::default()
        };
        let mut src = BridgeSource::bind(&settings, MonotonicClock::new()).unwrap();
        let Listen::Udp(addr) = *src.local_addr() else {
            unreachable!()
        };
        assert_ne!(addr.port(), 0);
        let client = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        // two lines in one datagram, then one more
        client
            .send_to(
                b"{\"type\":\"hello\",\"tracker\":\"k4abt\"}\n{\"type\":\"skeleton\",\"t\":0.033,\"joints\":{\"HEAD\":[100,-600,2000]}}\n",
                addr,
            )
            .unwrap();
        client
            .send_to(
                b"{\"type\":\"skeleton\",\"t\":0.066,\"joints\":{\"HEAD\":[110,-600,2000]}}",
                addr,
            )
            .unwrap();
        let got = collect(&mut src, Duration::from_secs(5), |e| count_frames(e) == 2);
        assert!(
            matches!(&got[0], SkeletonEvent::Connected(d) if d.contains("k4abt over udp:127.0.0.1:"))
        );
        let f = frames(&got);
        assert!(close(f[0].joint(Joint::Head).unwrap(), [-0.1, 0.6, 2.0]));
        assert!(close(f[1].joint(Joint::Head).unwrap(), [-0.11, 0.6, 2.0]));
        assert_eq!(f[1].device_t, Some(0.066));
    }

    #[test]
    fn bad_and_oversized_lines_beside_good_ones() {
        let dir = tempfile::tempdir().unwrap();
        let settings = BridgeSettings {
            max_line_bytes: 1024,
            ..unix_settings(dir.path())
        };
        let mut src = BridgeSource::bind(&settings, MonotonicClock::new()).unwrap();
        let mut client = UnixStream::connect(socket_path(&src)).unwrap();
        let good = |i: usize| {
            format!("{{\"type\":\"skeleton\",\"t\":{i},\"joints\":{{\"head\":[0,0.6,2]}}}}\n")
        };
        let mut stream = String::new();
        for i in 0..10 {
            stream.push_str(&good(i));
            match i % 5 {
                0 => stream.push_str("garbage\n"),
                1 => stream.push_str(&format!(
                    "{{\"type\":\"skeleton\",\"joints\":{{\"head\":[0,0,{}]}}}}\n",
                    "9".repeat(2000)
                )),
                2 => stream.push_str("{\"type\":\"launch\"}\n"),
                3 => stream.push_str("{\"type\":\"skeleton\",\"mapping\":\"xyz\",\"joints\":{}}\n"),
                _ => stream.push_str("\n\n"),
            }
        }
        client.write_all(stream.as_bytes()).unwrap();
        let got = collect(&mut src, Duration::from_secs(5), |e| count_frames(e) == 10);
        let f = frames(&got);
        let times: Vec<f64> = f.iter().map(|f| f.device_t.unwrap()).collect();
        assert_eq!(times, (0..10).map(|i| i as f64).collect::<Vec<_>>());
        let stats = src.stats();
        assert_eq!(stats.bad_lines.get("not_json"), Some(&2));
        assert_eq!(stats.bad_lines.get("too_long"), Some(&2));
        assert_eq!(stats.bad_lines.get("unknown_type"), Some(&2));
        assert_eq!(stats.bad_lines.get("unknown_mapping"), Some(&2));
        assert_eq!(stats.lines, 18);
        // the connection still works
        client.write_all(good(99).as_bytes()).unwrap();
        let more = collect(&mut src, Duration::from_secs(5), |e| count_frames(e) == 1);
        assert_eq!(frames(&more)[0].device_t, Some(99.0));
    }

    #[test]
    fn disconnect_reconnect_and_silence() {
        let dir = tempfile::tempdir().unwrap();
        let settings = BridgeSettings {
            silence_timeout_s: 0.3,
            ..unix_settings(dir.path())
        };
        let mut src = BridgeSource::bind(&settings, MonotonicClock::new()).unwrap();
        let path = socket_path(&src);
        let frame = "{\"type\":\"skeleton\",\"joints\":{\"head\":[0,0.6,2]}}\n";
        let is_disc = |e: &SkeletonEvent| matches!(e, SkeletonEvent::Disconnected(_));

        let mut a = UnixStream::connect(&path).unwrap();
        a.write_all(frame.as_bytes()).unwrap();
        let got = collect(&mut src, Duration::from_secs(5), |e| count_frames(e) == 1);
        assert!(matches!(got[0], SkeletonEvent::Connected(_)));
        drop(a);
        let got = collect(&mut src, Duration::from_secs(5), |e| e.iter().any(is_disc));
        assert!(
            matches!(got.last(), Some(SkeletonEvent::Disconnected(r)) if r.contains("closed the connection")),
            "{got:?}"
        );

        // reconnect: Connected again, then silence gives Disconnected
        let mut b = UnixStream::connect(&path).unwrap();
        writeln!(b, "{{\"type\":\"hello\",\"tracker\":\"again\"}}").unwrap();
        b.write_all(frame.as_bytes()).unwrap();
        let got = collect(&mut src, Duration::from_secs(5), |e| count_frames(e) == 1);
        assert!(matches!(&got[0], SkeletonEvent::Connected(d) if d.starts_with("again over")));
        let start = Instant::now();
        let got = collect(&mut src, Duration::from_secs(5), |e| e.iter().any(is_disc));
        assert!(
            matches!(got.last(), Some(SkeletonEvent::Disconnected(r)) if r.contains("no frames from again")),
            "{got:?}"
        );
        assert!(start.elapsed() >= Duration::from_millis(200));
        // frames again after the silence: Connected again
        b.write_all(frame.as_bytes()).unwrap();
        let got = collect(&mut src, Duration::from_secs(5), |e| count_frames(e) == 1);
        assert!(matches!(got[0], SkeletonEvent::Connected(_)));
    }

    #[test]
    fn a_stale_socket_is_replaced_and_poll_keeps_its_timeout() {
        let dir = tempfile::tempdir().unwrap();
        let settings = unix_settings(dir.path());
        let path = dir.path().join("run/sesc/tracker.sock");
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        // a socket file nobody listens on, as a crashed daemon leaves it
        drop(std::os::unix::net::UnixListener::bind(&path).unwrap());
        assert!(path.exists());
        let mut src = BridgeSource::bind(&settings, MonotonicClock::new()).unwrap();
        // a live one is not taken over
        let e = BridgeSource::bind(&settings, MonotonicClock::new())
            .err()
            .unwrap();
        assert!(e.to_string().contains("another daemon is listening"), "{e}");
        let start = Instant::now();
        let mut out = Vec::new();
        assert!(src.poll(Duration::from_millis(150), &mut out));
        let waited = start.elapsed();
        assert!(out.is_empty());
        assert!(
            waited >= Duration::from_millis(140) && waited < Duration::from_secs(1),
            "{waited:?}"
        );
    }

    #[test]
    fn runs_as_a_source_task() {
        let dir = tempfile::tempdir().unwrap();
        let src = BridgeSource::bind(&unix_settings(dir.path()), MonotonicClock::new()).unwrap();
        let path = socket_path(&src);
        let stats = src.stats_handle();
        let (sink, rx) = SampleSink::channel(64);
        let stop = StopFlag::new();
        let handle =
            spawn_source(Box::new(SkeletonSourceTask::new(src)), sink, stop.clone()).unwrap();
        let mut client = UnixStream::connect(&path).unwrap();
        for i in 0..5 {
            writeln!(
                client,
                "{{\"type\":\"skeleton\",\"t\":{i},\"joints\":{{\"head\":[0,0.6,2]}}}}"
            )
            .unwrap();
        }
        let mut got = Vec::new();
        let end = Instant::now() + Duration::from_secs(5);
        while got
            .iter()
            .filter(|e| matches!(e, SourceEvent::Skeleton(_)))
            .count()
            < 5
            && Instant::now() < end
        {
            if let Ok(e) = rx.recv_timeout(Duration::from_millis(100)) {
                got.push(e);
            }
        }
        stop.stop();
        handle.join().unwrap();
        assert!(matches!(&got[0], SourceEvent::Connected { source, .. } if source == "bridge"));
        assert_eq!(
            got.iter()
                .filter(|e| matches!(e, SourceEvent::Skeleton(_)))
                .count(),
            5
        );
        assert_eq!(stats.snapshot().frames, 5);
        assert!(!path.exists(), "closed by the task");
    }

    /// Whether python3 runs; on CI (`CI=true`) its absence fails the test instead.
    fn python3() -> bool {
        if std::process::Command::new("python3")
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
        {
            return true;
        }
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "python3 is missing on CI: the bridge client test cannot run"
        );
        eprintln!("note: python3 not found, skipping the bridge_client.py test");
        false
    }

    #[test]
    fn the_python_client_against_the_real_socket() {
        if !python3() {
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let mut src =
            BridgeSource::bind(&unix_settings(dir.path()), MonotonicClock::new()).unwrap();
        let path = socket_path(&src);
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/bridge_client.py");
        let mut child = std::process::Command::new("python3")
            .arg(&script)
            .arg("--connect")
            .arg(format!("unix:{}", path.display()))
            .args([
                "--demo",
                "--mapping",
                "nite2",
                "--tracker",
                "demo",
                "--rate",
                "200",
                "--count",
                "20",
            ])
            .spawn()
            .unwrap();
        let got = collect(&mut src, Duration::from_secs(20), |e| count_frames(e) == 20);
        let status = child.wait().unwrap();
        assert!(status.success());
        assert!(matches!(&got[0], SkeletonEvent::Connected(d) if d.starts_with("demo over")));
        let f = frames(&got);
        assert_eq!(f.len(), 20);
        // the demo stands 2.5 m away, head 0.62 m above the camera; NiTE mm became metres
        let head = f[0].joint(Joint::Head).unwrap();
        assert!(
            (head[1] - 0.62).abs() < 1e-6 && (head[2] - 2.5).abs() < 1e-6,
            "{head:?}"
        );
        assert!(f.iter().all(|f| faces_away(f) == Some(false)));
        assert_eq!(src.stats().dropped, BTreeMap::new());
        assert_eq!(src.stats().bad_lines, BTreeMap::new());
    }

    #[test]
    fn the_python_client_over_udp_as_an_azure_kinect() {
        if !python3() {
            return;
        }
        let settings = BridgeSettings {
            listen: "udp:127.0.0.1:0".into(),
            ..BridgeSettings::default()
        };
        let mut src = BridgeSource::bind(&settings, MonotonicClock::new()).unwrap();
        let addr = src.local_addr().to_string();
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/bridge_client.py");
        let status = std::process::Command::new("python3")
            .arg(&script)
            .args(["--connect", &addr, "--demo", "--mapping", "azure_kinect"])
            .args(["--rate", "500", "--count", "10"])
            .status()
            .unwrap();
        assert!(status.success());
        let got = collect(&mut src, Duration::from_secs(10), |e| count_frames(e) == 10);
        let f = frames(&got);
        assert_eq!(f.len(), 10);
        // mm in x right / y down came back as the demo's metres in our frame
        let ls = f[0].joint(Joint::LeftShoulder).unwrap();
        assert!(close(ls, [-0.19, 0.40, 2.5]), "{ls:?}");
        assert!(f.iter().all(|f| faces_away(f) == Some(false)));
        assert_eq!(src.stats().dropped, BTreeMap::new());
    }

    #[test]
    fn clients_beyond_max_clients_are_closed() {
        use std::io::Read;
        let dir = tempfile::tempdir().unwrap();
        let settings = BridgeSettings {
            max_clients: 1,
            ..unix_settings(dir.path())
        };
        let mut src = BridgeSource::bind(&settings, MonotonicClock::new()).unwrap();
        let path = socket_path(&src);
        let mut a = UnixStream::connect(&path).unwrap();
        a.write_all(b"{\"type\":\"skeleton\",\"joints\":{}}\n")
            .unwrap();
        collect(&mut src, Duration::from_secs(5), |e| count_frames(e) == 1);
        let mut b = UnixStream::connect(&path).unwrap();
        b.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut out = Vec::new();
        let end = Instant::now() + Duration::from_secs(5);
        while src.stats().refused_clients == 0 && Instant::now() < end {
            src.poll(Duration::from_millis(50), &mut out);
        }
        assert_eq!(src.stats().refused_clients, 1);
        let mut buf = [0u8; 8];
        assert_eq!(b.read(&mut buf).unwrap(), 0, "closed by the bridge");
        // the first client is unaffected (and a huge timeout returns with its frame)
        a.write_all(b"{\"type\":\"skeleton\",\"joints\":{}}\n")
            .unwrap();
        let mut got = Vec::new();
        assert!(src.poll(Duration::MAX, &mut got));
        assert_eq!(count_frames(&got), 1);
        a.write_all(b"{\"type\":\"skeleton\",\"joints\":{}}\n")
            .unwrap();
        let got = collect(&mut src, Duration::from_secs(5), |e| count_frames(e) == 1);
        assert_eq!(count_frames(&got), 1);
    }
}
