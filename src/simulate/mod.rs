//! The simulated subject: the project's own test bench.
//!
//! [`simulate`] produces an in-memory session recording (header and records of recording format
//! version 1) of a synthetic subject on the board in front of the camera, together with its
//! [`Truth`]: the subject, the exact SESC parameters, the camera pose, and every posture's true
//! centre of mass and joints. The body is built so that the SESC of `docs/spec/sesc-model.md` is
//! exact for it: identification on a noise-free run must recover the true parameters.
//! See `docs/simulator.md`.
//!
//! Reproducibility: `subject_seed` alone decides the subject (body, mass distribution and the
//! tracker's subject-fixed biases); `seed` decides the postures, the timing and all per-session
//! noise. Every independent random quantity has its own ChaCha8 stream, so switching one error
//! source off never changes the draws of another.

mod body;
pub mod guided;
mod posture;
mod rng;
mod session;
mod tracker;
mod truth;

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::recording::{CameraPose, Header, Joint, Record, DEFAULT_SENSOR_SPACING_MM};

pub use guided::GuidedSubject;
pub use posture::{PostureRequest, Side};
pub use session::{simulate, true_com_m};
pub use truth::{
    TrueCamera, TrueComFractions, TrueFeet, TrueLengths, TrueMasses, TruePosture, TrueSubject,
    TrueTracker, Truth, TRUTH_FORMAT, TRUTH_VERSION,
};

/// Errors of the simulator.
#[derive(Debug, thiserror::Error)]
pub enum SimulationError {
    /// A setting is out of its range; the message names it.
    #[error("invalid simulation config: {0}")]
    InvalidConfig(String),
    /// A posture could not be generated or balanced.
    #[error("simulation failed: {0}")]
    Posture(String),
    /// The truth file could not be read.
    #[error("truth file: {0}")]
    Json(#[from] serde_json::Error),
    /// The truth file is of another format or version.
    #[error("truth file: {0}")]
    Format(String),
}

/// (1) Tracker offsets fixed in the segments' frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentBias {
    /// Standard deviation per axis of each joint's constant offset, expressed in the frame of the
    /// segment the joint belongs to (m). Realistic: 0.015.
    pub sd_m: f64,
}

/// (2) Tracker pull toward the camera: joints are found on the body's surface.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SurfaceBias {
    /// Each joint moves toward the camera by a subject-fixed fraction, uniform in
    /// [fraction_min, fraction_max], of its body part's surface radius (head 9 cm, neck 5, torso
    /// 10, shoulder 5, elbow 4, hand 3, hip 8, knee 5, foot 4). Realistic: 0.4–0.8.
    pub fraction_min: f64,
    pub fraction_max: f64,
}

/// (3) Posture-dependent tracker offsets, repeatable for the same posture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PostureError {
    /// Standard deviation of the entries of each joint's 3×6 matrix M_j (m); the offset is
    /// M_j·[u − u_rest; w − w_rest] for the joint's segment frame axes u (along the segment / the
    /// torso's up) and w (a second axis). Realistic: 0.03.
    pub sd_m: f64,
}

/// (4) Per-frame joint noise, camera frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameNoise {
    /// Standard deviation per camera axis (m). Realistic: 0.004, 0.004, 0.012 (depth).
    pub sd_x_m: f64,
    pub sd_y_m: f64,
    pub sd_z_m: f64,
    /// Probability that a frame is a noisy one, whose noise is `noisy_frame_scale` times larger
    /// and whose confidences are 1/scale. Realistic: 0.05 and 2.5.
    pub noisy_frame_probability: f64,
    pub noisy_frame_scale: f64,
}

/// (5) Joints missing from frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Dropouts {
    /// Probability that a joint is absent from a frame. Realistic: 0.01.
    pub joint_probability: f64,
    /// Mean time between limb losses (exponential intervals), seconds. Realistic: 30.
    pub limb_loss_mean_interval_s: f64,
    /// A lost limb (elbow and hand, or knee and foot) is absent for U(min, max) s. Realistic:
    /// 0.2–0.6.
    pub limb_loss_min_s: f64,
    pub limb_loss_max_s: f64,
}

/// (6) The tracker's hip joints placed above the true hip joint centres (Kinect v1 puts its
/// hips on the pelvis, above the femoral heads), the same on both sides, along the torso's up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HipBias {
    /// Subject-fixed upward offset, uniform in [up_min_m, up_max_m]. Kinect-like: 0.02–0.06.
    pub up_min_m: f64,
    pub up_max_m: f64,
}

/// (7) A constant depth bias of every joint along its camera ray (the depth calibration of
/// the camera), subject-fixed (the same camera for every session of a subject).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthBias {
    /// Standard deviation of the bias, positive toward the camera (m). Kinect-like: 0.02.
    pub sd_m: f64,
}

/// Board tare error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoardOffset {
    /// Standard deviation of each sensor's constant offset (kg). Realistic: 0.15.
    pub sd_kg: f64,
}

/// Board per-sample noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoardNoise {
    /// Standard deviation of each sensor's per-sample noise (kg). Realistic: 0.04.
    pub sd_kg: f64,
}

/// Camera accelerometer errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AccelNoise {
    /// Per-sample noise per axis (m/s²). Realistic: 0.05.
    pub sd_mps2: f64,
    /// Standard deviation of the constant bias per axis (m/s²). Realistic: 0.05.
    pub bias_sd_mps2: f64,
}

/// Quiet-standing sway: the body above the ankles rotates rigidly about the ankle axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sway {
    /// RMS of the CoM excursion, anterior–posterior and medio-lateral (m). Realistic: 0.003, 0.002.
    pub ap_rms_m: f64,
    pub ml_rms_m: f64,
    /// Sinusoids per axis, frequencies log-uniform in [f_min_hz, f_max_hz], amplitudes ∝ 1/f.
    /// Realistic: 4, 0.1–1.0 Hz.
    pub components: usize,
    pub f_min_hz: f64,
    pub f_max_hz: f64,
}

/// Settling at the start of every hold (after stepping on, after each transition): the body
/// above the ankles leans out and back once, a bump (s/2τ)²·e^(2 − s/τ) of the time s since
/// the hold began, largest at s = 2τ. Its CoM accelerates, so the CoP is not the CoM while it
/// lasts (the inverted pendulum of the CoP). Off in `realistic()`, on in `kinect()`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Settling {
    /// Standard deviation of the bump's peak CoM excursion per horizontal axis (m), drawn
    /// per hold. Kinect: 0.004.
    pub peak_sd_m: f64,
    /// τ (s): the peak at 2τ, 95 % of the bump's area within about 7τ. Kinect: 0.25.
    pub time_constant_s: f64,
}

/// Every value error of the simulated session; `None` switches a source off.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NoiseConfig {
    pub segment_bias: Option<SegmentBias>,
    pub surface_bias: Option<SurfaceBias>,
    pub posture_error: Option<PostureError>,
    pub frame_noise: Option<FrameNoise>,
    pub dropouts: Option<Dropouts>,
    pub board_offset: Option<BoardOffset>,
    pub board_noise: Option<BoardNoise>,
    pub accel_noise: Option<AccelNoise>,
    pub sway: Option<Sway>,
    /// Off in `realistic()`, on in `kinect()`; absent from older truth files.
    #[serde(default)]
    pub hip_bias: Option<HipBias>,
    #[serde(default)]
    pub depth_bias: Option<DepthBias>,
    /// Off in `realistic()`, on in `kinect()`; absent from older truth files.
    #[serde(default)]
    pub settling: Option<Settling>,
}

impl NoiseConfig {
    /// Every source on, with the sizes documented on each field.
    pub fn realistic() -> NoiseConfig {
        NoiseConfig {
            segment_bias: Some(SegmentBias { sd_m: 0.015 }),
            surface_bias: Some(SurfaceBias {
                fraction_min: 0.4,
                fraction_max: 0.8,
            }),
            posture_error: Some(PostureError { sd_m: 0.03 }),
            frame_noise: Some(FrameNoise {
                sd_x_m: 0.004,
                sd_y_m: 0.004,
                sd_z_m: 0.012,
                noisy_frame_probability: 0.05,
                noisy_frame_scale: 2.5,
            }),
            dropouts: Some(Dropouts {
                joint_probability: 0.01,
                limb_loss_mean_interval_s: 30.0,
                limb_loss_min_s: 0.2,
                limb_loss_max_s: 0.6,
            }),
            board_offset: Some(BoardOffset { sd_kg: 0.15 }),
            board_noise: Some(BoardNoise { sd_kg: 0.04 }),
            accel_noise: Some(AccelNoise {
                sd_mps2: 0.05,
                bias_sd_mps2: 0.05,
            }),
            sway: Some(Sway {
                ap_rms_m: 0.003,
                ml_rms_m: 0.002,
                components: 4,
                f_min_hz: 0.1,
                f_max_hz: 1.0,
            }),
            hip_bias: None,
            depth_bias: None,
            settling: None,
        }
    }

    /// Harder than [`realistic`](NoiseConfig::realistic), at the sizes the Kinect v1
    /// literature reports (docs/accuracy.md, "Error sources"): larger segment offsets and
    /// posture-dependent errors, joints pulled onto the body's surface by 0.6–1.0 of its
    /// radius, the hips 2–6 cm high, and a depth bias of the camera.
    pub fn kinect() -> NoiseConfig {
        NoiseConfig {
            segment_bias: Some(SegmentBias { sd_m: 0.025 }),
            surface_bias: Some(SurfaceBias {
                fraction_min: 0.6,
                fraction_max: 1.0,
            }),
            posture_error: Some(PostureError { sd_m: 0.04 }),
            hip_bias: Some(HipBias {
                up_min_m: 0.02,
                up_max_m: 0.06,
            }),
            depth_bias: Some(DepthBias { sd_m: 0.02 }),
            settling: Some(Settling {
                peak_sd_m: 0.004,
                time_constant_s: 0.25,
            }),
            ..NoiseConfig::realistic()
        }
    }

    /// No value errors at all and no sway. Timing irregularity and stalls stay (they are not value
    /// errors), and so does the CoP–CoM dynamic relation (zero when still).
    pub fn none() -> NoiseConfig {
        NoiseConfig {
            segment_bias: None,
            surface_bias: None,
            posture_error: None,
            frame_noise: None,
            dropouts: None,
            board_offset: None,
            board_noise: None,
            accel_noise: None,
            sway: None,
            hip_bias: None,
            depth_bias: None,
            settling: None,
        }
    }
}

/// Timing of the session and of the three streams (seconds).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingConfig {
    /// Empty board before the subject steps on (× U(0.9, 1.1)); half of it after they step off.
    pub empty_board_s: f64,
    /// Load ramp up and down.
    pub ramp_s: f64,
    /// Standing still between the end of the ramp and the first hold (× U(0.8, 1.2)), and again
    /// before stepping off.
    pub settle_s: f64,
    /// Hold length range, uniform.
    pub hold_s: [f64; 2],
    /// Transition length range, uniform (minimum-jerk).
    pub transition_s: [f64; 2],
    /// Board interval ~ N(mean, sd), clamped to [0.6, 1.6] × mean; with `board_long_gap_probability`
    /// an interval of twice the mean instead.
    pub board_interval_s: f64,
    pub board_interval_sd_s: f64,
    pub board_long_gap_probability: f64,
    /// Skeleton frames come at k/30 s, k = 2 with this probability, else 1 (mean ≈ 24 Hz).
    pub skeleton_double_probability: f64,
    /// Host arrival jitter of skeleton frames, sd (clamped to ±3 sd).
    pub skeleton_jitter_sd_s: f64,
    /// A stall (no frame) begins every U(range) s and lasts U(range) s.
    pub stall_every_s: [f64; 2],
    pub stall_s: [f64; 2],
    /// Accelerometer interval ~ N(mean, 3 ms).
    pub accel_interval_s: f64,
}

impl Default for TimingConfig {
    fn default() -> Self {
        TimingConfig {
            empty_board_s: 2.0,
            ramp_s: 0.5,
            settle_s: 1.0,
            hold_s: [3.0, 5.0],
            transition_s: [1.0, 2.0],
            board_interval_s: 0.010,
            board_interval_sd_s: 0.001,
            board_long_gap_probability: 0.01,
            skeleton_double_probability: 0.25,
            skeleton_jitter_sd_s: 0.002,
            stall_every_s: [45.0, 90.0],
            stall_s: [0.3, 0.8],
            accel_interval_s: 0.1,
        }
    }
}

/// Everything that defines a simulated session.
#[derive(Debug, Clone, PartialEq)]
pub struct SimulationConfig {
    /// Postures, timing and per-session noise.
    pub seed: u64,
    /// The subject: body, mass distribution, tracker's subject-fixed biases.
    pub subject_seed: u64,
    /// Number of postures, the first being quiet standing. Default 40.
    pub postures: usize,
    pub noise: NoiseConfig,
    /// Camera → board transform written in the header and used to produce the skeleton.
    pub camera_pose: CameraPose,
    pub timing: TimingConfig,
    pub sensor_spacing_mm: [f64; 2],
    /// The header's `started_at`.
    pub started_at: String,
    /// The postures asked for after quiet standing, in order (a subject following prompts);
    /// `None`: the library's shuffled rounds of its 14 categories. With requests, `postures`
    /// must be 1 + their number.
    pub requests: Option<Vec<PostureRequest>>,
}

impl SimulationConfig {
    /// Defaults: `subject_seed = seed`, 40 postures, realistic noise, the camera 2.8 m in front
    /// and 0.8 m high, pitched 4° up ([`camera_pose`] with 4°).
    pub fn new(seed: u64) -> SimulationConfig {
        SimulationConfig {
            seed,
            subject_seed: seed,
            postures: 40,
            noise: NoiseConfig::realistic(),
            camera_pose: camera_pose(4.0, [0.0, 2.8, 0.8]),
            timing: TimingConfig::default(),
            sensor_spacing_mm: DEFAULT_SENSOR_SPACING_MM,
            started_at: "2026-01-01T09:00:00Z".to_string(),
            requests: None,
        }
    }

    fn validate(&self) -> Result<(), SimulationError> {
        let bad = |m: &str| Err(SimulationError::InvalidConfig(m.to_string()));
        if self.postures == 0 {
            return bad("postures must be at least 1");
        }
        if let Some(r) = &self.requests {
            if r.len() + 1 != self.postures {
                return Err(SimulationError::InvalidConfig(format!(
                    "requests: {} postures asked for after quiet standing, but postures = {} (must be 1 + requests)",
                    r.len(),
                    self.postures
                )));
            }
            if let Some((i, bad_request)) = r
                .iter()
                .enumerate()
                .find(|(_, q)| q.category > posture::CATEGORIES)
            {
                return Err(SimulationError::InvalidConfig(format!(
                    "requests[{i}]: category {} does not exist (0–{})",
                    bad_request.category,
                    posture::CATEGORIES
                )));
            }
        }
        let r = &self.camera_pose.rotation;
        for i in 0..3 {
            for k in 0..3 {
                let dot: f64 = (0..3).map(|c| r[i][c] * r[k][c]).sum();
                let want = if i == k { 1.0 } else { 0.0 };
                if (dot - want).abs() > 1e-9 {
                    return bad("camera_pose.rotation is not orthonormal");
                }
            }
        }
        let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
            - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
        if det < 0.0 {
            return bad("camera_pose.rotation is a reflection");
        }
        let t = &self.timing;
        let pos = [
            ("timing.empty_board_s", t.empty_board_s),
            ("timing.ramp_s", t.ramp_s),
            ("timing.settle_s", t.settle_s),
            ("timing.hold_s", t.hold_s[0]),
            ("timing.transition_s", t.transition_s[0]),
            ("timing.board_interval_s", t.board_interval_s),
            ("timing.accel_interval_s", t.accel_interval_s),
            ("timing.stall_every_s", t.stall_every_s[0]),
            ("sensor_spacing_mm[0]", self.sensor_spacing_mm[0]),
            ("sensor_spacing_mm[1]", self.sensor_spacing_mm[1]),
        ];
        for (name, v) in pos {
            if !(v > 0.0 && v.is_finite()) {
                return Err(SimulationError::InvalidConfig(format!(
                    "{name} must be positive"
                )));
            }
        }
        for (name, [lo, hi]) in [
            ("timing.hold_s", t.hold_s),
            ("timing.transition_s", t.transition_s),
            ("timing.stall_every_s", t.stall_every_s),
            ("timing.stall_s", t.stall_s),
        ] {
            if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && lo <= hi) {
                return Err(SimulationError::InvalidConfig(format!(
                    "{name} must be a range [lo, hi] with 0 ≤ lo ≤ hi"
                )));
            }
        }
        if t.hold_s[0] < 1.5 {
            return bad("timing.hold_s must start at 1.5 s or more (a posture needs 1 s static)");
        }
        for (name, p) in [
            (
                "timing.board_long_gap_probability",
                t.board_long_gap_probability,
            ),
            (
                "timing.skeleton_double_probability",
                t.skeleton_double_probability,
            ),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(SimulationError::InvalidConfig(format!(
                    "{name} must be within [0, 1]"
                )));
            }
        }
        let n = &self.noise;
        if let Some(s) = &n.surface_bias {
            if !(0.0 <= s.fraction_min && s.fraction_min <= s.fraction_max) {
                return bad("noise.surface_bias needs 0 ≤ fraction_min ≤ fraction_max");
            }
        }
        if let Some(f) = &n.frame_noise {
            if !(0.0..=1.0).contains(&f.noisy_frame_probability) || f.noisy_frame_scale < 1.0 {
                return bad("noise.frame_noise needs a probability in [0, 1] and a scale ≥ 1");
            }
        }
        if let Some(d) = &n.dropouts {
            if !(0.0..1.0).contains(&d.joint_probability)
                || d.limb_loss_mean_interval_s <= 0.0
                || !(0.0 <= d.limb_loss_min_s && d.limb_loss_min_s <= d.limb_loss_max_s)
            {
                return bad(
                    "noise.dropouts: probability in [0, 1), positive interval, 0 ≤ min ≤ max",
                );
            }
        }
        if let Some(h) = &n.hip_bias {
            if !(h.up_min_m.is_finite() && h.up_max_m.is_finite() && h.up_min_m <= h.up_max_m) {
                return bad("noise.hip_bias needs finite up_min_m ≤ up_max_m");
            }
        }
        if let Some(d) = &n.depth_bias {
            if !(d.sd_m >= 0.0 && d.sd_m.is_finite()) {
                return bad("noise.depth_bias needs a finite sd_m ≥ 0");
            }
        }
        if let Some(s) = &n.settling {
            if !(s.peak_sd_m.is_finite()
                && s.peak_sd_m >= 0.0
                && s.time_constant_s.is_finite()
                && s.time_constant_s > 0.0)
            {
                return bad("noise.settling needs peak_sd_m ≥ 0 and time_constant_s > 0");
            }
        }
        if let Some(s) = &n.sway {
            if s.components == 0 || !(0.0 < s.f_min_hz && s.f_min_hz <= s.f_max_hz) {
                return bad("noise.sway needs components ≥ 1 and 0 < f_min_hz ≤ f_max_hz");
            }
        }
        Ok(())
    }
}

/// A camera pose: the level pose (camera z toward −y of the board, camera y up),
/// pitched up by `pitch_up_deg` about the camera's x axis, at `translation_m` in the board frame.
pub fn camera_pose(pitch_up_deg: f64, translation_m: [f64; 3]) -> CameraPose {
    let (s, c) = pitch_up_deg.to_radians().sin_cos();
    // Level pose L = [[1,0,0],[0,0,-1],[0,1,0]]; rotation = L · Rx(−pitch).
    let rx = [[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]];
    let l = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]];
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for k in 0..3 {
            r[i][k] = (0..3).map(|m| l[i][m] * rx[m][k]).sum();
        }
    }
    CameraPose {
        rotation: r,
        translation_m,
    }
}

/// A simulated session: what a recording file would hold, and the truth behind it.
#[derive(Debug, Clone, PartialEq)]
pub struct SimulatedSession {
    pub header: Header,
    /// Board, skeleton, accel and mark records, sorted by `t` (stable: ties keep that order).
    pub records: Vec<Record>,
    pub truth: Truth,
}

impl SimulatedSession {
    /// The session through sesc's offline signal path and static-posture detector, as a
    /// recording of it would go (`sesc process` and `sesc identify` do the same): its ticks and
    /// the postures found. The one sequence the examples and tests evaluate a session with.
    pub fn analyse(
        &self,
        settings: &crate::settings::AnalysisSettings,
    ) -> Result<
        (
            crate::analysis::ProcessedRecording,
            crate::posture::PostureDetection,
        ),
        crate::analysis::ProcessError,
    > {
        let processed = crate::analysis::process_records(
            "simulated session",
            self.header.clone(),
            self.records.iter().cloned().map(Ok),
            &settings.signal,
            settings.camera.pose_in_board,
        )?;
        let detection = crate::posture::find_static_postures(
            &processed.ticks,
            settings.signal.rate_hz,
            &settings.static_posture,
        );
        Ok((processed, detection))
    }
}

/// The simulator's own reference SESC: the CoM from the reduced parameters
/// (r1x, r1y, r1z, r2, r3, r6, r7) and joints in the board frame keyed by canonical name.
/// `None` if a needed joint is missing.
pub fn sesc_com_reduced(
    params: &[f64; 7],
    joints: &BTreeMap<String, [f64; 3]>,
) -> Option<[f64; 3]> {
    let j = joint_array(joints)?;
    let c = body::sesc_reduced(params, &j);
    Some([c.x, c.y, c.z])
}

/// As [`sesc_com_reduced`] for the per-side parameters (r1x, r1y, r1z, r2L, r2R, r3L, r3R, r6L,
/// r6R, r7L, r7R).
pub fn sesc_com_per_side(
    params: &[f64; 11],
    joints: &BTreeMap<String, [f64; 3]>,
) -> Option<[f64; 3]> {
    let j = joint_array(joints)?;
    let c = body::sesc_per_side(params, &j);
    Some([c.x, c.y, c.z])
}

fn joint_array(joints: &BTreeMap<String, [f64; 3]>) -> Option<[body::V3; body::N_JOINTS]> {
    let mut out = [body::V3::zeros(); body::N_JOINTS];
    for (i, j) in Joint::CANONICAL.iter().enumerate() {
        out[i] = body::V3::from(*joints.get(j.name())?);
    }
    Some(out)
}

#[cfg(test)]
mod tests;

/// Postures a person can hold, for planning and prediction (`identify`'s predicted validation
/// rmse): `rounds` rounds of the simulator's 14 posture categories after quiet standing, drawn
/// for subject `subject_seed` without any tracker error, as the identification sees them.
pub fn posture_catalogue(
    subject_seed: u64,
    seed: u64,
    rounds: usize,
) -> Result<Vec<(String, crate::body::BodyPose)>, SimulationError> {
    held_poses(subject_seed, seed, 1 + 14 * rounds, None)
}

/// The postures a subject holds when asked for `requests` (after quiet standing, which comes
/// first), without tracker error: what a prompt's regressor rows are expected to be.
pub fn requested_poses(
    subject_seed: u64,
    seed: u64,
    requests: &[PostureRequest],
) -> Result<Vec<(String, crate::body::BodyPose)>, SimulationError> {
    if let Some((i, r)) = requests
        .iter()
        .enumerate()
        .find(|(_, r)| r.category > posture::CATEGORIES)
    {
        return Err(SimulationError::InvalidConfig(format!(
            "requests[{i}]: category {} does not exist (0–{})",
            r.category,
            posture::CATEGORIES
        )));
    }
    held_poses(subject_seed, seed, 1 + requests.len(), Some(requests))
}

fn held_poses(
    subject_seed: u64,
    seed: u64,
    count: usize,
    requests: Option<&[PostureRequest]>,
) -> Result<Vec<(String, crate::body::BodyPose)>, SimulationError> {
    let body = body::Body::generate(subject_seed);
    let feet = posture::Feet::sample(&mut rng::stream_rng(seed, rng::session::FEET), &body);
    let lib = posture::library_of(
        &mut rng::stream_rng(seed, rng::session::POSTURES),
        count,
        requests,
        &body,
        &feet,
    )
    .map_err(SimulationError::Posture)?;
    lib.into_iter()
        .map(|(spec, pose)| {
            let mut joints: crate::body::JointPositions = Default::default();
            for (i, j) in Joint::CANONICAL.iter().enumerate() {
                joints[j.index()] = Some(pose.joints[i]);
            }
            match crate::body::BodyPose::from_joints(&joints) {
                Ok(p) => Ok((spec.label, p)),
                Err(e) => Err(SimulationError::Posture(format!("{}: {e}", spec.label))),
            }
        })
        .collect()
}
