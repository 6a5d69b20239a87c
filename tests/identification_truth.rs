//! Identification recovers a known truth: simulated sessions → the offline signal path → static
//! postures → SESC identification, compared with the simulator's true parameters and true CoM.

use std::collections::BTreeMap;

use nalgebra::Vector3;
use sesc::analysis::ProcessedRecording;
use sesc::body::{BodyPose, JointPositions, ModelKind, SescModel};
use sesc::identify::{identify, Identification, IdentificationSettings};
use sesc::literature::BodyMeasurements;
use sesc::model::Table;
use sesc::posture::PostureDetection;
use sesc::profile::Estimator;
use sesc::recording::{Joint, Sex, JOINT_COUNT};
use sesc::settings::AnalysisSettings;
use sesc::simulate::{simulate, NoiseConfig, SimulatedSession, SimulationConfig, Truth};
use sesc::validate::validate;

fn session(seed: u64, subject_seed: u64, noise: NoiseConfig) -> SimulatedSession {
    let mut c = SimulationConfig::new(seed);
    c.subject_seed = subject_seed;
    c.noise = noise;
    simulate(&c).unwrap()
}

fn analyse(
    s: &SimulatedSession,
    settings: &AnalysisSettings,
) -> (ProcessedRecording, PostureDetection) {
    s.analyse(settings).unwrap()
}

/// Without sensor noise the static thresholds can be tight: the paper's 3 mm / 5° also admit the
/// slow tails of transitions, where the CoP differs from the CoM by the inverted-pendulum term
/// (with them the noise-free residual is ~0.5 mm; with 0.1 mm / 0.1° it is ~1 µm). Sway kept
/// (`sway_cop_std_max_mm`) would admit those tails again, up to 8 mm: off, there is no sway.
fn noise_free_settings() -> AnalysisSettings {
    let mut s = AnalysisSettings::default();
    s.static_posture.cop_std_max_mm = 0.1;
    s.static_posture.angle_std_max_deg = 0.1;
    s.static_posture.sway_cop_std_max_mm = 0.0;
    s
}

fn true_pose(joints: &BTreeMap<String, [f64; 3]>) -> BodyPose {
    let mut jp: JointPositions = [None; JOINT_COUNT];
    for (name, p) in joints {
        if let Some(j) = Joint::from_name(name) {
            jp[j.index()] = Some(Vector3::from(*p));
        }
    }
    BodyPose::from_joints(&jp).unwrap()
}

fn identify_session(
    s: &SimulatedSession,
    settings: &AnalysisSettings,
    model: SescModel,
) -> Identification {
    let (_, d) = analyse(s, settings);
    identify(
        &d.postures,
        model,
        &IdentificationSettings::default(),
        s.header.subject.height_m,
    )
    .unwrap()
}

fn max_com_error_mm(truth: &Truth, model: &SescModel, params: &[f64]) -> f64 {
    truth
        .postures
        .iter()
        .map(|p| {
            let com = model.centre_of_mass(&true_pose(&p.joints_board_m), params);
            (com - Vector3::from(p.com_m)).norm() * 1000.0
        })
        .fold(0.0, f64::max)
}

#[test]
fn noise_free_reduced_model_recovers_the_true_parameters_and_com() {
    for seed in [3, 8] {
        let s = session(seed, seed, NoiseConfig::none());
        let id = identify_session(&s, &noise_free_settings(), SescModel::REDUCED);
        assert!(
            id.report.postures.len() >= 35,
            "{} postures",
            id.report.postures.len()
        );
        for (j, (got, want)) in id
            .parameters_m
            .iter()
            .zip(s.truth.reduced_parameters_m)
            .enumerate()
        {
            assert!(
                (got - want).abs() < 1e-5,
                "seed {seed} R[{j}]: {got} vs true {want}"
            );
        }
        let err = max_com_error_mm(&s.truth, &SescModel::REDUCED, &id.parameters_m);
        assert!(
            err < 0.1,
            "seed {seed}: CoM error {err} mm on the true postures"
        );
    }
}

#[test]
fn noise_free_per_side_model_recovers_the_true_parameters() {
    let s = session(5, 5, NoiseConfig::none());
    let model = SescModel::new(ModelKind::PerSide, false);
    let id = identify_session(&s, &noise_free_settings(), model);
    for (j, (got, want)) in id
        .parameters_m
        .iter()
        .zip(s.truth.per_side_parameters_m)
        .enumerate()
    {
        assert!((got - want).abs() < 2e-5, "R[{j}]: {got} vs true {want}");
    }
    let err = max_com_error_mm(&s.truth, &model, &id.parameters_m);
    assert!(
        err < 0.1,
        "CoM error {err} mm, cond {}",
        id.report.condition_number
    );
}

#[test]
fn with_realistic_noise_the_sesc_beats_the_literature_on_held_out_postures() {
    let settings = AnalysisSettings::default();
    for subject in [1, 4] {
        let calib = session(100 + subject, subject, NoiseConfig::realistic());
        let held_out = session(200 + subject, subject, NoiseConfig::realistic());
        let id = identify_session(&calib, &settings, SescModel::REDUCED);
        let (p, d) = analyse(&held_out, &settings);
        assert!(
            d.postures.len() >= 30,
            "{} held-out postures",
            d.postures.len()
        );
        let sesc = validate("sesc", &d.postures, |pose| {
            SescModel::REDUCED.centre_of_mass(pose, &id.parameters_m)
        });
        let body = BodyMeasurements::from_posed_ticks(&p.ticks).unwrap();
        let height = held_out.header.subject.height_m;
        for table in [
            Table::Winter,
            Table::DeLeva(Some(Sex::Male)),
            Table::DeLeva(Some(Sex::Female)),
        ] {
            let e = Estimator::literature(table, &body, height).unwrap();
            let lit = validate(e.name, &d.postures, |pose| e.centre_of_mass(pose));
            assert!(
                sesc.rmse_mm * 2.0 < lit.rmse_mm,
                "subject {subject}: SESC {:.1} mm vs {} {:.1} mm",
                sesc.rmse_mm,
                table.name(),
                lit.rmse_mm
            );
        }
        assert!(
            sesc.rmse_mm < 15.0,
            "subject {subject}: SESC rmse {:.1} mm",
            sesc.rmse_mm
        );
        assert!(sesc.r2_ml.unwrap() > 0.8 && sesc.r2_ap.unwrap() > 0.5);
    }
}

#[test]
fn board_offset_terms_absorb_a_camera_pose_error() {
    // The header's camera pose is off by 3 cm toward the subject: the skeleton lands 3 cm too far
    // forward, which the offset terms absorb and the plain model cannot.
    let settings = AnalysisSettings::default();
    let mut calib = session(31, 9, NoiseConfig::none());
    let mut held_out = session(32, 9, NoiseConfig::none());
    for s in [&mut calib, &mut held_out] {
        let pose = s.header.camera.pose_in_board.as_mut().unwrap();
        pose.translation_m[1] += 0.03;
    }
    let plain = identify_session(&calib, &settings, SescModel::REDUCED);
    let with_offset = identify_session(&calib, &settings, SescModel::new(ModelKind::Reduced, true));
    let (_, d) = analyse(&held_out, &settings);
    let m = SescModel::new(ModelKind::Reduced, true);
    let a = validate("plain", &d.postures, |p| {
        SescModel::REDUCED.centre_of_mass(p, &plain.parameters_m)
    });
    let b = validate("offset", &d.postures, |p| {
        m.centre_of_mass(p, &with_offset.parameters_m)
    });
    assert!(
        b.rmse_mm < a.rmse_mm,
        "offset {:.2} mm vs plain {:.2} mm",
        b.rmse_mm,
        a.rmse_mm
    );
    let oy = with_offset.parameters_m[8];
    assert!((oy + 0.03).abs() < 0.01, "oy = {oy}");
}
