//! `sesc daemon` and `sesc config check`.

use std::path::PathBuf;

use std::sync::Arc;

use sesc::daemon::run::{load_config, run_with_report, Overrides};
use sesc::web::routes::ReportOf;

use super::CliResult;

#[derive(clap::Args, Debug)]
#[command(
    after_help = "Without --config the embedded defaults run the simulated subject (no device \
needed). Under systemd: systemd/sescd.service, docs/install.md. Watch it with `sesc watch`."
)]
pub struct DaemonArgs {
    /// The configuration file (config/sescd.toml documents every key).
    #[arg(long, value_name = "PATH")]
    pub config: Option<PathBuf>,
    /// Override daemon.state_dir (the store, tare, recordings).
    #[arg(long, value_name = "DIR")]
    pub state_dir: Option<PathBuf>,
    /// Override server.socket.
    #[arg(long, value_name = "PATH")]
    pub socket: Option<PathBuf>,
    /// Replay this recording instead of the configured source.
    #[arg(long, value_name = "REC")]
    pub replay: Option<PathBuf>,
    /// Override source.speed (replay and simulation; 0 = as fast as possible).
    #[arg(long)]
    pub speed: Option<f64>,
}

impl DaemonArgs {
    fn overrides(&self) -> Overrides {
        Overrides {
            state_dir: self.state_dir.clone(),
            socket: self.socket.clone(),
            replay: self.replay.clone(),
            speed: self.speed,
        }
    }
}

pub fn run_daemon(args: DaemonArgs) -> CliResult<()> {
    // The dashboard's session and assessment reports are `sesc report`'s, on this daemon's
    // store.
    let config = args.config.clone();
    let state_dir = args.state_dir.clone();
    let report: sesc::web::routes::ReportFn = Arc::new(move |of| {
        let (config, state_dir) = (config.as_deref(), state_dir.as_deref());
        match of {
            ReportOf::Session(id) => super::report::session_html(id, config, state_dir),
            ReportOf::Assessment(id) => super::report::assessment_html(id, config, state_dir),
        }
    });
    run_with_report(args.config.as_deref(), &args.overrides(), Some(report))?;
    Ok(())
}

#[derive(clap::Subcommand, Debug)]
pub enum ConfigCommand {
    /// Check a configuration file: unknown keys and bad values are reported with the key.
    Check {
        /// The TOML file to check (config/sescd.toml documents every key).
        #[arg(value_name = "FILE")]
        file: PathBuf,
    },
}

pub fn run_config(cmd: ConfigCommand) -> CliResult<()> {
    match cmd {
        ConfigCommand::Check { file } => {
            let c = load_config(Some(&file), &Overrides::default())?;
            let kinect = c.source.kind == sesc::daemon::config::SourceKind::Devices
                && c.source.skeleton == sesc::daemon::config::SkeletonChoice::Kinect;
            if kinect {
                // the forest is not loaded here (seconds); its files must be there, regular
                // files (a named pipe would hang the load) and readable
                c.kinect
                    .check_forest_files()
                    .map_err(|e| format!("{}: {e}", file.display()))?;
                for f in depth_tracker::Forest::files_in(&c.kinect.forest_dir) {
                    sesc::regular_file::open_regular(&f).map_err(|e| {
                        format!(
                            "{}: kinect.forest_dir: {}: {e} (docs/tracker.md says where to get the forest)",
                            file.display(),
                            f.display()
                        )
                    })?;
                }
            }
            println!(
                "{}: ok (source {}, socket {}, state {})",
                file.display(),
                serde_json::to_value(c.source.kind)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_string))
                    .unwrap_or_default(),
                c.server.socket.display(),
                c.daemon.state_dir.display()
            );
            Ok(())
        }
    }
}
