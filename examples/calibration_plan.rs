//! Calibration in 90 seconds (issue 13; docs/accuracy.md): a simulated subject who holds the
//! posture the daemon's prompt policy asks for each time (`sesc::calibration_plan`: the
//! catalogue order, the default, and with `--with-informative` the information-driven
//! suggestions), against the simulator's shuffled rounds of its 14 categories, on the same
//! subject, feet, noise and seed.
//!
//! For every subject: a guided calibration is simulated again at each step with the postures
//! asked for so far (quiet standing first), through sesc's offline signal path and
//! static-posture detector, the postures found fed to `OnlineCalibration`; it stops when the
//! stop rule holds from the daemon's `calibration.min_postures` on (or at 40 postures). The
//! shuffled sequence is one 40-posture session, its postures fed in order, with the old gate
//! (20 postures, then the prior fit's flags) and with the stop rule. Each fit is validated on
//! a second session of the same subject (seed + 100 000, 40 postures of the library) it never
//! saw: rms distance of the CoM projection to the mean CoP.
//!
//! ```text
//! cargo run --release --example calibration_plan -- [--set tuning|fresh|held-out3|held-out4]
//!     [--subjects A..B] [--per-subject] [--with-informative]
//!     [--sway-cop-std-max-mm MM] [--cop-drift-max-mm MM] [--no-trunk-terms]
//! ```
//!
//! `--subjects A..B` (inclusive) instead of a set; the sway flags set the detector's
//! `static_posture.sway_cop_std_max_mm` (0: the paper's CoP test alone) and `cop_drift_max_mm`;
//! `--no-trunk-terms` identifies without the trunk-orientation terms (the daemon's
//! `calibration.trunk_terms = false`).

use sesc::accuracy::subject_range;
use sesc::calibration_plan::{OnlineCalibration, PromptPolicy, StopRule, PROMPTS};
use sesc::daemon::state::CalibrationSettings;
use sesc::identify::{weak_parameters, EstimationMethod, IdentificationSettings};
use sesc::literature::BodyMeasurements;
use sesc::posture::StaticPosture;
use sesc::settings::AnalysisSettings;
use sesc::simulate::{simulate, NoiseConfig, PostureRequest, SimulationConfig, Truth};
use sesc::validate::validate;

/// Every choice of the stop rule was made on these.
const TUNING: [u64; 8] = [1, 2, 3, 4, 5, 6, 2001, 2002];
/// Run once the rule was chosen, to report; looked at since (tuning data now).
const FRESH: [u64; 10] = [3051, 3052, 3053, 3054, 3055, 3056, 3057, 3058, 3059, 3060];
/// Never used while choosing: run once for the catalogue policy and `min_postures` = 12.
const HELD_OUT3: [u64; 30] = [
    3101, 3102, 3103, 3104, 3105, 3106, 3107, 3108, 3109, 3110, 3111, 3112, 3113, 3114, 3115, 3116,
    3117, 3118, 3119, 3120, 3121, 3122, 3123, 3124, 3125, 3126, 3127, 3128, 3129, 3130,
];
/// Never used before the per-frame sd term and the prediction's range (docs/accuracy.md).
const HELD_OUT4: [u64; 30] = [
    3201, 3202, 3203, 3204, 3205, 3206, 3207, 3208, 3209, 3210, 3211, 3212, 3213, 3214, 3215, 3216,
    3217, 3218, 3219, 3220, 3221, 3222, 3223, 3224, 3225, 3226, 3227, 3228, 3229, 3230,
];
const MAX_POSTURES: usize = 40;
/// Today's gate: identification first tried at `calibration.min_postures`.
const TODAY_MIN_POSTURES: usize = 20;
/// The daemon measures the segments on its first 150 skeleton ticks.
const BODY_TICKS: usize = 150;

struct Session {
    postures: Vec<StaticPosture>,
    body: Option<BodyMeasurements>,
    truth: Truth,
    height_m: Option<f64>,
}

fn session(
    subject: u64,
    seed: u64,
    requests: Option<Vec<PostureRequest>>,
    settings: &AnalysisSettings,
) -> Session {
    let mut c = SimulationConfig::new(seed);
    c.subject_seed = subject;
    c.noise = NoiseConfig::kinect();
    if let Some(r) = requests {
        c.postures = 1 + r.len();
        c.requests = Some(r);
    }
    let s = simulate(&c).expect("simulation");
    let (p, d) = s.analyse(settings).expect("processing");
    let body = BodyMeasurements::from_skeletons(
        p.ticks
            .iter()
            .filter(|t| t.pose.is_some())
            .take(BODY_TICKS)
            .map(|t| &t.joints),
    );
    // the session ends standing still after its last hold: a posture the subject would not
    // have held yet, so it is left out
    let last_end = s.truth.postures.last().map_or(f64::INFINITY, |h| h.t_end);
    let postures = d
        .postures
        .into_iter()
        .filter(|q| 0.5 * (q.t_start + q.t_end) <= last_end + 0.5)
        .collect();
    Session {
        postures,
        body,
        truth: s.truth,
        height_m: s.header.subject.height_m,
    }
}

/// `--no-trunk-terms`: the daemon's `calibration.trunk_terms = false`.
static NO_TRUNK_TERMS: std::sync::OnceLock<bool> = std::sync::OnceLock::new();

fn online(s: &Session, settings: &AnalysisSettings) -> OnlineCalibration {
    // the daemon's model: calibration.model (reduced) as `identified_model` makes it
    let calibration = CalibrationSettings {
        trunk_terms: !NO_TRUNK_TERMS.get().copied().unwrap_or(false),
        ..CalibrationSettings::default()
    };
    let model = calibration.identified_model();
    let options = sesc::profile::estimation_options(
        EstimationMethod::MapRobust,
        &model,
        s.body.as_ref(),
        s.height_m,
    );
    // the daemon's: the stop rule is tried from calibration.min_postures on
    let id_settings = IdentificationSettings {
        min_postures: CalibrationSettings::default().min_postures,
        ..settings.identification.clone()
    };
    OnlineCalibration::new(model, options, id_settings, s.height_m)
        .expect("a prior from the measured segments")
}

/// Where a calibration stopped: postures, seconds from stepping on to the end of the last
/// posture used, and the validation rmse of the fit there (None: it never stopped).
#[derive(Clone, Copy, Default)]
struct Stop {
    postures: usize,
    seconds: f64,
    rmse_mm: Option<f64>,
    stopped: bool,
}

fn validation_rmse(cal: &OnlineCalibration, validation: &[StaticPosture]) -> Option<f64> {
    let id = cal.identification()?;
    let model = cal.model();
    Some(
        validate("sesc", validation, |pose| {
            model.centre_of_mass(pose, &id.parameters_m)
        })
        .rmse_mm,
    )
}

fn stop_here(cal: &OnlineCalibration, truth: &Truth, validation: &[StaticPosture]) -> Stop {
    let last = cal.postures().last();
    Stop {
        postures: cal.postures().len(),
        seconds: last.map_or(0.0, |p| p.t_end - truth.subject_on_s),
        rmse_mm: validation_rmse(cal, validation),
        stopped: true,
    }
}

/// A calibration guided by a prompt policy: where it stopped, its validation rmse at 12
/// postures, and the prompts asked for.
struct Guided {
    stop: Stop,
    at_12_mm: Option<f64>,
    keys: Vec<&'static str>,
}

struct SubjectResult {
    subject: u64,
    today: Stop,
    random_rule: Stop,
    catalogue: Guided,
    informative: Option<Guided>,
    random_12_mm: Option<f64>,
    random_40_mm: Option<f64>,
}

fn run_subject(
    subject: u64,
    rule: &StopRule,
    settings: &AnalysisSettings,
    debug: bool,
    with_informative: bool,
) -> SubjectResult {
    let validation = session(subject, subject + 100_000, None, settings).postures;

    // today's sequence: one session, its postures in order
    let random = session(subject, subject, None, settings);
    let mut cal = online(&random, settings);
    let (mut today, mut random_rule) = (Stop::default(), Stop::default());
    let mut random_12_mm = None;
    for p in random.postures.iter().take(MAX_POSTURES) {
        cal.push(p.clone());
        let n = cal.postures().len();
        if n == 12 {
            random_12_mm = validation_rmse(&cal, &validation);
        }
        let flags_clean = cal
            .identification()
            .is_some_and(|id| weak_parameters(&id.report).is_empty());
        if !today.stopped && n >= TODAY_MIN_POSTURES && flags_clean {
            today = stop_here(&cal, &random.truth, &validation);
        }
        if !random_rule.stopped && cal.complete(rule).is_ok() {
            random_rule = stop_here(&cal, &random.truth, &validation);
        }
    }
    let random_40_mm = validation_rmse(&cal, &validation);
    for s in [&mut today, &mut random_rule] {
        if !s.stopped {
            *s = Stop {
                stopped: false,
                ..stop_here(&cal, &random.truth, &validation)
            };
        }
    }

    let catalogue = guided(
        subject,
        PromptPolicy::Catalogue,
        rule,
        settings,
        &validation,
        debug,
    );
    let informative = with_informative.then(|| {
        guided(
            subject,
            PromptPolicy::Informative,
            rule,
            settings,
            &validation,
            debug,
        )
    });
    SubjectResult {
        subject,
        today,
        random_rule,
        catalogue,
        informative,
        random_12_mm,
        random_40_mm,
    }
}

/// Each step the session again with the postures asked for so far, the next one by `policy`.
fn guided(
    subject: u64,
    policy: PromptPolicy,
    rule: &StopRule,
    settings: &AnalysisSettings,
    validation: &[StaticPosture],
    debug: bool,
) -> Guided {
    let mut requests: Vec<PostureRequest> = Vec::new();
    let mut keys = Vec::new();
    let mut last_prompt = None;
    let mut at_12_mm = None;
    let mut stop: Option<Stop> = None;
    let stop = loop {
        let s = session(subject, subject, Some(requests.clone()), settings);
        let mut cal = online(&s, settings);
        cal.extend(s.postures.iter().cloned());
        let n = cal.postures().len();
        if n >= 12 && at_12_mm.is_none() {
            at_12_mm = validation_rmse(&cal, validation);
        }
        let done = cal.complete(rule);
        if debug {
            eprintln!(
                "  {subject} {} step {} ({n} postures): predicted {:?} parameter share {:?}: {}",
                policy.name(),
                requests.len(),
                cal.predicted_rmse_mm().map(|v| (v * 10.0).round() / 10.0),
                cal.parameter_rmse_mm().map(|v| (v * 10.0).round() / 10.0),
                done.as_ref().err().map_or("complete", |w| w.as_str())
            );
        }
        // go on past the stop to 12 postures, for the fixed-count comparison only
        if done.is_ok() && stop.is_none() {
            stop = Some(stop_here(&cal, &s.truth, validation));
        }
        if let Some(found) = stop.filter(|_| at_12_mm.is_some()) {
            break found;
        }
        let unstopped = || Stop {
            stopped: false,
            ..stop_here(&cal, &s.truth, validation)
        };
        if requests.len() + 1 >= MAX_POSTURES {
            break stop.unwrap_or_else(unstopped);
        }
        let Some(next) = cal.next_prompt(policy, rule, last_prompt) else {
            break stop.unwrap_or_else(unstopped);
        };
        last_prompt = Some(next.prompt);
        requests.push(PROMPTS[next.prompt].request);
        keys.push(PROMPTS[next.prompt].key);
    };
    Guided {
        stop,
        at_12_mm,
        keys,
    }
}

fn mean_sd(v: &[f64]) -> String {
    if v.is_empty() {
        return "–".to_string();
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let sd = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    format!("{m:.1} ± {sd:.1}")
}

fn cell(s: &Stop) -> String {
    format!(
        "{}{} / {:.0} s / {}",
        s.postures,
        if s.stopped { "" } else { " (not stopped)" },
        s.seconds,
        s.rmse_mm.map_or("–".to_string(), |v| format!("{v:.1} mm"))
    )
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let set = value("--set").unwrap_or_else(|| "fresh".to_string());
    let range: Option<Vec<u64>> =
        value("--subjects").map(|v| match subject_range("--subjects", &v) {
            Ok(r) => r,
            Err(e) => {
                eprintln!("calibration_plan: {e}");
                std::process::exit(2);
            }
        });
    let _ = NO_TRUNK_TERMS.set(args.iter().any(|a| a == "--no-trunk-terms"));
    let set = if range.is_some() {
        format!("subjects {}", value("--subjects").unwrap_or_default())
    } else {
        set
    };
    let subjects: &[u64] = match set.as_str() {
        _ if range.is_some() => range.as_deref().unwrap_or(&[]),
        "tuning" => &TUNING,
        "fresh" => &FRESH,
        "held-out3" => &HELD_OUT3,
        "held-out4" => &HELD_OUT4,
        other => {
            eprintln!(
                "calibration_plan: --set {other}: expected tuning, fresh, held-out3 or held-out4"
            );
            std::process::exit(2);
        }
    };
    let per_subject = args.iter().any(|a| a == "--per-subject");
    let with_informative = args.iter().any(|a| a == "--with-informative");
    let debug = std::env::var_os("PLAN_DEBUG").is_some();
    let mut settings = AnalysisSettings::default();
    // The detector's sway settings instead of their defaults (0: the paper's CoP test alone).
    for (flag, slot) in [
        (
            "--sway-cop-std-max-mm",
            &mut settings.static_posture.sway_cop_std_max_mm,
        ),
        (
            "--cop-drift-max-mm",
            &mut settings.static_posture.cop_drift_max_mm,
        ),
    ] {
        if let Some(v) = value(flag) {
            match v.parse::<f64>() {
                Ok(x) if x >= 0.0 && x.is_finite() => *slot = x,
                _ => {
                    eprintln!("calibration_plan: {flag} {v}: expected a number ≥ 0");
                    std::process::exit(2);
                }
            }
        }
    }
    let rule = StopRule::default();
    println!(
        "set {set} ({} subjects), kinect() errors; stop rule: sd ratio ≤ {}, predicted rmse ≤ {} mm with the parameters' share ≤ {} mm, or that share ≤ {} of it",
        subjects.len(),
        rule.max_sd_ratio,
        rule.max_predicted_rmse_mm,
        rule.max_parameter_rmse_mm,
        rule.max_parameter_fraction
    );
    let mut results = Vec::new();
    for &subject in subjects {
        let r = run_subject(subject, &rule, &settings, debug, with_informative);
        if debug {
            eprintln!("{} done", r.subject);
        }
        if per_subject {
            let opt = |v: Option<f64>| v.map_or("–".into(), |v| format!("{v:.1}"));
            println!(
                "| {} | {} | {} | {} | {} | {} | {} | {} |",
                r.subject,
                cell(&r.today),
                cell(&r.random_rule),
                cell(&r.catalogue.stop),
                r.informative.as_ref().map_or("–".into(), |g| cell(&g.stop)),
                opt(r.random_12_mm),
                opt(r.catalogue.at_12_mm),
                opt(r.random_40_mm),
            );
            println!("    catalogue: {}", r.catalogue.keys.join(", "));
            if let Some(g) = &r.informative {
                println!("    informative: {}", g.keys.join(", "));
            }
        }
        results.push(r);
    }
    let column = |f: &dyn Fn(&SubjectResult) -> Option<Stop>| {
        let stops: Vec<Stop> = results.iter().filter_map(f).collect();
        let postures: Vec<f64> = stops.iter().map(|s| s.postures as f64).collect();
        let seconds: Vec<f64> = stops.iter().map(|s| s.seconds).collect();
        let rmse: Vec<f64> = stops.iter().filter_map(|s| s.rmse_mm).collect();
        let stopped = stops.iter().filter(|s| s.stopped).count();
        let under15 = rmse.iter().filter(|v| **v <= 15.0).count();
        let under12 = rmse.iter().filter(|v| **v <= 12.0).count();
        (
            mean_sd(&postures),
            mean_sd(&seconds),
            mean_sd(&rmse),
            format!("{stopped}/{}", stops.len()),
            format!("{under15}/{} / {under12}/{}", rmse.len(), rmse.len()),
        )
    };
    println!("\n| | postures | seconds | validation rmse mm | stopped | ≤ 15 / ≤ 12 mm |");
    println!("|---|---|---|---|---|---|");
    type Column<'a> = &'a dyn Fn(&SubjectResult) -> Option<Stop>;
    let rows: [(&str, Column); 4] = [
        ("shuffled sequence, old gate at ≥ 20", &|r| Some(r.today)),
        ("shuffled sequence, stop rule", &|r| Some(r.random_rule)),
        ("catalogue order, stop rule (daemon default)", &|r| {
            Some(r.catalogue.stop)
        }),
        ("informative suggestions, stop rule", &|r| {
            r.informative.as_ref().map(|g| g.stop)
        }),
    ];
    for (name, f) in rows {
        if results.iter().all(|r| f(r).is_none()) {
            continue;
        }
        let (p, s, e, st, u) = column(f);
        println!("| {name} | {p} | {s} | {e} | {st} | {u} |");
    }
    let fixed = |f: &dyn Fn(&SubjectResult) -> Option<f64>| {
        let v: Vec<f64> = results.iter().filter_map(f).collect();
        let under = v.iter().filter(|x| **x <= 15.0).count();
        format!("{} ({under}/{} ≤ 15 mm)", mean_sd(&v), v.len())
    };
    println!(
        "\nat 12 postures: shuffled {}; catalogue {}; informative {}; shuffled at 40: {}",
        fixed(&|r| r.random_12_mm),
        fixed(&|r| r.catalogue.at_12_mm),
        fixed(&|r| r.informative.as_ref().and_then(|g| g.at_12_mm)),
        fixed(&|r| r.random_40_mm)
    );
}
