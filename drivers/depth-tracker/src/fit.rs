//! Kinematic skeleton fit (doc kinect-v1.md §6 steps 8–9): per-joint temporal smoothing of
//! the raw estimates, bone lengths calibrated in the first seconds and then held fixed, joint
//! limits, and a reset when the person has gone.
//!
//! Order per frame: smooth each joint (a constant-velocity Kalman filter whose measurement
//! noise grows as the confidence falls, bridging a few missing frames), then fit the tree of
//! fixed-length bones to the smoothed joints (confidence-weighted position projection, then an
//! exact top-down pass that applies the joint limits). Smoothing comes first so that the
//! output's bone lengths are exactly the calibrated ones.

use kinect_v1::render::Joint;

use crate::joints::{JointEstimate, LabelledPoint, RawJoints};
use crate::parts::BodyPart;
use sesc_types::vec3::{add, dot, finite, mid, norm, normalize_or_keep, scale, sub};

/// Fitter settings. Angles in degrees.
#[derive(Debug, Clone, PartialEq)]
pub struct FitConfig {
    /// Bone lengths are medians of the samples seen in at least this long from the first frame…
    pub warmup_s: f64,
    /// …and of at least this many samples per bone class (left and right pooled).
    pub warmup_samples: usize,
    /// Both ends of a bone must be at least this confident for its length to be sampled.
    pub sample_min_confidence: f64,
    /// A bone class still without enough confident samples after this many warm-ups (the
    /// forest's elbows are seldom confident) takes the median of the samples whose ends are
    /// at least `sample_fallback_min_confidence` confident instead.
    pub warmup_fallback_factor: f64,
    pub sample_fallback_min_confidence: f64,
    /// Once fixed, each bone class is re-checked on windows of this many confident samples: a
    /// window median off by more than `recheck_tolerance` (a share of the length), twice in a
    /// row, replaces the length (warm-up frames that were wrong, a posture that hid a limb).
    pub recheck_samples: usize,
    pub recheck_tolerance: f64,
    /// No output joint moves faster than this (m/s): a jump a body cannot make (a joint
    /// relabelled elsewhere, a filter restarted after its gate) is followed at this speed.
    /// Peak hand speeds in fast reaching are 1.5–3 m/s; `f64::INFINITY` turns it off.
    pub max_speed_mps: f64,
    /// Confidence-weighted projection sweeps before the exact top-down pass.
    pub iterations: usize,
    /// The camera frame's up (recording-format.md: +y).
    pub up: [f64; 3],
    /// Knee flexion range: −5° (hyper-extension allowed) to 150°.
    pub knee_flexion_deg: [f64; 2],
    /// Elbow: the angle between upper arm and forearm at most 150°. Hyper-extension of the
    /// elbow is not limited: its flexion plane depends on the humeral rotation, unknown here.
    pub elbow_flexion_max_deg: f64,
    /// The head stays within this angle of up, seen from the neck (the head above the neck).
    pub head_max_tilt_deg: f64,
    /// Knees not above the hips: the thigh at most this much above horizontal (0°).
    pub thigh_max_elevation_deg: f64,
    /// Kalman: white-acceleration spectral density (m²/s³).
    pub accel_psd: f64,
    /// Kalman: measurement noise (m, one sigma) of a confidence-1 estimate; it grows as
    /// 1/√confidence.
    pub measurement_sigma_m: f64,
    /// A missing joint is predicted for at most this long, then dropped…
    pub bridge_s: f64,
    /// …but a hand or foot whose limb root (shoulder, hip) is measured in the frame is held
    /// this long: the person is still there, only that part was not labelled (or its estimate
    /// was rejected), which during a held posture leaves it where it was. (A missing elbow or
    /// knee is placed from its root and end instead, see `predict_missing_mid`.)
    pub limb_bridge_s: f64,
    /// Confidence of a bridged joint is multiplied by this per missing frame.
    pub bridge_decay: f64,
    /// No joint at all for longer than this: the person has gone, everything resets.
    pub reset_gap_s: f64,
    /// Outlier gate: a measurement this far from the prediction is treated as missing
    /// (a mislabelled blob seldom lasts), …
    pub gate_m: f64,
    /// …unless this many come in a row: then the joint really moved and its filter restarts.
    pub gate_frames: u32,
    /// Limb plausibility (once the bone lengths are fixed): a raw elbow, hand, knee or foot
    /// farther than this many bone lengths from its smoothed parent is treated as missing
    /// (the hand's parent counts only when its elbow was measured this frame)…
    pub limb_gate_ratio: f64,
    /// …and so is a raw hand or foot farther than this many limb lengths (upper + lower bone)
    /// from the limb's root (shoulder, hip): no arm reaches that far.
    pub reach_gate_ratio: f64,
    /// A missing elbow or knee is placed from its root and end with the fixed bone lengths
    /// (two-link inverse kinematics, bent as last seen) instead of leaving the limb without it.
    pub predict_missing_mid: bool,
    /// A missing elbow (arm lengths fixed) is put where the arm's pixels say, on the circle
    /// of elbows that the shoulder, the hand and the two lengths allow ([`elbow_from_points`])
    /// rather than bent as last seen; with too few pixels it is absent. Only when the fitter
    /// is given the points ([`SkeletonFitter::update_with_points`]).
    pub elbow_from_points: bool,
    /// The arm's surface lies about this far from its bone (m): the arm's radius.
    pub arm_radius_m: f64,
    /// Fewer arm pixels than this near the arm: no evidence, the elbow is absent.
    pub elbow_min_points: usize,
    /// A shoulder stays within this distance (m) of its place on the trunk (its offset from
    /// the hips' midpoint in the frame of neck and hips, the median of the warm-up's frames):
    /// the forest's shoulder labels follow a raised arm (tuning seeds 7600 and 7603: shoulders
    /// 110–130 mm off, pulled up or down along the arm), while the shoulder girdle moves a
    /// few centimetres. (Until 2026-12-18 the offset was from the neck, whose labels follow a
    /// raised arm as well: tracker_chain subject 3302, the left shoulder 57 mm high with the
    /// left arm forward-up, the trunk's frame tilted and the CoM 26–32 mm off medio-laterally.)
    /// `None`: the shoulders as measured.
    pub shoulder_max_shift_m: Option<f64>,
    /// The hips' line held against the trunk: the height of the right hip above the left one,
    /// along the trunk's up (hips' midpoint to neck), stays within this (m) of its median over
    /// the warm-up (of level, once that median is taken off as the labels' bias:
    /// [`FitConfig::hip_level_warmup_max_m`]); beyond it both hips are turned about their
    /// midpoint (width and midpoint kept). The forest's hip labels follow a raised thigh or a twisted pelvis (tracker_chain
    /// 3301, 3302: the tracked left hip minus the right one, against the truth, 3 mm in quiet
    /// standing but 17–51 mm in single-leg, twist, squat and arm-up postures), which tilts the
    /// SESC's torso frame. A real pelvic obliquity against the trunk (the swing side's drop in
    /// single-leg stance, a few degrees) stays within it: 20 mm over a 0.19 m wide pelvis is
    /// 6°. The trunk's own lateral lean moves the neck and the hips' line with it, so it is
    /// not held. `None`: the hips as measured.
    pub hip_max_tilt_m: Option<f64>,
    /// The hips' line levelled from the warm-up on: a person standing still in the warm-up
    /// has a nearly level pelvis (a real obliquity is a few millimetres over a ~0.19 m
    /// pelvis), so the warm-up's median tilt (see [`FitConfig::hip_max_tilt_m`]), up to this
    /// (m) in size, is taken for a bias of the hips' labels and taken off every later frame's
    /// tilt; the hold then keeps the tilt within `hip_max_tilt_m` of what remains (of level,
    /// when the warm-up's tilt is within this). The forest labels one hip higher than the
    /// other in quiet standing on some subjects, for the whole session: tracker_chain 3502,
    /// the right hip's labels' centre 55 mm too high and the left's 19 mm too low against the
    /// oracle's labels of the same pixels in the calibration session's warm-up (the joint
    /// step on the oracle's labels: 4 mm), the fitted line tilted 59 mm (calibration) and
    /// 37 mm (held-out) from the start, which the hold kept (`examples/hip_labels`,
    /// 2026-12-18). A tilt held or kept, afterwards, is a change from the warm-up's stance:
    /// a single-leg stance's obliquity passes as before. Only with `hip_max_tilt_m`; `None`
    /// or 0: the hold around the warm-up's tilt as measured.
    pub hip_level_warmup_max_m: Option<f64>,
    /// A knee is put in its leg's plane (hip, foot and the body's forward): its offset across
    /// the plane is dropped, its place along the hip–foot line and forward of it kept (at
    /// least `knee_behind_max_m` behind). The forest's knee labels of heavy subjects, whose
    /// thighs touch, stray across the view (issue 10: knee p95 over 200 mm); hips and feet do
    /// not. (Until 2026-12-17 the knee was put on the line where the fixed lengths place it:
    /// that passed the feet's depth error on to the knees, rms 55 mm against the raw 37–41.)
    pub knee_in_leg_plane: bool,
    /// How far behind the hip–foot line a knee may be (m): a hyper-extended knee.
    pub knee_behind_max_m: f64,
    /// Thigh and shank lengths as shares of the leg (hip to foot joint, sampled while the leg
    /// is straight: hip–knee + knee–foot within `straight_leg_ratio` of hip–foot) instead of
    /// from the raw knees, and the knee put where those lengths place it along the hip–foot
    /// line (its forward offset stays its own). The forest's knee labels of heavy subjects sit
    /// 42–47 mm too low (issue 10, fourth pass), which the raw-knee lengths carried into every
    /// frame; hips and the feet's height (standing on their support) do not share that bias.
    /// The share is Winter's (2009, table 4.1): thigh 0.245 H against knee to ankle 0.246 H
    /// plus the ankle's 0.039 H less the foot joint's 0.023 H (40 mm at 1.75 m: the foot joint
    /// lies on the foot's axis), 0.245 / 0.507 = 0.483. `None`: lengths from the raw knees.
    pub thigh_share_of_leg: Option<f64>,
    pub straight_leg_ratio: f64,
    /// Upper arm and forearm lengths as shares of the arm (shoulder to hand joint, sampled
    /// while the arm is straight: shoulder–elbow + elbow–hand within `straight_arm_ratio` of
    /// shoulder–hand) instead of from the raw elbows, as the legs' are
    /// ([`Self::thigh_share_of_leg`]). The forest's elbow labels sit too close to the
    /// shoulder (issue 13, item 4: tracker_chain fitted upper arms 282–285 mm against true
    /// 325–349, forearms 309–352 against 283–320), and lengths from them carried the error
    /// into every frame while the straight arm's reach is nearly right. The share: see
    /// [`UPPER_ARM_SHARE_OF_ARM`]. The elbow is then put by the fit's projection onto the
    /// fixed lengths, as any joint is (putting it on the circle of elbows the two lengths
    /// allow between shoulder and hand, as the knee's rule does, was tried on 2026-12-18 and
    /// measured worse: tuning seeds 7800–7811, 7900–7911, 8300–8311 and tracker_chain 3302,
    /// elbows 1–4 mm rms worse, one hand 11 mm). `None`: lengths from the raw elbows.
    pub upper_arm_share_of_arm: Option<f64>,
    pub straight_arm_ratio: f64,
    /// A raw elbow and hand of one arm farther apart than the limb gate allows cannot both be
    /// right ([`FitConfig::limb_gate_ratio`]); with this set the hand is dropped (absent: the
    /// body model infers its forearm) whenever the elbow is within the upper arm's gate of
    /// the raw shoulder, instead of the less confident of the two. Otherwise a wrong hand
    /// (tracker_chain 3641, 3643: the left hand 260–310 mm rms with either elbow rule) that
    /// is the more confident one drops the elbow, which is then placed from the shoulder and
    /// that hand, towards it. `false`: the less confident one is dropped, as for the legs.
    pub arm_conflict_drops_hand: bool,
    /// Left/right consistency over time: a pair of raw elbows, hands, knees or feet that lies
    /// nearer the last frame's opposite joints (the sum of the two distances at most half of
    /// that to their own, and their own at least `swap_min_m`) is taken as the forest's
    /// left/right labels swapped, and swapped back before the filters see it.
    pub swap_test: bool,
    pub swap_min_m: f64,
    /// Adaptive (One-Euro) smoothing after the Kalman filter: cut-off (Hz) of a still joint…
    pub smooth_min_cutoff_hz: f64,
    /// …raised by this much per m/s of the joint's speed (Hz·s/m), so that motion is not
    /// lagged; `f64::INFINITY` as the minimum cut-off turns the stage off.
    pub smooth_beta: f64,
    /// Cut-off (Hz) of the speed estimate that drives the adaptive cut-off.
    pub smooth_speed_cutoff_hz: f64,
    /// A hand's evidence is contradictory, and the hand absent rather than wrong, when its raw
    /// estimate jumped faster than `hand_jump_speed_mps` between consecutive frames at least
    /// `hand_jumps_max` times within the last `hand_jump_window` frames (the forest's hand
    /// labels split between two places, the centre flipping between them: tuning seeds 7801 and
    /// 7911, hand p95 541 and 321 mm). A single mislabelled frame jumps twice (out and back);
    /// a hand moves at most 3.5 m/s. 4.5 m/s, 4 jumps in 15 frames (0.5 s): chosen on tuning
    /// seeds 7800–7811 and 7900–7911 against 3 jumps, 2, windows of 10 and 24 frames and 3.5
    /// and 6 m/s (docs/tracker.md, "The hands"). `hand_jumps_max` 0 turns the rule off. See
    /// [`SkeletonFitter::hand_contradicts`].
    pub hand_jump_speed_mps: f64,
    pub hand_jump_window: u32,
    pub hand_jumps_max: u32,
}

impl Default for FitConfig {
    fn default() -> Self {
        FitConfig {
            warmup_s: 2.0,
            warmup_samples: 30,
            sample_min_confidence: 0.5,
            warmup_fallback_factor: 2.0,
            sample_fallback_min_confidence: 0.1,
            recheck_samples: 90,
            recheck_tolerance: 0.15,
            max_speed_mps: 3.5,
            iterations: 4,
            up: [0.0, 1.0, 0.0],
            knee_flexion_deg: [-5.0, 150.0],
            elbow_flexion_max_deg: 150.0,
            head_max_tilt_deg: 60.0,
            thigh_max_elevation_deg: 0.0,
            accel_psd: 0.2,
            measurement_sigma_m: 0.02,
            bridge_s: 0.2,
            limb_bridge_s: 0.6,
            bridge_decay: 0.7,
            reset_gap_s: 1.0,
            gate_m: 0.15,
            gate_frames: 3,
            limb_gate_ratio: 1.3,
            reach_gate_ratio: 1.1,
            predict_missing_mid: true,
            elbow_from_points: true,
            arm_radius_m: 0.035,
            elbow_min_points: 12,
            shoulder_max_shift_m: Some(0.03),
            hip_max_tilt_m: Some(0.02),
            hip_level_warmup_max_m: Some(0.08),
            knee_in_leg_plane: true,
            knee_behind_max_m: 0.02,
            thigh_share_of_leg: Some(THIGH_SHARE_OF_LEG_WINTER),
            straight_leg_ratio: 1.02,
            upper_arm_share_of_arm: Some(UPPER_ARM_SHARE_OF_ARM),
            straight_arm_ratio: 1.02,
            arm_conflict_drops_hand: true,
            swap_test: true,
            swap_min_m: 0.15,
            smooth_min_cutoff_hz: 0.5,
            smooth_beta: 4.0,
            smooth_speed_cutoff_hz: 1.0,
            hand_jump_speed_mps: 4.5,
            hand_jump_window: 15,
            hand_jumps_max: 4,
        }
    }
}

/// The fitted skeleton of one frame, `Joint::CANONICAL` order (camera frame, m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SkeletonEstimate {
    pub joints: [Option<[f64; 3]>; 15],
    pub confidence: [f64; 15],
}

impl SkeletonEstimate {
    pub const EMPTY: SkeletonEstimate = SkeletonEstimate {
        joints: [None; 15],
        confidence: [0.0; 15],
    };
}

/// Bone length classes; left and right share one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoneClass {
    TorsoNeck,
    NeckHead,
    Clavicle,
    UpperArm,
    Forearm,
    TorsoPelvis,
    HalfPelvis,
    Thigh,
    Shank,
}

pub const BONE_CLASSES: usize = 9;

/// Node index of the pelvis (the hips' midpoint), after the 15 joints.
const PELVIS: usize = 15;
const NODES: usize = 16;

/// The tree rooted at the torso, parents before children: (parent, child, class).
const BONES: [(usize, usize, BoneClass); 15] = {
    use BoneClass::*;
    use Joint::*;
    [
        (Torso as usize, Neck as usize, TorsoNeck),
        (Neck as usize, Head as usize, NeckHead),
        (Neck as usize, LeftShoulder as usize, Clavicle),
        (Neck as usize, RightShoulder as usize, Clavicle),
        (LeftShoulder as usize, LeftElbow as usize, UpperArm),
        (RightShoulder as usize, RightElbow as usize, UpperArm),
        (LeftElbow as usize, LeftHand as usize, Forearm),
        (RightElbow as usize, RightHand as usize, Forearm),
        (Torso as usize, PELVIS, TorsoPelvis),
        (PELVIS, LeftHip as usize, HalfPelvis),
        (PELVIS, RightHip as usize, HalfPelvis),
        (LeftHip as usize, LeftKnee as usize, Thigh),
        (RightHip as usize, RightKnee as usize, Thigh),
        (LeftKnee as usize, LeftFoot as usize, Shank),
        (RightKnee as usize, RightFoot as usize, Shank),
    ]
};

/// The limbs, root → mid → end, with their bones' classes and the default bend of the mid
/// joint (`true`: towards the subject's front, the knee; `false`: behind, the elbow).
const LIMBS: [(usize, usize, usize, BoneClass, BoneClass, bool); 4] = {
    use BoneClass::*;
    use Joint::*;
    [
        (
            LeftShoulder as usize,
            LeftElbow as usize,
            LeftHand as usize,
            UpperArm,
            Forearm,
            false,
        ),
        (
            RightShoulder as usize,
            RightElbow as usize,
            RightHand as usize,
            UpperArm,
            Forearm,
            false,
        ),
        (
            LeftHip as usize,
            LeftKnee as usize,
            LeftFoot as usize,
            Thigh,
            Shank,
            true,
        ),
        (
            RightHip as usize,
            RightKnee as usize,
            RightFoot as usize,
            Thigh,
            Shank,
            true,
        ),
    ]
};

/// Why a raw estimate was not used (counted per joint, for diagnostics).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FitCounters {
    /// Raw estimates rejected by the limb plausibility gates.
    pub implausible: [u64; 15],
    /// Frames a mid joint (elbow, knee) was placed by inverse kinematics.
    pub predicted: [u64; 15],
    /// Frames a joint was held to [`FitConfig::max_speed_mps`].
    pub speed_limited: [u64; 15],
    /// Frames a left/right pair of raw estimates was swapped back ([`FitConfig::swap_test`]),
    /// counted at the left joint.
    pub swapped: [u64; 15],
    /// Frames a shoulder was held near its place on the trunk ([`FitConfig::shoulder_max_shift_m`]).
    pub shoulder_held: [u64; 15],
    /// Frames a hand was made absent because its raw estimates contradict each other
    /// ([`FitConfig::hand_jumps_max`]).
    pub hand_contradictory: [u64; 15],
    /// Frames the hips' line was held against the trunk ([`FitConfig::hip_max_tilt_m`]),
    /// counted at both hips (the warm-up's bias taken off alone,
    /// [`FitConfig::hip_level_warmup_max_m`], is not counted).
    pub hip_held: [u64; 15],
}

/// Where the mid joint of a two-link limb is: root `r`, end `e`, bone lengths `l1`, `l2`,
/// bent towards `bend` (any vector; its component across the limb counts). An end out of reach
/// gives the straight limb pointing at it.
pub fn two_link_mid(r: [f64; 3], e: [f64; 3], l1: f64, l2: f64, bend: [f64; 3]) -> [f64; 3] {
    let d = sub(e, r);
    let n = norm(d);
    if n < 1e-9 {
        return add(r, scale(normalize_or_keep(bend), l1));
    }
    let axis = scale(d, 1.0 / n);
    if n >= l1 + l2 {
        return add(r, scale(axis, l1));
    }
    let n = n.max((l1 - l2).abs());
    // distance along the axis to the circle of possible mid joints, and its radius
    let a = (n * n + l1 * l1 - l2 * l2) / (2.0 * n);
    let h = (l1 * l1 - a * a).max(0.0).sqrt();
    let mut perp = sub(bend, scale(axis, dot(bend, axis)));
    if norm(perp) < 1e-9 {
        // any direction across the limb
        let t = if axis[0].abs() < 0.9 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        perp = sub(t, scale(axis, dot(t, axis)));
    }
    add(add(r, scale(axis, a)), scale(normalize_or_keep(perp), h))
}

/// Distance (m) from `p` to the segment `a`–`b`.
fn segment_distance(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> f64 {
    let ab = sub(b, a);
    let l2 = dot(ab, ab);
    let t = if l2 > 1e-12 {
        (dot(sub(p, a), ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    norm(sub(p, add(a, scale(ab, t))))
}

/// Candidate elbows tried around the circle (every 10°), then refined to 1.25°.
const ELBOW_CANDIDATES: usize = 36;
/// A point farther than this from where the surface would be costs no more (m): the other
/// arm, the torso, a mislabelled blob.
const ELBOW_POINT_TRUNCATION_M: f64 = 0.05;
/// Below this circle radius the arm is straight enough that the line's midpoint is as good (m).
const ELBOW_STRAIGHT_RADIUS_M: f64 = 0.02;

/// The elbow of the arm shoulder `s` – hand `h` (upper arm `l1`, forearm `l2`, m) from the
/// depth pixels of the arm: the point of the circle of possible elbows (where the sphere of
/// radius `l1` about the shoulder meets the one of radius `l2` about the hand) whose two
/// bones best explain `points`, each point expected `radius_m` from its bone (the camera
/// sees the arm's surface; cost truncated at [`ELBOW_POINT_TRUNCATION_M`]). Only the points
/// within reach of both ends count. A straight arm (the circle under 2 cm) gives the elbow
/// on the line; fewer than `min_points` points: `None` (no evidence, absent rather than
/// wrong).
pub fn elbow_from_points(
    s: [f64; 3],
    h: [f64; 3],
    l1: f64,
    l2: f64,
    points: &[LabelledPoint],
    radius_m: f64,
    min_points: usize,
) -> Option<[f64; 3]> {
    let d = sub(h, s);
    let n = norm(d);
    if !(n > 1e-6 && l1 > 0.0 && l2 > 0.0 && finite(s) && finite(h)) {
        return None;
    }
    let axis = scale(d, 1.0 / n);
    let nc = n.clamp((l1 - l2).abs(), l1 + l2);
    let a = (nc * nc + l1 * l1 - l2 * l2) / (2.0 * nc);
    let radius = (l1 * l1 - a * a).max(0.0).sqrt();
    // the pixels that could be this arm, whatever its bend
    let margin = radius_m + ELBOW_POINT_TRUNCATION_M;
    let near: Vec<[f64; 3]> = points
        .iter()
        .filter(|p| is_arm(p.part))
        .map(|p| p.point_m.map(f64::from))
        .filter(|&p| norm(sub(p, s)) <= l1 + margin && norm(sub(p, h)) <= l2 + margin)
        .collect();
    if near.len() < min_points {
        return None;
    }
    if radius < ELBOW_STRAIGHT_RADIUS_M {
        return Some(add(s, scale(axis, a)));
    }
    let t = if axis[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let u = normalize_or_keep(sub(t, scale(axis, dot(t, axis))));
    let v = sesc_types::vec3::cross(axis, u);
    let centre = add(s, scale(axis, a));
    let at = |phi: f64| {
        add(
            centre,
            add(scale(u, radius * phi.cos()), scale(v, radius * phi.sin())),
        )
    };
    let tau2 = ELBOW_POINT_TRUNCATION_M * ELBOW_POINT_TRUNCATION_M;
    let cost = |e: [f64; 3]| -> f64 {
        near.iter()
            .map(|&p| {
                let dd = segment_distance(p, s, e).min(segment_distance(p, e, h)) - radius_m;
                (dd * dd).min(tau2)
            })
            .sum()
    };
    let step = std::f64::consts::TAU / ELBOW_CANDIDATES as f64;
    let (mut best_phi, mut best) = (0.0, f64::INFINITY);
    for k in 0..ELBOW_CANDIDATES {
        let phi = k as f64 * step;
        let c = cost(at(phi));
        if c < best {
            (best_phi, best) = (phi, c);
        }
    }
    // refine around the best candidate: halve the step three times
    let mut h_step = step / 2.0;
    for _ in 0..3 {
        for phi in [best_phi - h_step, best_phi + h_step] {
            let c = cost(at(phi));
            if c < best {
                (best_phi, best) = (phi, c);
            }
        }
        h_step /= 2.0;
    }
    Some(at(best_phi))
}

/// Upper arm, elbow, forearm or hand, either side (the other arm is kept off by distance).
fn is_arm(p: BodyPart) -> bool {
    use BodyPart::*;
    matches!(
        p,
        LeftUpperArm
            | LeftElbow
            | LeftForearm
            | LeftHand
            | RightUpperArm
            | RightElbow
            | RightForearm
            | RightHand
    )
}

/// Constant-velocity Kalman filter of one joint (the three axes share the covariance).
#[derive(Debug, Clone, Copy, Default)]
struct JointFilter {
    live: bool,
    x: [f64; 3],
    v: [f64; 3],
    /// [[p_xx, p_xv], [p_xv, p_vv]]
    p: [f64; 3],
    confidence: f64,
    missing_frames: u32,
    missing_s: f64,
    outliers: u32,
    /// One-Euro stage: live, its output and the smoothed speed vector.
    euro_live: bool,
    euro_x: [f64; 3],
    euro_dx: [f64; 3],
}

impl JointFilter {
    fn start(&mut self, m: [f64; 3], confidence: f64, r: f64) {
        *self = JointFilter {
            live: true,
            x: m,
            v: [0.0; 3],
            p: [r, 0.0, 1.0],
            confidence,
            missing_frames: 0,
            missing_s: 0.0,
            outliers: 0,
            euro_live: true,
            euro_x: m,
            euro_dx: [0.0; 3],
        };
    }

    /// The One-Euro stage on the Kalman output `x`: a low cut-off while the joint is still,
    /// a higher one as it moves.
    fn euro(&mut self, x: [f64; 3], dt: f64, c: &FitConfig) -> [f64; 3] {
        if c.smooth_min_cutoff_hz.is_infinite() {
            return x;
        }
        if !self.euro_live {
            self.euro_live = true;
            self.euro_x = x;
            self.euro_dx = [0.0; 3];
            return x;
        }
        if dt <= 0.0 {
            return self.euro_x;
        }
        let alpha = |fc: f64| {
            let tau = 1.0 / (std::f64::consts::TAU * fc.max(1e-6));
            1.0 / (1.0 + tau / dt)
        };
        let lerp = |a: [f64; 3], b: [f64; 3], k: f64| add(a, scale(sub(b, a), k));
        let dx = scale(sub(x, self.euro_x), 1.0 / dt);
        self.euro_dx = lerp(self.euro_dx, dx, alpha(c.smooth_speed_cutoff_hz));
        let fc = c.smooth_min_cutoff_hz + c.smooth_beta * norm(self.euro_dx);
        self.euro_x = lerp(self.euro_x, x, alpha(fc));
        self.euro_x
    }

    /// One step; returns the smoothed position and its confidence, `None` when dropped.
    fn step(
        &mut self,
        meas: Option<&JointEstimate>,
        dt: f64,
        bridge_s: f64,
        c: &FitConfig,
    ) -> Option<([f64; 3], f64)> {
        let meas = meas.filter(|m| finite(m.position_m) && m.confidence.is_finite());
        let r_of = |conf: f64| c.measurement_sigma_m.powi(2) / conf.clamp(0.05, 1.0);
        if !self.live {
            let m = meas?;
            self.start(m.position_m, m.confidence, r_of(m.confidence));
            return Some((self.x, self.confidence));
        }
        // predict
        self.x = add(self.x, scale(self.v, dt));
        let [pxx, pxv, pvv] = self.p;
        let q = c.accel_psd;
        self.p = [
            pxx + 2.0 * dt * pxv + dt * dt * pvv + q * dt.powi(3) / 3.0,
            pxv + dt * pvv + q * dt * dt / 2.0,
            pvv + q * dt,
        ];
        let meas = match meas {
            Some(m) if norm(sub(m.position_m, self.x)) > c.gate_m => {
                self.outliers += 1;
                if self.outliers >= c.gate_frames {
                    self.start(m.position_m, m.confidence, r_of(m.confidence));
                    return Some((self.x, self.confidence));
                }
                None
            }
            other => other,
        };
        match meas {
            Some(m) => {
                let r = r_of(m.confidence);
                self.outliers = 0;
                let [pxx, pxv, pvv] = self.p;
                let s = pxx + r;
                let (kx, kv) = (pxx / s, pxv / s);
                let innov = sub(m.position_m, self.x);
                self.x = add(self.x, scale(innov, kx));
                self.v = add(self.v, scale(innov, kv));
                self.p = [(1.0 - kx) * pxx, (1.0 - kx) * pxv, pvv - kv * pxv];
                self.confidence = m.confidence.clamp(0.0, 1.0);
                self.missing_frames = 0;
                self.missing_s = 0.0;
            }
            None => {
                self.missing_frames += 1;
                self.missing_s += dt;
                if self.missing_s > bridge_s {
                    self.live = false;
                    return None;
                }
                // damp the velocity so that a bridged joint does not run away
                self.v = scale(self.v, 0.5);
                self.confidence *= c.bridge_decay;
            }
        }
        let x = self.x;
        Some((self.euro(x, dt, c), self.confidence))
    }
}

/// Stateful skeleton fitter: feed it one frame of raw joints at a time.
#[derive(Debug, Clone)]
pub struct SkeletonFitter {
    config: FitConfig,
    filters: [JointFilter; 15],
    /// Bone length samples and the lower confidence of their two ends.
    samples: [Vec<(f64, f64)>; BONE_CLASSES],
    /// With [`FitConfig::upper_arm_share_of_arm`], the arm bones' samples from the raw elbows
    /// (upper arm, forearm) while their lengths are not fixed: an arm never seen straight by
    /// the fallback deadline takes its lengths from these.
    arm_raw_samples: [Vec<(f64, f64)>; 2],
    lengths: [Option<f64>; BONE_CLASSES],
    /// Per bone class, re-check windows in a row whose median disagreed with the fixed length.
    disagreements: [u32; BONE_CLASSES],
    /// The joints given on the last frame (for the speed limit).
    last_out: [Option<[f64; 3]>; 15],
    first_t: Option<f64>,
    last_t: Option<f64>,
    last_seen_t: Option<f64>,
    /// Per limb ([`LIMBS`]), the last fitted mid joint's offset across the limb.
    bends: [Option<[f64; 3]>; 4],
    /// Per limb, the One-Euro stage of a predicted mid joint (live while it is predicted).
    mid_smooth: [JointFilter; 4],
    /// Shoulder–hand distances (m, left and right pooled) while an arm bone has no length;
    /// their median once the warm-up is over is the arm's provisional length (upper arm plus
    /// forearm) until both arm bones have their own.
    reach: WarmupMedian<1>,
    /// Shoulder offsets from the hips' midpoint in the trunk frame (left, right), their
    /// warm-up medians the places the shoulders are held near ([`FitConfig::shoulder_max_shift_m`]).
    shoulder_places: [WarmupMedian<3>; 2],
    /// Per hand (left, right): the last frame's raw estimate and, one bit per frame (newest
    /// lowest), whether it jumped ([`FitConfig::hand_jump_speed_mps`]).
    hand_last_raw: [Option<[f64; 3]>; 2],
    hand_jump_bits: [u32; 2],
    /// The hips' tilt (right minus left hip along the trunk's up), its warm-up median the
    /// labels' bias taken off afterwards ([`FitConfig::hip_level_warmup_max_m`]) and the tilt
    /// the hips' line is held near ([`FitConfig::hip_max_tilt_m`]).
    hip_tilt: WarmupMedian<1>,
    counters: FitCounters,
}

/// Where an elbow is put on the shoulder–hand line while the arm has no bone lengths: the
/// upper arm's share of the arm, shoulder–elbow against elbow–hand centre, is 0.186 against
/// 0.146 + half of 0.108 body heights in Winter's table (0.48); the renderer's body has 0.52.
/// The middle is taken. Only without [`FitConfig::upper_arm_share_of_arm`], whose share is
/// used instead.
const UPPER_ARM_SHARE: f64 = 0.5;
/// See [`FitConfig::thigh_share_of_leg`].
pub const THIGH_SHARE_OF_LEG_WINTER: f64 = 0.483;
/// See [`FitConfig::upper_arm_share_of_arm`]: shoulder–elbow over shoulder–hand joint of a
/// straight arm. Where the hand joint lies decides it: Winter's (2009, table 4.1) upper arm
/// 0.186 H against the forearm's 0.146 H gives 0.56 with the joint at the wrist, 0.48 at the
/// hand's middle (half of its 0.108 H). The bodies the tracker is measured on have it between:
/// the renderer's standing pose 0.517, `sesc simulate`'s subjects 0.186 / (0.186 + 0.160) =
/// 0.538 on average (each length × U(0.95, 1.05)). 0.53 is taken from those two synthetic
/// bodies, not from an independent anthropometric source: on a real Kinect the hand joint's
/// place is not verified.
pub const UPPER_ARM_SHARE_OF_ARM: f64 = 0.53;
/// …and only while the hand is this many provisional arm lengths from the shoulder: nearly
/// straight (the elbow then lies within 0.16 arm lengths of the line), not farther than an arm
/// reaches (a mislabelled hand). Otherwise the elbow is left out: how far a bent arm bends is
/// not known without the lengths.
const PROVISIONAL_REACH_RATIO: [f64; 2] = [0.95, 1.15];

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// The median of the samples within 3 median absolute deviations (scaled to σ) of the median:
/// a few mislabelled frames (a foot found on the board's edge) do not move it.
fn robust_median(v: &[f64]) -> f64 {
    let m = median(v);
    let dev: Vec<f64> = v.iter().map(|x| (x - m).abs()).collect();
    let mad = 1.4826 * median(&dev);
    let kept: Vec<f64> = v
        .iter()
        .copied()
        .filter(|x| (x - m).abs() <= 3.0 * mad.max(0.005))
        .collect();
    if kept.is_empty() {
        m
    } else {
        median(&kept)
    }
}

/// Values of a quantity seen during the warm-up, and their robust median per component once
/// the warm-up is over: the reference a rule holds the quantity to afterwards (the hips' tilt,
/// each shoulder's place on the trunk, the arm's reach).
#[derive(Debug, Clone)]
struct WarmupMedian<const N: usize> {
    samples: Vec<[f64; N]>,
    reference: Option<[f64; N]>,
}

impl<const N: usize> Default for WarmupMedian<N> {
    fn default() -> Self {
        WarmupMedian {
            samples: Vec::new(),
            reference: None,
        }
    }
}

impl<const N: usize> WarmupMedian<N> {
    fn push(&mut self, v: [f64; N]) {
        self.samples.push(v);
    }

    /// Sets the reference once `elapsed_s` is past the warm-up and enough values were seen
    /// (`FitConfig::warmup_s`, `warmup_samples`); the values are then let go.
    fn settle(&mut self, elapsed_s: f64, c: &FitConfig) {
        if self.reference.is_none()
            && elapsed_s >= c.warmup_s
            && self.samples.len() >= c.warmup_samples
        {
            let v = &self.samples;
            self.reference = Some(std::array::from_fn(|i| {
                robust_median(&v.iter().map(|s| s[i]).collect::<Vec<_>>())
            }));
            self.samples = Vec::new();
        }
    }
}

/// Rotates unit `b` in the plane of unit `a` and `b` so that their angle becomes `theta`
/// (`e` is the unit component of `b` perpendicular to `a`).
fn at_angle(a: [f64; 3], e: [f64; 3], theta: f64) -> [f64; 3] {
    add(scale(a, theta.cos()), scale(e, theta.sin()))
}

/// Limits the elevation of unit `d` above the plane normal to `up` to within
/// [asin(min_up), asin(max_up)]; `fallback` is a horizontal direction for a vertical `d`.
fn clamp_elevation(
    d: [f64; 3],
    up: [f64; 3],
    min_up: f64,
    max_up: f64,
    fallback: [f64; 3],
) -> [f64; 3] {
    let h = dot(d, up);
    if h >= min_up && h <= max_up {
        return d;
    }
    let hc = h.clamp(min_up, max_up);
    let horiz = sub(d, scale(up, h));
    let horiz = if norm(horiz) > 1e-9 {
        normalize_or_keep(horiz)
    } else {
        normalize_or_keep(sub(fallback, scale(up, dot(fallback, up))))
    };
    add(scale(horiz, (1.0 - hc * hc).max(0.0).sqrt()), scale(up, hc))
}

impl SkeletonFitter {
    pub fn new(config: FitConfig) -> SkeletonFitter {
        SkeletonFitter {
            config,
            filters: [JointFilter::default(); 15],
            samples: Default::default(),
            arm_raw_samples: Default::default(),
            lengths: [None; BONE_CLASSES],
            disagreements: [0; BONE_CLASSES],
            last_out: [None; 15],
            first_t: None,
            last_t: None,
            last_seen_t: None,
            bends: [None; 4],
            mid_smooth: [JointFilter::default(); 4],
            reach: WarmupMedian::default(),
            shoulder_places: Default::default(),
            hand_last_raw: [None; 2],
            hand_jump_bits: [0; 2],
            hip_tilt: WarmupMedian::default(),
            counters: FitCounters::default(),
        }
    }

    /// What the plausibility gates and the mid-joint prediction did since the start (a reset
    /// keeps them).
    pub fn counters(&self) -> FitCounters {
        self.counters
    }

    pub fn config(&self) -> &FitConfig {
        &self.config
    }

    /// Forgets everything: filters, bone samples and lengths.
    pub fn reset(&mut self) {
        let counters = self.counters;
        *self = SkeletonFitter::new(self.config.clone());
        self.counters = counters;
    }

    /// The fixed bone lengths (m) by [`BoneClass`], `None` while still warming up.
    pub fn bone_lengths(&self) -> [Option<f64>; BONE_CLASSES] {
        self.lengths
    }

    /// True once every bone class has a fixed length.
    pub fn is_calibrated(&self) -> bool {
        self.lengths.iter().all(|l| l.is_some())
    }

    /// Feeds one frame (time `t_s`, s) and returns the fitted skeleton.
    pub fn update(&mut self, raw: &RawJoints, t_s: f64) -> SkeletonEstimate {
        self.update_joints(&raw.joints, t_s)
    }

    /// [`Self::update`] from the joints alone (a missing elbow is then bent as last seen).
    pub fn update_joints(
        &mut self,
        raw: &[Option<JointEstimate>; 15],
        t_s: f64,
    ) -> SkeletonEstimate {
        self.update_inner(raw, None, t_s)
    }

    /// [`Self::update`] with the labelled person points the joints came from: a missing
    /// elbow is placed from them ([`FitConfig::elbow_from_points`]).
    pub fn update_with_points(
        &mut self,
        raw: &RawJoints,
        points: &[LabelledPoint],
        t_s: f64,
    ) -> SkeletonEstimate {
        self.update_inner(&raw.joints, Some(points), t_s)
    }

    fn update_inner(
        &mut self,
        raw: &[Option<JointEstimate>; 15],
        points: Option<&[LabelledPoint]>,
        t_s: f64,
    ) -> SkeletonEstimate {
        if !t_s.is_finite() {
            return SkeletonEstimate::EMPTY;
        }
        let any = raw
            .iter()
            .flatten()
            .any(|m| finite(m.position_m) && m.confidence.is_finite());
        let gone = match (self.last_seen_t, self.last_t) {
            (Some(seen), Some(last)) => t_s - seen > self.config.reset_gap_s || t_s < last,
            _ => false,
        };
        if gone {
            self.reset();
        }
        let dt = self.last_t.map_or(0.0, |l| (t_s - l).clamp(0.0, 1.0));
        self.last_t = Some(t_s);
        self.first_t.get_or_insert(t_s);
        if any {
            self.last_seen_t = Some(t_s);
        }

        self.sample_bones(raw, t_s);

        let mut x = [[0.0; 3]; NODES];
        let mut w = [0.0; NODES];
        let mut present = [false; NODES];
        let mut out = SkeletonEstimate::EMPTY;
        // roots first, then the limbs' mid joints, then their ends: each limb gate compares a
        // raw estimate with the parent already smoothed this frame
        let is_mid = |j: usize| LIMBS.iter().any(|l| l.1 == j);
        let is_end = |j: usize| LIMBS.iter().any(|l| l.2 == j);
        let mut measured = [false; 15];
        let unswapped = self.unswapped(raw);
        let (consistent, hand_dropped) = self.consistent_limbs(&unswapped);
        let raw = &consistent;
        let order = (0..15)
            .filter(|&j| !is_mid(j) && !is_end(j))
            .chain((0..15).filter(|&j| is_mid(j)))
            .chain((0..15).filter(|&j| is_end(j)));
        let mut shoulders_done = false;
        for j in order {
            if is_mid(j) && !shoulders_done {
                // the roots are smoothed: the hips' line, then the shoulders (in the frame the
                // hips give) on the trunk before the arms' gates
                self.hips_on_trunk(&mut x, &present, t_s);
                self.shoulders_on_trunk(&mut x, &present, t_s);
                shoulders_done = true;
            }
            let meas = raw[j]
                .as_ref()
                .filter(|m| finite(m.position_m) && m.confidence.is_finite());
            // a hand dropped for its elbow still counts for the jump rule: its estimate
            // was there (`FitConfig::arm_conflict_drops_hand`)
            let seen = if hand_dropped[j] {
                unswapped[j]
                    .as_ref()
                    .filter(|m| finite(m.position_m) && m.confidence.is_finite())
            } else {
                meas
            };
            if self.hand_contradicts(j, seen.map(|m| m.position_m), dt) {
                // absent rather than wrong: the filter forgets the hand
                self.filters[j].live = false;
                self.counters.hand_contradictory[j] += 1;
                continue;
            }
            let meas = match meas {
                Some(m) if !self.plausible(j, m.position_m, &x, &present, &measured) => {
                    self.counters.implausible[j] += 1;
                    None
                }
                other => other,
            };
            measured[j] = meas.is_some();
            let limb_root = LIMBS.iter().find(|l| l.2 == j).map(|l| l.0);
            let bridge_s = match limb_root {
                Some(r) if measured[r] => self.config.limb_bridge_s,
                _ => self.config.bridge_s,
            };
            if let Some((p, c)) = self.filters[j].step(meas, dt, bridge_s, &self.config) {
                x[j] = p;
                w[j] = c;
                present[j] = true;
                out.confidence[j] = c;
            }
        }
        if self.config.predict_missing_mid {
            self.predict_mids(
                &mut x,
                &mut w,
                &mut present,
                &mut out.confidence,
                dt,
                points,
            );
        }
        if self.config.knee_in_leg_plane {
            self.knees_in_leg_plane(&mut x, &present);
        }
        let (lh, rh) = (Joint::LeftHip as usize, Joint::RightHip as usize);
        if present[lh] && present[rh] {
            x[PELVIS] = mid(x[lh], x[rh]);
            w[PELVIS] = w[lh].min(w[rh]);
            present[PELVIS] = true;
        }
        self.fit(&mut x, &w, &present);
        // no joint moves faster than a body can: a jump is followed at the speed limit
        let max_step = self.config.max_speed_mps * dt;
        for j in 0..15 {
            if let (true, Some(prev)) = (present[j], self.last_out[j]) {
                let d = sub(x[j], prev);
                let n = norm(d);
                if dt > 0.0 && n > max_step {
                    x[j] = add(prev, scale(d, max_step / n));
                    self.counters.speed_limited[j] += 1;
                }
            }
        }
        for j in 0..15 {
            if present[j] {
                out.joints[j] = Some(x[j]);
            }
        }
        self.last_out = out.joints;
        for (k, &(r, m, e, ..)) in LIMBS.iter().enumerate() {
            if present[r] && present[m] && present[e] {
                let axis = normalize_or_keep(sub(x[e], x[r]));
                let off = sub(x[m], x[r]);
                let across = sub(off, scale(axis, dot(off, axis)));
                if norm(across) > 1e-3 {
                    self.bends[k] = Some(normalize_or_keep(across));
                }
            }
        }
        out
    }

    /// See [`FitConfig::swap_test`]: the raw pairs whose labels are swapped against the last
    /// output, swapped back.
    fn unswapped(&mut self, raw: &[Option<JointEstimate>; 15]) -> [Option<JointEstimate>; 15] {
        let mut out = *raw;
        if !self.config.swap_test {
            return out;
        }
        use Joint::*;
        for (l, r) in [
            (LeftElbow, RightElbow),
            (LeftHand, RightHand),
            (LeftKnee, RightKnee),
            (LeftFoot, RightFoot),
        ] {
            let (l, r) = (l as usize, r as usize);
            let (Some(ml), Some(mr), Some(pl), Some(pr)) =
                (out[l], out[r], self.last_out[l], self.last_out[r])
            else {
                continue;
            };
            let own = norm(sub(ml.position_m, pl)) + norm(sub(mr.position_m, pr));
            let crossed = norm(sub(ml.position_m, pr)) + norm(sub(mr.position_m, pl));
            // (NaN compares false: no swap)
            if own >= self.config.swap_min_m && crossed <= 0.5 * own {
                out.swap(l, r);
                self.counters.swapped[l] += 1;
            }
        }
        out
    }

    /// Label consistency within each limb: a raw mid joint and end farther apart than the
    /// limb gate allows cannot both be right; the less confident one is dropped (usually the
    /// forest's elbow, which is then placed from shoulder and hand), except that an arm's hand
    /// is dropped while its elbow is within the upper arm's gate of the shoulder
    /// ([`FitConfig::arm_conflict_drops_hand`]). Also says which hands were dropped that way.
    fn consistent_limbs(
        &mut self,
        raw: &[Option<JointEstimate>; 15],
    ) -> ([Option<JointEstimate>; 15], [bool; 15]) {
        let mut out = *raw;
        let mut hand_dropped = [false; 15];
        let c = &self.config;
        for &(r, m, e, upper, lower, knee) in &LIMBS {
            let Some(l2) = self.lengths[lower as usize] else {
                continue;
            };
            let (Some(mm), Some(me)) = (out[m], out[e]) else {
                continue;
            };
            if !(finite(mm.position_m) && finite(me.position_m)) {
                continue;
            }
            if norm(sub(me.position_m, mm.position_m)) > c.limb_gate_ratio * l2 {
                // see `FitConfig::arm_conflict_drops_hand`
                let elbow_on_arm = !knee
                    && c.arm_conflict_drops_hand
                    && match (out[r], self.lengths[upper as usize]) {
                        (Some(mr), Some(l1)) => {
                            norm(sub(mm.position_m, mr.position_m)) <= c.limb_gate_ratio * l1
                        }
                        _ => false,
                    };
                let drop = if !elbow_on_arm && mm.confidence <= me.confidence {
                    m
                } else {
                    e
                };
                out[drop] = None;
                hand_dropped[drop] = elbow_on_arm;
                self.counters.implausible[drop] += 1;
            }
        }
        (out, hand_dropped)
    }

    /// The limb gates for the raw estimate `p` of joint `j` (see [`FitConfig::limb_gate_ratio`]).
    fn plausible(
        &self,
        j: usize,
        p: [f64; 3],
        x: &[[f64; 3]; NODES],
        present: &[bool; NODES],
        measured: &[bool; 15],
    ) -> bool {
        let c = &self.config;
        for &(r, m, e, upper, lower, _) in &LIMBS {
            let (Some(l1), Some(l2)) = (self.lengths[upper as usize], self.lengths[lower as usize])
            else {
                continue;
            };
            if j == m && present[r] && norm(sub(p, x[r])) > c.limb_gate_ratio * l1 {
                return false;
            }
            if j == e {
                if present[r] && norm(sub(p, x[r])) > c.reach_gate_ratio * (l1 + l2) {
                    return false;
                }
                if present[m] && measured[m] && norm(sub(p, x[m])) > c.limb_gate_ratio * l2 {
                    return false;
                }
            }
        }
        true
    }

    /// Places each missing mid joint whose root and end are present (two-link inverse
    /// kinematics with the fixed lengths, bent as last fitted, else the limb's default bend).
    fn predict_mids(
        &mut self,
        x: &mut [[f64; 3]; NODES],
        w: &mut [f64; NODES],
        present: &mut [bool; NODES],
        confidence: &mut [f64; 15],
        dt: f64,
        points: Option<&[LabelledPoint]>,
    ) {
        let up = normalize_or_keep(self.config.up);
        let (lh, rh) = (Joint::LeftHip as usize, Joint::RightHip as usize);
        let (ls, rs) = (Joint::LeftShoulder as usize, Joint::RightShoulder as usize);
        let lat = if present[lh] && present[rh] {
            sub(x[rh], x[lh])
        } else if present[ls] && present[rs] {
            sub(x[rs], x[ls])
        } else {
            [1.0, 0.0, 0.0]
        };
        let lateral = normalize_or_keep(sub(lat, scale(up, dot(lat, up))));
        // the subject's front, as in the fit's knee limit
        let forward = sesc_types::vec3::cross(up, lateral);
        for (k, &(r, m, e, upper, lower, knee)) in LIMBS.iter().enumerate() {
            if present[m] || !(present[r] && present[e]) {
                self.mid_smooth[k].euro_live = false;
                continue;
            }
            let c = &self.config;
            let from_points = |l1: f64, l2: f64| {
                elbow_from_points(
                    x[r],
                    x[e],
                    l1,
                    l2,
                    points.unwrap_or(&[]),
                    c.arm_radius_m,
                    c.elbow_min_points,
                )
            };
            let placed = match (
                self.lengths[upper as usize],
                self.lengths[lower as usize],
                self.reach.reference.map(|[r]| r),
            ) {
                (Some(l1), Some(l2), _) if !knee && c.elbow_from_points && points.is_some() => {
                    from_points(l1, l2)
                }
                (Some(l1), Some(l2), _) => {
                    let bend =
                        self.bends[k].unwrap_or(if knee { forward } else { scale(forward, -1.0) });
                    Some(two_link_mid(x[r], x[e], l1, l2, bend))
                }
                // an arm without its bone lengths yet, with its pixels: the provisional arm's
                // shares, the elbow where the pixels put it (bent or not; a hand beyond reach
                // is a mislabelled one)
                (_, _, Some(arm))
                    if upper == BoneClass::UpperArm
                        && c.elbow_from_points
                        && points.is_some()
                        && norm(sub(x[e], x[r])) <= PROVISIONAL_REACH_RATIO[1] * arm =>
                {
                    let share = c.upper_arm_share_of_arm.unwrap_or(UPPER_ARM_SHARE);
                    from_points(share * arm, (1.0 - share) * arm)
                }
                // without the pixels: on the shoulder–hand line, and only for a nearly
                // straight arm (how far a bent one bends is not known: absent then)
                (_, _, Some(arm))
                    if upper == BoneClass::UpperArm
                        && (PROVISIONAL_REACH_RATIO[0] * arm
                            ..=PROVISIONAL_REACH_RATIO[1] * arm)
                            .contains(&norm(sub(x[e], x[r]))) =>
                {
                    let share = c.upper_arm_share_of_arm.unwrap_or(UPPER_ARM_SHARE);
                    Some(add(x[r], scale(sub(x[e], x[r]), share)))
                }
                _ => None,
            };
            // no evidence for where the mid joint is: absent rather than wrong
            let Some(p) = placed else {
                self.mid_smooth[k].euro_live = false;
                continue;
            };
            // smoothed like a measured joint; the fit then restores the exact lengths
            x[m] = self.mid_smooth[k].euro(p, dt, &self.config);
            w[m] = 0.5 * w[r].min(w[e]);
            confidence[m] = w[m];
            present[m] = true;
            self.counters.predicted[m] += 1;
        }
    }

    /// The trunk frame (lateral, up, forward; unit vectors) from the neck and the hips.
    fn trunk_frame(x: &[[f64; 3]; NODES], present: &[bool; NODES]) -> Option<[[f64; 3]; 3]> {
        use Joint::*;
        let (n, lh, rh) = (Neck as usize, LeftHip as usize, RightHip as usize);
        if !(present[n] && present[lh] && present[rh]) {
            return None;
        }
        // up from the hips' midpoint, not the torso joint: the chest's labels follow a
        // raised arm too, and the longer base turns less with a few centimetres of error
        let up = sesc_types::vec3::normalize(sub(x[n], mid(x[lh], x[rh])))?;
        let lat = sub(x[rh], x[lh]);
        let lateral = sesc_types::vec3::normalize(sub(lat, scale(up, dot(lat, up))))?;
        let forward = sesc_types::vec3::cross(up, lateral);
        Some([lateral, up, forward])
    }

    /// See [`FitConfig::hand_jumps_max`]: records whether hand `j`'s raw estimate `raw`
    /// jumped from the last frame's and says whether the hand's recent estimates contradict
    /// each other (false for the other joints).
    fn hand_contradicts(&mut self, j: usize, raw: Option<[f64; 3]>, dt: f64) -> bool {
        let k = match j {
            j if j == Joint::LeftHand as usize => 0,
            j if j == Joint::RightHand as usize => 1,
            _ => return false,
        };
        let c = &self.config;
        let window = c.hand_jump_window.clamp(1, 32);
        let jumped = match (raw, self.hand_last_raw[k]) {
            (Some(p), Some(q)) if dt > 0.0 => norm(sub(p, q)) > c.hand_jump_speed_mps * dt,
            _ => false,
        };
        self.hand_last_raw[k] = raw;
        let mask = if window >= 32 {
            u32::MAX
        } else {
            (1u32 << window) - 1
        };
        self.hand_jump_bits[k] = ((self.hand_jump_bits[k] << 1) | u32::from(jumped)) & mask;
        c.hand_jumps_max > 0 && self.hand_jump_bits[k].count_ones() >= c.hand_jumps_max
    }

    /// See [`FitConfig::hip_max_tilt_m`]. The trunk frame does not change: its up is from the
    /// hips' midpoint (kept) and its lateral is the hips' line less its up component.
    fn hips_on_trunk(&mut self, x: &mut [[f64; 3]; NODES], present: &[bool; NODES], t_s: f64) {
        let Some(max_tilt) = self.config.hip_max_tilt_m else {
            return;
        };
        let Some([_, up, _]) = Self::trunk_frame(x, present) else {
            return;
        };
        let (lh, rh) = (Joint::LeftHip as usize, Joint::RightHip as usize);
        let h = sub(x[rh], x[lh]);
        let tilt = dot(h, up);
        if !tilt.is_finite() {
            return;
        }
        let Some([r]) = self.hip_tilt.reference else {
            self.hip_tilt.push([tilt]);
            self.hip_tilt
                .settle(t_s - self.first_t.unwrap_or(t_s), &self.config);
            return;
        };
        // the warm-up's tilt, up to the bound, is the labels' bias: off every frame
        let bias = self
            .config
            .hip_level_warmup_max_m
            .filter(|b| b.is_finite())
            .map_or(0.0, |b| r.clamp(-b.abs(), b.abs()));
        let levelled = tilt - bias;
        let held = levelled.clamp(r - bias - max_tilt, r - bias + max_tilt);
        if held == tilt {
            return;
        }
        let clamped = held != levelled;
        // the width kept: the line's part across the up scaled to make up for the change
        let across = sub(h, scale(up, tilt));
        let (width, a) = (norm(h), norm(across));
        if a < 1e-9 || held.abs() >= width {
            return;
        }
        let h = add(
            scale(across, (width * width - held * held).sqrt() / a),
            scale(up, held),
        );
        let m = mid(x[lh], x[rh]);
        let (l, r) = (sub(m, scale(h, 0.5)), add(m, scale(h, 0.5)));
        if finite(l) && finite(r) {
            x[lh] = l;
            x[rh] = r;
            if clamped {
                self.counters.hip_held[lh] += 1;
                self.counters.hip_held[rh] += 1;
            }
        }
    }

    /// See [`FitConfig::shoulder_max_shift_m`].
    fn shoulders_on_trunk(&mut self, x: &mut [[f64; 3]; NODES], present: &[bool; NODES], t_s: f64) {
        let Some(max_shift) = self.config.shoulder_max_shift_m else {
            return;
        };
        let Some(frame) = Self::trunk_frame(x, present) else {
            return;
        };
        // the offset from the hips' midpoint, not from the neck: the neck's labels follow a
        // raised arm too (subjects 3301, 3302 of tracker_chain: the neck 20 mm up with the left
        // arm forward-up, and the shoulder its 30 mm more on top of that, tilting the trunk's
        // frame that the SESC's torso term is taken in)
        let base = mid(x[Joint::LeftHip as usize], x[Joint::RightHip as usize]);
        let elapsed = t_s - self.first_t.unwrap_or(t_s);
        for (k, sh) in [Joint::LeftShoulder as usize, Joint::RightShoulder as usize]
            .into_iter()
            .enumerate()
        {
            if !present[sh] {
                continue;
            }
            let d = sub(x[sh], base);
            let o = frame.map(|a| dot(d, a));
            let place = &mut self.shoulder_places[k];
            let Some(r) = place.reference else {
                place.push(o);
                place.settle(elapsed, &self.config);
                continue;
            };
            let off = sub(o, r);
            let n = norm(off);
            if n > max_shift && n.is_finite() {
                let o = add(r, scale(off, max_shift / n));
                let placed = add(
                    base,
                    add(
                        add(scale(frame[0], o[0]), scale(frame[1], o[1])),
                        scale(frame[2], o[2]),
                    ),
                );
                if finite(placed) {
                    x[sh] = placed;
                    self.counters.shoulder_held[sh] += 1;
                }
            }
        }
    }

    /// See [`FitConfig::knee_in_leg_plane`].
    fn knees_in_leg_plane(&self, x: &mut [[f64; 3]; NODES], present: &[bool; NODES]) {
        let up = normalize_or_keep(self.config.up);
        let (lh, rh) = (Joint::LeftHip as usize, Joint::RightHip as usize);
        if !(present[lh] && present[rh]) {
            return; // no body frame to tell forward from sideways
        }
        let lat = sub(x[rh], x[lh]);
        let lateral = normalize_or_keep(sub(lat, scale(up, dot(lat, up))));
        let forward = sesc_types::vec3::cross(up, lateral);
        for &(r, m, e, upper, lower, knee) in &LIMBS {
            let (Some(l1), Some(l2)) = (self.lengths[upper as usize], self.lengths[lower as usize])
            else {
                continue;
            };
            if !(knee && present[r] && present[m] && present[e]) {
                continue;
            }
            let d = sub(x[e], x[r]);
            let n = norm(d);
            // (written so that NaN and zero lengths also leave the knee where it is)
            if !(l1 > 0.0 && l2 > 0.0 && n > 1e-6 && n >= 0.5 * (l1 + l2)) {
                continue; // a deep squat or a wrong foot: no line to put the knee on
            }
            let axis = scale(d, 1.0 / n);
            let front = sub(forward, scale(axis, dot(forward, axis)));
            if norm(front) < 0.3 {
                continue; // the leg points forward: its plane is not defined by forward
            }
            let front = normalize_or_keep(front);
            // the knee's own depth forward of the line (better than the line's: the fit then
            // restores the lengths), its place along the line its own too unless the lengths
            // are the leg's shares; its sideways offset from the leg's plane goes
            let k = sub(x[m], x[r]);
            let along = if self.config.thigh_share_of_leg.is_some() {
                // where the leg-split lengths put it (a straight leg's too-low raw knee is
                // raised, a bent one's height follows hip and foot)
                let nc = n.clamp((l1 - l2).abs(), l1 + l2);
                (nc * nc + l1 * l1 - l2 * l2) / (2.0 * nc) * (n / nc)
            } else {
                dot(k, axis)
            };
            let offset = dot(k, front).max(-self.config.knee_behind_max_m);
            let placed = add(add(x[r], scale(axis, along)), scale(front, offset));
            if finite(placed) {
                x[m] = placed;
            }
        }
    }

    fn sample_bones(&mut self, raw: &[Option<JointEstimate>; 15], t_s: f64) {
        let c = &self.config;
        let min_c = c
            .sample_min_confidence
            .min(c.sample_fallback_min_confidence);
        let pos = |j: usize| {
            raw[j]
                .filter(|m| m.confidence >= min_c && finite(m.position_m))
                .map(|m| (m.position_m, m.confidence))
        };
        let node = |n: usize| {
            if n == PELVIS {
                let (l, cl) = pos(Joint::LeftHip as usize)?;
                let (r, cr) = pos(Joint::RightHip as usize)?;
                Some((mid(l, r), cl.min(cr)))
            } else {
                pos(n)
            }
        };
        let leg_split = c.thigh_share_of_leg.filter(|s| *s > 0.0 && *s < 1.0);
        let arm_split = c.upper_arm_share_of_arm.filter(|s| *s > 0.0 && *s < 1.0);
        for (a, b, class) in BONES {
            let k = class as usize;
            if leg_split.is_some() && matches!(class, BoneClass::Thigh | BoneClass::Shank) {
                continue; // sampled from the whole leg below
            }
            let arm_bone = match class {
                BoneClass::UpperArm => Some(0),
                BoneClass::Forearm => Some(1),
                _ => None,
            };
            if let (Some(i), Some(_)) = (arm_bone, arm_split) {
                // sampled from the whole arm below; the raw elbow's kept for the fallback
                if let (None, Some((pa, ca)), Some((pb, cb))) = (self.lengths[k], node(a), node(b))
                {
                    self.arm_raw_samples[i].push((norm(sub(pb, pa)), ca.min(cb)));
                }
                continue;
            }
            if let (Some((pa, ca)), Some((pb, cb))) = (node(a), node(b)) {
                // once fixed, only confident samples, for the re-check
                if self.lengths[k].is_none() || ca.min(cb) >= c.sample_min_confidence {
                    self.samples[k].push((norm(sub(pb, pa)), ca.min(cb)));
                }
            }
        }
        // (an array, not a Vec: no allocation per frame)
        let splits = [
            leg_split.map(|s| (s, BoneClass::Thigh, BoneClass::Shank, c.straight_leg_ratio)),
            arm_split.map(|s| {
                (
                    s,
                    BoneClass::UpperArm,
                    BoneClass::Forearm,
                    c.straight_arm_ratio,
                )
            }),
        ];
        for (share, upper, lower, straight_ratio) in splits.into_iter().flatten() {
            for &(r, m, e, limb_upper, ..) in &LIMBS {
                if limb_upper != upper {
                    continue;
                }
                let (Some((pr, cr)), Some((pm, cm)), Some((pe, ce))) = (pos(r), pos(m), pos(e))
                else {
                    continue;
                };
                let limb = norm(sub(pe, pr));
                let through_mid = norm(sub(pm, pr)) + norm(sub(pe, pm));
                // a bent knee or elbow shortens root–end: only straight limbs measure the limb
                if !(limb > 0.0 && through_mid <= straight_ratio * limb) {
                    continue;
                }
                let conf = cr.min(cm).min(ce);
                let (ku, kl) = (upper as usize, lower as usize);
                if self.lengths[ku].is_none() || conf >= c.sample_min_confidence {
                    self.samples[ku].push((share * limb, conf));
                }
                if self.lengths[kl].is_none() || conf >= c.sample_min_confidence {
                    self.samples[kl].push(((1.0 - share) * limb, conf));
                }
            }
        }
        let elapsed = t_s - self.first_t.unwrap_or(t_s);
        let arm_unfixed = self.lengths[BoneClass::UpperArm as usize].is_none()
            || self.lengths[BoneClass::Forearm as usize].is_none();
        if arm_unfixed && self.reach.reference.is_none() {
            for (s, h) in [
                (Joint::LeftShoulder as usize, Joint::LeftHand as usize),
                (Joint::RightShoulder as usize, Joint::RightHand as usize),
            ] {
                if let (Some((ps, cs)), Some((ph, ch))) = (pos(s), pos(h)) {
                    if cs.min(ch) >= c.sample_min_confidence {
                        self.reach.push([norm(sub(ph, ps))]);
                    }
                }
            }
            self.reach.settle(elapsed, c);
        }
        for k in 0..BONE_CLASSES {
            if let Some(len) = self.lengths[k] {
                // re-checked as postures change: a window of confident samples whose median
                // disagrees with the fixed length, twice in a row, replaces it
                if self.samples[k].len() >= c.recheck_samples {
                    let v: Vec<f64> = self.samples[k].iter().map(|s| s.0).collect();
                    let m = robust_median(&v);
                    if (m - len).abs() > c.recheck_tolerance * len {
                        self.disagreements[k] += 1;
                        if self.disagreements[k] >= 2 {
                            self.lengths[k] = Some(m);
                            self.disagreements[k] = 0;
                        }
                    } else {
                        self.disagreements[k] = 0;
                    }
                    self.samples[k].clear();
                }
                continue;
            }
            if elapsed < c.warmup_s {
                continue;
            }
            let confident: Vec<f64> = self.samples[k]
                .iter()
                .filter(|s| s.1 >= c.sample_min_confidence)
                .map(|s| s.0)
                .collect();
            let fallback: Vec<f64> = self.samples[k]
                .iter()
                .filter(|s| s.1 >= c.sample_fallback_min_confidence)
                .map(|s| s.0)
                .collect();
            let late = elapsed >= c.warmup_fallback_factor * c.warmup_s;
            let chosen = if confident.len() >= c.warmup_samples {
                confident
            } else if late && fallback.len() >= c.warmup_samples {
                fallback
            } else if let Some(raw) = arm_split.and_then(|_| match k {
                // an arm never seen straight by the fallback deadline (mislabelled elbows or
                // shoulders, arms held bent): its lengths from the raw elbows, as before the
                // shares; the re-checks then run on straight-arm samples
                k if k == BoneClass::UpperArm as usize => Some(&self.arm_raw_samples[0]),
                k if k == BoneClass::Forearm as usize => Some(&self.arm_raw_samples[1]),
                _ => None,
            }) {
                let pick = |min: f64| -> Vec<f64> {
                    raw.iter().filter(|s| s.1 >= min).map(|s| s.0).collect()
                };
                let (confident, fallback) = (
                    pick(c.sample_min_confidence),
                    pick(c.sample_fallback_min_confidence),
                );
                if late && confident.len() >= c.warmup_samples {
                    confident
                } else if late && fallback.len() >= c.warmup_samples {
                    fallback
                } else {
                    continue;
                }
            } else {
                continue;
            };
            self.lengths[k] = Some(robust_median(&chosen));
            self.samples[k].clear();
            if let Some(i) = [BoneClass::UpperArm as usize, BoneClass::Forearm as usize]
                .iter()
                .position(|&a| a == k)
            {
                self.arm_raw_samples[i] = Vec::new();
            }
        }
    }

    /// Fits the bone tree to `x` in place: projection sweeps, then the exact pass with limits.
    fn fit(&self, x: &mut [[f64; 3]; NODES], w: &[f64; NODES], present: &[bool; NODES]) {
        let c = &self.config;
        for _ in 0..c.iterations {
            for (a, b, class) in BONES {
                let Some(len) = self.lengths[class as usize] else {
                    continue;
                };
                if !(present[a] && present[b]) {
                    continue;
                }
                let d = sub(x[b], x[a]);
                let n = norm(d);
                if n < 1e-9 {
                    continue;
                }
                let (ia, ib) = (1.0 / (w[a] + 0.05), 1.0 / (w[b] + 0.05));
                let corr = scale(d, (n - len) / n);
                x[a] = add(x[a], scale(corr, ia / (ia + ib)));
                x[b] = sub(x[b], scale(corr, ib / (ia + ib)));
            }
        }
        // the body frame of the projected skeleton, for the knee's flexion sign
        let up = normalize_or_keep(c.up);
        let (lh, rh) = (Joint::LeftHip as usize, Joint::RightHip as usize);
        let (ls, rs) = (Joint::LeftShoulder as usize, Joint::RightShoulder as usize);
        let lat = if present[lh] && present[rh] {
            sub(x[rh], x[lh])
        } else if present[ls] && present[rs] {
            sub(x[rs], x[ls])
        } else {
            [1.0, 0.0, 0.0]
        };
        let lateral = normalize_or_keep(sub(lat, scale(up, dot(lat, up))));
        let forward = sesc_types::vec3::cross(up, lateral);
        let deg = f64::to_radians;
        for (a, b, class) in BONES {
            if !(present[a] && present[b]) {
                continue;
            }
            let d = sub(x[b], x[a]);
            let n = norm(d);
            if n < 1e-9 {
                continue;
            }
            let len = self.lengths[class as usize].unwrap_or(n);
            let mut dir = scale(d, 1.0 / n);
            if class == BoneClass::HalfPelvis {
                // both hips at once, symmetric about the pelvis, so that the pelvis stays
                // their midpoint and torso–pelvis keeps its length
                if b == lh {
                    let u = normalize_or_keep(sub(x[rh], x[lh]));
                    x[lh] = sub(x[a], scale(u, len));
                    x[rh] = add(x[a], scale(u, len));
                }
                continue;
            }
            match class {
                BoneClass::NeckHead => {
                    dir = clamp_elevation(dir, up, deg(c.head_max_tilt_deg).cos(), 1.0, forward)
                }
                BoneClass::Thigh => {
                    dir = clamp_elevation(
                        dir,
                        up,
                        -1.0,
                        deg(c.thigh_max_elevation_deg).sin(),
                        forward,
                    )
                }
                BoneClass::Shank => {
                    // parent bone: hip → knee
                    let hip = if b == Joint::LeftFoot as usize {
                        lh
                    } else {
                        rh
                    };
                    if present[hip] {
                        let thigh = normalize_or_keep(sub(x[a], x[hip]));
                        dir = limit_flexion(
                            thigh,
                            dir,
                            scale(forward, -1.0),
                            deg(c.knee_flexion_deg[0]),
                            deg(c.knee_flexion_deg[1]),
                        );
                    }
                }
                BoneClass::Forearm => {
                    let sh = if b == Joint::LeftHand as usize {
                        ls
                    } else {
                        rs
                    };
                    if present[sh] {
                        let upper = normalize_or_keep(sub(x[a], x[sh]));
                        dir = limit_flexion(
                            upper,
                            dir,
                            [0.0; 3],
                            f64::NEG_INFINITY,
                            deg(c.elbow_flexion_max_deg),
                        );
                    }
                }
                _ => {}
            }
            x[b] = add(x[a], scale(dir, len));
        }
    }
}

/// Clamps the flexion of unit `b` relative to unit `a` (0 = straight) to [min, max] rad.
/// Flexion is positive when `b` turns towards `towards` (the knee: posterior); with a zero
/// `towards` it is the unsigned angle.
fn limit_flexion(a: [f64; 3], b: [f64; 3], towards: [f64; 3], min: f64, max: f64) -> [f64; 3] {
    let cos = dot(a, b).clamp(-1.0, 1.0);
    let theta = cos.acos();
    let perp = sub(b, scale(a, cos));
    if norm(perp) < 1e-9 {
        return b; // straight (or folded back exactly): no plane to rotate in
    }
    let e = normalize_or_keep(perp);
    let sign = if norm(towards) == 0.0 || dot(e, towards) >= 0.0 {
        1.0
    } else {
        -1.0
    };
    let flex = sign * theta;
    let clamped = flex.clamp(min, max);
    if clamped == flex {
        return b;
    }
    // same plane; a sign change means the limb crosses straight, i.e. use −e
    at_angle(a, scale(e, sign * clamped.signum()), clamped.abs())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::joints::tests::frame;
    use crate::joints::{estimate_joints, JointConfig, LabelledPoint};
    use crate::parts::BodyPart;
    use kinect_v1::render::Pose;

    const DT: f64 = 1.0 / 30.0;

    /// Camera height for a subject at `d` m: a level Kinect sees the whole body only from
    /// about 2.3 m (vertical half-FOV 22°); at 2.0 m it is raised to 1.0 m and the feet leave
    /// the image.
    fn cam_h(d: f64) -> f64 {
        if d < 2.3 {
            1.0
        } else {
            0.85
        }
    }

    fn standing(d: f64) -> Pose {
        Pose::standing(d, cam_h(d))
    }

    fn arms_forward(d: f64) -> Pose {
        let mut p = standing(d);
        for (s, e, h) in [
            (Joint::LeftShoulder, Joint::LeftElbow, Joint::LeftHand),
            (Joint::RightShoulder, Joint::RightElbow, Joint::RightHand),
        ] {
            let up = normalize_or_keep([0.0, -0.707, -0.707]);
            let fore = normalize_or_keep([0.0, -0.5, -0.866]);
            p[e] = add(p[s], scale(up, 0.293));
            p[h] = add(p[e], scale(fore, 0.274));
        }
        p
    }

    fn knee_bent(d: f64) -> Pose {
        let mut p = standing(d);
        p[Joint::LeftKnee] = add(p[Joint::LeftHip], scale([0.0, -0.8, -0.6], 0.42));
        p[Joint::LeftFoot] = add(p[Joint::LeftKnee], [0.0, -0.46, 0.0]);
        p
    }

    fn err(a: [f64; 3], b: [f64; 3]) -> f64 {
        norm(sub(a, b))
    }

    struct Case {
        name: String,
        fit_err: [f64; 15],
        raw_err: [f64; 15],
        surface_err: [f64; 15],
    }

    /// Renders `frames` distinct frames of `pose`, labels them (optionally corrupts a share of
    /// the labels), runs joints + fit over 2.5 s cycling them; per-joint errors of the last
    /// fitted frame and the mean raw errors with and without offsets.
    fn run(name: &str, pose: &Pose, noise: bool, corrupt: f64, frames: u64) -> Case {
        run_with(name, pose, noise, frames, |f, i| {
            corrupted(f, corrupt, i + 11)
        })
    }

    fn run_with(
        name: &str,
        pose: &Pose,
        noise: bool,
        frames: u64,
        corrupt: impl Fn(Vec<LabelledPoint>, u64) -> Vec<LabelledPoint>,
    ) -> Case {
        let full_view = pose[Joint::Head][2] > 2.3;
        let cfg = JointConfig::default();
        let bare = cfg.without_offsets();
        let inputs: Vec<Vec<LabelledPoint>> = (0..frames)
            .map(|i| corrupt(frame(pose, noise, i), i))
            .collect();
        let mut fitter = SkeletonFitter::new(FitConfig::default());
        let mut raw_err = [0.0; 15];
        let mut surface_err = [0.0; 15];
        let raws: Vec<_> = inputs.iter().map(|f| estimate_joints(f, &cfg)).collect();
        for (k, f) in inputs.iter().enumerate() {
            let r = &raws[k];
            let s = estimate_joints(f, &bare);
            for j in 0..15 {
                let t = pose.joints[j];
                raw_err[j] +=
                    r.joints[j].map_or(f64::NAN, |e| err(e.position_m, t)) / frames as f64;
                surface_err[j] +=
                    s.joints[j].map_or(f64::NAN, |e| err(e.position_m, t)) / frames as f64;
            }
        }
        let mut last = SkeletonEstimate::EMPTY;
        // 4.5 s: past the fallback deadline (2 × the 2 s warm-up), which a blob-corrupted arm
        // that never looks straight waits for (`FitConfig::upper_arm_share_of_arm`)
        for k in 0..135 {
            last = fitter.update(&raws[k % raws.len()], k as f64 * DT);
        }
        assert!(
            fitter.is_calibrated() || !full_view,
            "{name}: not calibrated {:?} {:?}",
            fitter.bone_lengths(),
            raws[0].joints
        );
        let fit_err =
            std::array::from_fn(|j| last.joints[j].map_or(f64::NAN, |p| err(p, pose.joints[j])));
        Case {
            name: name.to_string(),
            fit_err,
            raw_err,
            surface_err,
        }
    }

    /// Replaces a share of the labels by uniformly random ones (simulated forest errors).
    pub(crate) fn corrupted(
        mut pts: Vec<LabelledPoint>,
        share: f64,
        seed: u64,
    ) -> Vec<LabelledPoint> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        for p in &mut pts {
            if (next() % 10_000) as f64 / 10_000.0 < share {
                p.part = BodyPart::ALL[(next() % 25) as usize];
            }
        }
        pts
    }

    /// Forest-like errors: whole blobs (radius 6 cm) relabelled as one random part, until
    /// `share` of the points are wrong.
    fn blob_corrupted(mut pts: Vec<LabelledPoint>, share: f64, seed: u64) -> Vec<LabelledPoint> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        let orig: Vec<BodyPart> = pts.iter().map(|p| p.part).collect();
        let target = (share * pts.len() as f64) as usize;
        let mut wrong = 0;
        while wrong < target && !pts.is_empty() {
            let c = pts[(next() % pts.len() as u64) as usize].point_m;
            let label = BodyPart::ALL[(next() % 25) as usize];
            for p in pts.iter_mut() {
                let d2: f32 = (0..3).map(|i| (p.point_m[i] - c[i]).powi(2)).sum();
                if d2 < 0.06 * 0.06 {
                    p.part = label;
                }
            }
            wrong = pts.iter().zip(&orig).filter(|(p, o)| p.part != **o).count();
        }
        pts
    }

    fn table(cases: &[Case]) {
        let mut s = format!("{:<28}", "case (cm) fit/raw/surface");
        for j in Joint::CANONICAL {
            s += &format!(" {:>8}", &j.name()[..j.name().len().min(8)]);
        }
        s += "     mean      max\n";
        for c in cases {
            for (label, e) in [
                ("fit", &c.fit_err),
                ("raw", &c.raw_err),
                ("surface", &c.surface_err),
            ] {
                s += &format!("{:<28}", format!("{} {}", c.name, label));
                for v in e {
                    s += &format!(" {:>8.1}", v * 100.0);
                }
                s += &format!(" {:>8.2} {:>8.1}\n", mean(e) * 100.0, max(e) * 100.0);
            }
        }
        eprintln!("{s}");
    }

    /// Mean and max over the joints that were estimated (NaN = absent).
    fn mean(e: &[f64; 15]) -> f64 {
        let v: Vec<f64> = e.iter().copied().filter(|x| x.is_finite()).collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    }
    fn max(e: &[f64; 15]) -> f64 {
        e.iter()
            .copied()
            .filter(|x| x.is_finite())
            .fold(0.0, f64::max)
    }

    #[test]
    fn oracle_labels_give_joints_within_bounds() {
        let mut cases = Vec::new();
        for d in [2.0, 2.5, 3.0] {
            for noise in [false, true] {
                let frames = if noise { 4 } else { 1 };
                let tag =
                    |n: &str| format!("{n} {d:.1}m {}", if noise { "noisy" } else { "clean" });
                cases.push(run(&tag("standing"), &standing(d), noise, 0.0, frames));
                cases.push(run(&tag("arms fwd"), &arms_forward(d), noise, 0.0, frames));
                cases.push(run(&tag("knee bent"), &knee_bent(d), noise, 0.0, frames));
            }
        }
        table(&cases);
        for c in &cases {
            if c.name.contains("2.0m") {
                // feet out of view: absent, not wrong
                for j in Joint::CANONICAL {
                    let foot = matches!(j, Joint::LeftFoot | Joint::RightFoot);
                    assert_eq!(
                        c.fit_err[j as usize].is_finite(),
                        !foot,
                        "{}: {j:?}",
                        c.name
                    );
                }
            } else {
                assert!(
                    c.fit_err.iter().all(|e| e.is_finite()),
                    "{}: joint missing",
                    c.name
                );
            }
            assert!(
                max(&c.fit_err) < 0.035,
                "{}: max {}",
                c.name,
                max(&c.fit_err)
            );
            assert!(
                mean(&c.fit_err) < 0.01,
                "{}: mean {}",
                c.name,
                mean(&c.fit_err)
            );
            assert!(
                mean(&c.raw_err) < mean(&c.surface_err) - 0.02,
                "{}: offsets do not help: {} vs {}",
                c.name,
                mean(&c.raw_err),
                mean(&c.surface_err)
            );
        }
    }

    #[test]
    fn corrupted_labels_stay_within_bound() {
        let cases = [
            run("standing 2.5m 20%", &standing(2.5), true, 0.2, 4),
            run("arms fwd 2.5m 20%", &arms_forward(2.5), true, 0.2, 4),
            run("knee bent 3.0m 20%", &knee_bent(3.0), true, 0.2, 4),
        ];
        table(&cases);
        // Blobs of wrong labels (a blob bigger than a part wins its mean-shift seed): measured
        // and reported with a loose bound; this is the stage's weak spot (shoulders and
        // elbows 20–35 cm off, mean 4–9 cm), mitigated only by the fitter's outlier gate.
        let blobs: Vec<Case> = [("standing", standing(2.5)), ("arms fwd", arms_forward(2.5))]
            .iter()
            .map(|(n, pose)| {
                run_with(&format!("{n} 2.5m 20% blobs"), pose, true, 4, |f, i| {
                    blob_corrupted(f, 0.2, 100 + i)
                })
            })
            .collect();
        table(&blobs);
        for c in &blobs {
            assert!(
                mean(&c.fit_err) < 0.12,
                "{}: mean {}",
                c.name,
                mean(&c.fit_err)
            );
        }
        for c in &cases {
            assert!(
                c.fit_err.iter().all(|e| e.is_finite()),
                "{}: joint missing",
                c.name
            );
            assert!(
                max(&c.fit_err) < 0.05,
                "{}: max {}",
                c.name,
                max(&c.fit_err)
            );
            assert!(
                mean(&c.fit_err) < 0.012,
                "{}: mean {}",
                c.name,
                mean(&c.fit_err)
            );
        }
    }

    /// Raw joints straight from a pose, confidence 1, plus Gaussian noise of `sigma_m`.
    fn raw_from_pose(pose: &Pose, sigma_m: f64, seed: &mut u64) -> [Option<JointEstimate>; 15] {
        let mut gauss = || {
            let mut u = || {
                *seed ^= *seed << 13;
                *seed ^= *seed >> 7;
                *seed ^= *seed << 17;
                ((*seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (u(), u());
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        };
        std::array::from_fn(|j| {
            let p = pose.joints[j];
            Some(JointEstimate {
                position_m: [
                    p[0] + sigma_m * gauss(),
                    p[1] + sigma_m * gauss(),
                    p[2] + sigma_m * gauss(),
                ],
                confidence: 1.0,
            })
        })
    }

    fn bone_len(e: &SkeletonEstimate, a: usize, b: usize) -> f64 {
        let node = |n: usize| {
            if n == PELVIS {
                mid(
                    e.joints[Joint::LeftHip as usize].unwrap(),
                    e.joints[Joint::RightHip as usize].unwrap(),
                )
            } else {
                e.joints[n].unwrap()
            }
        };
        norm(sub(node(b), node(a)))
    }

    #[test]
    fn bone_lengths_are_fixed_after_warm_up() {
        let pose = standing(2.5);
        let mut seed = 7;
        // the right hand below flips 15 cm every frame, which the hands' jump rule makes
        // absent (`hand_jumps_max`, tested in tests/fit_rules.rs); here only the lengths count
        let mut f = SkeletonFitter::new(FitConfig {
            hand_jumps_max: 0,
            ..FitConfig::default()
        });
        for k in 0..59 {
            f.update_joints(&raw_from_pose(&pose, 0.01, &mut seed), k as f64 * DT);
            assert!(!f.is_calibrated(), "calibrated before 2 s at frame {k}");
        }
        f.update_joints(&raw_from_pose(&pose, 0.01, &mut seed), 60.0 * DT);
        assert!(f.is_calibrated());
        let lengths = f.bone_lengths().map(Option::unwrap);
        // medians of noisy samples are near the true lengths
        let truth = |a: Joint, b: Joint| norm(sub(pose[b], pose[a]));
        assert!(
            (lengths[BoneClass::Thigh as usize] - truth(Joint::LeftHip, Joint::LeftKnee)).abs()
                < 0.01
        );
        assert!(
            (lengths[BoneClass::UpperArm as usize] - truth(Joint::LeftShoulder, Joint::LeftElbow))
                .abs()
                < 0.01
        );
        // a knee bend and a different person-size input: lengths in the output stay exact
        let mut moved = knee_bent(2.5);
        moved[Joint::RightHand] = add(moved[Joint::RightHand], [0.05, 0.1, -0.1]);
        for k in 61..120 {
            let p = if k % 2 == 0 { &pose } else { &moved };
            let e = f.update_joints(&raw_from_pose(p, 0.02, &mut seed), k as f64 * DT);
            assert_eq!(f.bone_lengths().map(Option::unwrap), lengths);
            for (a, b, class) in BONES {
                let l = bone_len(&e, a, b);
                assert!(
                    (l - lengths[class as usize]).abs() < 1e-9,
                    "{class:?}: {l} vs {}",
                    lengths[class as usize]
                );
            }
        }
    }

    #[test]
    fn missing_joint_is_bridged_then_dropped() {
        // the head: 0.2 s; a hand while its shoulder is seen: 0.6 s (the limb bridge)
        for (joint, frames, range) in [(Joint::Head, 12, 3..=7), (Joint::LeftHand, 24, 16..=19)] {
            let pose = standing(2.5);
            let mut seed = 3;
            let mut f = SkeletonFitter::new(FitConfig::default());
            let mut t = 0.0;
            for _ in 0..70 {
                f.update_joints(&raw_from_pose(&pose, 0.005, &mut seed), t);
                t += DT;
            }
            let j = joint as usize;
            let mut confs = Vec::new();
            let mut present = 0;
            for _ in 0..frames {
                let mut raw = raw_from_pose(&pose, 0.005, &mut seed);
                raw[j] = None;
                let e = f.update_joints(&raw, t);
                t += DT;
                if let Some(p) = e.joints[j] {
                    assert!(
                        norm(sub(p, pose[joint])) < 0.03,
                        "bridged {joint:?} drifted"
                    );
                    present += 1;
                    confs.push(e.confidence[j]);
                } else {
                    assert_eq!(e.confidence[j], 0.0);
                }
            }
            assert!(
                range.contains(&present),
                "{joint:?}: bridged {present} frames"
            );
            assert!(
                confs.windows(2).all(|w| w[1] < w[0]),
                "confidence decays: {confs:?}"
            );
            // it comes back with the measurement
            let e = f.update_joints(&raw_from_pose(&pose, 0.005, &mut seed), t);
            assert!(e.joints[j].is_some());
        }
    }

    fn knee_flexion_deg(e: &SkeletonEstimate, hip: Joint, knee: Joint, foot: Joint) -> f64 {
        let j = |x: Joint| e.joints[x as usize].unwrap();
        let thigh = normalize_or_keep(sub(j(knee), j(hip)));
        let shank = normalize_or_keep(sub(j(foot), j(knee)));
        let theta = dot(thigh, shank).clamp(-1.0, 1.0).acos().to_degrees();
        // the subject's front is −z here: a shank turned to −z is hyper-extended
        let perp = sub(shank, scale(thigh, dot(thigh, shank)));
        if perp[2] < 0.0 {
            -theta
        } else {
            theta
        }
    }

    #[test]
    fn limits_clamp_a_hyper_extended_knee_and_a_low_head() {
        let pose = standing(2.5);
        let mut bad = pose;
        // thigh straight down, shank 25° forward (towards the camera) of it
        bad[Joint::LeftKnee] = add(bad[Joint::LeftHip], [0.0, -0.42, 0.0]);
        let shank = [
            0.0,
            -(25f64.to_radians().cos()),
            -(25f64.to_radians().sin()),
        ];
        bad[Joint::LeftFoot] = add(bad[Joint::LeftKnee], scale(shank, 0.46));
        // the knee lifted above the hip, the head below the neck
        bad[Joint::RightKnee] = add(bad[Joint::RightHip], [0.0, 0.1, -0.41]);
        bad[Joint::Head] = add(bad[Joint::Neck], [0.0, -0.05, -0.16]);
        let mut seed = 5;
        let mut f = SkeletonFitter::new(FitConfig::default());
        let mut e = SkeletonEstimate::EMPTY;
        for k in 0..30 {
            e = f.update_joints(&raw_from_pose(&bad, 0.0, &mut seed), k as f64 * DT);
        }
        let flex = knee_flexion_deg(&e, Joint::LeftHip, Joint::LeftKnee, Joint::LeftFoot);
        assert!((flex - -5.0).abs() < 0.5, "left knee flexion {flex}°");
        let j = |x: Joint| e.joints[x as usize].unwrap();
        assert!(j(Joint::RightKnee)[1] <= j(Joint::RightHip)[1] + 1e-9);
        let head = normalize_or_keep(sub(j(Joint::Head), j(Joint::Neck)));
        assert!(head[1] >= 60f64.to_radians().cos() - 1e-9, "head {head:?}");
        // the normal stance is left alone (knee flexion ≈ 5°, inside the range)
        let mut f = SkeletonFitter::new(FitConfig::default());
        for k in 0..30 {
            e = f.update_joints(&raw_from_pose(&pose, 0.0, &mut seed), k as f64 * DT);
        }
        for j in Joint::CANONICAL {
            assert!(
                norm(sub(e.joints[j as usize].unwrap(), pose[j])) < 1e-6,
                "{j:?} moved"
            );
        }
    }

    #[test]
    fn smoothing_reduces_jitter_on_a_static_pose() {
        let pose = standing(2.5);
        let inputs: Vec<_> = (0..8)
            .map(|i| estimate_joints(&frame(&pose, true, i), &JointConfig::default()))
            .collect();
        let mut f = SkeletonFitter::new(FitConfig::default());
        let (mut raw_hist, mut fit_hist) = (Vec::new(), Vec::new());
        let mut seed = 9;
        for k in 0..150 {
            // the rendered frames' noise plus 1 cm of per-frame jitter, as from the forest
            let mut raw = inputs[k % inputs.len()].joints;
            let jitter = raw_from_pose(&pose, 0.01, &mut seed);
            for j in 0..15 {
                if let (Some(r), Some(n)) = (raw[j].as_mut(), jitter[j]) {
                    r.position_m = add(r.position_m, sub(n.position_m, pose.joints[j]));
                }
            }
            let e = f.update_joints(&raw, k as f64 * DT);
            if k >= 60 {
                raw_hist.push(raw.map(|r| r.unwrap().position_m));
                fit_hist.push(e.joints.map(|p| p.unwrap()));
            }
        }
        let std = |h: &[[[f64; 3]; 15]]| {
            let n = h.len() as f64;
            let mut total = 0.0;
            for j in 0..15 {
                let m = scale(h.iter().fold([0.0; 3], |a, f| add(a, f[j])), 1.0 / n);
                total += (h
                    .iter()
                    .map(|f| dot(sub(f[j], m), sub(f[j], m)))
                    .sum::<f64>()
                    / n)
                    .sqrt();
            }
            total / 15.0
        };
        let (before, after) = (std(&raw_hist), std(&fit_hist));
        eprintln!(
            "jitter (mean per-joint 3D std): raw {:.2} mm, fitted {:.2} mm",
            before * 1e3,
            after * 1e3
        );
        assert!(after < 0.5 * before, "raw {before}, fitted {after}");
    }

    #[test]
    fn person_leaving_resets() {
        let pose = standing(2.5);
        let mut seed = 1;
        let mut f = SkeletonFitter::new(FitConfig::default());
        for k in 0..70 {
            f.update_joints(&raw_from_pose(&pose, 0.005, &mut seed), k as f64 * DT);
        }
        assert!(f.is_calibrated());
        // empty frames (nobody) for 1.5 s, then the person again
        for k in 70..115 {
            let e = f.update_joints(&[None; 15], k as f64 * DT);
            if k > 80 {
                assert_eq!(e.joints, [None; 15]);
            }
        }
        let e = f.update_joints(&raw_from_pose(&pose, 0.005, &mut seed), 115.0 * DT);
        assert!(
            !f.is_calibrated(),
            "bone lengths survived the person leaving"
        );
        assert!(e.joints.iter().all(|j| j.is_some()));
        // a gap in the frames themselves also resets
        let mut f2 = f.clone();
        for k in 0..70 {
            f2.update_joints(
                &raw_from_pose(&pose, 0.005, &mut seed),
                10.0 + k as f64 * DT,
            );
        }
        assert!(f2.is_calibrated());
        f2.update_joints(&raw_from_pose(&pose, 0.005, &mut seed), 20.0);
        assert!(!f2.is_calibrated());
    }

    #[test]
    fn nothing_panics_on_degenerate_input() {
        let cfg = JointConfig::default();
        let mut f = SkeletonFitter::new(FitConfig::default());
        let empty = estimate_joints(&[], &cfg);
        assert!(empty.joints.iter().all(|j| j.is_none()));
        f.update(&empty, 0.0);
        let nan = vec![
            LabelledPoint {
                point_m: [f32::NAN, 0.0, 2.0],
                part: BodyPart::LeftHand,
            };
            100
        ];
        let r = estimate_joints(&nan, &cfg);
        assert!(r.joints.iter().all(|j| j.is_none()));
        f.update(&r, 0.1);
        let pose = standing(2.5);
        let mut one: Vec<LabelledPoint> = frame(&pose, false, 0);
        for p in &mut one {
            p.part = BodyPart::RightChest;
        }
        one.push(LabelledPoint {
            point_m: [f32::INFINITY, f32::NAN, -1.0],
            part: BodyPart::Neck,
        });
        let r = estimate_joints(&one, &cfg);
        assert!(r.joints.iter().all(|j| j.is_none()), "{:?}", r.joints);
        f.update(&r, 0.2);
        // all points at one spot, degenerate bones, NaN times
        let same = vec![
            LabelledPoint {
                point_m: [0.0, 0.0, 2.0],
                part: BodyPart::LeftElbow,
            };
            50
        ];
        let r = estimate_joints(&same, &cfg);
        f.update(&r, 0.3);
        let mut coincident = [Some(JointEstimate {
            position_m: [0.0, 0.0, 2.0],
            confidence: 1.0,
        }); 15];
        for k in 0..80 {
            f.update_joints(&coincident, 0.4 + k as f64 * DT);
        }
        coincident[3] = Some(JointEstimate {
            position_m: [f64::NAN; 3],
            confidence: f64::NAN,
        });
        let e = f.update_joints(&coincident, 4.0);
        assert!(e.joints.iter().flatten().all(|p| finite(*p)));
        assert_eq!(
            f.update_joints(&coincident, f64::NAN),
            SkeletonEstimate::EMPTY
        );
    }
}
