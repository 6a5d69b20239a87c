//! The prior's weight variants on tuning subjects (docs/accuracy.md, "The prior's weight"):
//! each variant fitted on the same simulated sessions (Kinect-like joints), validation rmse
//! vs CoP at 12 / 20 / 40 postures, mean ± sd over the subjects every variant identified. On
//! stderr, `Z subject` lines: per parameter the LS + offset estimate from 40 postures minus
//! the prior's mean, its LS std and the prior's sd, m. For tuning seeds only, not evidence.
//!
//! ```text
//! cargo run --release --example prior_tune -- A..B
//! ```

use nalgebra::{DMatrix, DVector};
use sesc::accuracy::Sessions;
use sesc::body::{ModelKind, SescModel};
use sesc::identify::{
    configuration_matrix, identify_with, literature_prior, EstimationOptions,
    IdentificationSettings, ParameterPrior, PriorSpread,
};
use sesc::model::Table;
use sesc::posture::StaticPosture;
use sesc::profile::Estimator;
use sesc::settings::AnalysisSettings;
use sesc::simulate::NoiseConfig;
use sesc::validate::validate;

fn rmse(model: &SescModel, x: &[f64], v: &[StaticPosture]) -> f64 {
    validate("s", v, |p| model.centre_of_mass(p, x)).rmse_mm
}

/// log evidence of y ~ N(Dμ, σ² W⁻¹ + D P Dᵀ).
fn log_evidence(
    d: &DMatrix<f64>,
    y: &DVector<f64>,
    w: &[f64],
    prior: &ParameterPrior,
    tau: f64,
    sigma: f64,
) -> Option<f64> {
    let n = d.nrows();
    let p = DMatrix::from_diagonal(&DVector::from_iterator(
        prior.sd_m.len(),
        prior.sd_m.iter().map(|s| (tau * s).powi(2)),
    ));
    let mut s = d * p * d.transpose();
    for i in 0..n {
        s[(i, i)] += sigma * sigma / w.get(i / 2).copied().unwrap_or(1.0).max(1e-6);
    }
    let r = y - d * DVector::from_vec(prior.mean_m.clone());
    let ch = s.cholesky()?;
    let q = r.dot(&ch.solve(&r));
    let logdet = 2.0 * ch.l().diagonal().iter().map(|v| v.ln()).sum::<f64>();
    Some(-0.5 * (q + logdet))
}

fn scaled(p: &ParameterPrior, tau: f64) -> ParameterPrior {
    ParameterPrior {
        mean_m: p.mean_m.clone(),
        sd_m: p.sd_m.iter().map(|s| s * tau).collect(),
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (a, b) = args[0].split_once("..").unwrap();
    let (a, b): (u64, u64) = (a.parse().unwrap(), b.parse().unwrap());
    let settings = AnalysisSettings::default();
    let model = SescModel::new(ModelKind::Reduced, true);
    let names = [
        "ls+off", "hub+off", "map+off", "default", "tau1.5", "tau2", "tau3", "EB", "EBsig", "t3",
        "t1", "V2", "V2t3", "tau2t3", "tau2.5",
    ];
    let mut all: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); names.len()]; 3];
    println!("subject n | {}", names.join(" | "));
    for subject in a..=b {
        let s = match Sessions::simulated(subject, &NoiseConfig::kinect(), 40, &settings, 10.0) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("{subject}: {e}");
                continue;
            }
        };
        let Ok(winter) = Estimator::literature(Table::Winter, &s.body, s.height_m) else {
            continue;
        };
        let lit: [f64; 11] = winter.parameters_m.clone().try_into().unwrap();
        let prior = literature_prior(&lit, &model, &PriorSpread::default());
        let val = &s.validation.default;
        for (ci, n) in [12usize, 20, 40].into_iter().enumerate() {
            let cal = &s.calibration.default[..n.min(s.calibration.default.len())];
            let fit = |p: Option<ParameterPrior>, h: Option<f64>| {
                identify_with(
                    cal,
                    model,
                    &IdentificationSettings::default(),
                    s.height_m,
                    &EstimationOptions {
                        prior: p,
                        huber_k: h,
                    },
                )
                .ok()
            };
            let mut row = Vec::new();
            let ls = fit(None, None);
            if n == 40 {
                if let Some(f) = &ls {
                    let z: Vec<String> = f
                        .report
                        .parameters
                        .iter()
                        .zip(prior.mean_m.iter().zip(&prior.sd_m))
                        .map(|(p, (m, sd))| {
                            format!("{:.4} {:.4} {:.4}", p.value_m - m, p.std_m, sd)
                        })
                        .collect();
                    eprintln!("Z {subject} {}", z.join(" "));
                }
            }
            row.push(ls.as_ref().map(|f| rmse(&model, &f.parameters_m, val)));
            let f = fit(None, Some(2.0));
            row.push(f.as_ref().map(|f| rmse(&model, &f.parameters_m, val)));
            let f = fit(Some(prior.clone()), None);
            row.push(f.as_ref().map(|f| rmse(&model, &f.parameters_m, val)));
            let def = fit(Some(prior.clone()), Some(2.0));
            row.push(def.as_ref().map(|f| rmse(&model, &f.parameters_m, val)));
            for tau in [1.5, 2.0, 3.0] {
                let f = fit(Some(scaled(&prior, tau)), Some(2.0));
                row.push(f.as_ref().map(|f| rmse(&model, &f.parameters_m, val)));
            }
            // EB: τ by evidence at the default fit's σ and weights
            let (d, y) = configuration_matrix(cal, &model);
            let mut eb = None;
            let mut ebs = None;
            if let Some(df) = &def {
                let w = &df.report.estimation.posture_weights;
                let sigma = df.report.estimation.prior_row_sigma_m.unwrap();
                let taus: Vec<f64> = (0..=16).map(|k| 1.25f64.powi(k - 4)).collect();
                let best = taus
                    .iter()
                    .filter_map(|&t| log_evidence(&d, &y, w, &prior, t, sigma).map(|l| (t, l)))
                    .max_by(|a, b| a.1.total_cmp(&b.1));
                let mut best2: Option<(f64, f64, f64)> = None;
                for &t in &taus {
                    for k in -6..=6 {
                        let sg = sigma * 1.1f64.powi(k);
                        if let Some(l) = log_evidence(&d, &y, w, &prior, t, sg) {
                            if best2.is_none_or(|b| l > b.2) {
                                best2 = Some((t, sg, l));
                            }
                        }
                    }
                }
                if let Some((t, _)) = best {
                    let f = fit(Some(scaled(&prior, t)), Some(2.0));
                    eb = f.map(|f| (rmse(&model, &f.parameters_m, val), t));
                }
                if let Some((t, _, _)) = best2 {
                    let f = fit(Some(scaled(&prior, t)), Some(2.0));
                    ebs = f.map(|f| (rmse(&model, &f.parameters_m, val), t));
                }
            }
            row.push(eb.map(|e| e.0));
            row.push(ebs.map(|e| e.0));
            // Student-t prior by reweighting the prior rows
            for nu in [3.0, 1.0] {
                let mut p = prior.clone();
                let mut out = None;
                for _ in 0..30 {
                    let Some(f) = fit(Some(p.clone()), Some(2.0)) else {
                        break;
                    };
                    let z: Vec<f64> = f
                        .parameters_m
                        .iter()
                        .zip(prior.mean_m.iter().zip(&prior.sd_m))
                        .map(|(x, (m, s))| (x - m) / s)
                        .collect();
                    let sd: Vec<f64> = prior
                        .sd_m
                        .iter()
                        .zip(&z)
                        .map(|(s, z)| s / ((nu + 1.0) / (nu + z * z)).sqrt())
                        .collect();
                    out = Some(rmse(&model, &f.parameters_m, val));
                    p.sd_m = sd;
                }
                row.push(out);
            }
            let v2 = [1.0, 1.87, 2.19, 1.0, 1.71, 1.10, 2.44, 1.0, 1.35];
            let per = |f: &[f64]| ParameterPrior {
                mean_m: prior.mean_m.clone(),
                sd_m: prior.sd_m.iter().zip(f).map(|(s, k)| s * k).collect(),
            };
            let tfit = |base: ParameterPrior, nu: f64| {
                let mut p = base.clone();
                let mut out = None;
                for _ in 0..30 {
                    let Some(f) = fit(Some(p.clone()), Some(2.0)) else {
                        break;
                    };
                    p.sd_m = f
                        .parameters_m
                        .iter()
                        .zip(base.mean_m.iter().zip(&base.sd_m))
                        .map(|(x, (m, s))| {
                            let z = (x - m) / s;
                            s / ((nu + 1.0) / (nu + z * z)).sqrt()
                        })
                        .collect();
                    out = Some(rmse(&model, &f.parameters_m, val));
                }
                out
            };
            let f = fit(Some(per(&v2)), Some(2.0));
            row.push(f.as_ref().map(|f| rmse(&model, &f.parameters_m, val)));
            row.push(tfit(per(&v2), 3.0));
            row.push(tfit(scaled(&prior, 2.0), 3.0));
            let f = fit(Some(scaled(&prior, 2.5)), Some(2.0));
            row.push(f.as_ref().map(|f| rmse(&model, &f.parameters_m, val)));
            let cells: Vec<String> = row
                .iter()
                .map(|v| v.map_or("fail".into(), |v| format!("{v:.1}")))
                .collect();
            println!(
                "{subject} {n} | {} | EB τ {:.2} EBσ τ {:.2}",
                cells.join(" | "),
                eb.map_or(f64::NAN, |e| e.1),
                ebs.map_or(f64::NAN, |e| e.1)
            );
            if row.iter().all(|v| v.is_some()) {
                for (k, v) in row.iter().enumerate() {
                    all[ci][k].push(v.unwrap());
                }
            }
        }
    }
    for (ci, n) in [12, 20, 40].into_iter().enumerate() {
        let cells: Vec<String> = all[ci]
            .iter()
            .map(|v| {
                let (m, sd) = sesc::accuracy::mean_sd(v);
                format!("{m:.2}±{sd:.1}")
            })
            .collect();
        println!("mean {n} ({}) | {}", all[ci][0].len(), cells.join(" | "));
    }
}
