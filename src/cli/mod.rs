//! Argument parsing and the shared pieces of the subcommands.

mod assessment_report;
mod assessments;
mod daemon;
mod devices;
mod export;
mod identify;
mod kinect;
mod metrics;
mod model_args;
mod replay;
mod report;
mod simulate;
mod store;
mod table;
mod validate;
mod watch;

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use clap::{Parser, Subcommand, ValueEnum};

use sesc::analysis::{stream_recording, RecordingSummary};
use sesc::literature::{BodyMeasurements, SkeletonSeries};
use sesc::model::Table;
use sesc::posture::{PostureDetection, StaticPostureDetector};
use sesc::profile::{Estimator, Profile};
use sesc::recording::{Header, Sex};
use sesc::settings::AnalysisSettings;

/// An error for the user: one message, printed as `sesc: error: …`.
pub type CliResult<T> = Result<T, Box<dyn std::error::Error>>;

/// `identify --strict` refused a weak identification: exit status [`QUALITY_FAILED_STATUS`].
#[derive(Debug)]
pub struct QualityFailed(pub String);

impl std::fmt::Display for QualityFailed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for QualityFailed {}

/// Exit status of an error (nothing done).
pub const ERROR_STATUS: u8 = 2;
/// Exit status of `identify --strict` when a parameter fails the quality limits.
pub const QUALITY_FAILED_STATUS: u8 = 3;

#[derive(Parser, Debug)]
#[command(
    name = "sesc",
    version,
    about = "Whole-body centre of mass from a Kinect skeleton and a Wii Balance Board",
    long_about = "Whole-body centre of mass (CoM) from a Kinect skeleton and a Wii Balance Board, \
with a subject-specific statically equivalent serial chain (SESC, González et al. 2014).\n\n\
A typical session:\n  \
1. record ~40 still postures of the subject on the board (or `sesc simulate` one),\n  \
2. `sesc identify calib.jsonl -o subject.json` finds the subject's SESC and shows its quality,\n  \
3. `sesc validate other.jsonl --profile subject.json --model winter` checks it on other postures,\n  \
4. `sesc replay session.jsonl --profile subject.json -o com.jsonl` gives the CoM at 15 Hz."
)]
pub struct Cli {
    /// More log output (-v: debug, -vv: trace). RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Identify a subject's SESC from calibration recordings and write a profile.
    Identify(identify::Args),
    /// Compute the CoM at 15 Hz for every valid tick of a recording.
    Replay(replay::Args),
    /// Compare estimated CoM with the measured CoP on a recording's static postures.
    Validate(validate::Args),
    /// Write a synthetic session of a simulated subject (with its true CoM).
    Simulate(simulate::Args),
    /// Run the live daemon (sources, 15 Hz pipeline, identification state machine, socket).
    Daemon(daemon::DaemonArgs),
    /// Configuration files.
    #[command(subcommand)]
    Config(daemon::ConfigCommand),
    /// The boards and cameras found, and their state.
    Devices,
    /// Record a live session from the devices in the recording format.
    Record(devices::RecordArgs),
    /// Follow the running daemon: its CoM, state, postures and calibration quality, live.
    Watch(watch::WatchArgs),
    /// Send one command to the running daemon and print its reply.
    Ctl(watch::CtlArgs),
    /// Write a synthetic Kinect depth recording (fakenect format) of a posed body.
    RenderFakenect(kinect::RenderArgs),
    /// Run the built-in depth tracker on a fakenect recording and write skeleton records.
    Track(kinect::TrackArgs),
    /// List the daemon's store (subjects, sessions), read-only: safe while the daemon runs.
    Store(store::StoreArgs),
    /// Posturography: the Quijoux et al. 2021 balance descriptors of a recording's window
    /// (CoP, or the CoM with --signal com), and the CoM measures.
    Metrics(metrics::Args),
    /// Export a recording's 15 Hz ticks (CoM, CoP, load, joints) as CSV, and its board stream.
    Export(export::Args),
    /// A self-contained HTML balance report of a recording's window (plots, measures, profile).
    Report(report::Args),
    /// A subject's guided assessments from the store, or one measure's trend (--measure).
    Assessments(assessments::Args),
}

/// Settings shared by the analysis commands.
#[derive(clap::Args, Debug, Clone)]
pub struct SettingsArgs {
    /// The daemon's TOML configuration (config/sescd.toml); its signal, static_posture,
    /// identification and camera sections are used. Defaults are the paper's.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

impl SettingsArgs {
    pub fn load(&self) -> CliResult<AnalysisSettings> {
        Ok(match &self.config {
            Some(p) => sesc::daemon::config::DaemonConfig::from_file(p)?.analysis(),
            None => AnalysisSettings::default(),
        })
    }
}

/// A literature model on the command line: a [`Table`], by its name (`--model deleva-male`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LiteratureChoice(pub Table);

const LITERATURE_CHOICES: [LiteratureChoice; Table::ALL.len()] = {
    let mut all = [LiteratureChoice(Table::Winter); Table::ALL.len()];
    let mut i = 0;
    while i < all.len() {
        all[i] = LiteratureChoice(Table::ALL[i]);
        i += 1;
    }
    all
};

impl ValueEnum for LiteratureChoice {
    fn value_variants<'a>() -> &'a [Self] {
        &LITERATURE_CHOICES
    }

    fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
        Some(clap::builder::PossibleValue::new(self.0.name()).help(self.0.description()))
    }
}

impl LiteratureChoice {
    /// The table's version for the recording's subject.
    pub fn table(self, sex: Option<Sex>, recording: &str) -> CliResult<Table> {
        let table = self.0.for_sex(sex);
        if table.needs_sex() {
            let versions: Vec<String> = table
                .versions()
                .map(|v| format!("--model {}", v.name()))
                .collect();
            return Err(format!(
                "{recording}: --model {} needs subject.sex in the header; use {}",
                table.name(),
                versions.join(" or ")
            )
            .into());
        }
        Ok(table)
    }
}

/// A recording processed and its static postures found, in one streaming pass that keeps no
/// tick (constant memory but for the skeleton values the literature models' medians need).
pub struct Analysed {
    pub name: String,
    /// The header, the camera pose, the marks and the record counts.
    pub processed: RecordingSummary,
    pub detection: PostureDetection,
    /// The skeletons' values, for [`estimators`].
    pub skeletons: SkeletonSeries,
    /// Each posture's ticks' poses (parallel to `detection.postures`), for the per-frame term
    /// of the CoM sd (`identify::FrameScatter`).
    pub posture_poses: Vec<Vec<sesc::body::BodyPose>>,
}

pub fn analyse(path: &Path, settings: &AnalysisSettings) -> CliResult<Analysed> {
    let rate_hz = settings.signal.rate_hz;
    let mut detector = StaticPostureDetector::new(&settings.static_posture, rate_hz);
    let mut postures = Vec::new();
    let mut skeletons = SkeletonSeries::default();
    let mut recent = sesc::identify::RecentPoses::default();
    let mut posture_poses = Vec::new();
    let processed = stream_recording(
        path,
        &settings.signal,
        settings.camera.pose_in_board,
        |tick| {
            if tick.pose.is_some() {
                skeletons.push(&tick.joints);
            }
            recent.push(tick.t, tick.pose.as_ref());
            if let Some(p) = detector.push(&tick) {
                posture_poses.push(recent.of(&p));
                postures.push(p);
            }
        },
    )?;
    if let Some(p) = detector.finish() {
        posture_poses.push(recent.of(&p));
        postures.push(p);
    }
    Ok(Analysed {
        name: path.display().to_string(),
        processed,
        detection: PostureDetection {
            postures,
            discarded_unloaded: detector.discarded_unloaded(),
            refused_windows: detector.refused_windows(),
        },
        skeletons,
        posture_poses,
    })
}

/// The segment lengths measured on a recording's skeletons (medians over its ticks with a pose).
pub fn measured_body(analysed: &Analysed) -> Option<BodyMeasurements> {
    analysed.skeletons.clone().measurements()
}

/// Refuses a profile that is not the recording's subject's (by id or by measured segment
/// lengths), unless `force`; then it only warns.
pub fn check_profile_subject(
    profile: &Profile,
    profile_path: &Path,
    analysed: &Analysed,
    force: bool,
) -> CliResult<()> {
    if profile.body.is_none() {
        eprintln!(
            "sesc: warning: {}: a version 1 profile, without the subject's segment lengths: \
cannot check that {} is this subject's (identify again to add them)",
            profile_path.display(),
            analysed.name
        );
    }
    let subject_id = analysed.processed.header.subject.id.as_deref();
    match profile.check_subject(subject_id, measured_body(analysed).as_ref()) {
        Ok(()) => Ok(()),
        Err(e) if force => {
            eprintln!(
                "sesc: warning: {} with the profile {} (--force): {e}",
                analysed.name,
                profile_path.display()
            );
            Ok(())
        }
        Err(e) => Err(format!(
            "{}: not this subject's profile for {}: {e}. Use the subject's own profile, or --force \
to use this one anyway",
            profile_path.display(),
            analysed.name
        )
        .into()),
    }
}

/// The estimators asked for: the profile's SESC first, then each literature model measured on
/// this recording's skeletons.
pub fn estimators(
    analysed: &Analysed,
    profile: Option<&Profile>,
    models: &[LiteratureChoice],
) -> CliResult<Vec<Estimator>> {
    estimators_for(
        &analysed.name,
        &analysed.processed.header,
        || analysed.skeletons.clone().measurements(),
        profile,
        models,
    )
}

/// [`estimators`] for a recording called `name` with this header; `body` measures its
/// skeletons (called only for a literature model).
pub fn estimators_for(
    name: &str,
    header: &Header,
    body: impl FnOnce() -> Option<BodyMeasurements>,
    profile: Option<&Profile>,
    models: &[LiteratureChoice],
) -> CliResult<Vec<Estimator>> {
    let mut out = Vec::new();
    if let Some(p) = profile {
        out.push(Estimator::from_profile(p));
    }
    if !models.is_empty() {
        let body = body().ok_or_else(|| {
            format!(
                "{name}: no skeleton with every joint the model needs, cannot measure segment lengths"
            )
        })?;
        for m in models {
            let table = m.table(header.subject.sex, name)?;
            let e = Estimator::literature(table, &body, header.subject.height_m)
                .map_err(|e| format!("{name}: {e}"))?;
            out.push(e);
        }
    }
    if out.is_empty() {
        let names: Vec<&str> = Table::ALL.iter().map(|t| t.name()).collect();
        return Err(format!("give --profile FILE or --model {}", names.join("|")).into());
    }
    Ok(out)
}

/// Logs to stderr: warnings by default, the daemon's milestones (sessions, states,
/// calibrations, shutdown) too for `sesc daemon`.
/// The daemon's configuration as the store-reading commands see it: `--config` (or the
/// defaults), with `--state-dir` in place of its `daemon.state_dir`.
pub fn daemon_config(
    config: Option<&Path>,
    state_dir: Option<&Path>,
) -> CliResult<sesc::daemon::config::DaemonConfig> {
    let overrides = sesc::daemon::run::Overrides {
        state_dir: state_dir.map(Path::to_path_buf),
        ..Default::default()
    };
    Ok(sesc::daemon::run::load_config(config, &overrides)?)
}

pub fn init_logging(verbose: u8, daemon: bool) {
    let default = match verbose {
        0 if daemon => "info",
        0 => "warn",
        1 => "debug",
        _ => "trace",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false)
        .try_init();
}

pub fn run(cli: Cli) -> CliResult<()> {
    match cli.command {
        Command::Identify(a) => identify::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Validate(a) => validate::run(a),
        Command::Simulate(a) => simulate::run(a),
        Command::Daemon(a) => daemon::run_daemon(a),
        Command::Config(c) => daemon::run_config(c),
        Command::Devices => devices::run_devices(),
        Command::Record(a) => devices::run_record(a),
        Command::Watch(a) => watch::run_watch(a),
        Command::Ctl(a) => watch::run_ctl(a),
        Command::RenderFakenect(a) => kinect::run_render(a),
        Command::Track(a) => kinect::run_track(a),
        Command::Store(a) => store::run_store(a),
        Command::Metrics(a) => metrics::run(a),
        Command::Export(a) => export::run(a),
        Command::Report(a) => report::run(a),
        Command::Assessments(a) => assessments::run(a),
    }
}
