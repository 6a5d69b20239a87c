//! The vocabulary every sesc crate shares (docs/spec/recording-format.md): the joints in their
//! canonical order, skeleton frames, board and accelerometer samples, the recording header and
//! the camera pose.
//!
//! These are plain values with serde derives and no other dependency: parsing and writing the
//! recording format live in the core's `recording` module, the devices in `drivers/`, so that
//! the drivers and the core name one joint, one frame and one pose the same way.

use serde::{Deserialize, Serialize};

pub mod vec3;

/// The `format` string every recording header carries.
pub const FORMAT_NAME: &str = "sesc-recording";
/// The major version this code reads and writes.
pub const FORMAT_VERSION: u64 = 1;

/// Default `[left-right, front-back]` distance between the board's sensor centres.
pub const DEFAULT_SENSOR_SPACING_MM: [f64; 2] = [433.0, 238.0];

/// Joints a recording may carry. The first 15 are the canonical OpenNI/NiTE joints, named for
/// the subject's own left and right; the rest are optional extras some trackers give.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Joint {
    Head,
    Neck,
    Torso,
    LeftShoulder,
    LeftElbow,
    LeftHand,
    RightShoulder,
    RightElbow,
    RightHand,
    LeftHip,
    LeftKnee,
    LeftFoot,
    RightHip,
    RightKnee,
    RightFoot,
    LeftWrist,
    RightWrist,
    LeftAnkle,
    RightAnkle,
    Pelvis,
    SpineChest,
}

/// Number of [`Joint`] variants (canonical and extras).
pub const JOINT_COUNT: usize = 21;

impl Joint {
    /// Every joint, in index order.
    pub const ALL: [Joint; JOINT_COUNT] = [
        Joint::Head,
        Joint::Neck,
        Joint::Torso,
        Joint::LeftShoulder,
        Joint::LeftElbow,
        Joint::LeftHand,
        Joint::RightShoulder,
        Joint::RightElbow,
        Joint::RightHand,
        Joint::LeftHip,
        Joint::LeftKnee,
        Joint::LeftFoot,
        Joint::RightHip,
        Joint::RightKnee,
        Joint::RightFoot,
        Joint::LeftWrist,
        Joint::RightWrist,
        Joint::LeftAnkle,
        Joint::RightAnkle,
        Joint::Pelvis,
        Joint::SpineChest,
    ];

    /// The 15 canonical joints.
    pub const CANONICAL: [Joint; 15] = [
        Joint::Head,
        Joint::Neck,
        Joint::Torso,
        Joint::LeftShoulder,
        Joint::LeftElbow,
        Joint::LeftHand,
        Joint::RightShoulder,
        Joint::RightElbow,
        Joint::RightHand,
        Joint::LeftHip,
        Joint::LeftKnee,
        Joint::LeftFoot,
        Joint::RightHip,
        Joint::RightKnee,
        Joint::RightFoot,
    ];

    /// The joint's name in the recording format (`left_shoulder`).
    pub fn name(self) -> &'static str {
        match self {
            Joint::Head => "head",
            Joint::Neck => "neck",
            Joint::Torso => "torso",
            Joint::LeftShoulder => "left_shoulder",
            Joint::LeftElbow => "left_elbow",
            Joint::LeftHand => "left_hand",
            Joint::RightShoulder => "right_shoulder",
            Joint::RightElbow => "right_elbow",
            Joint::RightHand => "right_hand",
            Joint::LeftHip => "left_hip",
            Joint::LeftKnee => "left_knee",
            Joint::LeftFoot => "left_foot",
            Joint::RightHip => "right_hip",
            Joint::RightKnee => "right_knee",
            Joint::RightFoot => "right_foot",
            Joint::LeftWrist => "left_wrist",
            Joint::RightWrist => "right_wrist",
            Joint::LeftAnkle => "left_ankle",
            Joint::RightAnkle => "right_ankle",
            Joint::Pelvis => "pelvis",
            Joint::SpineChest => "spine_chest",
        }
    }

    /// The joint of that name, or `None` for a name this code does not know (readers skip it).
    pub fn from_name(name: &str) -> Option<Joint> {
        Joint::ALL.iter().copied().find(|j| j.name() == name)
    }

    /// Position in [`Joint::ALL`], for indexing per-joint arrays.
    pub fn index(self) -> usize {
        self as usize
    }
}

/// Sex as given in the header (`"f"` or `"m"`); chooses the de Leva table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sex {
    Female,
    Male,
}

impl Sex {
    pub fn code(self) -> &'static str {
        match self {
            Sex::Female => "f",
            Sex::Male => "m",
        }
    }
}

/// The optional `subject` object of the header.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Subject {
    pub id: Option<String>,
    pub height_m: Option<f64>,
    pub mass_kg: Option<f64>,
    pub sex: Option<Sex>,
    pub birth_year: Option<i64>,
}

/// Which board edge the subject faces; decides which way is anterior in AP/ML reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SubjectFaces {
    /// The subject faces the TL/TR edge (+y is anterior). The default.
    #[default]
    Top,
    /// The subject faces the power-button edge (−y is anterior).
    Bottom,
}

impl SubjectFaces {
    pub fn code(self) -> &'static str {
        match self {
            SubjectFaces::Top => "top",
            SubjectFaces::Bottom => "bottom",
        }
    }
}

/// The header's `board` object.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardInfo {
    /// `[left-right, front-back]` distance between sensor centres, millimetres.
    pub sensor_spacing_mm: [f64; 2],
    pub subject_faces: SubjectFaces,
}

impl Default for BoardInfo {
    fn default() -> Self {
        BoardInfo {
            sensor_spacing_mm: DEFAULT_SENSOR_SPACING_MM,
            subject_faces: SubjectFaces::Top,
        }
    }
}

/// A rigid transform `p_board = rotation · p_camera + translation_m` (rotation row by row), as
/// in a recording header's `camera.pose_in_board` and the configuration's `[camera.pose_in_board]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraPose {
    pub rotation: [[f64; 3]; 3],
    pub translation_m: [f64; 3],
}

impl CameraPose {
    /// Maps a point from the camera frame to the board frame.
    pub fn camera_to_board(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        let t = &self.translation_m;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + t[2],
        ]
    }

    /// Gravity of magnitude `g_mps2` (board −z) seen in the camera frame, `Rᵀ·(0, 0, −g)`: what
    /// the camera's accelerometer reads in this pose (docs/spec/recording-format.md: pointing down).
    pub fn gravity_in_camera(&self, g_mps2: f64) -> [f64; 3] {
        let r = &self.rotation;
        [-g_mps2 * r[2][0], -g_mps2 * r[2][1], -g_mps2 * r[2][2]]
    }

    /// Maps a point from the board frame to the camera frame (the inverse transform).
    pub fn board_to_camera(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        let d = [
            p[0] - self.translation_m[0],
            p[1] - self.translation_m[1],
            p[2] - self.translation_m[2],
        ];
        // rotationᵀ · d
        [
            r[0][0] * d[0] + r[1][0] * d[1] + r[2][0] * d[2],
            r[0][1] * d[0] + r[1][1] * d[1] + r[2][1] * d[2],
            r[0][2] * d[0] + r[1][2] * d[1] + r[2][2] * d[2],
        ]
    }
}

/// The camera's pose worked out from the scene (gravity and the floor, and the board where it
/// was found), with what a person checks it by: the depth tracker makes it, the daemon's
/// pipeline uses it when the configuration gives no pose, `status` and `sesc devices` show it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraPoseEstimate {
    pub pose: CameraPose,
    /// Height of the camera's optical centre above the floor (m).
    pub height_above_floor_m: f64,
    /// Camera pitch and roll from the vertical (degrees): pitch positive looking down, roll
    /// positive when the camera's +x side is lower.
    pub pitch_degs: f64,
    pub roll_degs: f64,
    /// True when the board was found in the depth image (its centre and heading); false when
    /// only gravity and the floor were (the horizontal placement then comes from settings).
    pub board_found: bool,
}

/// The header's `camera` object.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CameraInfo {
    pub pose_in_board: Option<CameraPose>,
}

/// Line 1 of a recording.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Header {
    /// The header's `version` (major); writers always write [`FORMAT_VERSION`].
    pub version: u64,
    /// ISO 8601 wall-clock start, as written; kept as text.
    pub started_at: Option<String>,
    pub subject: Subject,
    pub board: BoardInfo,
    pub camera: CameraInfo,
}

impl Header {
    /// A header for a new recording of this format version, with everything else defaulted.
    pub fn new() -> Header {
        Header {
            version: FORMAT_VERSION,
            ..Header::default()
        }
    }
}

/// One `board` record: the four sensor loads after the board's own calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardSample {
    /// Host monotonic time, seconds from the start of the recording.
    pub t: f64,
    /// Loads in kilograms in the board's order: top-right, bottom-right, top-left, bottom-left.
    pub kg: [f64; 4],
    /// The four 16-bit raw counts, if the source had them.
    pub raw: Option<[u16; 4]>,
    /// Board temperature byte, if given.
    pub temp: Option<f64>,
    /// Battery level, if given.
    pub battery: Option<f64>,
    /// The device's own clock, if it has one.
    pub device_t: Option<f64>,
}

impl BoardSample {
    pub fn new(t: f64, kg: [f64; 4]) -> BoardSample {
        BoardSample {
            t,
            kg,
            raw: None,
            temp: None,
            battery: None,
            device_t: None,
        }
    }
}

/// One `skeleton` record: joint centres in metres in the camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SkeletonFrame {
    pub t: f64,
    /// Indexed by [`Joint::index`]; `None` for a joint the tracker lost (absent in the file).
    pub joints: [Option<[f64; 3]>; JOINT_COUNT],
    /// Per-joint confidence 0..1, where given.
    pub confidence: [Option<f64>; JOINT_COUNT],
    pub device_t: Option<f64>,
}

impl SkeletonFrame {
    /// A frame with no joints.
    pub fn empty(t: f64) -> SkeletonFrame {
        SkeletonFrame {
            t,
            joints: [None; JOINT_COUNT],
            confidence: [None; JOINT_COUNT],
            device_t: None,
        }
    }

    pub fn joint(&self, j: Joint) -> Option<[f64; 3]> {
        self.joints[j.index()]
    }

    pub fn set_joint(&mut self, j: Joint, p: [f64; 3]) {
        self.joints[j.index()] = Some(p);
    }
}

/// One `accel` record: gravity measured by the camera, camera frame, m/s², pointing down.
#[derive(Debug, Clone, PartialEq)]
pub struct AccelSample {
    pub t: f64,
    pub mps2: [f64; 3],
    pub device_t: Option<f64>,
}

/// One `mark` record: a free-text annotation.
#[derive(Debug, Clone, PartialEq)]
pub struct Mark {
    pub t: f64,
    pub label: String,
}

/// The streams a record can belong to; `t` is monotonic within each.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Source {
    Board,
    Skeleton,
    Accel,
    Mark,
}

impl Source {
    pub fn name(self) -> &'static str {
        match self {
            Source::Board => "board",
            Source::Skeleton => "skeleton",
            Source::Accel => "accel",
            Source::Mark => "mark",
        }
    }
}

/// Any record after the header.
// A skeleton frame is ~1 kB: boxed, so that a record is ~100 bytes whatever its kind. Every
// record is moved several times between the reader, its merge and a batch, and those moves of
// 1 kB cost more than the one allocation per frame (docs/performance.md, sixth round).
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    Board(BoardSample),
    Skeleton(Box<SkeletonFrame>),
    Accel(AccelSample),
    Mark(Mark),
}

impl Record {
    pub fn t(&self) -> f64 {
        match self {
            Record::Board(r) => r.t,
            Record::Skeleton(r) => r.t,
            Record::Accel(r) => r.t,
            Record::Mark(r) => r.t,
        }
    }

    pub fn source(&self) -> Source {
        match self {
            Record::Board(_) => Source::Board,
            Record::Skeleton(_) => Source::Skeleton,
            Record::Accel(_) => Source::Accel,
            Record::Mark(_) => Source::Mark,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn serde_names_are_the_recording_names() {
        for j in Joint::ALL {
            let json = serde_json::to_string(&j).unwrap();
            assert_eq!(json, format!("\"{}\"", j.name()));
            assert_eq!(Joint::from_name(j.name()), Some(j));
            assert_eq!(Joint::ALL[j.index()], j);
        }
        assert_eq!(&Joint::ALL[..15], &Joint::CANONICAL[..]);
    }

    #[test]
    fn a_camera_pose_round_trips_and_refuses_unknown_keys() {
        let pose = CameraPose {
            rotation: [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]],
            translation_m: [0.0, -2.5, 0.8],
        };
        let p = [0.1, 0.2, 2.4];
        let back = pose.board_to_camera(pose.camera_to_board(p));
        for k in 0..3 {
            assert!((back[k] - p[k]).abs() < 1e-12);
        }
        let json = serde_json::to_string(&pose).unwrap();
        assert_eq!(serde_json::from_str::<CameraPose>(&json).unwrap(), pose);
        let extra = json.replacen('{', "{\"scale\":1,", 1);
        assert!(serde_json::from_str::<CameraPose>(&extra).is_err());
    }
}
