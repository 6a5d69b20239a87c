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
//!     [--subjects A..B] [--default-only] [--com-offset-max-mm MM]
//! ```
//!
//! `ACCURACY_DUMP=1` prints each fit's prediction parts (leave-one-out, catalogue, σ, posture
//! count), its coverage without the per-frame term and the term, one JSON line each (stderr).

use sesc::accuracy::{mean_sd, score, subject_range, Score, Sessions, METHODS};
use sesc::settings::AnalysisSettings;
use sesc::simulate::NoiseConfig;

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
    let range = value("--subjects").map(|v| match subject_range("--subjects", &v) {
        Ok(r) => (v, r),
        Err(e) => {
            eprintln!("accuracy_heldout: {e}");
            std::process::exit(2);
        }
    });
    let (set_name, subjects): (String, Vec<u64>) = match range {
        Some((v, r)) => (v, r),
        None => (set_name.clone(), subject_set(&set_name)),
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
        let s = match Sessions::simulated(subject, &noise, 40, &settings, com_offset_max_mm) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("accuracy_heldout: subject {subject}: {e}");
                std::process::exit(1);
            }
        };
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
                let skip = default_only && !m.is_default();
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
            if default_only && !m.is_default() {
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
            // the literature model has no quality flags
            let refused = if m.literature {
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

/// The named subject sets (`--set`).
fn subject_set(name: &str) -> Vec<u64> {
    match name {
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
    }
}
