//! The daemon's state directory under operator mistakes (issue 12): a second daemon on the same
//! directory, same-second recordings, retention, file modes, readers of the store, and a
//! calibration cut short by a stop. The real binary, a real socket and store, in temporary
//! directories, fed by replayed simulated recordings.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::{json, Value};
use sesc::recording::RecordingReader;
use sesc::store::Store;

fn sesc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sesc"))
}

fn simulate(dir: &Path, name: &str, seed: u64, subject_seed: u64, postures: usize) -> PathBuf {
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

/// A configuration file replaying `recording` into `state_dir`, served on `socket`.
fn write_config(
    path: &Path,
    state_dir: &Path,
    socket: &Path,
    recording: &Path,
    speed: f64,
    extra_recording: &str,
) {
    std::fs::write(
        path,
        format!(
            "[daemon]\nstate_dir = {state_dir:?}\n[server]\nsocket = {socket:?}\nwrite_timeout_s = 60.0\n\
             [source]\nkind = \"replay\"\nreplay_path = {recording:?}\nspeed = {speed}\nstart_delay_s = 0.5\n\
             [recording]\nsessions = true\nflush_interval_s = 0.2\n{extra_recording}\n"
        ),
    )
    .unwrap();
}

struct Daemon {
    child: Child,
    socket: PathBuf,
}

impl Daemon {
    /// Starts `sesc daemon --config config` and waits for `socket` to appear.
    fn start(config: &Path, socket: &Path) -> Daemon {
        let _ = std::fs::remove_file(socket);
        let child = sesc()
            .args(["daemon", "--config"])
            .arg(config)
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let deadline = Instant::now() + Duration::from_secs(30);
        while !socket.exists() {
            assert!(
                Instant::now() < deadline,
                "the daemon did not create its socket"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        Daemon {
            child,
            socket: socket.to_path_buf(),
        }
    }

    fn connect(&self) -> Client {
        Client::connect(&self.socket)
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    fn signal(&self, sig: &str) {
        let ok = Command::new("kill")
            .args(["-s", sig, &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(ok.success());
    }

    /// SIGTERM and wait (generously) for exit 0.
    fn stop(mut self) {
        self.signal("TERM");
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                assert_eq!(status.code(), Some(0), "the daemon's exit");
                return;
            }
            assert!(Instant::now() < deadline, "the daemon did not stop");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn kill(mut self) {
        self.child.kill().unwrap();
        let _ = self.child.wait();
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

struct Client {
    stream: UnixStream,
    reader: BufReader<UnixStream>,
    next_id: u64,
}

impl Client {
    fn connect(socket: &Path) -> Client {
        let stream = UnixStream::connect(socket).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(60)))
            .unwrap();
        let reader = BufReader::new(stream.try_clone().unwrap());
        let mut c = Client {
            stream,
            reader,
            next_id: 1,
        };
        assert_eq!(c.recv().expect("hello")["type"], "hello");
        c
    }

    fn recv(&mut self) -> Option<Value> {
        let mut line = String::new();
        match self.reader.read_line(&mut line) {
            Ok(0) | Err(_) => None,
            Ok(_) => Some(serde_json::from_str(&line).unwrap()),
        }
    }

    fn request(&mut self, mut req: Value) -> (Value, Vec<Value>) {
        let id = self.next_id;
        self.next_id += 1;
        req["id"] = json!(id);
        self.stream
            .write_all(format!("{req}\n").as_bytes())
            .unwrap();
        let mut others = Vec::new();
        loop {
            let m = self.recv().expect("connection closed before the reply");
            if m["type"] == "reply" && m["id"] == json!(id) {
                return (m, others);
            }
            others.push(m);
        }
    }

    fn subscribe(&mut self, streams: &[&str]) -> Vec<Value> {
        let (r, others) = self.request(json!({"cmd": "subscribe", "streams": streams}));
        assert_eq!(r["ok"], true, "{r}");
        others
    }

    fn read_until(&mut self, mut stop: impl FnMut(&Value) -> bool) -> Vec<Value> {
        let mut all = Vec::new();
        while let Some(m) = self.recv() {
            let done = stop(&m);
            all.push(m);
            if done {
                return all;
            }
        }
        panic!("the connection closed first: {all:?}");
    }

    fn state(&mut self) -> String {
        let (r, _) = self.request(json!({"cmd": "status"}));
        r["result"]["state"].as_str().unwrap().to_string()
    }
}

/// Runs a second `sesc daemon` to completion (it must refuse at once).
fn run_to_exit(config: &Path) -> Output {
    let mut child = sesc()
        .args(["daemon", "--config"])
        .arg(config)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("the second daemon did not exit: it should have refused to start");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

fn files_in(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| d.map(|e| e.unwrap().path()).collect())
        .unwrap_or_default();
    v.sort();
    v
}

fn mode(path: &Path) -> u32 {
    std::fs::metadata(path).unwrap().permissions().mode() & 0o777
}

#[test]
fn a_second_daemon_on_the_same_state_directory_refuses_and_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let session = simulate(dir.path(), "session.jsonl", 3, 2, 10);
    let state = dir.path().join("state");
    let socket = dir.path().join("a.sock");
    let config = dir.path().join("a.toml");
    // real time: the session lasts a minute, long enough for three mistakes
    write_config(&config, &state, &socket, &session, 1.0, "");
    let daemon = Daemon::start(&config, &socket);
    let mut c = daemon.connect();
    c.subscribe(&["state"]);
    c.read_until(|m| m["type"] == "state" && m["state"] == "calibrating");
    let recordings = files_in(&state.join("recordings"));
    assert_eq!(recordings.len(), 1, "{recordings:?}");

    let refused = |out: Output, how: &str| {
        let e = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{how}: {e}");
        assert!(
            e.contains(&format!("another sescd (PID {})", daemon.pid()))
                && e.contains(&state.display().to_string()),
            "{how}: {e}"
        );
    };
    // 1. the same configuration again
    refused(run_to_exit(&config), "same configuration");
    // 2. another socket, the same state directory
    let other = dir.path().join("b.toml");
    write_config(
        &other,
        &state,
        &dir.path().join("b.sock"),
        &session,
        1.0,
        "",
    );
    refused(run_to_exit(&other), "another socket");
    assert!(!dir.path().join("b.sock").exists());
    // 3. the first one's socket file deleted by hand
    std::fs::remove_file(&socket).unwrap();
    refused(run_to_exit(&config), "socket file deleted");
    assert!(!socket.exists(), "the refused daemon bound the socket");

    // the first daemon never noticed: still in its session, on its one recording
    assert_ne!(c.state(), "idle", "the session should still be going");
    assert_eq!(files_in(&state.join("recordings")), recordings);
    drop(c);
    daemon.stop();

    let store = Store::open_read_only(&state.join("sescd.sqlite")).unwrap();
    let sessions = store.sessions(None).unwrap();
    assert_eq!(sessions.len(), 1, "{sessions:?}");
    let s = &sessions[0];
    assert!(
        s.ended_at.is_some() && !s.interrupted(),
        "the running daemon's session lost its summary: {s:?}"
    );
    let summary = s.summary.as_ref().unwrap();
    assert!(
        summary["recorded_records"].as_u64().unwrap() > 100,
        "{summary}"
    );
    let readable = RecordingReader::open(&recordings[0])
        .unwrap()
        .filter(|r| r.is_ok())
        .count() as u64;
    assert!(readable > 100, "{readable} records readable");
}
