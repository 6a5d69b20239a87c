//! `sesc`: the command-line tool. Each subcommand lives in its own file under `src/cli/`.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    let daemon = matches!(args.command, cli::Command::Daemon(_));
    cli::init_logging(args.verbose, daemon);
    if prints_to_a_pipe(&args.command) {
        die_quietly_on_a_closed_pipe();
    }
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

/// The commands whose output is a table or lines a user may pipe into `head`: the daemon and the
/// socket clients keep Rust's ignored SIGPIPE, so a closed socket is an error they report.
fn prints_to_a_pipe(command: &cli::Command) -> bool {
    !matches!(
        command,
        cli::Command::Daemon(_) | cli::Command::Watch(_) | cli::Command::Ctl(_)
    )
}

/// `sesc validate … | head` ends like any Unix filter when `head` exits, instead of panicking
/// in `println!` on EPIPE (Rust ignores SIGPIPE by default).
fn die_quietly_on_a_closed_pipe() {
    // SAFETY: restoring the default disposition of SIGPIPE, before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
