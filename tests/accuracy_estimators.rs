//! The estimators of issue 13 through sesc's own path (simulated session → offline signal path →
//! static postures → identification → validation on another session), kept small for CI; the
//! full evaluation is `examples/accuracy_heldout.rs` (docs/accuracy.md).
//!
//! - noise-free: the MAP + Huber + offset estimator recovers the simulator's true parameters,
//!   the prior (Winter, off the truth) notwithstanding;
//! - Kinect-like errors, two held-out subjects never used for tuning (2001, 2002; the tuning
//!   subjects are 1–6): it is not worse than the paper's least squares, at 16 and 12 postures;
//! - the per-sample CoM standard deviation is honest on those subjects: on a validation
//!   session, the share of ticks whose true error lies within ±1.96 σ is near 95 %.

use sesc::body::BodyPose;
use sesc::body::{ModelKind, SescModel};
use sesc::identify::{
    identify, identify_with, literature_prior, EstimationOptions, FrameScatter,
    IdentificationSettings, PriorSpread,
};
use sesc::literature::BodyMeasurements;
use sesc::model::Table;
use sesc::posture::StaticPosture;
use sesc::profile::{ComUncertainty, Estimator};
use sesc::settings::AnalysisSettings;
use sesc::simulate::{simulate, true_com_m, NoiseConfig, SimulationConfig, Truth};
use sesc::validate::validate;

struct Session {
    postures: Vec<StaticPosture>,
    body: BodyMeasurements,
    truth: Truth,
    /// Each tick's pose and the simulator's true CoM then, m.
    ticks: Vec<(BodyPose, [f64; 3])>,
    /// The signal path's ticks (the per-frame term of the CoM sd is measured on them).
    processed: Vec<sesc::analysis::Tick>,
}

fn session(seed: u64, subject: u64, postures: usize, noise: NoiseConfig) -> Session {
    let settings = AnalysisSettings::default();
    let mut c = SimulationConfig::new(seed);
    c.subject_seed = subject;
    c.postures = postures;
    c.noise = noise;
    let s = simulate(&c).unwrap();
    let (p, d) = s.analyse(&settings).unwrap();
    let body = BodyMeasurements::from_posed_ticks(&p.ticks).unwrap();
    let (times, poses): (Vec<f64>, Vec<BodyPose>) =
        p.ticks.iter().filter_map(|t| Some((t.t, t.pose?))).unzip();
    let truth = true_com_m(&c, &times).unwrap();
    Session {
        postures: d.postures,
        body,
        truth: s.truth,
        ticks: poses.into_iter().zip(truth).collect(),
        processed: p.ticks,
    }
}

fn map_robust(s: &Session, model: &SescModel) -> EstimationOptions {
    let w = Estimator::literature(Table::Winter, &s.body, Some(s.truth.subject.height_m)).unwrap();
    let per_side: [f64; 11] = w.parameters_m.try_into().unwrap();
    EstimationOptions {
        prior: Some(literature_prior(&per_side, model, &PriorSpread::default())),
        huber_k: Some(2.0),
    }
}

#[test]
fn map_robust_recovers_the_truth_without_noise() {
    let s = session(7, 7, 14, NoiseConfig::none());
    assert!(s.postures.len() >= 14, "{} postures", s.postures.len());
    let model = SescModel::new(ModelKind::Reduced, true);
    let options = map_robust(&s, &model);
    // the prior is really off the truth (else the test proves nothing)
    let prior = options.prior.clone().unwrap();
    let truth = s.truth.reduced_parameters_m;
    let off = (0..7)
        .map(|j| (prior.mean_m[j] - truth[j]).abs())
        .fold(0.0, f64::max);
    assert!(off > 0.005, "prior within {off} m of the truth");
    let id = identify_with(
        &s.postures,
        model,
        &IdentificationSettings::default(),
        None,
        &options,
    )
    .unwrap();
    // The detected postures' means include a few ticks at the holds' ends: the path itself is
    // exact to about a millimetre on the parameters (r1x and ox share the few twists).
    for ((got, want), info) in id.parameters_m.iter().zip(truth).zip(&id.report.parameters) {
        assert!(
            (got - want).abs() < 1.5e-3,
            "{}: {got} vs true {want}",
            info.name
        );
    }
    assert!(id.parameters_m[7].abs() < 1.5e-3 && id.parameters_m[8].abs() < 1.5e-3);
    // and the CoM: every posture's estimate on its true CoM within half a millimetre (rms)
    let mut sum = 0.0;
    for p in &s.postures {
        let mid = 0.5 * (p.t_start + p.t_end);
        let hold = s
            .truth
            .postures
            .iter()
            .find(|h| h.t_start <= mid && mid <= h.t_end)
            .unwrap_or(&s.truth.postures[0]);
        let c = model.centre_of_mass(&p.mean_pose, &id.parameters_m);
        sum += (c.x - hold.com_m[0]).powi(2) + (c.y - hold.com_m[1]).powi(2);
    }
    let rms_mm = (sum / s.postures.len() as f64).sqrt() * 1000.0;
    assert!(rms_mm < 0.5, "CoM rms {rms_mm:.3} mm against the truth");
}

#[test]
fn map_robust_is_not_worse_than_the_paper_on_held_out_subjects() {
    let settings = IdentificationSettings::default();
    let mut paper = [0.0; 2];
    let mut ours = [0.0; 2];
    for subject in [2001, 2002] {
        let cal = session(subject, subject, 16, NoiseConfig::kinect());
        let val = session(subject + 100_000, subject, 12, NoiseConfig::kinect());
        for (k, n) in [16usize, 12].into_iter().enumerate() {
            let postures = &cal.postures[..n.min(cal.postures.len())];
            let plain = identify(postures, SescModel::REDUCED, &settings, None).unwrap();
            let model = SescModel::new(ModelKind::Reduced, true);
            let best =
                identify_with(postures, model, &settings, None, &map_robust(&cal, &model)).unwrap();
            let a = validate("paper", &val.postures, |p| {
                SescModel::REDUCED.centre_of_mass(p, &plain.parameters_m)
            });
            let b = validate("map-robust", &val.postures, |p| {
                model.centre_of_mass(p, &best.parameters_m)
            });
            eprintln!(
                "subject {subject}, {n} postures: paper {:.1} mm, map-robust {:.1} mm",
                a.rmse_mm, b.rmse_mm
            );
            paper[k] += a.rmse_mm;
            ours[k] += b.rmse_mm;
        }
    }
    for (k, (ours, paper)) in ours.iter().zip(paper).enumerate() {
        assert!(
            *ours <= paper,
            "map-robust {ours:.1} mm vs paper {paper:.1} mm (sum over subjects, case {k})"
        );
    }
}

#[test]
fn the_com_standard_deviation_covers_the_true_error_about_95_percent_of_the_time() {
    let settings = IdentificationSettings::default();
    let model = SescModel::new(ModelKind::Reduced, true);
    let (mut inside, mut inside_without, mut all) = (0usize, 0usize, 0usize);
    for subject in [2001, 2002] {
        let cal = session(subject, subject, 16, NoiseConfig::kinect());
        let val = session(subject + 100_000, subject, 8, NoiseConfig::kinect());
        let id = identify_with(
            &cal.postures,
            model,
            &settings,
            None,
            &map_robust(&cal, &model),
        )
        .unwrap()
        .with_frame_noise(&FrameScatter::from_ticks(
            &model,
            &cal.processed,
            &cal.postures,
        ));
        // the joints' per-frame noise after the signal path: mm, not tenths, not centimetres
        let frame = id.report.estimation.frame_sd_m.expect("ticks were given");
        assert!(
            frame.iter().all(|f| (0.001..0.015).contains(f)),
            "{frame:?}"
        );
        let u = ComUncertainty::from_report(&id.report).expect("the fit stores its covariance");
        let without = ComUncertainty {
            frame_sd_m: [0.0; 2],
            ..u.clone()
        };
        for (pose, truth) in &val.ticks {
            let c = model.centre_of_mass(pose, &id.parameters_m);
            let sd = u.com_sd_mm(&model, pose);
            let sd_without = without.com_sd_mm(&model, pose);
            for axis in 0..2 {
                let e_mm = (c[axis] - truth[axis]) * 1000.0;
                inside += usize::from(e_mm.abs() <= 1.96 * sd[axis]);
                inside_without += usize::from(e_mm.abs() <= 1.96 * sd_without[axis]);
                all += 1;
            }
        }
    }
    let coverage = inside as f64 / all as f64;
    let coverage_without = inside_without as f64 / all as f64;
    eprintln!(
        "coverage {:.1} % of {all} tick axes ({:.1} % without the per-frame term)",
        100.0 * coverage,
        100.0 * coverage_without
    );
    assert!(all > 1000, "{all}");
    assert!((0.90..=0.99).contains(&coverage), "{coverage}");
    assert!(coverage > coverage_without, "{coverage} {coverage_without}");
}
