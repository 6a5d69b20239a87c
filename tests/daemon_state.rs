//! The daemon's state directory under operator mistakes (issue 12): a second daemon on the same
//! directory, same-second recordings, retention, file modes, readers of the store, and a
//! calibration cut short by a stop. The real binary, a real socket and store, in temporary
//! directories, fed by replayed simulated recordings.

mod server_support;

use std::collections::BTreeMap;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use serde_json::{json, Value};
use server_support::daemon::{
    daemon_command, output_within, sesc, signal, simulate, spawn_until_hello, Client,
};
use sesc::recording::RecordingReader;
use sesc::store::Store;

/// The simulated recording of session `seed`, subject `subject_seed`, `postures` holds, made
/// once per test process and shared by the tests (the daemons only read it): `sesc simulate`
/// takes seconds in a debug build, and the tests made the same three sessions ten times.
/// In `CARGO_TARGET_TMPDIR`, one directory per process; those of processes gone are removed.
fn recording(seed: u64, subject_seed: u64, postures: usize) -> PathBuf {
    type Cells = BTreeMap<(u64, u64, usize), Arc<OnceLock<PathBuf>>>;
    static CELLS: Mutex<Cells> = Mutex::new(BTreeMap::new());
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    let dir = DIR.get_or_init(|| {
        let parent = Path::new(env!("CARGO_TARGET_TMPDIR"));
        for old in files_in(parent) {
            let pid = old
                .file_name()
                .and_then(|n| n.to_str())
                .and_then(|n| n.strip_prefix("daemon_state-"));
            if pid.is_some_and(|pid| !Path::new("/proc").join(pid).exists()) {
                let _ = std::fs::remove_dir_all(&old);
            }
        }
        let dir = parent.join(format!("daemon_state-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    });
    let key = (seed, subject_seed, postures);
    let cell = CELLS.lock().unwrap().entry(key).or_default().clone();
    cell.get_or_init(|| {
        let name = format!("session-{seed}-{subject_seed}-{postures}.jsonl");
        simulate(dir, &name, seed, subject_seed, postures)
    })
    .clone()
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
            "[web]\nenabled = false\n[daemon]\nstate_dir = {state_dir:?}\n[server]\nsocket = {socket:?}\nwrite_timeout_s = 60.0\n\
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
    /// Writes `config` (see `write_config`, no extra lines) and starts the daemon on it.
    fn replay(
        config: &Path,
        state_dir: &Path,
        socket: &Path,
        recording: &Path,
        speed: f64,
    ) -> Daemon {
        write_config(config, state_dir, socket, recording, speed, "");
        Daemon::start(config, socket)
    }

    /// Starts `sesc daemon --config config` and waits for its hello on `socket`.
    fn start(config: &Path, socket: &Path) -> Daemon {
        let mut daemon = daemon_command(config, Some("info"));
        daemon.stderr(Stdio::null());
        let child = spawn_until_hello(daemon, socket);
        Daemon {
            child,
            socket: socket.to_path_buf(),
        }
    }

    fn connect(&self) -> Client {
        Client::connect(&self.socket)
    }

    /// A client subscribed to `state` once the daemon says `calibrating`.
    fn calibrating(&self) -> Client {
        let mut c = self.connect();
        c.subscribe(&["state"]);
        c.wait_for_state("calibrating");
        c
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    fn signal(&self, sig: &str) {
        signal(&self.child, sig);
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

/// Runs a second `sesc daemon` to completion (it must refuse at once).
fn run_to_exit(config: &Path) -> Output {
    let mut daemon = sesc();
    daemon.args(["daemon", "--config"]).arg(config);
    // a daemon that did not refuse would run on: the limit ends it, with its stderr's tail
    output_within(daemon, Duration::from_secs(60))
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
    let session = recording(3, 2, 10);
    let state = dir.path().join("state");
    let socket = dir.path().join("a.sock");
    let config = dir.path().join("a.toml");
    // real time: the session lasts a minute, long enough for three mistakes
    let daemon = Daemon::replay(&config, &state, &socket, &session, 1.0);
    let mut c = daemon.calibrating();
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

/// Starts the daemon under `umask 000`, so every mode it ends up with is one it set itself.
fn start_with_umask_000(config: &Path, socket: &Path) -> Daemon {
    let mut daemon = Command::new("sh");
    daemon
        .args(["-c", "umask 000; exec \"$0\" daemon --config \"$1\""])
        .arg(env!("CARGO_BIN_EXE_sesc"))
        .arg(config)
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    let child = spawn_until_hello(daemon, socket);
    Daemon {
        child,
        socket: socket.to_path_buf(),
    }
}

#[test]
fn health_data_gets_0750_and_0640_whatever_the_umask() {
    let dir = tempfile::tempdir().unwrap();
    let session = recording(3, 2, 10);
    let state = dir.path().join("state");
    let socket = dir.path().join("s.sock");
    let config = dir.path().join("s.toml");
    write_config(&config, &state, &socket, &session, 4.0, "");
    let daemon = start_with_umask_000(&config, &socket);
    let c = daemon.calibrating();
    // the daemon is writing: the WAL and its index exist now
    let db = state.join("sescd.sqlite");
    let recordings = files_in(&state.join("recordings"));
    assert_eq!(recordings.len(), 1);
    assert_eq!(mode(&state), 0o750, "state directory");
    assert_eq!(
        mode(&state.join("recordings")),
        0o750,
        "recordings directory"
    );
    for f in [
        db.clone(),
        state.join("sescd.sqlite-wal"),
        state.join("sescd.sqlite-shm"),
        state.join("sescd.lock"),
        recordings[0].clone(),
    ] {
        assert_eq!(mode(&f), 0o640, "{}", f.display());
    }
    drop(c);
    daemon.stop();
    assert_eq!(mode(&db), 0o640);
}

#[test]
fn recordings_started_in_the_same_second_get_their_own_files() {
    let dir = tempfile::tempdir().unwrap();
    let session = recording(3, 2, 10);
    let state = dir.path().join("state");
    let socket = dir.path().join("r.sock");
    let config = dir.path().join("r.toml");
    std::fs::write(
        &config,
        format!(
            "[web]\nenabled = false\n[daemon]\nstate_dir = {state:?}\n[server]\nsocket = {socket:?}\n\
             [source]\nkind = \"replay\"\nreplay_path = {session:?}\nspeed = 1.0\nstart_delay_s = 0.5\n\
             [recording]\nflush_interval_s = 0.2\n"
        ),
    )
    .unwrap();
    let daemon = Daemon::start(&config, &socket);
    let mut c = daemon.connect();
    let mut paths = Vec::new();
    for _ in 0..4 {
        let (r, _) = c.request(json!({"cmd": "start_recording"}));
        assert_eq!(r["ok"], true, "{r}");
        let (r, _) = c.request(json!({"cmd": "stop_recording"}));
        assert_eq!(r["ok"], true, "{r}");
        paths.push(PathBuf::from(r["result"]["recording"].as_str().unwrap()));
    }
    let mut distinct = paths.clone();
    distinct.sort();
    distinct.dedup();
    assert_eq!(distinct.len(), 4, "{paths:?}");
    for p in &paths {
        // each still starts with its own header: none was truncated by the next
        RecordingReader::open(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    }
    assert_eq!(files_in(&state.join("recordings")).len(), 4);
    drop(c);
    daemon.stop();
}

#[test]
fn retention_deletes_old_and_excess_recordings_never_the_current_one_and_keeps_the_sessions() {
    let dir = tempfile::tempdir().unwrap();
    let session = recording(3, 2, 10);
    let state = dir.path().join("state");
    let recordings = state.join("recordings");
    std::fs::create_dir_all(&recordings).unwrap();
    // three earlier recordings: one 100 days old, two recent of 40 kB each; the store names one
    let now = std::time::SystemTime::now();
    let day = Duration::from_secs(86_400);
    let old = recordings.join("session-20260101T000000Z-sim-2.jsonl");
    let recent_a = recordings.join("session-20261201T000000Z-sim-2.jsonl");
    let recent_b = recordings.join("session-20261202T000000Z-sim-2.jsonl");
    let unrelated = recordings.join("notes.txt");
    for (p, age) in [(&old, 100 * day), (&recent_a, 2 * day), (&recent_b, day)] {
        std::fs::write(p, vec![b'x'; 40_000]).unwrap();
        std::fs::File::options()
            .write(true)
            .open(p)
            .unwrap()
            .set_modified(now - age)
            .unwrap();
    }
    std::fs::write(&unrelated, "kept: not a recording").unwrap();
    {
        let mut store = Store::open(&state.join("sescd.sqlite")).unwrap();
        let id = store
            .start_session(Some("sim-2"), "2026-01-01T00:00:00Z", old.to_str())
            .unwrap();
        store
            .end_session(id, "2026-01-01T00:10:00Z", &json!({"ticks": 1}))
            .unwrap();
    }
    // 0.0001 GB = 100 kB: the two recent ones and the live recording do not all fit
    let socket = dir.path().join("p.sock");
    let config = dir.path().join("p.toml");
    write_config(
        &config,
        &state,
        &socket,
        &session,
        1.0,
        "max_age_days = 30\nmax_total_gb = 0.0001\n",
    );
    let daemon = Daemon::start(&config, &socket);
    let mut c = daemon.calibrating();
    let deadline = Instant::now() + Duration::from_secs(60);
    while old.exists() {
        assert!(
            Instant::now() < deadline,
            "the old recording was not pruned"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    // at start: the old one by age; 80 kB of recent ones fit. Stopping the live recording
    // (with the session) prunes again: the oldest recent one goes once the total is over.
    let (status, _) = c.request(json!({"cmd": "status"}));
    let live = PathBuf::from(status["result"]["recording"].as_str().unwrap());
    assert!(recent_a.exists() && recent_b.exists() && live.exists());
    drop(c);
    daemon.stop();
    assert!(live.exists(), "the recording just made is never pruned");
    assert!(unrelated.exists());
    let live_bytes = std::fs::metadata(&live).unwrap().len();
    if live_bytes + 80_000 > 100_000 {
        assert!(!recent_a.exists(), "the oldest recent one was not pruned");
    }
    let store = Store::open_read_only(&state.join("sescd.sqlite")).unwrap();
    let sessions = store.sessions(None).unwrap();
    assert_eq!(sessions.len(), 2, "{sessions:?}");
    assert_eq!(sessions[0].recording.as_deref(), old.to_str());
    assert!(
        sessions[0].recording_pruned_at.is_some(),
        "the session row notes the pruning: {:?}",
        sessions[0]
    );
    assert!(sessions[1].recording_pruned_at.is_none());
}

#[test]
fn sesc_store_reads_while_the_daemon_runs_and_leaves_its_session_open() {
    let dir = tempfile::tempdir().unwrap();
    let session = recording(3, 2, 10);
    let state = dir.path().join("state");
    let socket = dir.path().join("c.sock");
    let config = dir.path().join("c.toml");
    let daemon = Daemon::replay(&config, &state, &socket, &session, 1.0);
    let mut c = daemon.calibrating();
    // the session row is written by the store thread: wait for it
    let deadline = Instant::now() + Duration::from_secs(60);
    let listing = loop {
        let out = sesc()
            .args(["store", "sessions", "--state-dir"])
            .arg(&state)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout).to_string();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        if text.contains("in progress") {
            break text;
        }
        assert!(Instant::now() < deadline, "no session in progress: {text}");
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(listing.contains("sim-2"), "{listing}");
    let out = sesc()
        .args(["store", "subjects", "--state-dir"])
        .arg(&state)
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stdout).contains("sim-2"));
    // still in progress for the daemon: it ends it normally, not refused as interrupted
    assert_ne!(c.state(), "idle");
    drop(c);
    daemon.stop();
    let store = Store::open_read_only(&state.join("sescd.sqlite")).unwrap();
    let s = &store.sessions(None).unwrap()[0];
    assert!(s.ended_at.is_some() && !s.interrupted(), "{s:?}");
}

/// Postures until the subject is identified, and the posture messages, from a fresh state.
fn calibrate(daemon: &Daemon) -> (Vec<Value>, Vec<Value>) {
    let mut c = daemon.connect();
    let mut seen = c.subscribe(&["state", "posture"]);
    seen.extend(c.wait_for(|m| {
        m["type"] == "state" && (m["state"] == "identified" || m["state"] == "idle")
    }));
    let postures = seen
        .iter()
        .filter(|m| m["type"] == "posture")
        .cloned()
        .collect();
    (seen, postures)
}

#[test]
fn a_calibration_killed_mid_way_resumes_from_its_stored_postures() {
    let dir = tempfile::tempdir().unwrap();
    // the second first: the SIGTERM test, started beside this one, makes the first meanwhile
    let second = recording(2, 1, 40);
    let first = recording(1, 1, 40);

    // how many postures the second recording needs from scratch
    let fresh_state = dir.path().join("fresh");
    let socket = dir.path().join("f.sock");
    let config = dir.path().join("f.toml");
    let daemon = Daemon::replay(&config, &fresh_state, &socket, &second, 0.0);
    let (seen, postures) = calibrate(&daemon);
    assert!(
        seen.iter().any(|m| m["state"] == "identified"),
        "the second recording alone identifies the subject: {seen:?}"
    );
    let fresh_needed = postures.len();
    daemon.stop();

    // a calibration killed (SIGKILL) once k ≥ 4 postures are in the store
    let state = dir.path().join("state");
    let socket = dir.path().join("k.sock");
    let config = dir.path().join("k.toml");
    let daemon = Daemon::replay(&config, &state, &socket, &first, 2.0);
    let mut c = daemon.connect();
    c.subscribe(&["state", "posture"]);
    c.wait_for(|m| m["type"] == "posture" && m["accepted"] == 4);
    let db = state.join("sescd.sqlite");
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let store = Store::open_read_only(&db).unwrap();
        let open = store.open_calibration("sim-1").unwrap();
        if open.is_some_and(|o| o.postures.len() >= 4) {
            break;
        }
        assert!(Instant::now() < deadline, "the postures were not stored");
        std::thread::sleep(Duration::from_millis(20));
    }
    drop(c);
    daemon.kill();
    let k = Store::open_read_only(&db)
        .unwrap()
        .open_calibration("sim-1")
        .unwrap()
        .expect("the calibration is still open")
        .postures
        .len();
    assert!(k >= 4, "{k}");

    // restart on another recording of the same subject: the count resumes at k
    let config = dir.path().join("k2.toml");
    let daemon = Daemon::replay(&config, &state, &socket, &second, 0.0);
    let (seen, postures) = calibrate(&daemon);
    let calibrating = seen
        .iter()
        .find(|m| m["type"] == "state" && m["state"] == "calibrating")
        .expect("calibrating");
    let detail = calibrating["detail"].as_str().unwrap();
    assert!(detail.contains(&format!("{k} postures kept")), "{detail}");
    assert_eq!(
        postures[0]["accepted"],
        json!(k + 1),
        "the first new posture counts after the {k} kept: {:?}",
        postures[0]
    );
    let identified = seen
        .iter()
        .find(|m| m["type"] == "state" && m["state"] == "identified")
        .unwrap_or_else(|| panic!("not identified: {seen:?}"));
    let new = postures.len();
    let total = postures.last().unwrap()["accepted"].as_u64().unwrap() as usize;
    assert_eq!(total, k + new);
    assert!(
        new < fresh_needed,
        "{new} new postures after resuming {k}, {fresh_needed} from scratch"
    );
    daemon.stop();
    let store = Store::open_read_only(&db).unwrap();
    assert!(
        store.open_calibration("sim-1").unwrap().is_none(),
        "the calibration ended"
    );
    let ids = store.identifications("sim-1").unwrap();
    assert_eq!(ids.len(), 1);
    assert_eq!(ids[0].postures, total, "{identified}");
}

#[test]
fn a_calibration_stopped_by_sigterm_keeps_every_accepted_posture_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let first = recording(1, 1, 40);
    let second = recording(2, 1, 40);
    let state = dir.path().join("state");
    let socket = dir.path().join("t.sock");
    let config = dir.path().join("t.toml");
    let daemon = Daemon::replay(&config, &state, &socket, &first, 2.0);
    let mut c = daemon.connect();
    c.subscribe(&["state", "posture"]);
    let seen = c.wait_for(|m| m["type"] == "posture" && m["accepted"] == 3);
    drop(c);
    daemon.stop();
    // the shutdown drains the store thread: at least the 3 announced are stored
    let k = Store::open_read_only(&state.join("sescd.sqlite"))
        .unwrap()
        .open_calibration("sim-1")
        .unwrap()
        .expect("the calibration is left open for resuming")
        .postures
        .len();
    assert!(k >= 3, "{k} stored, {seen:?}");

    let config = dir.path().join("t2.toml");
    let daemon = Daemon::replay(&config, &state, &socket, &second, 0.0);
    let (seen, postures) = calibrate(&daemon);
    assert_eq!(postures[0]["accepted"], json!(k + 1), "{:?}", postures[0]);
    assert!(seen.iter().any(|m| m["state"] == "identified"), "{seen:?}");
    daemon.stop();
}

#[test]
fn retention_limits_are_checked_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    for (key, value) in [
        ("max_total_gb", "-1.0"),
        ("max_age_days", "nan"),
        ("max_age_days", "-0.5"),
    ] {
        let bad = dir.path().join("bad.toml");
        std::fs::write(&bad, format!("[recording]\n{key} = {value}\n")).unwrap();
        let out = sesc().args(["config", "check"]).arg(&bad).output().unwrap();
        let e = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{key} = {value}: {e}");
        assert!(
            e.contains(&format!("recording.{key}")) && e.contains("bad.toml"),
            "{key} = {value}: {e}"
        );
    }
    let ok = dir.path().join("ok.toml");
    std::fs::write(&ok, "[recording]\nmax_total_gb = 0\nmax_age_days = 7\n").unwrap();
    let out = sesc().args(["config", "check"]).arg(&ok).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_store_write_that_fails_is_counted_in_status_and_the_daemon_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let calib = recording(1, 1, 40);
    let state = dir.path().join("state");
    let socket = dir.path().join("e.sock");
    let config = dir.path().join("e.toml");
    let daemon = Daemon::replay(&config, &state, &socket, &calib, 1.0);
    let mut c = daemon.calibrating();
    // another process holds the write lock: the next posture's write waits out the busy
    // timeout and fails
    let db = state.join("sescd.sqlite");
    let blocker = rusqlite::Connection::open(&db).unwrap();
    blocker.execute_batch("BEGIN IMMEDIATE").unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    let errors = loop {
        let (r, _) = c.request(json!({"cmd": "status"}));
        let n = r["result"]["counters"]["store_errors"].as_u64().unwrap();
        if n > 0 {
            break n;
        }
        assert!(Instant::now() < deadline, "no store error surfaced: {r}");
        std::thread::sleep(Duration::from_millis(200));
    };
    blocker.execute_batch("ROLLBACK").unwrap();
    drop(blocker);
    // the daemon goes on calibrating, and its later writes land
    let stored_before = Store::open_read_only(&db)
        .unwrap()
        .open_calibration("sim-1")
        .unwrap()
        .map_or(0, |o| o.postures.len());
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let stored = Store::open_read_only(&db)
            .unwrap()
            .open_calibration("sim-1")
            .unwrap()
            .map_or(0, |o| o.postures.len());
        if stored > stored_before {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "no write after the lock was released ({errors} errors)"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(c.state(), "calibrating");
    drop(c);
    daemon.stop();
}
