//! The daemon's clinical checks, with the real binary, socket and store: another person's
//! stored profile is refused on their measured segment lengths, and the default log level says
//! what happened (sessions, states, calibration, shutdown).

mod server_support;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use serde_json::Value;
use server_support::daemon::{daemon_command, simulate, spawn_until_hello, Client, StderrDrain};

/// `sesc daemon` replaying `recording` as fast as possible into the store in `dir/state`.
struct Daemon {
    child: Child,
    socket: PathBuf,
    stderr: Option<StderrDrain>,
}

impl Daemon {
    fn start(dir: &Path, recording: &Path) -> Daemon {
        let socket = dir.join("sescd.sock");
        let config = dir.join("sescd.toml");
        std::fs::write(
            &config,
            format!(
                "[web]\nenabled = false\n[daemon]\nstate_dir = {:?}\n[server]\nsocket = {:?}\nwrite_timeout_s = 60.0\n\
                 [source]\nkind = \"replay\"\nreplay_path = {:?}\nspeed = 0.0\nstart_delay_s = 0.5\n",
                dir.join("state"),
                socket,
                recording
            ),
        )
        .unwrap();
        // the default log level: RUST_LOG unset
        let mut daemon = daemon_command(&config, None);
        daemon.stderr(Stdio::piped());
        let mut child = spawn_until_hello(daemon, &socket);
        // read all along: a full pipe would block the daemon
        let stderr = StderrDrain::start(&mut child);
        Daemon {
            child,
            socket,
            stderr,
        }
    }

    /// Everything on the state and com streams until the subject leaves.
    fn one_session(&self) -> Vec<Value> {
        let mut c = Client::connect(&self.socket);
        let mut seen = c.subscribe(&["state", "com"]);
        seen.extend(c.read_until(|m| m["type"] == "state" && m["state"] == "idle"));
        seen
    }

    /// Stops the daemon (SIGTERM); its stderr.
    fn stop(mut self) -> String {
        let ok = Command::new("kill")
            .args(["-s", "TERM", &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(ok.success());
        self.child.wait().unwrap();
        self.stderr.take().unwrap().finish()
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[test]
fn the_log_tells_each_session_and_another_bodys_stored_profile_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let calib = simulate(dir.path(), "calib.jsonl", 1, 1, 40);
    // Subject 2 on the board while the header (the operator's selection) says sim-1.
    let other = simulate(dir.path(), "other.jsonl", 3, 2, 8);
    let text = std::fs::read_to_string(&other).unwrap();
    let (header, rest) = text.split_once('\n').unwrap();
    let forged = dir.path().join("other-as-1.jsonl");
    std::fs::write(
        &forged,
        format!("{}\n{rest}", header.replace("sim-2", "sim-1")),
    )
    .unwrap();

    let daemon = Daemon::start(dir.path(), &calib);
    let seen = daemon.one_session();
    assert!(seen.iter().any(|m| m["state"] == "identified"));
    let log = daemon.stop();
    // The default log level tells the session's story, not its ticks.
    for line in [
        "subject sim-1: no profile yet",
        "session started at t = ",
        "state calibrating at t = ",
        "calibration: posture accepted (",
        "s): 1 posture (at least 12)",
        "state identified at t = ",
        "cond(D) = ",
        "state tracking at t = ",
        "session ended: subject sim-1 left after ",
        "state idle at t = ",
        "SIGTERM: stopping",
    ] {
        assert!(log.contains(line), "no {line:?} in the log:\n{log}");
    }
    let ticks = seen.iter().filter(|m| m["type"] == "com").count();
    assert!(
        log.lines().count() < 150,
        "{} log lines for {ticks} ticks:\n{log}",
        log.lines().count()
    );

    let daemon = Daemon::start(dir.path(), &forged);
    let seen = daemon.one_session();
    let err = daemon.stop();
    let refusal = seen
        .iter()
        .position(|m| {
            m["type"] == "state" && m["detail"].as_str().is_some_and(|d| d.contains("refused"))
        })
        .unwrap_or_else(|| {
            panic!(
                "no refusal in {:?}",
                seen.iter()
                    .filter(|m| m["type"] == "state")
                    .collect::<Vec<_>>()
            )
        });
    let detail = seen[refusal]["detail"].as_str().unwrap();
    assert!(
        detail.contains("sim-1") && detail.contains("in the profile"),
        "{detail}"
    );
    assert!(
        err.contains("refused subject sim-1's stored profile"),
        "{err}"
    );
    assert!(
        err.contains("subject sim-1: stored SESC profile found"),
        "{err}"
    );
    // After the refusal, the literature model; and no calibration under the wrong id.
    let after: Vec<&Value> = seen[refusal..]
        .iter()
        .filter(|m| m["type"] == "com")
        .collect();
    assert!(
        after.len() > 100,
        "{} com messages after the refusal",
        after.len()
    );
    assert!(after.iter().all(|c| c["literature"] == true));
    assert!(!seen.iter().any(|m| m["state"] == "calibrating"));
}
