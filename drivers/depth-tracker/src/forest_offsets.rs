//! Tests of the joint offsets on the real forest's labels: the calibration that produced
//! [`FOREST_OFFSETS`] (with `--features diagnostics`; it prints the table) and the held-out
//! evaluation of the whole [`Tracker`] with it against [`DEFAULT_OFFSETS`].

// The calibration's helpers serve the diagnostic prints, which are built only with the
// `diagnostics` feature; without it they are unused by design.
#![cfg_attr(not(feature = "diagnostics"), allow(dead_code, unused_imports))]

use std::sync::Arc;

use kinect_v1::render::{render_raw, Joint, Pose, RenderOptions};

use crate::forest::Forest;
use crate::joints::{
    estimate_joints, JointConfig, JointOffset, LabelledPoint, DEFAULT_OFFSETS, FOREST_OFFSETS,
};
use crate::poses::{calibration_set, held_out_set, Posture};
use crate::tracker::{Tracker, TrackerSettings};
use sesc_types::vec3::{dist, dot, norm, sub};

/// The shared forest, loaded once per test binary; `None` (after a note) when absent, a
/// failure when absent on CI.
fn real_forest() -> Option<Arc<Forest>> {
    crate::forest::shared_forest_for_tests()
}

const FPS: f64 = 30.0;

fn options(seed: u64) -> RenderOptions {
    RenderOptions {
        noise_sigma_raw: 0.5,
        dropout: 0.02,
        seed,
        ..Default::default()
    }
}

fn tracker(forest: &Arc<Forest>, offsets: [JointOffset; 15]) -> Tracker {
    // the postures here change from one frame to the next (a teleport no body makes): the
    // fitter's speed limit would measure its own catching up, not the offsets
    let mut t = Tracker::new(forest.clone(), TrackerSettings::default()).with_fit_config(
        crate::fit::FitConfig {
            max_speed_mps: f64::INFINITY,
            ..crate::fit::FitConfig::default()
        },
    );
    t.push_accel(options(0).gravity_mps2);
    t.set_joint_offsets(offsets);
    // these renders have no Kinect artefacts, which the feet's shift towards the camera is
    // for (with it the forest table's feet were 74 / 68 mm rms here): the tables are compared
    // on their own
    t.set_foot_toward_camera_m([0.0, 0.0]);
    t
}

/// Left and right joints share a row: the index of a joint's row and its side (−1 left,
/// +1 right, 0 midline).
fn row(j: Joint) -> usize {
    use Joint::*;
    if !POOL_SIDES {
        return j as usize;
    }
    match j {
        RightShoulder => LeftShoulder as usize,
        RightElbow => LeftElbow as usize,
        RightHand => LeftHand as usize,
        RightHip => LeftHip as usize,
        RightKnee => LeftKnee as usize,
        RightFoot => LeftFoot as usize,
        j => j as usize,
    }
}

/// Left and right fitted together (a mirror-symmetric table) or apart (the forest's labels
/// are not mirror-symmetric).
const POOL_SIDES: bool = false;

/// Renders `frames` frames of each posture through scene → segment → forest (one tracker per
/// place, so the scene is fitted once) and keeps the labelled points with the true pose.
fn labelled_frames(
    forest: &Arc<Forest>,
    postures: &[Posture],
    frames: u64,
    seed: u64,
) -> Vec<(Pose, Vec<LabelledPoint>)> {
    labelled_frames_named(forest, postures, frames, seed)
        .into_iter()
        .map(|f| (f.1, f.2))
        .collect()
}

fn labelled_frames_named(
    forest: &Arc<Forest>,
    postures: &[Posture],
    frames: u64,
    seed: u64,
) -> Vec<(&'static str, Pose, Vec<LabelledPoint>)> {
    let mut out = Vec::new();
    let mut current: Option<((f64, f64), Tracker)> = None;
    let mut k = 0u64;
    for p in postures {
        let place = (p.distance_m, p.camera_height_m);
        if current.as_ref().is_none_or(|c| c.0 != place) {
            current = Some((place, tracker(forest, DEFAULT_OFFSETS)));
        }
        let t = &mut current.as_mut().unwrap().1;
        let pose = p.pose();
        for _ in 0..frames {
            let raw = render_raw(&pose, &options(seed), k);
            t.track(&raw, k as f64 / FPS);
            k += 1;
            if !t.last_points().is_empty() {
                out.push((p.name, pose, t.last_points().to_vec()));
            }
        }
    }
    out
}

/// Residuals larger than this (m) are gross failures (a part lost or captured by a
/// mislabelled blob), left out of the fit.
const GROSS_M: f64 = 0.3;

/// Least-squares `body_m` of the joints in `rows` (the depth pushes kept): the estimate is
/// linear in `body_m`, so its Jacobian is read off by finite differences around `base`.
fn fit_body_offsets(
    data: &[(Pose, Vec<LabelledPoint>)],
    base: [JointOffset; 15],
    rows: &[usize],
) -> [JointOffset; 15] {
    let cfg = |offsets| JointConfig {
        offsets,
        ..JointConfig::default()
    };
    let mut zero = base;
    for &r in rows {
        zero[r].body_m = [0.0; 3];
        for j in Joint::CANONICAL {
            if row(j) == r {
                zero[j as usize].body_m = [0.0; 3];
            }
        }
    }
    // normal equations per row
    let mut ata = [[[0.0f64; 3]; 3]; 15];
    let mut atb = [[0.0f64; 3]; 15];
    for (pose, pts) in data {
        let e0 = estimate_joints(pts, &cfg(zero)).joints;
        let unit: [_; 3] = std::array::from_fn(|k| {
            let mut o = zero;
            for j in Joint::CANONICAL {
                if rows.contains(&row(j)) {
                    o[j as usize].body_m[k] = 1.0;
                }
            }
            estimate_joints(pts, &cfg(o)).joints
        });
        for j in Joint::CANONICAL {
            let (r, i) = (row(j), j as usize);
            if !rows.contains(&r) {
                continue;
            }
            let (Some(p0), [Some(u0), Some(u1), Some(u2)]) = (e0[i], unit.map(|u| u[i])) else {
                continue;
            };
            let res = sub(pose[j], p0.position_m);
            if norm(res) > GROSS_M {
                continue;
            }
            let cols = [u0, u1, u2].map(|u| sub(u.position_m, p0.position_m));
            for a in 0..3 {
                for b in 0..3 {
                    ata[r][a][b] += dot(cols[a], cols[b]);
                }
                atb[r][a] += dot(cols[a], res);
            }
        }
    }
    let mut out = base;
    for &r in rows {
        // the torso has no outward component: regularise unused columns to 0
        let mut m = ata[r];
        for (a, ma) in m.iter_mut().enumerate() {
            ma[a] += 1e-9;
        }
        let x = solve3(m, atb[r]);
        for j in Joint::CANONICAL {
            if row(j) == r {
                out[j as usize].body_m = x;
            }
        }
    }
    out
}

fn solve3(m: [[f64; 3]; 3], b: [f64; 3]) -> [f64; 3] {
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&m);
    std::array::from_fn(|k| {
        let mut mk = m;
        for i in 0..3 {
            mk[i][k] = b[i];
        }
        det(&mk) / d
    })
}

/// The offsets fitted on `data`: every joint but the torso, then the torso (placed from the
/// shoulders and hips, so after them).
fn calibrate(data: &[(Pose, Vec<LabelledPoint>)]) -> [JointOffset; 15] {
    use Joint::*;
    let rows: Vec<usize> = Joint::CANONICAL
        .iter()
        .filter(|&&j| j != Torso)
        .map(|&j| row(j))
        .fold(Vec::new(), |mut v, r| {
            if !v.contains(&r) {
                v.push(r);
            }
            v
        });
    let first = fit_body_offsets(data, DEFAULT_OFFSETS, &rows);
    fit_body_offsets(data, first, &[Torso as usize])
}

/// Per-joint raw (pre-fit) error: rms and max (m), and the count of frames with the joint.
fn raw_errors(data: &[(Pose, Vec<LabelledPoint>)], offsets: [JointOffset; 15]) -> Vec<[f64; 3]> {
    let cfg = JointConfig {
        offsets,
        ..JointConfig::default()
    };
    let mut acc = vec![[0.0; 3]; 15];
    for (pose, pts) in data {
        for (i, e) in estimate_joints(pts, &cfg).joints.iter().enumerate() {
            if let Some(e) = e {
                let d = dist(e.position_m, pose.joints[i]);
                acc[i][0] += d * d;
                acc[i][1] = f64::max(acc[i][1], d);
                acc[i][2] += 1.0;
            }
        }
    }
    acc.iter()
        .map(|a| [(a[0] / a[2].max(1.0)).sqrt(), a[1], a[2]])
        .collect()
}

fn print_table(title: &str, cols: &[(&str, &[[f64; 3]])]) {
    eprintln!("{title}");
    let mut head = format!("{:>15}", "joint");
    for (name, _) in cols {
        head += &format!(" | {name:>9} rms max mm");
    }
    eprintln!("{head}");
    for j in Joint::CANONICAL {
        let mut line = format!("{:>15}", j.name());
        for (_, e) in cols {
            let e = e[j as usize];
            line += &format!(" | {:>12.0} {:>5.0}", e[0] * 1000.0, e[1] * 1000.0);
        }
        eprintln!("{line}");
    }
    let mut line = format!("{:>15}", "mean rms");
    for (_, e) in cols {
        let m = e.iter().map(|e| e[0]).sum::<f64>() / 15.0;
        line += &format!(" | {:>12.0} {:>5}", m * 1000.0, "");
    }
    eprintln!("{line}");
}

fn print_offsets(o: &[JointOffset; 15]) {
    for j in Joint::CANONICAL {
        let o = o[j as usize];
        eprintln!(
            "    off({:.3}, [{:.3}, {:.3}, {:.3}]), // {}",
            o.depth_push_m,
            o.body_m[0],
            o.body_m[1],
            o.body_m[2],
            j.name().replace('_', " ")
        );
    }
}

/// Recomputes [`FOREST_OFFSETS`] on the calibration postures and prints it, with the raw
/// (pre-fit) errors on the calibration and held-out renders.
#[cfg(feature = "diagnostics")] // prints the calibration of FOREST_OFFSETS (about a minute)
#[test]
fn print_forest_offset_calibration() {
    let Some(forest) = real_forest() else { return };
    let calib = labelled_frames(&forest, &calibration_set(), 4, 1);
    let fitted = calibrate(&calib);
    eprintln!("{} calibration frames; fitted offsets:", calib.len());
    print_offsets(&fitted);
    let held_named = labelled_frames_named(&forest, &held_out_set(), 2, 2);
    let held: Vec<_> = held_named.iter().map(|f| (f.1, f.2.clone())).collect();
    print_by_posture(&held_named, fitted);
    let cols = [
        raw_errors(&calib, DEFAULT_OFFSETS),
        raw_errors(&calib, fitted),
        raw_errors(&held, DEFAULT_OFFSETS),
        raw_errors(&held, fitted),
    ];
    print_table(
        "raw joints (before the fit): calibration / held-out renders",
        &[
            ("cal DEF", &cols[0]),
            ("cal FIT", &cols[1]),
            ("held DEF", &cols[2]),
            ("held FIT", &cols[3]),
        ],
    );
}

/// Per-joint errors (m) of the whole tracker on the held-out postures, for each offset table
/// (run in lockstep on the same frames): per place, `WARMUP` frames of quiet standing (the
/// bone lengths are fixed after 2 s), then each posture for `PER_POSTURE` frames, of which the
/// last `MEASURED` are measured (the fit has settled after the change).
fn tracked_errors(
    forest: &Arc<Forest>,
    tables: &[[JointOffset; 15]],
) -> Vec<Vec<Vec<Option<f64>>>> {
    const WARMUP: u64 = 64;
    const PER_POSTURE: u64 = 10;
    const MEASURED: u64 = 5;
    let postures = held_out_set();
    let mut errors = vec![vec![Vec::new(); 15]; tables.len()];
    let mut places: Vec<(f64, f64)> = Vec::new();
    for p in &postures {
        if !places.contains(&(p.distance_m, p.camera_height_m)) {
            places.push((p.distance_m, p.camera_height_m));
        }
    }
    let mut k = 0u64;
    for place in places {
        let mut trackers: Vec<Tracker> = tables.iter().map(|t| tracker(forest, *t)).collect();
        let here: Vec<&Posture> = postures
            .iter()
            .filter(|p| (p.distance_m, p.camera_height_m) == place)
            .collect();
        let quiet = Posture::quiet("warm-up", place.0, place.1).pose();
        for _ in 0..WARMUP {
            let raw = render_raw(&quiet, &options(3), k);
            for t in &mut trackers {
                t.track(&raw, k as f64 / FPS);
            }
            k += 1;
        }
        for p in here {
            let pose = p.pose();
            for f in 0..PER_POSTURE {
                let raw = render_raw(&pose, &options(3), k);
                for (t, e) in trackers.iter_mut().zip(&mut errors) {
                    let out = t.track(&raw, k as f64 / FPS);
                    if f < PER_POSTURE - MEASURED {
                        continue;
                    }
                    let joints = out.skeleton.map(|s| s.joints).unwrap_or([None; 15]);
                    for (i, j) in joints.iter().enumerate() {
                        e[i].push(j.map(|j| dist(j, pose.joints[i])));
                    }
                }
                k += 1;
            }
        }
    }
    errors
}

/// Per joint: rms and max (m) over the frames with the joint, and the share of frames
/// without it.
fn summary(e: &[Vec<Option<f64>>]) -> Vec<[f64; 3]> {
    e.iter()
        .map(|v| {
            let seen: Vec<f64> = v.iter().flatten().copied().collect();
            let n = seen.len().max(1) as f64;
            [
                (seen.iter().map(|x| x * x).sum::<f64>() / n).sqrt(),
                seen.iter().copied().fold(0.0, f64::max),
                1.0 - seen.len() as f64 / v.len().max(1) as f64,
            ]
        })
        .collect()
}

/// The whole tracker on held-out postures (other angles and places than the calibration's):
/// `FOREST_OFFSETS` must beat `DEFAULT_OFFSETS` in the mean and at the worst joint, within
/// absolute bounds.
#[test]
fn forest_offsets_beat_the_oracle_offsets_on_held_out_postures() {
    let Some(forest) = real_forest() else { return };
    let errors = tracked_errors(&forest, &[DEFAULT_OFFSETS, FOREST_OFFSETS]);
    let old = summary(&errors[0]);
    let new = summary(&errors[1]);
    print_table(
        &format!(
            "tracker on {} held-out frames (per joint rms, max over the frames with the joint)",
            errors[0][0].len()
        ),
        &[("DEFAULT", &old), ("FOREST", &new)],
    );
    for (j, (o, n)) in Joint::CANONICAL.iter().zip(old.iter().zip(&new)) {
        if o[2] > 0.0 || n[2] > 0.0 {
            eprintln!(
                "{:>15} missing in {:.0} % (DEFAULT) / {:.0} % (FOREST) of the frames",
                j.name(),
                o[2] * 100.0,
                n[2] * 100.0
            );
        }
        // the new offsets must not buy accuracy with lost joints
        assert!(n[2] <= o[2] + 0.03, "{j:?} missing more often");
    }
    let mean = |s: &[[f64; 3]]| s.iter().map(|e| e[0]).sum::<f64>() / s.len() as f64;
    let worst = |s: &[[f64; 3]]| s.iter().map(|e| e[0]).fold(0.0, f64::max);
    let (m_old, m_new, w_old, w_new) = (mean(&old), mean(&new), worst(&old), worst(&new));
    eprintln!(
        "mean rms {:.1} → {:.1} cm, worst joint rms {:.1} → {:.1} cm",
        m_old * 100.0,
        m_new * 100.0,
        w_old * 100.0,
        w_new * 100.0
    );
    assert!(m_new < m_old, "mean rms {m_new:.4} not below {m_old:.4}");
    assert!(w_new < w_old, "worst rms {w_new:.4} not below {w_old:.4}");
    assert!(m_new < MEAN_RMS_BOUND_M, "mean rms {m_new:.4} m");
    assert!(w_new < WORST_RMS_BOUND_M, "worst joint rms {w_new:.4} m");
}

/// Bounds of the held-out test, with margin over what was measured (mean of the per-joint
/// rms 2.6 cm, worst joint 6.5 cm, the hands; DEFAULT_OFFSETS 4.6 and 7.9 cm).
const MEAN_RMS_BOUND_M: f64 = 0.035;
const WORST_RMS_BOUND_M: f64 = 0.08;

/// Held-out raw errors per posture (mm, truth − estimate in the camera frame [x, y, z] and
/// |d|) of the limb joints, to see which postures a fixed offset does not cover.
fn print_by_posture(data: &[(&'static str, Pose, Vec<LabelledPoint>)], offsets: [JointOffset; 15]) {
    use Joint::*;
    let cfg = JointConfig {
        offsets,
        ..JointConfig::default()
    };
    for (name, pose, pts) in data.iter().step_by(2) {
        let e = estimate_joints(pts, &cfg).joints;
        let mut line = format!("{name:>28}");
        for j in [
            LeftShoulder,
            LeftElbow,
            LeftHand,
            RightShoulder,
            RightElbow,
            RightHand,
            LeftKnee,
            LeftFoot,
            RightFoot,
        ] {
            match e[j as usize] {
                Some(p) => {
                    let d = sub(pose[j], p.position_m);
                    line += &format!(
                        " | {:>4.0} {:>4.0} {:>4.0}",
                        d[0] * 1000.0,
                        d[1] * 1000.0,
                        d[2] * 1000.0
                    );
                }
                None => line += " |    absent     ",
            }
        }
        eprintln!("{line}");
    }
    eprintln!("columns: l shoulder, l elbow, l hand, r shoulder, r elbow, r hand, l knee, l foot, r foot (x y z mm)");
}

/// The held-out frames whose raw hand is more than 10 cm off: what the forest calls the
/// pixels around the true hand, and where the hand labels are.
#[cfg(feature = "diagnostics")] // a diagnostic print
#[test]
fn print_bad_hand_labels() {
    use crate::parts::BodyPart;
    let Some(forest) = real_forest() else { return };
    let cfg = JointConfig::for_forest();
    for (name, pose, pts) in labelled_frames_named(&forest, &held_out_set(), 2, 2) {
        let est = estimate_joints(&pts, &cfg);
        for (j, part) in [
            (Joint::LeftHand, BodyPart::LeftHand),
            (Joint::RightHand, BodyPart::RightHand),
        ] {
            let Some(e) = est.joints[j as usize] else {
                continue;
            };
            let d = sub(e.position_m, pose[j]);
            if norm(d) < 0.1 {
                continue;
            }
            let mut near = std::collections::BTreeMap::new();
            let mut n_part = 0;
            let mut n_part_near = 0;
            for p in &pts {
                let q = p.point_m.map(f64::from);
                let close = dist(q, pose[j]) < 0.09;
                if close {
                    *near.entry(format!("{:?}", p.part)).or_insert(0) += 1;
                }
                if p.part == part {
                    n_part += 1;
                    n_part_near += usize::from(close);
                }
            }
            eprintln!(
                "{name} {j:?}: est − truth [{:.0} {:.0} {:.0}] mm; {n_part} {part:?} pixels, {n_part_near} near the hand; near the hand {near:?}",
                d[0] * 1000.0,
                d[1] * 1000.0,
                d[2] * 1000.0
            );
        }
    }
}
