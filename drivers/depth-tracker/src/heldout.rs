//! A randomised evaluation of the whole tracker on people, rooms and postures drawn from a
//! seed (docs/tracker.md, "Held-out evaluation"): each seed draws one *condition* (a subject,
//! a camera pose, whether the board is there, a few held postures), renders it with the
//! Kinect v1's artefacts in a fixed room, tracks every frame and measures the held frames
//! against the true joints.
//!
//! Seeds: [`TUNING_SEEDS`] were used while tuning the tracker; [`HELD_OUT_SEEDS`] were not, and
//! are what the table in docs/tracker.md and the test `tests/heldout.rs` report. Keep it so:
//! tune on the tuning seeds only.
//!
//! What is drawn, uniformly unless said:
//! - subject: height 1.50–1.95 m (every joint of [`Pose::standing`] scaled about the board top
//!   centre by height / 1.75 m), BMI 18–35 (segment radii scaled by √(BMI/22.9 · height/1.75):
//!   mass ∝ BMI·h² = volume ∝ r²·h);
//! - camera: 2.0–3.5 m from the board centre (horizontally), 0.5–1.2 m above the floor,
//!   pitch −15° (down) to +5° (up), lateral offset ±0.3 m, yawed ±10° away from looking at the
//!   board centre. A camera pose from which the subject's postures do not fit in the image
//!   (all joints and the head's top 15 px inside) is drawn again, as a user aims the camera
//!   at the person; how many were redrawn is reported;
//! - the board: absent in one condition of six (the person then stands on the floor);
//! - postures ([`Family`]): quiet, arms in any direction (each arm flexion −40…110°,
//!   abduction 0…90°, elbow 0…70°), raised arms (one or both abducted 100–150° or flexed
//!   120–150°), leans (forward −10…20°, sideways ±10°), a bent knee (20–50°).
//!
//! Each condition: 2 s of quiet standing (the bones' warm-up), then per posture 0.33 s of
//! transition (joints interpolated) and a 0.67 s hold; the last 0.5 s of each hold is
//! measured. Frames at 30 fps.

use std::sync::Arc;

use kinect_v1::render::Joint;
use kinect_v1::render::{
    render_raw, Artefacts, BodyShape, Pose, RenderOptions, Scene, SceneChoice,
};
use kinect_v1::Intrinsics;

use crate::poses::{ArmAngles, LegAngles, Posture};
use crate::scene::BOARD_TOP_M;
use crate::{Forest, Tracker, TrackerSettings};
use kinect_v1::render::SplitMix64;

/// Seeds used while tuning the tracker's rules and thresholds.
pub const TUNING_SEEDS: std::ops::Range<u64> = 1000..1024;
/// Seeds never used for tuning: the held-out table.
pub const HELD_OUT_SEEDS: std::ops::Range<u64> = 5000..5024;

/// Posture families.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Family {
    Quiet,
    Arms,
    RaisedArms,
    Lean,
    BentKnee,
}

impl Family {
    pub const ALL: [Family; 5] = [
        Family::Quiet,
        Family::Arms,
        Family::RaisedArms,
        Family::Lean,
        Family::BentKnee,
    ];
    pub fn name(self) -> &'static str {
        match self {
            Family::Quiet => "quiet",
            Family::Arms => "arms any direction",
            Family::RaisedArms => "raised arms",
            Family::Lean => "lean",
            Family::BentKnee => "bent knee",
        }
    }
}

/// One drawn condition.
#[derive(Debug, Clone, PartialEq)]
pub struct Condition {
    pub seed: u64,
    pub height_m: f64,
    pub bmi: f64,
    pub distance_m: f64,
    pub camera_height_m: f64,
    /// Positive up.
    pub pitch_up_deg: f64,
    pub yaw_deg: f64,
    pub lateral_m: f64,
    pub board: bool,
    /// The board hidden by the person ([`hide_board`]): it lies this far (m) behind the spot
    /// where the person stands on the floor (the board frame's origin), so the legs hide its
    /// middle; `None` in the drawn conditions.
    pub board_behind_m: Option<f64>,
    /// Camera poses drawn again because the person did not fit in the image.
    pub redrawn: usize,
    pub postures: Vec<(Family, Posture)>,
    /// `p_board = rotation · p_camera + translation_m` (a recording header's pose).
    pub rotation: [[f64; 3]; 3],
    pub translation_m: [f64; 3],
}

impl Condition {
    /// Where the board is, as the table's condition lines print it: `yes` (under the person),
    /// `hidden` (behind them, [`hide_board`]) or `absent`.
    pub fn board_label(&self) -> &'static str {
        match (self.board, self.board_behind_m) {
            (true, None) => "yes",
            (true, Some(_)) => "hidden",
            (false, _) => "absent",
        }
    }
}

const fn arm(flexion_deg: f64, abduction_deg: f64, elbow_deg: f64) -> ArmAngles {
    ArmAngles {
        flexion_deg,
        abduction_deg,
        elbow_deg,
    }
}

fn draw_posture(rng: &mut SplitMix64, family: Family) -> Posture {
    let q = Posture::quiet(family.name(), 0.0, 0.0);
    match family {
        Family::Quiet => q,
        Family::Arms => {
            let mut one = || {
                arm(
                    rng.uniform(-40.0, 110.0),
                    rng.uniform(0.0, 90.0),
                    rng.uniform(0.0, 70.0),
                )
            };
            let (l, r) = (one(), one());
            Posture {
                left_arm: l,
                right_arm: r,
                ..q
            }
        }
        Family::RaisedArms => {
            let one = |rng: &mut SplitMix64| {
                if rng.below(2) == 0 {
                    arm(rng.uniform(0.0, 30.0), rng.uniform(100.0, 150.0), 0.0)
                } else {
                    arm(rng.uniform(120.0, 150.0), rng.uniform(0.0, 20.0), 0.0)
                }
            };
            match rng.below(3) {
                0 => Posture {
                    left_arm: one(rng),
                    ..q
                },
                1 => Posture {
                    right_arm: one(rng),
                    ..q
                },
                _ => {
                    let a = one(rng);
                    q.arms(a)
                }
            }
        }
        Family::Lean => q.lean(rng.uniform(-10.0, 20.0), rng.uniform(-10.0, 10.0)),
        Family::BentKnee => {
            let l = LegAngles {
                knee_deg: rng.uniform(20.0, 50.0),
                abduction_deg: 0.0,
            };
            if rng.below(2) == 0 {
                Posture { left_leg: l, ..q }
            } else {
                Posture { right_leg: l, ..q }
            }
        }
    }
}

/// The subject's joints in the board frame (m): x to the subject's right, y toward the camera,
/// z up from the board top (`board: false`: the person stands on the floor, 53 mm lower).
pub fn body_in_board(c: &Condition, posture: &Posture) -> Pose {
    // the postures are built in a level "body" frame with the floor at y = 0 and the board top
    // at y = BOARD_TOP_M (distance 0, camera height 0)
    let s = c.height_m / 1.75;
    let on_board = c.board && c.board_behind_m.is_none();
    let drop = if on_board { 0.0 } else { BOARD_TOP_M };
    let mut p = posture.pose();
    for j in &mut p.joints {
        let (x, y, z) = (j[0] * s, (j[1] - BOARD_TOP_M) * s, j[2] * s);
        *j = [x, -z, y - drop];
    }
    p
}

/// The subject's segment radii.
pub fn shape(c: &Condition) -> BodyShape {
    let s = c.height_m / 1.75;
    let k = (c.bmi / 22.9 * s).sqrt();
    let d = BodyShape::default();
    BodyShape {
        head: d.head * s,
        neck: d.neck * k,
        trunk: d.trunk * k,
        shoulder_girdle: d.shoulder_girdle * k,
        pelvis: d.pelvis * k,
        upper_arm: d.upper_arm * k,
        forearm: d.forearm * k,
        hand: d.hand * s,
        thigh: d.thigh * k,
        shank: d.shank * k,
        foot: d.foot * s,
        foot_length: d.foot_length * s,
    }
}

fn board_to_camera(c: &Condition, p: [f64; 3]) -> [f64; 3] {
    let r = &c.rotation;
    let d = [0, 1, 2].map(|i| p[i] - c.translation_m[i]);
    [0, 1, 2].map(|j| r[0][j] * d[0] + r[1][j] * d[1] + r[2][j] * d[2])
}

/// The posture's joints in the camera frame.
pub fn camera_pose(c: &Condition, posture: &Posture) -> Pose {
    let mut p = body_in_board(c, posture);
    for j in &mut p.joints {
        *j = board_to_camera(c, *j);
    }
    p
}

/// The camera-to-board rotation (rows) of a camera at `pos` (board frame) looking
/// horizontally along `heading` (radians from −y, positive toward +x) pitched up by `pitch`.
fn camera_rotation(heading: f64, pitch: f64) -> [[f64; 3]; 3] {
    let h = [heading.sin(), -heading.cos(), 0.0];
    let (sp, cp) = pitch.sin_cos();
    let zc = [cp * h[0], cp * h[1], sp];
    let yc = [-sp * h[0], -sp * h[1], cp];
    // x = y × z
    let xc = [
        yc[1] * zc[2] - yc[2] * zc[1],
        yc[2] * zc[0] - yc[0] * zc[2],
        yc[0] * zc[1] - yc[1] * zc[0],
    ];
    // rows of R = the board axes in camera coordinates; R's columns are the camera's axes
    [
        [xc[0], yc[0], zc[0]],
        [xc[1], yc[1], zc[1]],
        [xc[2], yc[2], zc[2]],
    ]
}

fn fits_in_image(c: &Condition, k: &Intrinsics) -> bool {
    let margin = 15.0;
    let shape = shape(c);
    c.postures.iter().all(|(_, p)| {
        let pose = camera_pose(c, p);
        let head_top = {
            let hb = body_in_board(c, p)[Joint::Head];
            board_to_camera(c, [hb[0], hb[1], hb[2] + shape.head])
        };
        pose.joints
            .iter()
            .chain(std::iter::once(&head_top))
            .all(|&q| match k.point_to_pixel(q) {
                Some((u, v, _)) => {
                    u > margin && u < 640.0 - margin && v > margin && v < 480.0 - margin
                }
                None => false,
            })
    })
}

/// Draws the condition of `seed` with `postures` held postures (the first one quiet).
pub fn draw_condition(seed: u64, postures: usize) -> Condition {
    let mut rng = SplitMix64(seed.wrapping_mul(0xA076_1D64_78BD_642F) ^ 0x5EED);
    let height_m = rng.uniform(1.50, 1.95);
    let bmi = rng.uniform(18.0, 35.0);
    let board = rng.below(6) != 0;
    let mut list = vec![(Family::Quiet, Posture::quiet("quiet", 0.0, 0.0))];
    for i in 1..postures.max(1) {
        // every family in turn from a random start, so that a few postures cover them all
        let f = Family::ALL[1 + (i - 1 + (seed as usize % 4)) % 4];
        list.push((f, draw_posture(&mut rng, f)));
    }
    let mut c = Condition {
        seed,
        height_m,
        bmi,
        distance_m: 0.0,
        camera_height_m: 0.0,
        pitch_up_deg: 0.0,
        yaw_deg: 0.0,
        lateral_m: 0.0,
        board,
        board_behind_m: None,
        redrawn: 0,
        postures: list,
        rotation: [[0.0; 3]; 3],
        translation_m: [0.0; 3],
    };
    let k = Intrinsics::BURRUS_DEPTH;
    for attempt in 0..2000 {
        c.distance_m = rng.uniform(2.0, 3.5);
        c.camera_height_m = rng.uniform(0.5, 1.2);
        c.pitch_up_deg = rng.uniform(-15.0, 5.0);
        c.yaw_deg = rng.uniform(-10.0, 10.0);
        c.lateral_m = rng.uniform(-0.3, 0.3);
        // the camera at (lateral, distance) looking back at the board centre, then yawed
        let heading = -(c.lateral_m / c.distance_m).atan() + c.yaw_deg.to_radians();
        c.rotation = camera_rotation(heading, c.pitch_up_deg.to_radians());
        c.translation_m = [c.lateral_m, c.distance_m, c.camera_height_m - BOARD_TOP_M];
        c.redrawn = attempt;
        if fits_in_image(&c, &k) {
            return c;
        }
    }
    c
}

/// How far behind the person the board lies in [`hide_board`] (m): the heels are about 0.1 m
/// behind the board frame's origin, so the board's front edge is 0.24 m behind them and its
/// middle behind the legs from every camera pose of the set.
pub const HIDDEN_BOARD_BEHIND_M: f64 = 0.50;

/// The condition with the board hidden by the person: the person stands on the floor where the
/// board's centre was, and the board lies [`HIDDEN_BOARD_BEHIND_M`] behind them, seen only
/// around the legs. The camera, subject and postures are the drawn ones. Whatever board the
/// tracker then reports must be the real one (`ConditionResult::wrong_board_frames`).
pub fn hide_board(c: &Condition) -> Condition {
    Condition {
        board: true,
        board_behind_m: Some(HIDDEN_BOARD_BEHIND_M),
        ..c.clone()
    }
}

/// Where the board's top centre is in the camera frame.
fn board_centre_in_camera(c: &Condition) -> [f64; 3] {
    board_to_camera(c, [0.0, -c.board_behind_m.unwrap_or(0.0), 0.0])
}

/// Evaluation settings.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalSettings {
    pub warmup_frames: usize,
    pub transition_frames: usize,
    pub hold_frames: usize,
    /// The last this many frames of each hold are measured.
    pub measured_frames: usize,
    pub artefacts: Artefacts,
    pub dropout: f64,
    /// Accelerometer noise per sample (m/s², one sigma per axis).
    pub accel_noise_mps2: f64,
    pub tracker: TrackerSettings,
}

impl Default for EvalSettings {
    fn default() -> Self {
        EvalSettings {
            warmup_frames: 60,
            transition_frames: 10,
            hold_frames: 20,
            measured_frames: 15,
            artefacts: Artefacts::KINECT_V1,
            dropout: 0.01,
            accel_noise_mps2: 0.05,
            tracker: TrackerSettings::default(),
        }
    }
}

/// What one condition gave.
#[derive(Debug, Clone, PartialEq)]
pub struct ConditionResult {
    pub condition: Condition,
    /// Per measured frame: the family of its posture, per joint the error (m) or `None`.
    pub frames: Vec<(Family, [Option<f64>; 15])>,
    /// Per measured frame, per joint: the error along the viewing ray to the true joint (m,
    /// tracked − true; positive = too far from the camera), or `None`.
    pub depth_errors: Vec<[Option<f64>; 15]>,
    /// Per measured frame, per joint: tracked − true in the board frame (m: x along the
    /// board; y towards the camera, the subject's front; z up), to tell which way a joint is
    /// off…
    pub board_frame_errors: Vec<[Option<[f64; 3]>; 15]>,
    /// …and the same for the joint stage's raw estimates, before the kinematic fit.
    pub raw_board_frame_errors: Vec<[Option<[f64; 3]>; 15]>,
    /// Per hold: the largest joint displacement between consecutive measured frames (m).
    pub max_jump_m: Vec<(Family, f64)>,
    /// Camera pose error at the end (translation m, rotation degrees), board present and found.
    pub camera_error: Option<(f64, f64)>,
    /// The board's centre error (m) and heading error (degrees), board present and found.
    pub board_error: Option<(f64, f64)>,
    /// Height (m) and tilt (degrees) error of the floor, whatever the board.
    pub floor_error: Option<(f64, f64)>,
    /// Frames with a board found (board absent: each is a false board).
    pub board_found_frames: usize,
    /// Frames with a board found that is not the real one (none there, or its centre more than
    /// 5 cm or its heading more than 3° off the real one's).
    pub wrong_board_frames: usize,
    pub frames_tracked: usize,
    /// Tracker frames per second (tracking only, one core).
    pub fps: f64,
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn dot3(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn lerp_pose(a: &Pose, b: &Pose, w: f64) -> Pose {
    let mut p = *a;
    for (j, q) in p.joints.iter_mut().zip(&b.joints) {
        for k in 0..3 {
            j[k] += w * (q[k] - j[k]);
        }
    }
    p
}

/// The condition's render settings.
pub fn render_options(c: &Condition, s: &EvalSettings) -> RenderOptions {
    RenderOptions {
        shape: shape(c),
        scene: SceneChoice::Fixed(Scene::from_pose_in_board(
            c.rotation,
            {
                // the board frame of the room: shifted back by the hidden board's distance
                let back = c.board_behind_m.unwrap_or(0.0);
                [
                    c.translation_m[0],
                    c.translation_m[1] + back,
                    c.translation_m[2],
                ]
            },
            c.board,
        )),
        noise_sigma_raw: 0.0,
        dropout: s.dropout,
        seed: c.seed,
        gravity_mps2: {
            let r = &c.rotation;
            let g = kinect_v1::accel::GRAVITY;
            [-g * r[2][0], -g * r[2][1], -g * r[2][2]]
        },
        artefacts: s.artefacts,
        ..RenderOptions::default()
    }
}

/// The scene stage alone on `fits` frames of the condition's first (quiet) posture, each
/// refitted and averaged as the tracker does: the board's centre error (m) and heading error
/// (degrees), `None` when no board is found (for tuning the board fit quickly).
fn scene_fit(
    c: &Condition,
    s: &EvalSettings,
    board: crate::scene::BoardSettings,
    fits: u64,
) -> Option<crate::scene::SceneEstimate> {
    let options = render_options(c, s);
    let pose = camera_pose(c, &c.postures[0].1);
    let mut est = crate::scene::SceneEstimator::new(
        options.intrinsics,
        crate::scene::SceneSettings {
            board,
            ..Default::default()
        },
    );
    est.push_accel(options.gravity_mps2);
    let table = crate::image::raw_to_mm_table();
    let mut image = crate::image::DepthImage {
        width: 0,
        height: 0,
        mm: Vec::new(),
    };
    for i in 0..fits {
        let raw = render_raw(&pose, &options, i * 30);
        crate::image::DepthImage::fill_from_raw(&mut image, &raw, &table);
        let _ = est.refit(&image);
    }
    est.estimate().cloned()
}

/// The scene stage alone on `fits` frames of the condition's first (quiet) posture, each
/// refitted and averaged as the tracker does: the board's centre error (m) and heading error
/// (degrees), `None` when no board is found (for tuning the board fit quickly).
pub fn scene_only(
    c: &Condition,
    s: &EvalSettings,
    board: crate::scene::BoardSettings,
    fits: u64,
) -> Option<(f64, f64)> {
    board_error(c, &scene_fit(c, s, board, fits)?)
}

/// The found board's centre error (m) against where the board is (behind the person when
/// hidden, [`hide_board`]) and its heading error (degrees); `None` without a board.
fn board_error(c: &Condition, e: &crate::scene::SceneEstimate) -> Option<(f64, f64)> {
    let b = e.board?;
    let centre = board_centre_in_camera(c);
    let x_true = [c.rotation[0][0], c.rotation[0][1], c.rotation[0][2]];
    let cosang = (0..3)
        .map(|k| b.x_axis[k] * x_true[k])
        .sum::<f64>()
        .clamp(-1.0, 1.0);
    Some((dist(b.center_m, centre), cosang.acos().to_degrees()))
}

/// The camera pose from the scene against the truth: translation (m) and rotation angle
/// (degrees) of `R_est · R_trueᵀ`.
fn camera_pose_error(c: &Condition, e: &crate::scene::SceneEstimate) -> (f64, f64) {
    let dt = dist(e.camera.pose.translation_m, c.translation_m);
    let (a, b) = (&e.camera.pose.rotation, &c.rotation);
    let tr: f64 = (0..3)
        .map(|i| (0..3).map(|k| a[i][k] * b[i][k]).sum::<f64>())
        .sum();
    (dt, ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees())
}

/// Like [`scene_only`], the camera pose's error (m, degrees) when a board is found.
pub fn scene_only_camera(
    c: &Condition,
    s: &EvalSettings,
    board: crate::scene::BoardSettings,
    fits: u64,
) -> Option<(f64, f64)> {
    let e = scene_fit(c, s, board, fits)?;
    e.board?;
    Some(camera_pose_error(c, &e))
}

/// [`scene_only`] and [`scene_only_camera`] from one scene fit: the board's error and the
/// camera pose's error (the latter only for a board under the person: a hidden board's frame
/// is not the person's).
#[allow(clippy::type_complexity)]
pub fn scene_only_report(
    c: &Condition,
    s: &EvalSettings,
    board: crate::scene::BoardSettings,
    fits: u64,
) -> (Option<(f64, f64)>, Option<(f64, f64)>) {
    let Some(e) = scene_fit(c, s, board, fits) else {
        return (None, None);
    };
    let on_board = c.board_behind_m.is_none();
    (
        board_error(c, &e),
        e.board
            .filter(|_| on_board)
            .map(|_| camera_pose_error(c, &e)),
    )
}

/// The condition's postures in the camera frame, and its frame sequence: (pose, Some((family,
/// hold index)) when measured).
#[allow(clippy::type_complexity)]
fn frame_sequence(
    c: &Condition,
    s: &EvalSettings,
) -> (Vec<(Family, Pose)>, Vec<(Pose, Option<(Family, usize)>)>) {
    let poses: Vec<(Family, Pose)> = c
        .postures
        .iter()
        .map(|(f, p)| (*f, camera_pose(c, p)))
        .collect();
    let mut seq: Vec<(Pose, Option<(Family, usize)>)> = Vec::new();
    for _ in 0..s.warmup_frames {
        seq.push((poses[0].1, None));
    }
    for (h, (f, p)) in poses.iter().enumerate() {
        let prev = if h == 0 { poses[0].1 } else { poses[h - 1].1 };
        for i in 0..s.transition_frames {
            let w = (i + 1) as f64 / (s.transition_frames + 1) as f64;
            seq.push((lerp_pose(&prev, p, w), None));
        }
        for i in 0..s.hold_frames {
            let measured = i + s.measured_frames >= s.hold_frames;
            seq.push((*p, measured.then_some((*f, h))));
        }
    }
    (poses, seq)
}

/// The joint stage's estimates of one frame and the labelled points they came from.
pub type FitInput = (
    [Option<crate::joints::JointEstimate>; 15],
    Vec<crate::joints::LabelledPoint>,
);

/// One tracked frame as the fitter saw it, for re-running the fit alone
/// ([`capture_condition`], [`replay_fit`]): tuning the fit without rendering and labelling
/// again.
#[derive(Debug, Clone)]
pub struct CapturedFrame {
    /// `None`: no scene yet (the tracker had no fitter); `Some(None)`: no person (the fitter
    /// bridged); `Some(Some(..))`: the joint stage's estimates and the labelled points.
    pub input: Option<Option<FitInput>>,
    pub truth: [[f64; 3]; 15],
    pub measured: Option<(Family, usize)>,
}

/// A condition tracked once, frame by frame, with the fitter's `up`.
#[derive(Debug, Clone)]
pub struct Capture {
    pub condition: Condition,
    pub up: [f64; 3],
    pub frames: Vec<CapturedFrame>,
}

/// Renders and tracks `c` as [`run_condition`] does, keeping what the fitter was given.
pub fn capture_condition(forest: &Arc<Forest>, c: &Condition, s: &EvalSettings) -> Capture {
    let options = render_options(c, s);
    let mut tracker = Tracker::new(forest.clone(), s.tracker.clone());
    let mut accel_rng = SplitMix64(c.seed ^ 0xACCE1);
    let (_, seq) = frame_sequence(c, s);
    let mut frames = Vec::with_capacity(seq.len());
    for (i, (pose, measured)) in seq.iter().enumerate() {
        let raw = render_raw(pose, &options, i as u64);
        let g = options.gravity_mps2;
        tracker.push_accel(g.map(|x| x + s.accel_noise_mps2 * accel_rng.gaussian()));
        let out = tracker.track(&raw, i as f64 / 30.0);
        let input = tracker.fit_config_in_use().map(|_| {
            matches!(out.status, crate::FrameStatus::Tracked)
                .then(|| (*tracker.last_raw_joints(), tracker.last_points().to_vec()))
        });
        frames.push(CapturedFrame {
            input,
            truth: pose.joints,
            measured: *measured,
        });
    }
    let up = tracker
        .fit_config_in_use()
        .map_or([0.0, 1.0, 0.0], |f| f.up);
    Capture {
        condition: c.clone(),
        up,
        frames,
    }
}

/// The fit alone re-run on a capture with `config` (its `up` replaced by the capture's):
/// per measured frame its family, per joint the error (m) and the raw estimate's error; and
/// the largest joint displacement between consecutive measured frames of a hold (m).
#[allow(clippy::type_complexity)]
pub fn replay_fit(
    capture: &Capture,
    config: &crate::fit::FitConfig,
) -> (Vec<(Family, [Option<f64>; 15], [Option<f64>; 15])>, f64) {
    let mut max_jump: f64 = 0.0;
    let mut last: Option<(usize, [Option<[f64; 3]>; 15])> = None;
    let mut fitter = crate::fit::SkeletonFitter::new(crate::fit::FitConfig {
        up: capture.up,
        ..config.clone()
    });
    let mut out = Vec::new();
    for (i, f) in capture.frames.iter().enumerate() {
        let t = i as f64 / 30.0;
        let (skeleton, raw) = match &f.input {
            None => (crate::fit::SkeletonEstimate::EMPTY, [None; 15]),
            Some(None) => (fitter.update_joints(&[None; 15], t), [None; 15]),
            Some(Some((raw, points))) => {
                let rj = crate::joints::RawJoints {
                    joints: *raw,
                    parts: [None; crate::parts::PART_COUNT],
                };
                (fitter.update_with_points(&rj, points, t), *raw)
            }
        };
        if let Some((_, hold)) = f.measured {
            if let Some((_, prev)) = last.filter(|(h, _)| *h == hold) {
                let jump = (0..15)
                    .filter_map(|j| Some(dist(prev[j]?, skeleton.joints[j]?)))
                    .fold(0.0, f64::max);
                max_jump = max_jump.max(jump);
            }
            last = Some((hold, skeleton.joints));
        }
        if let Some((family, _)) = f.measured {
            out.push((
                family,
                std::array::from_fn(|j| skeleton.joints[j].map(|q| dist(q, f.truth[j]))),
                std::array::from_fn(|j| raw[j].map(|q| dist(q.position_m, f.truth[j]))),
            ));
        }
    }
    (out, max_jump)
}

/// Renders and tracks one condition.
pub fn run_condition(forest: &Arc<Forest>, c: &Condition, s: &EvalSettings) -> ConditionResult {
    let options = render_options(c, s);
    let mut tracker = Tracker::new(forest.clone(), s.tracker.clone());
    let mut accel_rng = SplitMix64(c.seed ^ 0xACCE1);
    let (poses, seq) = frame_sequence(c, s);
    let mut frames = Vec::new();
    let mut depth_errors = Vec::new();
    let mut board_frame_errors = Vec::new();
    let mut raw_board_frame_errors = Vec::new();
    let in_board = |q: [f64; 3], t: [f64; 3]| -> [f64; 3] {
        let d = [0, 1, 2].map(|k| q[k] - t[k]);
        c.rotation
            .map(|row| row[0] * d[0] + row[1] * d[1] + row[2] * d[2])
    };
    let mut jumps: Vec<(Family, f64)> = poses.iter().map(|(f, _)| (*f, 0.0)).collect();
    let mut last: Option<(usize, [Option<[f64; 3]>; 15])> = None;
    let mut board_found_frames = 0;
    let mut wrong_board_frames = 0;
    let mut frames_tracked = 0;
    let mut track_s = 0.0;
    for (i, (pose, measured)) in seq.iter().enumerate() {
        let raw = render_raw(pose, &options, i as u64);
        let g = options.gravity_mps2;
        tracker.push_accel(g.map(|x| x + s.accel_noise_mps2 * accel_rng.gaussian()));
        let t0 = std::time::Instant::now();
        let out = tracker.track(&raw, i as f64 / 30.0);
        track_s += t0.elapsed().as_secs_f64();
        frames_tracked += 1;
        if let Some(b) = tracker.scene().and_then(|e| e.board) {
            board_found_frames += 1;
            let x_true = [c.rotation[0][0], c.rotation[0][1], c.rotation[0][2]];
            let right = c.board
                && dist(b.center_m, board_centre_in_camera(c)) <= 0.05
                && crate::scene::angle_degs(b.x_axis, x_true) <= 3.0;
            if !right {
                wrong_board_frames += 1;
            }
        }
        let Some((family, hold)) = measured else {
            continue;
        };
        let joints = out.skeleton.map(|s| s.joints).unwrap_or([None; 15]);
        let err: [Option<f64>; 15] =
            std::array::from_fn(|j| joints[j].map(|q| dist(q, pose.joints[j])));
        frames.push((*family, err));
        board_frame_errors.push(std::array::from_fn(|j| {
            joints[j].map(|q| in_board(q, pose.joints[j]))
        }));
        raw_board_frame_errors.push(std::array::from_fn(|j| {
            out.raw_joints[j].map(|q| in_board(q, pose.joints[j]))
        }));
        depth_errors.push(std::array::from_fn(|j| {
            let t = pose.joints[j];
            let n = dist(t, [0.0; 3]).max(1e-9);
            joints[j].map(|q| (0..3).map(|k| (q[k] - t[k]) * t[k] / n).sum())
        }));
        if let Some((_, prev)) = last.filter(|(h, _)| h == hold) {
            let jump = (0..15)
                .filter_map(|j| Some(dist(prev[j]?, joints[j]?)))
                .fold(0.0, f64::max);
            jumps[*hold].1 = jumps[*hold].1.max(jump);
        }
        last = Some((*hold, joints));
    }
    let scene = tracker.scene();
    let on_board = c.board && c.board_behind_m.is_none();
    let camera_error = scene
        .filter(|e| on_board && e.board.is_some())
        .map(|e| camera_pose_error(c, e));
    let board_error = scene.filter(|_| on_board).and_then(|e| {
        let b = e.board?;
        let centre = board_to_camera(c, [0.0; 3]);
        let x_true = [c.rotation[0][0], c.rotation[0][1], c.rotation[0][2]];
        let cosang = (0..3)
            .map(|k| b.x_axis[k] * x_true[k])
            .sum::<f64>()
            .clamp(-1.0, 1.0);
        Some((dist(b.center_m, centre), cosang.acos().to_degrees()))
    });
    let floor_error = scene.map(|e| {
        let true_h = c.camera_height_m;
        let up_true = [c.rotation[2][0], c.rotation[2][1], c.rotation[2][2]];
        let n = e.floor.normal;
        let cosang = (n[0] * up_true[0] + n[1] * up_true[1] + n[2] * up_true[2]).clamp(-1.0, 1.0);
        (
            (e.floor.camera_height_m() - true_h).abs(),
            cosang.acos().to_degrees(),
        )
    });
    ConditionResult {
        condition: c.clone(),
        frames,
        depth_errors,
        board_frame_errors,
        raw_board_frame_errors,
        max_jump_m: jumps,
        camera_error,
        board_error,
        floor_error,
        board_found_frames,
        wrong_board_frames,
        frames_tracked,
        fps: frames_tracked as f64 / track_s.max(1e-9),
    }
}

/// Summary metrics over a set of measured frames.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Summary {
    pub frames: usize,
    /// Share of frames with all 15 joints.
    pub full_share: f64,
    /// Share of frames with all joints but, perhaps, the hands: an absent hand is a rule of
    /// the fit (`FitConfig::hand_jumps_max`), and the body model infers its forearm.
    pub full_or_hands_share: f64,
    /// Mean over the joints of each joint's rms (m), over the frames where it is given.
    pub mean_rms_m: f64,
    /// The largest per-joint 95th percentile (m) and its joint.
    pub worst_p95_m: f64,
    pub worst_p95_joint: usize,
    /// The largest jump between consecutive measured frames of a hold (m).
    pub max_jump_m: f64,
}

pub fn summarise<'a>(
    frames: impl Iterator<Item = &'a [Option<f64>; 15]>,
    jumps: impl Iterator<Item = f64>,
) -> Summary {
    let mut per: Vec<Vec<f64>> = vec![Vec::new(); 15];
    let (mut n, mut full, mut full_or_hands) = (0usize, 0usize, 0usize);
    let hand = |j: usize| j == Joint::LeftHand as usize || j == Joint::RightHand as usize;
    for f in frames {
        n += 1;
        if f.iter().all(Option::is_some) {
            full += 1;
        }
        if f.iter().enumerate().all(|(j, e)| e.is_some() || hand(j)) {
            full_or_hands += 1;
        }
        for (j, e) in f.iter().enumerate() {
            if let Some(e) = e {
                per[j].push(*e);
            }
        }
    }
    let mut rms_sum = 0.0;
    let mut rms_n = 0;
    let (mut worst, mut worst_j) = (0.0, 0);
    for (j, v) in per.iter_mut().enumerate() {
        if v.is_empty() {
            continue;
        }
        rms_sum += (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt();
        rms_n += 1;
        v.sort_by(f64::total_cmp);
        let p95 = v[((v.len() as f64 * 0.95).ceil() as usize).clamp(1, v.len()) - 1];
        if p95 > worst {
            worst = p95;
            worst_j = j;
        }
    }
    Summary {
        frames: n,
        full_share: if n > 0 { full as f64 / n as f64 } else { 0.0 },
        full_or_hands_share: if n > 0 {
            full_or_hands as f64 / n as f64
        } else {
            0.0
        },
        mean_rms_m: if rms_n > 0 {
            rms_sum / rms_n as f64
        } else {
            f64::NAN
        },
        worst_p95_m: worst,
        worst_p95_joint: worst_j,
        max_jump_m: jumps.fold(0.0, f64::max),
    }
}

/// The whole set's summary.
pub fn summarise_all(results: &[ConditionResult]) -> Summary {
    summarise(
        results.iter().flat_map(|r| r.frames.iter().map(|(_, e)| e)),
        results
            .iter()
            .flat_map(|r| r.max_jump_m.iter().map(|(_, j)| *j)),
    )
}

fn row(name: &str, s: &Summary, conditions: usize) -> String {
    format!(
        "| {name} | {conditions} | {} | {:.1} | {:.1} | {:.0} | {:.0} ({}) | {:.0} |",
        s.frames,
        s.full_share * 100.0,
        s.full_or_hands_share * 100.0,
        s.mean_rms_m * 1e3,
        s.worst_p95_m * 1e3,
        Joint::CANONICAL[s.worst_p95_joint].name(),
        s.max_jump_m * 1e3
    )
}

/// The table per condition class and the mean (Markdown).
pub fn table(results: &[ConditionResult]) -> String {
    let mut out = String::new();
    out.push_str(
        "| condition | conditions | frames | full skeleton % | full or hands absent % | mean joint rms mm | worst joint p95 mm | max hold jump mm |\n|---|---|---|---|---|---|---|---|\n",
    );
    let group = |out: &mut String, name: &str, pick: &dyn Fn(&Condition) -> bool| {
        let sel: Vec<&ConditionResult> = results.iter().filter(|r| pick(&r.condition)).collect();
        if sel.is_empty() {
            return;
        }
        let s = summarise(
            sel.iter().flat_map(|r| r.frames.iter().map(|(_, e)| e)),
            sel.iter()
                .flat_map(|r| r.max_jump_m.iter().map(|(_, j)| *j)),
        );
        out.push_str(&row(name, &s, sel.len()));
        out.push('\n');
    };
    group(&mut out, "distance 2.0–2.5 m", &|c| c.distance_m < 2.5);
    group(&mut out, "distance 2.5–3.0 m", &|c| {
        (2.5..3.0).contains(&c.distance_m)
    });
    group(&mut out, "distance 3.0–3.5 m", &|c| c.distance_m >= 3.0);
    group(&mut out, "camera 0.5–0.85 m high", &|c| {
        c.camera_height_m < 0.85
    });
    group(&mut out, "camera 0.85–1.2 m high", &|c| {
        c.camera_height_m >= 0.85
    });
    group(&mut out, "pitch −15…−5° (down)", &|c| {
        c.pitch_up_deg < -5.0
    });
    group(&mut out, "pitch −5…+5°", &|c| c.pitch_up_deg >= -5.0);
    group(&mut out, "subject < 1.70 m", &|c| c.height_m < 1.7);
    group(&mut out, "subject ≥ 1.70 m", &|c| c.height_m >= 1.7);
    group(&mut out, "BMI < 26", &|c| c.bmi < 26.0);
    group(&mut out, "BMI ≥ 26", &|c| c.bmi >= 26.0);
    group(&mut out, "board present", &|c| {
        c.board && c.board_behind_m.is_none()
    });
    group(&mut out, "board hidden by the person", &|c| {
        c.board_behind_m.is_some()
    });
    group(&mut out, "board absent", &|c| !c.board);
    for f in Family::ALL {
        let s = summarise(
            results
                .iter()
                .flat_map(|r| r.frames.iter().filter(|(g, _)| *g == f).map(|(_, e)| e)),
            results.iter().flat_map(|r| {
                r.max_jump_m
                    .iter()
                    .filter(|(g, _)| *g == f)
                    .map(|(_, j)| *j)
            }),
        );
        if s.frames > 0 {
            let n = results
                .iter()
                .filter(|r| r.frames.iter().any(|(g, _)| *g == f))
                .count();
            out.push_str(&row(&format!("posture: {}", f.name()), &s, n));
            out.push('\n');
        }
    }
    out.push_str(&row("**all**", &summarise_all(results), results.len()));
    out.push('\n');
    out
}

/// Per joint over all measured frames (Markdown): the share of frames it is given, its rms and
/// p95 error, and its mean error along the viewing ray (positive = too far from the camera),
/// which is the part a per-joint depth offset could remove.
pub fn per_joint_table(results: &[ConditionResult]) -> String {
    let mut out = String::from(
        "| joint | given % | rms mm | p95 mm | mean along the ray mm | mean error x / y / z mm (board frame) | raw (before the fit) rms mm, mean x / y / z mm |\n|---|---|---|---|---|---|---|\n",
    );
    for (j, joint) in Joint::CANONICAL.iter().enumerate() {
        let mut e: Vec<f64> = results
            .iter()
            .flat_map(|r| r.frames.iter().filter_map(move |(_, f)| f[j]))
            .collect();
        let d: Vec<f64> = results
            .iter()
            .flat_map(|r| r.depth_errors.iter().filter_map(move |f| f[j]))
            .collect();
        let n: usize = results.iter().map(|r| r.frames.len()).sum();
        if e.is_empty() {
            continue;
        }
        let rms = (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt();
        e.sort_by(f64::total_cmp);
        let p95 = e[((e.len() as f64 * 0.95).ceil() as usize).clamp(1, e.len()) - 1];
        let along = d.iter().sum::<f64>() / d.len().max(1) as f64;
        let mean_vec = |v: &[[f64; 3]]| {
            let n = v.len().max(1) as f64;
            [0, 1, 2].map(|k| v.iter().map(|x| x[k]).sum::<f64>() / n * 1e3)
        };
        let fitted: Vec<[f64; 3]> = results
            .iter()
            .flat_map(|r| r.board_frame_errors.iter().filter_map(move |f| f[j]))
            .collect();
        let raw: Vec<[f64; 3]> = results
            .iter()
            .flat_map(|r| r.raw_board_frame_errors.iter().filter_map(move |f| f[j]))
            .collect();
        let raw_rms =
            (raw.iter().map(|x| dot3(*x, *x)).sum::<f64>() / raw.len().max(1) as f64).sqrt();
        let [fx, fy, fz] = mean_vec(&fitted);
        let [rx, ry, rz] = mean_vec(&raw);
        out.push_str(&format!(
            "| {} | {:.1} | {:.0} | {:.0} | {:+.0} | {fx:+.0} / {fy:+.0} / {fz:+.0} | {:.0}, {rx:+.0} / {ry:+.0} / {rz:+.0} |\n",
            joint.name(),
            100.0 * e.len() as f64 / n.max(1) as f64,
            rms * 1e3,
            p95 * 1e3,
            along * 1e3,
            raw_rms * 1e3,
        ));
    }
    out
}

/// The goal for the camera pose from the scene (issue 10): within 30 mm…
pub const CAMERA_GOAL_M: f64 = 0.030;
/// …and 1.5° of the truth.
pub const CAMERA_GOAL_DEG: f64 = 1.5;

/// Camera pose and board lines under the table.
pub fn scene_report(results: &[ConditionResult]) -> String {
    let cam: Vec<(f64, f64)> = results.iter().filter_map(|r| r.camera_error).collect();
    let present = results
        .iter()
        .filter(|r| r.condition.board && r.condition.board_behind_m.is_none())
        .count();
    let within = cam.iter().filter(|c| c.0 <= CAMERA_GOAL_M).count();
    let within_deg = cam.iter().filter(|c| c.1 <= CAMERA_GOAL_DEG).count();
    let hidden: Vec<&ConditionResult> = results
        .iter()
        .filter(|r| r.condition.board_behind_m.is_some())
        .collect();
    let hidden_line = if hidden.is_empty() {
        String::new()
    } else {
        format!(
            "board hidden by the person in {} conditions: the real board found in {} of {} frames, a wrong board in {}\n",
            hidden.len(),
            hidden
                .iter()
                .map(|r| r.board_found_frames - r.wrong_board_frames)
                .sum::<usize>(),
            hidden.iter().map(|r| r.frames_tracked).sum::<usize>(),
            hidden.iter().map(|r| r.wrong_board_frames).sum::<usize>(),
        )
    };
    let absent: Vec<&ConditionResult> = results.iter().filter(|r| !r.condition.board).collect();
    let false_frames: usize = absent.iter().map(|r| r.board_found_frames).sum();
    let absent_frames: usize = absent.iter().map(|r| r.frames_tracked).sum();
    let max_t = cam.iter().map(|c| c.0).fold(0.0, f64::max);
    let max_r = cam.iter().map(|c| c.1).fold(0.0, f64::max);
    let floor: Vec<(f64, f64)> = results.iter().filter_map(|r| r.floor_error).collect();
    let fh = floor.iter().map(|c| c.0).fold(0.0, f64::max);
    let fa = floor.iter().map(|c| c.1).fold(0.0, f64::max);
    let fps: Vec<f64> = results.iter().map(|r| r.fps).collect();
    let redrawn: usize = results.iter().map(|r| r.condition.redrawn).sum();
    format!(
        "camera pose from the scene (board present and found in {} of {present}): worst {:.0} mm, {:.2}°; within 30 mm in {within}, within 1.5° in {within_deg}\n\
         floor (all {} conditions): camera height worst {:.0} mm, up worst {:.2}°\n\
         board absent in {} conditions: a board found in {false_frames} of {absent_frames} frames\n\
         {hidden_line}\
         camera poses redrawn because the person did not fit in the image: {redrawn}\n\
         tracking speed in this run (with rendering in between, so cold caches): {:.0} fps mean\n",
        cam.len(),
        max_t * 1e3,
        max_r,
        floor.len(),
        fh * 1e3,
        fa,
        absent.len(),
        fps.iter().sum::<f64>() / fps.len().max(1) as f64,
    )
}

/// One line per condition (for tuning).
pub fn condition_line(r: &ConditionResult) -> String {
    let c = &r.condition;
    let s = summarise(
        r.frames.iter().map(|(_, e)| e),
        r.max_jump_m.iter().map(|(_, j)| *j),
    );
    format!(
        "seed {} h {:.2} BMI {:.0} d {:.2} cam {:.2} pitch {:+.0} yaw {:+.0} lat {:+.2} board {} | full {:.0}% (or hands absent {:.0}%) rms {:.0} p95 {:.0} ({}) jump {:.0} cam {} board {} floor {}",
        c.seed,
        c.height_m,
        c.bmi,
        c.distance_m,
        c.camera_height_m,
        c.pitch_up_deg,
        c.yaw_deg,
        c.lateral_m,
        c.board_label(),
        s.full_share * 100.0,
        s.full_or_hands_share * 100.0,
        s.mean_rms_m * 1e3,
        s.worst_p95_m * 1e3,
        Joint::CANONICAL[s.worst_p95_joint].name(),
        s.max_jump_m * 1e3,
        r.camera_error
            .map(|(t, a)| format!("{:.0} mm {:.1}°", t * 1e3, a))
            .unwrap_or_else(|| format!("board found {} frames", r.board_found_frames)),
        r.board_error
            .map(|(t, a)| format!("{:.0} mm {:.1}°", t * 1e3, a))
            .unwrap_or_else(|| "-".into()),
        r.floor_error
            .map(|(t, a)| format!("{:.0} mm {:.1}°", t * 1e3, a))
            .unwrap_or_else(|| "-".into()),
    )
}
