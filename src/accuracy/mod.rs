//! The held-out accuracy evaluation of the CoM estimators (issue 13; docs/accuracy.md): each
//! method and each of its improvements on and off, identified on a calibration session and
//! validated on another session of the same subject, which it never saw, against the measured
//! CoP (the paper's protocol) and against the simulator's true CoM; and the one table of
//! `examples/accuracy.rs` (12, 20 and 40 calibration postures × exact joints, Kinect-like
//! joints and the whole depth chain, mean ± sd over subjects, the paper's numbers beside).
//! `examples/accuracy_heldout.rs` prints the same scores with the prediction's and the CoM sd's
//! columns; `chain` renders and tracks the depth chain's sessions.

pub mod chain;

use std::fmt::Write as _;

use nalgebra::Vector3;

use crate::analysis::Tick;
use crate::body::{is_device_correction, BodyPose, ModelKind, SescModel};
use crate::identify::{
    identify_with, literature_prior, weak_parameters, EstimationOptions, FrameScatter,
    IdentificationSettings, PriorSpread, TRACKER_PRIOR_FACTOR,
};
use crate::literature::BodyMeasurements;
use crate::model::Table;
use crate::posture::{find_static_postures, PostureSettings, StaticPosture};
use crate::profile::{ComUncertainty, Estimator};
use crate::settings::AnalysisSettings;
use crate::simulate::{
    simulate, true_com_m, NoiseConfig, SimulatedSession, SimulationConfig, Truth,
};
use crate::validate::validate;

/// The validation session's seed is the subject's plus this (the calibration's is the subject).
pub const VALIDATION_SEED_OFFSET: u64 = 100_000;

/// One method: a name, whether it identifies the board offset, and its estimator options
/// (None: the Winter literature model, nothing identified).
pub struct Method {
    pub name: &'static str,
    /// The Winter literature model of the measured segments: nothing identified.
    pub literature: bool,
    pub board_offset: bool,
    pub prior: bool,
    pub huber_k: Option<f64>,
    /// The prior's spread: the population's times this (1: the default spread;
    /// `identify::TRACKER_PRIOR_FACTOR`: the spread widened for a tracker's joints).
    pub prior_spread_factor: f64,
    /// Which posture windows are refused where the CoP is not the CoM.
    pub windows: Windows,
    /// The trunk-orientation terms beside R (`SescModel::trunk_terms`; map-robust's default).
    pub trunk_terms: bool,
}

impl Method {
    /// Whether this is the row of the product's default (its name says so: one row of
    /// [`METHODS`]).
    pub fn is_default(&self) -> bool {
        self.name.ends_with("(default)")
    }
}

/// The window tests of the static-posture detector a method's postures were found with.
#[derive(Clone, Copy, PartialEq)]
pub enum Windows {
    /// The default settings: the load-trend test on, the CoM-acceleration test off.
    Default,
    /// The default plus the CoM-acceleration test at `--com-offset-max-mm` (default 10 mm).
    ComTest,
    /// Neither refusal test (the detector before issue 13's window rejection); sway is kept.
    Off,
    /// The default with the paper's CoP test alone: no sway band (`sway_cop_std_max_mm` 0).
    PaperCopTest,
}

pub const METHODS: [Method; 12] = [
    Method {
        name: "Winter (literature)",
        literature: true,
        board_offset: false,
        prior: false,
        huber_k: None,
        prior_spread_factor: 1.0,
        windows: Windows::Default,
        trunk_terms: false,
    },
    Method {
        name: "LS (paper; --estimator paper)",
        literature: false,
        board_offset: false,
        prior: false,
        huber_k: None,
        prior_spread_factor: 1.0,
        windows: Windows::Default,
        trunk_terms: false,
    },
    Method {
        name: "LS + offset (--board-offset)",
        literature: false,
        board_offset: true,
        prior: false,
        huber_k: None,
        prior_spread_factor: 1.0,
        windows: Windows::Default,
        trunk_terms: false,
    },
    Method {
        name: "MAP prior",
        literature: false,
        board_offset: false,
        prior: true,
        huber_k: None,
        prior_spread_factor: 1.0,
        windows: Windows::Default,
        trunk_terms: false,
    },
    Method {
        name: "MAP prior + offset",
        literature: false,
        board_offset: true,
        prior: true,
        huber_k: None,
        prior_spread_factor: 1.0,
        windows: Windows::Default,
        trunk_terms: false,
    },
    Method {
        name: "Huber + offset",
        literature: false,
        board_offset: true,
        prior: false,
        huber_k: Some(2.0),
        prior_spread_factor: 1.0,
        windows: Windows::Default,
        trunk_terms: false,
    },
    Method {
        name: "MAP + Huber + offset (before the trunk terms; --no-trunk-terms)",
        literature: false,
        board_offset: true,
        prior: true,
        huber_k: Some(2.0),
        prior_spread_factor: 1.0,
        windows: Windows::Default,
        trunk_terms: false,
    },
    Method {
        name: "MAP + Huber + offset + trunk-orientation terms (default)",
        literature: false,
        board_offset: true,
        prior: true,
        huber_k: Some(2.0),
        prior_spread_factor: 1.0,
        windows: Windows::Default,
        trunk_terms: true,
    },
    Method {
        name: "default + CoM-acceleration window test",
        literature: false,
        board_offset: true,
        prior: true,
        huber_k: Some(2.0),
        prior_spread_factor: 1.0,
        windows: Windows::ComTest,
        trunk_terms: true,
    },
    Method {
        name: "default, no window tests",
        literature: false,
        board_offset: true,
        prior: true,
        huber_k: Some(2.0),
        prior_spread_factor: 1.0,
        windows: Windows::Off,
        trunk_terms: true,
    },
    Method {
        name: "default, the paper's CoP test (sway not kept)",
        literature: false,
        board_offset: true,
        prior: true,
        huber_k: Some(2.0),
        prior_spread_factor: 1.0,
        windows: Windows::PaperCopTest,
        trunk_terms: true,
    },
    Method {
        name: "default, prior spread ×2 (PriorSpread::for_tracker)",
        literature: false,
        board_offset: true,
        prior: true,
        huber_k: Some(2.0),
        prior_spread_factor: TRACKER_PRIOR_FACTOR,
        windows: Windows::Default,
        trunk_terms: true,
    },
];

/// Validation figures of one method on one subject.
#[derive(Clone, Copy, Default)]
pub struct Score {
    pub total_mm: f64,
    pub ml_mm: f64,
    pub ap_mm: f64,
    pub truth_mm: f64,
    /// measured / predicted (None for the literature model or a failed identification).
    pub ratio: Option<f64>,
    /// Parameters the quality flags name (κ/p for a fit without a prior, std against the
    /// prior's and relative std with one): a refusal by `--strict` and the daemon's gate.
    pub flagged: usize,
    /// The largest posterior/prior std ratio of a body parameter (fits with a prior).
    pub max_sd_ratio: Option<f64>,
    /// The share of validation ticks × axes whose true CoM error is within ±1.96 σ_CoM.
    pub coverage: Option<f64>,
    /// What the prediction is made of: leave-one-out rms, catalogue rms, posture misfit σ
    /// (mm) and the calibration postures used (`ACCURACY_DUMP=1` prints them).
    pub parts: Option<[f64; 4]>,
    /// Whether the measured rmse lies in the report's 90 % range of the prediction.
    pub in_range: Option<bool>,
    /// The range's width as hi / lo.
    pub range_width: Option<f64>,
    /// Coverage without the per-frame term, and that term per axis (mm), for `ACCURACY_DUMP`.
    pub frame: Option<[f64; 3]>,
}

/// The postures of one session with each set of window tests.
pub struct Detected {
    pub default: Vec<StaticPosture>,
    pub com_test: Vec<StaticPosture>,
    pub off: Vec<StaticPosture>,
    pub paper_cop_test: Vec<StaticPosture>,
}

pub struct Sessions {
    pub calibration: Detected,
    pub validation: Detected,
    pub validation_truth: Truth,
    /// The validation session's poses at its ticks and the true CoM there, m.
    pub validation_ticks: Vec<(BodyPose, [f64; 3])>,
    /// The calibration session's ticks (for the per-frame term of the CoM sd).
    pub calibration_ticks: Vec<Tick>,
    pub body: BodyMeasurements,
    pub height_m: Option<f64>,
}

/// One analysed session: its postures with each set of window tests, its skeletons' segment
/// lengths, its poses beside the true CoM, and its ticks.
struct Analysed {
    detected: Detected,
    body: Option<BodyMeasurements>,
    ticks: Vec<(BodyPose, [f64; 3])>,
    processed: Vec<Tick>,
}

/// `s` (simulated with `c`, its skeleton frames possibly replaced by tracked ones) through the
/// offline signal path and the static-posture detector with each set of window tests.
fn analysed(
    c: &SimulationConfig,
    s: &SimulatedSession,
    settings: &AnalysisSettings,
    com_offset_max_mm: f64,
) -> Result<Analysed, String> {
    let (p, on) = s
        .analyse(settings)
        .map_err(|e| format!("processing: {e}"))?;
    let rate = settings.signal.rate_hz;
    let com_settings = PostureSettings {
        com_offset_max_mm,
        ..settings.static_posture.clone()
    };
    let com_test = find_static_postures(&p.ticks, rate, &com_settings);
    let off_settings = PostureSettings {
        com_offset_max_mm: 0.0,
        load_trend_max_kg: 0.0,
        ..settings.static_posture.clone()
    };
    let off = find_static_postures(&p.ticks, rate, &off_settings);
    let paper_cop_settings = PostureSettings {
        sway_cop_std_max_mm: 0.0,
        ..settings.static_posture.clone()
    };
    let paper_cop_test = find_static_postures(&p.ticks, rate, &paper_cop_settings);
    if std::env::var_os("ACCURACY_DEBUG").is_some() {
        eprintln!(
            "seed {}: {} postures by default ({:?}), {} with the CoM test ({:?}), {} without \
             window tests, {} with the paper's CoP test",
            c.seed,
            on.postures.len(),
            on.refused_windows,
            com_test.postures.len(),
            com_test.refused_windows,
            off.postures.len(),
            paper_cop_test.postures.len(),
        );
    }
    let body = BodyMeasurements::from_posed_ticks(&p.ticks);
    let posed: Vec<(f64, BodyPose)> = p
        .ticks
        .iter()
        .filter_map(|t| t.pose.map(|pose| (t.t, pose)))
        .collect();
    let times: Vec<f64> = posed.iter().map(|x| x.0).collect();
    let truth = true_com_m(c, &times).map_err(|e| format!("true CoM: {e}"))?;
    let ticks = posed.into_iter().map(|x| x.1).zip(truth).collect();
    Ok(Analysed {
        detected: Detected {
            default: on.postures,
            com_test: com_test.postures,
            off: off.postures,
            paper_cop_test: paper_cop_test.postures,
        },
        body,
        ticks,
        processed: p.ticks,
    })
}

impl Sessions {
    /// A subject's calibration session (seed = subject) and validation session (seed =
    /// subject plus [`VALIDATION_SEED_OFFSET`]), `postures` postures each, simulated with
    /// `noise` (the held-out harness of docs/accuracy.md).
    pub fn simulated(
        subject: u64,
        noise: &NoiseConfig,
        postures: usize,
        settings: &AnalysisSettings,
        com_offset_max_mm: f64,
    ) -> Result<Sessions, String> {
        let config = |seed: u64| {
            let mut c = SimulationConfig::new(seed);
            c.subject_seed = subject;
            c.postures = postures;
            c.noise = noise.clone();
            c
        };
        let (cc, vc) = (config(subject), config(subject + VALIDATION_SEED_OFFSET));
        let run = |c: &SimulationConfig| simulate(c).map_err(|e| format!("simulation: {e}"));
        let (cal, val) = (run(&cc)?, run(&vc)?);
        Sessions::of((&cc, &cal), (&vc, &val), settings, com_offset_max_mm)
    }

    /// The calibration and validation sessions given, each with the configuration it was
    /// simulated with (the true CoM is the configuration's); their skeleton frames may be
    /// another source's (the depth chain's tracked frames).
    pub fn of(
        calibration: (&SimulationConfig, &SimulatedSession),
        validation: (&SimulationConfig, &SimulatedSession),
        settings: &AnalysisSettings,
        com_offset_max_mm: f64,
    ) -> Result<Sessions, String> {
        let cal = analysed(calibration.0, calibration.1, settings, com_offset_max_mm)?;
        let val = analysed(validation.0, validation.1, settings, com_offset_max_mm)?;
        Ok(Sessions {
            calibration: cal.detected,
            validation: val.detected,
            validation_truth: validation.1.truth.clone(),
            validation_ticks: val.ticks,
            calibration_ticks: cal.processed,
            body: cal
                .body
                .ok_or("no segment lengths measured on the calibration session")?,
            height_m: calibration.1.header.subject.height_m,
        })
    }
}

/// rms horizontal error against the true CoM of the hold each posture lies in (mm).
fn truth_rmse_mm(
    truth: &Truth,
    postures: &[StaticPosture],
    com: impl Fn(&StaticPosture) -> [f64; 2],
) -> f64 {
    let mut sum = 0.0;
    let mut n = 0.0_f64;
    for p in postures {
        let mid = 0.5 * (p.t_start + p.t_end);
        // the holds, and the final standing (posture 0's configuration)
        let hold = truth
            .postures
            .iter()
            .find(|h| h.t_start - 0.5 <= mid && mid <= h.t_end + 0.5)
            .or_else(|| (mid > truth.postures.last()?.t_end).then(|| &truth.postures[0]));
        if let Some(h) = hold {
            let c = com(p);
            sum += (c[0] - h.com_m[0] * 1000.0).powi(2) + (c[1] - h.com_m[1] * 1000.0).powi(2);
            n += 1.0;
        }
    }
    (sum / n.max(1.0)).sqrt()
}

pub fn score(m: &Method, s: &Sessions, count: usize) -> Option<Score> {
    let (calibration, validation) = match m.windows {
        Windows::Default => (&s.calibration.default, &s.validation.default),
        Windows::ComTest => (&s.calibration.com_test, &s.validation.com_test),
        Windows::Off => (&s.calibration.off, &s.validation.off),
        Windows::PaperCopTest => (&s.calibration.paper_cop_test, &s.validation.paper_cop_test),
    };
    let calibration = &calibration[..count.min(calibration.len())];
    let winter = Estimator::literature(Table::Winter, &s.body, s.height_m).ok()?;
    if m.literature {
        return Some(validation_score(s, validation, "winter", |pose| {
            winter.centre_of_mass(pose)
        }));
    }
    let model = SescModel::new(ModelKind::Reduced, m.board_offset).with_trunk_terms(m.trunk_terms);
    let literature: [f64; 11] = winter.parameters_m.clone().try_into().ok()?;
    let options = EstimationOptions {
        prior: m.prior.then(|| {
            literature_prior(
                &literature,
                &model,
                &PriorSpread::population().scaled(m.prior_spread_factor),
            )
        }),
        huber_k: m.huber_k,
    };
    let id = identify_with(
        calibration,
        model,
        &IdentificationSettings::default(),
        s.height_m,
        &options,
    )
    .ok()?;
    if std::env::var_os("ACCURACY_DEBUG").is_some() && m.prior && m.huber_k.is_some() {
        let cells: Vec<String> = id
            .report
            .parameters
            .iter()
            .map(|p| {
                format!(
                    "{} {:.4} r{:.2} rel{:.0}",
                    p.name,
                    p.value_m,
                    p.sd_ratio_to_prior.unwrap_or(f64::NAN),
                    p.relative_std_percent.unwrap_or(f64::NAN)
                )
            })
            .collect();
        eprintln!("{} postures: {}", calibration.len(), cells.join(" | "));
        for w in weak_parameters(&id.report) {
            eprintln!("  weak: {w}");
        }
    }
    let base = validation_score(s, validation, "sesc", |pose| {
        model.centre_of_mass(pose, &id.parameters_m)
    });
    // The per-frame term from the calibration postures' own ticks, as `sesc identify` does.
    let id = id.with_frame_noise(&FrameScatter::from_ticks(
        &model,
        &s.calibration_ticks,
        calibration,
    ));
    let coverage_of = |u: &ComUncertainty| {
        let mut inside = 0usize;
        let mut all = 0usize;
        for (pose, truth) in &s.validation_ticks {
            let c = model.centre_of_mass(pose, &id.parameters_m);
            let sd = u.com_sd_mm(&model, pose);
            for axis in 0..2 {
                let e_mm = (c[axis] - truth[axis]) * 1000.0;
                all += 1;
                inside += usize::from(e_mm.abs() <= 1.96 * sd[axis]);
            }
        }
        inside as f64 / all.max(1) as f64
    };
    let uncertainty = ComUncertainty::from_report(&id.report);
    let coverage = uncertainty.as_ref().map(coverage_of);
    let coverage_without_frame_term = uncertainty.map(|u| {
        coverage_of(&ComUncertainty {
            frame_sd_m: [0.0; 2],
            ..u
        })
    });
    let frame_sd_mm = id.report.estimation.frame_sd_m.unwrap_or([f64::NAN; 2]);
    Some(Score {
        ratio: id
            .report
            .estimation
            .predicted_validation_rmse_mm
            .map(|p| base.total_mm / p),
        flagged: weak_parameters(&id.report).len(),
        max_sd_ratio: id
            .report
            .parameters
            .iter()
            .filter(|p| !is_device_correction(&p.name))
            .filter_map(|p| p.sd_ratio_to_prior)
            .reduce(f64::max),
        coverage,
        parts: Some([
            id.report
                .estimation
                .leave_one_out_rmse_mm
                .unwrap_or(f64::NAN),
            id.report.estimation.catalogue_rmse_mm.unwrap_or(f64::NAN),
            id.report.estimation.posture_sd_m.unwrap_or(f64::NAN) * 1000.0,
            calibration.len() as f64,
        ]),
        in_range: id
            .report
            .estimation
            .predicted_validation_rmse_range_mm
            .map(|[lo, hi]| (lo..=hi).contains(&base.total_mm)),
        range_width: id
            .report
            .estimation
            .predicted_validation_rmse_range_mm
            .map(|[lo, hi]| hi / lo),
        frame: Some([
            coverage_without_frame_term.unwrap_or(f64::NAN),
            frame_sd_mm[0] * 1000.0,
            frame_sd_mm[1] * 1000.0,
        ]),
        ..base
    })
}

/// A method's validation figures of the CoM `com` gives (board frame, m): against the CoP of
/// each validation posture and against the true CoM of its hold; the quality report's columns
/// left empty (the literature models have none).
fn validation_score(
    s: &Sessions,
    validation: &[StaticPosture],
    name: &str,
    com: impl Fn(&BodyPose) -> Vector3<f64>,
) -> Score {
    let r = validate(name, validation, &com);
    let truth_mm = truth_rmse_mm(&s.validation_truth, validation, |p| {
        let c = com(&p.mean_pose) * 1000.0;
        [c.x, c.y]
    });
    Score {
        total_mm: r.rmse_mm,
        ml_mm: r.ml_rmse_mm,
        ap_mm: r.ap_rmse_mm,
        truth_mm,
        ..Score::default()
    }
}

/// A subject set on an example's command line: `A..B` (inclusive), `A` or `none`; the error
/// names the flag.
pub fn subject_range(flag: &str, v: &str) -> Result<Vec<u64>, String> {
    if v == "none" {
        return Ok(Vec::new());
    }
    let bad = || format!("{flag} {v}: expected A..B (inclusive), A or none");
    let (a, b) = match v.split_once("..") {
        Some((a, b)) => (a, b.strip_prefix('=').unwrap_or(b)),
        None => (v, v),
    };
    let a: u64 = a.parse().map_err(|_| bad())?;
    let b: u64 = b.parse().map_err(|_| bad())?;
    if b < a || b - a > 10_000 {
        return Err(bad());
    }
    Ok((a..=b).collect())
}

pub fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    let sd = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    (m, sd)
}

/// The calibration posture counts of the table's columns.
pub const COUNTS: [usize; 3] = [12, 20, 40];

/// Where the joints of a column come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Joints {
    /// The simulator's true joints; the board's, accelerometer's and sway's errors on
    /// ([`chain::depth_chain_noise`], as the depth chain's sessions).
    Exact,
    /// `NoiseConfig::kinect()`: the joint errors we read from the Kinect literature.
    Kinect,
    /// The depth chain's sessions rendered to depth and tracked by the built-in tracker.
    DepthChain,
}

impl Joints {
    pub const ALL: [Joints; 3] = [Joints::Exact, Joints::Kinect, Joints::DepthChain];

    pub fn label(self) -> &'static str {
        match self {
            Joints::Exact => "exact joints",
            Joints::Kinect => "Kinect-like joints",
            Joints::DepthChain => "whole depth chain",
        }
    }

    /// The CSV's name.
    pub fn key(self) -> &'static str {
        match self {
            Joints::Exact => "exact",
            Joints::Kinect => "kinect",
            Joints::DepthChain => "depth-chain",
        }
    }
}

/// One subject's scores in one column group: `scores[count][method]` (COUNTS × METHODS).
#[derive(Clone)]
pub struct SubjectScores {
    pub subject: u64,
    /// Postures found (default window tests) in the calibration and the validation session.
    pub found: [usize; 2],
    pub scores: Vec<Vec<Option<Score>>>,
}

impl SubjectScores {
    /// Every method at every count of [`COUNTS`] on `s`.
    pub fn of(subject: u64, s: &Sessions) -> SubjectScores {
        SubjectScores {
            subject,
            found: [s.calibration.default.len(), s.validation.default.len()],
            scores: COUNTS
                .iter()
                .map(|&n| METHODS.iter().map(|m| score(m, s, n)).collect())
                .collect(),
        }
    }
}

/// The table's contents: per [`Joints`], the subjects run (none: the column was not run) and
/// the subjects whose sessions could not be made (with why).
#[derive(Clone, Default)]
pub struct AccuracyTable {
    pub exact: Vec<SubjectScores>,
    pub kinect: Vec<SubjectScores>,
    pub depth_chain: Vec<SubjectScores>,
    pub failures: Vec<(Joints, u64, String)>,
}

/// The paper's figures (González et al., Sensors 2014; the authors' 2015 adaptive interface),
/// real people, their own protocols: (row, exact-joints cell, Kinect-like cell, depth-chain cell
/// per count of [`COUNTS`]).
const PAPER_ROWS: [(&str, &str, &str, [&str; 3]); 2] = [
    (
        "González et al. 2014: SESC, Vicon joints / Kinect v1 (real people) †",
        "12.8",
        "–",
        ["26.6", "26.6", "26.6"],
    ),
    (
        "González et al. 2015: adaptive interface, Kinect v1, after 90 s †",
        "–",
        "–",
        ["27", "–", "–"],
    ),
];

impl AccuracyTable {
    pub fn column(&self, j: Joints) -> &[SubjectScores] {
        match j {
            Joints::Exact => &self.exact,
            Joints::Kinect => &self.kinect,
            Joints::DepthChain => &self.depth_chain,
        }
    }

    pub fn column_mut(&mut self, j: Joints) -> &mut Vec<SubjectScores> {
        match j {
            Joints::Exact => &mut self.exact,
            Joints::Kinect => &mut self.kinect,
            Joints::DepthChain => &mut self.depth_chain,
        }
    }

    /// The total rmse vs CoP (mm) of method `mi` at count index `ci` over the column's
    /// subjects whose identification succeeded, and how many failed.
    pub fn totals(&self, j: Joints, ci: usize, mi: usize) -> (Vec<f64>, usize) {
        let mut ok = Vec::new();
        let mut failed = 0;
        for s in self.column(j) {
            match s.scores.get(ci).and_then(|c| c.get(mi)).copied().flatten() {
                Some(sc) => ok.push(sc.total_mm),
                None => failed += 1,
            }
        }
        (ok, failed)
    }

    /// The cell of the main table: mean ± sd over the subjects (the value alone for one
    /// subject), "(n failed)" after it, or – if the column was not run.
    pub fn cell(&self, j: Joints, ci: usize, mi: usize) -> String {
        if self.column(j).is_empty() {
            return "–".into();
        }
        let (ok, failed) = self.totals(j, ci, mi);
        let mut c = if ok.is_empty() {
            "failed".to_string()
        } else if ok.len() == 1 {
            format!("{:.1}", ok[0])
        } else {
            let (m, sd) = mean_sd(&ok);
            format!("{m:.1} ± {sd:.1}")
        };
        if failed > 0 && !ok.is_empty() {
            let _ = write!(c, " ({failed} failed)");
        }
        c
    }

    fn subjects_text(&self, j: Joints) -> String {
        let v: Vec<u64> = self.column(j).iter().map(|s| s.subject).collect();
        match (v.first(), v.last()) {
            (None, _) | (_, None) => "not run".into(),
            (Some(a), Some(_)) if v.len() == 1 => format!("subject {a}"),
            (Some(a), Some(b)) if (b - a) as usize + 1 == v.len() => {
                format!("subjects {a}–{b}")
            }
            _ => format!(
                "subjects {}",
                v.iter().map(u64::to_string).collect::<Vec<_>>().join(", ")
            ),
        }
    }

    /// The table in markdown: `caption` first (the command, commit and date), then the rows =
    /// METHODS and the paper's, columns = Joints × COUNTS; with `per_subject` an appendix
    /// per column group, one row per subject.
    pub fn markdown(&self, caption: &str, per_subject: bool) -> String {
        let mut out = String::new();
        let _ = writeln!(out, "{caption}\n");
        let _ = writeln!(
            out,
            "CoM rmse against the measured CoP on the validation session's static postures \
             (mm), mean ± sd over subjects: exact joints {}, Kinect-like joints {}, whole depth \
             chain {}.\n",
            self.subjects_text(Joints::Exact),
            self.subjects_text(Joints::Kinect),
            self.subjects_text(Joints::DepthChain),
        );
        let mut head = String::from("| method |");
        let mut rule = String::from("|---|");
        for j in Joints::ALL {
            for n in COUNTS {
                let _ = write!(head, " {}, {n} |", j.label());
                rule.push_str("---|");
            }
        }
        let _ = writeln!(out, "{head}\n{rule}");
        for (mi, m) in METHODS.iter().enumerate() {
            let _ = write!(out, "| {} |", m.name);
            for j in Joints::ALL {
                for ci in 0..COUNTS.len() {
                    let _ = write!(out, " {} |", self.cell(j, ci, mi));
                }
            }
            out.push('\n');
        }
        for (name, exact, kinect, chain) in PAPER_ROWS {
            let _ = write!(out, "| {name} |");
            for _ in COUNTS {
                let _ = write!(out, " {exact} |");
            }
            for _ in COUNTS {
                let _ = write!(out, " {kinect} |");
            }
            for c in chain {
                let _ = write!(out, " {c} |");
            }
            out.push('\n');
        }
        let _ = writeln!(
            out,
            "\n† Real people, the authors' own calibration protocol (not one of our posture \
             counts): Vicon-SESC 12.8 mm and Kinect-SESC 26.6 mm (González et al., Sensors \
             2014), their adaptive interface 27 mm after 90 s of calibration (2015; put under \
             12 postures, about 90 s of holds here). A real Kinect v1's error is the whole \
             chain's (depth → its tracker → SESC)."
        );
        for (j, subject, why) in &self.failures {
            let _ = writeln!(out, "\n{}, subject {subject}: not run ({why}).", j.label());
        }
        if per_subject {
            for j in Joints::ALL {
                let col = self.column(j);
                if col.is_empty() {
                    continue;
                }
                let _ = writeln!(
                    out,
                    "\nPer subject, {} (mm at {} calibration postures; postures found in the \
                     calibration / validation session):\n",
                    j.label(),
                    COUNTS.map(|n| n.to_string()).join(" / ")
                );
                let _ = writeln!(
                    out,
                    "| subject | found | {} |",
                    METHODS.map(|m| m.name).join(" | ")
                );
                let _ = writeln!(out, "|---|---|{}", "---|".repeat(METHODS.len()));
                for s in col {
                    let _ = write!(out, "| {} | {} / {} |", s.subject, s.found[0], s.found[1]);
                    for mi in 0..METHODS.len() {
                        let cells: Vec<String> = (0..COUNTS.len())
                            .map(|ci| match s.scores[ci][mi] {
                                Some(sc) => format!("{:.1}", sc.total_mm),
                                None => "failed".into(),
                            })
                            .collect();
                        let _ = write!(out, " {} |", cells.join(" / "));
                    }
                    out.push('\n');
                }
            }
        }
        out
    }

    /// One line per joints × count × method × subject: the validation figures (mm).
    pub fn csv(&self) -> String {
        let mut out = String::from(
            "joints,calibration_postures,method,subject,found_calibration,found_validation,\
             total_mm,ml_mm,ap_mm,truth_mm\n",
        );
        for j in Joints::ALL {
            for s in self.column(j) {
                for (ci, n) in COUNTS.iter().enumerate() {
                    for (mi, m) in METHODS.iter().enumerate() {
                        let f = |g: fn(&Score) -> f64| {
                            s.scores[ci][mi].map_or(String::new(), |sc| format!("{:.3}", g(&sc)))
                        };
                        let _ = writeln!(
                            out,
                            "{},{n},\"{}\",{},{},{},{},{},{},{}",
                            j.key(),
                            m.name,
                            s.subject,
                            s.found[0],
                            s.found[1],
                            f(|x| x.total_mm),
                            f(|x| x.ml_mm),
                            f(|x| x.ap_mm),
                            f(|x| x.truth_mm)
                        );
                    }
                }
            }
        }
        out
    }
}
