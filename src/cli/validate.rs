//! `sesc validate`: the paper's validation on a recording's static postures.

use std::path::PathBuf;

use sesc::profile::Profile;
use sesc::validate::{validate, ValidationReport};

use super::table::{num, render};
use super::{
    analyse, check_profile_subject, estimators, CliResult, LiteratureChoice, SettingsArgs,
};

#[derive(clap::Args, Debug)]
#[command(
    after_help = "Use a recording that was NOT used for the identification (the paper's \
cross-validation). Several models can be compared at once:\n  \
sesc validate test.jsonl --profile subject.json --model winter --model deleva"
)]
pub struct Args {
    /// The recording (.jsonl or .jsonl.zst).
    #[arg(value_name = "REC")]
    pub recording: PathBuf,
    /// The subject's profile from `sesc identify`.
    #[arg(long, value_name = "PROFILE.json")]
    pub profile: Option<PathBuf>,
    /// Literature models to evaluate too (repeatable).
    #[arg(long, value_enum)]
    pub model: Vec<LiteratureChoice>,
    /// JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Use the profile even when the recording's subject (id or measured segment lengths) is
    /// not the profile's.
    #[arg(long, requires = "profile")]
    pub force: bool,
    #[command(flatten)]
    pub settings: SettingsArgs,
}

pub fn run(args: Args) -> CliResult<()> {
    let settings = args.settings.load()?;
    let profile = args.profile.as_deref().map(Profile::read).transpose()?;
    let a = analyse(&args.recording, &settings)?;
    if let (Some(profile), Some(path)) = (&profile, &args.profile) {
        check_profile_subject(profile, path, &a, args.force)?;
    }
    if a.detection.postures.is_empty() {
        return Err(format!(
            "{}: no static posture found: nothing to validate on",
            a.name
        )
        .into());
    }
    let reports: Vec<(String, ValidationReport)> = estimators(&a, profile.as_ref(), &args.model)?
        .into_iter()
        .map(|e| {
            let r = validate(e.name, &a.detection.postures, |pose| e.centre_of_mass(pose));
            (e.label, r)
        })
        .collect();
    if args.json {
        let v: Vec<&ValidationReport> = reports.iter().map(|(_, r)| r).collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!(
        "validation on {}: {} static postures, CoM ground projection against the measured CoP\n",
        a.name,
        a.detection.postures.len()
    );
    let rows: Vec<Vec<String>> = reports
        .iter()
        .map(|(label, r)| {
            vec![
                label.clone(),
                r.postures.to_string(),
                format!("{:.1}", r.rmse_mm),
                format!("{:.1}", r.ap_rmse_mm),
                format!("{:.1}", r.ml_rmse_mm),
                num(r.r2_ap, 2),
                num(r.r2_ml, 2),
            ]
        })
        .collect();
    print!(
        "{}",
        render(
            &[
                "model",
                "postures",
                "rmse (mm)",
                "AP (mm)",
                "ML (mm)",
                "R² AP",
                "R² ML"
            ],
            &rows
        )
    );
    Ok(())
}
