//! Oracle body-part labels from the true pose, so that the joint stage can be tested with
//! perfect labels and its error measured apart from the forest's.
//!
//! The body is the renderer's (`kinect_v1::render`, up = +y): the nearest capsule or sphere
//! of a surface point decides the segment, then PCL-like zones split segments into parts:
//! knee and elbow zones around those joints, hands and feet beyond the wrist/ankle end, the
//! top of the trunk as Neck, chest above the torso joint and hips below it, four face
//! quadrants. Subject's right is +x (the lateral axis from the left to the right shoulder).

use kinect_v1::render::{BodyShape, Joint, Pose};

use crate::image::DepthImage;
use crate::joints::LabelledPoint;
use crate::parts::BodyPart;
use crate::Intrinsics;
use sesc_types::vec3::{add, dot, norm, normalize_or_keep, scale, sub};

/// Knee zone: thigh and shank points within this distance of the knee along the limb axis.
pub const KNEE_ZONE_M: f64 = 0.07;
/// Elbow zone: upper-arm and forearm points within this distance of the elbow along the axis.
pub const ELBOW_ZONE_M: f64 = 0.06;
/// Points farther than this from every body surface are not the body (no label).
pub const MAX_SURFACE_DIST_M: f64 = 0.10;

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Side {
    Left,
    Right,
}

#[derive(Clone, Copy, Debug)]
enum Seg {
    Head,
    Neck,
    UpperTrunk,
    LowerTrunk,
    Girdle,
    Pelvis,
    UpperArm(Side),
    Forearm(Side),
    Hand(Side),
    Thigh(Side),
    Shank(Side),
    Foot(Side),
}

struct Capsule {
    a: [f64; 3],
    b: [f64; 3],
    r: f64,
    seg: Seg,
}

fn capsules(p: &Pose, s: &BodyShape) -> Vec<Capsule> {
    use Joint::*;
    use Side::*;
    let up = [0.0, 1.0, 0.0];
    let cap = |a: [f64; 3], b: [f64; 3], r: f64, seg: Seg| Capsule { a, b, r, seg };
    let pelvis = scale(add(p[LeftHip], p[RightHip]), 0.5);
    let lat = sub(p[RightHip], p[LeftHip]);
    let lateral = normalize_or_keep(sub(lat, scale(up, dot(lat, up))));
    let forward = sesc_types::vec3::cross(up, lateral);
    let foot = |j: Joint, side: Side| {
        cap(
            add(p[j], scale(forward, -0.03)),
            add(p[j], scale(forward, s.foot_length)),
            s.foot,
            Seg::Foot(side),
        )
    };
    vec![
        cap(p[Head], p[Head], s.head, Seg::Head),
        cap(p[Neck], p[Head], s.neck, Seg::Neck),
        cap(p[Neck], p[Torso], s.trunk, Seg::UpperTrunk),
        cap(p[Torso], pelvis, s.trunk, Seg::LowerTrunk),
        cap(
            p[LeftShoulder],
            p[RightShoulder],
            s.shoulder_girdle,
            Seg::Girdle,
        ),
        cap(p[LeftHip], p[RightHip], s.pelvis, Seg::Pelvis),
        cap(
            p[LeftShoulder],
            p[LeftElbow],
            s.upper_arm,
            Seg::UpperArm(Left),
        ),
        cap(
            p[RightShoulder],
            p[RightElbow],
            s.upper_arm,
            Seg::UpperArm(Right),
        ),
        cap(p[LeftElbow], p[LeftHand], s.forearm, Seg::Forearm(Left)),
        cap(p[RightElbow], p[RightHand], s.forearm, Seg::Forearm(Right)),
        cap(p[LeftHand], p[LeftHand], s.hand, Seg::Hand(Left)),
        cap(p[RightHand], p[RightHand], s.hand, Seg::Hand(Right)),
        cap(p[LeftHip], p[LeftKnee], s.thigh, Seg::Thigh(Left)),
        cap(p[RightHip], p[RightKnee], s.thigh, Seg::Thigh(Right)),
        cap(p[LeftKnee], p[LeftFoot], s.shank, Seg::Shank(Left)),
        cap(p[RightKnee], p[RightFoot], s.shank, Seg::Shank(Right)),
        foot(LeftFoot, Left),
        foot(RightFoot, Right),
    ]
}

/// Signed distance from `q` to the capsule's surface (negative inside).
fn capsule_dist(c: &Capsule, q: [f64; 3]) -> f64 {
    let ab = sub(c.b, c.a);
    let len2 = dot(ab, ab);
    let t = if len2 > 1e-18 {
        (dot(sub(q, c.a), ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    norm(sub(q, add(c.a, scale(ab, t)))) - c.r
}

/// Distance of `q` from joint `from` along the unit direction from `from` to `to`.
fn along(q: [f64; 3], from: [f64; 3], to: [f64; 3]) -> f64 {
    dot(sub(q, from), normalize_or_keep(sub(to, from)))
}

/// The body part of surface point `point_m` (camera frame, m) for the true `pose`, `None`
/// when the point is not within [`MAX_SURFACE_DIST_M`] of the body.
pub fn oracle_part(pose: &Pose, shape: &BodyShape, point_m: [f64; 3]) -> Option<BodyPart> {
    if !point_m.iter().all(|c| c.is_finite()) {
        return None;
    }
    let caps = capsules(pose, shape);
    let (best, d) = caps
        .iter()
        .map(|c| (c, capsule_dist(c, point_m)))
        .min_by(|a, b| a.1.total_cmp(&b.1))?;
    if d > MAX_SURFACE_DIST_M {
        return None;
    }
    Some(zone(pose, best.seg, point_m))
}

fn zone(p: &Pose, seg: Seg, q: [f64; 3]) -> BodyPart {
    use BodyPart as B;
    use Joint::*;
    let lateral = normalize_or_keep(sub(p[RightShoulder], p[LeftShoulder]));
    let hip_lateral = normalize_or_keep(sub(p[RightHip], p[LeftHip]));
    let trunk_up = normalize_or_keep(sub(p[Neck], p[Torso]));
    let right_of = |centre: [f64; 3], lat: [f64; 3]| dot(sub(q, centre), lat) > 0.0;
    let chest = || {
        if right_of(p[Torso], lateral) {
            B::RightChest
        } else {
            B::LeftChest
        }
    };
    let hips = || {
        let pelvis = scale(add(p[LeftHip], p[RightHip]), 0.5);
        if right_of(pelvis, hip_lateral) {
            B::RightHip
        } else {
            B::LeftHip
        }
    };
    let pick = |s: Side, l: BodyPart, r: BodyPart| if s == Side::Left { l } else { r };
    match seg {
        Seg::Head => {
            let head_up = normalize_or_keep(sub(p[Head], p[Neck]));
            let top = dot(sub(q, p[Head]), head_up) > 0.0;
            match (right_of(p[Head], lateral), top) {
                (false, true) => B::FaceLeftTop,
                (true, true) => B::FaceRightTop,
                (false, false) => B::FaceLeftBottom,
                (true, false) => B::FaceRightBottom,
            }
        }
        Seg::Neck => B::Neck,
        Seg::UpperTrunk => {
            if dot(sub(q, p[Neck]), trunk_up) > 0.0 {
                B::Neck
            } else {
                chest()
            }
        }
        Seg::Girdle => chest(),
        Seg::LowerTrunk => {
            if dot(sub(q, p[Torso]), trunk_up) > 0.0 {
                chest()
            } else {
                hips()
            }
        }
        Seg::Pelvis => hips(),
        Seg::UpperArm(s) => {
            let (sh, el) = pick_j(s, (LeftShoulder, LeftElbow), (RightShoulder, RightElbow));
            if along(q, p[el], p[sh]) < ELBOW_ZONE_M {
                pick(s, B::LeftElbow, B::RightElbow)
            } else {
                pick(s, B::LeftUpperArm, B::RightUpperArm)
            }
        }
        Seg::Forearm(s) => {
            let (el, ha) = pick_j(s, (LeftElbow, LeftHand), (RightElbow, RightHand));
            let t = along(q, p[el], p[ha]);
            if t < ELBOW_ZONE_M {
                pick(s, B::LeftElbow, B::RightElbow)
            } else if t > norm(sub(p[ha], p[el])) {
                pick(s, B::LeftHand, B::RightHand)
            } else {
                pick(s, B::LeftForearm, B::RightForearm)
            }
        }
        Seg::Hand(s) => pick(s, B::LeftHand, B::RightHand),
        Seg::Thigh(s) => {
            let (hip, kn) = pick_j(s, (LeftHip, LeftKnee), (RightHip, RightKnee));
            if along(q, p[kn], p[hip]) < KNEE_ZONE_M {
                pick(s, B::LeftKnee, B::RightKnee)
            } else {
                pick(s, B::LeftThigh, B::RightThigh)
            }
        }
        Seg::Shank(s) => {
            let (kn, ft) = pick_j(s, (LeftKnee, LeftFoot), (RightKnee, RightFoot));
            let t = along(q, p[kn], p[ft]);
            if t < KNEE_ZONE_M {
                pick(s, B::LeftKnee, B::RightKnee)
            } else if t > norm(sub(p[ft], p[kn])) {
                pick(s, B::LeftFoot, B::RightFoot)
            } else {
                pick(s, B::LeftShank, B::RightShank)
            }
        }
        Seg::Foot(s) => pick(s, B::LeftFoot, B::RightFoot),
    }
}

fn pick_j(s: Side, l: (Joint, Joint), r: (Joint, Joint)) -> (Joint, Joint) {
    if s == Side::Left {
        l
    } else {
        r
    }
}

/// One oracle-labelled pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OracleLabel {
    /// Row-major pixel index.
    pub pixel: usize,
    pub point_m: [f64; 3],
    pub part: BodyPart,
}

/// Labels every pixel with a return of `depth` by [`oracle_part`]; pixels that are not the
/// body (floor, board, or beyond [`MAX_SURFACE_DIST_M`]) are left out.
pub fn label_image_with_oracle(
    depth: &DepthImage,
    intrinsics: &Intrinsics,
    pose: &Pose,
    shape: &BodyShape,
) -> Vec<OracleLabel> {
    (0..depth.mm.len())
        .filter_map(|i| {
            let z = depth.mm[i];
            if z == 0 || z == crate::image::BACKGROUND_MM {
                return None;
            }
            let point_m = depth.point(intrinsics, i)?;
            let part = oracle_part(pose, shape, point_m)?;
            Some(OracleLabel {
                pixel: i,
                point_m,
                part,
            })
        })
        .collect()
}

/// Renders `pose` with `options` (use `SceneChoice::BodyOnly`) and labels it with the oracle:
/// the test and benchmark input of the joint stage.
pub fn render_oracle_frame(
    pose: &Pose,
    options: &kinect_v1::render::RenderOptions,
    frame_index: u64,
) -> Vec<OracleLabel> {
    let raw = kinect_v1::render::render_raw(pose, options, frame_index);
    let img = DepthImage::from_raw(&raw, &crate::image::raw_to_mm_table());
    label_image_with_oracle(&img, &options.intrinsics, pose, &options.shape)
}

/// The joint stage's input form of oracle labels.
pub fn to_labelled_points(labels: &[OracleLabel]) -> Vec<LabelledPoint> {
    labels
        .iter()
        .map(|l| LabelledPoint {
            point_m: l.point_m.map(|c| c as f32),
            part: l.part,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use BodyPart as B;

    fn pose() -> Pose {
        Pose::standing(2.5, 0.8)
    }

    /// The point on the surface of a capsule around `at`, facing the camera (−z).
    fn front(at: [f64; 3], r: f64) -> [f64; 3] {
        [at[0], at[1], at[2] - r]
    }

    #[test]
    fn points_on_known_capsules_get_their_parts() {
        let p = pose();
        let s = BodyShape::default();
        let mid = |a: Joint, b: Joint| scale(add(p[a], p[b]), 0.5);
        let cases = [
            (
                front(mid(Joint::LeftHip, Joint::LeftKnee), s.thigh),
                B::LeftThigh,
            ),
            (
                front(mid(Joint::RightHip, Joint::RightKnee), s.thigh),
                B::RightThigh,
            ),
            (front(p[Joint::LeftKnee], s.shank), B::LeftKnee),
            (front(p[Joint::RightKnee], s.shank), B::RightKnee),
            (
                front(mid(Joint::LeftKnee, Joint::LeftFoot), s.shank),
                B::LeftShank,
            ),
            (
                front(mid(Joint::LeftShoulder, Joint::LeftElbow), s.upper_arm),
                B::LeftUpperArm,
            ),
            (front(p[Joint::RightElbow], s.upper_arm), B::RightElbow),
            (
                front(mid(Joint::RightElbow, Joint::RightHand), s.forearm),
                B::RightForearm,
            ),
            (front(p[Joint::LeftHand], s.hand), B::LeftHand),
            (
                front(add(p[Joint::Torso], [-0.05, 0.1, 0.0]), s.trunk),
                B::LeftChest,
            ),
            (
                front(add(p[Joint::Torso], [0.05, 0.1, 0.0]), s.trunk),
                B::RightChest,
            ),
            (
                front(add(p[Joint::Torso], [-0.05, -0.12, 0.0]), s.trunk),
                B::LeftHip,
            ),
            (
                front(add(p[Joint::Torso], [0.05, -0.12, 0.0]), s.trunk),
                B::RightHip,
            ),
            (add(p[Joint::Head], [-0.04, 0.04, -0.08]), B::FaceLeftTop),
            (add(p[Joint::Head], [0.04, 0.04, -0.08]), B::FaceRightTop),
            (
                add(p[Joint::Head], [-0.04, -0.04, -0.08]),
                B::FaceLeftBottom,
            ),
            (
                add(p[Joint::Head], [0.04, -0.04, -0.08]),
                B::FaceRightBottom,
            ),
            (add(p[Joint::Neck], [0.0, 0.05, -0.11]), B::Neck),
            (add(p[Joint::LeftFoot], [0.0, 0.0, -0.12]), B::LeftFoot),
            (add(p[Joint::RightFoot], [0.0, 0.0, -0.12]), B::RightFoot),
        ];
        for (q, want) in cases {
            assert_eq!(oracle_part(&p, &s, q), Some(want), "point {q:?}");
        }
        assert_eq!(oracle_part(&p, &s, [0.0, 3.0, 2.5]), None);
        assert_eq!(oracle_part(&p, &s, [f64::NAN, 0.0, 2.5]), None);
    }

    #[test]
    fn subjects_left_is_minus_x() {
        let p = pose();
        let s = BodyShape::default();
        assert!(p[Joint::LeftHand][0] < 0.0);
        let left = oracle_part(&p, &s, front(p[Joint::LeftHand], s.hand)).unwrap();
        let right = oracle_part(&p, &s, front(p[Joint::RightHand], s.hand)).unwrap();
        assert_eq!((left, right), (B::LeftHand, B::RightHand));
        // a rendered frame: every Left* pixel has x below the body's middle
        let opts = kinect_v1::render::RenderOptions {
            scene: kinect_v1::render::SceneChoice::BodyOnly,
            ..Default::default()
        };
        let raw = kinect_v1::render::render_raw(&p, &opts, 0);
        let img = DepthImage::from_raw(&raw, &crate::image::raw_to_mm_table());
        let labels = label_image_with_oracle(&img, &Intrinsics::BURRUS_DEPTH, &p, &s);
        assert!(labels.len() > 10_000, "{}", labels.len());
        for l in &labels {
            match l.part {
                B::LeftHand | B::LeftElbow | B::LeftKnee | B::LeftThigh | B::LeftChest => {
                    assert!(l.point_m[0] < 0.0, "{:?}", l)
                }
                B::RightHand | B::RightElbow | B::RightKnee | B::RightThigh | B::RightChest => {
                    assert!(l.point_m[0] > 0.0, "{:?}", l)
                }
                _ => {}
            }
        }
        for part in BodyPart::ALL {
            assert!(
                labels.iter().any(|l| l.part == part),
                "no pixel of {part:?}"
            );
        }
    }
}
