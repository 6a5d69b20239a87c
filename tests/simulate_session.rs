//! The simulated session: structure, determinism, the noise-free exactness the identification
//! relies on, and the sizes of the realistic errors.

// Index loops read best in this numeric test code.
#![allow(clippy::needless_range_loop)]

use std::collections::BTreeMap;

use sesc::recording::{Joint, Record, SkeletonFrame, Source};
use sesc::simulate::*;

fn config(seed: u64, postures: usize, noise: NoiseConfig) -> SimulationConfig {
    let mut c = SimulationConfig::new(seed);
    c.postures = postures;
    c.noise = noise;
    c
}

fn cop(kg: &[f64; 4], spacing_mm: [f64; 2]) -> [f64; 2] {
    let [tr, br, tl, bl] = *kg;
    let f = tr + br + tl + bl;
    [
        spacing_mm[0] / 2000.0 * ((tr + br) - (tl + bl)) / f,
        spacing_mm[1] / 2000.0 * ((tl + tr) - (bl + br)) / f,
    ]
}

fn skeletons(s: &SimulatedSession) -> impl Iterator<Item = &SkeletonFrame> {
    s.records.iter().filter_map(|r| match r {
        Record::Skeleton(k) => Some(&**k),
        _ => None,
    })
}

/// The hold that contains `t` at least `margin` from its ends.
fn hold_at(s: &SimulatedSession, t: f64, margin: f64) -> Option<&TruePosture> {
    s.truth
        .postures
        .iter()
        .find(|p| t >= p.t_start + margin && t <= p.t_end - margin)
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn sd(xs: &[f64]) -> f64 {
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt()
}

#[test]
fn true_parameters_give_every_postures_com() {
    for seed in [1, 2, 3] {
        let s = simulate(&config(seed, 20, NoiseConfig::realistic())).unwrap();
        let t = &s.truth;
        for p in &t.postures {
            let c = sesc_com_reduced(&t.reduced_parameters_m, &p.joints_board_m).unwrap();
            let c2 = sesc_com_per_side(&t.per_side_parameters_m, &p.joints_board_m).unwrap();
            assert!(
                dist(c, p.com_m) < 1e-12,
                "posture {}: {c:?} vs {:?}",
                p.index,
                p.com_m
            );
            assert!(dist(c2, p.com_m) < 1e-12);
        }
        // The parameters are those of the subject (eqs. 4–11 from the stored segments).
        let sub = &t.subject;
        let (m, l, f) = (&sub.masses_kg, &sub.lengths_m, &sub.com_fractions);
        let r2 = (m.upper_arm * f.upper_arm * l.upper_arm + m.forearm * l.upper_arm) / sub.mass_kg;
        let r7 = m.shank * f.shank * l.shank / sub.mass_kg;
        assert!((t.reduced_parameters_m[3] - r2).abs() < 1e-15);
        assert!((t.reduced_parameters_m[6] - r7).abs() < 1e-15);
        let total = m.torso + 2.0 * (m.upper_arm + m.forearm + m.thigh + m.shank);
        assert!((total - sub.mass_kg).abs() < 1e-9);
    }
}

#[test]
fn postures_are_balanced_over_the_support_with_the_feet_on_the_board() {
    for seed in [4, 5] {
        let s = simulate(&config(seed, 30, NoiseConfig::none())).unwrap();
        let t = &s.truth;
        let feet = [t.feet.left_foot_m, t.feet.right_foot_m];
        let h = t.subject.lengths_m.foot_height;
        for f in feet {
            // On the Wii board's top (511 × 316 mm), a few cm behind its centre, ~8 cm up.
            assert!(f[0].abs() > 0.09 && f[0].abs() < 0.14 && f[1].abs() < 0.05);
            assert!((0.06..0.10).contains(&f[2]) && f[2] == h);
        }
        let mut single = 0;
        for p in &t.postures {
            let names = ["left_foot", "right_foot"];
            let down: Vec<usize> = match p.stance.as_str() {
                "both" => vec![0, 1],
                "left" => vec![0],
                "right" => vec![1],
                other => panic!("stance {other}"),
            };
            if down.len() == 1 {
                single += 1;
            }
            for (i, name) in names.iter().enumerate() {
                let j = p.joints_board_m[*name];
                if down.contains(&i) {
                    assert!(
                        dist(j, feet[i]) < 1e-9,
                        "posture {}: {name} off its mark",
                        p.index
                    );
                } else {
                    assert!(j[2] > h + 0.05, "posture {}: raised foot too low", p.index);
                }
            }
            // The CoM projection inside the support (feet 9 cm wide, heel 6 cm behind the foot
            // joint, toes 17 cm in front).
            let xs: Vec<f64> = down.iter().map(|&i| feet[i][0]).collect();
            let ys: Vec<f64> = down.iter().map(|&i| feet[i][1]).collect();
            let x_lo = xs.iter().cloned().fold(f64::INFINITY, f64::min) - 0.045;
            let x_hi = xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max) + 0.045;
            let y_lo = ys.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - 0.06;
            let y_hi = ys.iter().cloned().fold(f64::INFINITY, f64::min) + 0.17;
            let c = p.com_m;
            assert!(
                c[0] > x_lo && c[0] < x_hi && c[1] > y_lo && c[1] < y_hi,
                "posture {} {}: CoM {c:?}",
                p.index,
                p.label
            );
            // Every joint above the board.
            for (name, j) in &p.joints_board_m {
                assert!(
                    j[2] >= h - 1e-9,
                    "posture {}: {name} below the foot height",
                    p.index
                );
            }
        }
        assert!(single >= 3, "only {single} single-leg postures");
    }
}

#[test]
fn the_posture_library_excites_every_parameter() {
    let s = simulate(&config(6, 40, NoiseConfig::none())).unwrap();
    let labels: Vec<&str> = s.truth.postures.iter().map(|p| p.label.as_str()).collect();
    assert_eq!(labels[0], "standing, arms down");
    for needle in [
        "arms forward",
        "arms sideways",
        "arms up",
        "lean forward",
        "lean back",
        "twist",
        "squat",
        "single-leg stance on left",
        "single-leg stance on right",
        "combination",
    ] {
        assert!(
            labels.iter().any(|l| l.contains(needle)),
            "no posture with {needle:?}"
        );
    }
    // Each limb segment's direction varies across postures.
    let dir_z = |p: &TruePosture, a: &str, b: &str| {
        let (pa, pb) = (p.joints_board_m[a], p.joints_board_m[b]);
        (pb[2] - pa[2]) / dist(pa, pb)
    };
    for (a, b) in [
        ("right_shoulder", "right_elbow"),
        ("left_elbow", "left_hand"),
        ("left_hip", "left_knee"),
        ("right_knee", "right_foot"),
    ] {
        // Angle from the vertical, degrees.
        let angles: Vec<f64> = s
            .truth
            .postures
            .iter()
            .map(|p| dir_z(p, a, b).acos().to_degrees())
            .collect();
        assert!(
            sd(&angles) > 8.0,
            "{a}→{b} barely moves: sd {}°",
            sd(&angles)
        );
    }
}

#[test]
fn the_same_config_gives_identical_sessions_and_the_subject_follows_subject_seed() {
    let c = config(7, 6, NoiseConfig::realistic());
    let a = simulate(&c).unwrap();
    let b = simulate(&c).unwrap();
    assert_eq!(a, b);

    let mut other = c.clone();
    other.seed = 8;
    let o = simulate(&other).unwrap();
    assert_eq!(o.truth.subject, a.truth.subject);
    assert_eq!(o.truth.reduced_parameters_m, a.truth.reduced_parameters_m);
    assert_eq!(o.truth.tracker, a.truth.tracker);
    assert_eq!(o.header.subject, a.header.subject);
    assert_ne!(o.truth.postures[1].label, a.truth.postures[1].label);
    assert_ne!(o.records.len(), a.records.len());
    assert_ne!(o.truth.board_offset_kg, a.truth.board_offset_kg);

    let mut subject = c.clone();
    subject.subject_seed = 9;
    let p = simulate(&subject).unwrap();
    assert_ne!(p.truth.subject, a.truth.subject);
    assert_ne!(p.truth.tracker, a.truth.tracker);

    // Switching the noise off changes neither the subject, nor the postures, nor the timing.
    let quiet = simulate(&config(7, 6, NoiseConfig::none())).unwrap();
    assert_eq!(quiet.truth.subject, a.truth.subject);
    let times = |s: &SimulatedSession| {
        s.records
            .iter()
            .map(|r| (r.source(), r.t()))
            .collect::<Vec<_>>()
    };
    assert_eq!(times(&quiet), times(&a));
    for (q, r) in quiet.truth.postures.iter().zip(&a.truth.postures) {
        assert_eq!((q.label.as_str(), q.com_m), (r.label.as_str(), r.com_m));
    }
}

#[test]
fn records_are_sorted_and_streams_have_the_documented_timing() {
    let s = simulate(&config(10, 20, NoiseConfig::realistic())).unwrap();
    let t = &s.truth;
    for w in s.records.windows(2) {
        assert!(w[0].t() <= w[1].t());
    }
    let times = |src: Source| -> Vec<f64> {
        s.records
            .iter()
            .filter(|r| r.source() == src)
            .map(|r| r.t())
            .collect()
    };
    let board = times(Source::Board);
    let skel = times(Source::Skeleton);
    let accel = times(Source::Accel);
    for ts in [&board, &skel, &accel] {
        assert!(
            ts.windows(2).all(|w| w[1] > w[0]),
            "t not strictly increasing"
        );
        assert!(ts[0] >= 0.0);
    }
    let gaps = |ts: &[f64]| ts.windows(2).map(|w| w[1] - w[0]).collect::<Vec<_>>();
    // Board ~100 Hz, N(10 ms, 1 ms), occasionally 20 ms.
    let bg = gaps(&board);
    let mean = bg.iter().sum::<f64>() / bg.len() as f64;
    assert!(
        (0.0098..0.0105).contains(&mean),
        "board mean interval {mean}"
    );
    assert!(bg.iter().any(|&g| (g - 0.020).abs() < 1e-9));
    assert!(bg.iter().all(|&g| (0.0059..0.0201).contains(&g)));
    // Skeleton: frames k/30 s apart with jitter, ≈ 24 Hz, and stalls of 0.3–0.8 s.
    let sg = gaps(&skel);
    let stalls = sg.iter().filter(|&&g| g > 0.25).count();
    assert!(
        (1..=3).contains(&stalls),
        "{stalls} stalls in {:.0} s",
        skel[skel.len() - 1] - skel[0]
    );
    let regular: Vec<f64> = sg.iter().cloned().filter(|&g| g < 0.25).collect();
    let rate = 1.0 / (regular.iter().sum::<f64>() / regular.len() as f64);
    assert!((22.0..26.0).contains(&rate), "skeleton rate {rate}");
    let singles = regular.iter().filter(|&&g| g < 0.05).count() as f64 / regular.len() as f64;
    assert!(
        (0.65..0.85).contains(&singles),
        "share of 1/30 s intervals {singles}"
    );
    assert!(sg.iter().all(|&g| g < 0.9));
    // Accel ~10 Hz over the whole session.
    let ag = gaps(&accel);
    let am = ag.iter().sum::<f64>() / ag.len() as f64;
    assert!((0.095..0.105).contains(&am));
    // The skeleton lives while the subject is on the board; the board and accel the whole time.
    assert!(skel[0] >= t.subject_on_s && skel[skel.len() - 1] <= t.subject_off_s);
    assert!((1.7..2.3).contains(&t.subject_on_s));
    assert!(board[0] < 0.011 && board[board.len() - 1] > t.subject_off_s + 0.8);
    // Empty board before: loads ≈ 0 (offsets and noise only).
    for r in &s.records {
        if let Record::Board(b) = r {
            if b.t < t.subject_on_s {
                assert!(b.kg.iter().all(|k| k.abs() < 1.0), "{:?}", b.kg);
            } else if b.t > t.postures[0].t_start {
                let total: f64 = b.kg.iter().sum();
                if b.t < t.postures[t.postures.len() - 1].t_end {
                    assert!((total - t.subject.mass_kg).abs() < 1.5);
                }
            }
        }
    }
    // A mark at the start of every hold.
    let marks: Vec<(f64, String)> = s
        .records
        .iter()
        .filter_map(|r| match r {
            Record::Mark(m) => Some((m.t, m.label.clone())),
            _ => None,
        })
        .collect();
    assert_eq!(marks.len(), t.postures.len());
    for (m, p) in marks.iter().zip(&t.postures) {
        assert_eq!(m.0, p.t_start);
        assert_eq!(m.1, format!("posture {}: {}", p.index, p.label));
        assert!(p.t_end - p.t_start >= 3.0 && p.t_end - p.t_start <= 5.0);
    }
    for w in t.postures.windows(2) {
        let gap = w[1].t_start - w[0].t_end;
        assert!((1.0..=2.0).contains(&gap), "transition {gap}");
    }
    // The header.
    let h = &s.header;
    assert_eq!(h.version, 1);
    assert_eq!(
        h.camera.pose_in_board.unwrap().rotation,
        t.camera_pose.rotation
    );
    assert!((h.subject.height_m.unwrap() - t.subject.height_m).abs() <= 0.005 + 1e-12);
    assert!((h.subject.mass_kg.unwrap() - t.subject.mass_kg).abs() <= 0.05 + 1e-12);
    assert_eq!(h.board.sensor_spacing_mm, [433.0, 238.0]);
}

#[test]
fn the_default_camera_is_in_front_pitched_up_a_few_degrees() {
    let c = SimulationConfig::new(1).camera_pose;
    assert_eq!(c.translation_m, [0.0, 2.8, 0.8]);
    // The optical axis points at the subject (−y) and a little up.
    let axis = [c.rotation[0][2], c.rotation[1][2], c.rotation[2][2]];
    assert!(
        axis[1] < -0.99 && axis[2] > 0.03 && axis[2] < 0.1,
        "{axis:?}"
    );
    let level = camera_pose(0.0, [0.0, 2.8, 0.8]);
    assert_eq!(
        level.rotation,
        [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]
    );
}

#[test]
fn noise_free_skeleton_cop_and_accel_are_exact() {
    let s = simulate(&config(12, 10, NoiseConfig::none())).unwrap();
    let t = &s.truth;
    let cam = t.camera();
    let mut frames = 0;
    let mut boards = 0;
    for r in &s.records {
        match r {
            Record::Skeleton(k) => {
                // Every joint, confidence 1.
                for j in Joint::CANONICAL {
                    assert!(k.joint(j).is_some());
                    assert_eq!(k.confidence[j.index()], Some(1.0));
                }
                if let Some(p) = hold_at(&s, k.t, 0.0) {
                    for j in Joint::CANONICAL {
                        let want = cam.board_to_camera(p.joints_board_m[j.name()]);
                        assert!(
                            dist(k.joint(j).unwrap(), want) < 1e-9,
                            "{} at {}",
                            j.name(),
                            k.t
                        );
                    }
                    frames += 1;
                }
            }
            Record::Board(b) => {
                if let Some(p) = hold_at(&s, b.t, 0.05) {
                    let c = cop(&b.kg, t.sensor_spacing_mm);
                    let e = ((c[0] - p.com_m[0]).powi(2) + (c[1] - p.com_m[1]).powi(2)).sqrt();
                    assert!(e < 1e-6, "CoP off the CoM by {e} at {}", b.t);
                    let total: f64 = b.kg.iter().sum();
                    assert!((total - t.subject.mass_kg).abs() < 1e-9);
                    boards += 1;
                }
                if b.t < t.subject_on_s || b.t > t.subject_off_s {
                    assert_eq!(b.kg, [0.0; 4]);
                }
            }
            Record::Accel(a) => {
                // Rᵀ·(0, 0, −9.81): the third row of R, times −9.81.
                let r = t.camera_pose.rotation;
                for i in 0..3 {
                    assert!((a.mps2[i] + 9.81 * r[2][i]).abs() < 1e-12);
                }
            }
            Record::Mark(_) => {}
        }
    }
    assert!(
        frames > 500 && boards > 2500,
        "{frames} frames, {boards} board samples in holds"
    );
}

#[test]
fn during_transitions_the_cop_leads_the_com() {
    // Without sway the CoP departs from the CoM only by (z/g)·a, i.e. only while moving.
    let s = simulate(&config(13, 8, NoiseConfig::none())).unwrap();
    let t = &s.truth;
    let mut moving_dev: f64 = 0.0;
    for r in &s.records {
        if let Record::Board(b) = r {
            let inside = t
                .postures
                .iter()
                .any(|p| b.t >= p.t_start && b.t <= p.t_end);
            if !inside && b.t > t.postures[0].t_end && b.t < t.postures[7].t_start {
                let c = cop(&b.kg, t.sensor_spacing_mm);
                let prev = t.postures.iter().rev().find(|p| p.t_end < b.t).unwrap();
                let next = t.postures.iter().find(|p| p.t_start > b.t).unwrap();
                // Somewhere near the segment between the two holds' CoMs, never wildly off.
                let lo = prev.com_m[0].min(next.com_m[0]) - 0.15;
                let hi = prev.com_m[0].max(next.com_m[0]) + 0.15;
                assert!(c[0] > lo && c[0] < hi, "CoP x {} at {}", c[0], b.t);
                moving_dev = moving_dev.max(
                    (c[1] - prev.com_m[1])
                        .abs()
                        .min((c[1] - next.com_m[1]).abs()),
                );
            }
        }
    }
    assert!(
        moving_dev > 1e-3,
        "the CoP never left the CoMs: {moving_dev}"
    );
}

/// The skeleton joints of two sessions that differ only in one noise source, per frame (camera
/// frame), for joints present in both.
fn differences(
    a: &SimulatedSession,
    b: &SimulatedSession,
) -> Vec<(f64, Joint, [f64; 3], Option<f64>)> {
    let mut out = Vec::new();
    for (x, y) in skeletons(a).zip(skeletons(b)) {
        assert_eq!(x.t, y.t);
        for j in Joint::CANONICAL {
            if let (Some(p), Some(q)) = (x.joint(j), y.joint(j)) {
                out.push((
                    x.t,
                    j,
                    [p[0] - q[0], p[1] - q[1], p[2] - q[2]],
                    x.confidence[j.index()],
                ));
            }
        }
    }
    out
}

#[test]
fn per_frame_noise_has_the_documented_size() {
    let real = NoiseConfig::realistic();
    let a = simulate(&config(14, 10, real.clone())).unwrap();
    let mut quiet = real.clone();
    quiet.frame_noise = None;
    let b = simulate(&config(14, 10, quiet)).unwrap();
    let d = differences(&a, &b);
    let f = real.frame_noise.unwrap();
    let clean: Vec<_> = d.iter().filter(|x| x.3 == Some(1.0)).collect();
    for (axis, want) in [(0, f.sd_x_m), (1, f.sd_y_m), (2, f.sd_z_m)] {
        let v: Vec<f64> = clean.iter().map(|x| x.2[axis]).collect();
        let got = sd(&v);
        assert!(
            (got / want - 1.0).abs() < 0.2,
            "axis {axis}: sd {got} vs {want}"
        );
    }
    let noisy: Vec<f64> = d
        .iter()
        .filter(|x| x.3 != Some(1.0))
        .map(|x| x.2[2])
        .collect();
    let share = noisy.len() as f64 / d.len() as f64;
    assert!(
        (0.02..0.09).contains(&share),
        "share of noisy frames {share}"
    );
    assert!((sd(&noisy) / (f.sd_z_m * f.noisy_frame_scale) - 1.0).abs() < 0.3);
    for x in &d {
        if x.3 != Some(1.0) {
            assert_eq!(x.3, Some(1.0 / f.noisy_frame_scale));
        }
    }
}

#[test]
fn subject_fixed_biases_have_the_documented_sizes() {
    // (1) Pooled over subjects, the drawn offsets have the configured sd.
    let real = NoiseConfig::realistic();
    let mut all = Vec::new();
    let mut fractions = Vec::new();
    for subject in 0..8 {
        let mut c = config(1, 1, real.clone());
        c.subject_seed = subject;
        let s = simulate(&c).unwrap();
        for b in s.truth.tracker.segment_bias_m.values() {
            all.extend_from_slice(b);
        }
        fractions.extend(s.truth.tracker.surface_fraction.values().cloned());
        let m: Vec<f64> = s
            .truth
            .tracker
            .posture_matrix_m
            .values()
            .flatten()
            .flatten()
            .cloned()
            .collect();
        assert!(
            (sd(&m) / 0.03 - 1.0).abs() < 0.25,
            "posture matrix sd {}",
            sd(&m)
        );
    }
    assert!(
        (sd(&all) / 0.015 - 1.0).abs() < 0.15,
        "segment bias sd {}",
        sd(&all)
    );
    assert!(fractions.iter().all(|f| (0.4..=0.8).contains(f)));
    assert!(sd(&fractions) > 0.08);

    // In the skeleton: with only the segment bias on, each joint sits exactly its offset's length
    // away from the truth (the offset turns with the segment, so its length is all that is fixed).
    let mut only = NoiseConfig::none();
    only.segment_bias = real.segment_bias.clone();
    let a = simulate(&config(15, 8, only)).unwrap();
    let cam = a.truth.camera();
    for k in skeletons(&a) {
        if let Some(p) = hold_at(&a, k.t, 0.0) {
            for j in Joint::CANONICAL {
                let want = cam.board_to_camera(p.joints_board_m[j.name()]);
                let b = a.truth.tracker.segment_bias_m[j.name()];
                let len = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
                assert!((dist(k.joint(j).unwrap(), want) - len).abs() < 1e-9);
            }
        }
    }

    // (2) With only the surface bias, each joint is moved straight toward the camera by
    // fraction × radius.
    let mut only = NoiseConfig::none();
    only.surface_bias = real.surface_bias.clone();
    let a = simulate(&config(15, 8, only)).unwrap();
    let radius: BTreeMap<&str, f64> = [
        ("head", 0.09),
        ("neck", 0.05),
        ("torso", 0.10),
        ("left_shoulder", 0.05),
        ("right_shoulder", 0.05),
        ("left_elbow", 0.04),
        ("right_elbow", 0.04),
        ("left_hand", 0.03),
        ("right_hand", 0.03),
        ("left_hip", 0.08),
        ("right_hip", 0.08),
        ("left_knee", 0.05),
        ("right_knee", 0.05),
        ("left_foot", 0.04),
        ("right_foot", 0.04),
    ]
    .into_iter()
    .collect();
    for k in skeletons(&a).take(2000) {
        if let Some(p) = hold_at(&a, k.t, 0.0) {
            for j in Joint::CANONICAL {
                let want = cam.board_to_camera(p.joints_board_m[j.name()]);
                let got = k.joint(j).unwrap();
                let off = a.truth.tracker.surface_fraction[j.name()] * radius[j.name()];
                let nw = (want[0].powi(2) + want[1].powi(2) + want[2].powi(2)).sqrt();
                let ng = (got[0].powi(2) + got[1].powi(2) + got[2].powi(2)).sqrt();
                assert!((nw - ng - off).abs() < 1e-9, "{}", j.name());
                // Same direction from the camera.
                assert!(
                    dist(
                        [got[0] / ng, got[1] / ng, got[2] / ng],
                        [want[0] / nw, want[1] / nw, want[2] / nw]
                    ) < 1e-12
                );
            }
        }
    }

    // (3) With only the posture-dependent error: constant within a hold, different across
    // postures, tens of millimetres.
    let mut only = NoiseConfig::none();
    only.posture_error = real.posture_error.clone();
    let a = simulate(&config(16, 12, only)).unwrap();
    let mut per_posture: BTreeMap<usize, Vec<[f64; 3]>> = BTreeMap::new();
    for k in skeletons(&a) {
        if let Some(p) = hold_at(&a, k.t, 0.0) {
            let want = cam.board_to_camera(p.joints_board_m["right_hand"]);
            let got = k.joint(Joint::RightHand).unwrap();
            per_posture.entry(p.index).or_default().push([
                got[0] - want[0],
                got[1] - want[1],
                got[2] - want[2],
            ]);
        }
    }
    let mut sizes = Vec::new();
    for offs in per_posture.values() {
        for o in offs {
            assert!(dist(*o, offs[0]) < 1e-12, "not repeatable within a hold");
        }
        sizes.push(dist(offs[0], [0.0; 3]));
    }
    let mean = sizes.iter().sum::<f64>() / sizes.len() as f64;
    assert!(
        sizes.iter().cloned().fold(0.0, f64::max) > 0.03,
        "posture errors all small: {sizes:?}"
    );
    assert!(
        (0.01..0.12).contains(&mean),
        "mean posture error of the hand {mean}"
    );
}

#[test]
fn dropouts_remove_about_one_percent_of_joints_and_sometimes_a_limb() {
    let mut noise = NoiseConfig::none();
    noise.dropouts = NoiseConfig::realistic().dropouts;
    let s = simulate(&config(17, 20, noise)).unwrap();
    let mut missing = 0usize;
    let mut total = 0usize;
    let mut limb_frames = 0;
    for k in skeletons(&s) {
        for j in Joint::CANONICAL {
            total += 1;
            if k.joint(j).is_none() {
                missing += 1;
            }
        }
        let arm = k.joint(Joint::LeftElbow).is_none() && k.joint(Joint::LeftHand).is_none();
        let arm2 = k.joint(Joint::RightElbow).is_none() && k.joint(Joint::RightHand).is_none();
        let leg = k.joint(Joint::LeftKnee).is_none() && k.joint(Joint::LeftFoot).is_none();
        let leg2 = k.joint(Joint::RightKnee).is_none() && k.joint(Joint::RightFoot).is_none();
        if arm || arm2 || leg || leg2 {
            limb_frames += 1;
        }
    }
    let share = missing as f64 / total as f64;
    assert!((0.007..0.025).contains(&share), "missing share {share}");
    assert!(limb_frames >= 4, "no limb lost ({limb_frames} frames)");
}

#[test]
fn board_and_accel_errors_have_the_documented_sizes() {
    let real = NoiseConfig::realistic();
    let s = simulate(&config(18, 4, real.clone())).unwrap();
    let t = &s.truth;
    // Empty board: per-sensor mean = tare offset, sd = per-sample noise.
    let mut empty: [Vec<f64>; 4] = Default::default();
    for r in &s.records {
        if let Record::Board(b) = r {
            if b.t < t.subject_on_s || b.t > t.subject_off_s {
                for i in 0..4 {
                    empty[i].push(b.kg[i]);
                }
            }
        }
    }
    for i in 0..4 {
        let n = empty[i].len() as f64;
        let mean = empty[i].iter().sum::<f64>() / n;
        let noise = sd(&empty[i]);
        assert!(
            (noise / 0.04 - 1.0).abs() < 0.2,
            "sensor {i}: noise sd {noise}"
        );
        assert!((mean - t.board_offset_kg[i]).abs() < 4.0 * 0.04 / n.sqrt());
    }
    assert!(t.board_offset_kg.iter().any(|o| o.abs() > 0.02));
    // Accel: gravity + bias + noise.
    let r = t.camera_pose.rotation;
    let mut res: [Vec<f64>; 3] = Default::default();
    for rec in &s.records {
        if let Record::Accel(a) = rec {
            for i in 0..3 {
                res[i].push(a.mps2[i] + 9.81 * r[2][i] - t.accel_bias_mps2[i]);
            }
        }
    }
    for v in &res {
        let n = v.len() as f64;
        let m = v.iter().sum::<f64>() / n;
        assert!(m.abs() < 4.0 * 0.05 / n.sqrt());
        assert!((sd(v) / 0.05 - 1.0).abs() < 0.2);
    }
}

#[test]
fn sway_keeps_holds_static_but_not_frozen() {
    // The identification needs 1 s windows with CoP sd < 3 mm; sway must allow that yet be there.
    let s = simulate(&config(19, 12, NoiseConfig::realistic())).unwrap();
    let t = &s.truth;
    let mut windows = 0;
    let mut quiet = 0;
    let mut moving_holds = 0;
    for p in &t.postures {
        let cops: Vec<(f64, [f64; 2])> = s
            .records
            .iter()
            .filter_map(|r| match r {
                Record::Board(b) if b.t >= p.t_start && b.t <= p.t_end => {
                    Some((b.t, cop(&b.kg, t.sensor_spacing_mm)))
                }
                _ => None,
            })
            .collect();
        let ys: Vec<f64> = cops.iter().map(|c| c.1[1]).collect();
        if sd(&ys) > 0.0005 {
            moving_holds += 1;
        }
        let mut w0 = p.t_start;
        while w0 + 1.0 <= p.t_end {
            let xs: Vec<f64> = cops
                .iter()
                .filter(|c| c.0 >= w0 && c.0 < w0 + 1.0)
                .map(|c| c.1[0])
                .collect();
            let ys: Vec<f64> = cops
                .iter()
                .filter(|c| c.0 >= w0 && c.0 < w0 + 1.0)
                .map(|c| c.1[1])
                .collect();
            windows += 1;
            if sd(&xs) < 0.003 && sd(&ys) < 0.003 {
                quiet += 1;
            }
            w0 += 0.5;
        }
        // The mean CoP of the hold is near the un-swayed CoM.
        let mx = cops.iter().map(|c| c.1[0]).sum::<f64>() / cops.len() as f64;
        let my = ys.iter().sum::<f64>() / ys.len() as f64;
        assert!(
            (mx - p.com_m[0]).abs() < 0.008 && (my - p.com_m[1]).abs() < 0.008,
            "posture {}",
            p.index
        );
    }
    assert!(
        quiet as f64 >= 0.8 * windows as f64,
        "{quiet} of {windows} windows static"
    );
    assert!(
        moving_holds == t.postures.len(),
        "sway missing in some holds"
    );
}

#[test]
fn truth_round_trips_through_json_and_refuses_other_formats() {
    let s = simulate(&config(20, 3, NoiseConfig::realistic())).unwrap();
    let json = s.truth.to_json_string();
    let back = Truth::from_json_str(&json).unwrap();
    // serde_json's float parsing may differ in the last bit; compare values within 1e-12.
    assert_eq!(back.postures.len(), s.truth.postures.len());
    assert_eq!(back.subject.sex, s.truth.subject.sex);
    assert_eq!(back.noise, s.truth.noise);
    for k in 0..7 {
        assert!((back.reduced_parameters_m[k] - s.truth.reduced_parameters_m[k]).abs() < 1e-15);
    }
    for (a, b) in back.postures.iter().zip(&s.truth.postures) {
        assert_eq!(a.label, b.label);
        assert!(dist(a.com_m, b.com_m) < 1e-12);
        for (name, j) in &a.joints_board_m {
            assert!(dist(*j, b.joints_board_m[name]) < 1e-12);
        }
    }
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["format"], "sesc-simulation-truth");
    assert_eq!(
        v["postures"][0]["joints_board_m"]["left_hip"]
            .as_array()
            .unwrap()
            .len(),
        3
    );

    let other = json.replacen("sesc-simulation-truth", "something-else", 1);
    assert!(matches!(
        Truth::from_json_str(&other),
        Err(SimulationError::Format(_))
    ));
    let newer = json.replacen("\"version\": 1", "\"version\": 2", 1);
    assert!(matches!(
        Truth::from_json_str(&newer),
        Err(SimulationError::Format(_))
    ));
    assert!(Truth::from_json_str("{not json").is_err());
}

#[test]
fn invalid_configs_are_refused_with_the_setting_named() {
    let mut c = SimulationConfig::new(1);
    c.postures = 0;
    let e = simulate(&c).unwrap_err().to_string();
    assert!(e.contains("postures"), "{e}");
    let mut c = SimulationConfig::new(1);
    c.camera_pose.rotation[0][0] = 2.0;
    assert!(simulate(&c)
        .unwrap_err()
        .to_string()
        .contains("camera_pose"));
    let mut c = SimulationConfig::new(1);
    c.timing.hold_s = [5.0, 3.0];
    assert!(simulate(&c)
        .unwrap_err()
        .to_string()
        .contains("timing.hold_s"));
}
