//! What the daemon reports, typed: command replies (`status` and the others) and the session
//! summaries kept in the store. Replies are serialised into the protocol's `result` value.

use serde::Serialize;

use crate::protocol::{DaemonState, Model};
use crate::recording::{CameraPose, CameraPoseEstimate};

/// The state machine's part of `status`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MachineStatus {
    pub state: DaemonState,
    pub subject: Option<String>,
    pub model: Option<Model>,
    pub literature: bool,
    pub has_profile: bool,
    pub postures_accepted: Option<usize>,
    pub t: f64,
}

/// Counters for `status`.
#[derive(Debug, Default, Clone, PartialEq, Serialize)]
pub(crate) struct PipelineCounters {
    pub board_samples: u64,
    pub skeleton_frames: u64,
    pub accel_samples: u64,
    pub ticks: u64,
    pub skeletons_without_camera_pose: u64,
    /// Store writes that failed (each logged): the store thread's count.
    pub store_errors: u64,
}

/// What a source is doing, as `status` shows it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SourceState {
    /// Getting ready (the Kinect's forest loading): nothing streams yet.
    Loading,
    Connected,
    /// Lost (a device retries by itself) or, with the reason in `detail`, stopped for good.
    Disconnected,
    /// A finite source (replay, simulated session) reached its end.
    Ended,
    /// Waiting for a peer (the bridge before its first tracker).
    Listening,
}

/// One source as `status` shows it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SourceStatus {
    pub source: String,
    pub state: SourceState,
    /// `state` is `connected` (kept for the clients that read it).
    pub connected: bool,
    pub detail: String,
    /// The source's own counts (the bridge: refused lines, frames and datagrams by reason).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub counters: Option<serde_json::Value>,
}

/// Where the camera pose in use comes from.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "from", rename_all = "snake_case")]
pub enum CameraStatus {
    /// Worked out from the scene by a skeleton source.
    Scene {
        rotation: [[f64; 3]; 3],
        translation_m: [f64; 3],
        height_above_floor_m: f64,
        pitch_degs: f64,
        roll_degs: f64,
        board_found: bool,
    },
    /// Given by the configuration or a recording's header.
    Configuration {
        rotation: [[f64; 3]; 3],
        translation_m: [f64; 3],
    },
}

impl CameraStatus {
    pub fn scene(pose: &CameraPose, e: &CameraPoseEstimate) -> CameraStatus {
        CameraStatus::Scene {
            rotation: pose.rotation,
            translation_m: pose.translation_m,
            height_above_floor_m: e.height_above_floor_m,
            pitch_degs: e.pitch_degs,
            roll_degs: e.roll_degs,
            board_found: e.board_found,
        }
    }

    pub fn configuration(pose: &CameraPose) -> CameraStatus {
        CameraStatus::Configuration {
            rotation: pose.rotation,
            translation_m: pose.translation_m,
        }
    }
}

/// The reply to `status` (and `select_subject`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Status {
    #[serde(flatten)]
    pub machine: MachineStatus,
    pub recording: Option<String>,
    pub counters: PipelineCounters,
    pub sources: Vec<SourceStatus>,
    pub camera: Option<CameraStatus>,
    /// The guided assessment running, if any.
    pub assessment: Option<crate::assessment::Progress>,
}

/// What a command answers.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Reply {
    Status(Box<Status>),
    /// The calibration and model commands answer with the machine's status.
    Machine(MachineStatus),
    RecordingStarted {
        recording: String,
    },
    RecordingStopped {
        recording: String,
        records: u64,
    },
    TareRequested {
        tare: String,
    },
    /// The store commands (subjects, identifications): their JSON as the web API gives it.
    Store(serde_json::Value),
    /// The assessment commands: the running one's progress (None: none runs any more).
    Assessment {
        assessment: Option<crate::assessment::Progress>,
    },
}

impl Reply {
    /// The protocol's `result`.
    pub fn to_value(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("replies always serialise")
    }
}

/// A session the subject left: its totals.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SessionTotals {
    pub duration_s: f64,
    pub ticks: u64,
    pub com_ticks: u64,
    pub mean_com_board_mm: [f64; 2],
    pub cop_path_mm: f64,
    pub model: Model,
    pub subject: Option<String>,
}

/// How a session ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum SessionEnd {
    /// The subject left.
    Left(SessionTotals),
    /// The daemon stopped first.
    Interrupted { ended_by: String },
}

/// A session's summary as the store keeps it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SessionSummary {
    #[serde(flatten)]
    pub end: SessionEnd,
    /// The session's recording, when it was recorded on its own.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recorded_records: Option<u64>,
}

impl SessionSummary {
    pub fn new(end: SessionEnd) -> SessionSummary {
        SessionSummary {
            end,
            recording: None,
            recorded_records: None,
        }
    }

    pub fn to_value(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("summaries always serialise")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn summaries_and_replies_keep_their_wire_form() {
        let s = SessionSummary {
            end: SessionEnd::Interrupted {
                ended_by: "daemon shutdown".into(),
            },
            recording: Some("/r.jsonl".into()),
            recorded_records: Some(3),
        };
        assert_eq!(
            s.to_value(),
            json!({"ended_by": "daemon shutdown", "recording": "/r.jsonl", "recorded_records": 3})
        );
        let r = Reply::RecordingStopped {
            recording: "/r.jsonl".into(),
            records: 3,
        };
        assert_eq!(r.to_value(), json!({"recording": "/r.jsonl", "records": 3}));
        let pose = CameraPose {
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            translation_m: [0.0, 1.0, 2.0],
        };
        assert_eq!(
            serde_json::to_value(CameraStatus::configuration(&pose)).unwrap(),
            json!({"from": "configuration", "rotation": pose.rotation,
                   "translation_m": pose.translation_m})
        );
    }
}
