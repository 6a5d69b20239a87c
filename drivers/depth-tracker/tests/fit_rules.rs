//! The fitter's robustness rules, one test each: the limb plausibility gates, the prediction of
//! a missing elbow, the adaptive smoothing; and the whole tracker on noisy rendered depth of a
//! held posture with the real forest (steady segments, every joint present).

use std::sync::Arc;

use depth_tracker::fit::{
    elbow_from_points, two_link_mid, FitConfig, SkeletonEstimate, SkeletonFitter,
};
use depth_tracker::joints::{JointEstimate, LabelledPoint, RawJoints};
use depth_tracker::{Forest, Tracker, TrackerSettings};
use kinect_v1::render::{render_raw, Joint, Pose, RenderOptions};

const DT: f64 = 1.0 / 30.0;

use sesc_types::vec3::{dist, sub};

/// The fitter's behaviour before this work: no limb gates, no mid prediction, no adaptive
/// smoothing.
fn plain() -> FitConfig {
    FitConfig {
        limb_gate_ratio: f64::INFINITY,
        reach_gate_ratio: f64::INFINITY,
        predict_missing_mid: false,
        smooth_min_cutoff_hz: f64::INFINITY,
        ..FitConfig::default()
    }
}

struct Noise(u64);

impl Noise {
    fn gauss(&mut self) -> f64 {
        let mut u = || {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (a, b) = (u(), u());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }

    fn raw(&mut self, pose: &Pose, sigma_m: f64) -> [Option<JointEstimate>; 15] {
        std::array::from_fn(|j| {
            let p = pose.joints[j];
            Some(JointEstimate {
                position_m: [
                    p[0] + sigma_m * self.gauss(),
                    p[1] + sigma_m * self.gauss(),
                    p[2] + sigma_m * self.gauss(),
                ],
                confidence: 1.0,
            })
        })
    }
}

/// A quiet stance with the left arm bent (the elbow's place is not on the shoulder–hand line).
fn pose() -> Pose {
    let mut p = Pose::standing(2.5, 0.85);
    let e = p[Joint::LeftElbow];
    p[Joint::LeftHand] = [e[0] - 0.02, e[1] - 0.12, e[2] - 0.24];
    p
}

/// A fitter warmed up (bone lengths fixed) on `pose` with 5 mm noise; returns it and the time.
fn warmed(config: FitConfig, pose: &Pose, noise: &mut Noise) -> (SkeletonFitter, f64) {
    let mut f = SkeletonFitter::new(config);
    let mut t = 0.0;
    for _ in 0..75 {
        f.update_joints(&noise.raw(pose, 0.005), t);
        t += DT;
    }
    assert!(f.is_calibrated());
    (f, t)
}

#[test]
fn a_hand_out_of_the_arms_reach_is_rejected() {
    let pose = pose();
    let hand = Joint::LeftHand as usize;
    // a mislabelled blob: the left hand found by the right knee, for 5 frames in a row (long
    // enough for the Kalman gate to take it as a real move)
    let wrong = pose[Joint::RightKnee];
    let run = |config: FitConfig| {
        let mut noise = Noise(17);
        let (mut f, mut t) = warmed(config, &pose, &mut noise);
        let mut worst: f64 = 0.0;
        for _ in 0..5 {
            let mut raw = noise.raw(&pose, 0.005);
            raw[hand].as_mut().unwrap().position_m = wrong;
            let e = f.update_joints(&raw, t);
            t += DT;
            worst =
                worst.max(e.joints[hand].map_or(f64::INFINITY, |p| dist(p, pose[Joint::LeftHand])));
        }
        (worst, f.counters().implausible[hand])
    };
    let (gated, rejected) = run(FitConfig::default());
    assert_eq!(rejected, 5, "every wrong hand rejected");
    assert!(gated < 0.03, "gated hand {:.0} mm off", gated * 1e3);
    let (ungated, rejected) = run(plain());
    assert_eq!(rejected, 0);
    assert!(
        ungated > 0.3,
        "without the gates the hand follows the blob: {ungated}"
    );
}

#[test]
fn a_hand_and_elbow_too_far_apart_lose_the_less_confident() {
    let pose = pose();
    let (elbow, hand) = (Joint::LeftElbow as usize, Joint::LeftHand as usize);
    let (s, e, h) = (
        pose[Joint::LeftShoulder],
        pose[Joint::LeftElbow],
        pose[Joint::LeftHand],
    );
    let mut noise = Noise(5);
    let (f0, t) = warmed(FitConfig::default(), &pose, &mut noise);
    let forearm = f0.bone_lengths()[depth_tracker::fit::BoneClass::Forearm as usize].unwrap();
    let upper = f0.bone_lengths()[depth_tracker::fit::BoneClass::UpperArm as usize].unwrap();

    // a wrong hand, less confident than the elbow: 1.4 forearms in front of the elbow, yet
    // within the arm's reach from the shoulder (only the elbow gate sees it)
    let far = [e[0], e[1], e[2] - 1.4 * forearm];
    assert!(dist(far, s) < 1.1 * (upper + forearm));
    let mut f = f0.clone();
    let mut raw = noise.raw(&pose, 0.0);
    raw[hand] = Some(JointEstimate {
        position_m: far,
        confidence: 0.6,
    });
    let out = f.update_joints(&raw, t);
    assert_eq!(f.counters().implausible[hand], 1);
    assert_eq!(f.counters().implausible[elbow], 0);
    assert!(dist(out.joints[hand].unwrap(), h) < 0.02);

    // a wrong elbow, less confident than the hand: without `arm_conflict_drops_hand` the
    // elbow goes, and is placed from shoulder and hand where it was…
    let wrong = [s[0], s[1] - 0.05, s[2] - 0.3];
    assert!(dist(wrong, s) < 1.3 * upper && dist(wrong, h) > 1.3 * forearm);
    let mut raw = noise.raw(&pose, 0.0);
    raw[elbow] = Some(JointEstimate {
        position_m: wrong,
        confidence: 0.3,
    });
    let (f_old, _) = warmed(
        FitConfig {
            arm_conflict_drops_hand: false,
            ..FitConfig::default()
        },
        &pose,
        &mut Noise(5),
    );
    let mut f = f_old.clone();
    let out = f.update_joints(&raw, t);
    assert_eq!(f.counters().implausible[elbow], 1);
    assert_eq!(f.counters().implausible[hand], 0);
    let p = out.joints[elbow].unwrap();
    assert!(dist(p, e) < 0.03, "elbow {:.0} mm off", dist(p, e) * 1e3);
    // …with it (the default) the elbow, within the upper arm's gate of the shoulder, is kept
    // and the hand dropped: the price of the rule (a_confident_wrong_hand_does_not_drag_a_
    // plausible_elbow), a wrong elbow that the shoulder allows is believed for the frame
    let mut f = f0.clone();
    f.update_joints(&raw, t);
    assert_eq!(f.counters().implausible[elbow], 0);
    assert_eq!(f.counters().implausible[hand], 1);

    // a consistent hand moved 5 cm is kept
    let mut f = f0.clone();
    let mut raw = noise.raw(&pose, 0.0);
    raw[hand].as_mut().unwrap().position_m = [h[0], h[1] + 0.03, h[2] - 0.04];
    f.update_joints(&raw, t);
    assert_eq!(f.counters().implausible, [0; 15]);
}

#[test]
fn two_link_geometry() {
    let r = [0.0, 0.0, 0.0];
    let e = [0.0, -0.4, 0.1];
    let m = two_link_mid(r, e, 0.3, 0.27, [0.0, 0.0, 1.0]);
    assert!((dist(m, r) - 0.3).abs() < 1e-9);
    assert!((dist(m, e) - 0.27).abs() < 1e-9);
    // bent to the requested side of the line root → end
    assert!(m[2] > 0.1 * m[1].abs() / 0.4 * 0.4, "{m:?}");
    // out of reach: straight towards the end
    let m = two_link_mid(r, [0.0, -1.0, 0.0], 0.3, 0.27, [0.0, 0.0, 1.0]);
    assert!(dist(m, [0.0, -0.3, 0.0]) < 1e-9);
}

#[test]
fn a_missing_elbow_is_predicted_where_it_was() {
    let pose = pose();
    let elbow = Joint::LeftElbow as usize;
    let run = |config: FitConfig| {
        let mut noise = Noise(23);
        let (mut f, mut t) = warmed(config, &pose, &mut noise);
        let mut last = SkeletonEstimate::EMPTY;
        // 1 s without the elbow: far longer than the 0.2 s bridge
        for _ in 0..30 {
            let mut raw = noise.raw(&pose, 0.003);
            raw[elbow] = None;
            last = f.update_joints(&raw, t);
            t += DT;
        }
        (last, f.counters().predicted[elbow])
    };
    let (e, predicted) = run(FitConfig::default());
    let p = e.joints[elbow].expect("elbow predicted");
    assert!(predicted >= 20, "predicted {predicted} frames");
    assert!(
        dist(p, pose[Joint::LeftElbow]) < 0.015,
        "predicted elbow {:.1} mm off",
        dist(p, pose[Joint::LeftElbow]) * 1e3
    );
    assert!(e.confidence[elbow] > 0.0 && e.confidence[elbow] < 0.6);
    let (e, _) = run(plain());
    assert!(
        e.joints[elbow].is_none(),
        "without prediction the elbow drops out"
    );
}

/// Elbows the forest never gives (a small subject far away): their bones get no length in the
/// warm-up, so once the warm-up is over the elbows are placed on the shoulder–hand line (the
/// hand within the provisional arm's reach, the median shoulder–hand distance), not left out
/// until the low-confidence fallback; before the warm-up ends they are absent, not guessed.
#[test]
fn elbows_never_seen_are_placed_from_the_arms_reach_after_the_warm_up() {
    let pose = Pose::standing(3.3, 0.9);
    let elbows = [Joint::LeftElbow as usize, Joint::RightElbow as usize];
    let mut noise = Noise(31);
    let mut f = SkeletonFitter::new(FitConfig::default());
    let mut t = 0.0;
    let mut last = SkeletonEstimate::EMPTY;
    // 1.5 s: within the 2 s warm-up
    for _ in 0..45 {
        let mut raw = noise.raw(&pose, 0.005);
        for e in elbows {
            raw[e] = None;
        }
        last = f.update_joints(&raw, t);
        t += DT;
    }
    for e in elbows {
        assert!(last.joints[e].is_none(), "elbow {e} guessed in the warm-up");
    }
    // up to 3 s: after the warm-up, before the 4 s low-confidence fallback
    for _ in 0..45 {
        let mut raw = noise.raw(&pose, 0.005);
        for e in elbows {
            raw[e] = None;
        }
        last = f.update_joints(&raw, t);
        t += DT;
    }
    let lengths = f.bone_lengths();
    assert!(lengths[depth_tracker::fit::BoneClass::UpperArm as usize].is_none());
    for e in elbows {
        let p = last.joints[e].expect("elbow placed after the warm-up");
        let err = dist(p, pose.joints[e]);
        // on the shoulder–hand line at its middle: the standing pose's elbow lies 12 mm off
        // the middle along the line and 31 mm behind it (33 mm)
        assert!(err < 0.04, "elbow {e} {:.1} mm off", err * 1e3);
    }
}

/// Mean over joints of the 3-D position std (m).
fn jitter(h: &[[[f64; 3]; 15]]) -> f64 {
    let n = h.len() as f64;
    let mut total = 0.0;
    for j in 0..15 {
        let mut m = [0.0; 3];
        for f in h {
            for i in 0..3 {
                m[i] += f[j][i] / n;
            }
        }
        total += (h.iter().map(|f| dist(f[j], m).powi(2)).sum::<f64>() / n).sqrt();
    }
    total / 15.0
}

#[test]
fn adaptive_smoothing_steadies_a_still_joint_and_follows_a_move() {
    let pose = pose();
    let still = |config: FitConfig| {
        let mut noise = Noise(31);
        let (mut f, mut t) = warmed(config, &pose, &mut noise);
        let mut h = Vec::new();
        for _ in 0..90 {
            let e = f.update_joints(&noise.raw(&pose, 0.015), t);
            t += DT;
            h.push(e.joints.map(Option::unwrap));
        }
        jitter(&h)
    };
    let (adaptive, kalman_only) = (still(FitConfig::default()), still(plain()));
    eprintln!(
        "still jitter: Kalman only {:.1} mm, with One-Euro {:.1} mm",
        kalman_only * 1e3,
        adaptive * 1e3
    );
    assert!(adaptive < 0.6 * kalman_only, "{adaptive} vs {kalman_only}");
    // a real move (the whole body 10 cm aside in 0.2 s) is followed within 0.5 s
    let mut noise = Noise(37);
    let (mut f, mut t) = warmed(FitConfig::default(), &pose, &mut noise);
    let mut moved = pose;
    for k in 0..30 {
        let s = (k as f64 / 6.0).min(1.0) * 0.1;
        for j in 0..15 {
            moved.joints[j] = [pose.joints[j][0] + s, pose.joints[j][1], pose.joints[j][2]];
        }
        let e = f.update_joints(&noise.raw(&moved, 0.003), t);
        t += DT;
        if k == 21 {
            let torso = e.joints[Joint::Torso as usize].unwrap();
            assert!(
                dist(torso, moved[Joint::Torso]) < 0.02,
                "lagging {:.0} mm",
                dist(torso, moved[Joint::Torso]) * 1e3
            );
        }
    }
}

// ---- The whole tracker on rendered depth with the real forest ------------------------------

fn real_forest() -> Option<Arc<Forest>> {
    depth_tracker::forest::shared_forest_for_tests()
}

/// The segments the static-posture detector checks (limbs; the torso is steady anyway).
const SEGMENTS: [(Joint, Joint); 8] = [
    (Joint::LeftShoulder, Joint::LeftElbow),
    (Joint::RightShoulder, Joint::RightElbow),
    (Joint::LeftElbow, Joint::LeftHand),
    (Joint::RightElbow, Joint::RightHand),
    (Joint::LeftHip, Joint::LeftKnee),
    (Joint::RightHip, Joint::RightKnee),
    (Joint::LeftKnee, Joint::LeftFoot),
    (Joint::RightKnee, Joint::RightFoot),
];

/// Tracks `frames` noisy renders of a held `pose` at 15 Hz; returns the share of frames after
/// the warm-up with all 15 joints, and per segment the angle std (°) over those frames that
/// have both ends.
fn track_still(forest: &Arc<Forest>, pose: &Pose, fit: FitConfig, frames: u64) -> (f64, [f64; 8]) {
    let options = RenderOptions {
        noise_sigma_raw: 0.5,
        dropout: 0.02,
        ..RenderOptions::default()
    };
    let mut tracker = Tracker::new(forest.clone(), TrackerSettings::default()).with_fit_config(fit);
    tracker.push_accel(options.gravity_mps2);
    let mut complete = 0;
    let mut counted = 0;
    let mut dirs: Vec<Vec<[f64; 3]>> = vec![Vec::new(); 8];
    for k in 0..frames {
        let t = k as f64 / 15.0;
        let out = tracker.track(&render_raw(pose, &options, k), t);
        if t < 3.0 {
            continue;
        }
        counted += 1;
        let Some(s) = out.skeleton else { continue };
        if s.joints.iter().all(Option::is_some) {
            complete += 1;
        }
        for (i, (a, b)) in SEGMENTS.iter().enumerate() {
            if let (Some(pa), Some(pb)) = (s.joints[*a as usize], s.joints[*b as usize]) {
                let d = sub(pb, pa);
                let n = dist(pb, pa);
                dirs[i].push([d[0] / n, d[1] / n, d[2] / n]);
            }
        }
    }
    let stds = std::array::from_fn(|i| {
        let d = &dirs[i];
        if d.len() < 2 {
            return f64::INFINITY;
        }
        let mut m = [0.0; 3];
        for v in d {
            for c in 0..3 {
                m[c] += v[c];
            }
        }
        let n = dist(m, [0.0; 3]);
        let a: Vec<f64> = d
            .iter()
            .map(|v| {
                ((v[0] * m[0] + v[1] * m[1] + v[2] * m[2]) / n)
                    .clamp(-1.0, 1.0)
                    .acos()
                    .to_degrees()
            })
            .collect();
        let mean = a.iter().sum::<f64>() / a.len() as f64;
        (a.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / a.len() as f64).sqrt()
    });
    (complete as f64 / counted.max(1) as f64, stds)
}

#[test]
fn a_held_posture_is_tracked_steadily_with_the_real_forest() {
    let Some(forest) = real_forest() else { return };
    let pose = Pose::standing(2.5, 0.85);
    let (complete, stds) = track_still(&forest, &pose, FitConfig::default(), 75);
    let (complete_plain, stds_plain) = track_still(&forest, &pose, plain(), 75);
    eprintln!(
        "complete skeletons: {:.0} % (plain fitter {:.0} %)",
        complete * 100.0,
        complete_plain * 100.0
    );
    eprintln!("segment angle std °: {stds:.1?}\n plain fitter:       {stds_plain:.1?}");
    assert!(complete > 0.95, "complete skeletons {complete}");
    let worst = stds.iter().copied().fold(0.0, f64::max);
    let worst_plain = stds_plain.iter().copied().fold(0.0, f64::max);
    assert!(worst < 2.5, "worst segment angle std {worst}°");
    let mean = stds.iter().sum::<f64>() / 8.0;
    let mean_plain = stds_plain.iter().sum::<f64>() / 8.0;
    assert!(
        mean < 0.7 * mean_plain || worst < 0.7 * worst_plain,
        "steadier than the plain fitter: {mean} vs {mean_plain}"
    );
}

#[test]
fn a_shank_fixed_wrong_at_warm_up_is_corrected_as_postures_change() {
    use depth_tracker::fit::BoneClass;
    let pose = pose();
    let mut noise = Noise(23);
    // warm-up with the feet found 25 cm too low (toe and board clusters): the shank fixed long
    // (the thigh too: both are shares of hip–foot, `FitConfig::thigh_share_of_leg`)
    let mut wrong = pose;
    for j in [Joint::LeftFoot, Joint::RightFoot] {
        wrong[j][1] -= 0.25;
    }
    let (mut f, mut t) = warmed(FitConfig::default(), &wrong, &mut noise);
    let true_shank = dist(pose[Joint::LeftKnee], pose[Joint::LeftFoot]);
    let fixed = f.bone_lengths()[BoneClass::Shank as usize].unwrap();
    assert!(fixed > true_shank + 0.1, "fixed {fixed}, true {true_shank}");
    // then the feet right: within two re-check windows the length follows
    for _ in 0..200 {
        f.update_joints(&noise.raw(&pose, 0.005), t);
        t += DT;
    }
    let now = f.bone_lengths()[BoneClass::Shank as usize].unwrap();
    assert!(
        (now - true_shank).abs() < 0.02,
        "shank {:.0} mm, true {:.0} mm",
        now * 1e3,
        true_shank * 1e3
    );
    // the thigh, fixed long with it, follows too (to the share's 5 mm)
    let thigh = f.bone_lengths()[BoneClass::Thigh as usize].unwrap();
    assert!((thigh - dist(pose[Joint::LeftHip], pose[Joint::LeftKnee])).abs() < 0.01);
}

#[test]
fn no_joint_jumps_farther_than_a_body_can_move_in_a_frame() {
    let pose = pose();
    let hand = Joint::LeftHand as usize;
    let run = |config: FitConfig| {
        let mut noise = Noise(31);
        let (mut f, mut t) = warmed(config, &pose, &mut noise);
        // the hand relabelled 60 cm away for good (the gates accept it after a few frames;
        // `arm_conflict_drops_hand` would drop it for good, its elbow having stayed)
        let mut moved = pose;
        moved[Joint::LeftHand][1] += 0.6;
        let mut prev = f.update_joints(&noise.raw(&pose, 0.0), t).joints[hand].unwrap();
        t += DT;
        let mut worst: f64 = 0.0;
        for _ in 0..30 {
            let e = f.update_joints(&noise.raw(&moved, 0.0), t);
            t += DT;
            if let Some(p) = e.joints[hand] {
                worst = worst.max(dist(p, prev));
                prev = p;
            }
        }
        worst
    };
    let base = FitConfig {
        arm_conflict_drops_hand: false,
        ..FitConfig::default()
    };
    let limited = run(base.clone());
    let max = base.max_speed_mps * DT;
    assert!(
        limited <= max + 1e-9,
        "largest step {:.0} mm",
        limited * 1e3
    );
    let free = run(FitConfig {
        max_speed_mps: f64::INFINITY,
        ..base
    });
    assert!(
        free > 2.0 * max,
        "without the limit the hand leaps {:.0} mm",
        free * 1e3
    );
}

/// A knee is placed in its leg's plane: a raw knee strayed 12 cm sideways (the forest's knee
/// labels on touching thighs) comes back within 3 cm, a bent knee stays bent forward.
#[test]
fn a_knee_strayed_sideways_is_put_back_in_the_leg_plane() {
    let straight = Pose::standing(2.5, 0.85);
    let mut bent = straight;
    // the left knee bent 40°: thigh forward, shank back down to the foot below the hip
    let (hip, knee, foot) = (Joint::LeftHip, Joint::LeftKnee, Joint::LeftFoot);
    let thigh = dist(straight[hip], straight[knee]);
    let shank = dist(straight[knee], straight[foot]);
    let a = 20f64.to_radians();
    bent[knee] = [
        bent[hip][0],
        bent[hip][1] - thigh * a.cos(),
        bent[hip][2] - thigh * a.sin(), // towards the camera: the subject's front
    ];
    bent[foot] = [
        bent[knee][0],
        bent[knee][1] - shank * a.cos(),
        bent[knee][2] + shank * a.sin(),
    ];
    for (name, pose) in [("straight", straight), ("bent", bent)] {
        let run = |config: FitConfig| {
            let mut noise = Noise(31);
            let (mut f, mut t) = warmed(config, &pose, &mut noise);
            let mut worst: f64 = 0.0;
            for _ in 0..20 {
                let mut raw = noise.raw(&pose, 0.003);
                // 12 cm towards the other leg, as a steady bias the gates cannot see
                raw[knee as usize].as_mut().unwrap().position_m[0] -= 0.12;
                let e = f.update_joints(&raw, t);
                t += DT;
                worst = worst.max(dist(e.joints[knee as usize].unwrap(), pose[knee]));
            }
            worst
        };
        // warmed on the true pose, so only the stray knee differs
        let placed = run(FitConfig::default());
        let free = run(FitConfig {
            knee_in_leg_plane: false,
            ..FitConfig::default()
        });
        assert!(placed < 0.03, "{name}: knee {:.0} mm off", placed * 1e3);
        assert!(free > 0.06, "{name}: without the rule {:.0} mm", free * 1e3);
    }
}

/// A foot seen too far along the ray (the raw feet were 40–67 mm behind on held-out seeds) must
/// not drag the knee back with it: the knee keeps its own depth and height, only its sideways
/// offset from the leg's plane goes. (The rule before, the knee on the hip–foot line where the
/// lengths put it, had it 55 mm off here.)
#[test]
fn a_foot_too_far_does_not_drag_the_knee_back() {
    let pose = Pose::standing(2.5, 0.85);
    let (knee, foot) = (Joint::LeftKnee as usize, Joint::LeftFoot as usize);
    let mut noise = Noise(37);
    let (mut f, mut t) = warmed(FitConfig::default(), &pose, &mut noise);
    let mut worst: f64 = 0.0;
    for _ in 0..20 {
        let mut raw = noise.raw(&pose, 0.003);
        raw[foot].as_mut().unwrap().position_m[2] += 0.06; // away from the camera
        let e = f.update_joints(&raw, t);
        t += DT;
        worst = worst.max(dist(e.joints[knee].unwrap(), pose.joints[knee]));
    }
    assert!(worst < 0.015, "knee {:.0} mm off", worst * 1e3);
}

#[test]
fn knees_found_too_low_are_put_at_the_legs_share_of_hip_to_foot() {
    // the forest's knees of heavy subjects: 45 mm too low in every frame, warm-up included
    let pose = Pose::standing(2.5, 0.85);
    let knees = [Joint::LeftKnee as usize, Joint::RightKnee as usize];
    let run = |config: FitConfig| {
        let mut noise = Noise(41);
        let mut f = SkeletonFitter::new(config);
        let mut worst: f64 = 0.0;
        for k in 0..120 {
            let mut raw = noise.raw(&pose, 0.003);
            for j in knees {
                raw[j].as_mut().unwrap().position_m[1] -= 0.045;
            }
            let e = f.update_joints(&raw, k as f64 * DT);
            if k >= 90 {
                for j in knees {
                    worst = worst.max(dist(e.joints[j].unwrap(), pose.joints[j]));
                }
            }
        }
        worst
    };
    let split = run(FitConfig::default());
    let from_raw = run(FitConfig {
        thigh_share_of_leg: None,
        ..FitConfig::default()
    });
    // the renderer's leg is 0.477 thigh, Winter's share 0.483: 5 mm apart on this leg
    assert!(split < 0.015, "knee {:.0} mm off", split * 1e3);
    assert!(
        from_raw > 0.03,
        "from the raw knees {:.0} mm",
        from_raw * 1e3
    );
}

#[test]
fn left_and_right_labels_swapped_are_swapped_back() {
    let pose = pose();
    let pairs = [
        (Joint::LeftFoot as usize, Joint::RightFoot as usize),
        (Joint::LeftHand as usize, Joint::RightHand as usize),
    ];
    let run = |config: FitConfig| {
        let mut noise = Noise(43);
        let (mut f, mut t) = warmed(config, &pose, &mut noise);
        let mut worst: f64 = 0.0;
        for _ in 0..20 {
            let mut raw = noise.raw(&pose, 0.003);
            for (l, r) in pairs {
                raw.swap(l, r);
            }
            let e = f.update_joints(&raw, t);
            t += DT;
            for (l, r) in pairs {
                for j in [l, r] {
                    // a joint left out counts as wrong
                    let off = e.joints[j].map_or(f64::INFINITY, |p| dist(p, pose.joints[j]));
                    worst = worst.max(off);
                }
            }
        }
        (worst, f.counters().swapped)
    };
    let (worst, swapped) = run(FitConfig::default());
    assert!(worst < 0.02, "{:.0} mm off", worst * 1e3);
    assert_eq!(swapped[Joint::LeftFoot as usize], 20);
    let (worst_off, _) = run(FitConfig {
        swap_test: false,
        ..FitConfig::default()
    });
    assert!(
        worst_off > 0.1,
        "without the test {:.0} mm",
        worst_off * 1e3
    );
}

/// The hands' jump rule (`FitConfig::hand_jumps_max`): the forest's hand labels split between
/// the hand and a second place within the arm's reach (tuning seeds 7801, 7911), the raw hand
/// there for 3 frames (the Kalman gate then restarts the filter there) and then flipping
/// between the two every frame. With the rule the hand is absent, or right, from the 6th
/// frame on; without it the filter stays on the wrong place. A hand reaching at 3 m/s and a
/// single mislabelled frame are never made absent.
#[test]
fn a_hand_whose_labels_flip_between_two_places_is_absent_not_wrong() {
    let pose = pose();
    let lh = Joint::LeftHand as usize;
    let wrong = {
        let h = pose.joints[lh];
        [h[0] + 0.05, h[1] - 0.15, h[2] + 0.15]
    };
    let run = |config: FitConfig| {
        let mut noise = Noise(47);
        let (mut f, mut t) = warmed(config, &pose, &mut noise);
        let (mut worst, mut absent): (f64, usize) = (0.0, 0);
        for i in 0..40 {
            let mut raw = noise.raw(&pose, 0.003);
            if i < 3 || i % 2 == 1 {
                raw[lh] = Some(JointEstimate {
                    position_m: wrong,
                    confidence: 1.0,
                });
            }
            let e = f.update_joints(&raw, t);
            t += DT;
            if i >= 6 {
                match e.joints[lh] {
                    Some(p) => worst = worst.max(dist(p, pose.joints[lh])),
                    None => absent += 1,
                }
            }
        }
        (worst, absent, f.counters().hand_contradictory[lh])
    };
    let (worst, absent, counted) = run(FitConfig::default());
    assert!(worst < 0.05, "{:.0} mm off", worst * 1e3);
    assert!(absent >= 17, "absent in {absent} of 34 frames");
    assert!(counted >= absent as u64);
    let (worst_off, absent_off, _) = run(FitConfig {
        hand_jumps_max: 0,
        ..FitConfig::default()
    });
    assert!(
        worst_off > 0.1 && absent_off == 0,
        "without the rule {:.0} mm, absent {absent_off}",
        worst_off * 1e3
    );

    // a reach at 3 m/s (0.1 m a frame) and one mislabelled frame: present throughout
    let mut noise = Noise(53);
    let (mut f, mut t) = warmed(FitConfig::default(), &pose, &mut noise);
    for i in 0..30 {
        let mut raw = noise.raw(&pose, 0.003);
        let h = pose.joints[lh];
        let reach = 0.1 * (i.min(2) as f64);
        raw[lh] = Some(JointEstimate {
            position_m: if i == 20 {
                wrong
            } else {
                [h[0], h[1] + reach, h[2]]
            },
            confidence: 1.0,
        });
        let e = f.update_joints(&raw, t);
        t += DT;
        assert!(e.joints[lh].is_some(), "frame {i}: the hand absent");
    }
    assert_eq!(f.counters().hand_contradictory[lh], 0);
}

/// Labelled points on the camera-facing half of an arm (3.5 cm radius): the upper arm from
/// `s` to `e`, the forearm from `e` to `h` (the camera at the origin).
fn arm_points(s: [f64; 3], e: [f64; 3], h: [f64; 3]) -> Vec<LabelledPoint> {
    use depth_tracker::parts::BodyPart;
    use sesc_types::vec3::{add, cross, dot, normalize_or_keep, scale};
    let mut out = Vec::new();
    for (a, b, part) in [
        (s, e, BodyPart::LeftUpperArm),
        (e, h, BodyPart::LeftForearm),
    ] {
        let axis = normalize_or_keep(sub(b, a));
        for i in 0..=20 {
            let p = add(a, scale(sub(b, a), i as f64 / 20.0));
            let c = scale(normalize_or_keep(p), -1.0);
            let c = normalize_or_keep(sub(c, scale(axis, dot(c, axis))));
            let side = cross(axis, c);
            for deg in [-60.0f64, -30.0, 0.0, 30.0, 60.0] {
                let t = deg.to_radians();
                let q = add(
                    p,
                    scale(add(scale(c, t.cos()), scale(side, t.sin())), 0.035),
                );
                out.push(LabelledPoint {
                    point_m: q.map(|x| x as f32),
                    part,
                });
            }
        }
    }
    out
}

fn raw_joints(joints: [Option<JointEstimate>; 15]) -> RawJoints {
    RawJoints {
        joints,
        parts: [None; depth_tracker::parts::PART_COUNT],
    }
}

/// The left arm of [`pose`] turned about its shoulder–hand axis by `deg`: the same reach, the
/// elbow elsewhere on its circle.
fn arm_turned(deg: f64) -> Pose {
    use sesc_types::vec3::{add, cross, dot, normalize_or_keep, scale};
    let mut p = pose();
    let (s, e, h) = (
        p[Joint::LeftShoulder],
        p[Joint::LeftElbow],
        p[Joint::LeftHand],
    );
    let axis = normalize_or_keep(sub(h, s));
    let v = sub(e, s);
    let along = scale(axis, dot(v, axis));
    let across = sub(v, along);
    let t = deg.to_radians();
    let turned = add(
        add(along, scale(across, t.cos())),
        scale(cross(axis, across), t.sin()),
    );
    p[Joint::LeftElbow] = add(s, turned);
    p
}

/// A missing elbow is put where the arm's pixels say (on the circle the shoulder, the hand
/// and the two lengths allow), not bent as last seen: the arm turned 90° about its
/// shoulder–hand axis while the forest gives no elbow.
#[test]
fn a_missing_elbow_is_put_where_the_arms_pixels_say() {
    let elbow = Joint::LeftElbow as usize;
    let before = pose();
    let after = arm_turned(90.0);
    let moved = dist(before[Joint::LeftElbow], after[Joint::LeftElbow]);
    assert!(moved > 0.1, "the test's elbow moves {:.0} mm", moved * 1e3);
    let run = |config: FitConfig| {
        let mut noise = Noise(41);
        let mut f = SkeletonFitter::new(config);
        let mut t = 0.0;
        let pts = |p: &Pose| {
            arm_points(
                p[Joint::LeftShoulder],
                p[Joint::LeftElbow],
                p[Joint::LeftHand],
            )
        };
        for _ in 0..75 {
            f.update_with_points(&raw_joints(noise.raw(&before, 0.005)), &pts(&before), t);
            t += DT;
        }
        assert!(f.is_calibrated());
        let mut last = SkeletonEstimate::EMPTY;
        for _ in 0..30 {
            let mut raw = noise.raw(&after, 0.003);
            raw[elbow] = None;
            last = f.update_with_points(&raw_joints(raw), &pts(&after), t);
            t += DT;
        }
        dist(
            last.joints[elbow].expect("elbow given"),
            after[Joint::LeftElbow],
        )
    };
    let from_points = run(FitConfig::default());
    assert!(
        from_points < 0.025,
        "elbow from the pixels {:.0} mm off",
        from_points * 1e3
    );
    let as_last_seen = run(FitConfig {
        elbow_from_points: false,
        ..FitConfig::default()
    });
    assert!(
        as_last_seen > 0.08,
        "bent as last seen {:.0} mm off",
        as_last_seen * 1e3
    );
}

/// The circle's geometry: a straight arm's elbow on the line, no pixels no elbow, and the
/// pixels of the other arm (out of reach) not taken as evidence.
#[test]
fn elbow_from_points_straight_arm_no_evidence_and_the_other_arm() {
    let p = pose();
    let (s, e, h) = (
        p[Joint::LeftShoulder],
        p[Joint::LeftElbow],
        p[Joint::LeftHand],
    );
    let (l1, l2) = (dist(s, e), dist(e, h));
    let pts = arm_points(s, e, h);
    let found = elbow_from_points(s, h, l1, l2, &pts, 0.035, 12).expect("evidence");
    assert!(dist(found, e) < 0.02, "{:.0} mm", dist(found, e) * 1e3);
    assert!(elbow_from_points(s, h, l1, l2, &pts[..5], 0.035, 12).is_none());
    // the same arm's pixels moved 60 cm sideways (the other arm): no evidence here
    let far: Vec<LabelledPoint> = pts
        .iter()
        .map(|q| LabelledPoint {
            point_m: [q.point_m[0] + 0.6, q.point_m[1], q.point_m[2]],
            part: q.part,
        })
        .collect();
    assert!(elbow_from_points(s, h, l1, l2, &far, 0.035, 12).is_none());
    // straight: the hand at full reach, the elbow at the upper arm's length on the line
    let axis = sesc_types::vec3::normalize_or_keep(sub(h, s));
    let hs = sesc_types::vec3::add(s, sesc_types::vec3::scale(axis, l1 + l2));
    let es = sesc_types::vec3::add(s, sesc_types::vec3::scale(axis, l1));
    let found = elbow_from_points(s, hs, l1, l2, &arm_points(s, es, hs), 0.035, 12).unwrap();
    assert!(dist(found, es) < 1e-6);
    // nonsense in: no elbow, no panic
    assert!(elbow_from_points(s, s, l1, l2, &pts, 0.035, 12).is_none());
    assert!(elbow_from_points([f64::NAN; 3], h, l1, l2, &pts, 0.035, 12).is_none());
}

/// A shoulder label pulled 10 cm up by a raised arm (tuning seeds 7600, 7603) is held within
/// `shoulder_max_shift_m` of its place on the trunk; without the rule it follows the label.
#[test]
fn a_shoulder_pulled_up_by_a_raised_arm_is_held_on_the_trunk() {
    let p = pose();
    let sh = Joint::LeftShoulder as usize;
    let run = |config: FitConfig| {
        let mut noise = Noise(53);
        let (mut f, mut t) = warmed(config, &p, &mut noise);
        let mut last = SkeletonEstimate::EMPTY;
        for _ in 0..30 {
            let mut raw = noise.raw(&p, 0.003);
            if let Some(m) = raw[sh].as_mut() {
                m.position_m[1] += 0.10;
            }
            last = f.update_joints(&raw, t);
            t += DT;
        }
        dist(last.joints[sh].expect("shoulder"), p[Joint::LeftShoulder])
    };
    let held = run(FitConfig::default());
    let max = FitConfig::default().shoulder_max_shift_m.unwrap();
    assert!(held < max + 0.01, "held shoulder {:.0} mm off", held * 1e3);
    let free = run(FitConfig {
        shoulder_max_shift_m: None,
        ..FitConfig::default()
    });
    assert!(free > 0.08, "free shoulder {:.0} mm off", free * 1e3);
}

/// The neck's label pulled up with the raised arm too (tracker_chain subject 3302: the neck
/// 20 mm up with the left arm forward-up): the shoulder is held on the hips' frame, so the
/// neck's error is not added to the shoulder's (with the offset from the neck it was: the
/// shoulder 57 mm high).
#[test]
fn a_shoulder_is_held_on_the_trunk_when_the_neck_follows_the_arm_too() {
    let p = pose();
    let (sh, neck) = (Joint::LeftShoulder as usize, Joint::Neck as usize);
    let mut noise = Noise(59);
    let (mut f, mut t) = warmed(FitConfig::default(), &p, &mut noise);
    let mut last = SkeletonEstimate::EMPTY;
    for _ in 0..30 {
        let mut raw = noise.raw(&p, 0.003);
        if let Some(m) = raw[sh].as_mut() {
            m.position_m[1] += 0.10;
        }
        if let Some(m) = raw[neck].as_mut() {
            m.position_m[1] += 0.05;
        }
        last = f.update_joints(&raw, t);
        t += DT;
    }
    let held = dist(last.joints[sh].expect("shoulder"), p[Joint::LeftShoulder]);
    // 14 mm off held on the hips, 38 mm with the offset from the neck (2026-12-18)
    let max = FitConfig::default().shoulder_max_shift_m.unwrap();
    assert!(
        held < max,
        "held shoulder {:.0} mm off (neck {:.0} mm off)",
        held * 1e3,
        dist(last.joints[neck].expect("neck"), p[Joint::Neck]) * 1e3
    );
}

/// The right hip's height above the left one (m, along the camera's up).
fn hip_tilt(e: &SkeletonEstimate) -> f64 {
    let l = e.joints[Joint::LeftHip as usize].expect("left hip");
    let r = e.joints[Joint::RightHip as usize].expect("right hip");
    r[1] - l[1]
}

/// `p` turned by `deg` about the camera's forward axis through `centre` (a lean sideways of
/// the whole body in the image plane).
fn rolled(p: &Pose, centre: [f64; 3], deg: f64) -> Pose {
    let (s, c) = deg.to_radians().sin_cos();
    let mut q = *p;
    for j in &mut q.joints {
        let (x, y) = (j[0] - centre[0], j[1] - centre[1]);
        *j = [centre[0] + c * x - s * y, centre[1] + s * x + c * y, j[2]];
    }
    q
}

/// Runs a warmed fitter 45 frames on `pose` with `edit` applied to each frame's raw joints.
fn held_run(
    config: FitConfig,
    warm: &Pose,
    pose: &Pose,
    edit: &dyn Fn(&mut [Option<JointEstimate>; 15]),
) -> SkeletonEstimate {
    let mut noise = Noise(61);
    let (mut f, mut t) = warmed(config, warm, &mut noise);
    let mut last = SkeletonEstimate::EMPTY;
    for _ in 0..45 {
        let mut raw = noise.raw(pose, 0.003);
        edit(&mut raw);
        last = f.update_joints(&raw, t);
        t += DT;
    }
    last
}

/// A left hip label pulled 5 cm up (tracker_chain 3301: the raised thigh's or the raised
/// arm's side, 54–62 mm high against the other hip's 8–29): the hips' line is held within
/// `hip_max_tilt_m` of its tilt against the trunk; without the rule it follows the label
/// (the fit's bones take part of it: 24 mm of tilt, 10 mm held, 2026-12-18).
#[test]
fn a_hip_pulled_up_is_held_on_the_trunk() {
    let p = pose();
    let lh = Joint::LeftHip as usize;
    let up = |raw: &mut [Option<JointEstimate>; 15]| {
        if let Some(m) = raw[lh].as_mut() {
            m.position_m[1] += 0.05;
        }
    };
    let truth = p[Joint::RightHip][1] - p[Joint::LeftHip][1];
    let max = FitConfig::default().hip_max_tilt_m.unwrap();
    let held = held_run(FitConfig::default(), &p, &p, &up);
    let held_err = (hip_tilt(&held) - truth).abs();
    let free = held_run(
        FitConfig {
            hip_max_tilt_m: None,
            ..FitConfig::default()
        },
        &p,
        &p,
        &up,
    );
    let free_err = (hip_tilt(&free) - truth).abs();
    assert!(
        held_err < max.min(0.5 * free_err) && free_err > 0.015,
        "tilt {:.0} mm off held, {:.0} free",
        held_err * 1e3,
        free_err * 1e3
    );
}

/// What the hold must not take away: a pelvic obliquity within `hip_max_tilt_m` (the swing
/// side dropped 7 mm, the stance side up 7: 14 mm, 4° over this pelvis), and the tilt of a
/// whole body leaning 15° sideways (the trunk's up turns with it): the hips' line as without
/// the hold.
#[test]
fn a_real_pelvic_obliquity_and_a_sideways_lean_survive_the_hip_hold() {
    let p = pose();
    let (lh, rh) = (Joint::LeftHip as usize, Joint::RightHip as usize);
    let mut oblique = p;
    oblique.joints[lh][1] -= 0.007;
    oblique.joints[rh][1] += 0.007;
    let feet = sesc_types::vec3::mid(p[Joint::LeftFoot], p[Joint::RightFoot]);
    let leaned = rolled(&p, feet, 15.0);
    let free = FitConfig {
        hip_max_tilt_m: None,
        ..FitConfig::default()
    };
    for (name, q) in [("oblique pelvis", &oblique), ("leaning 15°", &leaned)] {
        let truth = q[Joint::RightHip][1] - q[Joint::LeftHip][1];
        let held = hip_tilt(&held_run(FitConfig::default(), &p, q, &|_| {}));
        let free = hip_tilt(&held_run(free.clone(), &p, q, &|_| {}));
        assert!(
            (held - free).abs() < 0.001,
            "{name}: tilt {:.1} mm held, {:.1} free, true {:.1}",
            held * 1e3,
            free * 1e3,
            truth * 1e3
        );
    }
}

/// A right hip labelled 40 mm high from the first frame on, warm-up included (tracker_chain
/// 3502: the right hip's labels 55 mm high in quiet standing for the whole session, the
/// fitted line tilted 59 mm): with the warm-up's tilt taken for the labels' bias
/// (`hip_level_warmup_max_m`) the line afterwards is within 6 mm of the one the fit gives
/// without the bias and without any hold, in the quiet stance and with a real obliquity
/// after the warm-up (14 mm, the swing side dropped 7 and the stance side up 7: it is still
/// seen); held around the warm-up's tilt as measured, the bias stays (more than 10 mm; the
/// fit's bones take part of the 40, as they take part of the obliquity).
#[test]
fn a_hip_labelled_high_from_the_start_is_levelled_and_a_later_obliquity_survives() {
    let p = pose();
    let (lh, rh) = (Joint::LeftHip as usize, Joint::RightHip as usize);
    let run = |config: FitConfig, q: &Pose, bias_m: f64| {
        let mut noise = Noise(67);
        let mut f = SkeletonFitter::new(config);
        let mut t = 0.0;
        let mut last = SkeletonEstimate::EMPTY;
        for k in 0..120 {
            let mut raw = noise.raw(if k < 75 { &p } else { q }, 0.003);
            if let Some(m) = raw[rh].as_mut() {
                m.position_m[1] += bias_m;
            }
            last = f.update_joints(&raw, t);
            t += DT;
        }
        assert!(f.is_calibrated());
        hip_tilt(&last)
    };
    let mut oblique = p;
    oblique.joints[lh][1] -= 0.007;
    oblique.joints[rh][1] += 0.007;
    let as_measured = FitConfig {
        hip_level_warmup_max_m: None,
        ..FitConfig::default()
    };
    let free = FitConfig {
        hip_max_tilt_m: None,
        ..FitConfig::default()
    };
    for (name, q) in [("quiet stance", &p), ("oblique pelvis", &oblique)] {
        let unbiased = run(free.clone(), q, 0.0);
        let levelled = run(FitConfig::default(), q, 0.04) - unbiased;
        let kept = run(as_measured.clone(), q, 0.04) - unbiased;
        assert!(
            levelled.abs() < 0.006 && kept > 0.01,
            "{name}: tilt {:.1} mm off levelled, {:.1} off as measured (unbiased, free: {:.1} mm)",
            levelled * 1e3,
            kept * 1e3,
            unbiased * 1e3
        );
    }
}

/// The forest's elbows sit too close to the shoulder (issue 13, item 4): raw elbows 50 mm up
/// the upper arm in every frame, warm-up included. With the arm's lengths as shares of the
/// straight arm (`FitConfig::upper_arm_share_of_arm`) the elbows of the straight warm-up
/// stance and of a bent arm afterwards are within 25 mm (13 and 21 mm when written); the
/// lengths from the raw elbows leave them more than 45 mm off (50–56 mm). The price: the
/// fit's projection shares the length correction between elbow and hand, so the hands,
/// within 20 mm from the raw elbows' lengths, are within 30 mm (20 mm when written).
#[test]
fn elbows_found_too_near_the_shoulder_are_put_at_the_arms_share_of_shoulder_to_hand() {
    let stance = Pose::standing(2.5, 0.85);
    let bent = pose(); // the left arm bent, the right one straight
    let arms = [
        (
            Joint::LeftShoulder as usize,
            Joint::LeftElbow as usize,
            Joint::LeftHand as usize,
        ),
        (
            Joint::RightShoulder as usize,
            Joint::RightElbow as usize,
            Joint::RightHand as usize,
        ),
    ];
    let run = |config: FitConfig| {
        let mut noise = Noise(47);
        let mut f = SkeletonFitter::new(config);
        let (mut elbow, mut hand): (f64, f64) = (0.0, 0.0);
        for k in 0..180 {
            let p = if k < 120 { &stance } else { &bent };
            let mut raw = noise.raw(p, 0.003);
            for (s, e, _) in arms {
                let (ps, pe) = (p.joints[s], p.joints[e]);
                let up_arm = sesc_types::vec3::normalize_or_keep(sub(ps, pe));
                let m = raw[e].as_mut().unwrap();
                m.position_m =
                    sesc_types::vec3::add(m.position_m, sesc_types::vec3::scale(up_arm, 0.05));
            }
            let out = f.update_joints(&raw, k as f64 * DT);
            if (90..120).contains(&k) || k >= 160 {
                for (_, e, h) in arms {
                    elbow = elbow.max(dist(out.joints[e].unwrap(), p.joints[e]));
                    hand = hand.max(dist(out.joints[h].unwrap(), p.joints[h]));
                }
            }
        }
        (elbow, hand)
    };
    let (split, split_hand) = run(FitConfig::default());
    let (from_raw, raw_hand) = run(FitConfig {
        upper_arm_share_of_arm: None,
        ..FitConfig::default()
    });
    // the renderer's standing arm is 0.517 upper arm, the share 0.53: 7 mm apart on this arm
    assert!(split < 0.025, "elbow {:.0} mm off", split * 1e3);
    assert!(
        from_raw > 0.045,
        "from the raw elbows {:.0} mm",
        from_raw * 1e3
    );
    assert!(
        split_hand < 0.03 && raw_hand < 0.02,
        "hands {:.0} / {:.0} mm off",
        split_hand * 1e3,
        raw_hand * 1e3
    );
}

/// A wrong hand that the forest is surer of than of the elbow (tracker_chain 3641, 3643: the
/// left hand 260–310 mm rms): the raw elbow and hand disagree, and the less confident elbow was
/// dropped and then placed from the shoulder and that hand, towards it. With
/// `FitConfig::arm_conflict_drops_hand` the hand is dropped instead while the elbow is where
/// the upper arm allows, and the elbow stays within 30 mm of the truth; with the rule off it is
/// more than 100 mm off (3 and 430 mm when written).
#[test]
fn a_confident_wrong_hand_does_not_drag_a_plausible_elbow() {
    let p = pose();
    let (s, e, h) = (
        Joint::LeftShoulder as usize,
        Joint::LeftElbow as usize,
        Joint::LeftHand as usize,
    );
    // the wrong hand: before the shoulder and up, within the arm's reach but half a metre
    // from the elbow
    let wrong = sesc_types::vec3::add(p.joints[s], [0.05, 0.25, -0.35]);
    assert!(dist(wrong, p.joints[e]) > 0.45 && dist(wrong, p.joints[s]) < 0.5);
    let run = |config: FitConfig| {
        let mut noise = Noise(53);
        let (mut f, mut t) = warmed(config, &p, &mut noise);
        let mut worst: f64 = 0.0;
        for k in 0..40 {
            let mut raw = noise.raw(&p, 0.005);
            raw[h] = Some(JointEstimate {
                position_m: wrong,
                confidence: 1.0,
            });
            if let Some(m) = raw[e].as_mut() {
                m.confidence = 0.6;
            }
            let out = f.update_joints(&raw, t);
            t += DT;
            if k >= 20 {
                let el = out.joints[e].map_or(f64::INFINITY, |q| dist(q, p.joints[e]));
                worst = worst.max(el);
            }
        }
        worst
    };
    let on = run(FitConfig::default());
    let off = run(FitConfig {
        arm_conflict_drops_hand: false,
        ..FitConfig::default()
    });
    assert!(on < 0.03, "elbow {:.0} mm off with the rule", on * 1e3);
    assert!(off > 0.10, "elbow {:.0} mm off without it", off * 1e3);
}
