//! `sesc report REC -o report.html`: one self-contained HTML file (inline SVG, no network) with
//! the stabilogram, the statokinesigram and its 95 % ellipse, the CoM against the CoP, the
//! measures table with units, and the profile and its quality.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use sesc::body::{is_trunk_term, trunk_terms_summary};
use sesc::store::{AssessmentRecord, SessionRecord, Store};

use sesc::posturography::{preprocess, Domain, PreprocessSettings, Stabilogram};

use super::metrics::{self, SignalChoice};
use super::model_args::ModelArgs;
use super::{CliResult, SettingsArgs};

#[derive(clap::Args, Debug, Clone)]
#[command(
    after_help = "REC|SESSION_ID: a recording file, or a session id of the daemon's store \
(`sesc store sessions`; the store is opened read-only, safe while the daemon runs). From a session \
id, the session's recording is reported with its subject's latest profile from the store for the \
CoM (--profile or --model instead), and the trend of the key measures over the subject's earlier \
sessions whose recordings still exist. From REC, the trend is drawn when --state-dir or --config \
is given and the store knows the recording's subject. With --assessment ID instead of \
REC|SESSION_ID: that guided assessment's own recording over its own time range (`sesc \
assessments SUBJECT` lists the ids). See docs/posturography.md and docs/assessments.md."
)]
pub struct Args {
    /// A recording (.jsonl or .jsonl.zst), or a session id of the daemon's store.
    #[arg(value_name = "REC|SESSION_ID", required_unless_present = "assessment")]
    pub input: Option<String>,
    /// A guided assessment's id in the store: its recording and time range are reported.
    #[arg(long, value_name = "ID", conflicts_with_all = ["input", "from_s", "to_s"])]
    pub assessment: Option<i64>,
    /// Start of the window, seconds of the recording (the trend uses the same window).
    #[arg(long = "from", value_name = "T0")]
    pub from_s: Option<f64>,
    /// End of the window (excluded), seconds.
    #[arg(long = "to", value_name = "T1")]
    pub to_s: Option<f64>,
    // the CoM against the CoP; a profile's quality is in the report too
    #[command(flatten)]
    pub model: ModelArgs,
    /// The HTML file to write.
    #[arg(short, long, value_name = "report.html")]
    pub output: PathBuf,
    /// Also print the HTML to this PDF with headless Chromium (`chromium` on PATH, or
    /// SESC_CHROMIUM).
    #[arg(long, value_name = "report.pdf")]
    pub pdf: Option<PathBuf>,
    /// The daemon's state directory holding the store (overrides --config's daemon.state_dir;
    /// default /var/lib/sescd).
    #[arg(long, value_name = "DIR")]
    pub state_dir: Option<PathBuf>,
    #[command(flatten)]
    pub settings: SettingsArgs,
}

pub(super) fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

const W: f64 = 640.0;
const H: f64 = 240.0;
const PAD: f64 = 40.0;

/// A line plot of series over a shared x, each (label, colour, values).
fn line_plot(
    title: &str,
    x: &[f64],
    series: &[(&str, &str, Vec<f64>)],
    x_unit: &str,
    y_unit: &str,
) -> String {
    let finite = |v: &&f64| v.is_finite();
    let (x0, x1) = (
        x.first().copied().unwrap_or(0.0),
        x.last().copied().unwrap_or(1.0),
    );
    let ys: Vec<f64> = series.iter().flat_map(|s| s.2.iter().copied()).collect();
    let y0 = ys
        .iter()
        .filter(finite)
        .copied()
        .fold(f64::INFINITY, f64::min);
    let y1 = ys
        .iter()
        .filter(finite)
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    let (y0, y1) = if y1 > y0 {
        (y0, y1)
    } else {
        (y0 - 1.0, y0 + 1.0)
    };
    let sx = |v: f64| PAD + (v - x0) / (x1 - x0).max(1e-12) * (W - 2.0 * PAD);
    let sy = |v: f64| H - PAD - (v - y0) / (y1 - y0) * (H - 2.0 * PAD);
    let mut svg = format!(
        "<svg class=\"plot\" xmlns=\"http://www.w3.org/2000/svg\" width=\"{W}\" height=\"{H}\" viewBox=\"0 0 {W} {H}\"><title>{}</title>",
        esc(title)
    );
    let _ = write!(
        svg,
        "<rect x=\"{PAD}\" y=\"{PAD}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#999\"/>",
        W - 2.0 * PAD,
        H - 2.0 * PAD
    );
    let _ = write!(svg, "<text x=\"{PAD}\" y=\"{}\" font-size=\"11\">{x0:.1}</text><text x=\"{}\" y=\"{}\" font-size=\"11\" text-anchor=\"end\">{x1:.1} {}</text>", H - PAD + 14.0, W - PAD, H - PAD + 14.0, esc(x_unit));
    let _ = write!(svg, "<text x=\"4\" y=\"{}\" font-size=\"11\">{y1:.2}</text><text x=\"4\" y=\"{}\" font-size=\"11\">{y0:.2} {}</text>", PAD + 4.0, H - PAD, esc(y_unit));
    for (i, (label, colour, v)) in series.iter().enumerate() {
        let mut d = String::new();
        let mut pen = false;
        for (xv, yv) in x.iter().zip(v) {
            if yv.is_finite() {
                let _ = write!(
                    d,
                    "{}{:.1},{:.1} ",
                    if pen { "L" } else { "M" },
                    sx(*xv),
                    sy(*yv)
                );
                pen = true;
            } else {
                pen = false;
            }
        }
        let _ = write!(svg, "<path d=\"{}\" fill=\"none\" stroke=\"{colour}\" stroke-width=\"1\"/><text x=\"{}\" y=\"{}\" font-size=\"12\" fill=\"{colour}\">{}</text>", d.trim_end(), PAD + 8.0 + 90.0 * i as f64, PAD - 8.0, esc(label));
    }
    svg.push_str("</svg>");
    svg
}

/// AP against ML with the 95 % confidence ellipse of `confidence_ellipse_area` (same
/// covariance about 0, semi-axes √(k·λ) with k = 2·(n−1)/(n−2)·F₀.₉₅(2, n−2)).
fn statokinesigram(s: &Stabilogram) -> String {
    let n = s.len() as f64;
    let m = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>() / n;
    let (sxx, syy, sxy) = (
        m(&s.ml_cm, &s.ml_cm),
        m(&s.ap_cm, &s.ap_cm),
        m(&s.ml_cm, &s.ap_cm),
    );
    let half = 0.5 * (sxx + syy);
    let disc = (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt();
    let (l1, l2) = (half + disc, (half - disc).max(0.0));
    let k =
        2.0 * (n - 1.0) / (n - 2.0) * sesc::posturography::positional::f_quantile_2(n - 2.0, 0.95);
    let (a, b) = ((k * l1).sqrt(), (k * l2).sqrt());
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let extent = s
        .ml_cm
        .iter()
        .chain(&s.ap_cm)
        .fold(a, |e, v| e.max(v.abs()))
        * 1.1;
    let size = 320.0;
    let sc = |v: f64| size / 2.0 + v / extent * (size / 2.0 - 10.0);
    let mut d = String::new();
    for (i, (x, y)) in s.ml_cm.iter().zip(&s.ap_cm).enumerate() {
        let _ = write!(
            d,
            "{}{:.1},{:.1} ",
            if i == 0 { "M" } else { "L" },
            sc(*x),
            size - sc(*y)
        );
    }
    let mut e = String::new();
    for i in 0..=72 {
        let t = i as f64 / 72.0 * std::f64::consts::TAU;
        let (u, v) = (a * t.cos(), b * t.sin());
        let (x, y) = (
            u * angle.cos() - v * angle.sin(),
            u * angle.sin() + v * angle.cos(),
        );
        let _ = write!(
            e,
            "{}{:.1},{:.1} ",
            if i == 0 { "M" } else { "L" },
            sc(x),
            size - sc(y)
        );
    }
    format!(
        "<svg class=\"plot\" id=\"statokinesigram\" xmlns=\"http://www.w3.org/2000/svg\" width=\"{size}\" height=\"{size}\" viewBox=\"0 0 {size} {size}\"><title>statokinesigram</title>\
<line x1=\"{c}\" y1=\"0\" x2=\"{c}\" y2=\"{size}\" stroke=\"#ccc\"/><line x1=\"0\" y1=\"{c}\" x2=\"{size}\" y2=\"{c}\" stroke=\"#ccc\"/>\
<path d=\"{}\" fill=\"none\" stroke=\"#1f77b4\" stroke-width=\"0.8\"/><path class=\"ellipse\" d=\"{}\" fill=\"none\" stroke=\"#d62728\" stroke-width=\"1.5\"/>\
<text x=\"4\" y=\"14\" font-size=\"11\">AP ↑, ML →, ±{extent:.2} cm; red: 95 % ellipse</text></svg>",
        d.trim_end(),
        e.trim_end(),
        c = size / 2.0
    )
}

pub fn run(args: Args) -> CliResult<()> {
    let (html, recording) = render(&args)?;
    std::fs::write(&args.output, html).map_err(|e| format!("{}: {e}", args.output.display()))?;
    eprintln!(
        "{}: report written to {}",
        recording.display(),
        args.output.display()
    );
    if let Some(pdf) = &args.pdf {
        print_pdf(&args.output, pdf)?;
        eprintln!("{}: PDF written to {}", recording.display(), pdf.display());
    }
    Ok(())
}

/// The report of a store session, for the daemon's dashboard
/// (`GET /api/v1/sessions/{id}/report`): what `sesc report SESSION_ID --config … --state-dir …`
/// writes.
pub fn session_html(
    session_id: i64,
    config: Option<&Path>,
    state_dir: Option<&Path>,
) -> Result<String, String> {
    stored_html(Some(session_id.to_string()), None, config, state_dir)
}

/// The report of a stored guided assessment, for the dashboard
/// (`GET /api/v1/assessments/{id}/report`): what `sesc report --assessment ID` writes.
pub fn assessment_html(
    assessment_id: i64,
    config: Option<&Path>,
    state_dir: Option<&Path>,
) -> Result<String, String> {
    stored_html(None, Some(assessment_id), config, state_dir)
}

/// The report of a stored session or assessment, as the command line would write it.
fn stored_html(
    input: Option<String>,
    assessment: Option<i64>,
    config: Option<&Path>,
    state_dir: Option<&Path>,
) -> Result<String, String> {
    let args = Args {
        input,
        assessment,
        from_s: None,
        to_s: None,
        model: ModelArgs::default(),
        output: PathBuf::new(),
        pdf: None,
        state_dir: state_dir.map(Path::to_path_buf),
        settings: SettingsArgs {
            config: config.map(Path::to_path_buf),
        },
    };
    render(&args)
        .map(|(html, _)| html)
        .map_err(|e| e.to_string())
}

/// The report's HTML and the recording it reports.
fn render(args: &Args) -> CliResult<(String, PathBuf)> {
    let settings = args.settings.load()?;
    let source = resolve(args)?;
    // an assessment's report is over its own time range
    let windowed;
    let args = match &source.assessment {
        Some(a) => {
            windowed = Args {
                from_s: Some(a.assessment.t_from_s),
                to_s: Some(a.assessment.t_to_s),
                ..args.clone()
            };
            &windowed
        }
        None => args,
    };
    let recording = source.recording.clone();
    let profile: Option<(sesc::Profile, PathBuf)> =
        match (args.model.read_profile()?, &source.profile) {
            (Some(p), _) => Some(p),
            (None, Some(p)) if args.model.model.is_none() => Some(p.clone()),
            _ => None,
        };
    let with_com = profile.is_some() || args.model.model.is_some();
    let margs = |signal| metrics::Args {
        recording: recording.clone(),
        from_s: args.from_s,
        to_s: args.to_s,
        signal,
        model: if signal == SignalChoice::Com {
            ModelArgs {
                profile: None,
                ..args.model.clone()
            }
        } else {
            ModelArgs::default()
        },
        json: true,
        settings: args.settings.clone(),
        loaded_profile: if signal == SignalChoice::Com {
            profile.clone().map(Box::new)
        } else {
            None
        },
    };
    let cop_metrics = metrics::compute(&margs(SignalChoice::Cop))?;
    let com_metrics = with_com
        .then(|| metrics::compute(&margs(SignalChoice::Com)))
        .transpose()?;
    let (t, x) = metrics::cop_samples(
        &recording,
        args.from_s,
        args.to_s,
        settings.signal.min_load_kg,
    )?;
    let s = preprocess(&t, &x, &PreprocessSettings::default())
        .map_err(|e| format!("{}: the CoP: {e}", recording.display()))?;
    let time: Vec<f64> = (0..s.len())
        .map(|i| cop_metrics.t_from + i as f64 / s.rate_hz)
        .collect();

    let mut html = String::new();
    let name = esc(&recording.display().to_string());
    let _ = write!(
        html,
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>Balance report: {name}</title>\
<style>body{{font-family:sans-serif;max-width:60em;margin:1em auto}}table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:2px 6px}}td.v{{text-align:right}}td.err{{color:#a00}}\
@media print{{@page{{size:A4;margin:15mm}}body{{max-width:none;margin:0;font-size:10pt}}h2{{break-after:avoid}}svg,figure,tr{{break-inside:avoid}}svg{{max-width:100%;height:auto}}}}</style></head><body>\
<h1>Balance report</h1><p>{name}, from {:.2} s to {:.2} s; sesc {}</p>",
        cop_metrics.t_from,
        cop_metrics.t_to,
        env!("CARGO_PKG_VERSION")
    );
    if let Some(id) = source.session_id {
        let _ = write!(
            html,
            "<p id=\"session\">Session {id} of the store {}</p>",
            esc(&source.store_name)
        );
    }
    if let Some(a) = &source.assessment {
        html.push_str(&assessment_summary(a));
    }
    if let Some((p, path)) = &profile {
        let r = &p.report;
        let _ = write!(
            html,
            "<h2>Profile</h2><p id=\"profile\">{} — subject {} ({} m, {} kg), model {}, created {}</p>\
<p id=\"quality\">Quality: {} postures, condition number {:.1}, residual rmse {:.2} mm, σρ² {:.3e} m²</p><table><tr><th>parameter</th><th>segment</th><th>value (m)</th><th>relative std (%)</th><th>flag</th></tr>",
            esc(&path.display().to_string()),
            esc(p.subject.id.as_deref().unwrap_or("?")),
            p.subject.height_m.map_or("?".into(), |v| format!("{v:.2}")),
            p.subject.mass_kg.map_or("?".into(), |v| format!("{v:.1}")),
            esc(&p.model.label()),
            esc(&p.created_at),
            r.postures.len(),
            r.condition_number,
            r.residual_rmse_mm,
            r.sigma_rho_sq_m2
        );
        html.push_str(&expected_accuracy(&r.estimation));
        for q in r.parameters.iter().filter(|q| !is_trunk_term(&q.name)) {
            let _ = write!(
                html,
                "<tr><td>{}</td><td>{}</td><td class=\"v\">{:.5}</td><td class=\"v\">{}</td><td>{}</td></tr>",
                esc(&q.name),
                esc(&q.segment),
                q.value_m,
                q.relative_std_percent.map_or("-".into(), |v| format!("{v:.1}")),
                if q.poorly_identified { "poorly identified" } else { "" }
            );
        }
        html.push_str("</table>");
        if let Some(line) =
            trunk_terms_summary(r.parameters.iter().map(|q| (q.name.as_str(), q.value_m)))
        {
            let _ = write!(html, "<p id=\"trunk-terms\">{}</p>", esc(&line));
        }
    }
    html.push_str("<h2>Stabilogram (CoP, preprocessed: 25 Hz, 10 Hz low-pass, centred)</h2>");
    html.push_str(&line_plot(
        "stabilogram",
        &time,
        &[
            ("ML", "#1f77b4", s.ml_cm.clone()),
            ("AP", "#ff7f0e", s.ap_cm.clone()),
        ],
        "s",
        "cm",
    ));
    html.push_str("<h2>Statokinesigram</h2>");
    html.push_str(&statokinesigram(&s));
    if with_com {
        let estimator_args = margs(SignalChoice::Com);
        let rows = com_vs_cop(&estimator_args, &settings)?;
        html.push_str("<h2>CoM against CoP (ML, mm)</h2>");
        let t: Vec<f64> = rows.iter().map(|r| r.0).collect();
        html.push_str(&line_plot(
            "com-vs-cop",
            &t,
            &[
                ("CoP", "#7f7f7f", rows.iter().map(|r| r.2).collect()),
                ("CoM", "#2ca02c", rows.iter().map(|r| r.1).collect()),
            ],
            "s",
            "mm",
        ));
    }
    for (title, m) in
        std::iter::once(("CoP", &cop_metrics)).chain(com_metrics.as_ref().map(|m| ("CoM", m)))
    {
        let _ = write!(html, "<h2>Measures of the {title}</h2><table class=\"measures\" data-signal=\"{}\"><tr><th>domain</th><th>descriptor</th><th>value</th><th>unit</th></tr>", m.signal);
        for domain in Domain::ALL {
            for d in m.descriptors.iter().filter(|d| d.domain == domain) {
                match &d.value {
                    Ok(v) => {
                        let _ = write!(
                            html,
                            "<tr><td>{}</td><td>{}</td><td class=\"v\">{v:.4}</td><td>{}</td></tr>",
                            domain.title(),
                            esc(&d.name),
                            esc(d.unit)
                        );
                    }
                    Err(e) => {
                        let _ = write!(
                            html,
                            "<tr><td>{}</td><td>{}</td><td class=\"err\">{}</td><td>{}</td></tr>",
                            domain.title(),
                            esc(&d.name),
                            esc(e),
                            esc(d.unit)
                        );
                    }
                }
            }
        }
        html.push_str("</table>");
    }
    // an assessment's window means nothing in another session's recording: its trends are
    // the assessments' own (below)
    if let (Some(history), None) = (&source.history, &source.assessment) {
        html.push_str(&trend_section(history, &cop_metrics, args));
    }
    if let Some(subject) = source
        .history
        .as_ref()
        .and_then(|h| h.subject_id.as_deref())
    {
        html.push_str(&super::assessment_report::section(
            Path::new(&source.store_name),
            subject,
        ));
    }
    html.push_str("<p>Definitions, units and sources: docs/posturography.md.</p></body></html>\n");
    Ok((html, recording))
}

/// (t, CoM x mm, CoP x mm) per tick with a CoM in the window.
fn com_vs_cop(
    args: &metrics::Args,
    settings: &sesc::settings::AnalysisSettings,
) -> CliResult<Vec<(f64, f64, f64)>> {
    // metrics::compute checked the profile's subject (and warned) already
    let profile = args.loaded_profile.as_ref().map(|b| &b.0);
    let models: Vec<super::LiteratureChoice> = args.model.model.into_iter().collect();
    let a = super::analyse(&args.recording, settings)?;
    let e = super::estimators(&a, profile, &models)?.remove(0);
    let mut rows = Vec::new();
    sesc::analysis::stream_recording(
        &args.recording,
        &settings.signal,
        settings.camera.pose_in_board,
        |tick| {
            if args.from_s.is_some_and(|f| tick.t < f) || args.to_s.is_some_and(|t| tick.t >= t) {
                return;
            }
            if let Some(pose) = &tick.pose {
                let c = e.centre_of_mass(pose);
                rows.push((tick.t, c.x * 1000.0, tick.cop_mm.map_or(f64::NAN, |c| c[0])));
            }
        },
    )?;
    Ok(rows)
}

/// What the report is made from: the recording, and what the store adds.
struct Source {
    recording: PathBuf,
    session_id: Option<i64>,
    store_name: String,
    /// The subject's latest profile from the store, with the name messages give it.
    profile: Option<(sesc::Profile, PathBuf)>,
    history: Option<History>,
    /// `--assessment ID`: the stored assessment reported.
    assessment: Option<AssessmentRecord>,
}

/// The assessment's kind, times, trials and stored measures, at the top of its report.
fn assessment_summary(a: &AssessmentRecord) -> String {
    let v = &a.assessment;
    let mut html = format!(
        "<h2>Assessment {}</h2><p id=\"assessment\" data-assessment=\"{}\">Guided assessment {} \
({}) of subject {}, started {}, ended {}; the window is its own: {:.2} s to {:.2} s of the \
recording.</p>",
        a.id,
        a.id,
        a.id,
        esc(&v.kind),
        esc(&v.subject_id),
        esc(&v.started_at),
        esc(&v.ended_at),
        v.t_from_s,
        v.t_to_s
    );
    if let Some(trials) = v.conditions["trials"].as_array() {
        html.push_str("<table class=\"trials\"><tr><th>trial</th><th>measured from (s)</th><th>to (s)</th></tr>");
        for t in trials {
            let _ = write!(
                html,
                "<tr><td>{}</td><td class=\"v\">{:.2}</td><td class=\"v\">{:.2}</td></tr>",
                esc(t["key"].as_str().unwrap_or("?")),
                t["t_from_s"].as_f64().unwrap_or(f64::NAN),
                t["t_to_s"].as_f64().unwrap_or(f64::NAN)
            );
        }
        html.push_str("</table>");
    }
    if let Some(values) = v.measures["values"].as_object() {
        html.push_str(
            "<details><summary>The measures the daemon stored</summary><table \
class=\"assessment-measures\"><tr><th>measure</th><th>value</th><th>unit</th></tr>",
        );
        for (name, m) in values {
            let _ = write!(
                html,
                "<tr><td>{}</td><td class=\"v\">{:.4}</td><td>{}</td></tr>",
                esc(name),
                m["value"].as_f64().unwrap_or(f64::NAN),
                esc(m["unit"].as_str().unwrap_or(""))
            );
        }
        html.push_str("</table></details>");
    }
    html
}

/// `--assessment ID`: the assessment's recording (where the store says, relative to the
/// state directory), refused by name when the id is unknown or the recording is gone.
fn resolve_assessment(args: &Args, id: i64) -> CliResult<Source> {
    let config = super::daemon_config(args.settings.config.as_deref(), args.state_dir.as_deref())?;
    let state_dir = config.daemon.state_dir.clone();
    let store_path = config.store_path();
    let store_name = store_path.display().to_string();
    let store = Store::open_read_only(&store_path)
        .map_err(|e| format!("--assessment {id}: cannot open the store: {e}"))?;
    let a = store.assessment(id)?.ok_or_else(|| {
        format!(
            "--assessment {id}: the store {store_name} has no assessment {id} (`sesc assessments \
SUBJECT` lists them)"
        )
    })?;
    let Some(name) = a.assessment.recording.clone() else {
        return Err(format!(
            "--assessment {id}: assessment {id} has no recording (the daemon records sessions with \
[recording] sessions = true)"
        )
        .into());
    };
    let session = store
        .sessions(None)?
        .into_iter()
        .find(|s| s.recording.as_deref() == Some(name.as_str()));
    if let Some(at) = session
        .as_ref()
        .and_then(|s| s.recording_pruned_at.as_ref())
    {
        return Err(format!(
            "--assessment {id}: its recording {name} was deleted by the recording retention at {at}"
        )
        .into());
    }
    let recording = recording_path(&name, &state_dir);
    if !recording.exists() {
        return Err(format!(
            "--assessment {id}: its recording {} is gone (deleted or moved)",
            recording.display()
        )
        .into());
    }
    let subject = a.assessment.subject_id.clone();
    let profile = if args.model.is_given() {
        None
    } else {
        store.latest_profile(&subject)?.map(|(pid, p)| {
            (
                p,
                PathBuf::from(format!("{store_name}, identification {pid}")),
            )
        })
    };
    Ok(Source {
        recording,
        session_id: session.map(|s| s.id),
        store_name,
        profile,
        history: Some(History {
            subject_id: Some(subject),
            state_dir,
            earlier: Vec::new(),
        }),
        assessment: Some(a),
    })
}

/// The subject's sessions before this one (all of them but this recording's, from REC).
struct History {
    subject_id: Option<String>,
    state_dir: PathBuf,
    earlier: Vec<SessionRecord>,
}

/// A store's recording name: absolute as the daemon writes it, else relative to the state dir.
fn recording_path(name: &str, state_dir: &Path) -> PathBuf {
    let p = PathBuf::from(name);
    if p.is_absolute() || p.exists() {
        p
    } else {
        state_dir.join(p)
    }
}

/// The recording of REC|SESSION_ID: a file that exists is a recording; otherwise an integer is
/// a session id of the store (`--state-dir`, `--config`'s daemon.state_dir, /var/lib/sescd).
fn resolve(args: &Args) -> CliResult<Source> {
    if let Some(id) = args.assessment {
        return resolve_assessment(args, id);
    }
    let input = args.input.as_deref().unwrap_or_default();
    let as_file = PathBuf::from(input);
    let session_id = if as_file.exists() {
        None
    } else {
        input.parse::<i64>().ok()
    };
    let mut source = Source {
        recording: as_file.clone(),
        session_id,
        store_name: String::new(),
        profile: None,
        history: None,
        assessment: None,
    };
    if session_id.is_none() && args.state_dir.is_none() && args.settings.config.is_none() {
        return Ok(source);
    }
    let config = super::daemon_config(args.settings.config.as_deref(), args.state_dir.as_deref())?;
    let state_dir = config.daemon.state_dir.clone();
    let store_path = config.store_path();
    source.store_name = store_path.display().to_string();
    let store_name = &source.store_name;
    let store = match (session_id, Store::open_read_only(&store_path)) {
        (_, Ok(s)) => s,
        // REC with only --config (for the analysis settings) and no store there: no trend.
        (None, Err(e)) if args.state_dir.is_none() => {
            eprintln!("sesc: warning: no trend over past sessions: {e}");
            return Ok(source);
        }
        (Some(id), Err(e)) => {
            return Err(
                format!("{input}: not a file, and session {id} cannot be looked up: {e}").into(),
            )
        }
        (None, Err(e)) => return Err(e.into()),
    };
    let sessions = store.sessions(None)?;
    let (this_id, subject_id) = match session_id {
        Some(id) => {
            let s = sessions.iter().find(|s| s.id == id).ok_or_else(|| {
                format!(
                    "{input}: not a file, and the store {store_name} has no session {id} \
(`sesc store sessions` lists them)"
                )
            })?;
            source.recording = match (&s.recording, &s.recording_pruned_at) {
                (None, _) => {
                    return Err(format!(
                        "{store_name}: session {id} has no recording (the daemon records sessions \
with [recording] sessions = true)"
                    )
                    .into())
                }
                (Some(r), Some(at)) => {
                    return Err(format!(
                        "{store_name}: session {id}'s recording {r} was deleted by the recording \
retention at {at}"
                    )
                    .into())
                }
                (Some(r), None) => {
                    let p = recording_path(r, &state_dir);
                    if !p.exists() {
                        return Err(format!(
                            "{store_name}: session {id}'s recording {} is missing (and not \
marked pruned)",
                            p.display()
                        )
                        .into());
                    }
                    p
                }
            };
            (Some(id), s.subject_id.clone())
        }
        None => {
            // REC: its session, if the store names it, else the subject of its header.
            let canonical = as_file.canonicalize().ok();
            let own = sessions.iter().find(|s| {
                s.recording
                    .as_deref()
                    .is_some_and(|r| recording_path(r, &state_dir).canonicalize().ok() == canonical)
            });
            match own {
                Some(s) => (Some(s.id), s.subject_id.clone()),
                None => {
                    let reader = sesc::recording::RecordingReader::open(&as_file)?;
                    (None, reader.header().subject.id.clone())
                }
            }
        }
    };
    if let Some(sub) = &subject_id {
        if !args.model.is_given() {
            source.profile = store.latest_profile(sub)?.map(|(pid, p)| {
                (
                    p,
                    PathBuf::from(format!("{store_name}, identification {pid}")),
                )
            });
        }
    }
    let earlier = sessions
        .into_iter()
        .filter(|s| {
            subject_id.is_some()
                && s.subject_id == subject_id
                && this_id.is_none_or(|id| s.id < id)
                && !(this_id.is_none()
                    && s.recording.as_deref().is_some_and(|r| {
                        recording_path(r, &state_dir).canonicalize().ok()
                            == as_file.canonicalize().ok()
                    }))
        })
        .collect();
    source.history = Some(History {
        subject_id,
        state_dir,
        earlier,
    });
    Ok(source)
}

/// The key measures whose trend the report draws: (descriptor, title).
const TREND_MEASURES: [(&str, &str); 4] = [
    ("mean_velocity_ML_AND_AP", "mean velocity"),
    ("confidence_ellipse_area_ML_AND_AP", "95 % ellipse area"),
    ("rms_ML", "RMS ML"),
    ("rms_AP", "RMS AP"),
];

fn value_of(m: &metrics::Metrics, name: &str) -> Option<f64> {
    m.descriptors
        .iter()
        .find(|d| d.name == name)
        .and_then(|d| d.value.as_ref().ok().copied())
}

/// The CoP's key measures over the subject's earlier sessions (same window) and this one.
fn trend_section(h: &History, current: &metrics::Metrics, args: &Args) -> String {
    let mut html = String::from("<h2>Trend over past sessions (CoP)</h2>");
    let Some(subject) = &h.subject_id else {
        html.push_str("<p id=\"no-history\">No subject is known for this session: no history.</p>");
        return html;
    };
    // (session id, started at, metrics) of each earlier session whose recording is usable.
    let mut points: Vec<(String, String, metrics::Metrics)> = Vec::new();
    let mut skipped: Vec<(i64, String)> = Vec::new();
    for s in &h.earlier {
        let why = match (&s.recording, &s.recording_pruned_at) {
            (None, _) => Some("no recording".to_string()),
            (Some(_), Some(at)) => Some(format!("recording deleted by the retention at {at}")),
            (Some(r), None) => {
                let path = recording_path(r, &h.state_dir);
                if !path.exists() {
                    Some(format!("recording {} missing", path.display()))
                } else {
                    let m = metrics::compute(&metrics::Args {
                        recording: path,
                        from_s: args.from_s,
                        to_s: args.to_s,
                        signal: SignalChoice::Cop,
                        model: ModelArgs::default(),
                        json: true,
                        settings: args.settings.clone(),
                        loaded_profile: None,
                    });
                    match m {
                        Ok(m) => {
                            points.push((s.id.to_string(), s.started_at.clone(), m));
                            None
                        }
                        Err(e) => Some(format!("cannot be analysed: {e}")),
                    }
                }
            }
        };
        if let Some(why) = why {
            skipped.push((s.id, why));
        }
    }
    if points.is_empty() {
        let _ = write!(
            html,
            "<p id=\"no-history\">No history: subject {} has no earlier session whose recording \
still exists{}.</p>",
            esc(subject),
            if skipped.is_empty() {
                ""
            } else {
                " (see below)"
            }
        );
    } else {
        let _ = write!(
            html,
            "<p id=\"history\">Subject {}: {} earlier session(s) and this one (red), each over \
the same window.</p>",
            esc(subject),
            points.len()
        );
        let label = match args.input.as_deref() {
            Some(i) if i.parse::<i64>().is_ok() => i.to_string(),
            _ => "this".into(),
        };
        for (name, title) in TREND_MEASURES {
            let unit = current
                .descriptors
                .iter()
                .find(|d| d.name == name)
                .map_or("", |d| d.unit);
            let mut series: Vec<(String, Option<f64>)> = points
                .iter()
                .map(|(id, _, m)| (id.clone(), value_of(m, name)))
                .collect();
            series.push((label.clone(), value_of(current, name)));
            html.push_str(&trend_plot(name, title, unit, &series));
        }
        html.push_str("<table class=\"trend\"><tr><th>session</th><th>started</th>");
        for (_, title) in TREND_MEASURES {
            let _ = write!(html, "<th>{}</th>", esc(title));
        }
        html.push_str("</tr>");
        for (id, started, m) in &points {
            let _ = write!(html, "<tr><td>{id}</td><td>{}</td>", esc(started));
            for (name, _) in TREND_MEASURES {
                let _ = write!(
                    html,
                    "<td class=\"v\">{}</td>",
                    value_of(m, name).map_or("-".into(), |v| format!("{v:.4}"))
                );
            }
            html.push_str("</tr>");
        }
        html.push_str("</table>");
    }
    if !skipped.is_empty() {
        html.push_str("<ul class=\"skipped\">");
        for (id, why) in &skipped {
            let _ = write!(html, "<li>session {id}: {}</li>", esc(why));
        }
        html.push_str("</ul>");
    }
    html
}

/// A small plot of one measure per session, in session order; the last point is this one.
pub(super) fn trend_plot(
    name: &str,
    title: &str,
    unit: &str,
    series: &[(String, Option<f64>)],
) -> String {
    let (w, h, pad) = (300.0, 140.0, 30.0);
    let vals: Vec<f64> = series.iter().filter_map(|s| s.1).collect();
    let lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if hi > lo {
        (lo, hi)
    } else {
        (lo - 1.0, lo + 1.0)
    };
    let n = series.len().max(2) as f64 - 1.0;
    let sx = |i: usize| pad + i as f64 / n * (w - 2.0 * pad);
    let sy = |v: f64| h - pad - (v - lo) / (hi - lo) * (h - 2.0 * pad);
    let mut svg = format!(
        "<svg class=\"trend\" id=\"trend-{}\" xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" \
height=\"{h}\" viewBox=\"0 0 {w} {h}\"><title>{} ({})</title><rect x=\"{pad}\" y=\"{pad}\" \
width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#999\"/><text x=\"{pad}\" y=\"16\" \
font-size=\"12\">{} ({})</text><text x=\"2\" y=\"{}\" font-size=\"10\">{hi:.3}</text><text \
x=\"2\" y=\"{}\" font-size=\"10\">{lo:.3}</text>",
        esc(name),
        esc(title),
        esc(unit),
        w - 2.0 * pad,
        h - 2.0 * pad,
        esc(title),
        esc(unit),
        pad + 4.0,
        h - pad
    );
    let mut d = String::new();
    for (i, (_, v)) in series.iter().enumerate() {
        if let Some(v) = v {
            let _ = write!(
                d,
                "{}{:.1},{:.1} ",
                if d.is_empty() { "M" } else { "L" },
                sx(i),
                sy(*v)
            );
        }
    }
    let _ = write!(
        svg,
        "<path d=\"{}\" fill=\"none\" stroke=\"#1f77b4\"/>",
        d.trim_end()
    );
    for (i, (id, v)) in series.iter().enumerate() {
        let last = i + 1 == series.len();
        if let Some(v) = v {
            let _ = write!(
                svg,
                "<circle class=\"point\" data-session=\"{}\" data-value=\"{v}\" cx=\"{:.1}\" \
cy=\"{:.1}\" r=\"3\" fill=\"{}\"/>",
                esc(id),
                sx(i),
                sy(*v),
                if last { "#d62728" } else { "#1f77b4" }
            );
        }
        let _ = write!(
            svg,
            "<text x=\"{:.1}\" y=\"{}\" font-size=\"10\" text-anchor=\"middle\">{}</text>",
            sx(i),
            h - pad + 12.0,
            esc(id)
        );
    }
    svg.push_str("</svg>");
    svg
}

/// The Chromium to print with: `SESC_CHROMIUM`, else `chromium` on PATH.
fn chromium() -> String {
    std::env::var("SESC_CHROMIUM").unwrap_or_else(|_| "chromium".into())
}

/// Prints `html` to `pdf` with headless Chromium.
fn print_pdf(html: &Path, pdf: &Path) -> CliResult<()> {
    let html = html
        .canonicalize()
        .map_err(|e| format!("{}: {e}", html.display()))?;
    let pdf_abs = match pdf.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(dir) => dir
            .canonicalize()
            .map_err(|e| format!("{}: {e}", dir.display()))?
            .join(pdf.file_name().unwrap_or_default()),
        None => std::env::current_dir()?.join(pdf),
    };
    let browser = chromium();
    // A PDF left from an earlier run must not pass for this one's.
    let _ = std::fs::remove_file(&pdf_abs);
    let out = std::process::Command::new(&browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--no-pdf-header-footer",
        ])
        .arg(format!("--print-to-pdf={}", pdf_abs.display()))
        .arg(format!("file://{}", html.display()))
        .output()
        .map_err(|e| {
            if e.kind() == std::io::ErrorKind::NotFound {
                format!(
                    "--pdf {}: needs Chromium, and `{browser}` is not on PATH (install the \
chromium package, as scripts/setup-debian.sh does, or set SESC_CHROMIUM)",
                    pdf.display()
                )
            } else {
                format!("--pdf {}: cannot run {browser}: {e}", pdf.display())
            }
        })?;
    let written = std::fs::read(&pdf_abs).unwrap_or_default();
    if !out.status.success() || !written.starts_with(b"%PDF") {
        return Err(format!(
            "--pdf {}: {browser} did not print the report ({}): {}",
            pdf.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        )
        .into());
    }
    Ok(())
}

/// The quality report's prediction in words, as a paragraph (empty for a profile without
/// one: the paper's method before issue 13).
fn expected_accuracy(e: &sesc::identify::EstimationReport) -> String {
    let Some(p) = e.predicted_validation_rmse_mm.filter(|p| p.is_finite()) else {
        return String::new();
    };
    let range = e
        .predicted_validation_rmse_range_mm
        .map_or(String::new(), |[lo, hi]| {
            format!(
                " (90 % range on a validation of {} postures: {lo:.1}–{hi:.1} mm)",
                sesc::identify::VALIDATION_POSTURES
            )
        });
    format!(
        "<p id=\"expected-accuracy\">Expected CoM error on postures the calibration did not \
         see: {p:.1} mm rms{range}.</p>"
    )
}
