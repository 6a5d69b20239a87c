//! `sesc store`: what the daemon's store holds, read-only (`Store::open_read_only`): safe while
//! the daemon runs, it never marks the daemon's session interrupted nor migrates anything.

use std::path::PathBuf;

use sesc::store::{SessionRecord, Store};

use super::{table, CliResult};

#[derive(clap::Args, Debug)]
pub struct StoreArgs {
    #[command(subcommand)]
    pub list: StoreList,
    /// The daemon's configuration file: its daemon.state_dir holds the store.
    #[arg(long, value_name = "PATH", global = true)]
    pub config: Option<PathBuf>,
    /// The state directory (overrides --config; default /var/lib/sescd).
    #[arg(long, value_name = "DIR", global = true)]
    pub state_dir: Option<PathBuf>,
}

#[derive(clap::Subcommand, Debug)]
pub enum StoreList {
    /// The subjects the daemon knows, with their number of identifications.
    Subjects,
    /// Every session on the board, oldest first (or one subject's).
    Sessions {
        /// Only this subject's sessions.
        #[arg(long)]
        subject: Option<String>,
    },
}

fn state(s: &SessionRecord) -> String {
    if s.in_progress() {
        "in progress".into()
    } else if s.interrupted() {
        "interrupted".into()
    } else {
        "ended".into()
    }
}

pub fn run_store(args: StoreArgs) -> CliResult<()> {
    let config = super::daemon_config(args.config.as_deref(), args.state_dir.as_deref())?;
    let store = Store::open_read_only(&config.store_path())?;
    let out = match args.list {
        StoreList::Subjects => {
            let mut rows = Vec::new();
            for s in store.subjects()? {
                let n = store.identifications(&s.id)?.len();
                rows.push(vec![
                    s.id.clone(),
                    s.height_m.map_or("-".into(), |h| format!("{h:.2}")),
                    s.mass_kg.map_or("-".into(), |m| format!("{m:.1}")),
                    n.to_string(),
                ]);
            }
            table::render(
                &["subject", "height m", "mass kg", "identifications"],
                &rows,
            )
        }
        StoreList::Sessions { subject } => {
            let rows: Vec<Vec<String>> = store
                .sessions(subject.as_deref())?
                .iter()
                .map(|s| {
                    let recording = match (&s.recording, &s.recording_pruned_at) {
                        (None, _) => "-".to_string(),
                        (Some(r), None) => r.clone(),
                        (Some(r), Some(at)) => format!("{r} (pruned {at})"),
                    };
                    vec![
                        s.id.to_string(),
                        s.subject_id.clone().unwrap_or_else(|| "-".into()),
                        s.started_at.clone(),
                        state(s),
                        recording,
                    ]
                })
                .collect();
            table::render(
                &["session", "subject", "started", "state", "recording"],
                &rows,
            )
        }
    };
    print!("{out}");
    Ok(())
}
