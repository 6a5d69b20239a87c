//! Part centres → raw joint estimates (doc kinect-v1.md §5.2 "PCL RDF" row, §6 steps 6–7).
//!
//! Per part group a robust 3D centre of the labelled surface points, each point weighted by
//! z² (a pixel's surface area grows with depth², so the weight is that area up to a constant).
//! The centre is a Gaussian mean-shift mode seeded at the densest voxel (the median of a
//! part with scattered mislabels lands between clusters; the densest voxel does not), or the
//! coordinate-wise weighted median ([`CentreMethod`]). The surface centre is then pushed away
//! from the camera by about the limb radius (along the viewing ray, or for elbows, knees and
//! shoulders along the ray's component normal to the limb axis), and moved by a per-joint
//! offset in the body frame ([`JointOffset`]), calibrated on renders of the capsule body.
//!
//! Joints from parts: head = the four face parts together; neck = Neck; shoulders = the
//! quarter of the upper arm's points nearest the neck, extrapolated along the arm; elbows,
//! hands, hips, knees, feet = their parts; torso = midway between the shoulders' and the hips'
//! centres. Measured on oracle labels (fit.rs tests): mean 0.2–0.7 cm, max 2.7 cm (the hip of
//! a raised thigh); with 20 % uniformly random labels about the same; with 20 % of the labels
//! wrong in 6 cm blobs much worse (a blob larger than a part captures its centre).
//!
//! The real forest's labels are biased differently (elbow and hand zones 2–4 cm above the
//! joints, knee zones 2–3 cm below, left and right unlike), so the tracker uses
//! [`FOREST_OFFSETS`], fitted on forest output; on held-out postures through the whole
//! tracker (`forest_offsets` tests) the per-joint rms is 1–6.5 cm, mean 2.6 cm, against
//! 1.7–8 cm, mean 4.6 cm, with [`DEFAULT_OFFSETS`].

use kinect_v1::render::Joint;

use crate::parts::{BodyPart, PART_COUNT};

use sesc_types::vec3::{self, add, dist, dot, mid, norm, normalize_or_keep, scale, sub};

/// One person pixel: its camera-frame point and its body-part label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelledPoint {
    pub point_m: [f32; 3],
    pub part: BodyPart,
}

/// How a part's centre is found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CentreMethod {
    /// Gaussian mean shift from the densest voxel (the default: robust to mislabels).
    MeanShift,
    /// Coordinate-wise z²-weighted median.
    Median,
}

/// A robust centre of a group of labelled points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartCentre {
    pub centre_m: [f64; 3],
    /// Summed pixel footprint (m²): Σ z²/(fx·fy); depth-independent "how much was seen".
    pub area_m2: f64,
    /// Share of the weight within `outlier_radius_m` of the centre.
    pub agreement: f64,
    pub count: usize,
}

/// Surface centre → joint centre: `depth_push_m` along the viewing ray, then `body_m` in the
/// body frame as [outward (towards the joint's own side; 0 for midline joints), up, forward].
/// For the shoulders "up" is along the upper arm towards the shoulder (an extrapolation past
/// the arm's proximal points), so that it follows a raised arm; for elbows and knees it is
/// along the limb towards its proximal end (from the forearm's to the upper arm's centre, the
/// shank's to the thigh's), the body's up for a hanging limb.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointOffset {
    pub depth_push_m: f64,
    pub body_m: [f64; 3],
}

const fn off(depth_push_m: f64, body_m: [f64; 3]) -> JointOffset {
    JointOffset {
        depth_push_m,
        body_m,
    }
}

/// Default offsets, `Joint::CANONICAL` order. `depth_push_m` is the mean depth of a limb's visible
/// surface behind its axis: π/4·r for a capsule seen side-on, 2/3·r for a sphere, with the
/// renderer's radii (head 0.10, trunk 0.13, upper arm 0.045, forearm 0.038, hand 0.05, thigh
/// 0.075, shank 0.055, foot 0.04). `body_m` is the mean residual (truth − pushed centre, L/R
/// averaged) measured with oracle labels on `Pose::standing(2.5, 0.8)` without noise (test
/// `print_offset_calibration`); it is what the surface centre of a zone misses by construction
/// (hips centred on the belly above the hip joints, feet centred ahead of the ankle, the neck
/// zone above the neck joint, shoulders from the top of the upper arm; for the torso, which is
/// placed midway between shoulders and hips, only up and forward are used).
pub const DEFAULT_OFFSETS: [JointOffset; 15] = [
    off(0.067, [0.0, -0.019, -0.015]),   // head
    off(0.10, [0.0, -0.075, -0.008]),    // neck
    off(0.0, [0.0, 0.01, 0.0]),          // torso: 1 cm above mid-shoulders/hips (the body's)
    off(0.035, [0.018, 0.073, -0.005]),  // left shoulder
    off(0.032, [0.002, -0.003, -0.007]), // left elbow
    off(0.033, [0.0, 0.003, -0.002]),    // left hand
    off(0.035, [0.018, 0.073, -0.005]),  // right shoulder
    off(0.032, [0.002, -0.003, -0.007]), // right elbow
    off(0.033, [0.0, 0.003, -0.002]),    // right hand
    off(0.10, [0.018, -0.081, -0.003]),  // left hip
    off(0.051, [0.002, -0.009, -0.009]), // left knee
    off(0.031, [0.0, -0.001, -0.156]),   // left foot
    off(0.10, [0.018, -0.081, -0.003]),  // right hip
    off(0.051, [0.002, -0.009, -0.009]), // right knee
    off(0.031, [0.0, -0.001, -0.156]),   // right foot
];

/// Offsets for labels from the PCL forest (what [`crate::Tracker`] uses), `Joint::CANONICAL` order.
/// The depth pushes are those of [`DEFAULT_OFFSETS`] (the geometry of the limbs); `body_m` is
/// the least-squares fit (for this parametrisation: the mean body-frame residual) of truth −
/// estimate over the real forest's labels of 156 renders (noise 0.5 raw, 2 % dropout, board
/// and floor, through scene → segment → forest → [`estimate_joints`], before the kinematic
/// fit) of the 39 calibration postures of `poses::calibration_set` (testkit) (arms forward,
/// sideways and up, leans, bent knees, feet apart; 2.3–2.9 m, camera 0.8–1.0 m), residuals
/// over 0.3 m (a lost part) left out; left and right fitted apart, the forest's labels being
/// far from mirror-symmetric (the right elbow and hand centres sit 4 cm too high, the left
/// ones 1–2 cm; with the elbows' and knees' "up" along the limb, see [`JointOffset`], the
/// held-out raw elbow error halves). Recomputed and printed by the ignored test
/// `forest_offsets::print_forest_offset_calibration`; checked on held-out postures through
/// the whole tracker by `forest_offsets::forest_offsets_beat_the_oracle_offsets_on_held_out_postures`.
pub const FOREST_OFFSETS: [JointOffset; 15] = [
    off(0.067, [0.0, 0.007, -0.016]),    // head
    off(0.10, [0.0, -0.041, -0.006]),    // neck
    off(0.0, [0.0, 0.011, 0.0]),         // torso
    off(0.035, [0.021, 0.015, -0.023]),  // left shoulder
    off(0.032, [0.003, -0.039, -0.008]), // left elbow
    off(0.033, [0.002, -0.019, 0.006]),  // left hand
    off(0.035, [0.038, 0.025, -0.023]),  // right shoulder
    off(0.032, [0.002, -0.053, -0.003]), // right elbow
    off(0.033, [0.007, -0.027, 0.004]),  // right hand
    off(0.10, [0.016, -0.064, -0.001]),  // left hip
    off(0.051, [0.007, 0.020, -0.006]),  // left knee
    off(0.031, [0.002, -0.021, -0.090]), // left foot
    off(0.10, [0.020, -0.083, -0.003]),  // right hip
    off(0.051, [0.008, 0.028, -0.005]),  // right knee
    off(0.031, [0.003, -0.008, -0.141]), // right foot
];

/// Settings of the joint stage.
#[derive(Debug, Clone, PartialEq)]
pub struct JointConfig {
    pub method: CentreMethod,
    /// Mean-shift bandwidth for limb parts (m); the face uses 1.6×, hips and chest 2×.
    pub kernel_m: f64,
    pub max_iterations: usize,
    /// Mean shift runs on at most this many points per group (an even stride), for speed.
    pub max_points: usize,
    /// Focal lengths (px) for the pixel footprint z²/(fx·fy).
    pub focal_px: [f64; 2],
    /// A joint whose parts cover less than this (m²) is absent (≈ 23 px at 2.5 m).
    pub min_area_m2: f64,
    /// Area (m²) at which the count part of the confidence saturates.
    pub full_area_m2: f64,
    /// Points farther than this from their part's centre count as disagreeing (mislabels).
    pub outlier_radius_m: f64,
    /// Shoulders: the share of the upper arm's points nearest the neck that are averaged.
    pub shoulder_share: f64,
    pub offsets: [JointOffset; 15],
}

impl Default for JointConfig {
    fn default() -> Self {
        JointConfig {
            method: CentreMethod::MeanShift,
            kernel_m: 0.05,
            max_iterations: 20,
            max_points: 400,
            focal_px: [
                crate::Intrinsics::BURRUS_DEPTH.fx,
                crate::Intrinsics::BURRUS_DEPTH.fy,
            ],
            min_area_m2: 4e-4,
            full_area_m2: 4e-3,
            outlier_radius_m: 0.25,
            shoulder_share: 0.25,
            offsets: DEFAULT_OFFSETS,
        }
    }
}

impl JointConfig {
    /// The defaults with [`FOREST_OFFSETS`]: for labels from the PCL forest.
    pub fn for_forest() -> JointConfig {
        JointConfig {
            offsets: FOREST_OFFSETS,
            ..JointConfig::default()
        }
    }

    /// The same settings with every offset zero: the raw surface centres (for comparison).
    pub fn without_offsets(&self) -> JointConfig {
        JointConfig {
            offsets: [off(0.0, [0.0; 3]); 15],
            ..self.clone()
        }
    }
}

/// One joint's raw estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointEstimate {
    pub position_m: [f64; 3],
    /// In [0, 1]: the seen area relative to `full_area_m2`, times the agreement.
    pub confidence: f64,
}

/// The stage's output: joints in `Joint::CANONICAL` order and the part centres they came from.
#[derive(Debug, Clone, PartialEq)]
pub struct RawJoints {
    pub joints: [Option<JointEstimate>; 15],
    pub parts: [Option<PartCentre>; PART_COUNT],
}

/// A point with its z² weight.
#[derive(Clone, Copy)]
struct Wp {
    p: [f64; 3],
    w: f64,
}

fn weighted_median(values: &mut [(f64, f64)]) -> f64 {
    values.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = values.iter().map(|v| v.1).sum();
    let mut acc = 0.0;
    for v in values.iter() {
        acc += v.1;
        if acc >= total / 2.0 {
            return v.0;
        }
    }
    values.last().map_or(0.0, |v| v.0)
}

fn median_centre(pts: &[Wp]) -> [f64; 3] {
    let mut buf: Vec<(f64, f64)> = Vec::with_capacity(pts.len());
    let mut c = [0.0; 3];
    for (k, ck) in c.iter_mut().enumerate() {
        buf.clear();
        buf.extend(pts.iter().map(|q| (q.p[k], q.w)));
        *ck = weighted_median(&mut buf);
    }
    c
}

/// A cheap multiplicative hash for voxel keys (SipHash dominated the stage's time).
#[derive(Clone, Copy, Default)]
struct CellHash;

#[derive(Default)]
struct CellHasher(u64);

impl std::hash::BuildHasher for CellHash {
    type Hasher = CellHasher;
    fn build_hasher(&self) -> CellHasher {
        CellHasher(0)
    }
}

impl std::hash::Hasher for CellHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.write_u64(u64::from(*b));
        }
    }
    fn write_i32(&mut self, i: i32) {
        self.write_u64(i as u32 as u64);
    }
    fn write_u64(&mut self, i: u64) {
        self.0 = (self.0.rotate_left(5) ^ i).wrapping_mul(0x51_7C_C1_B7_27_22_0A_95);
    }
    fn write_usize(&mut self, i: usize) {
        self.write_u64(i as u64);
    }
}

/// Centre of the densest voxel neighbourhood (3×3×3 cells of side `cell_m`).
fn densest_seed(pts: &[Wp], cell_m: f64) -> [f64; 3] {
    use std::collections::HashMap;
    let key = |p: [f64; 3]| p.map(|c| (c / cell_m).floor() as i32);
    let mut cells: HashMap<[i32; 3], (f64, [f64; 3]), CellHash> =
        HashMap::with_capacity_and_hasher(pts.len() / 4, CellHash);
    for q in pts {
        let e = cells.entry(key(q.p)).or_insert((0.0, [0.0; 3]));
        e.0 += q.w;
        e.1 = add(e.1, scale(q.p, q.w));
    }
    let mut best = (f64::NEG_INFINITY, [0.0; 3]);
    for k in cells.keys() {
        let (mut w, mut s) = (0.0, [0.0; 3]);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(c) = cells.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) {
                        w += c.0;
                        s = add(s, c.1);
                    }
                }
            }
        }
        if w > best.0 {
            best = (w, scale(s, 1.0 / w));
        }
    }
    best.1
}

fn mean_shift(pts: &[Wp], seed: [f64; 3], h_m: f64, iterations: usize) -> [f64; 3] {
    let mut c = seed;
    let inv = -0.5 / (h_m * h_m);
    let cut2 = 9.0 * h_m * h_m;
    for _ in 0..iterations {
        let (mut w, mut s) = (0.0, [0.0; 3]);
        for q in pts {
            let d = sub(q.p, c);
            let d2 = dot(d, d);
            if d2 < cut2 {
                let k = q.w * (d2 * inv).exp();
                w += k;
                s = add(s, scale(q.p, k));
            }
        }
        if w <= 0.0 {
            break;
        }
        let next = scale(s, 1.0 / w);
        let step = dist(next, c);
        c = next;
        if step < 5e-4 {
            break;
        }
    }
    c
}

/// Robust centre of one group of points (`None` when empty).
fn group_centre(all: &[Wp], config: &JointConfig, kernel_m: f64) -> Option<PartCentre> {
    if all.is_empty() {
        return None;
    }
    let stride = all.len().div_ceil(config.max_points.max(1));
    let sub_pts: Vec<Wp> = all.iter().step_by(stride).copied().collect();
    let centre_m = match config.method {
        CentreMethod::Median => median_centre(&sub_pts),
        CentreMethod::MeanShift => {
            let seed = densest_seed(&sub_pts, kernel_m);
            mean_shift(&sub_pts, seed, kernel_m, config.max_iterations)
        }
    };
    let fxfy = config.focal_px[0] * config.focal_px[1];
    let total: f64 = all.iter().map(|q| q.w).sum();
    let r2 = config.outlier_radius_m * config.outlier_radius_m;
    let near: f64 = all
        .iter()
        .filter(|q| dot(sub(q.p, centre_m), sub(q.p, centre_m)) < r2)
        .map(|q| q.w)
        .sum();
    Some(PartCentre {
        centre_m,
        area_m2: total / fxfy,
        agreement: if total > 0.0 { near / total } else { 0.0 },
        count: all.len(),
    })
}

fn kernel_for(part: BodyPart, kernel_m: f64) -> f64 {
    use BodyPart as B;
    match part {
        p if p.is_face() => 1.6 * kernel_m,
        B::LeftHip | B::RightHip | B::LeftChest | B::RightChest | B::Neck => 2.0 * kernel_m,
        _ => kernel_m,
    }
}

/// Buckets finite points with z > 0 by part, each weighted by z².
fn buckets(points: &[LabelledPoint]) -> Vec<Vec<Wp>> {
    let mut b: Vec<Vec<Wp>> = vec![Vec::new(); PART_COUNT];
    for lp in points {
        let p = lp.point_m.map(f64::from);
        if vec3::finite(p) && p[2] > 0.0 {
            b[lp.part as usize].push(Wp { p, w: p[2] * p[2] });
        }
    }
    b
}

/// Robust centre of every part that has points.
pub fn part_centres(points: &[LabelledPoint], config: &JointConfig) -> [Option<PartCentre>; 25] {
    let b = buckets(points);
    std::array::from_fn(|i| {
        group_centre(&b[i], config, kernel_for(BodyPart::ALL[i], config.kernel_m))
    })
}

/// The body frame (unit vectors): up (pelvis → chest), lateral (subject's left → right),
/// forward (the subject's front, up × lateral). Falls back to the camera's +y / +x.
fn body_frame(parts: &[Option<PartCentre>; 25], head: Option<[f64; 3]>) -> [[f64; 3]; 3] {
    use BodyPart as B;
    let c = |p: B| parts[p as usize].map(|c| c.centre_m);
    let avg = |xs: &[Option<[f64; 3]>]| {
        let v: Vec<[f64; 3]> = xs.iter().flatten().copied().collect();
        (!v.is_empty()).then(|| {
            scale(
                v.iter().fold([0.0; 3], |a, b| add(a, *b)),
                1.0 / v.len() as f64,
            )
        })
    };
    let upper = avg(&[c(B::LeftChest), c(B::RightChest), c(B::Neck), head]);
    let lower = avg(&[c(B::LeftHip), c(B::RightHip)]);
    let mut up = match (upper, lower) {
        (Some(u), Some(l)) if dist(u, l) > 0.05 => normalize_or_keep(sub(u, l)),
        _ => [0.0, 1.0, 0.0],
    };
    if up[1] < 0.0 {
        up = [0.0, 1.0, 0.0];
    }
    let right = avg(&[c(B::RightChest), c(B::RightHip)]);
    let left = avg(&[c(B::LeftChest), c(B::LeftHip)]);
    let lat = match (left, right) {
        (Some(l), Some(r)) => sub(r, l),
        _ => [1.0, 0.0, 0.0],
    };
    let mut lateral = sub(lat, scale(up, dot(lat, up)));
    if norm(lateral) < 0.02 {
        lateral = sub([1.0, 0.0, 0.0], scale(up, up[0]));
    }
    let lateral = normalize_or_keep(lateral);
    [up, lateral, vec3::cross(up, lateral)]
}

fn count_confidence(c: &PartCentre, config: &JointConfig) -> f64 {
    let span = (config.full_area_m2 - config.min_area_m2).max(1e-12);
    ((c.area_m2 - config.min_area_m2) / span).clamp(0.0, 1.0) * 0.9 + 0.1
}

/// Part centres and raw joint estimates of one frame. Empty input, NaN points or missing
/// parts give absent joints, never a panic.
pub fn estimate_joints(points: &[LabelledPoint], config: &JointConfig) -> RawJoints {
    use BodyPart as B;
    let b = buckets(points);
    let parts: [Option<PartCentre>; 25] = std::array::from_fn(|i| {
        group_centre(&b[i], config, kernel_for(BodyPart::ALL[i], config.kernel_m))
    });
    let face: Vec<Wp> = BodyPart::ALL
        .iter()
        .filter(|p| p.is_face())
        .flat_map(|p| b[*p as usize].iter().copied())
        .collect();
    let head_c = group_centre(&face, config, 1.6 * config.kernel_m);
    let frame = body_frame(&parts, head_c.map(|c| c.centre_m));
    let [up, lateral, forward] = frame;

    // The axis of the limb through a joint, from the centres of the parts either side.
    let centre = |p: B| parts[p as usize].map(|c| c.centre_m);
    let limb_axis = |j: Joint| -> Option<[f64; 3]> {
        let (a, b) = match j {
            Joint::LeftElbow => (B::LeftUpperArm, B::LeftForearm),
            Joint::RightElbow => (B::RightUpperArm, B::RightForearm),
            Joint::LeftKnee => (B::LeftThigh, B::LeftShank),
            Joint::RightKnee => (B::RightThigh, B::RightShank),
            _ => return None,
        };
        Some(normalize_or_keep(sub(centre(b)?, centre(a)?)))
    };
    let place = |j: Joint,
                 c: &PartCentre,
                 side: f64,
                 up: [f64; 3],
                 axis: Option<[f64; 3]>|
     -> Option<JointEstimate> {
        if c.area_m2 < config.min_area_m2 || !vec3::finite(c.centre_m) {
            return None;
        }
        let o = config.offsets[j as usize];
        let ray = normalize_or_keep(c.centre_m);
        // A limb's visible surface lies off its axis towards the camera, perpendicular to the
        // axis: push along the ray's component normal to the limb (just the ray for a limb
        // seen side-on or when the axis is unknown or nearly along the ray).
        let push = match axis {
            Some(a) if vec3::finite(a) => {
                let perp = sub(ray, scale(a, dot(ray, a)));
                if norm(perp) > 0.3 {
                    normalize_or_keep(perp)
                } else {
                    ray
                }
            }
            _ => ray,
        };
        let mut p = add(c.centre_m, scale(push, o.depth_push_m));
        p = add(p, scale(lateral, side * o.body_m[0]));
        p = add(p, scale(up, o.body_m[1]));
        p = add(p, scale(forward, o.body_m[2]));
        Some(JointEstimate {
            position_m: p,
            confidence: (count_confidence(c, config) * c.agreement).clamp(0.0, 1.0),
        })
    };
    // Elbows and knees: their "up" offset runs along the limb, towards its proximal end (the
    // upper arm, the thigh), so that it follows a raised arm or a bent leg; for a hanging limb
    // that is the body's up. (Along the forearm for the hands was tried: worse on forest
    // labels, whose hand centres are off by more than the correction, in no one direction.)
    let proximal = |j: Joint| -> Option<[f64; 3]> {
        let axis = limb_axis(j)?;
        (vec3::finite(axis) && norm(axis) > 0.5).then(|| scale(axis, -1.0))
    };
    let from_part = |j: Joint, part: B, side: f64| {
        let up_j = proximal(j).unwrap_or(up);
        parts[part as usize].and_then(|c| place(j, &c, side, up_j, limb_axis(j)))
    };

    let mut joints: [Option<JointEstimate>; 15] = [None; 15];
    joints[Joint::Head as usize] = head_c.and_then(|c| place(Joint::Head, &c, 0.0, up, None));
    joints[Joint::Neck as usize] = from_part(Joint::Neck, B::Neck, 0.0);
    let table = [
        (Joint::LeftElbow, B::LeftElbow, -1.0),
        (Joint::RightElbow, B::RightElbow, 1.0),
        (Joint::LeftHand, B::LeftHand, -1.0),
        (Joint::RightHand, B::RightHand, 1.0),
        (Joint::LeftHip, B::LeftHip, -1.0),
        (Joint::RightHip, B::RightHip, 1.0),
        (Joint::LeftKnee, B::LeftKnee, -1.0),
        (Joint::RightKnee, B::RightKnee, 1.0),
        (Joint::LeftFoot, B::LeftFoot, -1.0),
        (Joint::RightFoot, B::RightFoot, 1.0),
    ];
    for (j, part, side) in table {
        joints[j as usize] = from_part(j, part, side);
    }

    // Shoulders: the upper arm's points nearest the neck (the arm/chest boundary).
    let neck_ref = parts[B::Neck as usize].map(|c| c.centre_m).or_else(|| {
        match (parts[B::LeftChest as usize], parts[B::RightChest as usize]) {
            (Some(l), Some(r)) => Some(add(mid(l.centre_m, r.centre_m), scale(up, 0.15))),
            _ => None,
        }
    });
    for (j, arm, side) in [
        (Joint::LeftShoulder, B::LeftUpperArm, -1.0),
        (Joint::RightShoulder, B::RightUpperArm, 1.0),
    ] {
        let (Some(arm_c), Some(neck)) = (parts[arm as usize], neck_ref) else {
            continue;
        };
        let r2 = config.outlier_radius_m * config.outlier_radius_m * 0.64;
        let mut near: Vec<(f64, Wp)> = b[arm as usize]
            .iter()
            .filter(|q| dot(sub(q.p, arm_c.centre_m), sub(q.p, arm_c.centre_m)) < r2)
            .map(|q| (dist(q.p, neck), *q))
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        let total: f64 = near.iter().map(|q| q.1.w).sum();
        let (mut w, mut s) = (0.0, [0.0; 3]);
        for (_, q) in &near {
            if w >= total * config.shoulder_share {
                break;
            }
            w += q.w;
            s = add(s, scale(q.p, q.w));
        }
        if w > 0.0 {
            let c = PartCentre {
                centre_m: scale(s, 1.0 / w),
                ..arm_c
            };
            // the shoulder's "up" offset runs along the upper arm, towards its proximal end
            let axis = normalize_or_keep(sub(c.centre_m, arm_c.centre_m));
            joints[j as usize] = place(j, &c, side, axis, Some(axis));
        }
    }

    // Torso: midway between the shoulders' and the hips' centres.
    let pair = |a: Joint, b: Joint| match (joints[a as usize], joints[b as usize]) {
        (Some(x), Some(y)) => Some((
            mid(x.position_m, y.position_m),
            x.confidence.min(y.confidence),
        )),
        _ => None,
    };
    if let (Some(s), Some(h)) = (
        pair(Joint::LeftShoulder, Joint::RightShoulder),
        pair(Joint::LeftHip, Joint::RightHip),
    ) {
        joints[Joint::Torso as usize] = Some(JointEstimate {
            position_m: {
                let o = config.offsets[Joint::Torso as usize].body_m;
                add(add(mid(s.0, h.0), scale(up, o[1])), scale(forward, o[2]))
            },
            confidence: s.1.min(h.1),
        });
    }
    RawJoints { joints, parts }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::truth::{render_oracle_frame, to_labelled_points};
    use kinect_v1::render::{Pose, RenderOptions, SceneChoice};

    pub(crate) fn options(noise: bool) -> RenderOptions {
        RenderOptions {
            scene: SceneChoice::BodyOnly,
            noise_sigma_raw: if noise { 0.5 } else { 0.0 },
            dropout: if noise { 0.03 } else { 0.0 },
            ..Default::default()
        }
    }

    pub(crate) fn frame(pose: &Pose, noise: bool, index: u64) -> Vec<LabelledPoint> {
        to_labelled_points(&render_oracle_frame(pose, &options(noise), index))
    }

    /// Prints truth − pushed centre in the body frame [outward, up, forward], L/R averaged:
    /// the source of `DEFAULT_OFFSETS[..].body_m`.
    /// Arms raised forward-down 45°: the push perpendicular to the limb keeps the shoulder
    /// and elbow within 1.5 cm (pushing along the ray left the elbow 3.5 cm off).
    #[test]
    fn limb_push_follows_a_raised_arm() {
        let mut pose = Pose::standing(2.5, 0.85);
        for (s, e, h) in [
            (Joint::LeftShoulder, Joint::LeftElbow, Joint::LeftHand),
            (Joint::RightShoulder, Joint::RightElbow, Joint::RightHand),
        ] {
            pose[e] = add(
                pose[s],
                scale(normalize_or_keep([0.0, -0.707, -0.707]), 0.293),
            );
            pose[h] = add(
                pose[e],
                scale(normalize_or_keep([0.0, -0.5, -0.866]), 0.274),
            );
        }
        let raw = estimate_joints(&frame(&pose, false, 0), &JointConfig::default());
        for j in [Joint::LeftShoulder, Joint::LeftElbow] {
            let e = raw.joints[j as usize].unwrap();
            let d = sub(pose[j], e.position_m);
            assert!(norm(d) < 0.015, "{j:?}: truth − estimate {d:?}");
        }
    }

    #[test]
    fn print_offset_calibration() {
        let pose = Pose::standing(2.5, 0.8);
        let pts = frame(&pose, false, 0);
        let mut cfg = JointConfig::default();
        for (j, o) in cfg.offsets.iter_mut().enumerate() {
            // shoulders keep their along-arm offset: the residual printed is what remains
            if j != Joint::LeftShoulder as usize && j != Joint::RightShoulder as usize {
                o.body_m = [0.0; 3];
            }
        }
        let raw = estimate_joints(&pts, &cfg);
        assert!(raw.joints.iter().all(|j| j.is_some()));
        let [up, lateral, forward] = body_frame(&raw.parts, None);
        eprintln!("frame up {up:?} lateral {lateral:?} forward {forward:?}");
        for j in Joint::CANONICAL {
            let Some(e) = raw.joints[j as usize] else {
                eprintln!("{:>15} absent", j.name());
                continue;
            };
            let d = sub(pose[j], e.position_m);
            let side = if j.name().starts_with("left") {
                -1.0
            } else if j.name().starts_with("right") {
                1.0
            } else {
                0.0
            };
            eprintln!(
                "{:>15} out {:+.4} up {:+.4} fwd {:+.4}  |d| {:.4} conf {:.2}",
                j.name(),
                side * dot(d, lateral),
                dot(d, up),
                dot(d, forward),
                norm(d),
                e.confidence
            );
        }
    }

    fn mean_err(pose: &Pose, frames: &[Vec<LabelledPoint>], cfg: &JointConfig) -> f64 {
        let (mut sum, mut n) = (0.0, 0);
        for f in frames {
            for (j, e) in estimate_joints(f, cfg).joints.iter().enumerate() {
                if let Some(e) = e {
                    sum += dist(e.position_m, pose.joints[j]);
                    n += 1;
                }
            }
        }
        sum / n.max(1) as f64
    }

    /// Mean shift (densest-voxel seed) against the weighted median, with and without 20 %
    /// mislabels; the mean-shift default must be no worse on clean labels and better on bad.
    #[test]
    fn mean_shift_beats_median_with_mislabels() {
        let pose = Pose::standing(3.0, 0.85);
        let clean: Vec<_> = (0..3).map(|i| frame(&pose, true, i)).collect();
        let bad: Vec<_> = clean
            .iter()
            .enumerate()
            .map(|(i, f)| crate::fit::tests::corrupted(f.clone(), 0.2, 40 + i as u64))
            .collect();
        let ms = JointConfig::default();
        let med = JointConfig {
            method: CentreMethod::Median,
            ..JointConfig::default()
        };
        let r = [
            mean_err(&pose, &clean, &ms),
            mean_err(&pose, &clean, &med),
            mean_err(&pose, &bad, &ms),
            mean_err(&pose, &bad, &med),
        ];
        eprintln!(
            "mean raw joint error (cm): clean mean-shift {:.2} median {:.2}; 20% mislabelled mean-shift {:.2} median {:.2}",
            r[0] * 100.0,
            r[1] * 100.0,
            r[2] * 100.0,
            r[3] * 100.0
        );
        assert!(r[0] < r[1] + 0.005);
        assert!(r[2] < r[3]);
    }
}
