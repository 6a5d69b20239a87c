//! The whole tracker: one depth frame in, the 15 canonical joints out, stage after stage
//! (image → scene → segment → forest → joints → fit). The daemon's Kinect source and
//! `sesc track` both run this, so live and offline tracking are the same code.

use std::sync::Arc;
use std::time::Instant;

use kinect_v1::Intrinsics;
use serde::{Deserialize, Serialize};

use crate::fit::{FitConfig, SkeletonEstimate, SkeletonFitter};
use crate::forest::Forest;
use crate::image::{raw_to_mm_table, DepthImage};
use crate::joints::{estimate_joints, JointConfig, LabelledPoint};
use crate::parts::BodyPart;
use crate::scene::{CameraPoseEstimate, SceneEstimator, SceneSettings};
use crate::segment::{PersonSegment, SegmentSettings, Segmenter};

/// The tracker's settings a user may want to change (`[kinect.tracker]` in the daemon's
/// configuration); every finer parameter keeps the defaults its module documents.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerSettings {
    /// Label every n-th pixel of the person in u and v (1 = all; 2 = a quarter of the work).
    pub forest_stride: usize,
    /// Refit the floor and the board every this many frames.
    pub scene_refit_every_frames: u64,
    /// Without a board found, the board frame's origin is this far ahead of the camera (m).
    pub fallback_board_distance_m: f64,
    /// Bone lengths are the medians over this long from the first confident frames (s), then
    /// held fixed.
    pub bone_warmup_s: f64,
    /// A person smaller than this (pixels) is not tracked.
    pub min_person_pixels: usize,
}

impl Default for TrackerSettings {
    fn default() -> Self {
        TrackerSettings {
            forest_stride: 2,
            scene_refit_every_frames: SceneSettings::default().refit_every_frames,
            fallback_board_distance_m: 2.5,
            bone_warmup_s: FitConfig::default().warmup_s,
            min_person_pixels: SegmentSettings::default().min_pixels,
        }
    }
}

impl TrackerSettings {
    /// Checks what serde cannot; the message names the key.
    pub fn check(&self) -> Result<(), String> {
        if !(1..=8).contains(&self.forest_stride) {
            return Err(format!(
                "forest_stride: must be 1 to 8, got {}",
                self.forest_stride
            ));
        }
        if self.scene_refit_every_frames == 0 {
            return Err("scene_refit_every_frames: must be at least 1".into());
        }
        for (key, v) in [
            ("fallback_board_distance_m", self.fallback_board_distance_m),
            ("bone_warmup_s", self.bone_warmup_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{key}: must be a positive number, got {v}"));
            }
        }
        Ok(())
    }
}

/// Why a frame gave no skeleton.
#[derive(Debug, Clone, PartialEq)]
pub enum FrameStatus {
    Tracked,
    /// No floor yet (the scene is needed to find the person).
    NoScene(String),
    NoPerson(String),
}

/// Time spent in each stage of the last frame (ms).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    pub convert_ms: f64,
    pub scene_ms: f64,
    pub segment_ms: f64,
    pub forest_ms: f64,
    pub joints_ms: f64,
}

/// What one frame gave.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackedFrame {
    pub skeleton: Option<SkeletonEstimate>,
    /// The camera's pose, when a scene fit changed it (and on the first fit).
    pub camera: Option<CameraPoseEstimate>,
    pub status: FrameStatus,
    pub person_pixels: usize,
    pub labelled_pixels: usize,
    /// The joint stage's estimates before the fit (camera frame, m), for diagnostics: what
    /// the forest's labels gave, against what the kinematic fit made of them.
    pub raw_joints: [Option<[f64; 3]>; 15],
    pub times: StageTimes,
}

/// One tracker per camera.
pub struct Tracker {
    forest: Arc<Forest>,
    settings: TrackerSettings,
    intrinsics: Intrinsics,
    table: Vec<u16>,
    image: DepthImage,
    scene: SceneEstimator,
    segment_settings: SegmentSettings,
    segmenter: Segmenter,
    person: PersonSegment,
    joint_config: JointConfig,
    fit_config: FitConfig,
    /// Made on the first scene fit, with the floor's normal as its "up".
    fitter: Option<SkeletonFitter>,
    kept: Vec<u32>,
    labels: Vec<BodyPart>,
    points: Vec<LabelledPoint>,
    /// The joint stage's estimates of the last tracked frame, as the fitter got them.
    last_raw: [Option<crate::joints::JointEstimate>; 15],
    announced: Option<CameraPoseEstimate>,
    /// Consecutive frames in which nobody stood on the board but the floor rule found a
    /// person, or the fitted feet were off the board.
    board_misses: u32,
    feet_off_board: u32,
    /// See [`FOOT_TOWARD_CAMERA_M`]: the shift at [`REFERENCE_STATURE_M`].
    foot_toward_camera_m: [f64; 2],
    /// See [`FOOT_SHIFT_PER_STATURE`].
    foot_shift_per_stature: [f64; 2],
    stature: StatureEstimate,
}

/// The person's stature from the raw head's height above what they stand on: the 90th
/// percentile of the last [`StatureEstimate::KEEP`] frames' heights (leaning, squatting or a
/// bent knee lower the head, nothing raises it above standing), over the head joint's share of
/// the stature ([`HEAD_SHARE_OF_STATURE`]).
#[derive(Debug, Clone, Default)]
struct StatureEstimate {
    heights_m: std::collections::VecDeque<f64>,
    scratch: Vec<f64>,
}

impl StatureEstimate {
    /// About 15–30 s of frames.
    const KEEP: usize = 450;
    /// Fewer heights than this: no estimate yet.
    const MIN: usize = 15;

    /// A raw head this far above the support (m); heights no person's head has are dropped.
    fn push(&mut self, head_height_m: f64) {
        if !(0.8..2.3).contains(&head_height_m) {
            return;
        }
        if self.heights_m.len() == Self::KEEP {
            self.heights_m.pop_front();
        }
        self.heights_m.push_back(head_height_m);
    }

    fn stature_m(&mut self) -> Option<f64> {
        if self.heights_m.len() < Self::MIN {
            return None;
        }
        self.scratch.clear();
        self.scratch.extend(self.heights_m.iter().copied());
        let k = (self.scratch.len() * 9) / 10;
        let (_, p90, _) = self.scratch.select_nth_unstable_by(k, f64::total_cmp);
        Some(*p90 / HEAD_SHARE_OF_STATURE)
    }
}

/// The board is refused after this many frames without the person on it (segmentation)…
const BOARD_MISSES: u32 = 10;
/// …or this many with the fitted feet away from it.
const FEET_OFF_BOARD: u32 = 15;

/// Poses that differ by less than this are not announced again (m, and rotation entries).
const POSE_CHANGE: f64 = 0.005;

fn pose_changed(a: &CameraPoseEstimate, b: &CameraPoseEstimate) -> bool {
    let dt =
        (0..3).any(|i| (a.pose.translation_m[i] - b.pose.translation_m[i]).abs() > POSE_CHANGE);
    let dr = (0..3).any(|i| {
        (0..3).any(|j| (a.pose.rotation[i][j] - b.pose.rotation[i][j]).abs() > POSE_CHANGE)
    });
    dt || dr
}

/// The feet stand on the board (or the floor). Each raw foot is first moved horizontally
/// towards the camera by `FOOT_TOWARD_CAMERA_M` (its visible surface's centre lies behind the
/// joint as seen from the camera, see there); a foot then lower than `FOOT_STANDING_MAX_M`
/// above what it stands on is standing, and its joint, which lies on the foot's axis, is put
/// `FOOT_JOINT_ABOVE_M` above the support (the labelled surface, cut 3 cm above the board
/// by the segmentation, sits higher); a standing foot on the board is kept within the board's
/// footprint (grown by `FOOT_FOOTPRINT_MARGIN_M`): toe and heel clusters spilling onto the
/// board or the floor in front of it otherwise pull it off. A foot higher up (a bent knee's)
/// keeps its height.
fn support_feet(
    raw: &mut crate::joints::RawJoints,
    scene: &crate::scene::SceneEstimate,
    on_board: bool,
    foot_toward_camera_m: [f64; 2],
) {
    use sesc_types::vec3::{add, normalize_or_keep, reject, scale};
    let support = Support::of(scene, on_board);
    let up = support.up();
    for (j, toward_camera_m) in [
        (crate::Joint::LeftFoot, foot_toward_camera_m[0]),
        (crate::Joint::RightFoot, foot_toward_camera_m[1]),
    ] {
        let Some(m) = raw.joints[j as usize].as_mut() else {
            continue;
        };
        // the camera is at the origin: towards it is −p, taken in the support's plane
        let to_camera = normalize_or_keep(scale(reject(m.position_m, up), -1.0));
        let p = add(m.position_m, scale(to_camera, toward_camera_m));
        let h = support.height_m(p);
        if h.is_nan() || h >= FOOT_STANDING_MAX_M {
            m.position_m = p; // lifted (or NaN: the fitter drops non-finite joints)
            continue;
        }
        let p = add(p, scale(up, FOOT_JOINT_ABOVE_M - h));
        m.position_m = match support {
            Support::Board(b) => {
                let mut q = b.to_board(p);
                q[0] = q[0].clamp(
                    -crate::scene::BOARD_LENGTH_M / 2.0 - FOOT_FOOTPRINT_MARGIN_M,
                    crate::scene::BOARD_LENGTH_M / 2.0 + FOOT_FOOTPRINT_MARGIN_M,
                );
                q[1] = q[1].clamp(
                    -crate::scene::BOARD_WIDTH_M / 2.0 - FOOT_FOOTPRINT_MARGIN_M,
                    crate::scene::BOARD_WIDTH_M / 2.0 + FOOT_FOOTPRINT_MARGIN_M,
                );
                [0, 1, 2].map(|i| {
                    b.center_m[i] + b.x_axis[i] * q[0] + b.y_axis[i] * q[1] + b.normal[i] * q[2]
                })
            }
            Support::Floor(_) => p,
        };
    }
}

/// What the person stands on: the board's top when they are on it, else the floor.
#[derive(Clone, Copy)]
enum Support<'a> {
    Board(&'a crate::scene::BoardFit),
    Floor(&'a crate::scene::FloorPlane),
}

impl<'a> Support<'a> {
    fn of(scene: &'a crate::scene::SceneEstimate, on_board: bool) -> Support<'a> {
        match scene.board.as_ref().filter(|_| on_board) {
            Some(b) => Support::Board(b),
            None => Support::Floor(&scene.floor),
        }
    }

    /// Its upward unit normal.
    fn up(self) -> [f64; 3] {
        match self {
            Support::Board(b) => b.normal,
            Support::Floor(f) => f.normal,
        }
    }

    /// How high `p` is above it, m.
    fn height_m(self, p: [f64; 3]) -> f64 {
        match self {
            Support::Board(b) => b.to_board(p)[2],
            Support::Floor(f) => f.height_m(p),
        }
    }
}

/// The feet's shift towards the camera for a person of `stature_m` (at
/// [`REFERENCE_STATURE_M`] without an estimate yet), clamped to what a person's stature can be.
fn foot_toward_camera_for(
    at_reference_m: [f64; 2],
    per_stature: [f64; 2],
    stature_m: Option<f64>,
) -> [f64; 2] {
    let d = stature_m.map_or(0.0, |h| h.clamp(1.4, 2.1) - REFERENCE_STATURE_M);
    [0, 1].map(|i| at_reference_m[i] + per_stature[i] * d)
}

/// A standing foot's joint is this far above what it stands on (m): the renderer's foot
/// capsule radius for a 1.75 m subject (34–45 mm for 1.50–1.95 m).
const FOOT_JOINT_ABOVE_M: f64 = 0.04;
/// A raw foot lower than this above the board top (or the floor) is standing (m). A raw
/// standing foot sits 18–22 mm above its joint on average (held-out seeds 7000–7007); a bent
/// knee of 20–50° lifts the foot by 1–8 cm.
const FOOT_STANDING_MAX_M: f64 = 0.09;
/// Margin around the board's footprint within which a standing foot is kept (m).
const FOOT_FOOTPRINT_MARGIN_M: f64 = 0.03;
/// How far each raw foot (left, right) is moved towards the camera, horizontally (m). The
/// feet's forest offsets were calibrated on renders without the Kinect's artefacts; with them
/// (flying pixels between a foot's outline and the floor behind it, the IR shadow) the raw
/// feet were 31–38 mm (left) and 65 mm (right) too far from the camera on two sets of tuning
/// conditions (seeds 5000–5011 and 7000–7007, per-joint tables in docs/tracker.md). On renders
/// without the artefacts it is wrong: the feet 74 / 68 mm rms with it against 57 / 54 with the
/// oracle offsets (`forest_offsets` test, which therefore runs without it).
///
/// Since 2026-12-18 the shift is for a person of [`REFERENCE_STATURE_M`] and changes with the
/// stature ([`FOOT_SHIFT_PER_STATURE`]); the constant 35 / 65 mm before it left the feet of
/// tall subjects up to 78 mm too near the camera (the right foot 14–78 mm) and those of short
/// ones 2–32 mm too far (tuning
/// seeds 7700–7711 and 7800–7811, docs/tracker.md "A third fresh set"); the values here are
/// the least-squares line through those 24 rooms' feet errors.
pub const FOOT_TOWARD_CAMERA_M: [f64; 2] = [0.0278, 0.0429];
/// How much the feet's shift changes per metre of stature above [`REFERENCE_STATURE_M`] (m/m,
/// left, right): a longer foot's labelled surface lies farther ahead of its joint. The right
/// foot's slope is twice the left's on the tuning rooms (R² 0.60 and 0.33); why the sides
/// differ is not known (the IR shadow falls on one side).
pub const FOOT_SHIFT_PER_STATURE: [f64; 2] = [-0.0943, -0.2059];
/// The stature [`FOOT_TOWARD_CAMERA_M`] is for (m).
pub const REFERENCE_STATURE_M: f64 = 1.75;
/// The head joint's height over the stature in quiet standing (1.63 m of 1.75 in the
/// renderer's standing pose; the centre of the head, about 0.93 of the stature in adults).
const HEAD_SHARE_OF_STATURE: f64 = 1.63 / 1.75;

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1000.0
}

impl Tracker {
    /// A tracker with the Kinect's intrinsics (the driver's depth model).
    pub fn new(forest: Arc<Forest>, settings: TrackerSettings) -> Tracker {
        Self::with_intrinsics(forest, settings, Intrinsics::BURRUS_DEPTH)
    }

    pub fn with_intrinsics(
        forest: Arc<Forest>,
        settings: TrackerSettings,
        intrinsics: Intrinsics,
    ) -> Tracker {
        let defaults = SceneSettings::default();
        let scene = SceneSettings {
            refit_every_frames: settings.scene_refit_every_frames,
            fallback: crate::scene::PlacementFallback {
                board_distance_m: settings.fallback_board_distance_m,
                ..defaults.fallback
            },
            ..defaults
        };
        let segment_settings = SegmentSettings {
            min_pixels: settings.min_person_pixels,
            ..SegmentSettings::default()
        };
        let fit = FitConfig {
            warmup_s: settings.bone_warmup_s,
            ..FitConfig::default()
        };
        // the tracker always runs on forest labels
        let joint_config = JointConfig {
            focal_px: [intrinsics.fx, intrinsics.fy],
            ..JointConfig::for_forest()
        };
        Tracker {
            forest,
            settings,
            intrinsics,
            table: raw_to_mm_table(),
            image: DepthImage {
                width: 0,
                height: 0,
                mm: Vec::new(),
            },
            scene: SceneEstimator::new(intrinsics, scene),
            segment_settings,
            segmenter: Segmenter::new(),
            person: PersonSegment::default(),
            joint_config,
            fit_config: fit,
            fitter: None,
            last_raw: [None; 15],
            kept: Vec::new(),
            labels: Vec::new(),
            points: Vec::new(),
            announced: None,
            board_misses: 0,
            feet_off_board: 0,
            foot_toward_camera_m: FOOT_TOWARD_CAMERA_M,
            foot_shift_per_stature: FOOT_SHIFT_PER_STATURE,
            stature: StatureEstimate::default(),
        }
    }

    pub fn settings(&self) -> &TrackerSettings {
        &self.settings
    }

    /// The joint stage's settings in use.
    pub fn joint_config(&self) -> &JointConfig {
        &self.joint_config
    }

    /// Replaces the joint offsets (for comparing offset tables; the default is
    /// [`crate::joints::FOREST_OFFSETS`]).
    pub fn set_joint_offsets(&mut self, offsets: [crate::joints::JointOffset; 15]) {
        self.joint_config.offsets = offsets;
    }

    /// Replaces how far the raw feet (left, right) are moved towards the camera (m), the same
    /// for every stature (the default, [`FOOT_TOWARD_CAMERA_M`] with
    /// [`FOOT_SHIFT_PER_STATURE`], is for depth with the Kinect's artefacts).
    pub fn set_foot_toward_camera_m(&mut self, left_right_m: [f64; 2]) {
        self.foot_toward_camera_m = left_right_m;
        self.foot_shift_per_stature = [0.0; 2];
    }

    /// The joint stage's estimates of the last frame as the fitter got them (feet on their
    /// support), with their confidences; all `None` after a frame without a person.
    pub fn last_raw_joints(&self) -> &[Option<crate::joints::JointEstimate>; 15] {
        &self.last_raw
    }

    /// The fitter's settings in use (its `up` from the floor), once the first scene fit made it.
    pub fn fit_config_in_use(&self) -> Option<&FitConfig> {
        self.fitter.as_ref().map(SkeletonFitter::config)
    }

    /// The labelled person points of the last tracked frame (what the joint stage saw).
    pub fn last_points(&self) -> &[LabelledPoint] {
        &self.points
    }

    /// Replaces the fitter's finer settings (its `up` still comes from the floor; the bone
    /// warm-up from [`TrackerSettings::bone_warmup_s`]); for experiments and tests, before
    /// the first frame.
    pub fn with_fit_config(mut self, fit: FitConfig) -> Tracker {
        self.fit_config = FitConfig {
            warmup_s: self.settings.bone_warmup_s,
            ..fit
        };
        self.fitter = None;
        self
    }

    /// The fitter's fixed bone lengths by [`crate::fit::BoneClass`] (m), `None` while warming up.
    pub fn bone_lengths(&self) -> [Option<f64>; crate::fit::BONE_CLASSES] {
        self.fitter
            .as_ref()
            .map(SkeletonFitter::bone_lengths)
            .unwrap_or_default()
    }

    /// What the fitter's plausibility gates and mid-joint prediction did so far.
    pub fn fit_counters(&self) -> crate::fit::FitCounters {
        self.fitter
            .as_ref()
            .map(SkeletonFitter::counters)
            .unwrap_or_default()
    }

    /// One accelerometer sample (m/s², camera frame, pointing down).
    pub fn push_accel(&mut self, mps2: [f64; 3]) {
        self.scene.push_accel(mps2);
    }

    /// The current scene (floor, board, camera pose), once fitted.
    pub fn scene(&self) -> Option<&crate::scene::SceneEstimate> {
        self.scene.estimate()
    }

    /// Tracks one 640×480 11-bit frame taken at `t_s` (seconds, any monotonic origin).
    pub fn track(&mut self, raw: &[u16], t_s: f64) -> TrackedFrame {
        let mut times = StageTimes::default();
        let t = Instant::now();
        DepthImage::fill_from_raw(&mut self.image, raw, &self.table);
        times.convert_ms = ms_since(t);

        let t = Instant::now();
        let estimate = self.scene.push_depth(&self.image).copied();
        times.scene_ms = ms_since(t);
        let Some(scene) = estimate else {
            let why = self
                .scene
                .last_error()
                .map(|e| e.to_string())
                .unwrap_or_else(|| "no scene fit yet".into());
            return self.empty(FrameStatus::NoScene(why), times, None, t_s);
        };
        let camera = match &self.announced {
            Some(a) if !pose_changed(a, &scene.camera) => None,
            _ => {
                self.announced = Some(scene.camera);
                Some(scene.camera)
            }
        };
        let fit_config = &self.fit_config;
        let fitter = self.fitter.get_or_insert_with(|| {
            SkeletonFitter::new(FitConfig {
                up: scene.floor.normal,
                ..fit_config.clone()
            })
        });

        let t = Instant::now();
        // without a board in use, the box of one that is there all the same is cut away
        let unused_board = match scene.board {
            None => self.scene.unused_board().copied(),
            Some(_) => None,
        };
        let mut seg = self.segmenter.segment_into_removing(
            &self.image,
            &self.intrinsics,
            &scene,
            unused_board.as_ref(),
            &self.segment_settings,
            &mut self.person,
        );
        if scene.board.is_some() {
            if seg.is_ok() {
                self.board_misses = 0;
            } else {
                // nobody on the board: the floor rule, and the board refused if it lasts (a
                // person is never dropped because of the scene)
                let floor_only = crate::scene::SceneEstimate {
                    board: None,
                    ..scene
                };
                seg = self.segmenter.segment_into_removing(
                    &self.image,
                    &self.intrinsics,
                    &floor_only,
                    scene.board.as_ref(),
                    &self.segment_settings,
                    &mut self.person,
                );
                if seg.is_ok() {
                    self.board_misses += 1;
                    if self.board_misses >= BOARD_MISSES {
                        self.scene.refuse_board();
                        self.board_misses = 0;
                    }
                }
            }
        }
        times.segment_ms = ms_since(t);
        if let Err(e) = seg {
            return self.empty(FrameStatus::NoPerson(e.to_string()), times, camera, t_s);
        }

        let t = Instant::now();
        let (w, h) = (self.image.width, self.image.height);
        crate::forest::keep_every(
            &self.person.pixels,
            w,
            self.settings.forest_stride,
            &mut self.kept,
        );
        self.forest.label_pixels_strided(
            &self.person.forest_input,
            w,
            h,
            &self.kept,
            self.settings.forest_stride,
            &mut self.labels,
        );
        times.forest_ms = ms_since(t);

        let t = Instant::now();
        self.points.clear();
        for (&i, &part) in self.kept.iter().zip(&self.labels) {
            if let Some(p) = self.image.point(&self.intrinsics, i as usize) {
                self.points.push(LabelledPoint {
                    point_m: p.map(|c| c as f32),
                    part,
                });
            }
        }
        let mut raw_joints = estimate_joints(&self.points, &self.joint_config);
        if let Some(head) = raw_joints.joints[crate::Joint::Head as usize] {
            self.stature
                .push(Support::of(&scene, self.person.on_board).height_m(head.position_m));
        }
        let foot_shift = foot_toward_camera_for(
            self.foot_toward_camera_m,
            self.foot_shift_per_stature,
            self.stature.stature_m(),
        );
        support_feet(&mut raw_joints, &scene, self.person.on_board, foot_shift);
        self.last_raw = raw_joints.joints;
        let skeleton = fitter.update_with_points(&raw_joints, &self.points, t_s);
        times.joints_ms = ms_since(t);
        // the board must lie under the feet
        if let (Some(b), Some(l), Some(r)) = (
            scene.board.as_ref(),
            skeleton.joints[crate::Joint::LeftFoot as usize],
            skeleton.joints[crate::Joint::RightFoot as usize],
        ) {
            let q = b.to_board([0, 1, 2].map(|k| 0.5 * (l[k] + r[k])));
            let on = q[0].abs() < 0.4 && q[1].abs() < 0.35 && q[2] > -0.1 && q[2] < 0.3;
            self.feet_off_board = if on { 0 } else { self.feet_off_board + 1 };
            if self.feet_off_board >= FEET_OFF_BOARD {
                self.scene.refuse_board();
                self.feet_off_board = 0;
            }
        }
        TrackedFrame {
            skeleton: skeleton
                .joints
                .iter()
                .any(Option::is_some)
                .then_some(skeleton),
            camera,
            status: FrameStatus::Tracked,
            person_pixels: self.person.pixels.len(),
            labelled_pixels: self.kept.len(),
            raw_joints: raw_joints.joints.map(|j| j.map(|e| e.position_m)),
            times,
        }
    }

    fn empty(
        &mut self,
        status: FrameStatus,
        times: StageTimes,
        camera: Option<CameraPoseEstimate>,
        t_s: f64,
    ) -> TrackedFrame {
        self.points.clear();
        self.last_raw = [None; 15];
        // the fitter bridges short gaps and resets after long ones
        let bridged = match self.fitter.as_mut() {
            Some(f) => f.update_joints(&[None; 15], t_s),
            None => SkeletonEstimate::EMPTY,
        };
        TrackedFrame {
            skeleton: bridged
                .joints
                .iter()
                .any(Option::is_some)
                .then_some(bridged),
            camera,
            status,
            person_pixels: 0,
            labelled_pixels: 0,
            raw_joints: [None; 15],
            times,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::joints::{JointEstimate, RawJoints};
    use crate::scene::{BoardFit, FloorPlane, SceneEstimate};
    use sesc_types::vec3::{dot, norm, sub};
    use sesc_types::{CameraPose, CameraPoseEstimate};

    /// The camera 0.8 m above the floor (camera +y up), the board's top centre 2.5 m ahead.
    fn scene(with_board: bool) -> SceneEstimate {
        let up = [0.0, 1.0, 0.0];
        SceneEstimate {
            floor: FloorPlane {
                normal: up,
                offset_m: -0.8,
                inliers: 1000,
                rms_m: 0.003,
            },
            board: with_board.then_some(BoardFit {
                center_m: [0.0, -0.8 + 0.053, 2.5],
                x_axis: [1.0, 0.0, 0.0],
                y_axis: [0.0, 0.0, -1.0],
                normal: up,
                heading_degs: 0.0,
                visible_length_m: 0.5,
                visible_width_m: 0.3,
                top_height_m: 0.053,
                points: 500,
                end_clipped: false,
            }),
            camera: CameraPoseEstimate {
                pose: CameraPose {
                    rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                    translation_m: [0.0; 3],
                },
                height_above_floor_m: 0.8,
                pitch_degs: 0.0,
                roll_degs: 0.0,
                board_found: with_board,
            },
            accel_up: Some(up),
            fitted_at_frame: 0,
        }
    }

    fn feet(left: [f64; 3], right: [f64; 3]) -> RawJoints {
        let mut joints = [None; 15];
        for (j, p) in [
            (crate::Joint::LeftFoot, left),
            (crate::Joint::RightFoot, right),
        ] {
            joints[j as usize] = Some(JointEstimate {
                position_m: p,
                confidence: 1.0,
            });
        }
        RawJoints {
            joints,
            parts: [None; crate::parts::PART_COUNT],
        }
    }

    fn foot(raw: &RawJoints, j: crate::Joint) -> [f64; 3] {
        raw.joints[j as usize].unwrap().position_m
    }

    #[test]
    fn the_stature_is_the_standing_head_over_its_share_whatever_the_lower_postures() {
        let mut s = StatureEstimate::default();
        // 1.75 m: the head 1.63 m up when standing, lower when leaning or squatting
        for i in 0..StatureEstimate::MIN - 1 {
            s.push(1.63 - 0.3 * (i % 3) as f64);
        }
        assert_eq!(s.stature_m(), None, "too few frames");
        for i in 0..300 {
            // a third of the frames standing (±5 mm), the rest lower; absurd heights dropped
            let h = if i % 3 == 0 {
                1.63 + 0.005 * ((i % 7) as f64 - 3.0) / 3.0
            } else {
                1.2
            };
            s.push(h);
            s.push(f64::NAN);
            s.push(5.0);
        }
        let h = s.stature_m().unwrap();
        assert!((h - 1.75).abs() < 0.01, "{h}");
        // the window forgets an earlier person
        for _ in 0..StatureEstimate::KEEP {
            s.push(1.40);
        }
        let h = s.stature_m().unwrap();
        assert!((h - 1.40 / HEAD_SHARE_OF_STATURE).abs() < 1e-9, "{h}");
    }

    #[test]
    fn the_feet_move_less_towards_the_camera_for_a_taller_person() {
        let at = |h| foot_toward_camera_for(FOOT_TOWARD_CAMERA_M, FOOT_SHIFT_PER_STATURE, h);
        assert_eq!(at(None), FOOT_TOWARD_CAMERA_M);
        assert_eq!(at(Some(REFERENCE_STATURE_M)), FOOT_TOWARD_CAMERA_M);
        let (short, tall) = (at(Some(1.55)), at(Some(1.95)));
        for i in 0..2 {
            assert!(short[i] > FOOT_TOWARD_CAMERA_M[i] && tall[i] < FOOT_TOWARD_CAMERA_M[i]);
        }
        // an impossible stature is clamped to a person's
        assert_eq!(at(Some(9.0)), at(Some(2.1)));
        // a constant shift, as experiments set it, ignores the stature
        assert_eq!(
            foot_toward_camera_for([0.01, 0.02], [0.0; 2], Some(1.9)),
            [0.01, 0.02]
        );
    }

    #[test]
    fn standing_feet_sit_one_foot_radius_above_their_support_nearer_the_camera() {
        use crate::Joint::{LeftFoot, RightFoot};
        let top = -0.8 + 0.053;
        // both standing on the board: raw 60 and 75 mm above its top
        let (l, r) = ([-0.1, top + 0.06, 2.55], [0.1, top + 0.075, 2.6]);
        let mut raw = feet(l, r);
        support_feet(&mut raw, &scene(true), true, FOOT_TOWARD_CAMERA_M);
        for (j, before, toward) in [
            (LeftFoot, l, FOOT_TOWARD_CAMERA_M[0]),
            (RightFoot, r, FOOT_TOWARD_CAMERA_M[1]),
        ] {
            let p = foot(&raw, j);
            assert!(
                (p[1] - (top + FOOT_JOINT_ABOVE_M)).abs() < 1e-9,
                "{j:?} height {p:?}"
            );
            // moved horizontally, towards the camera (at the origin), by the correction
            let d = sub(p, before);
            assert!(
                (norm([d[0], 0.0, d[2]]) - toward).abs() < 1e-9,
                "{j:?} moved {d:?}"
            );
            assert!(dot([d[0], 0.0, d[2]], [before[0], 0.0, before[2]]) < 0.0);
        }
        // a lifted foot keeps its height; a standing one far off the board is put back beside it
        let lifted = [0.1, top + 0.15, 2.5];
        let off_board = [-0.6, top + 0.05, 2.5];
        let mut raw = feet(off_board, lifted);
        support_feet(&mut raw, &scene(true), true, FOOT_TOWARD_CAMERA_M);
        assert!((foot(&raw, RightFoot)[1] - lifted[1]).abs() < 1e-9);
        let x = foot(&raw, LeftFoot)[0];
        let edge = crate::scene::BOARD_LENGTH_M / 2.0 + FOOT_FOOTPRINT_MARGIN_M;
        assert!(
            (x + edge).abs() < 1e-9,
            "x {x} not at the footprint's edge {edge}"
        );
        // without a board the floor is the support
        let mut raw = feet([-0.1, -0.8 + 0.01, 2.5], [0.1, -0.8 + 0.085, 2.5]);
        support_feet(&mut raw, &scene(false), false, FOOT_TOWARD_CAMERA_M);
        for j in [LeftFoot, RightFoot] {
            let h = foot(&raw, j)[1] + 0.8;
            assert!((h - FOOT_JOINT_ABOVE_M).abs() < 1e-9, "{j:?} {h}");
        }
        // nothing panics on a NaN foot
        let mut raw = feet([f64::NAN; 3], [0.1, f64::NAN, 2.5]);
        support_feet(&mut raw, &scene(true), true, FOOT_TOWARD_CAMERA_M);
    }
}
