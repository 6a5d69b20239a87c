//! The session: timeline, the moving body, and the four record streams.

use std::f64::consts::PI;

use rand::Rng;
use rand_distr::StandardNormal;

use crate::recording::{
    AccelSample, BoardInfo, BoardSample, CameraInfo, Header, Joint, Mark, Record, SkeletonFrame,
    Subject, SubjectFaces,
};

use super::body::*;
use super::posture::{self, balanced_pose, blend, min_jerk, Feet, Pose, PostureSpec};
use super::rng::{session, stream_rng};
use super::tracker::TrackerModel;
use super::truth::{joint_map, true_subject, true_tracker};
use super::{
    Settling, SimulatedSession, SimulationConfig, SimulationError, Sway, TrueCamera, TrueFeet,
    TruePosture, Truth, TRUTH_FORMAT, TRUTH_VERSION,
};

/// Gravity used by the inverted-pendulum CoP relation and the accelerometer (m/s²).
pub(crate) const G: f64 = 9.81;
/// Step of the central difference that gives the CoM acceleration (s).
const FD_STEP: f64 = 0.005;

fn uniform(rng: &mut impl Rng, [lo, hi]: [f64; 2]) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

fn normal(rng: &mut impl Rng) -> f64 {
    rng.sample(StandardNormal)
}

/// When things happen.
#[derive(Debug, Clone)]
struct Timeline {
    t_on: f64,
    ramp: f64,
    holds: Vec<(f64, f64)>,
    final_end: f64,
    t_off_start: f64,
    t_off: f64,
    t_end: f64,
}

/// What the body is doing at an instant: still in posture k (index K is the final standing), or
/// between two postures.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Still(usize),
    Moving(usize, usize, f64),
}

impl Timeline {
    fn build(config: &SimulationConfig, count: usize) -> Timeline {
        let tc = &config.timing;
        let mut rng = stream_rng(config.seed, session::TIMING);
        let t_on = tc.empty_board_s * uniform(&mut rng, [0.9, 1.1]);
        let mut start = t_on + tc.ramp_s + tc.settle_s * uniform(&mut rng, [0.8, 1.2]);
        let mut holds = Vec::with_capacity(count);
        for k in 0..count {
            let end = start + uniform(&mut rng, tc.hold_s);
            holds.push((start, end));
            if k + 1 < count {
                start = end + uniform(&mut rng, tc.transition_s).max(0.05);
            }
        }
        let last_end = holds[count - 1].1;
        let final_end = last_end + uniform(&mut rng, tc.transition_s).max(0.05);
        let t_off_start = final_end + tc.settle_s * uniform(&mut rng, [0.8, 1.2]);
        let t_off = t_off_start + tc.ramp_s;
        let t_end = t_off + 0.5 * tc.empty_board_s * uniform(&mut rng, [0.9, 1.1]);
        Timeline {
            t_on,
            ramp: tc.ramp_s,
            holds,
            final_end,
            t_off_start,
            t_off,
            t_end,
        }
    }

    /// Fraction of the body weight on the board.
    fn load_fraction(&self, t: f64) -> f64 {
        if t < self.t_on || t >= self.t_off {
            0.0
        } else if t < self.t_on + self.ramp {
            min_jerk((t - self.t_on) / self.ramp)
        } else if t < self.t_off_start {
            1.0
        } else {
            1.0 - min_jerk((t - self.t_off_start) / self.ramp)
        }
    }

    fn phase(&self, t: f64) -> Phase {
        let n = self.holds.len();
        if t <= self.holds[0].0 {
            return Phase::Still(0);
        }
        let k = self.holds.partition_point(|h| h.0 <= t) - 1;
        let (_, end) = self.holds[k];
        if t <= end {
            Phase::Still(k)
        } else if k + 1 < n {
            let next = self.holds[k + 1].0;
            Phase::Moving(k, k + 1, (t - end) / (next - end))
        } else if t < self.final_end {
            Phase::Moving(k, n, (t - end) / (self.final_end - end))
        } else {
            Phase::Still(n)
        }
    }
}

/// Quiet-standing sway: rotation angles about the board x (AP) and y (ML) axes through the ankles.
#[derive(Debug, Clone)]
pub(super) struct SwayModel {
    /// (amplitude rad, angular frequency rad/s, phase) per component.
    ap: Vec<(f64, f64, f64)>,
    ml: Vec<(f64, f64, f64)>,
}

impl SwayModel {
    pub(super) fn generate(seed: u64, s: &Sway, lever: f64) -> SwayModel {
        let mut rng = stream_rng(seed, session::SWAY);
        let mut axis = |rms: f64| {
            let mut c: Vec<(f64, f64, f64)> = (0..s.components)
                .map(|_| {
                    let f = (s.f_min_hz.ln()
                        + (s.f_max_hz.ln() - s.f_min_hz.ln()) * rng.random::<f64>())
                    .exp();
                    (1.0 / f, 2.0 * PI * f, 2.0 * PI * rng.random::<f64>())
                })
                .collect();
            let now = (c.iter().map(|x| x.0 * x.0).sum::<f64>() / 2.0).sqrt();
            for x in &mut c {
                x.0 *= rms / now / lever;
            }
            c
        };
        let ap = axis(s.ap_rms_m);
        let ml = axis(s.ml_rms_m);
        SwayModel { ap, ml }
    }

    /// The sway's rotation angles about the board x and y axes at `t`, rad.
    pub(super) fn angles(&self, t: f64) -> (f64, f64) {
        let sum =
            |c: &[(f64, f64, f64)]| c.iter().map(|(a, w, p)| a * (w * t + p).sin()).sum::<f64>();
        (sum(&self.ap), sum(&self.ml))
    }
}

/// The settling bump of each hold: its start (s) and its peak CoM excursion (m, board x and y),
/// as rotation angles about the ankles.
#[derive(Debug, Clone)]
struct SettlingModel {
    /// (start s, angle about board x rad, angle about board y rad) per hold, in time order.
    bumps: Vec<(f64, f64, f64)>,
    time_constant_s: f64,
}

impl SettlingModel {
    fn generate(seed: u64, s: &Settling, starts: &[f64], lever: f64) -> SettlingModel {
        let mut rng = stream_rng(seed, session::SETTLING);
        let bumps = starts
            .iter()
            .map(|&t0| {
                // AP excursion y comes from a rotation about x (y = −lever·angle for a small
                // rotation), ML x from one about y; the signs are random either way.
                let ap = normal(&mut rng) * s.peak_sd_m / lever;
                let ml = normal(&mut rng) * s.peak_sd_m / lever;
                (t0, ap, ml)
            })
            .collect();
        SettlingModel {
            bumps,
            time_constant_s: s.time_constant_s,
        }
    }

    /// The rotation angles about board x and y at `t`, rad: the bump of the hold it is in.
    fn angles(&self, t: f64) -> (f64, f64) {
        let k = self.bumps.partition_point(|b| b.0 <= t);
        if k == 0 {
            return (0.0, 0.0);
        }
        let (t0, ap, ml) = self.bumps[k - 1];
        let x = (t - t0) / self.time_constant_s;
        // (s/2τ)²·e^(2 − s/τ): 0 with zero slope at s = 0, 1 at s = 2τ
        let bump = 0.25 * x * x * (2.0 - x).exp();
        (ap * bump, ml * bump)
    }
}

/// The moving body.
struct Track {
    body: Body,
    feet: Feet,
    /// The postures, then the final standing.
    specs: Vec<PostureSpec>,
    /// Their balanced, un-swayed bodies.
    poses: Vec<Pose>,
    timeline: Timeline,
    sway: Option<SwayModel>,
    settling: Option<SettlingModel>,
}

impl Track {
    /// The un-swayed balanced body and the feet's lift at `t`.
    fn base(&self, t: f64) -> Result<(Pose, [f64; 2]), SimulationError> {
        match self.timeline.phase(t) {
            Phase::Still(k) => Ok((self.poses[k].clone(), self.specs[k].lift)),
            Phase::Moving(a, b, tau) => {
                let spec = blend(&self.specs[a], &self.specs[b], tau);
                let pose = balanced_pose(&self.body, &self.feet, &spec).map_err(|r| {
                    SimulationError::Posture(format!(
                        "cannot balance the transition from posture {a} at t = {t:.3} s (residual {r:e} m)"
                    ))
                })?;
                Ok((pose, spec.lift))
            }
        }
    }

    /// The true (swayed) body at `t`.
    fn pose(&self, t: f64) -> Result<Pose, SimulationError> {
        let (pose, lift) = self.base(t)?;
        if self.sway.is_none() && self.settling.is_none() {
            return Ok(pose);
        }
        let (sway_ap, sway_ml) = self.sway.as_ref().map_or((0.0, 0.0), |s| s.angles(t));
        let (settle_ap, settle_ml) = self.settling.as_ref().map_or((0.0, 0.0), |s| s.angles(t));
        let rotation = rot_x(sway_ap + settle_ap) * rot_y(sway_ml + settle_ml);
        Ok(pose.rotated_about(&self.feet.pivot(&lift), &rotation))
    }

    /// The centre of pressure: CoP_xy = CoM_xy − (z_CoM / g)·a_CoM_xy, a_CoM by central difference.
    fn cop(&self, t: f64) -> Result<[f64; 2], SimulationError> {
        let c0 = self.pose(t)?.com;
        let cm = self.pose(t - FD_STEP)?.com;
        let cp = self.pose(t + FD_STEP)?.com;
        let a = (cp - c0 * 2.0 + cm) / (FD_STEP * FD_STEP);
        let k = c0.z / G;
        Ok([c0.x - k * a.x, c0.y - k * a.y])
    }
}

/// The subject's true whole-body CoM at each of `times` (s), board frame, m: the same body the
/// session of `config` simulates (sway and settling included), for per-sample error checks.
pub fn true_com_m(
    config: &SimulationConfig,
    times: &[f64],
) -> Result<Vec<[f64; 3]>, SimulationError> {
    config.validate()?;
    let track = Track::build(config)?;
    times
        .iter()
        .map(|&t| track.pose(t).map(|p| [p.com.x, p.com.y, p.com.z]))
        .collect()
}

/// Produces a synthetic session with its truth. Deterministic: the same config gives identical
/// records.
pub fn simulate(config: &SimulationConfig) -> Result<SimulatedSession, SimulationError> {
    config.validate()?;
    let tracker = TrackerModel::generate(config.subject_seed, &config.noise);
    let track = Track::build(config)?;
    let mut records = Vec::new();
    let board_offset_kg = board_records(config, &track, &mut records)?;
    skeleton_records(config, &track, &tracker, &mut records)?;
    let accel_bias_mps2 = accel_records(config, &track.timeline, &mut records);
    let postures = posture_marks(&track, &mut records);
    records.sort_by(|a, b| a.t().total_cmp(&b.t()));
    let id = format!("sim-{}", config.subject_seed);
    let header = header(config, &track.body, id.clone());
    let g = track.feet.ground;
    let camera = config.camera_pose;
    let tl = &track.timeline;
    let truth = Truth {
        format: TRUTH_FORMAT.to_string(),
        version: TRUTH_VERSION,
        seed: config.seed,
        subject_seed: config.subject_seed,
        subject: true_subject(&track.body, id),
        reduced_parameters_m: track.body.reduced_parameters(),
        per_side_parameters_m: track.body.per_side_parameters(),
        camera_pose: TrueCamera {
            rotation: camera.rotation,
            translation_m: camera.translation_m,
        },
        sensor_spacing_mm: config.sensor_spacing_mm,
        feet: TrueFeet {
            left_foot_m: [g[0].x, g[0].y, g[0].z],
            right_foot_m: [g[1].x, g[1].y, g[1].z],
        },
        tracker: true_tracker(&tracker),
        board_offset_kg,
        accel_bias_mps2,
        noise: config.noise.clone(),
        timing: config.timing.clone(),
        subject_on_s: tl.t_on,
        subject_off_s: tl.t_off,
        postures,
    };
    Ok(SimulatedSession {
        header,
        records,
        truth,
    })
}

impl Track {
    /// The subject's body and feet, the posture library (then the final standing), the
    /// timeline and the sway.
    fn build(config: &SimulationConfig) -> Result<Track, SimulationError> {
        let body = Body::generate(config.subject_seed);
        let feet = Feet::sample(&mut stream_rng(config.seed, session::FEET), &body);
        let lib = posture::library_of(
            &mut stream_rng(config.seed, session::POSTURES),
            config.postures,
            config.requests.as_deref(),
            &body,
            &feet,
        )
        .map_err(SimulationError::Posture)?;
        let count = lib.len();
        let (mut specs, mut poses): (Vec<_>, Vec<_>) = lib.into_iter().unzip();
        let mut last = specs[0].clone();
        last.label = "standing, arms down (end)".to_string();
        specs.push(last);
        poses.push(poses[0].clone());
        let timeline = Timeline::build(config, count);
        let lever = (poses[0].com.z - body.foot_height).max(0.3);
        let sway = config
            .noise
            .sway
            .as_ref()
            .map(|s| SwayModel::generate(config.seed, s, lever));
        // A bump where the load has just come on, and at the start of every later hold and
        // of the final standing.
        let settling = config.noise.settling.as_ref().map(|s| {
            let mut starts = vec![timeline.t_on + timeline.ramp];
            starts.extend(timeline.holds.iter().skip(1).map(|h| h.0));
            starts.push(timeline.final_end);
            SettlingModel::generate(config.seed, s, &starts, lever)
        });
        Ok(Track {
            body,
            feet,
            specs,
            poses,
            timeline,
            sway,
            settling,
        })
    }
}

/// The board's samples, ~100 Hz; returns the sensors' offsets (kg).
fn board_records(
    config: &SimulationConfig,
    track: &Track,
    records: &mut Vec<Record>,
) -> Result<[f64; 4], SimulationError> {
    let noise = &config.noise;
    let tl = &track.timeline;
    let tc = &config.timing;
    let mut trng = stream_rng(config.seed, session::BOARD_TIMES);
    let mut orng = stream_rng(config.seed, session::BOARD_OFFSET);
    let mut nrng = stream_rng(config.seed, session::BOARD_NOISE);
    let offsets: [f64; 4] = match &noise.board_offset {
        Some(o) => std::array::from_fn(|_| normal(&mut orng) * o.sd_kg),
        None => [0.0; 4],
    };
    let sx = config.sensor_spacing_mm[0] / 1000.0;
    let sy = config.sensor_spacing_mm[1] / 1000.0;
    let mean = tc.board_interval_s;
    let mut t = mean * trng.random::<f64>();
    while t < tl.t_end {
        let f = tl.load_fraction(t);
        let mut kg = [0.0; 4];
        if f > 0.0 {
            let load = track.body.mass * f;
            let [x, y] = track.cop(t)?;
            let px = 0.5 + x / sx;
            let py = 0.5 + y / sy;
            kg = [
                load * px * py,
                load * px * (1.0 - py),
                load * (1.0 - px) * py,
                load * (1.0 - px) * (1.0 - py),
            ];
        }
        for (k, o) in kg.iter_mut().zip(offsets) {
            *k += o;
        }
        if let Some(n) = &noise.board_noise {
            for k in &mut kg {
                *k += normal(&mut nrng) * n.sd_kg;
            }
        }
        records.push(Record::Board(BoardSample::new(t, kg)));
        let long = trng.random_bool(tc.board_long_gap_probability);
        let step =
            (mean + normal(&mut trng) * tc.board_interval_sd_s).clamp(0.6 * mean, 1.6 * mean);
        t += if long { 2.0 * mean } else { step };
    }
    Ok(offsets)
}

/// Skeleton frames, 30 Hz with skips (≈ 24 Hz), jitter and stalls, while the subject is on.
fn skeleton_records(
    config: &SimulationConfig,
    track: &Track,
    tracker: &TrackerModel,
    records: &mut Vec<Record>,
) -> Result<(), SimulationError> {
    let noise = &config.noise;
    let tl = &track.timeline;
    let camera = config.camera_pose;
    let tc = &config.timing;
    let mut srng = stream_rng(config.seed, session::SKELETON_TIMES);
    let mut frng = stream_rng(config.seed, session::FRAME_NOISE);
    let mut drng = stream_rng(config.seed, session::DROPOUTS);
    let frame = 1.0 / 30.0;
    // Limb losses: (start, end, limb 0..4 = left arm, right arm, left leg, right leg).
    let mut losses = Vec::new();
    if let Some(d) = &noise.dropouts {
        let mut t = tl.t_on;
        loop {
            t += -d.limb_loss_mean_interval_s * (1.0 - drng.random::<f64>()).ln();
            if t >= tl.t_off {
                break;
            }
            let len = uniform(&mut drng, [d.limb_loss_min_s, d.limb_loss_max_s]);
            losses.push((t, t + len, drng.random_range(0..4usize)));
        }
    }
    const LIMBS: [[usize; 2]; 4] = [
        [L_ELBOW, L_HAND],
        [R_ELBOW, R_HAND],
        [L_KNEE, L_FOOT],
        [R_KNEE, R_FOOT],
    ];
    let mut dev = tl.t_on + frame * srng.random::<f64>();
    let mut next_stall = tl.t_on + uniform(&mut srng, tc.stall_every_s);
    let mut last_t = f64::NEG_INFINITY;
    loop {
        if dev >= next_stall {
            dev += uniform(&mut srng, tc.stall_s);
            next_stall += uniform(&mut srng, tc.stall_every_s);
        }
        let sd = tc.skeleton_jitter_sd_s;
        let jitter = (normal(&mut srng) * sd).clamp(-3.0 * sd, 3.0 * sd);
        let t = (dev + jitter).max(last_t + 1e-4).max(tl.t_on);
        let k = if srng.random_bool(tc.skeleton_double_probability) {
            2.0
        } else {
            1.0
        };
        dev += k * frame;
        if t > tl.t_off {
            break;
        }
        last_t = t;
        let pose = track.pose(t)?;
        let seen = tracker.observe(&pose.joints, &camera);
        let mut rec = SkeletonFrame::empty(t);
        let mut scale = 1.0;
        let mut noise_xyz = [[0.0; 3]; N_JOINTS];
        if let Some(f) = &noise.frame_noise {
            if frng.random_bool(f.noisy_frame_probability) {
                scale = f.noisy_frame_scale;
            }
            for n in &mut noise_xyz {
                *n = [
                    normal(&mut frng) * f.sd_x_m * scale,
                    normal(&mut frng) * f.sd_y_m * scale,
                    normal(&mut frng) * f.sd_z_m * scale,
                ];
            }
        }
        let mut present = [true; N_JOINTS];
        if let Some(d) = &noise.dropouts {
            for p in &mut present {
                *p = !drng.random_bool(d.joint_probability);
            }
            for &(a, b, limb) in &losses {
                if t >= a && t < b {
                    for j in LIMBS[limb] {
                        present[j] = false;
                    }
                }
            }
        }
        for (i, joint) in Joint::CANONICAL.iter().enumerate() {
            if present[i] {
                let p = seen[i];
                let n = noise_xyz[i];
                rec.set_joint(*joint, [p.x + n[0], p.y + n[1], p.z + n[2]]);
                rec.confidence[joint.index()] = Some(1.0 / scale);
            }
        }
        records.push(Record::Skeleton(Box::new(rec)));
    }
    Ok(())
}

/// The accelerometer, ~10 Hz, the whole session; returns its bias (m/s²).
fn accel_records(config: &SimulationConfig, tl: &Timeline, records: &mut Vec<Record>) -> [f64; 3] {
    let noise = &config.noise;
    let camera = config.camera_pose;
    let mut trng = stream_rng(config.seed, session::ACCEL_TIMES);
    let mut nrng = stream_rng(config.seed, session::ACCEL_NOISE);
    let g = camera.gravity_in_camera(G);
    let bias: [f64; 3] = match &noise.accel_noise {
        Some(a) => std::array::from_fn(|_| normal(&mut nrng) * a.bias_sd_mps2),
        None => [0.0; 3],
    };
    let mean = config.timing.accel_interval_s;
    let mut t = mean * trng.random::<f64>();
    while t < tl.t_end {
        let mut v = [g[0] + bias[0], g[1] + bias[1], g[2] + bias[2]];
        if let Some(a) = &noise.accel_noise {
            for x in &mut v {
                *x += normal(&mut nrng) * a.sd_mps2;
            }
        }
        records.push(Record::Accel(AccelSample {
            t,
            mps2: v,
            device_t: None,
        }));
        t += (mean + normal(&mut trng) * 0.003).clamp(0.5 * mean, 1.5 * mean);
    }
    bias
}

/// A mark at the start of each posture, and each posture's truth.
fn posture_marks(track: &Track, records: &mut Vec<Record>) -> Vec<TruePosture> {
    let tl = &track.timeline;
    let count = tl.holds.len();
    let mut postures = Vec::with_capacity(count);
    for k in 0..count {
        let (t_start, t_end) = tl.holds[k];
        let spec = &track.specs[k];
        records.push(Record::Mark(Mark {
            t: t_start,
            label: format!("posture {k}: {}", spec.label),
        }));
        let pose = &track.poses[k];
        postures.push(TruePosture {
            index: k,
            label: spec.label.clone(),
            t_start,
            t_end,
            stance: if spec.lift[0] > 0.0 {
                "right"
            } else if spec.lift[1] > 0.0 {
                "left"
            } else {
                "both"
            }
            .to_string(),
            com_m: [pose.com.x, pose.com.y, pose.com.z],
            joints_board_m: joint_map(&pose.joints, None),
        });
    }
    postures
}

/// The recording's header: the subject as a tester would note them, the board, the camera.
pub(super) fn header(config: &SimulationConfig, body: &Body, id: String) -> Header {
    let mut header = Header::new();
    header.started_at = Some(config.started_at.clone());
    header.subject = Subject {
        id: Some(id),
        height_m: Some((body.height * 100.0).round() / 100.0),
        mass_kg: Some((body.mass * 10.0).round() / 10.0),
        sex: Some(body.sex),
        birth_year: Some(body.birth_year),
    };
    header.board = BoardInfo {
        sensor_spacing_mm: config.sensor_spacing_mm,
        subject_faces: SubjectFaces::Top,
    };
    header.camera = CameraInfo {
        pose_in_board: Some(config.camera_pose),
    };
    header
}
