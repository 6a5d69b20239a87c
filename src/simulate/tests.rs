//! Unit tests of the simulator's internals (the public behaviour is tested in tests/simulate_*.rs).

// Index loops read best in this numeric test code.
#![allow(clippy::needless_range_loop)]

use nalgebra::Matrix3;
use rand::Rng;

use super::body::*;
use super::posture::*;
use super::rng::stream_rng;

fn random_unit(rng: &mut impl Rng) -> V3 {
    loop {
        let v = V3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 0.1 && n < 1.0 {
            return v / n;
        }
    }
}

/// A body in an arbitrary configuration: random torso rotation and position, every limb segment
/// pointing anywhere.
fn random_configuration(body: &Body, rng: &mut impl Rng) -> ([V3; N_JOINTS], Matrix3<f64>) {
    let rot = rot_z(rng.random_range(-3.0..3.0))
        * rot_x(rng.random_range(-1.5..1.5))
        * rot_y(rng.random_range(-1.5..1.5));
    let d1 = V3::new(
        rng.random_range(-0.3..0.3),
        rng.random_range(-0.3..0.3),
        rng.random_range(0.5..1.2),
    );
    let mut j = [V3::zeros(); N_JOINTS];
    for &k in &TORSO_JOINTS {
        j[k] = d1 + rot * body.torso_local[k];
    }
    for (p, a, b, la, lb) in [
        (L_SHOULDER, L_ELBOW, L_HAND, body.upper_arm, body.forearm),
        (R_SHOULDER, R_ELBOW, R_HAND, body.upper_arm, body.forearm),
        (L_HIP, L_KNEE, L_FOOT, body.thigh, body.shank),
        (R_HIP, R_KNEE, R_FOOT, body.thigh, body.shank),
    ] {
        j[a] = j[p] + random_unit(rng) * la;
        j[b] = j[a] + random_unit(rng) * lb;
    }
    (j, rot)
}

#[test]
fn true_parameters_reproduce_the_direct_com_on_random_configurations() {
    for subject in 0..20u64 {
        let body = Body::generate(subject);
        let r = body.reduced_parameters();
        let rs = body.per_side_parameters();
        let mut rng = stream_rng(1000 + subject, 0);
        for _ in 0..50 {
            let (j, rot) = random_configuration(&body, &mut rng);
            let direct = body.direct_com(&j, &rot);
            let sesc = sesc_reduced(&r, &j);
            let side = sesc_per_side(&rs, &j);
            assert!(
                (direct - sesc).norm() < 1e-12,
                "reduced: {direct} vs {sesc}"
            );
            assert!(
                (direct - side).norm() < 1e-12,
                "per side: {direct} vs {side}"
            );
        }
    }
}

#[test]
fn the_torso_frame_from_joints_is_the_bodys_rotation() {
    let body = Body::generate(7);
    let mut rng = stream_rng(7, 0);
    for _ in 0..20 {
        let (j, rot) = random_configuration(&body, &mut rng);
        let (d1, a1) = torso_frame(&j);
        assert!((a1 - rot).norm() < 1e-12);
        assert!((d1 - (j[L_HIP] + j[R_HIP]) / 2.0).norm() < 1e-15);
    }
}

#[test]
fn the_subject_is_within_the_documented_ranges() {
    for s in 0..200u64 {
        let b = Body::generate(s);
        assert!((1.50..1.95).contains(&b.height));
        assert!((50.0..=110.0).contains(&b.mass));
        let total = b.m_torso + 2.0 * (b.m_upper_arm + b.m_forearm + b.m_thigh + b.m_shank);
        assert!((total - b.mass).abs() < 1e-9);
        let ratio = |v: f64, lit: f64| v / (lit * b.height);
        for (v, lit) in [
            (b.upper_arm, 0.186),
            (b.forearm, 0.160),
            (b.thigh, 0.245),
            (b.shank, 0.246),
            (b.trunk, 0.290),
        ] {
            assert!((0.95..1.05).contains(&ratio(v, lit)));
        }
        for (f, lit) in [
            (b.f_torso, WINTER_COM[0]),
            (b.f_upper_arm, WINTER_COM[1]),
            (b.f_forearm, WINTER_COM[2]),
            (b.f_thigh, WINTER_COM[3]),
            (b.f_shank, WINTER_COM[4]),
        ] {
            assert!((0.9..1.1).contains(&(f / lit)));
        }
        assert!(b.torso_com.x == 0.0 && (0.01..0.04).contains(&b.torso_com.y));
    }
}

#[test]
fn arm_directions_are_unit_and_mirrored() {
    let mut rng = stream_rng(3, 0);
    for _ in 0..100 {
        let a = ArmSpec {
            elev: rng.random_range(0.0..3.1),
            az: rng.random_range(-1.0..1.8),
            flex: rng.random_range(0.0..2.3),
            bend: rng.random_range(-1.0..1.0),
        };
        let (u, f) = a.dirs(false);
        let (ul, fl) = a.dirs(true);
        assert!((u.norm() - 1.0).abs() < 1e-12 && (f.norm() - 1.0).abs() < 1e-12);
        assert!((u.dot(&f) - a.flex.cos()).abs() < 1e-12);
        assert_eq!((ul.x, ul.y, ul.z), (-u.x, u.y, u.z));
        assert_eq!((fl.x, fl.y, fl.z), (-f.x, f.y, f.z));
    }
    // Forward arm with the elbow bent points the forearm up.
    let (u, f) = ArmSpec {
        elev: std::f64::consts::FRAC_PI_2,
        az: 0.0,
        flex: std::f64::consts::FRAC_PI_2,
        bend: 0.0,
    }
    .dirs(false);
    assert!((u - V3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
    assert!((f - V3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
}

#[test]
fn ik_reaches_the_target_with_exact_lengths_and_knee_forward() {
    let mut rng = stream_rng(4, 0);
    for _ in 0..100 {
        let hip = V3::new(0.1, 0.0, 0.9);
        let target = hip
            + V3::new(
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.15..0.15),
                -rng.random_range(0.6..0.83),
            );
        let (knee, foot) = two_link_ik(hip, target, 0.42, 0.42, V3::new(0.0, 1.0, 0.0));
        assert!((foot - target).norm() < 1e-12);
        assert!(((knee - hip).norm() - 0.42).abs() < 1e-12);
        assert!(((foot - knee).norm() - 0.42).abs() < 1e-12);
        // The knee is in front of the hip–foot line.
        let e = (target - hip).normalize();
        let off = (knee - hip) - e * (knee - hip).dot(&e);
        assert!(off.y > 0.0);
    }
}

#[test]
fn the_library_is_balanced_plausible_and_varied() {
    for seed in 0..6u64 {
        let body = Body::generate(seed);
        let feet = Feet::sample(&mut stream_rng(seed, 99), &body);
        let lib = library(&mut stream_rng(seed, 98), 40, &body, &feet).unwrap();
        assert_eq!(lib.len(), 40);
        let mut single = 0;
        let mut squat = 0;
        for (spec, pose) in &lib {
            let err = ((pose.com.x - spec.target[0]).powi(2)
                + (pose.com.y - spec.target[1]).powi(2))
            .sqrt();
            assert!(err < 1e-9, "{}: balance residual {err}", spec.label);
            assert!(plausible(&body, &feet, spec, pose), "{}", spec.label);
            if spec.lift != [0.0, 0.0] {
                single += 1;
            }
            if spec.squat < 0.9 {
                squat += 1;
            }
        }
        assert!(single >= 4 && squat >= 2, "single {single}, squat {squat}");
    }
}

#[test]
fn blending_is_continuous_and_ends_on_the_postures() {
    let body = Body::generate(5);
    let feet = Feet::sample(&mut stream_rng(5, 99), &body);
    let lib = library(&mut stream_rng(5, 98), 20, &body, &feet).unwrap();
    for w in lib.windows(2) {
        let (a, b) = (&w[0].0, &w[1].0);
        let start = blend(a, b, 0.0);
        let end = blend(a, b, 1.0);
        assert_eq!(
            (start.target, start.lift, start.pitch),
            (a.target, a.lift, a.pitch)
        );
        assert_eq!(
            (end.target, end.lift, end.pitch),
            (b.target, b.lift, b.pitch)
        );
        let mut prev = balanced_pose(&body, &feet, &start).unwrap();
        for i in 1..=50 {
            let s = blend(a, b, i as f64 / 50.0);
            let p = balanced_pose(&body, &feet, &s).unwrap();
            for k in 0..N_JOINTS {
                assert!(
                    (p.joints[k] - prev.joints[k]).norm() < 0.1,
                    "jump in {} → {}",
                    a.label,
                    b.label
                );
            }
            prev = p;
        }
    }
}

#[test]
fn requested_postures_are_held_in_order_and_a_wrong_count_is_refused() {
    let body = Body::generate(4);
    let feet = Feet::sample(&mut stream_rng(4, 99), &body);
    let asked = [
        PostureRequest {
            category: 9,
            side: Some(super::Side::Left),
        },
        PostureRequest {
            category: 12,
            side: None,
        },
        PostureRequest {
            category: 10,
            side: Some(super::Side::Right),
        },
    ];
    let lib = library_of(&mut stream_rng(4, 98), 4, Some(&asked), &body, &feet).unwrap();
    let labels: Vec<&str> = lib.iter().map(|(s, _)| s.label.as_str()).collect();
    assert!(labels[0].starts_with("standing"), "{labels:?}");
    assert!(labels[1].starts_with("trunk lean left"), "{labels:?}");
    assert!(
        labels[2].starts_with("single-leg stance on left"),
        "{labels:?}"
    );
    assert!(labels[3].starts_with("trunk twist right"), "{labels:?}");
    // without requests the library is what it always was
    let plain = library(&mut stream_rng(4, 98), 6, &body, &feet).unwrap();
    let same = library_of(&mut stream_rng(4, 98), 6, None, &body, &feet).unwrap();
    assert_eq!(plain.len(), same.len());
    for (a, b) in plain.iter().zip(&same) {
        assert_eq!(a.0, b.0);
    }
    let mut config = super::SimulationConfig::new(1);
    config.requests = Some(asked.to_vec());
    let e = super::simulate(&config).unwrap_err().to_string();
    assert!(e.contains("requests") && e.contains("postures = 40"), "{e}");
    config.postures = 4;
    config.requests = Some(vec![
        PostureRequest {
            category: 15,
            side: None,
        };
        3
    ]);
    let e = super::simulate(&config).unwrap_err().to_string();
    assert!(
        e.contains("requests[0]") && e.contains("category 15"),
        "{e}"
    );
}
