//! The daemon as it runs: the real binary, a real Unix socket, a real SQLite store, in temporary
//! directories, fed by replayed simulated recordings.

mod server_support;

use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use serde_json::{json, Value};
use server_support::daemon::{
    assert_every_tick, daemon_command, output_within, sesc, signal, simulate, spawn_until_hello,
    Client, StderrDrain,
};
use sesc::recording::RecordingReader;
use sesc::store::Store;

struct Daemon {
    child: Child,
    socket: PathBuf,
    state_dir: PathBuf,
    /// Its stderr when piped, read all along (a full pipe would block the daemon); its tail
    /// is printed when a test fails.
    stderr: Option<StderrDrain>,
}

impl Daemon {
    /// Starts `sesc daemon` replaying `recording` with extra TOML lines in [source] and [recording].
    fn start(dir: &Path, recording: &Path, speed: f64, record_sessions: bool) -> Daemon {
        let sections = format!(
            "[source]\nkind = \"replay\"\nreplay_path = {recording:?}\nspeed = {speed}\n\
             start_delay_s = 0.5\n[recording]\nsessions = {record_sessions}\nflush_interval_s = 0.2\n"
        );
        Daemon::with_config(
            dir,
            "write_timeout_s = 60.0\n",
            &sections,
            Some("info"),
            Stdio::piped(),
        )
    }

    /// Starts `sesc daemon` in devices mode with `devices` (TOML lines) in `[source]` and
    /// `extra` (whole sections) after it, the log level unset, stderr to null.
    fn devices(dir: &Path, devices: &str, extra: &str) -> Daemon {
        let sections = format!("[source]\nkind = \"devices\"\n{devices}\n{extra}");
        Daemon::with_config(dir, "", &sections, None, Stdio::null())
    }

    /// Writes `dir/sescd.toml` (state and socket in `dir`, no dashboard, `server` lines in
    /// [server], then `sections`) and starts `sesc daemon` on it with `RUST_LOG` = `log`.
    fn with_config(
        dir: &Path,
        server: &str,
        sections: &str,
        log: Option<&str>,
        stderr: Stdio,
    ) -> Daemon {
        let socket = dir.join("sescd.sock");
        let state_dir = dir.join("state");
        let config = dir.join("sescd.toml");
        std::fs::write(
            &config,
            format!(
                "[web]\nenabled = false\n[daemon]\nstate_dir = {state_dir:?}\n[server]\n\
                 socket = {socket:?}\n{server}{sections}"
            ),
        )
        .unwrap();
        // spawn_until_hello removes a socket left by a killed daemon: it waits for the new one
        let mut daemon = daemon_command(&config, log);
        daemon.stderr(stderr);
        let mut child = spawn_until_hello(daemon, &socket);
        let stderr = StderrDrain::start(&mut child);
        Daemon {
            child,
            socket,
            state_dir,
            stderr,
        }
    }

    fn connect(&self) -> Client {
        let c = Client::connect(&self.socket);
        assert_eq!(c.hello["version"], 1);
        c
    }

    fn signal(&self, sig: &str) {
        signal(&self.child, sig);
    }

    /// Waits for the process to exit; its exit code.
    fn wait(mut self, limit: Duration) -> (Option<i32>, Duration) {
        let start = Instant::now();
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return (status.code(), start.elapsed());
            }
            if start.elapsed() > limit {
                let _ = self.child.kill();
                panic!(
                    "the daemon did not exit within {limit:?}; its stderr ends:\n{}",
                    self.stderr_tail()
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Daemon {
    fn stderr_tail(&self) -> String {
        self.stderr
            .as_ref()
            .map_or("(not piped)".into(), |s| s.tail(40))
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        if std::thread::panicking() {
            eprintln!("the daemon's stderr ends:\n{}", self.stderr_tail());
        }
    }
}

fn states(messages: &[Value]) -> Vec<String> {
    messages
        .iter()
        .filter(|m| m["type"] == "state")
        .map(|m| m["state"].as_str().unwrap().to_string())
        .collect()
}

#[test]
fn calibration_then_a_second_run_goes_straight_to_tracking_with_the_stored_profile() {
    let dir = tempfile::tempdir().unwrap();
    let calib = simulate(dir.path(), "calib.jsonl", 1, 1, 40);
    let second = simulate(dir.path(), "second.jsonl", 2, 1, 8);

    // first run: calibration from a replayed recording, as fast as possible
    let daemon = Daemon::start(dir.path(), &calib, 0.0, false);
    let mut client = daemon.connect();
    let mut seen = client.subscribe(&["state", "posture", "quality"]);
    seen.extend(client.read_until(|m| m["type"] == "state" && m["state"] == "idle"));
    assert_eq!(
        states(&seen),
        [
            "subject_present",
            "calibrating",
            "identified",
            "tracking",
            "idle"
        ]
    );
    let postures = seen.iter().filter(|m| m["type"] == "posture").count();
    // the stop rule decides from calibration.min_postures (12) on
    assert!(postures >= 12, "{postures} postures");
    let quality = seen.iter().rfind(|m| m["type"] == "quality").unwrap();
    assert_eq!(quality["segments"].as_array().unwrap().len(), 7);
    // the map-robust fit the gate passed: complete, its predicted rmse, every body parameter's
    // sd against its prior's
    assert_eq!(quality["complete"], true, "{quality}");
    assert_eq!(quality["suggestion"], "calibration complete", "{quality}");
    let predicted = quality["predicted_rmse_mm"].as_f64().unwrap();
    assert!(predicted > 0.0, "{quality}");
    // and its 90 % range around it
    let range: Vec<f64> = quality["predicted_rmse_range_mm"]
        .as_array()
        .map(|r| r.iter().filter_map(|v| v.as_f64()).collect())
        .unwrap_or_default();
    assert!(
        range.len() == 2 && range[0] < predicted && predicted < range[1],
        "{quality}"
    );
    for s in quality["segments"].as_array().unwrap() {
        let r = s["sd_ratio_to_prior"].as_f64().unwrap();
        assert!(r > 0.0 && r <= 0.98, "{s}");
    }
    let (status, _) = client.request(json!({"cmd": "status"}));
    assert_eq!(status["result"]["has_profile"], true);
    daemon.signal("TERM");
    let state_dir = daemon.state_dir.clone();
    let (code, took) = daemon.wait(Duration::from_secs(5));
    assert_eq!(code, Some(0));
    assert!(took < Duration::from_secs(2), "SIGTERM took {took:?}");

    let store = Store::open(&state_dir.join("sescd.sqlite")).unwrap();
    let (_, profile) = store
        .latest_profile("sim-1")
        .unwrap()
        .expect("a stored profile");
    // the default estimator, map-robust: the reduced SESC, the board offset and the 12
    // trunk-orientation terms, with a prior
    assert_eq!(profile.parameters.len(), 21);
    assert!(profile.model.board_offset && profile.model.trunk_terms);
    assert!(profile.report.estimation.prior.is_some());
    let sessions = store.sessions(Some("sim-1")).unwrap();
    assert_eq!(sessions.len(), 1);
    assert!(sessions[0].ended_at.is_some());
    drop(store);

    // second run of the same subject, same store: straight to tracking with the SESC
    let daemon = Daemon::start(dir.path(), &second, 0.0, false);
    let mut client = daemon.connect();
    let mut seen = client.subscribe(&["state", "com"]);
    seen.extend(client.read_until(|m| m["type"] == "state" && m["state"] == "idle"));
    assert_eq!(states(&seen), ["subject_present", "tracking", "idle"]);
    let coms: Vec<&Value> = seen.iter().filter(|m| m["type"] == "com").collect();
    assert!(coms.len() > 300, "{} com messages", coms.len());
    assert!(coms
        .iter()
        .all(|c| c["model"] == "sesc" && c["literature"] == false));
}

#[test]
fn bad_and_stuck_clients_do_not_disturb_a_good_one() {
    let dir = tempfile::tempdir().unwrap();
    let session = simulate(dir.path(), "session.jsonl", 3, 2, 10);
    // speed 6: ~60 s of session in ~10 s, com at 90 messages/s
    let daemon = Daemon::start(dir.path(), &session, 6.0, false);
    let mut good = daemon.connect();
    // a client that subscribes to everything and never reads
    let mut stuck = daemon.connect();
    stuck.send_raw(
        b"{\"id\":1,\"cmd\":\"subscribe\",\"streams\":[\"com\",\"cop\",\"raw\",\"state\"]}\n",
    );
    // a client that sends garbage, gets error replies and stays connected
    let mut noisy = daemon.connect();
    let (r, _) = noisy.request(json!({"cmd": "fly"}));
    assert_eq!(r["ok"], false);
    assert_eq!(r["error"]["code"], "unknown_command");
    noisy.send_raw(b"this is not json\n");
    let bad = noisy.recv().unwrap();
    assert_eq!(bad["type"], "reply");
    assert_eq!(bad["error"]["code"], "bad_request");
    let (r, _) = noisy.request(json!({"cmd": "set_model", "model": "sesc"}));
    assert_eq!(
        r["error"]["code"], "wrong_state",
        "no profile for this subject yet: {r}"
    );
    // and one that sends an oversized line: only it is closed
    let mut huge = daemon.connect();
    huge.send_raw(&vec![b'x'; 100_000]);
    huge.send_raw(b"\n");
    let last = huge.read_until(|_| false);
    assert!(
        last.iter()
            .all(|m| m["type"] == "bye" || m["type"] == "reply"),
        "{last:?}"
    );

    let mut seen = good.subscribe(&["com", "state"]);
    seen.extend(good.read_until(|m| m["type"] == "state" && m["state"] == "idle"));
    // every tick, in order: consecutive 15 Hz ticks (the skeleton has stalls, which are gaps)
    assert_every_tick(&seen, 500);
    // the noisy client still works
    let (r, _) = noisy.request(json!({"cmd": "status"}));
    assert_eq!(r["ok"], true);
    // the stuck client, reading at last, is told what it lost
    let mut dropped = 0;
    while let Some(m) = stuck.recv() {
        if m["type"] == "dropped" {
            dropped += m["count"].as_u64().unwrap();
            break;
        }
    }
    assert!(
        dropped > 0,
        "the stuck client should have lost its oldest messages"
    );
}

#[test]
fn sigkill_mid_session_leaves_the_store_and_the_recording_readable() {
    let dir = tempfile::tempdir().unwrap();
    let calib = simulate(dir.path(), "calib.jsonl", 1, 1, 40);
    let session = simulate(dir.path(), "session.jsonl", 4, 1, 12);
    // a profile first
    let daemon = Daemon::start(dir.path(), &calib, 0.0, false);
    let mut c = daemon.connect();
    c.subscribe(&["state"]);
    c.read_until(|m| m["type"] == "state" && m["state"] == "idle");
    daemon.signal("TERM");
    let state_dir = daemon.state_dir.clone();
    assert_eq!(daemon.wait(Duration::from_secs(5)).0, Some(0));

    // a recorded tracking session, killed in the middle
    let mut daemon = Daemon::start(dir.path(), &session, 4.0, true);
    let mut c = daemon.connect();
    c.subscribe(&["state"]);
    c.read_until(|m| m["type"] == "state" && m["state"] == "tracking");
    std::thread::sleep(Duration::from_millis(1500));
    daemon.child.kill().unwrap(); // SIGKILL
    let _ = daemon.child.wait();
    drop(daemon);

    let store = Store::open(&state_dir.join("sescd.sqlite")).unwrap();
    assert_eq!(store.integrity_check().unwrap(), "ok");
    assert!(
        store.latest_profile("sim-1").unwrap().is_some(),
        "the profile survived"
    );
    let sessions = store.sessions(Some("sim-1")).unwrap();
    assert_eq!(sessions.len(), 2);
    assert!(sessions[0].ended_at.is_some());
    assert!(
        sessions[1].interrupted(),
        "the killed session is marked: {:?}",
        sessions[1]
    );
    let recording = sessions[1]
        .recording
        .clone()
        .expect("the session was recorded");
    drop(store);
    let reader = RecordingReader::open(Path::new(&recording)).unwrap();
    let records = reader.filter(|r| r.is_ok()).count();
    assert!(records > 1000, "{records} records readable");

    // restart: the profile is there and the subject is tracked with it at once
    let daemon = Daemon::start(dir.path(), &session, 0.0, false);
    let mut c = daemon.connect();
    let mut seen = c.subscribe(&["state"]);
    seen.extend(c.read_until(|m| m["type"] == "state" && m["state"] == "tracking"));
    assert_eq!(states(&seen), ["subject_present", "tracking"]);
}

#[test]
fn the_config_check_names_bad_keys() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[presence]\nmin_load_kg = 20.0\nenter = 2\n").unwrap();
    let out = sesc().args(["config", "check"]).arg(&bad).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("bad.toml") && e.contains("enter"), "{e}");
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sescd.toml");
    let out = sesc()
        .args(["config", "check"])
        .arg(&shipped)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // devices with the Kinect: the forest's files must be there
    let kinect = dir.path().join("kinect.toml");
    std::fs::write(
        &kinect,
        format!(
            "[source]\nkind = \"devices\"\n[kinect]\nforest_dir = {:?}\n",
            dir.path().join("no-forest")
        ),
    )
    .unwrap();
    let out = sesc()
        .args(["config", "check"])
        .arg(&kinect)
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{e}");
    assert!(
        e.contains("kinect.forest_dir") && e.contains("forest1-tree_20.txt.bz2"),
        "{e}"
    );
}

#[test]
fn devices_mode_streams_the_emulated_board_through_the_driver() {
    // source.kind = "devices" with the driver's emulated board: real driver code, real
    // daemon, real socket; no skeleton, so the state stays idle while the CoP streams.
    let dir = tempfile::tempdir().unwrap();
    let daemon = Daemon::devices(dir.path(), "board = \"emulated\"\nskeleton = \"none\"", "");
    let mut c = daemon.connect();
    // the hello came before the board's session was simulated (on the board's thread): the
    // source is `loading` until it is, then `connected` (8.7 s in a debug build here; beside
    // the other daemon tests no CoP came within one 60 s read: the deadline is a hang guard)
    let deadline = Instant::now() + Duration::from_secs(300);
    loop {
        let (status, _) = c.request(json!({"cmd": "status"}));
        let board = status["result"]["sources"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["source"] == "board")
            .cloned();
        if let Some(b) = board {
            match b["state"].as_str() {
                Some("loading") => assert!(
                    b["detail"]
                        .as_str()
                        .unwrap()
                        .contains("simulating the emulated board's session"),
                    "{b}"
                ),
                Some("connected") => break,
                _ => panic!("the board is neither loading nor connected: {b}"),
            }
        }
        assert!(
            Instant::now() < deadline,
            "the board is not connected: {status}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    c.subscribe(&["cop"]);
    // the simulated board starts empty (~2 s) then the subject's ~91 kg: wait for a load
    let cops =
        c.read_until(|m| m["type"] == "cop" && m["load_kg"].as_f64().is_some_and(|l| l > 50.0));
    let loaded = cops.last().unwrap();
    let cop = loaded["cop_board_mm"]
        .as_array()
        .expect("a CoP once loaded");
    assert!(
        cop[0].as_f64().unwrap().abs() < 150.0 && cop[1].as_f64().unwrap().abs() < 100.0,
        "{loaded}"
    );
    // ticks are 1/15 s apart on the daemon's monotonic clock
    let more = c.read_until({
        let mut n = 0;
        move |m| {
            n += (m["type"] == "cop") as usize;
            n >= 30
        }
    });
    let ts: Vec<f64> = more
        .iter()
        .filter(|m| m["type"] == "cop")
        .map(|m| m["t"].as_f64().unwrap())
        .collect();
    for w in ts.windows(2) {
        assert!(((w[1] - w[0]) * 15.0 - 1.0).abs() < 1e-6, "{ts:?}");
    }
    let (status, _) = c.request(json!({"cmd": "status"}));
    let sources = status["result"]["sources"].as_array().unwrap();
    assert!(
        sources
            .iter()
            .any(|s| s["source"] == "board" && s["connected"] == true),
        "{status}"
    );
    assert_eq!(status["result"]["state"], "idle");
    // the emulated board has nobody on it yet or again; a tare request reaches the driver
    let (r, _) = c.request(json!({"cmd": "tare"}));
    assert_eq!(r["ok"], true, "{r}");
    // the driver answers: tared, or refused because the simulated subject stands on it
    let deadline = Instant::now() + Duration::from_secs(8);
    loop {
        let (status, _) = c.request(json!({"cmd": "status"}));
        let detail = status["result"]["sources"][0]["detail"]
            .as_str()
            .unwrap_or("")
            .to_string();
        if detail.contains("tare") {
            break;
        }
        assert!(Instant::now() < deadline, "no tare outcome: {status}");
        std::thread::sleep(Duration::from_millis(200));
    }
    daemon.signal("TERM");
    assert_eq!(daemon.wait(Duration::from_secs(5)).0, Some(0));
}

#[test]
fn a_forest_file_that_is_a_named_pipe_is_refused_at_once_by_the_check_and_the_daemon() {
    let dir = tempfile::tempdir().unwrap();
    let forest = dir.path().join("forest");
    std::fs::create_dir(&forest).unwrap();
    let first = forest.join("forest1-tree_20.txt.bz2");
    let made = std::process::Command::new("mkfifo")
        .arg(&first)
        .status()
        .unwrap();
    assert!(made.success(), "mkfifo {}", first.display());
    for f in ["forest2-tree_20.txt.bz2", "forest3-tree_20.txt.bz2"] {
        std::fs::write(forest.join(f), b"").unwrap();
    }
    let config = dir.path().join("sescd.toml");
    std::fs::write(
        &config,
        format!(
            "[web]\nenabled = false\n[daemon]\nstate_dir = {:?}\n[server]\nsocket = {:?}\n\
             [source]\nkind = \"devices\"\nboard = \"none\"\nskeleton = \"kinect\"\n\
             [kinect]\nforest_dir = {forest:?}\n",
            dir.path().join("state"),
            dir.path().join("sescd.sock"),
        ),
    )
    .unwrap();
    let mut check = sesc();
    check.args(["config", "check"]).arg(&config);
    let daemon = daemon_command(&config, None);
    // a named pipe opened for reading would wait for a writer: a hang guard
    for (what, out) in [
        (
            "config check",
            output_within(check, Duration::from_secs(60)),
        ),
        ("daemon", output_within(daemon, Duration::from_secs(60))),
    ] {
        let e = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{what}: {e}");
        assert!(
            e.contains("kinect.forest_dir")
                && e.contains(&first.display().to_string())
                && e.contains("named pipe (FIFO), not a regular file"),
            "{what}: {e}"
        );
    }
}

#[test]
fn clients_get_their_hello_and_a_forest_that_does_not_load_stops_only_the_kinect() {
    // the forest's files are there but the first is not a forest: the daemon starts and greets
    // (the load runs on the Kinect's thread), and the load's failure is the source's, not the
    // daemon's
    let dir = tempfile::tempdir().unwrap();
    let forest = dir.path().join("forest");
    std::fs::create_dir(&forest).unwrap();
    let first = forest.join("forest1-tree_20.txt.bz2");
    std::fs::write(&first, b"not a forest").unwrap();
    for f in ["forest2-tree_20.txt.bz2", "forest3-tree_20.txt.bz2"] {
        std::fs::write(forest.join(f), b"").unwrap();
    }
    let daemon = Daemon::devices(
        dir.path(),
        "board = \"none\"\nskeleton = \"kinect\"",
        &format!("[kinect]\nforest_dir = {forest:?}\n"),
    );
    let mut c = daemon.connect();
    let kinect = |c: &mut Client| {
        let (r, _) = c.request(json!({"cmd": "status"}));
        r["result"]["sources"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["source"] == "kinect")
            .cloned()
    };
    // the source's thread announces the load on its first poll (the source's own unit test
    // sees `loading` first), then fails: the source says why and stops, the daemon goes on
    let deadline = Instant::now() + Duration::from_secs(60);
    let failed = loop {
        if let Some(k) = kinect(&mut c) {
            if k["state"] != "loading" {
                break k;
            }
            assert!(
                k["detail"]
                    .as_str()
                    .unwrap()
                    .contains("loading the body-part forest"),
                "{k}"
            );
        }
        assert!(
            Instant::now() < deadline,
            "no failed kinect entry in status"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_eq!(failed["state"], "disconnected", "{failed}");
    assert_eq!(failed["connected"], false, "{failed}");
    let detail = failed["detail"].as_str().unwrap();
    assert!(
        detail.contains("kinect.forest_dir") && detail.contains("forest1-tree_20.txt.bz2"),
        "{failed}"
    );
    assert_eq!(c.state(), "idle");
}
