//! The real `sesc daemon` replaying a simulated recording, for the attack tests: spawned with
//! extra `[server]` lines, ready once a connection gets its hello.

use std::io::{BufRead, BufReader};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

pub fn sesc() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sesc"));
    c.env_remove("SESC_SOCKET");
    c
}

/// `sesc simulate` into `dir/name`.
pub fn simulate(dir: &Path, name: &str, seed: u64, subject_seed: u64, postures: usize) -> PathBuf {
    let path = dir.join(name);
    let out = sesc()
        .args(["simulate", "--seed", &seed.to_string()])
        .args(["--subject-seed", &subject_seed.to_string()])
        .args(["--postures", &postures.to_string(), "-o"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    path
}

/// Waits until a connection to `socket` gets its hello: the file appears at `bind`, before the
/// daemon accepts, so its existence alone is not readiness.
pub fn wait_for_hello(socket: &Path, child: &mut Child) {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the daemon exited before listening: {status}");
        }
        if let Ok(s) = UnixStream::connect(socket) {
            s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
            let mut line = String::new();
            if BufReader::new(s).read_line(&mut line).is_ok()
                && serde_json::from_str::<Value>(&line).is_ok_and(|v| v["type"] == "hello")
            {
                return;
            }
        }
        assert!(Instant::now() < deadline, "the daemon never said hello");
        std::thread::sleep(Duration::from_millis(20));
    }
}

pub struct Daemon {
    pub child: Child,
    pub socket: PathBuf,
}

impl Daemon {
    /// Replays `recording` at `speed` with `server` (TOML lines) added to `[server]`.
    pub fn start(dir: &Path, recording: &Path, speed: f64, server: &str) -> Daemon {
        let socket = dir.join("sescd.sock");
        let config = dir.join("sescd.toml");
        std::fs::write(
            &config,
            format!(
                "[daemon]\nstate_dir = {:?}\n[server]\nsocket = {:?}\n{server}\n\
                 [source]\nkind = \"replay\"\nreplay_path = {:?}\nspeed = {speed}\n\
                 start_delay_s = 1.0\n",
                dir.join("state"),
                socket,
                recording
            ),
        )
        .unwrap();
        let mut child = sesc()
            .args(["daemon", "--config"])
            .arg(&config)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        wait_for_hello(&socket, &mut child);
        Daemon { child, socket }
    }

    /// The daemon's resident memory (VmRSS), in KiB.
    pub fn rss_kib(&self) -> u64 {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())).unwrap();
        status
            .lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
            .expect("VmRSS in /proc/PID/status")
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Checks that a good client got every tick of `com`: no `dropped`, times increasing, and the
/// steps between them one 15 Hz tick (the simulated skeleton has a few stalls, which are gaps
/// in the data, not in the delivery).
pub fn assert_every_tick(seen: &[Value]) {
    assert!(
        !seen.iter().any(|m| m["type"] == "dropped"),
        "the good client lost messages"
    );
    let ticks: Vec<f64> = seen
        .iter()
        .filter(|m| m["type"] == "com")
        .map(|m| m["t"].as_f64().unwrap())
        .collect();
    assert!(ticks.len() > 300, "{} ticks", ticks.len());
    let steps: Vec<i64> = ticks
        .windows(2)
        .map(|w| ((w[1] - w[0]) * 15.0).round() as i64)
        .collect();
    assert!(steps.iter().all(|&s| s >= 1), "ticks out of order");
    let consecutive = steps.iter().filter(|&&s| s == 1).count();
    assert!(
        consecutive as f64 > 0.97 * steps.len() as f64,
        "{consecutive} of {} steps are one tick",
        steps.len()
    );
}
