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

use crate::joints::v3::{add, dot, finite, mid, norm, normalize, scale, sub};
use crate::joints::{JointEstimate, RawJoints};

/// Fitter settings. Angles in degrees.
#[derive(Debug, Clone, PartialEq)]
pub struct FitConfig {
    /// Bone lengths are medians of the samples seen in at least this long from the first frame…
    pub warmup_s: f64,
    /// …and of at least this many samples per bone class (left and right pooled).
    pub warmup_samples: usize,
    /// Both ends of a bone must be at least this confident for its length to be sampled.
    pub sample_min_confidence: f64,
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
    /// A missing joint is predicted for at most this long, then dropped.
    pub bridge_s: f64,
    /// Confidence of a bridged joint is multiplied by this per missing frame.
    pub bridge_decay: f64,
    /// No joint at all for longer than this: the person has gone, everything resets.
    pub reset_gap_s: f64,
    /// A measurement this far from the prediction restarts that joint's filter.
    pub jump_m: f64,
}

impl Default for FitConfig {
    fn default() -> Self {
        FitConfig {
            warmup_s: 2.0,
            warmup_samples: 30,
            sample_min_confidence: 0.5,
            iterations: 4,
            up: [0.0, 1.0, 0.0],
            knee_flexion_deg: [-5.0, 150.0],
            elbow_flexion_max_deg: 150.0,
            head_max_tilt_deg: 60.0,
            thigh_max_elevation_deg: 0.0,
            accel_psd: 0.5,
            measurement_sigma_m: 0.02,
            bridge_s: 0.2,
            bridge_decay: 0.7,
            reset_gap_s: 1.0,
            jump_m: 0.5,
        }
    }
}

/// The fitted skeleton of one frame, `Joint::ALL` order (camera frame, m).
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
        };
    }

    /// One step; returns the smoothed position and its confidence, `None` when dropped.
    fn step(
        &mut self,
        meas: Option<&JointEstimate>,
        dt: f64,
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
        match meas {
            Some(m) => {
                let r = r_of(m.confidence);
                if norm(sub(m.position_m, self.x)) > c.jump_m {
                    self.start(m.position_m, m.confidence, r);
                    return Some((self.x, self.confidence));
                }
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
                if self.missing_s > c.bridge_s {
                    self.live = false;
                    return None;
                }
                // damp the velocity so that a bridged joint does not run away
                self.v = scale(self.v, 0.5);
                self.confidence *= c.bridge_decay;
            }
        }
        Some((self.x, self.confidence))
    }
}

/// Stateful skeleton fitter: feed it one frame of raw joints at a time.
#[derive(Debug, Clone)]
pub struct SkeletonFitter {
    config: FitConfig,
    filters: [JointFilter; 15],
    samples: [Vec<f64>; BONE_CLASSES],
    lengths: [Option<f64>; BONE_CLASSES],
    first_t: Option<f64>,
    last_t: Option<f64>,
    last_seen_t: Option<f64>,
}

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
        normalize(horiz)
    } else {
        normalize(sub(fallback, scale(up, dot(fallback, up))))
    };
    add(scale(horiz, (1.0 - hc * hc).max(0.0).sqrt()), scale(up, hc))
}

impl SkeletonFitter {
    pub fn new(config: FitConfig) -> SkeletonFitter {
        SkeletonFitter {
            config,
            filters: [JointFilter::default(); 15],
            samples: Default::default(),
            lengths: [None; BONE_CLASSES],
            first_t: None,
            last_t: None,
            last_seen_t: None,
        }
    }

    pub fn config(&self) -> &FitConfig {
        &self.config
    }

    /// Forgets everything: filters, bone samples and lengths.
    pub fn reset(&mut self) {
        *self = SkeletonFitter::new(self.config.clone());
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

    /// [`Self::update`] from the joints alone.
    pub fn update_joints(
        &mut self,
        raw: &[Option<JointEstimate>; 15],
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
        for j in 0..15 {
            if let Some((p, c)) = self.filters[j].step(raw[j].as_ref(), dt, &self.config) {
                x[j] = p;
                w[j] = c;
                present[j] = true;
                out.confidence[j] = c;
            }
        }
        let (lh, rh) = (Joint::LeftHip as usize, Joint::RightHip as usize);
        if present[lh] && present[rh] {
            x[PELVIS] = mid(x[lh], x[rh]);
            w[PELVIS] = w[lh].min(w[rh]);
            present[PELVIS] = true;
        }
        self.fit(&mut x, &w, &present);
        for j in 0..15 {
            if present[j] {
                out.joints[j] = Some(x[j]);
            }
        }
        out
    }

    fn sample_bones(&mut self, raw: &[Option<JointEstimate>; 15], t_s: f64) {
        let min_c = self.config.sample_min_confidence;
        let pos = |j: usize| {
            raw[j]
                .filter(|m| m.confidence >= min_c && finite(m.position_m))
                .map(|m| m.position_m)
        };
        let node = |n: usize| {
            if n == PELVIS {
                Some(mid(
                    pos(Joint::LeftHip as usize)?,
                    pos(Joint::RightHip as usize)?,
                ))
            } else {
                pos(n)
            }
        };
        for (a, b, class) in BONES {
            let k = class as usize;
            if self.lengths[k].is_some() {
                continue;
            }
            if let (Some(pa), Some(pb)) = (node(a), node(b)) {
                self.samples[k].push(norm(sub(pb, pa)));
            }
        }
        let elapsed = t_s - self.first_t.unwrap_or(t_s);
        for k in 0..BONE_CLASSES {
            if self.lengths[k].is_none()
                && elapsed >= self.config.warmup_s
                && self.samples[k].len() >= self.config.warmup_samples
            {
                self.lengths[k] = Some(median(&self.samples[k]));
                self.samples[k] = Vec::new();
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
        let up = normalize(c.up);
        let (lh, rh) = (Joint::LeftHip as usize, Joint::RightHip as usize);
        let (ls, rs) = (Joint::LeftShoulder as usize, Joint::RightShoulder as usize);
        let lat = if present[lh] && present[rh] {
            sub(x[rh], x[lh])
        } else if present[ls] && present[rs] {
            sub(x[rs], x[ls])
        } else {
            [1.0, 0.0, 0.0]
        };
        let lateral = normalize(sub(lat, scale(up, dot(lat, up))));
        let forward = crate::joints::v3::cross(up, lateral);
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
                        let thigh = normalize(sub(x[a], x[hip]));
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
                        let upper = normalize(sub(x[a], x[sh]));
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
    let e = normalize(perp);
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
