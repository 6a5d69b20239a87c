//! A parsed skeleton message converted to a canonical frame (camera frame, metres), missing joints derived.

#[allow(unused_imports)]
use super::*;

/// Fully resolved conventions of one message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Resolved {
    pub(super) mapping: Mapping,
    pub(super) metres_per_unit: f64,
    pub(super) axes: Axes,
    pub(super) swap: bool,
}

pub(super) fn mid(a: Option<[f64; 3]>, b: Option<[f64; 3]>) -> Option<[f64; 3]> {
    let (a, b) = (a?, b?);
    Some([
        (a[0] + b[0]) / 2.0,
        (a[1] + b[1]) / 2.0,
        (a[2] + b[2]) / 2.0,
    ])
}

/// Builds the frame: names mapped, units and axes converted, sides swapped if asked, missing
/// canonical joints derived. Refused parts go to `issues`.
pub(super) fn build_frame(
    msg: &SkeletonMessage,
    conv: Resolved,
    t: f64,
    issues: &mut Vec<BadLine>,
) -> SkeletonFrame {
    let mut frame = SkeletonFrame::empty(t);
    frame.device_t = msg.device_t;
    let mut aux: [Option<[f64; 3]>; AUX_COUNT] = [None; AUX_COUNT];
    let side = |j: Joint| if conv.swap { mirror_joint(j) } else { j };
    for (name, value) in &msg.joints {
        let target = match lookup(conv.mapping, name) {
            None => {
                issues.push(BadLine::new(
                    BadReason::UnknownJoint,
                    format!(
                        "joint {:?} unknown in mapping {}",
                        excerpt(name),
                        conv.mapping.name()
                    ),
                ));
                continue;
            }
            Some(Target::Ignored) => continue,
            Some(t) => t,
        };
        let p = match value {
            Coordinate::Lost => continue,
            Coordinate::Bad(why) => {
                issues.push(BadLine::new(
                    BadReason::BadCoordinate,
                    format!("joint {:?} dropped: {why}", excerpt(name)),
                ));
                continue;
            }
            Coordinate::Point(p) => {
                let s = conv.metres_per_unit;
                conv.axes
                    .to_camera(conv.mapping, [p[0] * s, p[1] * s, p[2] * s])
            }
        };
        // nearer than a depth camera measures: a lost joint sent as zeros, not a position;
        // dropped before the missing joints are derived from it
        if (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() < MIN_JOINT_DISTANCE_M {
            issues.push(BadLine::new(
                BadReason::TooNear,
                format!(
                    "joint {:?} dropped: nearer than {MIN_JOINT_DISTANCE_M} m to the camera",
                    excerpt(name)
                ),
            ));
            continue;
        }
        match target {
            Target::Joint(j) => frame.set_joint(side(j), p),
            Target::Aux(a) => aux[a as usize] = Some(p),
            Target::Ignored => {}
        }
    }
    for (name, v) in &msg.confidence {
        let Some(Target::Joint(j)) = lookup(conv.mapping, name) else {
            // confidences of unknown or unused names are not worth a count of their own
            continue;
        };
        match v.as_f64() {
            Some(c) if (0.0..=1.0).contains(&c) => frame.confidence[side(j).index()] = Some(c),
            _ => issues.push(BadLine::new(
                BadReason::BadConfidence,
                format!(
                    "confidence of {:?} is not a number in 0..1 ({})",
                    excerpt(name),
                    excerpt(&v.to_string())
                ),
            )),
        }
    }
    // a confidence without its joint says nothing
    for j in Joint::ALL {
        if frame.joints[j.index()].is_none() {
            frame.confidence[j.index()] = None;
        }
    }
    derive_missing(&mut frame, &aux);
    frame
}

/// Fills canonical joints the tracker does not give from those it does; the extras (wrists,
/// ankles, pelvis, spine_chest) are never invented. A derived joint's confidence is the lowest
/// of its sources' where all of them have one.
pub(super) fn derive_missing(frame: &mut SkeletonFrame, aux: &[Option<[f64; 3]>; AUX_COUNT]) {
    fn fill(frame: &mut SkeletonFrame, j: Joint, p: Option<[f64; 3]>, from: &[Joint]) {
        if frame.joint(j).is_some() {
            return;
        }
        if let Some(p) = p {
            frame.set_joint(j, p);
            let c: Option<Vec<f64>> = from.iter().map(|s| frame.confidence[s.index()]).collect();
            frame.confidence[j.index()] = c.and_then(|c| c.into_iter().reduce(f64::min));
        }
    }
    use Joint::*;
    let head =
        mid(aux[Aux::LeftEar as usize], aux[Aux::RightEar as usize]).or(aux[Aux::Nose as usize]);
    fill(frame, Head, head, &[]);
    let shoulders = mid(frame.joint(LeftShoulder), frame.joint(RightShoulder));
    let hips = mid(frame.joint(LeftHip), frame.joint(RightHip));
    fill(frame, Neck, shoulders, &[LeftShoulder, RightShoulder]);
    fill(
        frame,
        Torso,
        mid(shoulders, hips),
        &[LeftShoulder, RightShoulder, LeftHip, RightHip],
    );
    for (hand, wrist) in [(LeftHand, LeftWrist), (RightHand, RightWrist)] {
        let p = frame.joint(wrist);
        fill(frame, hand, p, &[wrist]);
    }
    for (foot, ankle) in [(LeftFoot, LeftAnkle), (RightFoot, RightAnkle)] {
        let p = frame.joint(ankle);
        fill(frame, foot, p, &[ankle]);
    }
}

/// Whether the subject seems to face away from the camera (None: too few joints to tell).
/// Trackers see subjects from the front, so this usually means swapped sides or a mirrored x.
pub(super) fn faces_away(frame: &SkeletonFrame) -> Option<bool> {
    use Joint::*;
    let (ls, rs) = (frame.joint(LeftShoulder)?, frame.joint(RightShoulder)?);
    let (lh, rh) = (frame.joint(LeftHip)?, frame.joint(RightHip)?);
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let right = {
        let (a, b) = (sub(rs, ls), sub(rh, lh));
        [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
    };
    let up = sub(mid(Some(ls), Some(rs))?, mid(Some(lh), Some(rh))?);
    // forward = up × right; facing the camera means forward along −z
    let f = [
        up[1] * right[2] - up[2] * right[1],
        up[2] * right[0] - up[0] * right[2],
        up[0] * right[1] - up[1] * right[0],
    ];
    let n = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
    if n.is_nan() || n <= 1e-9 {
        return None;
    }
    Some(f[2] / n > 0.5)
}
