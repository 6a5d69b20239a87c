//! Static postures: windows of the 15 Hz series in which the subject holds still, merged into
//! postures, exactly as `docs/spec/sesc-model.md` defines them.
//!
//! A window of `window_s` (1 s = 15 ticks) is static when every tick is valid (CoP, load and the
//! pose), the population standard deviation of the CoP is strictly below `cop_std_max_mm` on each
//! axis (or, beyond the paper, the window sways in place: below), and for every segment the population standard deviation of the angle between its
//! direction and the window's mean direction is strictly below `angle_std_max_deg`. The torso
//! counts as two directions (its frame's x and z axes), the 8 limbs as one each. Overlapping static
//! windows that follow one another form one posture; a posture whose mean load is below
//! `min_load_kg` is discarded.
//!
//! Two refinements keep one held posture one posture, and two postures two:
//! - a static window whose mean direction of some segment differs from the posture's by
//!   `angle_std_max_deg` or more starts a new posture, even when it overlaps: a transition
//!   shorter than the window otherwise joins the postures before and after it into one;
//! - a posture survives a gap of at most one window in which data is missing (a tracker stall,
//!   a limb lost) or only the CoP moved (sway) when no segment moved in the gap and the static
//!   window after it agrees: otherwise a dropout or a sway splits one held posture into two.
//!   The gap's ticks are not part of the posture.
//!
//! Beyond the paper (issue 13), sway is kept: a window whose CoP std reaches `cop_std_max_mm` is
//! static all the same when its CoP std is strictly below `sway_cop_std_max_mm` and the change
//! of its CoP's linear trend over the window strictly below `cop_drift_max_mm`, on each axis. A
//! posture's value is its mean CoP, and sway about a still posture leaves that mean the CoM's
//! (the inverted pendulum's CoP − CoM, −(z/g)·a, averages to (z/g)·Δv/T over a span T); the
//! segments' tests say that the body is still, the drift test that the CoM is not on its way
//! elsewhere. Older adults sway more than the paper's 3 mm allow.
//!
//! Beyond the paper, a window that passes those tests is refused where its CoP is not its CoM
//! (issue 13): the CoM accelerating (the inverted pendulum: CoP = CoM − (z/g)·a, so
//! |a_xy|·z/g is the CoP–CoM offset the motion implies, with the CoM of a generic adult's
//! literature model and a from a quadratic fit over the window) by more than
//! `com_offset_max_mm`, or the total load still changing (stepping on, a foot still being
//! loaded) by more than `load_trend_max_kg` over the window. Such a window counts like sway:
//! not part of a posture, bridged for at most one window.

use nalgebra::Vector3;

use crate::analysis::Tick;
use crate::body::{BodyPose, Limb};

/// Thresholds of the static-posture detector; all are settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PostureSettings {
    /// Window length, seconds (1 s in the paper).
    pub window_s: f64,
    /// CoP standard deviation limit per axis, mm (strict).
    pub cop_std_max_mm: f64,
    /// Segment angle standard deviation limit, degrees (strict).
    pub angle_std_max_deg: f64,
    /// Postures with a lower mean total load are discarded (nobody, or half, on the board).
    pub min_load_kg: f64,
    /// A window whose CoM acceleration implies a larger CoP–CoM offset is refused, mm; 0
    /// switches the test off.
    pub com_offset_max_mm: f64,
    /// A window whose total load changes by more than this (its linear trend over the window)
    /// is refused, kg; 0 switches the test off.
    pub load_trend_max_kg: f64,
    /// Sway kept (issue 13): a window whose CoP std reaches `cop_std_max_mm` on an axis is
    /// still static when its CoP std is strictly below this on each axis and its CoP does not
    /// drift (`cop_drift_max_mm`), mm; 0 keeps the paper's test alone.
    pub sway_cop_std_max_mm: f64,
    /// The CoP's change over a swaying window (its linear trend, per axis) must be strictly
    /// below this for the window to be kept as sway, mm. Only windows the paper's CoP test
    /// refuses are tested.
    pub cop_drift_max_mm: f64,
}

impl Default for PostureSettings {
    fn default() -> Self {
        PostureSettings {
            window_s: 1.0,
            cop_std_max_mm: 3.0,
            angle_std_max_deg: 5.0,
            min_load_kg: 10.0,
            com_offset_max_mm: DEFAULT_COM_OFFSET_MAX_MM,
            load_trend_max_kg: DEFAULT_LOAD_TREND_MAX_KG,
            sway_cop_std_max_mm: DEFAULT_SWAY_COP_STD_MAX_MM,
            cop_drift_max_mm: DEFAULT_COP_DRIFT_MAX_MM,
        }
    }
}

/// The default of `com_offset_max_mm`: off. The CoP std test (3 mm) already bounds what a
/// window's acceleration can imply to about 8 mm, and below that the 15 Hz Kinect-like joints'
/// noise refuses 10–25 % of still windows (docs/accuracy.md, "Windows where the CoP is not
/// the CoM", measured on the tuning subjects): on the simulator the test gained nothing.
pub const DEFAULT_COM_OFFSET_MAX_MM: f64 = 0.0;
/// The default of `load_trend_max_kg`.
pub const DEFAULT_LOAD_TREND_MAX_KG: f64 = 1.0;
/// The default of `sway_cop_std_max_mm` (docs/accuracy.md, "Sway kept").
pub const DEFAULT_SWAY_COP_STD_MAX_MM: f64 = 8.0;
/// The default of `cop_drift_max_mm` (docs/accuracy.md, "Sway kept").
pub const DEFAULT_COP_DRIFT_MAX_MM: f64 = 12.0;

/// Standard gravity, m/s².
const G_MPS2: f64 = 9.80665;

/// The per-side SESC of Winter's table for a generic 1.75 m adult (segment lengths as
/// fractions of the height, Winter 2009, fig. 4.1): the CoM whose acceleration the window test
/// measures. Only its motion matters, which a subject's own parameters change by a few %.
fn generic_com_parameters() -> &'static [f64; 11] {
    static PARAMETERS: std::sync::OnceLock<[f64; 11]> = std::sync::OnceLock::new();
    PARAMETERS.get_or_init(|| {
        let h = 1.75;
        let (upper_arm, forearm, thigh, shank) = (0.186 * h, 0.146 * h, 0.245 * h, 0.246 * h);
        let (trunk, shoulder_half, hip_half) = (0.288 * h, 0.259 * h / 2.0, 0.191 * h / 2.0);
        let body = crate::literature::BodyMeasurements {
            limb_lengths_m: [
                upper_arm, upper_arm, forearm, forearm, thigh, thigh, shank, shank,
            ],
            shoulder_centre_in_torso_m: [0.0, 0.0, trunk],
            shoulders_in_torso_m: [[-shoulder_half, 0.0, trunk], [shoulder_half, 0.0, trunk]],
            hips_in_torso_m: [[-hip_half, 0.0, 0.0], [hip_half, 0.0, 0.0]],
            frames: 0,
        };
        crate::literature::literature_parameters(crate::model::Table::Winter, &body, Some(h))
            .unwrap_or([0.0; 11])
    })
}

/// The generic adult's CoM at this pose, board frame, m (the per-side SESC written out: no
/// allocation, it runs on every tick).
fn generic_com_m(pose: &BodyPose) -> Vector3<f64> {
    let r = generic_com_parameters();
    let mut c = pose.hip_centre_m + pose.torso_frame * Vector3::new(r[0], r[1], r[2]);
    for l in Limb::ALL {
        c += pose.direction(l) * r[3 + l.index()];
    }
    c
}

/// Why a window that is otherwise still was refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WindowRefusal {
    /// The CoM accelerates: the CoP–CoM offset its acceleration implies, mm.
    ComAccelerating { offset_mm: f64 },
    /// The total load still changes: its change over the window, kg.
    LoadSettling { change_kg: f64 },
}

impl std::fmt::Display for WindowRefusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            WindowRefusal::ComAccelerating { offset_mm } => write!(
                f,
                "CoM accelerating, implied CoP–CoM offset {offset_mm:.1} mm"
            ),
            WindowRefusal::LoadSettling { change_kg } => {
                write!(f, "load still settling, {change_kg:+.2} kg over the window")
            }
        }
    }
}

/// How many otherwise still windows were refused, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RefusedWindows {
    pub com_accelerating: usize,
    pub load_settling: usize,
}

/// One static posture: its time span and its means.
#[derive(Debug, Clone, PartialEq)]
pub struct StaticPosture {
    /// 0-based, in time order, among the kept postures.
    pub index: usize,
    /// Time of the first and last tick, seconds.
    pub t_start: f64,
    pub t_end: f64,
    /// Number of 15 Hz ticks.
    pub ticks: usize,
    pub mean_cop_mm: [f64; 2],
    pub mean_load_kg: f64,
    /// Elementwise mean of the ticks' poses (the SESC is linear in it).
    pub mean_pose: BodyPose,
}

/// The postures of a series, and how many were discarded as unloaded.
#[derive(Debug, Clone, Default)]
pub struct PostureDetection {
    pub postures: Vec<StaticPosture>,
    pub discarded_unloaded: usize,
    /// Windows refused because the CoP was not the CoM (the postures are what is left).
    pub refused_windows: RefusedWindows,
}

fn population_std(values: impl Iterator<Item = f64> + Clone) -> f64 {
    let n = values.clone().count() as f64;
    let mean = values.clone().sum::<f64>() / n;
    (values.map(|v| (v - mean) * (v - mean)).sum::<f64>() / n).sqrt()
}

fn directions(pose: &BodyPose) -> [Vector3<f64>; 10] {
    let mut d = [Vector3::zeros(); 10];
    d[0] = pose.torso_frame.column(0).into_owned();
    d[1] = pose.torso_frame.column(2).into_owned();
    for l in Limb::ALL {
        d[2 + l.index()] = pose.direction(l);
    }
    d
}

/// Number of ticks in a window at this rate.
pub fn window_ticks(settings: &PostureSettings, rate_hz: f64) -> usize {
    ((settings.window_s * rate_hz).round() as usize).max(2)
}

/// What one window shows.
// One value per window on the stack: boxing the large variant would allocate per tick.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
enum WindowState {
    /// A tick lacks the CoP, the load or the pose: the window says nothing about motion.
    Incomplete,
    /// Complete, and a segment moved.
    Moving,
    /// Complete, every segment still, but the CoP moved: sway, or a change of posture too
    /// small to see in the segments.
    Swaying,
    /// Complete and still: the mean direction of each segment.
    Static([Vector3<f64>; 10]),
    /// Complete and still, but its CoP is not its CoM: treated like sway.
    Refused(WindowRefusal),
}

/// What the detector keeps of a tick: nothing of an incomplete one (no CoP, load or pose), of a
/// complete one its time, CoP, load and pose (a third of a [`Tick`], which also holds the joints).
#[derive(Debug, Clone, Copy)]
struct Complete {
    t: f64,
    cop_mm: [f64; 2],
    load_kg: f64,
    pose: BodyPose,
    /// The pose's 10 segment directions ([`directions`]), computed once per tick, not once per
    /// window it is in.
    dirs: [Vector3<f64>; 10],
    /// The generic adult's CoM, m (computed once per tick, not once per window), only when the
    /// CoM-acceleration test is on.
    com_m: Option<Vector3<f64>>,
}

impl Complete {
    /// What fills the detector's ring before ticks do (never part of a window).
    const PLACEHOLDER: Complete = Complete {
        t: f64::NAN,
        cop_mm: [f64::NAN; 2],
        load_kg: f64::NAN,
        pose: BodyPose {
            hip_centre_m: Vector3::new(f64::NAN, f64::NAN, f64::NAN),
            torso_frame: nalgebra::Matrix3::new(
                f64::NAN,
                f64::NAN,
                f64::NAN,
                f64::NAN,
                f64::NAN,
                f64::NAN,
                f64::NAN,
                f64::NAN,
                f64::NAN,
            ),
            limb_directions: [Vector3::new(f64::NAN, f64::NAN, f64::NAN); 8],
            inferred_direction_sd: [0.0; 8],
        },
        dirs: [Vector3::new(f64::NAN, f64::NAN, f64::NAN); 10],
        com_m: None,
    };

    fn of(tick: &Tick, settings: &PostureSettings) -> Option<Complete> {
        match (tick.cop_mm, tick.load_kg, &tick.pose) {
            // a calibration posture is made of measured skeletons only: an inferred forearm
            // (a hand absent) would hand the identification a guessed direction
            (Some(cop_mm), Some(load_kg), Some(pose)) if !pose.is_inferred() => Some(Complete {
                t: tick.t,
                cop_mm,
                load_kg,
                pose: *pose,
                dirs: directions(pose),
                com_m: (settings.com_offset_max_mm > 0.0).then(|| generic_com_m(pose)),
            }),
            _ => None,
        }
    }
}

/// The buffers [`window_state`] fills for each window, kept by the detector so that a window
/// allocates nothing.
#[derive(Debug, Default)]
struct WindowScratch {
    angles: Vec<f64>,
    coms: Vec<Vector3<f64>>,
    loads: Vec<f64>,
}

/// The angle limit and what decides most comparisons with it without an `acos`.
#[derive(Debug, Clone, Copy)]
struct AngleLimits {
    /// The settings' `angle_std_max_deg`.
    limit_deg: f64,
    /// [`certainly_still_cos`] of the limit (`+∞`: every angle's `acos` is taken).
    still_cos: f64,
    /// A cosine between two directions above which their angle is certainly below the limit,
    /// and one below which it is certainly at least the limit (`+∞` and `−∞`: the `acos`
    /// decides every comparison).
    below_cos: f64,
    at_least_cos: f64,
}

impl AngleLimits {
    /// With the shortcuts: the same decisions as [`AngleLimits::exact`].
    fn new(limit_deg: f64) -> AngleLimits {
        // A millionth of the limit either side: far above the rounding of the cosine, of
        // `acos` and of the degrees (~1e-16 relative), and still a band of cosines ~1e-8 wide
        // at 5°, so nearly every comparison is decided without an `acos`. Outside these limits
        // that band would be near the cosine's own rounding.
        let (below_cos, at_least_cos) = if (0.01..=170.0).contains(&limit_deg) {
            (
                (limit_deg * (1.0 - 1e-6)).to_radians().cos(),
                (limit_deg * (1.0 + 1e-6)).to_radians().cos(),
            )
        } else {
            (f64::INFINITY, f64::NEG_INFINITY)
        };
        AngleLimits {
            limit_deg,
            still_cos: certainly_still_cos(limit_deg),
            below_cos,
            at_least_cos,
        }
    }

    /// Every comparison by the `acos` of each angle: the definition, for the tests.
    #[cfg(test)]
    fn exact(limit_deg: f64) -> AngleLimits {
        AngleLimits {
            limit_deg,
            still_cos: f64::INFINITY,
            below_cos: f64::INFINITY,
            at_least_cos: f64::NEG_INFINITY,
        }
    }

    /// `angle_deg(a, b) >= limit_deg`, with the `acos` only where the cosine is within a
    /// millionth of the limit.
    fn at_least(&self, a: &Vector3<f64>, b: &Vector3<f64>) -> bool {
        let n = a.norm() * b.norm();
        if n < 1e-12 {
            return 0.0 >= self.limit_deg;
        }
        let c = (a.dot(b) / n).clamp(-1.0, 1.0);
        if c > self.below_cos {
            false
        } else if c < self.at_least_cos {
            true
        } else {
            c.acos().to_degrees() >= self.limit_deg
        }
    }
}

/// What a complete window shows, given the sums of each segment's direction over its first and
/// last `window.len() / 2` ticks (a fold from zero in tick order, as `Iterator::sum` does: the
/// detector computes each once, for the two windows it is a half of). With
/// [`AngleLimits::new`] or [`AngleLimits::exact`], the same state.
fn window_state(
    window: &[Complete],
    first_half: &[Vector3<f64>; 10],
    second_half: &[Vector3<f64>; 10],
    settings: &PostureSettings,
    limits: &AngleLimits,
    rate_hz: f64,
    scratch: &mut WindowScratch,
) -> WindowState {
    // A segment that fails any test makes the window Moving, whichever segment and test it
    // is, and the tests change nothing: so the cheap one goes first, for every segment. The
    // std of unsigned angles from the mean misses a steady sweep through the mean (a 26° sweep
    // has a std below 5°): the halves of a still window point the same way.
    for (first, second) in first_half.iter().zip(second_half) {
        if limits.at_least(first, second) {
            return WindowState::Moving;
        }
    }
    let half = window.len() / 2;
    let mut means = [Vector3::zeros(); 10];
    let angles = &mut scratch.angles;
    for (seg, mean_out) in means.iter_mut().enumerate() {
        // The whole window's sum: the first half's, continued in the same order.
        let sum = window[half..]
            .iter()
            .fold(first_half[seg], |acc, c| acc + c.dirs[seg]);
        let Some(mean) = sum.try_normalize(1e-12) else {
            return WindowState::Moving;
        };
        // Every angle within 2·limit of the mean bounds their std below the limit (the std of
        // values in [0, m] is at most m / 2): the check is passed without the acos of each.
        let certainly_still = window
            .iter()
            .all(|c| c.dirs[seg].dot(&mean) >= limits.still_cos);
        if !certainly_still {
            // Each angle computed once (`population_std` goes over its values three times).
            angles.clear();
            angles.extend(
                window
                    .iter()
                    .map(|c| c.dirs[seg].dot(&mean).clamp(-1.0, 1.0).acos().to_degrees()),
            );
            if population_std(angles.iter().copied()) >= settings.angle_std_max_deg {
                return WindowState::Moving;
            }
        }
        *mean_out = mean;
    }
    let cop_std = |axis: usize| population_std(window.iter().map(|c| c.cop_mm[axis]));
    let stds = [cop_std(0), cop_std(1)];
    if stds.iter().any(|&s| s >= settings.cop_std_max_mm)
        && !swaying_in_place(window, &stds, settings)
    {
        return WindowState::Swaying;
    }
    let WindowScratch { coms, loads, .. } = scratch;
    coms.clear();
    coms.extend(window.iter().filter_map(|c| c.com_m));
    loads.clear();
    loads.extend(window.iter().map(|c| c.load_kg));
    if let Some(refusal) = unsettled(coms, loads, settings, rate_hz) {
        return WindowState::Refused(refusal);
    }
    WindowState::Static(means)
}

/// Whether a still window whose CoP the paper's test refuses sways about a fixed posture: its
/// CoP std below `sway_cop_std_max_mm` and its CoP's linear trend over the window below
/// `cop_drift_max_mm`, on each axis. The posture's value is its mean CoP, which sway about a
/// fixed CoM leaves unbiased (the inverted pendulum's CoP − CoM is −(z/g)·a, whose mean over a
/// span is (z/g)·Δv/T); a CoM on its way somewhere drifts.
fn swaying_in_place(window: &[Complete], stds: &[f64; 2], settings: &PostureSettings) -> bool {
    // A std is never negative: a limit of 0 (or NaN) keeps no window.
    if !stds.iter().all(|&s| s < settings.sway_cop_std_max_mm) {
        return false;
    }
    let n = window.len();
    let mid = (n - 1) as f64 / 2.0;
    let ss: f64 = (0..n).map(|i| (i as f64 - mid).powi(2)).sum();
    (0..2).all(|axis| {
        let slope = window
            .iter()
            .enumerate()
            .map(|(i, c)| (i as f64 - mid) * c.cop_mm[axis])
            .sum::<f64>()
            / ss;
        (slope * (n - 1) as f64).abs() < settings.cop_drift_max_mm
    })
}

/// Each segment's direction summed over `ticks` (from zero, in order).
fn direction_sums(ticks: &[Complete]) -> [Vector3<f64>; 10] {
    std::array::from_fn(|seg| ticks.iter().map(|c| c.dirs[seg]).sum())
}

/// A cosine above which an angle (`acos` of it, in degrees) is certainly below `2·limit` with a
/// margin of a thousandth for the rounding of `acos` and of the std; `+∞` (no angle is taken
/// as certainly small) when that bound is not below 180° or the limit is not positive.
fn certainly_still_cos(angle_std_max_deg: f64) -> f64 {
    let bound_deg = 2.0 * angle_std_max_deg * (1.0 - 1e-3);
    if bound_deg > 0.0 && bound_deg < 180.0 {
        bound_deg.to_radians().cos()
    } else {
        f64::INFINITY
    }
}

/// Whether the CoP of a still window is not its CoM: the CoM accelerating or the load still
/// changing (see the module's note).
fn unsettled(
    coms: &[Vector3<f64>],
    loads: &[f64],
    settings: &PostureSettings,
    rate_hz: f64,
) -> Option<WindowRefusal> {
    // `coms` is empty when the CoM test is off; `loads` has every tick of the window.
    let n = loads.len();
    if n < 3 {
        return None;
    }
    // Orthogonal polynomials on the window's uniform grid, s centred: the quadratic
    // coefficient is Σ q_i·x_i / Σ q_i² with q = s² − mean(s²), the slope Σ s_i·x_i / Σ s_i².
    let mid = (n - 1) as f64 / 2.0;
    let s = |i: usize| i as f64 - mid;
    let mean_s2 = (0..n).map(|i| s(i) * s(i)).sum::<f64>() / n as f64;
    let q = |i: usize| s(i) * s(i) - mean_s2;
    if settings.com_offset_max_mm > 0.0 {
        let qq: f64 = (0..n).map(|i| q(i) * q(i)).sum();
        let c2 = coms
            .iter()
            .enumerate()
            .fold(Vector3::zeros(), |acc, (i, c)| acc + c * q(i))
            / qq;
        // x(t) = … + c2·(t·rate)²: a = 2·c2·rate²
        let a = c2 * (2.0 * rate_hz * rate_hz);
        let height_m = coms.iter().map(|c| c.z).sum::<f64>() / n as f64;
        let offset_mm = a.x.hypot(a.y) * height_m.max(0.0) / G_MPS2 * 1000.0;
        if offset_mm > settings.com_offset_max_mm {
            return Some(WindowRefusal::ComAccelerating { offset_mm });
        }
    }
    if settings.load_trend_max_kg > 0.0 {
        let ss: f64 = (0..n).map(|i| s(i) * s(i)).sum();
        let slope_per_tick = loads.iter().enumerate().map(|(i, l)| s(i) * l).sum::<f64>() / ss;
        let change_kg = slope_per_tick * (n - 1) as f64;
        if change_kg.abs() > settings.load_trend_max_kg {
            return Some(WindowRefusal::LoadSettling { change_kg });
        }
    }
    None
}

/// The angle between two directions of any length, degrees (0 if one is zero): the definition
/// [`AngleLimits::at_least`] decides against.
#[cfg(test)]
fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let n = a.norm() * b.norm();
    if n < 1e-12 {
        return 0.0;
    }
    (a.dot(b) / n).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Whether every segment's direction agrees within the limit.
fn directions_agree(a: &[Vector3<f64>; 10], b: &[Vector3<f64>; 10], limits: &AngleLimits) -> bool {
    a.iter().zip(b).all(|(x, y)| !limits.at_least(x, y))
}

/// A posture being grown from overlapping static windows: tick indices `[start, end)`, the
/// ticks up to `end` already summed.
struct OpenPosture {
    end: u64,
    t_start: f64,
    t_end: f64,
    ticks: usize,
    cop_sum: [f64; 2],
    load_sum: f64,
    pose_sum: BodyPose,
}

impl OpenPosture {
    /// The posture's mean direction of each segment so far.
    fn mean_directions(&self) -> [Vector3<f64>; 10] {
        directions(&self.pose_sum)
    }

    fn add(&mut self, tick: &Complete) {
        let (c, l, p) = (tick.cop_mm, tick.load_kg, &tick.pose);
        self.ticks += 1;
        self.t_end = tick.t;
        self.cop_sum[0] += c[0];
        self.cop_sum[1] += c[1];
        self.load_sum += l;
        self.pose_sum.hip_centre_m += p.hip_centre_m;
        self.pose_sum.torso_frame += p.torso_frame;
        for (a, d) in self
            .pose_sum
            .limb_directions
            .iter_mut()
            .zip(p.limb_directions.iter())
        {
            *a += d;
        }
    }
}

/// The static-posture detector as a stream: push the 15 Hz ticks one by one (live or offline,
/// the same code), get each posture once no later window can extend it.
pub struct StaticPostureDetector {
    settings: PostureSettings,
    rate_hz: f64,
    w: usize,
    /// The last `w` complete ticks, as much of each as a window needs: tick `i` is written at
    /// `i % w` and `i % w + w`, so that the window ending at tick `i` is always the one slice
    /// `ring[i % w + 1..][..w]`.
    ring: Vec<Complete>,
    /// Ticks pushed since the start or since a jump in k, up to `w`.
    filled: usize,
    /// The index after the newest incomplete tick: a window starting before it is incomplete.
    complete_from: u64,
    /// [`direction_sums`] of the `w / 2` ticks from tick `i`, at `i % (w + 1)`: the first half
    /// of the window from `i` and the second half of the window from `i + w / 2 − w`, each
    /// summed once.
    half_sums: Vec<[Vector3<f64>; 10]>,
    scratch: WindowScratch,
    /// The angle limit's shortcuts.
    limits: AngleLimits,
    /// Index the next pushed tick gets.
    next_index: u64,
    last_k: Option<i64>,
    open: Option<OpenPosture>,
    /// The end of the last posture (tick index): no window before it starts a new one.
    claimed_end: u64,
    emitted: usize,
    discarded_unloaded: usize,
    refused: RefusedWindows,
    /// Whether the previous window was refused (a run of refusals is logged once).
    refusing: bool,
}

impl StaticPostureDetector {
    pub fn new(settings: &PostureSettings, rate_hz: f64) -> StaticPostureDetector {
        let w = window_ticks(settings, rate_hz);
        StaticPostureDetector {
            settings: settings.clone(),
            rate_hz,
            w,
            ring: vec![Complete::PLACEHOLDER; 2 * w],
            filled: 0,
            complete_from: 0,
            half_sums: vec![[Vector3::zeros(); 10]; w + 1],
            scratch: WindowScratch::default(),
            limits: AngleLimits::new(settings.angle_std_max_deg),
            next_index: 0,
            last_k: None,
            open: None,
            claimed_end: 0,
            emitted: 0,
            discarded_unloaded: 0,
            refused: RefusedWindows::default(),
            refusing: false,
        }
    }

    /// Postures discarded so far because the board was unloaded.
    pub fn discarded_unloaded(&self) -> usize {
        self.discarded_unloaded
    }

    /// Otherwise still windows refused so far because their CoP was not their CoM.
    pub fn refused_windows(&self) -> RefusedWindows {
        self.refused
    }

    /// Whether the newest tick lies in a posture being grown.
    pub fn holding_still(&self) -> bool {
        self.open.as_ref().is_some_and(|o| o.end == self.next_index)
    }

    /// Feeds the next tick; returns the posture that this tick closed, if any. A tick that does
    /// not follow the previous one (k jumps) starts afresh.
    pub fn push(&mut self, tick: &Tick) -> Option<StaticPosture> {
        let mut closed = None;
        if self.last_k.is_some_and(|k| tick.k != k + 1) {
            closed = self.finish();
            self.filled = 0;
        }
        self.last_k = Some(tick.k);
        let index = self.next_index;
        self.next_index += 1;
        let w = self.w;
        let at = (index % w as u64) as usize;
        match Complete::of(tick, &self.settings) {
            Some(c) => {
                self.ring[at] = c;
                self.ring[at + w] = c;
            }
            None => self.complete_from = index + 1,
        }
        self.filled = (self.filled + 1).min(w);
        // The newest `half` ticks' sums, when they are all complete and after any jump.
        let half = w / 2;
        if self.filled >= half && index + 1 >= self.complete_from + half as u64 {
            let newest = &self.ring[at + w + 1 - half..=at + w];
            self.half_sums[((index + 1 - half as u64) % (w as u64 + 1)) as usize] =
                direction_sums(newest);
        }
        if self.filled < w {
            return closed;
        }
        let start = index + 1 - w as u64;
        let window = &self.ring[at + 1..=at + w];
        let state = if start < self.complete_from {
            WindowState::Incomplete
        } else {
            let sums = |i: u64| &self.half_sums[(i % (w as u64 + 1)) as usize];
            window_state(
                window,
                sums(start),
                sums(start + (w - half) as u64),
                &self.settings,
                &self.limits,
                self.rate_hz,
                &mut self.scratch,
            )
        };
        match &state {
            WindowState::Refused(why) => {
                match why {
                    WindowRefusal::ComAccelerating { .. } => self.refused.com_accelerating += 1,
                    WindowRefusal::LoadSettling { .. } => self.refused.load_settling += 1,
                }
                if !self.refusing {
                    let t = window[0].t;
                    tracing::debug!("posture window at t={t:.2} s refused: {why}");
                }
                self.refusing = true;
            }
            _ => self.refusing = false,
        }
        if let Some(open) = &self.open {
            let ends_it = match &state {
                // a complete window after the posture that moved: the subject left it
                WindowState::Moving => start >= open.end,
                // missing data or sway with the segments still: bridged for at most one
                // window
                WindowState::Incomplete | WindowState::Swaying | WindowState::Refused(_) => {
                    start >= open.end + self.w as u64
                }
                // still again, but elsewhere: a new posture
                WindowState::Static(means) => {
                    !directions_agree(means, &open.mean_directions(), &self.limits)
                }
            };
            if ends_it {
                self.claimed_end = open.end;
                closed = closed.or(self.close());
            }
        }
        // A window sharing ticks with the posture just closed cannot start the next one: those
        // ticks are the end of the last posture or the start of a movement, not a new posture.
        let claimed = self.open.is_none() && start < self.claimed_end;
        let window = &self.ring[at + 1..=at + w];
        if let (WindowState::Static(_), false) = (&state, claimed) {
            let end = start + self.w as u64;
            match self.open.as_mut() {
                // overlapping the open posture, or just after a bridged gap: extend it by the
                // window's new ticks
                Some(open) => {
                    for i in open.end.max(start)..end {
                        open.add(&window[(i - start) as usize]);
                    }
                    open.end = end;
                }
                None => {
                    // every tick of a static window is complete
                    let t_start = window[0].t;
                    let zero = BodyPose {
                        hip_centre_m: nalgebra::Vector3::zeros(),
                        torso_frame: nalgebra::Matrix3::zeros(),
                        limb_directions: [nalgebra::Vector3::zeros(); 8],
                        inferred_direction_sd: [0.0; 8],
                    };
                    let mut open = OpenPosture {
                        end,
                        t_start,
                        t_end: t_start,
                        ticks: 0,
                        cop_sum: [0.0; 2],
                        load_sum: 0.0,
                        pose_sum: zero,
                    };
                    for t in window {
                        open.add(t);
                    }
                    self.open = Some(open);
                }
            }
        }
        closed
    }

    /// Closes the posture still open (end of the stream).
    pub fn finish(&mut self) -> Option<StaticPosture> {
        self.close()
    }

    fn close(&mut self) -> Option<StaticPosture> {
        let open = self.open.take()?;
        let n = open.ticks as f64;
        let load = open.load_sum / n;
        if load < self.settings.min_load_kg {
            self.discarded_unloaded += 1;
            return None;
        }
        let k = 1.0 / n;
        let mut mean_pose = open.pose_sum;
        mean_pose.hip_centre_m *= k;
        mean_pose.torso_frame *= k;
        for d in mean_pose.limb_directions.iter_mut() {
            *d *= k;
        }
        let posture = StaticPosture {
            index: self.emitted,
            t_start: open.t_start,
            t_end: open.t_end,
            ticks: open.ticks,
            mean_cop_mm: [open.cop_sum[0] * k, open.cop_sum[1] * k],
            mean_load_kg: load,
            mean_pose,
        };
        self.emitted += 1;
        Some(posture)
    }
}

/// Finds the static postures of a series of consecutive ticks (the streaming detector run over
/// the whole series).
pub fn find_static_postures(
    ticks: &[Tick],
    rate_hz: f64,
    settings: &PostureSettings,
) -> PostureDetection {
    let mut detector = StaticPostureDetector::new(settings, rate_hz);
    let mut postures: Vec<StaticPosture> = ticks.iter().filter_map(|t| detector.push(t)).collect();
    postures.extend(detector.finish());
    PostureDetection {
        postures,
        discarded_unloaded: detector.discarded_unloaded(),
        refused_windows: detector.refused_windows(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::JointPositions;
    use crate::recording::JOINT_COUNT;
    use rand::{Rng, SeedableRng};

    fn pose(angle: f64) -> BodyPose {
        let mut d = [Vector3::new(0.0, 0.0, -1.0); 8];
        d[0] = Vector3::new(angle.sin(), 0.0, -angle.cos());
        BodyPose {
            hip_centre_m: Vector3::new(0.0, 0.0, 0.9),
            torso_frame: nalgebra::Matrix3::identity(),
            limb_directions: d,
            inferred_direction_sd: [0.0; 8],
        }
    }

    /// Holds with jumps between them, some invalid ticks, one unloaded stretch.
    fn series(seed: u64) -> Vec<Tick> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut cop = [0.0, 0.0];
        let mut angle = 0.0;
        (0..900)
            .map(|k| {
                if rng.random_bool(0.03) {
                    cop = [rng.random_range(-50.0..50.0), rng.random_range(-50.0..50.0)];
                    angle = rng.random_range(-1.0..1.0);
                }
                let noise = rng.random_range(0.0..4.0);
                let valid = !rng.random_bool(0.01);
                let load = if (400..470).contains(&k) { 3.0 } else { 70.0 };
                Tick {
                    k,
                    t: k as f64 / 15.0,
                    load_kg: Some(load),
                    cop_mm: valid.then_some([cop[0] + rng.random_range(-noise..noise), cop[1]]),
                    joints: [None; JOINT_COUNT] as JointPositions,
                    pose: Some(pose(angle + rng.random_range(-0.02..0.02))),
                }
            })
            .collect()
    }

    /// A window's state from its ticks alone (the halves summed here).
    fn state_of(
        window: &[Option<Complete>],
        s: &PostureSettings,
        limits: &AngleLimits,
    ) -> WindowState {
        let Some(ticks) = window.iter().copied().collect::<Option<Vec<Complete>>>() else {
            return WindowState::Incomplete;
        };
        let half = ticks.len() / 2;
        window_state(
            &ticks,
            &direction_sums(&ticks[..half]),
            &direction_sums(&ticks[ticks.len() - half..]),
            s,
            limits,
            15.0,
            &mut WindowScratch::default(),
        )
    }

    /// The definition, literally: every window evaluated, then overlapping (or gap-bridged)
    /// static windows that agree united.
    /// (t_start, t_end, ticks, mean CoP) of each posture.
    type Span = (f64, f64, usize, [f64; 2]);

    fn naive(ticks: &[Tick], s: &PostureSettings) -> (Vec<Span>, usize) {
        let w = window_ticks(s, 15.0);
        let states: Vec<WindowState> = (0..=ticks.len() - w)
            .map(|i| {
                let window: Vec<Option<Complete>> =
                    ticks[i..i + w].iter().map(|t| Complete::of(t, s)).collect();
                state_of(&window, s, &AngleLimits::exact(s.angle_std_max_deg))
            })
            .collect();
        let mean_directions = |members: &[usize]| -> [Vector3<f64>; 10] {
            let mut sum = [Vector3::zeros(); 10];
            for &k in members {
                for (a, d) in sum
                    .iter_mut()
                    .zip(directions(ticks[k].pose.as_ref().unwrap()))
                {
                    *a += d;
                }
            }
            sum
        };
        // Each posture: its tick indices (in order) and the end of its last window.
        let mut spans: Vec<Vec<usize>> = Vec::new();
        let mut open: Option<(Vec<usize>, usize)> = None;
        let mut claimed_end = 0;
        for (i, state) in states.iter().enumerate() {
            if let Some((members, end)) = &open {
                let ends_it = match state {
                    WindowState::Moving => i >= *end,
                    WindowState::Incomplete | WindowState::Swaying | WindowState::Refused(_) => {
                        i >= *end + w
                    }
                    WindowState::Static(m) => !directions_agree(
                        m,
                        &mean_directions(members),
                        &AngleLimits::exact(s.angle_std_max_deg),
                    ),
                };
                if ends_it {
                    claimed_end = *end;
                    spans.push(open.take().unwrap().0);
                }
            }
            if let WindowState::Static(_) = state {
                match open.as_mut() {
                    Some((members, end)) => {
                        members.extend((*end).max(i)..i + w);
                        *end = i + w;
                    }
                    None if i >= claimed_end => open = Some(((i..i + w).collect(), i + w)),
                    None => {}
                }
            }
        }
        spans.extend(open.map(|o| o.0));
        let mut out = Vec::new();
        let mut discarded = 0;
        for members in spans {
            let span: Vec<&Tick> = members.iter().map(|&k| &ticks[k]).collect();
            let n = span.len() as f64;
            let load: f64 = span.iter().map(|t| t.load_kg.unwrap()).sum::<f64>() / n;
            if load < s.min_load_kg {
                discarded += 1;
                continue;
            }
            let cx: f64 = span.iter().map(|t| t.cop_mm.unwrap()[0]).sum::<f64>() / n;
            let cy: f64 = span.iter().map(|t| t.cop_mm.unwrap()[1]).sum::<f64>() / n;
            out.push((span[0].t, span[span.len() - 1].t, span.len(), [cx, cy]));
        }
        (out, discarded)
    }

    #[test]
    fn streaming_detector_equals_the_definition() {
        let settings = PostureSettings::default();
        for seed in 0..20 {
            let ticks = series(seed);
            let (want, discarded) = naive(&ticks, &settings);
            let got = find_static_postures(&ticks, 15.0, &settings);
            assert_eq!(got.discarded_unloaded, discarded, "seed {seed}");
            assert_eq!(got.postures.len(), want.len(), "seed {seed}");
            assert!(!want.is_empty());
            for (g, w) in got.postures.iter().zip(&want) {
                assert_eq!(
                    (g.t_start, g.t_end, g.ticks),
                    (w.0, w.1, w.2),
                    "seed {seed}"
                );
                assert!(
                    (g.mean_cop_mm[0] - w.3[0]).abs() < 1e-9
                        && (g.mean_cop_mm[1] - w.3[1]).abs() < 1e-9
                );
            }
        }
    }

    /// Passing the angle check without the `acos` of each angle (every angle certainly within
    /// twice the limit) gives the state the full check gives, bit for bit, on windows whose
    /// angles spread from well inside to well outside the limit.
    #[test]
    fn the_certainly_still_shortcut_gives_the_full_checks_state() {
        let settings = PostureSettings::default();
        let still_cos = certainly_still_cos(settings.angle_std_max_deg);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        let (mut shortcut, mut full_check, mut moving, mut static_) = (0, 0, 0, 0);
        for _ in 0..3000 {
            // A spread of up to ±0.35 rad (±20°) about a random lean of one limb.
            let lean = rng.random_range(-1.0..1.0);
            let spread = rng.random_range(0.0..0.35);
            let window: Vec<Option<Complete>> = (0..15)
                .map(|k| {
                    Complete::of(
                        &Tick {
                            k,
                            t: k as f64 / 15.0,
                            load_kg: Some(70.0),
                            cop_mm: Some([0.0, 0.0]),
                            joints: [None; JOINT_COUNT] as JointPositions,
                            pose: Some(pose(lean + rng.random_range(-spread..=spread))),
                        },
                        &settings,
                    )
                })
                .collect();
            let got = state_of(
                &window,
                &settings,
                &AngleLimits::new(settings.angle_std_max_deg),
            );
            let want = state_of(
                &window,
                &settings,
                &AngleLimits::exact(settings.angle_std_max_deg),
            );
            assert_eq!(got, want, "lean {lean}, spread {spread}");
            let dirs: Vec<Vector3<f64>> = window
                .iter()
                .map(|c| c.as_ref().unwrap().pose.limb_directions[0])
                .collect();
            let mean = dirs.iter().sum::<Vector3<f64>>().normalize();
            if dirs.iter().all(|d| d.dot(&mean) >= still_cos) {
                shortcut += 1;
            } else {
                full_check += 1;
            }
            match want {
                WindowState::Moving => moving += 1,
                WindowState::Static(_) => static_ += 1,
                _ => {}
            }
        }
        // Both ways were taken, and both outcomes seen.
        assert!(
            shortcut > 100 && full_check > 100,
            "{shortcut} {full_check}"
        );
        assert!(moving > 100 && static_ > 100, "{moving} {static_}");
    }
    /// [`AngleLimits::at_least`] decides as `angle_deg(a, b) >= limit` does, on pairs of
    /// directions of any length at angles spread across the limit and within a millionth of
    /// it, for limits inside and outside the range of its shortcuts.
    #[test]
    fn the_angle_shortcuts_decide_as_the_acos() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let unit = |rng: &mut rand_chacha::ChaCha8Rng| {
            Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
            .normalize()
        };
        for limit_deg in [0.001, 0.5, 5.0, 30.0, 175.0] {
            let limits = AngleLimits::new(limit_deg);
            let (mut at_least, mut below) = (0, 0);
            for i in 0..20_000 {
                let a = unit(&mut rng);
                let u = a.cross(&unit(&mut rng)).normalize();
                let angle_deg_wanted = if i % 2 == 0 {
                    limit_deg * (1.0 + rng.random_range(-3e-6..3e-6))
                } else {
                    limit_deg * rng.random_range(0.0..2.0)
                };
                let theta = angle_deg_wanted.to_radians();
                let b = (a * theta.cos() + u * theta.sin()) * rng.random_range(0.1..3.0);
                let a = a * rng.random_range(0.1..3.0);
                let want = angle_deg(&a, &b) >= limit_deg;
                assert_eq!(
                    limits.at_least(&a, &b),
                    want,
                    "{limit_deg}° at {angle_deg_wanted}°"
                );
                if want {
                    at_least += 1;
                } else {
                    below += 1;
                }
            }
            assert!(at_least > 5_000 && below > 5_000, "{at_least} {below}");
        }
        // A zero direction has the angle 0.
        let zero = Vector3::zeros();
        assert!(!AngleLimits::new(5.0).at_least(&zero, &Vector3::x()));
        assert!(AngleLimits::new(0.0).at_least(&zero, &Vector3::x()));
    }

    #[test]
    fn a_jump_in_k_closes_the_posture() {
        let settings = PostureSettings::default();
        let mut ticks = series(1);
        for t in ticks.iter_mut() {
            t.cop_mm = Some([1.0, 2.0]);
            t.pose = Some(pose(0.1));
            t.load_kg = Some(70.0);
        }
        for t in ticks.iter_mut().skip(100) {
            t.k += 5;
        }
        let got = find_static_postures(&ticks[..200], 15.0, &settings);
        assert_eq!(got.postures.len(), 2);
        assert_eq!(got.postures[0].ticks, 100);
        assert_eq!(got.postures[1].ticks, 100);
    }

    /// `n` still ticks at this torso angle, every one valid.
    fn hold(k0: i64, n: i64, angle: f64) -> Vec<Tick> {
        (k0..k0 + n)
            .map(|k| Tick {
                k,
                t: k as f64 / 15.0,
                load_kg: Some(70.0),
                cop_mm: Some([1.0, 2.0]),
                joints: [None; JOINT_COUNT] as JointPositions,
                pose: Some(pose(angle)),
            })
            .collect()
    }

    #[test]
    fn a_transition_shorter_than_the_window_separates_two_postures() {
        // A steady 23° sweep in 1 s between two 3 s holds: every window along it has an angle
        // std below 5° (unsigned angles from the mean), yet these are two postures.
        let mut ticks = hold(0, 45, 0.2);
        ticks.extend(hold(45, 15, 0.0).into_iter().enumerate().map(|(i, mut t)| {
            t.pose = Some(pose(0.2 - 0.4 * (i + 1) as f64 / 16.0));
            t
        }));
        ticks.extend(hold(60, 45, -0.2));
        let got = find_static_postures(&ticks, 15.0, &PostureSettings::default());
        assert_eq!(
            got.postures.len(),
            2,
            "{:?}",
            got.postures
                .iter()
                .map(|p| (p.t_start, p.t_end))
                .collect::<Vec<_>>()
        );
        assert!(got.postures[0].t_end < got.postures[1].t_start);
    }

    /// A 3 s hold whose hip centre moves along board y by `y_m(t)` (a rigid shift: every
    /// segment still), with the CoP still (so that only the CoM test can see the motion), and
    /// the load `load_kg(t)`.
    fn shifted_hold(y_m: impl Fn(f64) -> f64, load_kg: impl Fn(f64) -> f64) -> Vec<Tick> {
        hold(0, 45, 0.1)
            .into_iter()
            .map(|mut t| {
                let mut p = t.pose.unwrap();
                p.hip_centre_m.y += y_m(t.t);
                t.pose = Some(p);
                t.cop_mm = Some([1.0, 2.0]);
                t.load_kg = Some(load_kg(t.t));
                t
            })
            .collect()
    }

    #[test]
    fn a_window_whose_com_accelerates_is_refused_and_a_still_one_accepted() {
        let settings = PostureSettings {
            com_offset_max_mm: 10.0,
            ..PostureSettings::default()
        };
        // still: one posture of every tick, nothing refused
        let still = find_static_postures(&shifted_hold(|_| 0.0, |_| 70.0), 15.0, &settings);
        assert_eq!(still.postures.len(), 1);
        assert_eq!(still.postures[0].ticks, 45);
        assert_eq!(still.refused_windows, RefusedWindows::default());
        // 0.3 m/s² throughout: the CoP would be ~30 mm from the CoM
        let ticks = shifted_hold(|t| 0.5 * 0.3 * (t - 1.5) * (t - 1.5), |_| 70.0);
        let got = find_static_postures(&ticks, 15.0, &settings);
        assert!(got.postures.is_empty(), "{:?}", got.postures);
        assert_eq!(got.refused_windows.load_settling, 0);
        assert_eq!(got.refused_windows.com_accelerating, 45 - 15 + 1);
        let off = PostureSettings {
            com_offset_max_mm: 0.0,
            ..settings.clone()
        };
        let kept = find_static_postures(&ticks, 15.0, &off);
        assert_eq!(kept.postures.len(), 1, "switched off, the window is static");
        // the load still rising by 3 kg a second (stepping on): refused as settling
        let settling =
            find_static_postures(&shifted_hold(|_| 0.0, |t| 60.0 + 3.0 * t), 15.0, &settings);
        assert!(settling.postures.is_empty());
        assert_eq!(settling.refused_windows.load_settling, 45 - 15 + 1);
        // the refusal says why, in numbers
        let why = WindowRefusal::ComAccelerating { offset_mm: 6.23 }.to_string();
        assert_eq!(why, "CoM accelerating, implied CoP–CoM offset 6.2 mm");
    }

    /// A 5 s hold at torso angle `angle(t)` whose CoP (board y) is `cop_y(t)` and whose hip
    /// centre (a rigid shift: the segments still) follows the CoM `com_y(t)`, mm.
    fn swaying_hold(
        angle: impl Fn(f64) -> f64,
        cop_y: impl Fn(f64) -> f64,
        com_y: impl Fn(f64) -> f64,
    ) -> Vec<Tick> {
        hold(0, 75, 0.0)
            .into_iter()
            .map(|mut t| {
                let mut p = pose(angle(t.t));
                p.hip_centre_m.y += com_y(t.t) / 1000.0;
                t.pose = Some(p);
                t.cop_mm = Some([1.0, cop_y(t.t)]);
                t
            })
            .collect()
    }

    #[test]
    fn a_swaying_hold_is_kept_and_a_slow_movement_refused() {
        let settings = PostureSettings::default();
        let paper = PostureSettings {
            sway_cop_std_max_mm: 0.0,
            ..settings.clone()
        };
        // Sway at 0.9 Hz, the CoP 4 mm rms; the CoM (hip height 0.9 m) follows the inverted
        // pendulum, CoP = CoM − (z/g)·a: its amplitude is the CoP's / (1 + ω²z/g).
        let w = 2.0 * std::f64::consts::PI * 0.9;
        let cop_amp = 4.0 * 2f64.sqrt();
        let com_amp = cop_amp / (1.0 + w * w * 0.9 / G_MPS2);
        let sway = swaying_hold(
            |_| 0.1,
            |t| 2.0 + cop_amp * (w * t).sin(),
            |t| com_amp * (w * t).sin(),
        );
        let kept = find_static_postures(&sway, 15.0, &settings);
        assert_eq!(kept.postures.len(), 1, "{:?}", kept.postures);
        assert_eq!(kept.postures[0].ticks, 75);
        // Its mean CoP is the hold's: the sway averages out.
        assert!((kept.postures[0].mean_cop_mm[1] - 2.0).abs() < 1.0);
        // The paper's 3 mm test refuses most of it.
        let strict = find_static_postures(&sway, 15.0, &paper);
        let strict_ticks: usize = strict.postures.iter().map(|p| p.ticks).sum();
        assert!(strict_ticks < 40, "{strict_ticks}");

        // The CoM drifting at 20 mm/s, every segment still, the CoP with it: no sway, a
        // movement (its CoP std, 5.4 mm, is below the sway limit: the drift test refuses it).
        let drift = swaying_hold(|_| 0.1, |t| 20.0 * t, |t| 20.0 * t);
        let got = find_static_postures(&drift, 15.0, &settings);
        assert!(got.postures.is_empty(), "{:?}", got.postures);
        // A 12 °/s turn of the torso, with the same sway: the segment tests refuse it.
        let turning = swaying_hold(
            |t| 0.1 + (12.0 * t).to_radians(),
            |t| 2.0 + cop_amp * (w * t).sin(),
            |t| com_amp * (w * t).sin(),
        );
        let got = find_static_postures(&turning, 15.0, &settings);
        assert!(got.postures.is_empty(), "{:?}", got.postures);
        // Switched off, the same drift passes (the test, not the std limit, refused it).
        let no_drift_test = PostureSettings {
            cop_drift_max_mm: f64::INFINITY,
            ..settings.clone()
        };
        assert_eq!(
            find_static_postures(&drift, 15.0, &no_drift_test)
                .postures
                .len(),
            1
        );
    }

    #[test]
    fn a_short_dropout_inside_a_hold_keeps_one_posture() {
        // A tracker stall of 0.6 s in a 4 s hold: one posture, without the missing ticks.
        let mut ticks = hold(0, 60, 0.1);
        for t in ticks.iter_mut().skip(25).take(9) {
            t.pose = None;
        }
        let got = find_static_postures(&ticks, 15.0, &PostureSettings::default());
        assert_eq!(got.postures.len(), 1);
        assert_eq!(got.postures[0].ticks, 51);
        // A gap longer than a window ends it.
        for t in ticks.iter_mut().skip(25).take(20) {
            t.pose = None;
        }
        let got = find_static_postures(&ticks, 15.0, &PostureSettings::default());
        assert_eq!(got.postures.len(), 2);
    }
}
