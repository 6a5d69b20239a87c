//! Conventions: each tracker's joint names, units and axes, mapped onto the canonical joints.

#[allow(unused_imports)]
use super::*;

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
pub(super) enum Aux {
    Nose,
    LeftEar,
    RightEar,
}

pub(super) const AUX_COUNT: usize = 3;

/// What a tracker's joint name stands for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Target {
    Joint(Joint),
    Aux(Aux),
    /// A name of the scheme that we have no use for (eyes, finger tips): skipped, not counted.
    Ignored,
}

pub(super) const NITE2: [(&str, Joint); 15] = [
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

pub(super) const KINECT_V2: [(&str, Target); 25] = [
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

pub(super) const AZURE_KINECT: [(&str, Target); 32] = [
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
pub(super) const MEDIAPIPE: [(&str, Target); 33] = [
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
pub(super) fn lookup(mapping: Mapping, name: &str) -> Option<Target> {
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
pub(super) fn mirror_joint(j: Joint) -> Joint {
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
