//! Shared by the `store_*` tests: real profiles to store.

#![allow(dead_code)]

use std::time::{Duration, UNIX_EPOCH};

use sesc::body::{ModelKind, SescModel};
use sesc::identify::{ParameterReport, PostureUsed, QualityReport};
use sesc::profile::{NamedParameter, Profile, ProfileSubject, PROFILE_FORMAT, PROFILE_VERSION};
use sesc::settings::AnalysisSettings;

/// A complete, valid profile whose numbers all depend on `seed`.
pub fn profile(seed: u64, kind: ModelKind, board_offset: bool) -> Profile {
    profile_of(seed, SescModel::new(kind, board_offset))
}

/// [`profile`] of any model (the trunk terms too).
pub fn profile_of(seed: u64, model: SescModel) -> Profile {
    let s = seed as f64;
    let values: Vec<f64> = (0..model.parameter_count())
        .map(|i| 0.01 * (i as f64 + 1.0) + s * 1e-4 + 1.0 / 3.0 * 1e-3)
        .collect();
    let n_postures = 12 + (seed % 5) as usize;
    let infos = model.parameters();
    Profile {
        format: PROFILE_FORMAT.to_string(),
        version: PROFILE_VERSION,
        created_at: humantime::format_rfc3339_seconds(
            UNIX_EPOCH + Duration::from_secs(1_700_000_000 + seed),
        )
        .to_string(),
        software: "sesc test".to_string(),
        subject: ProfileSubject {
            id: Some(format!("subject-{seed}")),
            height_m: Some(1.60 + s * 0.001),
            mass_kg: Some(60.0 + s * 0.1),
            sex: Some(if seed.is_multiple_of(2) { "f" } else { "m" }.to_string()),
        },
        model,
        parameters: infos
            .iter()
            .zip(&values)
            .map(|(info, v)| NamedParameter {
                name: info.name.to_string(),
                value_m: *v,
            })
            .collect(),
        report: QualityReport {
            model,
            postures: (0..n_postures)
                .map(|i| PostureUsed {
                    index: i,
                    t_start: i as f64 * 10.0,
                    t_end: i as f64 * 10.0 + 3.0,
                    mean_cop_mm: [s + i as f64, -(i as f64) * 0.7],
                    mean_load_kg: 61.5,
                    residual_mm: [0.1 * i as f64, -0.2],
                })
                .collect(),
            rows: 2 * n_postures,
            condition_number: 10.0 + s * 0.37,
            rank: values.len(),
            degrees_of_freedom: 2 * n_postures - values.len(),
            sigma_rho_sq_m2: 1.2e-5,
            estimation: Default::default(),
            residual_rmse_mm: 3.5 + s * 0.011,
            parameters: infos
                .iter()
                .zip(&values)
                .map(|(info, v)| ParameterReport {
                    name: info.name.to_string(),
                    segment: info.segment.to_string(),
                    value_m: *v,
                    value_per_height: Some(v / 1.7),
                    std_m: 0.001,
                    relative_std_percent: Some(0.1 / v),
                    kappa: Some(2.0),
                    t: Some(v / 0.001),
                    p: 1e-6,
                    poorly_identified: false,
                    not_significant: false,
                    prior_sd_m: None,
                    sd_ratio_to_prior: None,
                    prior_dominated: false,
                })
                .collect(),
        },
        settings: AnalysisSettings::default(),
        recordings: vec![format!("calibration-{seed}.jsonl.zst")],
        body: None,
    }
}
