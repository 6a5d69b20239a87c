//! The simulated subject following an assessment's prompts: it steps onto the board, stands
//! with the quiet-standing sway of [`Sway`](super::Sway), scaled by the condition (more with the
//! eyes closed, more on foam), and leans toward a direction when asked. Produced as it goes (not
//! a whole session ahead), so a prompt changes what comes next. Board and skeleton records only;
//! no dropouts, stalls or accelerometer (docs/assessments.md, "The simulated subject that follows
//! the prompts").

use nalgebra::Matrix2;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::body::{rot_x, rot_y, Body, V3};
use super::posture::{library, min_jerk, Feet, Pose};
use super::rng::{session, stream_rng};
use super::session::{header, SwayModel, G};
use super::tracker::TrackerModel;
use super::{NoiseConfig, SimulationConfig, SimulationError};
use crate::assessment::{Cue, Eyes, Surface};
use crate::posturography::com::{base_of_support, distance_along};
use crate::recording::{BoardSample, CameraPose, Header, Joint, Record, SkeletonFrame};

/// Sway relative to quiet standing with the eyes open on the firm board: more with the eyes
/// closed, more on foam, most on foam with the eyes closed (the order the mCTSIB expects of a
/// healthy adult; the sizes are the simulator's choice, not fitted to data).
pub const SWAY_EYES_CLOSED: f64 = 1.6;
pub const SWAY_FOAM: f64 = 1.8;
pub const SWAY_FOAM_EYES_CLOSED: f64 = 2.8;
/// While holding a lean.
pub const SWAY_LEANING: f64 = 0.6;
/// How far the simulated subject leans: this fraction of the distance from its CoM to the edge
/// of its support (the foot model of `posturography::com`) in the asked direction.
pub const LEAN_FRACTION_OF_SUPPORT: f64 = 0.7;
/// Before following a prompt (a person's reaction to a spoken instruction; longer than the
/// daemon's live lag and a tick, so the source never has produced past the moment a prompt
/// is followed: src/daemon/sources/guided.rs), and the time a lean (or its return) takes.
pub const REACTION_S: f64 = 0.6;
pub const LEAN_MOVE_S: f64 = 1.5;

/// The board's sample interval and the skeleton's (the simulator's means).
const BOARD_INTERVAL_S: f64 = 0.01;
const SKELETON_INTERVAL_S: f64 = 1.0 / 30.0;
/// Empty board before stepping on, and the load ramp.
const EMPTY_S: f64 = 1.0;
const RAMP_S: f64 = 0.5;
/// Step of the central difference for the CoM's acceleration (the CoP).
const FD_STEP: f64 = 0.005;

fn normal(rng: &mut impl Rng) -> f64 {
    rng.sample(StandardNormal)
}

/// A transition of one value: from `a` at `t0` to `b` over `dur`.
#[derive(Debug, Clone, Copy)]
struct Ramp<T> {
    a: T,
    b: T,
    t0: f64,
    dur: f64,
}

impl Ramp<[f64; 2]> {
    fn at(&self, t: f64) -> [f64; 2] {
        let s = min_jerk(((t - self.t0) / self.dur).clamp(0.0, 1.0));
        [
            self.a[0] + s * (self.b[0] - self.a[0]),
            self.a[1] + s * (self.b[1] - self.a[1]),
        ]
    }
}

/// The subject, produced a stretch at a time.
pub struct GuidedSubject {
    body: Body,
    feet: Feet,
    stand: Pose,
    pivot: V3,
    tracker: TrackerModel,
    camera: CameraPose,
    sensor_spacing_mm: [f64; 2],
    noise: NoiseConfig,
    sway: Option<SwayModel>,
    header: Header,
    /// The lean's rotation angles (about board x, about board y), rad.
    lean: Ramp<[f64; 2]>,
    /// The sway's scale (as a one-element ramp).
    sway_scale: Ramp<[f64; 2]>,
    board_rng: ChaCha8Rng,
    frame_rng: ChaCha8Rng,
    board_offsets_kg: [f64; 4],
    next_board_t: f64,
    next_skeleton_t: f64,
}

impl GuidedSubject {
    /// Subject `subject_seed` (the same body as the simulated sessions'), session `seed`
    /// (feet, noise), with realistic noise.
    pub fn new(subject_seed: u64, seed: u64) -> Result<GuidedSubject, SimulationError> {
        let mut config = SimulationConfig::new(seed);
        config.subject_seed = subject_seed;
        let body = Body::generate(subject_seed);
        let feet = Feet::sample(&mut stream_rng(seed, session::FEET), &body);
        let (_, stand) = library(&mut stream_rng(seed, session::POSTURES), 1, &body, &feet)
            .map_err(SimulationError::Posture)?
            .remove(0);
        let pivot = feet.pivot(&[0.0, 0.0]);
        let lever = (stand.com.z - body.foot_height).max(0.3);
        let noise = config.noise.clone();
        let sway = noise
            .sway
            .as_ref()
            .map(|s| SwayModel::generate(seed, s, lever));
        let tracker = TrackerModel::generate(subject_seed, &noise);
        let mut orng = stream_rng(seed, session::BOARD_OFFSET);
        let board_offsets_kg = match &noise.board_offset {
            Some(o) => std::array::from_fn(|_| normal(&mut orng) * o.sd_kg),
            None => [0.0; 4],
        };
        let header = header(&config, &body, format!("sim-{subject_seed}"));
        Ok(GuidedSubject {
            camera: config.camera_pose,
            sensor_spacing_mm: config.sensor_spacing_mm,
            body,
            feet,
            stand,
            pivot,
            tracker,
            noise,
            sway,
            header,
            lean: Ramp {
                a: [0.0; 2],
                b: [0.0; 2],
                t0: 0.0,
                dur: 1.0,
            },
            sway_scale: Ramp {
                a: [1.0; 2],
                b: [1.0; 2],
                t0: 0.0,
                dur: 1.0,
            },
            board_rng: stream_rng(seed, session::BOARD_NOISE),
            frame_rng: stream_rng(seed, session::FRAME_NOISE),
            board_offsets_kg,
            next_board_t: 0.0,
            next_skeleton_t: EMPTY_S,
        })
    }

    /// The recording header its records belong under (subject, board, camera).
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// The CoM of the un-swayed stance leaned by `angles`, m.
    fn leaned_com(&self, angles: [f64; 2]) -> V3 {
        let rot = rot_x(angles[0]) * rot_y(angles[1]);
        self.pivot + rot * (self.stand.com - self.pivot)
    }

    /// The lean angles that move the CoM's ground projection by `d` (m): Newton on the
    /// rotation, from the numerical Jacobian.
    fn lean_angles(&self, d: [f64; 2]) -> [f64; 2] {
        let c0 = self.leaned_com([0.0; 2]);
        let target = [c0.x + d[0], c0.y + d[1]];
        let mut a = [0.0; 2];
        for _ in 0..8 {
            let c = self.leaned_com(a);
            let r = [target[0] - c.x, target[1] - c.y];
            let h = 1e-6;
            let cx = self.leaned_com([a[0] + h, a[1]]);
            let cy = self.leaned_com([a[0], a[1] + h]);
            let j = Matrix2::new(
                (cx.x - c.x) / h,
                (cy.x - c.x) / h,
                (cx.y - c.y) / h,
                (cy.y - c.y) / h,
            );
            let Some(inv) = j.try_inverse() else { break };
            let step = inv * nalgebra::Vector2::new(r[0], r[1]);
            a = [a[0] + step.x, a[1] + step.y];
        }
        a
    }

    /// How far the CoM can go toward the unit direction `u` inside the support, m.
    pub fn support_distance_m(&self, u: [f64; 2]) -> f64 {
        let feet = self.feet.ground.map(|f| Some([f.x, f.y]));
        let half = [
            self.sensor_spacing_mm[0] / 2000.0,
            self.sensor_spacing_mm[1] / 2000.0,
        ];
        let c = self.stand.com;
        base_of_support(&feet, self.body.height, half)
            .map(|p| distance_along((c.x, c.y), (u[0], u[1]), &p))
            .filter(|d| d.is_finite())
            .unwrap_or(0.0)
    }

    /// The subject hears a prompt at `t` (sample time) and follows it after a reaction time.
    pub fn cue(&mut self, t: f64, cue: Cue) {
        let t0 = t + REACTION_S;
        let scale = match cue {
            Cue::Stand {
                eyes: Eyes::Open,
                surface: Surface::Firm,
            }
            | Cue::Rest => 1.0,
            Cue::Stand {
                eyes: Eyes::Closed,
                surface: Surface::Firm,
            } => SWAY_EYES_CLOSED,
            Cue::Stand {
                eyes: Eyes::Open,
                surface: Surface::Foam,
            } => SWAY_FOAM,
            Cue::Stand {
                eyes: Eyes::Closed,
                surface: Surface::Foam,
            } => SWAY_FOAM_EYES_CLOSED,
            Cue::Lean { .. } => SWAY_LEANING,
        };
        let target = match cue {
            Cue::Lean { direction } => {
                let u = direction.unit();
                let d = LEAN_FRACTION_OF_SUPPORT * self.support_distance_m(u);
                self.lean_angles([u[0] * d, u[1] * d])
            }
            _ => [0.0; 2],
        };
        self.lean = Ramp {
            a: self.lean.at(t0),
            b: target,
            t0,
            dur: LEAN_MOVE_S,
        };
        self.sway_scale = Ramp {
            a: self.sway_scale.at(t0),
            b: [scale; 2],
            t0,
            dur: 1.0,
        };
    }

    fn rotation(&self, t: f64) -> nalgebra::Matrix3<f64> {
        let lean = self.lean.at(t);
        let scale = self.sway_scale.at(t)[0];
        let (ap, ml) = self.sway.as_ref().map_or((0.0, 0.0), |s| s.angles(t));
        rot_x(lean[0] + scale * ap) * rot_y(lean[1] + scale * ml)
    }

    fn com(&self, t: f64) -> V3 {
        self.pivot + self.rotation(t) * (self.stand.com - self.pivot)
    }

    /// The centre of pressure, m: CoM − (z/g)·a, the inverted pendulum (as the sessions').
    fn cop(&self, t: f64) -> [f64; 2] {
        let (c0, cm, cp) = (self.com(t), self.com(t - FD_STEP), self.com(t + FD_STEP));
        let a = (cp - c0 * 2.0 + cm) / (FD_STEP * FD_STEP);
        let k = c0.z / G;
        [c0.x - k * a.x, c0.y - k * a.y]
    }

    fn load_fraction(t: f64) -> f64 {
        if t < EMPTY_S {
            0.0
        } else {
            min_jerk(((t - EMPTY_S) / RAMP_S).min(1.0))
        }
    }

    /// Every record before `until_t` not produced yet, in time order.
    pub fn advance(&mut self, until_t: f64, out: &mut Vec<Record>) {
        let (sx, sy) = (
            self.sensor_spacing_mm[0] / 1000.0,
            self.sensor_spacing_mm[1] / 1000.0,
        );
        while self.next_board_t < until_t || self.next_skeleton_t < until_t {
            if self.next_board_t <= self.next_skeleton_t {
                let t = self.next_board_t;
                let load = self.body.mass * Self::load_fraction(t);
                let mut kg = [0.0; 4];
                if load > 0.0 {
                    let [x, y] = self.cop(t);
                    let (px, py) = (0.5 + x / sx, 0.5 + y / sy);
                    kg = [
                        load * px * py,
                        load * px * (1.0 - py),
                        load * (1.0 - px) * py,
                        load * (1.0 - px) * (1.0 - py),
                    ];
                }
                for (k, o) in kg.iter_mut().zip(self.board_offsets_kg) {
                    *k += o;
                    if let Some(n) = &self.noise.board_noise {
                        *k += normal(&mut self.board_rng) * n.sd_kg;
                    }
                }
                out.push(Record::Board(BoardSample::new(t, kg)));
                self.next_board_t += BOARD_INTERVAL_S;
            } else {
                let t = self.next_skeleton_t;
                let rot = self.rotation(t);
                let pose = self.stand.rotated_about(&self.pivot, &rot);
                let seen = self.tracker.observe(&pose.joints, &self.camera);
                let mut rec = SkeletonFrame::empty(t);
                for (i, joint) in Joint::CANONICAL.iter().enumerate() {
                    let mut p = [seen[i].x, seen[i].y, seen[i].z];
                    if let Some(f) = &self.noise.frame_noise {
                        for (v, sd) in p.iter_mut().zip([f.sd_x_m, f.sd_y_m, f.sd_z_m]) {
                            *v += normal(&mut self.frame_rng) * sd;
                        }
                    }
                    rec.set_joint(*joint, p);
                    rec.confidence[joint.index()] = Some(1.0);
                }
                out.push(Record::Skeleton(Box::new(rec)));
                self.next_skeleton_t += SKELETON_INTERVAL_S;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assessment::Direction;

    fn com_path(s: &mut GuidedSubject, from: f64, to: f64) -> Vec<V3> {
        let mut out = Vec::new();
        let mut t = from;
        while t < to {
            out.push(s.com(t));
            t += 0.05;
        }
        out
    }

    #[test]
    fn the_guided_subject_leans_where_it_is_asked_and_sways_more_eyes_closed() {
        let mut s = GuidedSubject::new(1, 1).unwrap();
        let c0 = s.com(3.0);
        s.cue(
            5.0,
            Cue::Lean {
                direction: Direction::Forward,
            },
        );
        let c = s.com(5.0 + REACTION_S + LEAN_MOVE_S + 0.5);
        let want = LEAN_FRACTION_OF_SUPPORT * s.support_distance_m([0.0, 1.0]);
        assert!(want > 0.05, "{want}");
        // forward by the asked distance (the sway adds at most a few mm)
        assert!(
            ((c.y - c0.y) - want).abs() < 0.01,
            "{} vs {want}",
            c.y - c0.y
        );
        assert!((c.x - c0.x).abs() < 0.01);
        s.cue(
            10.0,
            Cue::Lean {
                direction: Direction::Left,
            },
        );
        let c = s.com(10.0 + REACTION_S + LEAN_MOVE_S + 0.5);
        assert!(c.x - c0.x < -0.03, "{}", c.x - c0.x);
        s.cue(
            15.0,
            Cue::Stand {
                eyes: Eyes::Open,
                surface: Surface::Firm,
            },
        );
        let spread = |p: &[V3]| {
            let n = p.len() as f64;
            let m = p.iter().map(|c| c.y).sum::<f64>() / n;
            (p.iter().map(|c| (c.y - m).powi(2)).sum::<f64>() / n).sqrt()
        };
        let eo = spread(&com_path(&mut s, 20.0, 50.0));
        s.cue(
            50.0,
            Cue::Stand {
                eyes: Eyes::Closed,
                surface: Surface::Firm,
            },
        );
        let ec = spread(&com_path(&mut s, 52.0, 82.0));
        assert!(ec > 1.3 * eo, "eyes closed {ec} vs open {eo}");
        // records come in time order, the board at 100 Hz with the subject's weight
        let mut out = Vec::new();
        s.advance(3.0, &mut out);
        assert!(out.windows(2).all(|w| w[0].t() <= w[1].t()));
        let last = out.iter().rev().find_map(|r| match r {
            Record::Board(b) => Some(b.kg.iter().sum::<f64>()),
            _ => None,
        });
        assert!((last.unwrap() - s.body.mass).abs() < 1.0);
    }
}
