//! Postures: their parameters, the randomised library, minimum-jerk blending between them, and
//! the balanced, un-swayed body of a posture (pelvis shifted until the CoM is over the target).

use std::f64::consts::PI;

use nalgebra::{Matrix3, Vector2};
use rand::seq::SliceRandom;
use rand::Rng;

use super::body::*;

const DEG: f64 = PI / 180.0;

/// Support geometry of a foot, relative to its foot joint (metres): half width, heel, toe.
pub(crate) const FOOT_HALF_WIDTH: f64 = 0.045;
pub(crate) const FOOT_HEEL: f64 = -0.06;
pub(crate) const FOOT_TOE: f64 = 0.17;

/// Balance: stop when the CoM ground projection is this close to the target (m).
const BALANCE_TOL: f64 = 1e-12;
/// Balance: the result is refused beyond this residual (m).
const BALANCE_ACCEPT: f64 = 1e-9;

/// One arm: upper arm elevation from hanging down (0) through horizontal (π/2) to up (π), its
/// azimuth (0 forward, π/2 lateral, negative medial), elbow flexion, and the plane of the bend
/// (0: toward increasing elevation, positive: lateral). Angles in radians, for the right arm; the
/// left arm is the mirror image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ArmSpec {
    pub elev: f64,
    pub az: f64,
    pub flex: f64,
    pub bend: f64,
}

impl ArmSpec {
    /// (upper arm, forearm) unit directions in the torso frame.
    pub fn dirs(&self, left: bool) -> (V3, V3) {
        let (se, ce) = self.elev.sin_cos();
        let (sa, ca) = self.az.sin_cos();
        let u = V3::new(se * sa, se * ca, -ce);
        let e_el = V3::new(ce * sa, ce * ca, se);
        let e_az = V3::new(ca, -sa, 0.0);
        let (sf, cf) = self.flex.sin_cos();
        let (sb, cb) = self.bend.sin_cos();
        let mut f = u * cf + (e_el * cb + e_az * sb) * sf;
        let mut u = u;
        if left {
            u.x = -u.x;
            f.x = -f.x;
        }
        (u, f)
    }

    fn lerp(&self, o: &ArmSpec, s: f64) -> ArmSpec {
        ArmSpec {
            elev: lerp(self.elev, o.elev, s),
            az: lerp(self.az, o.az, s),
            flex: lerp(self.flex, o.flex, s),
            bend: lerp(self.bend, o.bend, s),
        }
    }
}

/// A raised leg: hip flexion and knee flexion (radians) in the torso's sagittal plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct LegLift {
    pub hip_flex: f64,
    pub knee_flex: f64,
}

/// Everything that defines a (possibly blended) posture.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PostureSpec {
    pub label: String,
    /// Trunk lean forward (+) / back (−), radians.
    pub pitch: f64,
    /// Trunk lean to the subject's right (+) / left (−), radians.
    pub roll: f64,
    /// Trunk twist to the subject's left (+, counter-clockwise from above) / right (−), radians.
    pub yaw: f64,
    /// Hip–foot distance of the most stretched stance leg, as a fraction of the leg length.
    pub squat: f64,
    /// [left, right].
    pub arms: [ArmSpec; 2],
    /// [left, right] lift: 0 foot on the board, 1 raised as `legs`.
    pub lift: [f64; 2],
    pub legs: [LegLift; 2],
    /// Balance target of the CoM ground projection, board frame (m).
    pub target: [f64; 2],
}

/// Exact at both ends (s = 0 gives a, s = 1 gives b).
fn lerp(a: f64, b: f64, s: f64) -> f64 {
    a * (1.0 - s) + b * s
}

/// Minimum-jerk progress 0 → 1 over x ∈ [0, 1] (zero velocity and acceleration at both ends).
pub(crate) fn min_jerk(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
}

fn window(tau: f64, a: f64, b: f64) -> f64 {
    min_jerk((tau - a) / (b - a))
}

/// The posture at fraction `tau` ∈ [0, 1] of the transition from `a` to `b`. Everything moves with
/// a minimum-jerk profile; when a foot is lowered or raised, lowering happens first (τ 0–0.4),
/// then the CoM target moves (0.3–0.7), then raising (0.6–1), so that the CoM is over the stance
/// foot before the other foot leaves the board.
pub(crate) fn blend(a: &PostureSpec, b: &PostureSpec, tau: f64) -> PostureSpec {
    let main = min_jerk(tau);
    let lift_change = a.lift != b.lift;
    let s_target = if lift_change {
        window(tau, 0.3, 0.7)
    } else {
        main
    };
    let mut lift = [0.0; 2];
    let mut legs = a.legs;
    for i in 0..2 {
        let s = if b.lift[i] < a.lift[i] {
            window(tau, 0.0, 0.4)
        } else if b.lift[i] > a.lift[i] {
            window(tau, 0.6, 1.0)
        } else {
            main
        };
        lift[i] = lerp(a.lift[i], b.lift[i], s);
        legs[i] = if a.lift[i] == 0.0 {
            b.legs[i]
        } else if b.lift[i] == 0.0 {
            a.legs[i]
        } else {
            LegLift {
                hip_flex: lerp(a.legs[i].hip_flex, b.legs[i].hip_flex, main),
                knee_flex: lerp(a.legs[i].knee_flex, b.legs[i].knee_flex, main),
            }
        };
    }
    PostureSpec {
        label: String::new(),
        pitch: lerp(a.pitch, b.pitch, main),
        roll: lerp(a.roll, b.roll, main),
        yaw: lerp(a.yaw, b.yaw, main),
        squat: lerp(a.squat, b.squat, main),
        arms: [
            a.arms[0].lerp(&b.arms[0], main),
            a.arms[1].lerp(&b.arms[1], main),
        ],
        lift,
        legs,
        target: [
            lerp(a.target[0], b.target[0], s_target),
            lerp(a.target[1], b.target[1], s_target),
        ],
    }
}

/// The body at one instant, board frame.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Pose {
    pub joints: [V3; N_JOINTS],
    /// Maps the body's torso frame to the board frame.
    pub torso_rot: Matrix3<f64>,
    /// The whole-body CoM (direct mass-weighted sum).
    pub com: V3,
}

impl Pose {
    /// The pose rigidly rotated by `rot` about `pivot`.
    pub fn rotated_about(&self, pivot: &V3, rot: &Matrix3<f64>) -> Pose {
        let mut joints = self.joints;
        for j in &mut joints {
            *j = pivot + rot * (*j - pivot);
        }
        Pose {
            joints,
            torso_rot: rot * self.torso_rot,
            com: pivot + rot * (self.com - pivot),
        }
    }
}

/// Where the subject stands: the foot joints [left, right] when on the board.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Feet {
    pub ground: [V3; 2],
}

impl Feet {
    /// Foot joints at x = ∓U(0.10, 0.13), y = −0.03 ± 0.01, z = the subject's foot height.
    pub fn sample(rng: &mut impl Rng, body: &Body) -> Feet {
        let mut g = [V3::zeros(); 2];
        for (i, side) in [-1.0, 1.0].into_iter().enumerate() {
            g[i] = V3::new(
                side * rng.random_range(0.10..0.13),
                -0.03 + rng.random_range(-0.01..0.01),
                body.foot_height,
            );
        }
        Feet { ground: g }
    }

    /// The sway pivot: the mean of the feet on the board, weighted by how much each is down.
    pub fn pivot(&self, lift: &[f64; 2]) -> V3 {
        let w = [1.0 - lift[0], 1.0 - lift[1]];
        (self.ground[0] * w[0] + self.ground[1] * w[1]) / (w[0] + w[1])
    }

    /// Whether a ground point lies inside the support polygon of the feet that are down
    /// (a conservative rectangle for two feet).
    pub fn supports(&self, lift: &[f64; 2], p: [f64; 2]) -> bool {
        let down: Vec<&V3> = (0..2)
            .filter(|&i| lift[i] == 0.0)
            .map(|i| &self.ground[i])
            .collect();
        if down.is_empty() {
            return false;
        }
        let x_lo = down.iter().map(|f| f.x).fold(f64::INFINITY, f64::min) - FOOT_HALF_WIDTH;
        let x_hi = down.iter().map(|f| f.x).fold(f64::NEG_INFINITY, f64::max) + FOOT_HALF_WIDTH;
        let y_lo = down.iter().map(|f| f.y).fold(f64::NEG_INFINITY, f64::max) + FOOT_HEEL;
        let y_hi = down.iter().map(|f| f.y).fold(f64::INFINITY, f64::min) + FOOT_TOE;
        p[0] > x_lo && p[0] < x_hi && p[1] > y_lo && p[1] < y_hi
    }
}

/// The torso's rotation of a posture.
pub(crate) fn torso_rotation(spec: &PostureSpec) -> Matrix3<f64> {
    rot_z(spec.yaw) * rot_x(-spec.pitch) * rot_y(spec.roll)
}

/// The body with its torso at `d1` (hip centre), board frame.
fn build_pose(body: &Body, feet: &Feet, spec: &PostureSpec, rot: &Matrix3<f64>, d1: V3) -> Pose {
    let mut j = [V3::zeros(); N_JOINTS];
    for &k in &TORSO_JOINTS {
        j[k] = d1 + rot * body.torso_local[k];
    }
    for (side, (s, e, h)) in [(L_SHOULDER, L_ELBOW, L_HAND), (R_SHOULDER, R_ELBOW, R_HAND)]
        .into_iter()
        .enumerate()
    {
        let (ua, fa) = spec.arms[side].dirs(side == 0);
        j[e] = j[s] + rot * ua * body.upper_arm;
        j[h] = j[e] + rot * fa * body.forearm;
    }
    let fwd = V3::new(0.0, 1.0, 0.0);
    for (side, (hp, kn, ft)) in [(L_HIP, L_KNEE, L_FOOT), (R_HIP, R_KNEE, R_FOOT)]
        .into_iter()
        .enumerate()
    {
        let lam = spec.lift[side];
        let (target, hint) = if lam == 0.0 {
            (feet.ground[side], fwd)
        } else {
            let LegLift {
                hip_flex: a,
                knee_flex: b,
            } = spec.legs[side];
            let th = V3::new(0.0, a.sin(), -a.cos());
            let sh = V3::new(0.0, (a - b).sin(), -(a - b).cos());
            let raised = j[hp] + rot * (th * body.thigh + sh * body.shank);
            (
                feet.ground[side] * (1.0 - lam) + raised * lam,
                fwd * (1.0 - lam) + rot * fwd * lam,
            )
        };
        let (knee, foot) = two_link_ik(j[hp], target, body.thigh, body.shank, hint);
        j[kn] = knee;
        j[ft] = foot;
    }
    let com = body.direct_com(&j, rot);
    Pose {
        joints: j,
        torso_rot: *rot,
        com,
    }
}

/// The balanced, un-swayed body of `spec`: the pelvis is shifted horizontally (iterating
/// shift += target − CoM_xy) until the CoM ground projection is on the target, and set at the
/// height where the most stretched leg's hip–foot distance is `squat` × leg length.
/// Err carries the residual if it does not converge.
pub(crate) fn balanced_pose(body: &Body, feet: &Feet, spec: &PostureSpec) -> Result<Pose, f64> {
    let rot = torso_rotation(spec);
    let target = Vector2::new(spec.target[0], spec.target[1]);
    let hips = [rot * body.torso_local[L_HIP], rot * body.torso_local[R_HIP]];
    let reach = spec.squat * body.leg();
    let tc = rot * body.torso_com;
    let mut p = target - Vector2::new(tc.x, tc.y);
    let mut best: Option<(f64, Pose)> = None;
    for _ in 0..200 {
        let z = pelvis_height(p, &hips, feet, reach).ok_or(f64::INFINITY)?;
        let pose = build_pose(body, feet, spec, &rot, V3::new(p.x, p.y, z));
        let err = target - Vector2::new(pose.com.x, pose.com.y);
        let e = err.norm();
        if e < BALANCE_TOL {
            return Ok(pose);
        }
        if best.as_ref().is_none_or(|(b, _)| e < *b) {
            best = Some((e, pose));
        }
        p += err / 0.8;
    }
    match best {
        // Rounding kept it from the tight tolerance; accept it.
        Some((e, pose)) if e < BALANCE_ACCEPT => Ok(pose),
        Some((e, _)) => Err(e),
        None => Err(f64::INFINITY),
    }
}

/// Height of the hip centre such that the most stretched leg's hip–foot distance is `reach`,
/// for the pelvis at `p` (ground plane); `None` if a foot is out of reach horizontally.
fn pelvis_height(p: Vector2<f64>, hips: &[V3; 2], feet: &Feet, reach: f64) -> Option<f64> {
    let mut z = f64::INFINITY;
    for (h, g) in hips.iter().zip(&feet.ground) {
        let dx = p.x + h.x - g.x;
        let dy = p.y + h.y - g.y;
        let h2 = reach * reach - dx * dx - dy * dy;
        if h2 <= 0.0 {
            return None;
        }
        z = z.min(g.z + h2.sqrt() - h.z);
    }
    Some(z)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ArmKind {
    Down,
    Forward,
    Side,
    Up,
    ForwardUp,
    Bent,
    Across,
    GoalPost,
}

const ARM_KINDS: [ArmKind; 8] = [
    ArmKind::Down,
    ArmKind::Forward,
    ArmKind::Side,
    ArmKind::Up,
    ArmKind::ForwardUp,
    ArmKind::Bent,
    ArmKind::Across,
    ArmKind::GoalPost,
];

impl ArmKind {
    fn name(self) -> &'static str {
        match self {
            ArmKind::Down => "down",
            ArmKind::Forward => "forward",
            ArmKind::Side => "sideways",
            ArmKind::Up => "up",
            ArmKind::ForwardUp => "forward-up",
            ArmKind::Bent => "elbow bent",
            ArmKind::Across => "across the body",
            ArmKind::GoalPost => "sideways, elbow bent up",
        }
    }

    /// (elevation, azimuth, flexion, bend) ranges in degrees.
    fn ranges(self) -> [(f64, f64); 4] {
        match self {
            ArmKind::Down => [(0.0, 12.0), (0.0, 30.0), (0.0, 15.0), (-20.0, 20.0)],
            ArmKind::Forward => [(75.0, 105.0), (-10.0, 15.0), (0.0, 20.0), (-20.0, 20.0)],
            ArmKind::Side => [(75.0, 100.0), (80.0, 95.0), (0.0, 20.0), (-20.0, 20.0)],
            ArmKind::Up => [(150.0, 172.0), (0.0, 40.0), (0.0, 20.0), (-20.0, 20.0)],
            ArmKind::ForwardUp => [(115.0, 140.0), (0.0, 30.0), (0.0, 20.0), (-20.0, 20.0)],
            ArmKind::Bent => [(0.0, 40.0), (0.0, 30.0), (70.0, 120.0), (-30.0, 10.0)],
            ArmKind::Across => [(60.0, 90.0), (-45.0, -25.0), (0.0, 30.0), (-20.0, 20.0)],
            ArmKind::GoalPost => [(80.0, 95.0), (75.0, 95.0), (70.0, 100.0), (-15.0, 15.0)],
        }
    }

    fn sample(self, rng: &mut impl Rng) -> ArmSpec {
        let r = self.ranges();
        let mut v = [0.0; 4];
        for (vi, (lo, hi)) in v.iter_mut().zip(r) {
            *vi = rng.random_range(lo..hi) * DEG;
        }
        ArmSpec {
            elev: v[0],
            az: v[1],
            flex: v[2],
            bend: v[3],
        }
    }
}

fn pick<T: Copy>(rng: &mut impl Rng, xs: &[T]) -> T {
    xs[rng.random_range(0..xs.len())]
}

fn arms_label(l: ArmKind, r: ArmKind) -> String {
    if l == r {
        format!("arms {}", l.name())
    } else {
        format!("left arm {}, right arm {}", l.name(), r.name())
    }
}

/// Number of posture categories after the initial quiet standing.
pub(crate) const CATEGORIES: usize = 14;

fn neutral(rng: &mut impl Rng, feet: &Feet) -> PostureSpec {
    let down = ArmKind::Down;
    let mid = (feet.ground[0] + feet.ground[1]) / 2.0;
    PostureSpec {
        label: String::new(),
        pitch: rng.random_range(-3.0..3.0) * DEG,
        roll: rng.random_range(-2.0..2.0) * DEG,
        yaw: rng.random_range(-5.0..5.0) * DEG,
        squat: rng.random_range(0.975..0.993),
        arms: [down.sample(rng), down.sample(rng)],
        lift: [0.0; 2],
        legs: [LegLift {
            hip_flex: 0.0,
            knee_flex: 0.0,
        }; 2],
        target: [
            mid.x + rng.random_range(-0.02..0.02),
            mid.y + rng.random_range(0.02..0.06),
        ],
    }
}

/// A posture a simulated subject is asked to hold: one of the library's categories (0 quiet
/// standing, 1–14 as `sample_category`), with the side where the category has one (lean right
/// or left, twist left or right); `None` leaves the side to chance, as the library does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PostureRequest {
    pub category: usize,
    /// For categories 9 (trunk lean: `Right` leans right) and 10 (twist: `Left` twists left).
    pub side: Option<Side>,
}

/// A side of the subject's body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

fn sample_category(cat: usize, rng: &mut impl Rng, feet: &Feet, side: Option<Side>) -> PostureSpec {
    use ArmKind::*;
    let mut p = neutral(rng, feet);
    let arms = |p: &mut PostureSpec, rng: &mut _, l: ArmKind, r: ArmKind| {
        p.arms = [l.sample(rng), r.sample(rng)];
        arms_label(l, r)
    };
    // The coin is thrown even when the side is asked for, so the draws after it are the same.
    let sign = |rng: &mut _, positive: self::Side| -> f64 {
        let coin = Rng::random_bool(rng, 0.5);
        match side {
            Some(s) if s == positive => 1.0,
            Some(_) => -1.0,
            None if coin => 1.0,
            None => -1.0,
        }
    };
    p.label = match cat {
        1 => arms(&mut p, rng, Forward, Forward),
        2 => arms(&mut p, rng, Side, Side),
        3 => arms(&mut p, rng, Up, Up),
        4 => {
            let k = pick(rng, &[Bent, GoalPost]);
            arms(&mut p, rng, k, k)
        }
        5 => {
            let l = pick(rng, &ARM_KINDS);
            let mut r = pick(rng, &ARM_KINDS);
            while r == l {
                r = pick(rng, &ARM_KINDS);
            }
            arms(&mut p, rng, l, r)
        }
        6 => {
            let hi = pick(rng, &[Up, ForwardUp]);
            let lo = pick(rng, &[Down, Across, Bent]);
            if rng.random_bool(0.5) {
                arms(&mut p, rng, hi, lo)
            } else {
                arms(&mut p, rng, lo, hi)
            }
        }
        7 => {
            p.pitch = rng.random_range(15.0..30.0) * DEG;
            let k = pick(rng, &[Down, Forward, Bent]);
            let a = arms(&mut p, rng, k, k);
            format!("trunk lean forward {:.0}°, {a}", p.pitch / DEG)
        }
        8 => {
            p.pitch = -rng.random_range(10.0..25.0) * DEG;
            let k = pick(rng, &[Down, Bent, Forward]);
            let a = arms(&mut p, rng, k, k);
            format!("trunk lean back {:.0}°, {a}", -p.pitch / DEG)
        }
        9 => {
            let s = sign(rng, self::Side::Right);
            p.roll = s * rng.random_range(10.0..25.0) * DEG;
            // Leaning right raises the left arm over the head, and the reverse.
            let a = if s > 0.0 {
                arms(&mut p, rng, Up, Down)
            } else {
                arms(&mut p, rng, Down, Up)
            };
            let side = if s > 0.0 { "right" } else { "left" };
            format!("trunk lean {side} {:.0}°, {a}", p.roll.abs() / DEG)
        }
        10 => {
            let s = sign(rng, self::Side::Left);
            p.yaw = s * rng.random_range(15.0..30.0) * DEG;
            let k = pick(rng, &[Forward, Side, Bent]);
            let a = arms(&mut p, rng, k, k);
            let side = if s > 0.0 { "left" } else { "right" };
            format!("trunk twist {side} {:.0}°, {a}", p.yaw.abs() / DEG)
        }
        11 => {
            p.squat = rng.random_range(0.80..0.90);
            p.pitch = rng.random_range(15.0..35.0) * DEG;
            let k = pick(rng, &[Forward, ForwardUp]);
            let a = arms(&mut p, rng, k, k);
            format!("squat, trunk forward {:.0}°, {a}", p.pitch / DEG)
        }
        12 | 13 => {
            let (stance, raised) = if cat == 12 { (0, 1) } else { (1, 0) };
            p.lift[raised] = 1.0;
            p.legs[raised] = LegLift {
                hip_flex: rng.random_range(20.0..60.0) * DEG,
                knee_flex: rng.random_range(40.0..90.0) * DEG,
            };
            p.pitch = rng.random_range(-5.0..10.0) * DEG;
            let g = feet.ground[stance];
            p.target = [
                g.x + rng.random_range(-0.01..0.01),
                g.y + rng.random_range(0.02..0.05),
            ];
            let k = pick(rng, &[Side, Down, Forward]);
            let a = arms(&mut p, rng, k, k);
            let (st, ra) = if stance == 0 {
                ("left", "right")
            } else {
                ("right", "left")
            };
            format!("single-leg stance on {st}, {ra} knee raised, {a}")
        }
        _ => {
            p.pitch = rng.random_range(-10.0..25.0) * DEG;
            p.roll = rng.random_range(-15.0..15.0) * DEG;
            p.yaw = rng.random_range(-25.0..25.0) * DEG;
            p.squat = rng.random_range(0.86..0.99);
            let l = pick(rng, &ARM_KINDS);
            let r = pick(rng, &ARM_KINDS);
            let a = arms(&mut p, rng, l, r);
            format!(
                "combination: lean {:.0}° forward, {:.0}° right, twist {:.0}° left, knees {:.0}%, {a}",
                p.pitch / DEG,
                p.roll / DEG,
                p.yaw / DEG,
                p.squat * 100.0
            )
        }
    };
    p
}

/// Whether a balanced posture is physically plausible: feet down exactly on their marks, a raised
/// foot clear of the board, hands and knees well above it, the CoM over the support.
pub(crate) fn plausible(body: &Body, feet: &Feet, spec: &PostureSpec, pose: &Pose) -> bool {
    for (i, idx) in [L_FOOT, R_FOOT].into_iter().enumerate() {
        let f = pose.joints[idx];
        if spec.lift[i] == 0.0 {
            if (f - feet.ground[i]).norm() > 1e-9 {
                return false;
            }
        } else if f.z < body.foot_height + 0.05 {
            return false;
        }
    }
    for k in [L_HAND, R_HAND, L_ELBOW, R_ELBOW] {
        if pose.joints[k].z < 0.3 {
            return false;
        }
    }
    for k in [L_KNEE, R_KNEE] {
        if pose.joints[k].z < body.foot_height + 0.2 {
            return false;
        }
    }
    feet.supports(&spec.lift, [pose.com.x, pose.com.y])
}

/// The randomised posture library: posture 0 is quiet standing with the arms down, then the 14
/// categories (arms forward, sideways, up, elbows bent, mixed, asymmetric, leans forward, back,
/// sideways, twist, squat, single-leg stance on either foot, combinations) in shuffled rounds.
/// Each posture is redrawn until it is balanced and plausible.
pub(crate) fn library(
    rng: &mut impl Rng,
    count: usize,
    body: &Body,
    feet: &Feet,
) -> Result<Vec<(PostureSpec, Pose)>, String> {
    library_of(rng, count, None, body, feet)
}

/// The library, or with `requests` the postures asked for (after quiet standing, `count` =
/// 1 + requests).
pub(crate) fn library_of(
    rng: &mut impl Rng,
    count: usize,
    requests: Option<&[PostureRequest]>,
    body: &Body,
    feet: &Feet,
) -> Result<Vec<(PostureSpec, Pose)>, String> {
    let mut out = Vec::with_capacity(count);
    let mut deck: Vec<usize> = Vec::new();
    for i in 0..count {
        let request = requests.and_then(|r| i.checked_sub(1).and_then(|k| r.get(k)));
        let cat = if i == 0 {
            0
        } else if let Some(r) = request {
            r.category
        } else {
            if deck.is_empty() {
                deck = (1..=CATEGORIES).collect();
                deck.shuffle(rng);
            }
            deck.pop().expect("refilled")
        };
        let mut found = None;
        for _ in 0..200 {
            let mut spec = if cat == 0 {
                neutral(rng, feet)
            } else {
                sample_category(cat, rng, feet, request.and_then(|r| r.side))
            };
            if cat == 0 {
                spec.label = "standing, arms down".to_string();
            }
            if let Ok(pose) = balanced_pose(body, feet, &spec) {
                if plausible(body, feet, &spec, &pose) {
                    found = Some((spec, pose));
                    break;
                }
            }
        }
        match found {
            Some(f) => out.push(f),
            None => return Err(format!("no plausible posture of category {cat} found")),
        }
    }
    Ok(out)
}
