//! The accuracy harness's experimental trunk-orientation terms (`sesc::accuracy::trunk`;
//! docs/accuracy.md, "The outliers"): with exact joints they change nothing the SESC already
//! gets right; an error of the CoM that follows the trunk's forward lean sideways (what the
//! Kinect-like outliers showed) is absorbed by them and not by the default estimator.

use sesc::accuracy::trunk::{self, trunk_columns, TRUNK_TERMS, TRUNK_TERM_SD_M};
use sesc::body::{ModelKind, SescModel};
use sesc::identify::{
    identify_with, literature_prior, EstimationOptions, IdentificationSettings, ParameterPrior,
    PriorSpread,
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

fn default_fit(s: &Session, postures: &[StaticPosture], model: SescModel) -> Vec<f64> {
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
    .parameters_m
}

#[test]
fn the_columns_are_the_torso_frame_entries_on_their_axis() {
    let s = session(7, 7, 12);
    let pose = &s.postures[3].mean_pose;
    let cols = trunk_columns(pose);
    for k in 0..3 {
        for c in 0..3 {
            assert_eq!(cols[0][3 * k + c], pose.torso_frame[(c, k)]);
            assert_eq!(cols[1][9 + 3 * k + c], pose.torso_frame[(c, k)]);
            assert_eq!(cols[0][9 + 3 * k + c], 0.0);
            assert_eq!(cols[1][3 * k + c], 0.0);
        }
    }
}

#[test]
fn exact_joints_are_fitted_as_well_as_by_the_sesc_and_a_lean_error_only_with_the_terms() {
    let model = SescModel::new(ModelKind::Reduced, true);
    let cal = session(7, 7, 20);
    let val = session(8, 7, 20);
    assert!(cal.postures.len() >= 18 && val.postures.len() >= 18);
    let p = prior(&cal, &model);

    // exact joints: the SESC is the truth; the terms must not spoil it
    let f = trunk::fit(&cal.postures, model, &p, TRUNK_TERM_SD_M, Some(2.0)).unwrap();
    let exact = validate("trunk", &val.postures, |q| f.centre_of_mass(q)).rmse_mm;
    eprintln!("exact joints: {} postures", cal.postures.len());
    let base = default_fit(&cal, &cal.postures, model);
    let sesc = validate("sesc", &val.postures, |q| model.centre_of_mass(q, &base)).rmse_mm;
    assert!(exact < 1.0, "trunk terms on exact joints: {exact:.2} mm");
    assert!(
        exact < sesc + 0.3,
        "trunk {exact:.2} mm against the SESC's {sesc:.2}"
    );
    assert_eq!(f.weights.len(), cal.postures.len());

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
    let base = default_fit(&cal, &c, model);
    let sesc = validate("sesc", &v, |q| model.centre_of_mass(q, &base)).rmse_mm;
    let f = trunk::fit(&c, model, &p, TRUNK_TERM_SD_M, Some(2.0)).unwrap();
    let with = validate("trunk", &v, |q| f.centre_of_mass(q)).rmse_mm;
    eprintln!(
        "lean error: SESC {sesc:.2} mm, with the terms {with:.2} mm; exact joints {exact:.2}"
    );
    assert!(sesc > 4.0, "the SESC absorbed the lean error: {sesc:.2} mm");
    assert!(
        with < 0.5 * sesc && with < 3.0,
        "trunk terms {with:.2} mm, SESC {sesc:.2}"
    );
    // the term that carries it: CoM x from A1's z column's y component
    let w = f.trunk_m[3 * 2 + 1];
    assert!((w - 0.08).abs() < 0.03, "W[x][z,y] = {w:.3} m, 0.08 put in");
}

#[test]
fn a_bad_prior_or_too_few_postures_is_refused_not_a_panic() {
    let model = SescModel::new(ModelKind::Reduced, true);
    let s = session(7, 7, 12);
    let p = prior(&s, &model);
    assert!(trunk::fit(&s.postures[..4], model, &p, TRUNK_TERM_SD_M, None).is_none());
    assert!(trunk::fit(&s.postures, model, &p, 0.0, None).is_none());
    assert!(trunk::fit(&s.postures, model, &p, f64::NAN, None).is_none());
    let short = ParameterPrior {
        mean_m: p.mean_m[..3].to_vec(),
        sd_m: p.sd_m[..3].to_vec(),
    };
    assert!(trunk::fit(&s.postures, model, &short, TRUNK_TERM_SD_M, None).is_none());
    let f = trunk::fit(&s.postures, model, &p, TRUNK_TERM_SD_M, None).unwrap();
    assert_eq!(f.trunk_m.len(), TRUNK_TERMS);
    assert!(f.weights.iter().all(|w| *w == 1.0));
    assert!(f.sigma_m.is_finite() && f.sigma_m > 0.0);
}
