//! The trunk-orientation terms (`SescModel::trunk_terms`; docs/spec/sesc-model.md,
//! docs/accuracy.md "The outliers"): with exact joints they change nothing the SESC already
//! gets right; an error of the CoM that follows the trunk's forward lean sideways (what the
//! Kinect-like outliers showed) is absorbed by them, its size recovered, and not by the SESC
//! alone; the quality report never flags them; without a prior they are refused by name.

use sesc::body::{ModelKind, SescModel};
use sesc::identify::{
    identify_with, literature_prior, weak_parameters, EstimationMethod, EstimationOptions,
    Identification, IdentificationError, IdentificationSettings, ParameterPrior, PriorSpread,
};
use sesc::literature::BodyMeasurements;
use sesc::model::Table;
use sesc::posture::StaticPosture;
use sesc::profile::Estimator;
use sesc::settings::AnalysisSettings;
use sesc::simulate::{simulate, NoiseConfig, SimulationConfig};
use sesc::validate::validate;

struct Session {
    postures: Vec<StaticPosture>,
    body: BodyMeasurements,
    height_m: f64,
}

fn session(seed: u64, subject: u64, postures: usize) -> Session {
    let mut c = SimulationConfig::new(seed);
    c.subject_seed = subject;
    c.postures = postures;
    c.noise = NoiseConfig::none();
    let s = simulate(&c).unwrap();
    let (p, d) = s.analyse(&AnalysisSettings::default()).unwrap();
    let body = BodyMeasurements::from_posed_ticks(&p.ticks).unwrap();
    Session {
        postures: d.postures,
        body,
        height_m: s.truth.subject.height_m,
    }
}

fn prior(s: &Session, model: &SescModel) -> ParameterPrior {
    let w = Estimator::literature(Table::Winter, &s.body, Some(s.height_m)).unwrap();
    let per_side: [f64; 11] = w.parameters_m.try_into().unwrap();
    literature_prior(&per_side, model, &PriorSpread::population())
}

/// The CoP of every posture moved sideways by `gain` times the sine of the trunk's forward
/// lean (A1's z column, its board-y component): a trunk joint's posture-dependent offset.
fn with_lean_error(postures: &[StaticPosture], gain_m: f64) -> Vec<StaticPosture> {
    postures
        .iter()
        .cloned()
        .map(|mut p| {
            p.mean_cop_mm[0] += 1000.0 * gain_m * p.mean_pose.torso_frame[(1, 2)];
            p
        })
        .collect()
}

fn fit(s: &Session, postures: &[StaticPosture], model: SescModel) -> Identification {
    identify_with(
        postures,
        model,
        &IdentificationSettings::default(),
        Some(s.height_m),
        &EstimationOptions {
            prior: Some(prior(s, &model)),
            huber_k: Some(2.0),
        },
    )
    .unwrap()
}

fn rmse(model: SescModel, id: &Identification, postures: &[StaticPosture]) -> f64 {
    validate("sesc", postures, |q| {
        model.centre_of_mass(q, &id.parameters_m)
    })
    .rmse_mm
}

#[test]
fn exact_joints_are_fitted_as_well_as_by_the_sesc_and_a_lean_error_only_with_the_terms() {
    let model = SescModel::new(ModelKind::Reduced, true);
    let with = model.with_trunk_terms(true);
    let cal = session(7, 7, 20);
    let val = session(8, 7, 20);
    assert!(cal.postures.len() >= 18 && val.postures.len() >= 18);

    // exact joints: the SESC is the truth; the terms must not spoil it
    let f = fit(&cal, &cal.postures, with);
    assert_eq!(f.parameters_m.len(), 21);
    let exact = rmse(with, &f, &val.postures);
    let sesc = rmse(model, &fit(&cal, &cal.postures, model), &val.postures);
    assert!(exact < 1.0, "trunk terms on exact joints: {exact:.2} mm");
    assert!(
        exact < sesc + 0.3,
        "trunk {exact:.2} mm against the SESC's {sesc:.2}"
    );
    // the report: 21 parameters, the trunk terms never flagged, whatever their value
    assert_eq!(f.report.parameters.len(), 21);
    assert!(f.report.parameters[9..]
        .iter()
        .all(|p| !p.prior_dominated && !p.poorly_identified && !p.not_significant));
    assert!(weak_parameters(&f.report)
        .iter()
        .all(|w| !w.contains("trunk orientation")));

    // a sideways error of 80 mm per unit of forward lean (28 mm at 20°), in both sessions
    let (c, v) = (
        with_lean_error(&cal.postures, 0.08),
        with_lean_error(&val.postures, 0.08),
    );
    let leaning = c
        .iter()
        .filter(|q| q.mean_pose.torso_frame[(1, 2)].abs() > 0.25)
        .count();
    assert!(
        leaning >= 2,
        "only {leaning} postures lean by more than 14°"
    );
    let sesc = rmse(model, &fit(&cal, &c, model), &v);
    let f = fit(&cal, &c, with);
    let terms = rmse(with, &f, &v);
    eprintln!(
        "lean error: SESC {sesc:.2} mm, with the terms {terms:.2} mm; exact joints {exact:.2}"
    );
    assert!(sesc > 4.0, "the SESC absorbed the lean error: {sesc:.2} mm");
    assert!(
        terms < 0.5 * sesc && terms < 3.0,
        "trunk terms {terms:.2} mm, SESC {sesc:.2}"
    );
    // the term that carries it: CoM x from A1[2, 3] (the trunk axis' anterior component)
    let j = with
        .parameters()
        .iter()
        .position(|p| p.name == "wx23")
        .unwrap();
    let w = f.parameters_m[j];
    assert!((w - 0.08).abs() < 0.03, "wx23 = {w:.3} m, 0.08 put in");
    // the predicted rmse and the CoM sd exist for the 21-parameter fit
    let e = &f.report.estimation;
    assert!(e
        .predicted_validation_rmse_mm
        .is_some_and(|p| p.is_finite() && p > 0.0));
    let cov = e.parameter_covariance_m2.as_ref().unwrap();
    assert_eq!((cov.len(), cov[0].len()), (21, 21));
}

#[test]
fn twelve_postures_are_enough_with_the_prior_and_none_are_without_it() {
    let with = EstimationMethod::MapRobust.model(SescModel::new(ModelKind::Reduced, false));
    assert!(
        with.trunk_terms && with.board_offset,
        "map-robust's model: {with:?}"
    );
    let s = session(7, 7, 12);
    let twelve = &s.postures[..12];
    let id = fit(&s, twelve, with);
    assert_eq!(id.parameters_m.len(), 21);
    // the paper's least squares cannot hold them: near upright, A1's diagonal is nearly
    // constant, as the board offset's columns are, so D is too badly conditioned and the
    // refusal names the terms
    let plain = identify_with(
        &s.postures,
        with,
        &IdentificationSettings::default(),
        Some(s.height_m),
        &EstimationOptions::default(),
    );
    match plain {
        Err(IdentificationError::RankDeficient { lacking, .. }) => {
            assert!(lacking.iter().any(|l| l.starts_with('w')), "{lacking:?}");
        }
        Err(IdentificationError::TooFewPostures { .. }) => {}
        other => panic!("the paper's least squares with trunk terms: {other:?}"),
    }
}

#[test]
fn a_bad_prior_is_refused_not_a_panic() {
    let model = SescModel::new(ModelKind::Reduced, true).with_trunk_terms(true);
    let s = session(7, 7, 12);
    let p = prior(&s, &model);
    let run = |prior: ParameterPrior| {
        identify_with(
            &s.postures,
            model,
            &IdentificationSettings::default(),
            Some(s.height_m),
            &EstimationOptions {
                prior: Some(prior),
                huber_k: None,
            },
        )
    };
    let short = ParameterPrior {
        mean_m: p.mean_m[..9].to_vec(),
        sd_m: p.sd_m[..9].to_vec(),
    };
    assert!(matches!(run(short), Err(IdentificationError::Numerical(_))));
    let mut zero = p.clone();
    zero.sd_m[20] = 0.0;
    assert!(matches!(run(zero), Err(IdentificationError::Numerical(_))));
    let mut nan = p.clone();
    nan.sd_m[10] = f64::NAN;
    assert!(matches!(run(nan), Err(IdentificationError::Numerical(_))));
    assert!(run(p).is_ok());
}
