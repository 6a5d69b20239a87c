//! Why some subjects sit at 20–30 mm with Kinect-like joints (issue 13; docs/accuracy.md, "The
//! outliers"): a diagnosis on tuning subjects, not evidence.
//!
//! ```text
//! cargo run --release --example outlier_diag -- ablate A..B[,C..D]     # sources off one at a time
//! cargo run --release --example outlier_diag -- sessions A..B          # per subject or per session?
//! cargo run --release --example outlier_diag -- postures SUBJECT       # the validation errors posture by posture
//! cargo run --release --example outlier_diag -- extended A..B 0.02 0.03 # the trunk terms' prior sd
//! ```
//!
//! - `ablate`: the default estimator (MAP + Huber + offset) at 12 / 20 / 40 postures, total vs
//!   CoP (mm), with `NoiseConfig::kinect()` and with each of its sources switched off, then
//!   with only each joint source on;
//! - `sessions`: at 40 postures, the usual direction (fit on calibration, validate on
//!   validation), the swapped one, each session's own in-sample and leave-one-out rms, a fit
//!   on both sessions' postures (its residual rms on each), and the validation error's mean
//!   (a constant a board offset would take) and the rms about it;
//! - `postures`: each validation posture's label and ML / AP error (mm) of the usual fit;
//! - `extended A..B SD...`: the default against the default + trunk terms
//!   (the model's `trunk_terms`) at each prior sd given (m), 12 / 20 / 40 postures;
//!   `OUTLIER_EXACT=1` for exact joints.

use sesc::accuracy::{score, Sessions, METHODS};
use sesc::body::{ModelKind, SescModel};
use sesc::identify::{
    identify_with, literature_prior, EstimationOptions, Identification, IdentificationSettings,
    PriorSpread,
};
use sesc::model::Table;
use sesc::posture::StaticPosture;
use sesc::profile::Estimator;
use sesc::settings::AnalysisSettings;
use sesc::simulate::{simulate, NoiseConfig, SimulationConfig, Truth};
use sesc::validate::validate;

const DEFAULT: usize = 6;

fn subjects(v: &str) -> Vec<u64> {
    let mut out = Vec::new();
    for part in v.split(',') {
        match part.split_once("..") {
            Some((a, b)) => {
                let (a, b): (u64, u64) = (a.parse().expect("A"), b.parse().expect("B"));
                out.extend(a..=b);
            }
            None => out.push(part.parse().expect("subject")),
        }
    }
    out
}

/// The sessions of the harness (seed = subject, subject + 100 000) with `noise`, and both
/// truths.
fn sessions(subject: u64, noise: &NoiseConfig) -> Option<(Sessions, Truth, Truth)> {
    let settings = AnalysisSettings::default();
    let config = |seed: u64| {
        let mut c = SimulationConfig::new(seed);
        c.subject_seed = subject;
        c.postures = 40;
        c.noise = noise.clone();
        c
    };
    let (cc, vc) = (config(subject), config(subject + 100_000));
    let (cal, val) = (simulate(&cc).ok()?, simulate(&vc).ok()?);
    let s = Sessions::of((&cc, &cal), (&vc, &val), &settings, 10.0).ok()?;
    Some((s, cal.truth, val.truth))
}

fn variants() -> Vec<(&'static str, NoiseConfig)> {
    let k = NoiseConfig::kinect();
    let mut v = vec![("kinect", k.clone())];
    macro_rules! off {
        ($name:literal, $field:ident) => {{
            let mut c = k.clone();
            c.$field = None;
            v.push(($name, c));
        }};
    }
    off!("-segment(1)", segment_bias);
    off!("-surface(2)", surface_bias);
    off!("-posture(3)", posture_error);
    off!("-frame(4)", frame_noise);
    off!("-dropouts", dropouts);
    off!("-board_tare", board_offset);
    off!("-board_noise", board_noise);
    off!("-accel", accel_noise);
    off!("-sway", sway);
    off!("-hip(6)", hip_bias);
    off!("-depth(7)", depth_bias);
    off!("-settling(8)", settling);
    // the joints' systematic sources only (board, sway, frame noise and settling kept)
    let mut j = k.clone();
    j.segment_bias = None;
    j.surface_bias = None;
    j.posture_error = None;
    j.hip_bias = None;
    j.depth_bias = None;
    v.push(("-all joint systematics", j.clone()));
    macro_rules! only {
        ($name:literal, $field:ident) => {{
            let mut c = j.clone();
            c.$field = k.$field.clone();
            v.push(($name, c));
        }};
    }
    only!("only segment(1)", segment_bias);
    only!("only surface(2)", surface_bias);
    only!("only posture(3)", posture_error);
    only!("only hip(6)", hip_bias);
    only!("only depth(7)", depth_bias);
    v
}

fn ablate(list: &[u64]) {
    let vs = variants();
    let mut sums = vec![[0.0f64; 3]; vs.len()];
    let mut n = vec![0usize; vs.len()];
    println!("variant | subject: default at 12 / 20 / 40 (mm, vs CoP) ...");
    for (vi, (name, noise)) in vs.iter().enumerate() {
        let mut cells = Vec::new();
        for &subject in list {
            let Some((s, _, _)) = sessions(subject, noise) else {
                cells.push(format!("{subject}: fail"));
                continue;
            };
            let sc: Vec<Option<f64>> = [12, 20, 40]
                .iter()
                .map(|&c| score(&METHODS[DEFAULT], &s, c).map(|x| x.total_mm))
                .collect();
            if let [Some(a), Some(b), Some(c)] = sc[..] {
                sums[vi][0] += a;
                sums[vi][1] += b;
                sums[vi][2] += c;
                n[vi] += 1;
                cells.push(format!("{subject}: {a:.1}/{b:.1}/{c:.1}"));
            } else {
                cells.push(format!("{subject}: fail"));
            }
        }
        let k = n[vi].max(1) as f64;
        println!(
            "{name} | mean({}) {:.1}/{:.1}/{:.1} | {}",
            n[vi],
            sums[vi][0] / k,
            sums[vi][1] / k,
            sums[vi][2] / k,
            cells.join(" | ")
        );
    }
}

fn fit(s: &Sessions, postures: &[StaticPosture], model: SescModel) -> Option<Identification> {
    let winter = Estimator::literature(Table::Winter, &s.body, s.height_m).ok()?;
    let lit: [f64; 11] = winter.parameters_m.clone().try_into().ok()?;
    let options = EstimationOptions {
        prior: Some(literature_prior(&lit, &model, &PriorSpread::population())),
        huber_k: Some(2.0),
    };
    identify_with(
        postures,
        model,
        &IdentificationSettings::default(),
        s.height_m,
        &options,
    )
    .ok()
}

/// rms, mean ML, mean AP, rms about the mean (mm).
fn errors(model: &SescModel, x: &[f64], v: &[StaticPosture]) -> [f64; 4] {
    let r = validate("s", v, |p| model.centre_of_mass(p, x));
    let n = r.per_posture.len().max(1) as f64;
    let m = [0, 1].map(|a| r.per_posture.iter().map(|e| e.error_mm[a]).sum::<f64>() / n);
    let about = (r
        .per_posture
        .iter()
        .map(|e| (e.error_mm[0] - m[0]).powi(2) + (e.error_mm[1] - m[1]).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    [r.rmse_mm, m[0], m[1], about]
}

fn sessions_mode(list: &[u64]) {
    let model = SescModel::new(ModelKind::Reduced, true);
    println!(
        "subject | found cal/val | cal->val rms (mean ML, AP; about) | val->cal rms | own in-sample cal / val | LOO cal / val | both: rms on cal / val | ox oy cal / val / both (mm)"
    );
    for &subject in list {
        let Some((s, _, _)) = sessions(subject, &NoiseConfig::kinect()) else {
            println!("{subject} | fail");
            continue;
        };
        let (c, v) = (&s.calibration.default, &s.validation.default);
        let (Some(fc), Some(fv)) = (fit(&s, c, model), fit(&s, v, model)) else {
            println!("{subject} | fit failed");
            continue;
        };
        let both: Vec<StaticPosture> = c.iter().chain(v.iter()).cloned().collect();
        let Some(fb) = fit(&s, &both, model) else {
            println!("{subject} | joint fit failed");
            continue;
        };
        let cv = errors(&model, &fc.parameters_m, v);
        let vc = errors(&model, &fv.parameters_m, c);
        let cc = errors(&model, &fc.parameters_m, c);
        let vv = errors(&model, &fv.parameters_m, v);
        let bc = errors(&model, &fb.parameters_m, c);
        let bv = errors(&model, &fb.parameters_m, v);
        let loo = |f: &Identification| {
            f.report
                .estimation
                .leave_one_out_rmse_mm
                .unwrap_or(f64::NAN)
        };
        let off = |f: &Identification| {
            let p = &f.parameters_m;
            format!(
                "{:.0},{:.0}",
                p[p.len() - 2] * 1000.0,
                p[p.len() - 1] * 1000.0
            )
        };
        println!(
            "{subject} | {}/{} | {:.1} ({:+.1}, {:+.1}; {:.1}) | {:.1} ({:+.1}, {:+.1}; {:.1}) | {:.1} / {:.1} | {:.1} / {:.1} | {:.1} / {:.1} | {} / {} / {}",
            c.len(),
            v.len(),
            cv[0],
            cv[1],
            cv[2],
            cv[3],
            vc[0],
            vc[1],
            vc[2],
            vc[3],
            cc[0],
            vv[0],
            loo(&fc),
            loo(&fv),
            bc[0],
            bv[0],
            off(&fc),
            off(&fv),
            off(&fb)
        );
        let names: Vec<String> = fc
            .report
            .parameters
            .iter()
            .zip(&fv.parameters_m)
            .zip(&fb.parameters_m)
            .map(|((p, v), b)| {
                format!(
                    "{} {:.0}/{:.0}/{:.0}",
                    p.name,
                    p.value_m * 1000.0,
                    v * 1000.0,
                    b * 1000.0
                )
            })
            .collect();
        println!("  params cal/val/both mm: {}", names.join(", "));
        for c in [12, 40] {
            if let Some(sc) = score(&METHODS[DEFAULT], &s, c) {
                println!(
                    "  default at {c}: {:.1} mm, measured/predicted {:.2}, in the 90 % range {:?}, flagged {}",
                    sc.total_mm,
                    sc.ratio.unwrap_or(f64::NAN),
                    sc.in_range,
                    sc.flagged
                );
            }
        }
    }
}

fn label(t: &Truth, p: &StaticPosture) -> String {
    let mid = 0.5 * (p.t_start + p.t_end);
    t.postures
        .iter()
        .find(|h| h.t_start - 0.5 <= mid && mid <= h.t_end + 0.5)
        .map_or("final standing".into(), |h| {
            format!("{} {}", h.index, h.label)
        })
}

fn postures_mode(subject: u64) {
    let model = SescModel::new(ModelKind::Reduced, true);
    let Some((s, ct, vt)) = sessions(subject, &NoiseConfig::kinect()) else {
        println!("{subject}: fail");
        return;
    };
    let Some(fc) = fit(&s, &s.calibration.default, model) else {
        println!("{subject}: fit failed");
        return;
    };
    for (name, truth, ps) in [
        ("calibration (in-sample)", &ct, &s.calibration.default),
        ("validation", &vt, &s.validation.default),
    ] {
        println!("{name}:");
        let r = validate("s", ps, |p| model.centre_of_mass(p, &fc.parameters_m));
        for (p, e) in ps.iter().zip(&r.per_posture) {
            println!(
                "  {:>6.1} s {:+7.1} {:+7.1}  {}",
                p.t_start,
                e.error_mm[0],
                e.error_mm[1],
                label(truth, p)
            );
        }
        println!(
            "  rms {:.1} ML {:.1} AP {:.1}",
            r.rmse_mm, r.ml_rmse_mm, r.ap_rmse_mm
        );
    }
}

/// The default against the default + trunk terms (the model's `trunk_terms`, fitted as
/// `sesc identify` does) at each prior sd in `taus` (m), at 12 / 20 / 40 postures (mm vs CoP);
/// `OUTLIER_EXACT=1`: exact joints.
fn extended(list: &[u64], taus: &[f64]) {
    let model = SescModel::new(ModelKind::Reduced, true);
    let mut sums = vec![[0.0f64; 3]; 1 + taus.len()];
    let mut n = 0usize;
    println!("subject | default 12/20/40 | default + trunk terms, sd {taus:?}: 12/20/40");
    for &subject in list {
        let noise = if std::env::var_os("OUTLIER_EXACT").is_some() {
            sesc::accuracy::chain::depth_chain_noise()
        } else {
            NoiseConfig::kinect()
        };
        let Some((s, _, _)) = sessions(subject, &noise) else {
            continue;
        };
        let Ok(winter) = Estimator::literature(Table::Winter, &s.body, s.height_m) else {
            continue;
        };
        let lit: [f64; 11] = winter.parameters_m.clone().try_into().expect("11");
        let v = &s.validation.default;
        let mut row = vec![[f64::NAN; 3]; 1 + taus.len()];
        for (ci, c) in [12usize, 20, 40].into_iter().enumerate() {
            let cal = &s.calibration.default[..c.min(s.calibration.default.len())];
            row[0][ci] = score(&METHODS[DEFAULT], &s, c).map_or(f64::NAN, |x| x.total_mm);
            for (ti, &t) in taus.iter().enumerate() {
                let with = model.with_trunk_terms(true);
                let spread = PriorSpread {
                    trunk_term_sd_m: t,
                    ..PriorSpread::population()
                };
                let options = EstimationOptions {
                    prior: Some(literature_prior(&lit, &with, &spread)),
                    huber_k: Some(2.0),
                };
                row[1 + ti][ci] = identify_with(
                    cal,
                    with,
                    &IdentificationSettings::default(),
                    s.height_m,
                    &options,
                )
                .map_or(f64::NAN, |id| {
                    validate("t", v, |p| with.centre_of_mass(p, &id.parameters_m)).rmse_mm
                });
            }
        }
        if row.iter().flatten().all(|x| x.is_finite()) {
            n += 1;
            for (acc, r) in sums.iter_mut().zip(&row) {
                for ci in 0..3 {
                    acc[ci] += r[ci];
                }
            }
        }
        let cells: Vec<String> = row
            .iter()
            .map(|r| format!("{:.1}/{:.1}/{:.1}", r[0], r[1], r[2]))
            .collect();
        println!("{subject} | {}", cells.join(" | "));
    }
    let k = n.max(1) as f64;
    let cells: Vec<String> = sums
        .iter()
        .map(|s| format!("{:.2}/{:.2}/{:.2}", s[0] / k, s[1] / k, s[2] / k))
        .collect();
    println!("mean ({n}) | {}", cells.join(" | "));
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match (args.first().map(String::as_str), args.get(1)) {
        (Some("ablate"), Some(v)) => ablate(&subjects(v)),
        (Some("sessions"), Some(v)) => sessions_mode(&subjects(v)),
        (Some("postures"), Some(v)) => postures_mode(v.parse().expect("subject")),
        (Some("extended"), Some(v)) => {
            let taus: Vec<f64> = args[2..].iter().map(|t| t.parse().expect("tau")).collect();
            extended(&subjects(v), &taus)
        }
        _ => {
            eprintln!("usage: outlier_diag ablate|sessions LIST | postures SUBJECT");
            std::process::exit(2);
        }
    }
}
