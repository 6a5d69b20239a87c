//! A hand absent for longer than the resampler bridges (2 s against `max_gap_s` 0.25 s) on a
//! simulated session: the signal path still gives a pose on every tick it gave one before (the
//! forearm inferred along the upper arm, `BodyPose::from_joints_inferring_hands`), marks those
//! poses as inferred, keeps their CoM within the forearm's share of the measured one, and the
//! CoM's sd grows by that share; the posture detector's calibration poses stay measured ones.

use nalgebra::DMatrix;
use sesc::analysis::{process_records, ProcessedRecording};
use sesc::body::{Limb, ModelKind, SescModel, INFERRED_FOREARM_DIRECTION_SD};
use sesc::profile::{ComUncertainty, Estimator};
use sesc::recording::{Joint, Record};
use sesc::settings::AnalysisSettings;
use sesc::simulate::{simulate, SimulationConfig};

fn process(records: Vec<Record>, header: sesc::recording::Header) -> ProcessedRecording {
    let settings = AnalysisSettings::default();
    process_records(
        "sim",
        header,
        records.into_iter().map(Ok),
        &settings.signal,
        settings.camera.pose_in_board,
    )
    .expect("processing")
}

/// A per-side SESC of a 75 kg adult (Winter-like magnitudes, m) with a small covariance.
fn estimator() -> Estimator {
    let model = SescModel::new(ModelKind::PerSide, false);
    let parameters_m = vec![
        0.0, 0.01, 0.23, 0.012, 0.012, 0.0055, 0.0055, 0.045, 0.045, 0.016, 0.016,
    ];
    let n = model.parameter_count();
    Estimator {
        name: "sesc",
        label: "test".into(),
        model,
        parameters_m,
        uncertainty: Some(ComUncertainty {
            covariance_m2: DMatrix::from_diagonal_element(n, n, 1e-6),
            misfit_sd_m: 0.003,
            frame_sd_m: [0.001; 2],
        }),
    }
}

#[test]
fn an_absent_hand_keeps_the_com_with_a_wider_sd() {
    let session = simulate(&SimulationConfig::new(5)).expect("simulation");
    let skeleton_t: Vec<f64> = session
        .records
        .iter()
        .filter(|r| matches!(r, Record::Skeleton(_)))
        .map(|r| r.t())
        .collect();
    assert!(skeleton_t.len() > 300, "a real session");
    let t0 = skeleton_t[skeleton_t.len() / 2];
    let gap = t0..t0 + 2.0;
    let mut cut = session.records.clone();
    for r in &mut cut {
        if let Record::Skeleton(s) = r {
            if gap.contains(&s.t) {
                s.joints[Joint::LeftHand.index()] = None;
                s.joints[Joint::LeftWrist.index()] = None;
            }
        }
    }
    let measured = process(session.records.clone(), session.header.clone());
    let inferred = process(cut, session.header.clone());
    assert_eq!(measured.ticks.len(), inferred.ticks.len());
    let e = estimator();
    // the forearm parameter bounds how far an inferred forearm moves the CoM (|Δu| ≤ 2)
    let r3 = e.parameters_m[e.model.limb_parameter(Limb::ForearmLeft)];
    let mut in_gap = 0;
    for (m, i) in measured.ticks.iter().zip(&inferred.ticks) {
        let (Some(pm), hand) = (&m.pose, i.joints[Joint::LeftHand.index()]) else {
            continue;
        };
        if hand.is_some() {
            continue;
        }
        // the hand is absent from this tick's joints: the pose must still be there
        let pi = i
            .pose
            .as_ref()
            .unwrap_or_else(|| panic!("tick {}: CoM lost", i.k));
        in_gap += 1;
        assert!(pi.is_inferred() && !pm.is_inferred(), "tick {}", i.k);
        assert_eq!(
            pi.inferred_direction_sd[Limb::ForearmLeft.index()],
            INFERRED_FOREARM_DIRECTION_SD
        );
        let (cm, ci) = (e.centre_of_mass(pm), e.centre_of_mass(pi));
        assert!(
            (cm - ci).norm() <= 2.0 * r3 + 1e-9,
            "tick {}: CoM {:.1} mm off",
            i.k,
            (cm - ci).norm() * 1e3
        );
        let (sm, si) = (e.com_sd_mm(pm).unwrap(), e.com_sd_mm(pi).unwrap());
        let added_mm = INFERRED_FOREARM_DIRECTION_SD * r3 * 1e3;
        for axis in 0..2 {
            // the inference's share adds in quadrature (4 mm here); at another forearm
            // direction the parameters' share differs a little, far less than that
            assert!(
                si[axis].powi(2) - sm[axis].powi(2) > 0.5 * added_mm.powi(2),
                "tick {}: sd {:.2} mm, measured {:.2}",
                i.k,
                si[axis],
                sm[axis]
            );
            // the inferred CoM lies within 3 of its added sd of the measured one
            assert!(((cm - ci)[axis] * 1e3).abs() <= 3.0 * added_mm);
        }
    }
    // 2 s at 15 Hz, less the ticks the pose lacked anyway
    assert!(in_gap >= 20, "only {in_gap} ticks in the gap");
    // away from the gap nothing changed
    let outside = inferred
        .ticks
        .iter()
        .filter(|t| t.joints[Joint::LeftHand.index()].is_some())
        .all(|t| t.pose.as_ref().is_none_or(|p| !p.is_inferred()));
    assert!(outside);
}
