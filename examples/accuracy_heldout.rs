//! The held-out evaluation of the CoM estimators (issue 13; docs/accuracy.md).
//!
//! For every subject of a set: a calibration session (seed = subject) and a validation session
//! of the same subject (seed = subject + 100 000), both of 40 postures, simulated with the
//! chosen joint errors; the offline signal path and the static-posture detector of `sesc`
//! find the postures; each method identifies on the calibration postures (all of them, or
//! the first 12) and is validated on the validation session's postures, which it never saw,
//! against the measured CoP (the paper's protocol) and against the simulator's true CoM.
//!
//! Subject sets: `tuning` = subjects 1–6 (every choice of docs/accuracy.md was made on these),
//! `held-out` = subjects 1001–1010 (looked at only to report).
//!
//! ```text
//! cargo run --release --example accuracy_heldout -- [--noise realistic|kinect|none]
//!     [--set tuning|held-out] [--per-subject]
//! ```

use sesc::analysis::process_records;
use sesc::body::{ModelKind, SescModel};
use sesc::identify::{
    identify_with, literature_prior, EstimationOptions, IdentificationSettings, PriorSpread,
};
use sesc::literature::BodyMeasurements;
use sesc::model::Table;
use sesc::posture::{find_static_postures, StaticPosture};
use sesc::profile::Estimator;
use sesc::settings::AnalysisSettings;
use sesc::simulate::{simulate, NoiseConfig, SimulationConfig, Truth};
use sesc::validate::validate;

const TUNING: [u64; 6] = [1, 2, 3, 4, 5, 6];
const HELD_OUT: [u64; 10] = [1001, 1002, 1003, 1004, 1005, 1006, 1007, 1008, 1009, 1010];
/// Subjects not looked at while the quality flags, the predicted rmse and the window rejection
/// were chosen (docs/accuracy.md): the set the current numbers are reported on.
const FRESH: [u64; 20] = [
    3001, 3002, 3003, 3004, 3005, 3006, 3007, 3008, 3009, 3010, 3011, 3012, 3013, 3014, 3015, 3016,
    3017, 3018, 3019, 3020,
];

/// One method: a name, whether it identifies the board offset, and its estimator options
/// (None: the Winter literature model, nothing identified).
struct Method {
    name: &'static str,
    board_offset: bool,
    prior: bool,
    huber_k: Option<f64>,
}

const METHODS: [Method; 7] = [
    Method {
        name: "Winter (literature)",
        board_offset: false,
        prior: false,
        huber_k: None,
    },
    Method {
        name: "LS (paper; --estimator paper)",
        board_offset: false,
        prior: false,
        huber_k: None,
    },
    Method {
        name: "LS + offset (--board-offset)",
        board_offset: true,
        prior: false,
        huber_k: None,
    },
    Method {
        name: "MAP prior",
        board_offset: false,
        prior: true,
        huber_k: None,
    },
    Method {
        name: "MAP prior + offset",
        board_offset: true,
        prior: true,
        huber_k: None,
    },
    Method {
        name: "Huber + offset",
        board_offset: true,
        prior: false,
        huber_k: Some(2.0),
    },
    Method {
        name: "MAP + Huber + offset (default)",
        board_offset: true,
        prior: true,
        huber_k: Some(2.0),
    },
];

/// Validation figures of one method on one subject.
#[derive(Clone, Copy, Default)]
struct Score {
    total_mm: f64,
    ml_mm: f64,
    ap_mm: f64,
    truth_mm: f64,
    /// measured / predicted (None for the literature model or a failed identification).
    ratio: Option<f64>,
    /// Parameters the quality flags name (κ/p for a fit without a prior, std against the
    /// prior's and relative std with one): a refusal by `--strict` and the daemon's gate.
    flagged: usize,
    /// The largest posterior/prior std ratio of a body parameter (fits with a prior).
    max_sd_ratio: Option<f64>,
}

struct Sessions {
    calibration: Vec<StaticPosture>,
    validation: Vec<StaticPosture>,
    validation_truth: Truth,
    body: BodyMeasurements,
    height_m: Option<f64>,
}

fn sessions(subject: u64, noise: &NoiseConfig, settings: &AnalysisSettings) -> Sessions {
    let run = |seed: u64| {
        let mut c = SimulationConfig::new(seed);
        c.subject_seed = subject;
        c.noise = noise.clone();
        let s = simulate(&c).expect("simulation");
        let p = process_records(
            "sim",
            s.header.clone(),
            s.records.iter().cloned().map(Ok),
            &settings.signal,
            settings.camera.pose_in_board,
        )
        .expect("processing");
        let d = find_static_postures(&p.ticks, settings.signal.rate_hz, &settings.static_posture);
        let body = BodyMeasurements::from_skeletons(
            p.ticks
                .iter()
                .filter(|t| t.pose.is_some())
                .map(|t| &t.joints),
        );
        (s, d.postures, body)
    };
    let (cal, calibration, body) = run(subject);
    let (val, validation, _) = run(subject + 100_000);
    Sessions {
        calibration,
        validation,
        validation_truth: val.truth,
        body: body.expect("skeletons measured"),
        height_m: cal.header.subject.height_m,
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

fn score(m: &Method, s: &Sessions, calibration: &[StaticPosture]) -> Option<Score> {
    let winter = Estimator::literature(Table::Winter, &s.body, s.height_m).ok()?;
    if !m.prior && m.huber_k.is_none() && m.name.starts_with("Winter") {
        let r = validate("winter", &s.validation, |pose| winter.centre_of_mass(pose));
        let truth = truth_rmse_mm(&s.validation_truth, &s.validation, |p| {
            let c = winter.centre_of_mass(&p.mean_pose) * 1000.0;
            [c.x, c.y]
        });
        return Some(Score {
            total_mm: r.rmse_mm,
            ml_mm: r.ml_rmse_mm,
            ap_mm: r.ap_rmse_mm,
            truth_mm: truth,
            ratio: None,
            flagged: 0,
            max_sd_ratio: None,
        });
    }
    let model = SescModel::new(ModelKind::Reduced, m.board_offset);
    let literature: [f64; 11] = winter.parameters_m.clone().try_into().ok()?;
    let options = EstimationOptions {
        prior: m
            .prior
            .then(|| literature_prior(&literature, &model, &PriorSpread::default())),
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
    }
    let r = validate("sesc", &s.validation, |pose| {
        model.centre_of_mass(pose, &id.parameters_m)
    });
    let truth = truth_rmse_mm(&s.validation_truth, &s.validation, |p| {
        let c = model.centre_of_mass(&p.mean_pose, &id.parameters_m) * 1000.0;
        [c.x, c.y]
    });
    Some(Score {
        total_mm: r.rmse_mm,
        ml_mm: r.ml_rmse_mm,
        ap_mm: r.ap_rmse_mm,
        truth_mm: truth,
        ratio: id
            .report
            .estimation
            .predicted_validation_rmse_mm
            .map(|p| r.rmse_mm / p),
        flagged: sesc::identify::weak_parameters(&id.report).len(),
        max_sd_ratio: id
            .report
            .parameters
            .iter()
            .filter(|p| p.name != "ox" && p.name != "oy")
            .filter_map(|p| p.sd_ratio_to_prior)
            .reduce(f64::max),
    })
}

fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    let sd = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    (m, sd)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let noise_name = value("--noise").unwrap_or_else(|| "kinect".to_string());
    let noise = match noise_name.as_str() {
        "realistic" => NoiseConfig::realistic(),
        "kinect" => NoiseConfig::kinect(),
        "none" => NoiseConfig::none(),
        other => {
            eprintln!("accuracy_heldout: --noise {other}: expected realistic, kinect or none");
            std::process::exit(2);
        }
    };
    let set_name = value("--set").unwrap_or_else(|| "held-out".to_string());
    let subjects: &[u64] = match set_name.as_str() {
        "tuning" => &TUNING,
        "held-out" => &HELD_OUT,
        "fresh" => &FRESH,
        other => {
            eprintln!("accuracy_heldout: --set {other}: expected tuning, held-out or fresh");
            std::process::exit(2);
        }
    };
    let per_subject = args.iter().any(|a| a == "--per-subject");
    let settings = AnalysisSettings::default();

    // scores[count][method][subject]
    let counts = [40usize, 20, 12];
    let mut scores: Vec<Vec<Vec<Option<Score>>>> =
        vec![vec![Vec::new(); METHODS.len()]; counts.len()];
    for &subject in subjects {
        let s = sessions(subject, &noise, &settings);
        eprintln!(
            "subject {subject}: {} calibration postures, {} validation postures",
            s.calibration.len(),
            s.validation.len()
        );
        for (ci, &count) in counts.iter().enumerate() {
            let n = count.min(s.calibration.len());
            let calibration = &s.calibration[..n];
            for (mi, m) in METHODS.iter().enumerate() {
                scores[ci][mi].push(score(m, &s, calibration));
            }
        }
    }

    println!(
        "noise {noise_name}, subjects {set_name} {:?}; CoM rmse on the validation session's \
         postures (mm), mean ± sd over subjects\n",
        subjects
    );
    for (ci, &count) in counts.iter().enumerate() {
        println!("### {count} calibration postures\n");
        println!(
            "| method | total vs CoP | ML | AP | total vs true CoM | measured/predicted | within 30 % | flagged (refused by --strict) | failed |"
        );
        println!("|---|---|---|---|---|---|---|---|---|");
        for (mi, m) in METHODS.iter().enumerate() {
            let ok: Vec<Score> = scores[ci][mi].iter().flatten().copied().collect();
            let failed = scores[ci][mi].len() - ok.len();
            let f = |g: fn(&Score) -> f64| {
                let (a, b) = mean_sd(&ok.iter().map(g).collect::<Vec<_>>());
                format!("{a:.1} ± {b:.1}")
            };
            let ratios: Vec<f64> = ok.iter().filter_map(|s| s.ratio).collect();
            let ratio = if ratios.is_empty() {
                "–".to_string()
            } else {
                let (a, b) = mean_sd(&ratios);
                let lo = ratios.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = ratios.iter().copied().fold(0.0, f64::max);
                format!("{a:.2} ± {b:.2} ({lo:.2}–{hi:.2})")
            };
            let within = if ratios.is_empty() {
                "–".to_string()
            } else {
                let n = ratios.iter().filter(|r| (0.7..=1.3).contains(*r)).count();
                format!("{n}/{}", ratios.len())
            };
            let refused = if m.name.starts_with("Winter") {
                "–".to_string()
            } else {
                let n = ok.iter().filter(|s| s.flagged > 0).count();
                format!("{n}/{}", ok.len())
            };
            println!(
                "| {} | {} | {} | {} | {} | {ratio} | {within} | {refused} | {failed} |",
                m.name,
                f(|s| s.total_mm),
                f(|s| s.ml_mm),
                f(|s| s.ap_mm),
                f(|s| s.truth_mm),
            );
        }
        println!();
        if per_subject {
            println!("per subject, total vs CoP (mm) [measured/predicted]:\n");
            println!(
                "| subject | {} |",
                METHODS
                    .iter()
                    .map(|m| m.name)
                    .collect::<Vec<_>>()
                    .join(" | ")
            );
            println!("|---|{}", "---|".repeat(METHODS.len()));
            for (si, subject) in subjects.iter().enumerate() {
                let cells: Vec<String> = METHODS
                    .iter()
                    .enumerate()
                    .map(|(mi, _)| match scores[ci][mi][si] {
                        Some(s) => {
                            let mut c = format!("{:.1}", s.total_mm);
                            if let Some(r) = s.ratio {
                                c += &format!(" [{r:.2}]");
                            }
                            if let Some(q) = s.max_sd_ratio {
                                c += &format!(" sd/prior≤{q:.2}");
                            }
                            if s.flagged > 0 {
                                c += &format!(" ({} flagged)", s.flagged);
                            }
                            c
                        }
                        None => "failed".to_string(),
                    })
                    .collect();
                println!("| {subject} | {} |", cells.join(" | "));
            }
            println!();
        }
    }
}
