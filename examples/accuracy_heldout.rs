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
//! `held-out` = subjects 1001–1010 (looked at only to report), `fresh` = 3001–3020 (reported on
//! once, then looked at for the prediction and the window rejection), `fresh2` = 3021–3040
//! (held out for the build before), `tuning-wide` = 3001–3060 (all looked at; the per-frame sd
//! term and the prediction's range were made on these), `held-out4` = 3201–3230 (never used
//! before the current tables of docs/accuracy.md).
//!
//! Beside the methods: the default with the CoM-acceleration window test on
//! (`--com-offset-max-mm`, 10 mm unless given) and with no window tests (the load-trend test
//! off too), and for each fit the per-sample CoM standard deviation's coverage: the share of
//! the validation session's ticks (both axes) whose true error lies within ±1.96 σ.
//!
//! ```text
//! cargo run --release --example accuracy_heldout -- [--noise realistic|kinect|none]
//!     [--set tuning|held-out|fresh|fresh2|tuning-wide|held-out4] [--per-subject]
//!     [--default-only] [--com-offset-max-mm MM]
//! ```
//!
//! `ACCURACY_DUMP=1` prints each fit's prediction parts (leave-one-out, catalogue, σ, posture
//! count), its coverage without the per-frame term and the term, one JSON line each (stderr).

use sesc::body::{ModelKind, SescModel};
use sesc::identify::{
    identify_with, literature_prior, EstimationOptions, FrameScatter, IdentificationSettings,
    PriorSpread,
};
use sesc::literature::BodyMeasurements;
use sesc::model::Table;
use sesc::posture::PostureSettings;
use sesc::posture::{find_static_postures, StaticPosture};
use sesc::profile::{ComUncertainty, Estimator};
use sesc::settings::AnalysisSettings;
use sesc::simulate::{simulate, true_com_m, NoiseConfig, SimulationConfig, Truth};
use sesc::validate::validate;

const TUNING: [u64; 6] = [1, 2, 3, 4, 5, 6];
const HELD_OUT: [u64; 10] = [1001, 1002, 1003, 1004, 1005, 1006, 1007, 1008, 1009, 1010];
/// Subjects not looked at while the quality flags, the predicted rmse and the window rejection
/// were chosen (docs/accuracy.md): the set the current numbers are reported on.
const FRESH: [u64; 20] = [
    3001, 3002, 3003, 3004, 3005, 3006, 3007, 3008, 3009, 3010, 3011, 3012, 3013, 3014, 3015, 3016,
    3017, 3018, 3019, 3020,
];
/// Subjects never used while tuning anything of this page's current build.
const FRESH2: [u64; 20] = [
    3021, 3022, 3023, 3024, 3025, 3026, 3027, 3028, 3029, 3030, 3031, 3032, 3033, 3034, 3035, 3036,
    3037, 3038, 3039, 3040,
];
/// 3001–3060, all looked at by now: what the small-sample prediction and the CoM sd's per-frame
/// term were derived on (docs/accuracy.md).
const TUNING_WIDE: std::ops::RangeInclusive<u64> = 3001..=3060;
/// Never used before the small-sample prediction was made: the set its numbers are reported on.
const HELD_OUT4: std::ops::RangeInclusive<u64> = 3201..=3230;

/// One method: a name, whether it identifies the board offset, and its estimator options
/// (None: the Winter literature model, nothing identified).
struct Method {
    name: &'static str,
    board_offset: bool,
    prior: bool,
    huber_k: Option<f64>,
    /// Which posture windows are refused where the CoP is not the CoM.
    windows: Windows,
}

/// The window tests of the static-posture detector a method's postures were found with.
#[derive(Clone, Copy, PartialEq)]
enum Windows {
    /// The default settings: the load-trend test on, the CoM-acceleration test off.
    Default,
    /// The default plus the CoM-acceleration test at `--com-offset-max-mm` (default 10 mm).
    ComTest,
    /// Neither test (the detector before issue 13's window rejection).
    Off,
}

const METHODS: [Method; 9] = [
    Method {
        name: "Winter (literature)",
        board_offset: false,
        prior: false,
        huber_k: None,
        windows: Windows::Default,
    },
    Method {
        name: "LS (paper; --estimator paper)",
        board_offset: false,
        prior: false,
        huber_k: None,
        windows: Windows::Default,
    },
    Method {
        name: "LS + offset (--board-offset)",
        board_offset: true,
        prior: false,
        huber_k: None,
        windows: Windows::Default,
    },
    Method {
        name: "MAP prior",
        board_offset: false,
        prior: true,
        huber_k: None,
        windows: Windows::Default,
    },
    Method {
        name: "MAP prior + offset",
        board_offset: true,
        prior: true,
        huber_k: None,
        windows: Windows::Default,
    },
    Method {
        name: "Huber + offset",
        board_offset: true,
        prior: false,
        huber_k: Some(2.0),
        windows: Windows::Default,
    },
    Method {
        name: "MAP + Huber + offset (default)",
        board_offset: true,
        prior: true,
        huber_k: Some(2.0),
        windows: Windows::Default,
    },
    Method {
        name: "default + CoM-acceleration window test",
        board_offset: true,
        prior: true,
        huber_k: Some(2.0),
        windows: Windows::ComTest,
    },
    Method {
        name: "default, no window tests",
        board_offset: true,
        prior: true,
        huber_k: Some(2.0),
        windows: Windows::Off,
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
    /// The share of validation ticks × axes whose true CoM error is within ±1.96 σ_CoM.
    coverage: Option<f64>,
    /// What the prediction is made of: leave-one-out rms, catalogue rms, posture misfit σ
    /// (mm) and the calibration postures used (`ACCURACY_DUMP=1` prints them).
    parts: Option<[f64; 4]>,
    /// Whether the measured rmse lies in the report's 90 % range of the prediction.
    in_range: Option<bool>,
    /// The range's width as hi / lo.
    range_width: Option<f64>,
    /// Coverage without the per-frame term, and that term per axis (mm), for `ACCURACY_DUMP`.
    frame: Option<[f64; 3]>,
}

/// The postures of one session with each set of window tests.
struct Detected {
    default: Vec<StaticPosture>,
    com_test: Vec<StaticPosture>,
    off: Vec<StaticPosture>,
}

struct Sessions {
    calibration: Detected,
    validation: Detected,
    validation_truth: Truth,
    /// The validation session's poses at its ticks and the true CoM there, m.
    validation_ticks: Vec<(sesc::body::BodyPose, [f64; 3])>,
    /// The calibration session's ticks (for the per-frame term of the CoM sd).
    calibration_ticks: Vec<sesc::analysis::Tick>,
    body: BodyMeasurements,
    height_m: Option<f64>,
}

fn sessions(
    subject: u64,
    noise: &NoiseConfig,
    settings: &AnalysisSettings,
    com_offset_max_mm: f64,
) -> Sessions {
    let run = |seed: u64| {
        let mut c = SimulationConfig::new(seed);
        c.subject_seed = subject;
        c.noise = noise.clone();
        let s = simulate(&c).expect("simulation");
        let (p, on) = s.analyse(settings).expect("processing");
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
        if std::env::var_os("ACCURACY_DEBUG").is_some() {
            eprintln!(
                "seed {seed}: {} postures by default ({:?}), {} with the CoM test ({:?}), {} \
                 without window tests",
                on.postures.len(),
                on.refused_windows,
                com_test.postures.len(),
                com_test.refused_windows,
                off.postures.len(),
            );
        }
        let body = BodyMeasurements::from_skeletons(
            p.ticks
                .iter()
                .filter(|t| t.pose.is_some())
                .map(|t| &t.joints),
        );
        let posed: Vec<(f64, sesc::body::BodyPose)> = p
            .ticks
            .iter()
            .filter_map(|t| t.pose.map(|pose| (t.t, pose)))
            .collect();
        let times: Vec<f64> = posed.iter().map(|x| x.0).collect();
        let truth = true_com_m(&c, &times).expect("true CoM");
        let ticks = posed.into_iter().map(|x| x.1).zip(truth).collect();
        (
            s,
            Detected {
                default: on.postures,
                com_test: com_test.postures,
                off: off.postures,
            },
            body,
            ticks,
            p.ticks,
        )
    };
    let (cal, calibration, body, _, calibration_ticks) = run(subject);
    let (val, validation, _, validation_ticks, _) = run(subject + 100_000);
    Sessions {
        calibration,
        validation,
        validation_truth: val.truth,
        validation_ticks,
        calibration_ticks,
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

fn score(m: &Method, s: &Sessions, count: usize) -> Option<Score> {
    let (calibration, validation) = match m.windows {
        Windows::Default => (&s.calibration.default, &s.validation.default),
        Windows::ComTest => (&s.calibration.com_test, &s.validation.com_test),
        Windows::Off => (&s.calibration.off, &s.validation.off),
    };
    let calibration = &calibration[..count.min(calibration.len())];
    let winter = Estimator::literature(Table::Winter, &s.body, s.height_m).ok()?;
    if !m.prior && m.huber_k.is_none() && m.name.starts_with("Winter") {
        let r = validate("winter", validation, |pose| winter.centre_of_mass(pose));
        let truth = truth_rmse_mm(&s.validation_truth, validation, |p| {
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
            coverage: None,
            parts: None,
            in_range: None,
            range_width: None,
            frame: None,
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
    let r = validate("sesc", validation, |pose| {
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
    let truth = truth_rmse_mm(&s.validation_truth, validation, |p| {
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
            .map(|[lo, hi]| (lo..=hi).contains(&r.rmse_mm)),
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
    let subjects: Vec<u64> = match set_name.as_str() {
        "tuning" => TUNING.to_vec(),
        "held-out" => HELD_OUT.to_vec(),
        "fresh" => FRESH.to_vec(),
        "fresh2" => FRESH2.to_vec(),
        "tuning-wide" => TUNING_WIDE.collect(),
        "held-out4" => HELD_OUT4.collect(),
        other => {
            eprintln!(
                "accuracy_heldout: --set {other}: expected tuning, held-out, fresh, fresh2, \
                 tuning-wide or held-out4"
            );
            std::process::exit(2);
        }
    };
    let subjects = &subjects[..];
    // Only the default method (the prediction's and the sd's rows): a quicker run.
    let default_only = args.iter().any(|a| a == "--default-only");
    let per_subject = args.iter().any(|a| a == "--per-subject");
    let settings = AnalysisSettings::default();
    // The CoM-acceleration test's threshold of the "+ CoM-acceleration window test" row.
    let com_offset_max_mm = match value("--com-offset-max-mm").map(|v| (v.parse::<f64>(), v)) {
        None => 10.0,
        Some((Ok(x), _)) if x > 0.0 => x,
        Some((_, v)) => {
            eprintln!("accuracy_heldout: --com-offset-max-mm {v}: expected a number > 0");
            std::process::exit(2);
        }
    };

    // scores[count][method][subject]
    let counts = [40usize, 20, 12];
    let mut scores: Vec<Vec<Vec<Option<Score>>>> =
        vec![vec![Vec::new(); METHODS.len()]; counts.len()];
    for &subject in subjects {
        let s = sessions(subject, &noise, &settings, com_offset_max_mm);
        eprintln!(
            "subject {subject}: {} calibration postures, {} validation postures ({} and {} \
             with the CoM test, {} and {} without window tests)",
            s.calibration.default.len(),
            s.validation.default.len(),
            s.calibration.com_test.len(),
            s.validation.com_test.len(),
            s.calibration.off.len(),
            s.validation.off.len()
        );
        for (ci, &count) in counts.iter().enumerate() {
            for (mi, m) in METHODS.iter().enumerate() {
                let skip = default_only && !m.name.ends_with("(default)");
                let sc = if skip { None } else { score(m, &s, count) };
                if let (true, Some(sc)) = (std::env::var_os("ACCURACY_DUMP").is_some(), &sc) {
                    if let (Some(p), Some(r)) = (sc.parts, sc.ratio) {
                        eprintln!(
                            "DUMP {{\"subject\":{subject},\"count\":{count},\"method\":{mi},\
                             \"measured\":{:.4},\"loo\":{:.4},\"cat\":{:.4},\"sigma\":{:.4},\
                             \"n\":{},\"ratio\":{r:.4},\"coverage\":{:.4},\"frame\":{:?},\"in_range\":{}}}",
                            sc.total_mm,
                            p[0],
                            p[1],
                            p[2],
                            p[3],
                            sc.coverage.unwrap_or(f64::NAN),
                            sc.frame.unwrap_or([f64::NAN; 3]),
                            sc.in_range.unwrap_or(false)
                        );
                    }
                }
                scores[ci][mi].push(sc);
            }
        }
    }

    println!(
        "noise {noise_name}, subjects {set_name} {:?}; CoM rmse on the validation session's \
         postures (mm), mean ± sd over subjects\n",
        subjects
    );
    println!(
        "The paper (González et al., Sensors 2014, real Kinect v1, as docs/simulator.md reads \
         it): SESC 15–35 mm, literature models 50–120 mm.\n"
    );
    for (ci, &count) in counts.iter().enumerate() {
        println!("### {count} calibration postures\n");
        println!(
            "| method | total vs CoP | ML | AP | total vs true CoM | measured/predicted | within 30 % | in the 90 % range | flagged (refused by --strict) | failed | ±1.96 σ coverage |"
        );
        println!("|---|---|---|---|---|---|---|---|---|---|---|");
        for (mi, m) in METHODS.iter().enumerate() {
            if default_only && !m.name.ends_with("(default)") {
                continue;
            }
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
            let ranged: Vec<bool> = ok.iter().filter_map(|s| s.in_range).collect();
            let in_range = if ranged.is_empty() {
                "–".to_string()
            } else {
                let n = ranged.iter().filter(|b| **b).count();
                let mut w: Vec<f64> = ok.iter().filter_map(|s| s.range_width).collect();
                w.sort_by(f64::total_cmp);
                format!("{n}/{} (hi/lo {:.2})", ranged.len(), w[w.len() / 2])
            };
            let refused = if m.name.starts_with("Winter") {
                "–".to_string()
            } else {
                let n = ok.iter().filter(|s| s.flagged > 0).count();
                format!("{n}/{}", ok.len())
            };
            let coverages: Vec<f64> = ok.iter().filter_map(|s| s.coverage).collect();
            let coverage = if coverages.is_empty() {
                "–".to_string()
            } else {
                let (a, b) = mean_sd(&coverages);
                let lo = coverages.iter().copied().fold(f64::INFINITY, f64::min);
                format!(
                    "{:.1} ± {:.1} % (min {:.1})",
                    100.0 * a,
                    100.0 * b,
                    100.0 * lo
                )
            };
            println!(
                "| {} | {} | {} | {} | {} | {ratio} | {within} | {in_range} | {refused} | {failed} | {coverage} |",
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
                            if let Some(q) = s.coverage {
                                c += &format!(" cov {:.0} %", 100.0 * q);
                            }
                            if s.in_range == Some(false) {
                                c += " (outside the 90 % range)";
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
