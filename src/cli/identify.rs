//! `sesc identify`: static postures from calibration recordings → the subject's SESC profile.

use std::path::PathBuf;

use sesc::body::{is_trunk_term, trunk_terms_summary, ModelKind, SescModel};
use sesc::identify::{
    identify_with, weak_parameters, EstimationMethod, FrameScatter, QualityReport,
};
use sesc::literature::SkeletonSeries;
use sesc::profile::{estimation_options, Profile, ProfileSubject};
use sesc::recording::Subject;

use super::table::{num, render};
use super::{analyse, CliResult, SettingsArgs};

#[derive(clap::Args, Debug)]
#[command(
    after_help = "The subject holds ~40 different still postures on the board, a few seconds \
each (arms, trunk lean and twist, squats, one-leg stance). Every posture found is listed; \
with the default estimator (map-robust) a parameter is flagged when its std is above 70 % of its \
prior's (the postures taught little: move that segment more) or, where its value is not near 0, \
its relative std above 30 %; with --estimator paper, κ>10 poorly identified, p>0.01 not \
significant. Each is named below the table with the postures that would help.\n\n\
Exit status: 0 identified (weak parameters only warned about), 2 an error (nothing identified), \
3 with --strict: identified but a parameter fails the quality limits (no profile written)."
)]
pub struct Args {
    /// Calibration recordings (.jsonl or .jsonl.zst) of one subject.
    #[arg(required = true, value_name = "CALIB")]
    pub recordings: Vec<PathBuf>,
    /// Where to write the profile (JSON).
    #[arg(short, long, value_name = "PROFILE.json")]
    pub output: PathBuf,
    /// The SESC parametrisation: reduced (7 parameters, left/right symmetric) or per-side (11).
    #[arg(long, value_enum, default_value = "reduced")]
    pub model: ModelChoice,
    /// How the parameters are estimated: `map-robust` (the default; smaller CoM errors on
    /// held-out simulated subjects, docs/accuracy.md): the board offset and the 12
    /// trunk-orientation terms identified too, a prior towards the Winter SESC of the subject's
    /// measured segments, Huber weights on the postures; its flags compare each parameter's
    /// posterior std with its prior's. `paper`: the paper's plain least squares with its κ and
    /// p flags.
    #[arg(long, value_enum, default_value = "map-robust")]
    pub estimator: EstimatorChoice,
    /// With `--estimator paper`: also identify a constant offset of the CoM's ground projection
    /// (absorbs camera-pose errors). `map-robust` always identifies it.
    #[arg(long)]
    pub board_offset: bool,
    /// With `map-robust`: leave out the trunk-orientation terms (the CoM's error that follows
    /// the trunk's orientation, a tracker's trunk joints'; docs/spec/sesc-model.md). They are
    /// on by default; `paper` never has them (only the prior can hold them).
    #[arg(long)]
    pub no_trunk_terms: bool,
    /// Print the quality report as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Exit with status 3, and write no profile, when any parameter fails the quality limits
    /// (map-robust: std above identification.prior_max_sd_ratio of the prior's, or relative std
    /// above identification.prior_max_relative_std_percent; paper: κ above
    /// identification.kappa_flag or p above identification.p_value_flag).
    #[arg(long)]
    pub strict: bool,
    #[command(flatten)]
    pub settings: SettingsArgs,
}

/// The estimator of `sesc identify`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EstimatorChoice {
    /// Board offset + prior towards the Winter SESC + Huber weights.
    MapRobust,
    /// The paper's plain least squares.
    Paper,
}

impl EstimatorChoice {
    fn method(self) -> EstimationMethod {
        match self {
            EstimatorChoice::MapRobust => EstimationMethod::MapRobust,
            EstimatorChoice::Paper => EstimationMethod::Paper,
        }
    }
}

/// A SESC parametrisation on the command line, by its name.
#[derive(Clone, Copy, Debug)]
pub struct ModelChoice(pub ModelKind);

const MODEL_CHOICES: [ModelChoice; ModelKind::ALL.len()] = {
    let mut all = [ModelChoice(ModelKind::Reduced); ModelKind::ALL.len()];
    let mut i = 0;
    while i < all.len() {
        all[i] = ModelChoice(ModelKind::ALL[i]);
        i += 1;
    }
    all
};

impl clap::ValueEnum for ModelChoice {
    fn value_variants<'a>() -> &'a [Self] {
        &MODEL_CHOICES
    }

    fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
        Some(clap::builder::PossibleValue::new(self.0.name()))
    }
}

pub fn run(args: Args) -> CliResult<()> {
    let settings = args.settings.load()?;
    let method = args.estimator.method();
    let model = method.model_with(
        SescModel::new(args.model.0, args.board_offset),
        !args.no_trunk_terms,
    );

    let mut postures = Vec::new();
    let mut subject: Option<Subject> = None;
    let mut discarded = 0;
    let mut skeletons = SkeletonSeries::default();
    // The per-frame term of the CoM sd, from each recording's own ticks of its postures.
    let mut frames = FrameScatter::new(&model);
    for path in &args.recordings {
        let a = analyse(path, &settings)?;
        for poses in &a.posture_poses {
            frames.add_posture(&model, poses);
        }
        skeletons.append(a.skeletons);
        let s = &a.processed.header.subject;
        match &subject {
            None => subject = Some(s.clone()),
            Some(first) if first.id != s.id => {
                tracing::warn!(
                    "{}: subject id {} differs from the first recording's {}",
                    a.name,
                    s.id.as_deref().unwrap_or("(none)"),
                    first.id.as_deref().unwrap_or("(none)")
                );
            }
            Some(_) => {}
        }
        discarded += a.detection.discarded_unloaded;
        for mut p in a.detection.postures {
            p.index = postures.len();
            postures.push(p);
        }
    }
    let subject = subject.unwrap_or_default();
    let body = skeletons.measurements();
    let options = estimation_options(method, &model, body.as_ref(), subject.height_m);
    let identification = identify_with(
        &postures,
        model,
        &settings.identification,
        subject.height_m,
        &options,
    )
    .map_err(|e| format!("{}: {e}", names(&args.recordings)))?
    .with_frame_noise(&frames);

    let profile = Profile::new(
        &format!("sesc {}", env!("CARGO_PKG_VERSION")),
        ProfileSubject::from(&subject),
        &identification,
        settings,
        args.recordings
            .iter()
            .map(|p| p.display().to_string())
            .collect(),
    )
    .with_body(body);
    let weak = weak_parameters(&identification.report);
    let refused = args.strict && !weak.is_empty();
    if !refused {
        profile.write(&args.output)?;
    }

    if args.json {
        println!("{}", serde_json::to_string_pretty(&identification.report)?);
    } else {
        print!(
            "{}",
            report_table(&identification.report, discarded, &names(&args.recordings))
        );
        if !refused {
            println!("profile written to {}", args.output.display());
        }
    }
    if !weak.is_empty() {
        let limits = &profile.settings.identification;
        let which = if identification.report.estimation.prior.is_some() {
            format!(
                "std > {:.0} % of the prior's, relative std > {} %",
                100.0 * limits.prior_max_sd_ratio,
                limits.prior_max_relative_std_percent
            )
        } else {
            format!("κ > {}, p > {}", limits.kappa_flag, limits.p_value_flag)
        };
        eprintln!(
            "sesc: warning: {} of {} parameters fail the quality limits ({which}):",
            weak.len(),
            identification.report.parameters.len(),
        );
        for w in &weak {
            eprintln!("  {w}");
        }
    }
    if refused {
        return Err(Box::new(super::QualityFailed(format!(
            "--strict: {} parameters fail the quality limits; no profile written to {}",
            weak.len(),
            args.output.display()
        ))));
    }
    Ok(())
}

fn names(paths: &[PathBuf]) -> String {
    paths
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// The quality report as a therapist's assistant reads it.
pub fn report_table(r: &QualityReport, discarded: usize, source: &str) -> String {
    let mut out = String::new();
    out.push_str(&format!(
        "SESC identification from {source}\n{} static postures used ({discarded} discarded: board unloaded)\n\n",
        r.postures.len()
    ));
    let rows: Vec<Vec<String>> = r
        .postures
        .iter()
        .map(|p| {
            vec![
                format!("{}", p.index + 1),
                format!("{:.2}", p.t_start),
                format!("{:.2}", p.t_end),
                format!("{:.1}", p.mean_cop_mm[0]),
                format!("{:.1}", p.mean_cop_mm[1]),
                format!("{:.1}", p.mean_load_kg),
                format!("{:.1}", p.residual_mm[0]),
                format!("{:.1}", p.residual_mm[1]),
            ]
        })
        .collect();
    out.push_str(&render(
        &[
            "posture",
            "t start (s)",
            "t end (s)",
            "CoP x (mm)",
            "CoP y (mm)",
            "load (kg)",
            "resid x (mm)",
            "resid y (mm)",
        ],
        &rows,
    ));
    let e = &r.estimation;
    let estimator = match (&e.prior, e.huber_k) {
        (None, None) => "least squares (the paper's)".to_string(),
        (Some(_), None) => "MAP (prior: Winter SESC)".to_string(),
        (None, Some(k)) => format!("Huber-weighted (k = {k})"),
        (Some(_), Some(k)) => format!("MAP (prior: Winter SESC), Huber-weighted (k = {k})"),
    };
    let predicted = e.predicted_validation_rmse_mm.map_or(String::new(), |p| {
        let range = e
            .predicted_validation_rmse_range_mm
            .map_or(String::new(), |[lo, hi]| {
                format!(
                    ", 90 % range for {} validation postures {lo:.1}–{hi:.1} mm",
                    sesc::identify::VALIDATION_POSTURES
                )
            });
        format!("; predicted CoM rmse on new postures {p:.1} mm{range}")
    });
    out.push_str(&format!("\nestimator: {estimator}{predicted}"));
    out.push_str(&format!(
        "\nmodel {}: {} rows, rank {}, cond(D) = {:.2}, σρ² = {:.3e} m², residual rmse = {:.2} mm\n\n",
        r.model.label(),
        r.rows,
        r.rank,
        r.condition_number,
        r.sigma_rho_sq_m2,
        r.residual_rmse_mm
    ));
    let rows: Vec<Vec<String>> = r
        .parameters
        .iter()
        .filter(|p| !is_trunk_term(&p.name))
        .map(|p| {
            let mut flags = Vec::new();
            let prior_fit = p.sd_ratio_to_prior.is_some();
            if p.prior_dominated {
                flags.push("std near the prior's: mostly the prior's value");
            }
            if p.poorly_identified {
                flags.push(if prior_fit {
                    "relative std high: poorly identified"
                } else {
                    "κ>10: poorly identified"
                });
            }
            if p.not_significant {
                flags.push("p>0.01: not significant");
            }
            vec![
                p.name.clone(),
                p.segment.clone(),
                format!("{:.5}", p.value_m),
                num(p.value_per_height, 4),
                format!("{:.5}", p.std_m),
                num(p.relative_std_percent, 1),
                num(p.sd_ratio_to_prior, 2),
                num(p.kappa, 2),
                num(p.t, 1),
                format!("{:.2e}", p.p),
                flags.join(", "),
            ]
        })
        .collect();
    out.push_str(&render(
        &[
            "param",
            "segment",
            "value (m)",
            "/height",
            "std (m)",
            "rel std %",
            "std/prior",
            "κ",
            "t",
            "p",
            "flags",
        ],
        &rows,
    ));
    if let Some(line) =
        trunk_terms_summary(r.parameters.iter().map(|p| (p.name.as_str(), p.value_m)))
    {
        out.push_str(&format!("{line}; every one in --json\n"));
    }
    out
}
