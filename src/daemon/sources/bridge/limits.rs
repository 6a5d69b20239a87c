//! Physical limits of a frame: where a person can be in front of a depth camera, how long their
//! bones can be, how fast their joints can move. A frame outside them is refused whole: finite
//! but absurd coordinates (every joint ×10⁶, a joint at 10³⁰⁰) would otherwise move the CoM by
//! kilometres and spoil the filter's window for seconds after.

#[allow(unused_imports)]
use super::*;

/// No depth camera sees a body beyond this (Kinect v1: 4 m, Azure Kinect: 5.5 m); twice that.
pub const MAX_JOINT_DISTANCE_M: f64 = 10.0;
/// Nearer than any depth camera measures (about 0.4 m for the Kinect v1): such a joint is
/// dropped alone when the frame is built (trackers send lost joints as zeros), not the frame.
pub const MIN_JOINT_DISTANCE_M: f64 = 0.1;
/// Twice the longest segment of a tall adult (shank or thigh, about 0.5 m); generous because
/// trackers stretch occluded limbs.
pub const MAX_BONE_M: f64 = 1.0;
/// A sprinter's foot or a thrower's hand stays under this; tracker jumps go beyond.
pub const MAX_JOINT_SPEED_M_S: f64 = 20.0;
/// Frames closer together than this (a burst from the socket) are compared as if this apart.
const MIN_SPEED_DT_S: f64 = 0.05;
/// A reference frame older than this says nothing about where the subject is now.
const SPEED_REFERENCE_MAX_AGE_S: f64 = 1.0;

/// The bones checked: each pair of joints adjacent in the skeleton (where both are in the frame).
const BONES: [(Joint, Joint); 18] = {
    use Joint::*;
    [
        (Head, Neck),
        (Neck, LeftShoulder),
        (Neck, RightShoulder),
        (LeftShoulder, LeftElbow),
        (RightShoulder, RightElbow),
        (LeftElbow, LeftHand),
        (RightElbow, RightHand),
        (LeftElbow, LeftWrist),
        (RightElbow, RightWrist),
        (Neck, Torso),
        (Torso, LeftHip),
        (Torso, RightHip),
        (LeftHip, LeftKnee),
        (RightHip, RightKnee),
        (LeftKnee, LeftFoot),
        (RightKnee, RightFoot),
        (LeftKnee, LeftAnkle),
        (RightKnee, RightAnkle),
    ]
};

/// Why a frame was refused. Counted under [`Implausible::name`] in `refused_frames`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Implausible {
    /// A joint farther from the camera than [`MAX_JOINT_DISTANCE_M`].
    TooFar,
    /// A bone longer than [`MAX_BONE_M`].
    BoneTooLong,
    /// A joint moved faster than [`MAX_JOINT_SPEED_M_S`] since the sender's last good frame.
    TooFast,
}

impl Implausible {
    pub fn name(self) -> &'static str {
        match self {
            Implausible::TooFar => "too_far",
            Implausible::BoneTooLong => "bone_too_long",
            Implausible::TooFast => "too_fast",
        }
    }
}

/// A refused frame: why, and what exactly (for the log).
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    pub reason: Implausible,
    pub detail: String,
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

fn refusal(reason: Implausible, detail: String) -> Refusal {
    Refusal { reason, detail }
}

/// Checks how far the joints are and how long the bones are (one frame alone).
pub fn check_frame(frame: &SkeletonFrame) -> Result<(), Refusal> {
    for j in Joint::ALL {
        let Some(p) = frame.joint(j) else { continue };
        let d_m = distance(p, [0.0; 3]);
        if d_m > MAX_JOINT_DISTANCE_M {
            return Err(refusal(
                Implausible::TooFar,
                format!(
                    "{} is {d_m:.3e} m from the camera (at most {MAX_JOINT_DISTANCE_M} m): \
                     check the units",
                    j.name()
                ),
            ));
        }
    }
    for (a, b) in BONES {
        let (Some(pa), Some(pb)) = (frame.joint(a), frame.joint(b)) else {
            continue;
        };
        let length_m = distance(pa, pb);
        if length_m > MAX_BONE_M {
            return Err(refusal(
                Implausible::BoneTooLong,
                format!(
                    "{}–{} is {length_m:.2} m long (at most {MAX_BONE_M} m)",
                    a.name(),
                    b.name()
                ),
            ));
        }
    }
    Ok(())
}

/// Each joint's last position let through, and when: the speed limit's reference.
#[derive(Debug, Clone, Default)]
pub struct JointTrack([Option<(f64, [f64; 3])>; JOINT_COUNT]);

impl JointTrack {
    /// Remembers the joints of a frame let through (a joint it lacks keeps its last place).
    pub fn update(&mut self, frame: &SkeletonFrame) {
        for j in Joint::ALL {
            if let Some(p) = frame.joint(j) {
                self.0[j.index()] = Some((frame.t, p));
            }
        }
    }
}

/// Checks how far each joint moved since it was last let through (`track`). A position older
/// than a second is not used: the subject may really be elsewhere by now, and a refused burst
/// never holds the good stream back for longer than that.
pub fn check_speed(frame: &SkeletonFrame, track: &JointTrack) -> Result<(), Refusal> {
    for j in Joint::ALL {
        let (Some(p), Some((t, q))) = (frame.joint(j), track.0[j.index()]) else {
            continue;
        };
        let dt_s = frame.t - t;
        if !(0.0..=SPEED_REFERENCE_MAX_AGE_S).contains(&dt_s) {
            continue;
        }
        let allowed_m = MAX_JOINT_SPEED_M_S * dt_s.max(MIN_SPEED_DT_S);
        let moved_m = distance(p, q);
        if moved_m > allowed_m {
            return Err(refusal(
                Implausible::TooFast,
                format!(
                    "{} moved {moved_m:.2} m in {dt_s:.3} s (at most {MAX_JOINT_SPEED_M_S} m/s)",
                    j.name()
                ),
            ));
        }
    }
    Ok(())
}
