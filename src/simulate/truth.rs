//! The truth behind a simulated session, and its JSON file.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::recording::{CameraPose, Joint};

use super::body::{Body, N_JOINTS, TORSO_JOINTS};
use super::tracker::TrackerModel;
use super::{NoiseConfig, SimulationError, TimingConfig};

/// The `format` of a truth file.
pub const TRUTH_FORMAT: &str = "sesc-simulation-truth";
/// The version of the truth file this code writes and reads.
pub const TRUTH_VERSION: u32 = 1;

/// Segment lengths (m). Limb lengths are the same on both sides.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrueLengths {
    /// Shoulder → elbow.
    pub upper_arm: f64,
    /// Elbow → hand joint.
    pub forearm: f64,
    /// Hip → knee.
    pub thigh: f64,
    /// Knee → foot joint.
    pub shank: f64,
    /// Hip centre → shoulder centre.
    pub trunk: f64,
    /// Between the hip joints.
    pub hip_width: f64,
    /// Between the shoulder joints.
    pub shoulder_width: f64,
    /// Foot joint above the board's top surface, foot on the board.
    pub foot_height: f64,
}

/// Segment masses (kg); limbs per side.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrueMasses {
    /// Trunk with head, neck and pelvis.
    pub torso: f64,
    pub upper_arm: f64,
    /// Forearm with hand.
    pub forearm: f64,
    pub thigh: f64,
    /// Shank with foot.
    pub shank: f64,
}

/// Centre-of-mass positions as fractions of the segment from its proximal joint (the torso's: its
/// height as a fraction of hip centre → shoulder centre).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrueComFractions {
    pub torso: f64,
    pub upper_arm: f64,
    pub forearm: f64,
    pub thigh: f64,
    pub shank: f64,
}

/// The subject.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrueSubject {
    pub id: String,
    pub height_m: f64,
    pub mass_kg: f64,
    /// "f" or "m".
    pub sex: String,
    pub birth_year: i64,
    pub lengths_m: TrueLengths,
    pub masses_kg: TrueMasses,
    pub com_fractions: TrueComFractions,
    /// Torso CoM in the torso frame (origin hip centre, x right, y anterior, z up).
    pub torso_com_m: [f64; 3],
    /// Joints fixed in the torso, in the torso frame.
    pub torso_joints_m: BTreeMap<String, [f64; 3]>,
}

/// The camera → board transform used (also in the header).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrueCamera {
    /// Row by row: p_board = rotation · p_camera + translation_m.
    pub rotation: [[f64; 3]; 3],
    pub translation_m: [f64; 3],
}

/// Where the foot joints are when the feet are on the board (board frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrueFeet {
    pub left_foot_m: [f64; 3],
    pub right_foot_m: [f64; 3],
}

/// The tracker's subject-fixed errors as drawn (zero where a source is off).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrueTracker {
    /// (1) Each joint's offset in its segment's frame (m).
    pub segment_bias_m: BTreeMap<String, [f64; 3]>,
    /// (2) Fraction of the surface radius each joint is pulled toward the camera.
    pub surface_fraction: BTreeMap<String, f64>,
    /// (2) The pull toward the camera (m).
    pub surface_offset_m: BTreeMap<String, f64>,
    /// (3) Each joint's 3×6 matrix M_j, row by row (m).
    pub posture_matrix_m: BTreeMap<String, [[f64; 6]; 3]>,
}

/// One posture's hold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruePosture {
    /// 0-based; posture 0 is quiet standing. The hold's mark reads "posture {index}: {label}".
    pub index: usize,
    pub label: String,
    /// The hold: the body is still (but for sway) from t_start to t_end.
    pub t_start: f64,
    pub t_end: f64,
    /// "both", "left" or "right": the feet on the board.
    pub stance: String,
    /// True CoM in the board frame, without sway.
    pub com_m: [f64; 3],
    /// True joint centres in the board frame, without sway, canonical names.
    pub joints_board_m: BTreeMap<String, [f64; 3]>,
}

/// Everything known about a simulated session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// [`TRUTH_FORMAT`].
    pub format: String,
    /// [`TRUTH_VERSION`].
    pub version: u32,
    pub seed: u64,
    pub subject_seed: u64,
    pub subject: TrueSubject,
    /// r1x, r1y, r1z, r2, r3, r6, r7 (m).
    pub reduced_parameters_m: [f64; 7],
    /// r1x, r1y, r1z, r2L, r2R, r3L, r3R, r6L, r6R, r7L, r7R (m).
    pub per_side_parameters_m: [f64; 11],
    pub camera_pose: TrueCamera,
    pub sensor_spacing_mm: [f64; 2],
    pub feet: TrueFeet,
    pub tracker: TrueTracker,
    /// The board's per-sensor tare errors of this session (kg, order TR, BR, TL, BL).
    pub board_offset_kg: [f64; 4],
    /// The accelerometer's constant bias of this session (m/s², camera frame).
    pub accel_bias_mps2: [f64; 3],
    pub noise: NoiseConfig,
    pub timing: TimingConfig,
    /// The subject steps on (load ramp starts, skeleton starts) and off (skeleton stops).
    pub subject_on_s: f64,
    pub subject_off_s: f64,
    pub postures: Vec<TruePosture>,
}

impl Truth {
    /// Pretty-printed JSON.
    pub fn to_json_string(&self) -> String {
        serde_json::to_string_pretty(self).expect("a truth always serialises")
    }

    /// Reads a truth file, refusing another format or version.
    pub fn from_json_str(s: &str) -> Result<Truth, SimulationError> {
        let v: serde_json::Value = serde_json::from_str(s)?;
        match v.get("format").and_then(|f| f.as_str()) {
            Some(TRUTH_FORMAT) => {}
            other => {
                return Err(SimulationError::Format(format!(
                    "format is {other:?}, expected {TRUTH_FORMAT:?}"
                )))
            }
        }
        match v.get("version").and_then(|f| f.as_u64()) {
            Some(x) if x == u64::from(TRUTH_VERSION) => {}
            other => {
                return Err(SimulationError::Format(format!(
                    "version is {other:?}, this code reads {TRUTH_VERSION}"
                )))
            }
        }
        Ok(serde_json::from_value(v)?)
    }

    /// The camera pose as the recording types have it.
    pub fn camera(&self) -> CameraPose {
        CameraPose {
            rotation: self.camera_pose.rotation,
            translation_m: self.camera_pose.translation_m,
        }
    }
}

pub(crate) fn joint_map(
    j: &[super::body::V3; N_JOINTS],
    only: Option<&[usize]>,
) -> BTreeMap<String, [f64; 3]> {
    let all: Vec<usize> = (0..N_JOINTS).collect();
    only.unwrap_or(&all)
        .iter()
        .map(|&i| {
            (
                Joint::CANONICAL[i].name().to_string(),
                [j[i].x, j[i].y, j[i].z],
            )
        })
        .collect()
}

pub(crate) fn true_subject(body: &Body, id: String) -> TrueSubject {
    TrueSubject {
        id,
        height_m: body.height,
        mass_kg: body.mass,
        sex: body.sex.code().to_string(),
        birth_year: body.birth_year,
        lengths_m: TrueLengths {
            upper_arm: body.upper_arm,
            forearm: body.forearm,
            thigh: body.thigh,
            shank: body.shank,
            trunk: body.trunk,
            hip_width: body.hip_width,
            shoulder_width: body.shoulder_width,
            foot_height: body.foot_height,
        },
        masses_kg: TrueMasses {
            torso: body.m_torso,
            upper_arm: body.m_upper_arm,
            forearm: body.m_forearm,
            thigh: body.m_thigh,
            shank: body.m_shank,
        },
        com_fractions: TrueComFractions {
            torso: body.f_torso,
            upper_arm: body.f_upper_arm,
            forearm: body.f_forearm,
            thigh: body.f_thigh,
            shank: body.f_shank,
        },
        torso_com_m: [body.torso_com.x, body.torso_com.y, body.torso_com.z],
        torso_joints_m: joint_map(&body.torso_local, Some(&TORSO_JOINTS)),
    }
}

pub(crate) fn true_tracker(t: &TrackerModel) -> TrueTracker {
    let name = |i: usize| Joint::CANONICAL[i].name().to_string();
    TrueTracker {
        segment_bias_m: (0..N_JOINTS)
            .map(|i| {
                let b = t.segment_bias[i];
                (name(i), [b.x, b.y, b.z])
            })
            .collect(),
        surface_fraction: (0..N_JOINTS)
            .map(|i| (name(i), t.surface_fraction[i]))
            .collect(),
        surface_offset_m: (0..N_JOINTS)
            .map(|i| (name(i), t.surface_offset[i]))
            .collect(),
        posture_matrix_m: (0..N_JOINTS)
            .map(|i| {
                let m = &t.posture_matrix[i];
                let rows: [[f64; 6]; 3] =
                    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]));
                (name(i), rows)
            })
            .collect(),
    }
}
