//! `sesc assessments SUBJECT`: the subject's guided assessments from the daemon's store
//! (read-only, safe while it runs), or with `--measure NAME` that measure over time.

use std::path::PathBuf;

use serde_json::{json, Value};
use sesc::store::{AssessmentRecord, Store};

use super::{table, CliResult};

#[derive(clap::Args, Debug)]
#[command(after_help = "Measure names are those the assessment stored, e.g. \
romberg.firm.cop.mean_velocity_ML_AND_AP, eo_firm.cop.rms_AP, lean_forward.excursion_mm, \
los.area_mm2, right_share_pct (docs/assessments.md). With --json: the assessments as an array \
(id, subject_id, started_at, ended_at, kind, conditions, measures, recording, t_from_s, t_to_s); \
with --measure, {\"subject\", \"measure\", \"unit\", \"points\": [{\"assessment_id\", \"started_at\", \
\"value\"}]}.")]
pub struct Args {
    /// The subject's id.
    pub subject: String,
    /// One measure over time (the trend) instead of the list.
    #[arg(long, value_name = "NAME")]
    pub measure: Option<String>,
    /// Only assessments of this kind (quiet_standing, mctsib, limits_of_stability,
    /// weight_bearing).
    #[arg(long)]
    pub kind: Option<String>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// The daemon's configuration file: its daemon.state_dir holds the store.
    #[arg(long, value_name = "PATH")]
    pub config: Option<PathBuf>,
    /// The state directory (overrides --config; default /var/lib/sescd).
    #[arg(long, value_name = "DIR")]
    pub state_dir: Option<PathBuf>,
}

/// The measures the list shows for each kind.
fn key_measures(kind: &str) -> &'static [&'static str] {
    match kind {
        "quiet_standing" => &[
            "eo_firm.cop.mean_velocity_ML_AND_AP",
            "ec_firm.cop.mean_velocity_ML_AND_AP",
            "romberg.firm.cop.mean_velocity_ML_AND_AP",
        ],
        "mctsib" => &[
            "romberg.firm.cop.mean_velocity_ML_AND_AP",
            "romberg.foam.cop.mean_velocity_ML_AND_AP",
            "ec_foam.cop.mean_velocity_ML_AND_AP",
        ],
        "limits_of_stability" => &[
            "los.area_mm2",
            "los.mean_excursion_pct_support",
            "los.mean_directional_control_pct",
        ],
        "weight_bearing" => &["right_share_pct", "share_sd_pct"],
        _ => &[],
    }
}

fn summary(a: &AssessmentRecord) -> String {
    let values = &a.assessment.measures["values"];
    key_measures(&a.assessment.kind)
        .iter()
        .filter_map(|name| {
            let m = values.get(*name)?;
            Some(format!(
                "{name} = {:.3} {}",
                m["value"].as_f64()?,
                m["unit"].as_str().unwrap_or("")
            ))
        })
        .collect::<Vec<_>>()
        .join("; ")
}

pub fn run(args: Args) -> CliResult<()> {
    let config = super::daemon_config(args.config.as_deref(), args.state_dir.as_deref())?;
    let path = config.store_path();
    let store = Store::open_read_only(&path)?;
    if store.subject(&args.subject)?.is_none() {
        return Err(format!(
            "subject {:?} is not in the store {}",
            args.subject,
            path.display()
        )
        .into());
    }
    if let Some(kind) = &args.kind {
        if sesc::assessment::Kind::from_name(kind).is_none() {
            return Err(format!(
                "--kind {kind:?}: kinds are quiet_standing, mctsib, limits_of_stability, \
                 weight_bearing"
            )
            .into());
        }
    }
    if let Some(measure) = &args.measure {
        let mut points = store.measure_trend(&args.subject, measure)?;
        if let Some(kind) = &args.kind {
            let ids: Vec<i64> = store
                .assessments(&args.subject, Some(kind))?
                .iter()
                .map(|a| a.id)
                .collect();
            points.retain(|p| ids.contains(&p.0));
        }
        if points.is_empty() {
            return Err(format!(
                "no assessment of {} has a measure {measure:?} (see `sesc assessments {} --json` \
                 for the names)",
                args.subject, args.subject
            )
            .into());
        }
        let unit = points[0].3.clone();
        if args.json {
            let pts: Vec<Value> = points
                .iter()
                .map(|(id, at, v, _)| json!({"assessment_id": id, "started_at": at, "value": v}))
                .collect();
            let out =
                json!({"subject": args.subject, "measure": measure, "unit": unit, "points": pts});
            println!("{}", serde_json::to_string_pretty(&out)?);
        } else {
            let rows: Vec<Vec<String>> = points
                .iter()
                .map(|(id, at, v, _)| vec![id.to_string(), at.clone(), format!("{v:.4}")])
                .collect();
            println!("{measure} ({unit}) of {}", args.subject);
            print!(
                "{}",
                table::render(&["assessment", "started at", "value"], &rows)
            );
        }
        return Ok(());
    }
    let list = store.assessments(&args.subject, args.kind.as_deref())?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&list)?);
        return Ok(());
    }
    if list.is_empty() {
        println!("no assessments of {} yet", args.subject);
        return Ok(());
    }
    let rows: Vec<Vec<String>> = list
        .iter()
        .map(|a| {
            vec![
                a.id.to_string(),
                a.assessment.started_at.clone(),
                a.assessment.kind.clone(),
                summary(a),
            ]
        })
        .collect();
    print!(
        "{}",
        table::render(&["id", "started at", "kind", "key measures"], &rows)
    );
    Ok(())
}
