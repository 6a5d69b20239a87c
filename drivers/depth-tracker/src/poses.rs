//! Varied standing postures for calibrating and evaluating the joint stage on rendered depth
//! (test support; also used by the benches).
//!
//! A [`Posture`] is a set of segment angles applied to [`Pose::standing`], keeping its
//! segment lengths: legs spread (abduction) and flexed (thigh forward, shank back: knee
//! flexion twice the thigh angle), the upper body (everything above the hips) leaned about
//! the mid-hip point, arms rotated about the shoulders (forward flexion, then abduction) with
//! the elbow flexed in the arm's sagittal plane. The whole body is then lowered or raised so
//! that the lower foot stays at its standing height (on the board).
//!
//! Camera frame: +y up, +z away from the camera, +x the subject's right; the subject faces
//! the camera, so the subject's "forward" is −z.

use kinect_v1::render::{Joint, Pose};

use sesc_types::vec3::{add, mid, sub};

/// One arm: angles in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ArmAngles {
    /// Forward flexion at the shoulder (0 hanging, 90 horizontal towards the camera).
    pub flexion_deg: f64,
    /// Abduction (sideways, away from the body), applied after the flexion.
    pub abduction_deg: f64,
    /// Extra elbow flexion (the forearm rotated forward relative to the upper arm).
    pub elbow_deg: f64,
}

/// One leg: angles in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LegAngles {
    /// Knee flexion: the thigh goes forward by half of it, the shank back by half.
    pub knee_deg: f64,
    /// Abduction (the foot sideways, away from the other).
    pub abduction_deg: f64,
}

/// A standing posture and where it is seen from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Posture {
    pub name: &'static str,
    /// Feet in front of the camera (m), as in [`Pose::standing`].
    pub distance_m: f64,
    pub camera_height_m: f64,
    /// Upper body leaned forward (towards the camera), degrees.
    pub lean_forward_deg: f64,
    /// Upper body leaned to the subject's right, degrees.
    pub lean_right_deg: f64,
    pub left_arm: ArmAngles,
    pub right_arm: ArmAngles,
    pub left_leg: LegAngles,
    pub right_leg: LegAngles,
}

impl Posture {
    /// Quiet standing (the angles of [`Pose::standing`]).
    pub const fn quiet(name: &'static str, distance_m: f64, camera_height_m: f64) -> Posture {
        Posture {
            name,
            distance_m,
            camera_height_m,
            lean_forward_deg: 0.0,
            lean_right_deg: 0.0,
            left_arm: ArmAngles {
                flexion_deg: 0.0,
                abduction_deg: 0.0,
                elbow_deg: 0.0,
            },
            right_arm: ArmAngles {
                flexion_deg: 0.0,
                abduction_deg: 0.0,
                elbow_deg: 0.0,
            },
            left_leg: LegAngles {
                knee_deg: 0.0,
                abduction_deg: 0.0,
            },
            right_leg: LegAngles {
                knee_deg: 0.0,
                abduction_deg: 0.0,
            },
        }
    }

    /// Both arms the same.
    pub fn arms(self, a: ArmAngles) -> Posture {
        Posture {
            left_arm: a,
            right_arm: a,
            ..self
        }
    }

    /// Both legs the same.
    pub fn legs(self, l: LegAngles) -> Posture {
        Posture {
            left_leg: l,
            right_leg: l,
            ..self
        }
    }

    pub fn lean(self, forward_deg: f64, right_deg: f64) -> Posture {
        Posture {
            lean_forward_deg: forward_deg,
            lean_right_deg: right_deg,
            ..self
        }
    }

    /// The joints.
    pub fn pose(&self) -> Pose {
        use Joint::*;
        let base = Pose::standing(self.distance_m, self.camera_height_m);
        let mut p = base;
        let seg = |a: Joint, b: Joint| sub(base[b], base[a]);

        // Legs, about the hips.
        for (hip, knee, foot, leg, side) in [
            (LeftHip, LeftKnee, LeftFoot, self.left_leg, -1.0),
            (RightHip, RightKnee, RightFoot, self.right_leg, 1.0),
        ] {
            let abd = rot_z(side * leg.abduction_deg);
            let half = leg.knee_deg / 2.0;
            let thigh = mul(&abd, mul(&rot_x(half), seg(hip, knee)));
            let shank = mul(&abd, mul(&rot_x(-half), seg(knee, foot)));
            p[knee] = add(p[hip], thigh);
            p[foot] = add(p[knee], shank);
        }

        // Arms, about the shoulders (in the upright trunk; the lean comes after).
        for (sh, el, ha, arm, side) in [
            (LeftShoulder, LeftElbow, LeftHand, self.left_arm, -1.0),
            (RightShoulder, RightElbow, RightHand, self.right_arm, 1.0),
        ] {
            let r = mat_mul(&rot_z(side * arm.abduction_deg), &rot_x(arm.flexion_deg));
            let upper = mul(&r, seg(sh, el));
            let fore = mul(&r, mul(&rot_x(arm.elbow_deg), seg(el, ha)));
            p[el] = add(p[sh], upper);
            p[ha] = add(p[el], fore);
        }

        // Upper body lean about the mid-hip point: forward (−z) and to the right (+x).
        let pivot = mid(p[LeftHip], p[RightHip]);
        let lean = mat_mul(&rot_z(-self.lean_right_deg), &rot_x(-self.lean_forward_deg));
        for j in [
            Head,
            Neck,
            Torso,
            LeftShoulder,
            LeftElbow,
            LeftHand,
            RightShoulder,
            RightElbow,
            RightHand,
        ] {
            p[j] = add(pivot, mul(&lean, sub(p[j], pivot)));
        }

        // The lower foot back at its standing height.
        let low = p[LeftFoot][1].min(p[RightFoot][1]);
        p.translated([0.0, base[LeftFoot][1] - low, 0.0])
    }
}

type M3 = [[f64; 3]; 3];

/// Rotation about the camera's x axis: a positive angle turns −y (down) towards −z (the
/// camera, the subject's forward).
fn rot_x(deg: f64) -> M3 {
    let (s, c) = deg.to_radians().sin_cos();
    [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
}

/// Rotation about the camera's z axis: a positive angle turns −y (down) towards +x (the
/// subject's right).
fn rot_z(deg: f64) -> M3 {
    let (s, c) = deg.to_radians().sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

fn mul(m: &M3, v: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2])
}

fn mat_mul(a: &M3, b: &M3) -> M3 {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

const fn arm(flexion_deg: f64, abduction_deg: f64, elbow_deg: f64) -> ArmAngles {
    ArmAngles {
        flexion_deg,
        abduction_deg,
        elbow_deg,
    }
}

const fn leg(knee_deg: f64, abduction_deg: f64) -> LegAngles {
    LegAngles {
        knee_deg,
        abduction_deg,
    }
}

/// The postures of one set, seen from one place. The raised arm goes up sideways (abducted
/// 95–120°, 20° forward), as high as the hand stays in view: raised forward above horizontal
/// it leaves the top of the image at these distances and camera heights (at 140–160° of
/// flexion the forest then labels stray pixels near the hips as that hand, 1.2 m off).
fn set(d: f64, h: f64, a: [f64; 6], lean: [f64; 2], knee: [f64; 2]) -> Vec<Posture> {
    let q = |name| Posture::quiet(name, d, h);
    vec![
        q("quiet"),
        q("arms forward a0").arms(arm(a[0], 0.0, 0.0)),
        q("arms forward a1").arms(arm(a[1], 0.0, 10.0)),
        q("arms forward a2").arms(arm(a[2], 0.0, 0.0)),
        q("arms sideways").arms(arm(0.0, a[3], 0.0)),
        Posture {
            right_arm: arm(20.0, a[4], 0.0),
            ..q("right arm up")
        },
        Posture {
            left_arm: arm(a[5], 0.0, 40.0),
            ..q("left arm forward, elbow bent")
        },
        q("lean forward").lean(lean[0], 0.0),
        q("lean back").lean(-lean[0] * 0.6, 0.0),
        q("lean sideways").lean(0.0, lean[1]),
        Posture {
            left_leg: leg(knee[0], 0.0),
            ..q("left knee bent")
        },
        q("small squat").legs(leg(knee[1], 0.0)),
        q("feet apart").legs(leg(0.0, 6.0 + lean[1])),
    ]
}

/// The calibration postures: three places, one set of angles each.
pub fn calibration_set() -> Vec<Posture> {
    let mut v = set(
        2.3,
        0.8,
        [30.0, 60.0, 90.0, 45.0, 95.0, 60.0],
        [6.0, 4.0],
        [40.0, 20.0],
    );
    v.extend(set(
        2.6,
        1.0,
        [20.0, 50.0, 80.0, 30.0, 120.0, 40.0],
        [4.0, -5.0],
        [30.0, 15.0],
    ));
    v.extend(set(
        2.9,
        0.9,
        [40.0, 70.0, 100.0, 60.0, 110.0, 80.0],
        [8.0, 3.0],
        [50.0, 25.0],
    ));
    v
}

/// The held-out postures: other places and other angles than [`calibration_set`].
pub fn held_out_set() -> Vec<Posture> {
    let mut v = set(
        2.45,
        0.85,
        [25.0, 45.0, 85.0, 40.0, 100.0, 70.0],
        [5.0, -4.0],
        [35.0, 18.0],
    );
    v.extend(set(
        2.75,
        0.95,
        [35.0, 65.0, 95.0, 50.0, 115.0, 50.0],
        [7.0, 5.0],
        [45.0, 22.0],
    ));
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use sesc_types::vec3::dist;

    /// The fit's bones (fit.rs `BONES`; the torso joins the hips' midpoint, checked apart).
    fn bones() -> [(Joint, Joint); 13] {
        use Joint::*;
        [
            (Head, Neck),
            (Neck, Torso),
            (Neck, LeftShoulder),
            (Neck, RightShoulder),
            (LeftShoulder, LeftElbow),
            (LeftElbow, LeftHand),
            (RightShoulder, RightElbow),
            (RightElbow, RightHand),
            (LeftHip, RightHip),
            (LeftHip, LeftKnee),
            (LeftKnee, LeftFoot),
            (RightHip, RightKnee),
            (RightKnee, RightFoot),
        ]
    }

    #[test]
    fn postures_keep_the_segment_lengths_and_stand_on_the_board() {
        for p in calibration_set().iter().chain(&held_out_set()) {
            let base = Pose::standing(p.distance_m, p.camera_height_m);
            let pose = p.pose();
            for (a, b) in bones() {
                let (l0, l) = (dist(base[a], base[b]), dist(pose[a], pose[b]));
                assert!((l - l0).abs() < 1e-9, "{}: {a:?}-{b:?} {l} vs {l0}", p.name);
            }
            let pelvis = |p: &Pose| mid(p[Joint::LeftHip], p[Joint::RightHip]);
            let (l0, l) = (
                dist(base[Joint::Torso], pelvis(&base)),
                dist(pose[Joint::Torso], pelvis(&pose)),
            );
            assert!((l - l0).abs() < 1e-9, "{}: torso-pelvis", p.name);
            let low = pose[Joint::LeftFoot][1].min(pose[Joint::RightFoot][1]);
            assert!((low - base[Joint::LeftFoot][1]).abs() < 1e-9, "{}", p.name);
        }
    }

    /// Every joint at least 5 px inside the 640×480 image: a joint out of view is no test
    /// of the joint stage.
    #[test]
    fn every_joint_is_in_view() {
        let k = kinect_v1::Intrinsics::BURRUS_DEPTH;
        for p in calibration_set().iter().chain(&held_out_set()) {
            let pose = p.pose();
            for j in Joint::CANONICAL {
                let (u, v, _) = k.point_to_pixel(pose[j]).expect("in front of the camera");
                assert!(
                    (5.0..635.0).contains(&u) && (5.0..475.0).contains(&v),
                    "{} at {} m, camera {} m: {j:?} at ({u:.0}, {v:.0})",
                    p.name,
                    p.distance_m,
                    p.camera_height_m
                );
            }
        }
    }

    #[test]
    fn angles_go_where_they_say() {
        let q = Posture::quiet("t", 2.5, 0.8);
        // arms forward 90°: the hands at shoulder height, towards the camera
        let p = q.arms(arm(90.0, 0.0, 0.0)).pose();
        for (s, h) in [
            (Joint::LeftShoulder, Joint::LeftHand),
            (Joint::RightShoulder, Joint::RightHand),
        ] {
            assert!((p[h][1] - p[s][1]).abs() < 0.08, "{:?}", p[h]);
            assert!(p[h][2] < p[s][2] - 0.5, "{:?}", p[h]);
        }
        // sideways: the right hand goes to +x, the left to −x
        let p = q.arms(arm(0.0, 60.0, 0.0)).pose();
        assert!(p[Joint::RightHand][0] > 0.5 && p[Joint::LeftHand][0] < -0.5);
        // lean forward: the head comes towards the camera
        let p = q.lean(10.0, 0.0).pose();
        assert!(p[Joint::Head][2] < 2.5 - 0.1);
        // lean right: the head goes to +x
        assert!(q.lean(0.0, 10.0).pose()[Joint::Head][0] > 0.1);
        // a bent knee goes forward and the body stays on the other foot
        let p = Posture {
            left_leg: leg(40.0, 0.0),
            ..q
        }
        .pose();
        assert!(p[Joint::LeftKnee][2] < 2.5 - 0.1);
        assert!(p[Joint::LeftFoot][1] > p[Joint::RightFoot][1] + 0.05);
    }
}
