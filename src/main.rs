//! `sesc`: the command-line tool. Each subcommand lives in its own file under `src/cli/`.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    let daemon = matches!(args.command, cli::Command::Daemon(_));
    cli::init_logging(args.verbose, daemon);
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("sesc: error: {e:#}");
            if e.is::<cli::QualityFailed>() {
                ExitCode::from(cli::QUALITY_FAILED_STATUS)
            } else {
                ExitCode::from(cli::ERROR_STATUS)
            }
        }
    }
}
