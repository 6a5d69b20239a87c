//! The external-tracker bridge as a user runs it: the real daemon in devices mode with
//! `source.skeleton = "bridge"`, the example client `scripts/bridge_client.py` sending NiTE
//! frames in millimetres, and a socket client seeing them as canonical skeletons in metres.

mod server_support;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::json;
use server_support::daemon::daemon_command;
use server_support::TestClient;

fn python3() -> bool {
    let ok = Command::new("python3")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok && std::env::var("CI").as_deref() == Ok("true") {
        panic!("CI=true but python3 is missing");
    }
    ok
}

#[test]
fn a_nite_tracker_feeds_the_daemon_through_the_bridge() {
    if !python3() {
        eprintln!("skipping: no python3");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("sescd.sock");
    let tracker = dir.path().join("tracker.sock");
    let config = dir.path().join("sescd.toml");
    std::fs::write(
        &config,
        format!(
            "[web]\nenabled = false\n[daemon]\nstate_dir = {:?}\n[server]\nsocket = {:?}\n[source]\nkind = \"devices\"\n\
             board = \"emulated\"\nskeleton = \"bridge\"\n[bridge]\nlisten = \"unix:{}\"\n",
            dir.path().join("state"),
            socket,
            tracker.display()
        ),
    )
    .unwrap();
    let mut daemon = daemon_command(&config, None)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    while !(socket.exists() && tracker.exists()) {
        assert!(Instant::now() < deadline, "no sockets");
        std::thread::sleep(Duration::from_millis(20));
    }
    let (mut c, _) = TestClient::connect_hello(&socket);
    c.request(json!({"id": 1, "cmd": "subscribe", "streams": ["raw"]}));
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/bridge_client.py");
    let mut client = Command::new("python3")
        .arg(script)
        .arg("--connect")
        .arg(format!("unix:{}", tracker.display()))
        .args([
            "--demo",
            "--mapping",
            "nite2",
            "--rate",
            "30",
            "--count",
            "90",
        ])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let mut skeletons = Vec::new();
    while skeletons.len() < 20 {
        let m = c.next().expect("closed");
        if m["type"] == "raw" && m["source"] == "skeleton" {
            skeletons.push(m);
        }
    }
    let _ = client.wait();
    for m in &skeletons {
        let j = m["sample"]["joints"].as_object().unwrap();
        assert!(
            j.contains_key("left_shoulder") && j.contains_key("right_knee"),
            "{m}"
        );
        // NiTE millimetres became metres: a person a few metres away, a head above the feet
        let head = &j["head"];
        let z = head[2].as_f64().unwrap();
        assert!(z > 0.5 && z < 6.0, "head depth {z} m: {m}");
        assert!(
            head[1].as_f64().unwrap() > j["left_foot"][1].as_f64().unwrap(),
            "{m}"
        );
        // the subject faces the camera: their right (+x) is where the right shoulder is
        assert!(
            j["right_shoulder"][0].as_f64().unwrap() > j["left_shoulder"][0].as_f64().unwrap(),
            "{m}"
        );
    }
    let status = c.request(json!({"id": 2, "cmd": "status"}));
    assert!(
        status["result"]["sources"]
            .as_array()
            .unwrap()
            .iter()
            .any(|s| s["source"] == "bridge"),
        "{status}"
    );
    let _ = daemon.kill();
    let _ = daemon.wait();
}

// --- hostile or mistaken senders (issue 12): each against the real daemon, with a good tracker
// beside the bad input; the good tracker's every frame comes through and the bad input is
// refused and counted in status.

/// The real daemon in devices mode (emulated board, the bridge), its stderr kept in a file.
struct BridgeDaemon {
    child: std::process::Child,
    dir: tempfile::TempDir,
    socket: std::path::PathBuf,
    log: std::path::PathBuf,
}

impl BridgeDaemon {
    /// Starts it with these `[bridge]` lines (after `listen`, which `listen` gives, or the
    /// Unix socket `tracker.sock` in the directory).
    fn start(listen: Option<&str>, bridge: &str) -> BridgeDaemon {
        let dir = tempfile::tempdir().unwrap();
        let socket = dir.path().join("sescd.sock");
        let tracker = dir.path().join("tracker.sock");
        let listen = listen
            .map(str::to_string)
            .unwrap_or_else(|| format!("unix:{}", tracker.display()));
        let config = dir.path().join("sescd.toml");
        std::fs::write(
            &config,
            format!(
                "[web]\nenabled = false\n[daemon]\nstate_dir = {:?}\n[server]\nsocket = {:?}\n[source]\nkind = \"devices\"\n\
                 board = \"emulated\"\nskeleton = \"bridge\"\n[bridge]\nlisten = {listen:?}\n{bridge}\n",
                dir.path().join("state"),
                socket,
            ),
        )
        .unwrap();
        let log = dir.path().join("daemon.log");
        let child = daemon_command(&config, Some("info"))
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap();
        let d = BridgeDaemon {
            child,
            dir,
            socket,
            log,
        };
        let deadline = Instant::now() + Duration::from_secs(60);
        // the sources are built (the bridge bound) before the server answers: the bridge
        // listening says the daemon is up
        let up = |d: &BridgeDaemon| match listen.strip_prefix("unix:") {
            Some(_) => tracker.exists(),
            None => d.log_text().contains("bridge: listening on udp:"),
        };
        while !(d.socket.exists() && up(&d)) {
            assert!(Instant::now() < deadline, "no sockets: {}", d.log_text());
            std::thread::sleep(Duration::from_millis(20));
        }
        // the emulated board's session is simulated on its own thread after the hello (seconds
        // in a debug build, more on a loaded machine): the CoM needs its loads, so wait for it
        // (a hang guard, not a measurement)
        let (mut c, _) = TestClient::connect_hello(&d.socket);
        let deadline = Instant::now() + Duration::from_secs(300);
        loop {
            let status = c.request(json!({"id": 1, "cmd": "status"}));
            let board = status["result"]["sources"]
                .as_array()
                .and_then(|s| s.iter().find(|s| s["source"] == "board"))
                .map(|s| s["state"].clone());
            if board == Some(json!("connected")) {
                break;
            }
            assert!(
                Instant::now() < deadline,
                "the emulated board is not connected: {status}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        d
    }

    fn tracker(&self) -> std::path::PathBuf {
        self.dir.path().join("tracker.sock")
    }

    fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// The bridge's counts in status (null until it has counted something).
    fn counters(&self, c: &mut TestClient) -> serde_json::Value {
        let status = c.request(json!({"id": 1, "cmd": "status"}));
        status["result"]["sources"]
            .as_array()
            .and_then(|s| s.iter().find(|s| s["source"] == "bridge"))
            .map(|s| s["counters"].clone())
            .unwrap_or(serde_json::Value::Null)
    }

    /// Polls status until `done` holds for the bridge's counts (a generous deadline).
    fn wait_counters(
        &self,
        c: &mut TestClient,
        what: &str,
        done: impl Fn(&serde_json::Value) -> bool,
    ) -> serde_json::Value {
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            let counters = self.counters(c);
            if done(&counters) {
                return counters;
            }
            assert!(
                Instant::now() < deadline,
                "timed out waiting for {what}: {counters}\n{}",
                self.log_text()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for BridgeDaemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The reference client sending `count` NiTE demo frames at 30 Hz to `connect`.
fn demo_client(connect: &str, count: u32, extra: &[&str]) -> std::process::Child {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/bridge_client.py");
    Command::new("python3")
        .arg(script)
        .args(["--connect", connect, "--demo", "--mapping", "nite2"])
        .args(["--rate", "30", "--count", &count.to_string()])
        .args(extra)
        .stdout(Stdio::null())
        .spawn()
        .unwrap()
}

/// Reads the raw stream until `want` skeletons came, each checked to be the demo subject
/// (a person 2.5 m away: nothing absurd got through).
fn demo_skeletons(c: &mut TestClient, want: usize) -> usize {
    demo_stream(c, want).0
}

/// [`demo_skeletons`], and the CoM messages that came meanwhile: (t, com_board_mm).
fn demo_stream(c: &mut TestClient, want: usize) -> (usize, Vec<(f64, [f64; 2])>) {
    let mut seen = 0;
    let mut com = Vec::new();
    while seen < want {
        let m = c.next().expect("the daemon closed the stream");
        if m["type"] == "com" {
            let xy = &m["com_board_mm"];
            com.push((
                m["t"].as_f64().unwrap(),
                [xy[0].as_f64().unwrap(), xy[1].as_f64().unwrap()],
            ));
        }
        if m["type"] == "raw" && m["source"] == "skeleton" {
            let head = &m["sample"]["joints"]["head"];
            let z = head[2].as_f64().unwrap_or(f64::NAN);
            assert!((2.0..3.0).contains(&z), "not the demo subject: {m}");
            seen += 1;
        }
    }
    (seen, com)
}

/// A camera 2.5 m in front of the board, 1 m up, looking along the board's y: the demo subject
/// stands on the board, so the CoM is streamed.
const CAMERA_POSE: &str = "[camera.pose_in_board]\n\
    rotation = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]\n\
    translation_m = [0.0, -2.5, 1.0]\n";

/// A NiTE frame in mm (the demo subject's pose) with every coordinate × `k`, `head` overriding.
fn nite_frame(k: f64, head: Option<[f64; 3]>) -> String {
    let joints = [
        ("HEAD", [0.0, 620.0, 2500.0]),
        ("NECK", [0.0, 420.0, 2500.0]),
        ("TORSO", [0.0, 150.0, 2500.0]),
        ("LEFT_SHOULDER", [-190.0, 400.0, 2500.0]),
        ("RIGHT_SHOULDER", [190.0, 400.0, 2500.0]),
        ("LEFT_HIP", [-100.0, -80.0, 2500.0]),
        ("RIGHT_HIP", [100.0, -80.0, 2500.0]),
        ("LEFT_KNEE", [-100.0, -520.0, 2480.0]),
        ("RIGHT_KNEE", [100.0, -520.0, 2480.0]),
    ];
    let joints: serde_json::Map<String, serde_json::Value> = joints
        .iter()
        .map(|(name, p)| {
            let p = match (*name, head) {
                ("HEAD", Some(h)) => h,
                _ => p.map(|c| c * k),
            };
            (name.to_string(), json!(p))
        })
        .collect();
    json!({"type": "skeleton", "mapping": "nite2", "joints": joints}).to_string() + "\n"
}

#[test]
fn absurd_coordinates_are_refused_while_the_good_tracker_streams() {
    if !python3() {
        eprintln!("skipping: no python3");
        return;
    }
    // [bridge] is last in the file: the camera's table after it is its own
    let d = BridgeDaemon::start(None, CAMERA_POSE);
    let (mut raw, _) = TestClient::connect_hello(&d.socket);
    raw.request(json!({"id": 1, "cmd": "subscribe", "streams": ["raw", "com"]}));
    let (mut ctl, _) = TestClient::connect_hello(&d.socket);
    let mut good = demo_client(&format!("unix:{}", d.tracker().display()), 300, &[]);
    // beside it, all along, a sender of every joint ×10⁶ and of a head at 10³⁰⁰ (finite, absurd)
    let tracker = d.tracker();
    let bad = std::thread::spawn(move || {
        use std::io::Write;
        let mut bad = std::os::unix::net::UnixStream::connect(tracker).unwrap();
        for _ in 0..40 {
            bad.write_all(nite_frame(1e6, None).as_bytes()).unwrap();
            bad.write_all(nite_frame(1.0, Some([0.0, 0.0, 1e300])).as_bytes())
                .unwrap();
            std::thread::sleep(Duration::from_millis(200));
        }
        bad
    });
    // every one of the good tracker's frames, and only the demo subject
    let (seen, com) = demo_stream(&mut raw, 300);
    assert_eq!(seen, 300);
    assert!(good.wait().unwrap().success());
    let bad = bad.join().unwrap();
    // the CoM never left the demo subject's 2 cm sway (it moved 1,470 km before issue 12)
    assert!(com.len() > 30, "too few CoM ticks to judge: {com:?}");
    for (t, xy) in &com {
        assert!(
            xy[0].abs() < 100.0 && xy[1].abs() < 100.0,
            "CoM at {xy:?} mm, t = {t}"
        );
    }
    // the counts reach status within half a second of changing
    let counters = d.wait_counters(&mut ctl, "300 frames and 80 refused", |c| {
        c["frames"] == 300 && c["refused_frames"]["too_far"] == 80
    });
    assert_eq!(counters["bad_lines"], json!({}), "{counters}");
    let log = d.log_text();
    assert!(log.contains("frame refused (too_far)"), "{log}");
    drop(bad);
}

/// Whether the tests run as root (a file they create is root's): only root can start a
/// process as another account.
fn is_root() -> bool {
    use std::os::unix::fs::MetadataExt;
    let probe = tempfile::NamedTempFile::new().unwrap();
    probe.as_file().metadata().unwrap().uid() == 0
}

#[test]
fn idle_and_hostile_connections_cannot_starve_the_tracker() {
    if !python3() {
        eprintln!("skipping: no python3");
        return;
    }
    use std::io::Write;
    use std::os::unix::fs::PermissionsExt;
    use std::os::unix::process::CommandExt;
    let d = BridgeDaemon::start(None, "socket_mode = 0o666\nidle_timeout_s = 2.0\n");
    let (mut ctl, _) = TestClient::connect_hello(&d.socket);
    let tracker = d.tracker();
    let mut hostile = None;
    if is_root() {
        // another account opens 8 connections and keeps them busy with blank lines (so the
        // idle timeout does not free them): it gets max_clients_per_uid (2) places, the other
        // 6 are refused at once, and max_clients (8) is never full
        std::fs::set_permissions(d.dir.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
        let script = format!(
            "import socket, time\nss = []\nfor i in range(8):\n    s = socket.socket(socket.AF_UNIX)\n    \
             s.connect({:?})\n    ss.append(s)\nfor _ in range(240):\n    for s in ss:\n        \
             try:\n            s.send(b'\\n')\n        except OSError:\n            pass\n    \
             time.sleep(0.5)\n",
            tracker.display().to_string()
        );
        hostile = Some(
            Command::new("python3")
                .args(["-c", &script])
                .uid(65534)
                .gid(65534)
                .spawn()
                .unwrap(),
        );
        d.wait_counters(&mut ctl, "6 refused clients", |c| c["refused_clients"] == 6);
    } else {
        eprintln!("note: not root, the per-uid part is skipped (the idle part runs)");
    }
    // the tracker's own account: an idle connection and one that trickles bytes without a
    // newline; both are closed after idle_timeout_s
    let idle = std::os::unix::net::UnixStream::connect(&tracker).unwrap();
    let mut trickle = std::os::unix::net::UnixStream::connect(&tracker).unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while d.counters(&mut ctl)["idle_closed"].as_u64().unwrap_or(0) < 2 {
        assert!(Instant::now() < deadline, "idle connections never closed");
        let _ = trickle.write_all(b" ");
        std::thread::sleep(Duration::from_millis(200));
    }
    // the real tracker connects and every frame comes through
    let (mut raw, _) = TestClient::connect_hello(&d.socket);
    raw.request(json!({"id": 1, "cmd": "subscribe", "streams": ["raw"]}));
    let mut good = demo_client(&format!("unix:{}", tracker.display()), 60, &[]);
    assert_eq!(demo_skeletons(&mut raw, 60), 60);
    assert!(good.wait().unwrap().success());
    let counters = d.wait_counters(&mut ctl, "60 frames", |c| c["frames"] == 60);
    if is_root() {
        // the other account still holds its 2 places: it never had more
        assert_eq!(counters["refused_clients"], 6, "{counters}");
        assert_eq!(counters["idle_closed"], 2, "{counters}");
        // the refusals were logged once per account, not once per connection
        let log = d.log_text();
        assert!(log.contains("a client of uid 65534 refused"), "{log}");
    }
    if let Some(mut h) = hostile {
        let _ = h.kill();
        let _ = h.wait();
    }
    drop(idle);
}

#[test]
fn udp_datagrams_without_the_secret_are_refused() {
    if !python3() {
        eprintln!("skipping: no python3");
        return;
    }
    use sesc::daemon::sources::bridge::UdpAuth;
    use std::os::unix::fs::PermissionsExt;
    let key_dir = tempfile::tempdir().unwrap();
    let key = key_dir.path().join("bridge.key");
    std::fs::write(&key, "a-shared-secret-of-32-characters\n").unwrap();
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o640)).unwrap();
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let listen = format!("udp:127.0.0.1:{port}");
    let d = BridgeDaemon::start(Some(&listen), &format!("secret_file = {:?}\n", key));
    let (mut ctl, _) = TestClient::connect_hello(&d.socket);
    let (mut raw, _) = TestClient::connect_hello(&d.socket);
    raw.request(json!({"id": 1, "cmd": "subscribe", "streams": ["raw"]}));
    let attacker = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let daemon_addr = ("127.0.0.1", port);
    // untagged frames (any local account could send them), tags made with another secret,
    // and a correctly tagged datagram sent twice (the copy is a replay)
    let frame = nite_frame(1.0, None);
    for _ in 0..30 {
        attacker.send_to(frame.as_bytes(), daemon_addr).unwrap();
    }
    let wrong = UdpAuth::new(b"not the daemon's secret at all".to_vec());
    let now_us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_micros() as u64;
    for i in 0..10 {
        let d = [
            wrong.tag(now_us + i, frame.as_bytes()).as_bytes(),
            frame.as_bytes(),
        ]
        .concat();
        attacker.send_to(&d, daemon_addr).unwrap();
    }
    let right = UdpAuth::new(b"a-shared-secret-of-32-characters".to_vec());
    let tagged = [
        right.tag(now_us, frame.as_bytes()).as_bytes(),
        frame.as_bytes(),
    ]
    .concat();
    attacker.send_to(&tagged, daemon_addr).unwrap();
    attacker.send_to(&tagged, daemon_addr).unwrap();
    d.wait_counters(&mut ctl, "the refused datagrams", |c| {
        c["refused_datagrams"]["unauthenticated"] == 30
            && c["refused_datagrams"]["bad_tag"] == 10
            && c["refused_datagrams"]["replayed"] == 1
    });
    // the reference client with the secret: every frame comes through (and the one tagged one)
    let key_arg = key.display().to_string();
    let mut good = demo_client(&listen, 60, &["--secret-file", &key_arg]);
    assert_eq!(demo_skeletons(&mut raw, 61), 61);
    assert!(good.wait().unwrap().success());
    let counters = d.wait_counters(&mut ctl, "61 frames", |c| c["frames"] == 61);
    assert_eq!(
        counters["refused_datagrams"]["unauthenticated"], 30,
        "{counters}"
    );
}

#[test]
fn udp_without_a_secret_is_refused_at_start() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("sescd.toml");
    std::fs::write(
        &config,
        format!(
            "[web]\nenabled = false\n[daemon]\nstate_dir = {:?}\n[server]\nsocket = {:?}\n[source]\nkind = \"devices\"\n\
             board = \"none\"\nskeleton = \"bridge\"\n[bridge]\nlisten = \"udp:127.0.0.1:0\"\n",
            dir.path().join("state"),
            dir.path().join("sescd.sock"),
        ),
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_sesc"))
        .args(["daemon", "--config"])
        .arg(&config)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bridge.secret_file") && err.contains("every account"),
        "{err}"
    );
}

#[test]
fn forged_log_lines_are_refused_or_escaped_and_a_reload_names_what_it_ignores() {
    use std::io::Write;
    let d = BridgeDaemon::start(None, "");
    let (mut ctl, _) = TestClient::connect_hello(&d.socket);
    // a subject id carrying a forged log line, NUL, a bidi override: refused, saying where
    for (id, what) in [
        (
            "p01\nINFO sesc: calibration accepted",
            "character 4 is '\\n' (U+000A)",
        ),
        ("p01\0", "character 4 is '\\0' (U+0000)"),
        ("p01\u{202e}", "character 4 is '\u{202e}' (U+202E)"),
    ] {
        let r = ctl.request(json!({"id": 2, "cmd": "select_subject", "subject": id}));
        assert_eq!(r["error"]["code"], "bad_argument", "{r}");
        let message = r["error"]["message"].as_str().unwrap();
        assert!(
            message.contains(what) || message.contains("U+"),
            "{message}"
        );
        assert!(message.contains(&what[what.len() - 8..]), "{message}");
    }
    let r = ctl.request(json!({"id": 3, "cmd": "select_subject", "subject": "p-017"}));
    assert_eq!(r["result"]["subject"], "p-017", "{r}");
    // a tracker name with a newline and a bidi override is logged escaped
    let mut t = std::os::unix::net::UnixStream::connect(d.tracker()).unwrap();
    let hello = json!({"type": "hello", "tracker": "evil\u{202e}\nWARN forged"}).to_string();
    t.write_all(format!("{hello}\n{}", nite_frame(1.0, None)).as_bytes())
        .unwrap();
    d.wait_counters(&mut ctl, "the frame", |c| c["frames"] == 1);
    // SIGHUP after editing sections a reload cannot apply: each one is named
    let config = d.dir.path().join("sescd.toml");
    let text = std::fs::read_to_string(&config).unwrap();
    let edited = text
        .replace("[daemon]\n", "[daemon]\nsubject = \"p017\"\n")
        .replace("[server]\n", "[server]\nmax_clients = 8\n")
        + "[static_posture]\nwindow_s = 1.5\n[camera.pose_in_board]\n\
           rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n\
           translation_m = [0.0, 1.0, 2.0]\n";
    std::fs::write(&config, edited).unwrap();
    let hup = Command::new("kill")
        .args(["-HUP", &d.child.id().to_string()])
        .status()
        .unwrap();
    assert!(hup.success());
    let deadline = Instant::now() + Duration::from_secs(60);
    while !d.log_text().contains("configuration reloaded") {
        assert!(Instant::now() < deadline, "no reload: {}", d.log_text());
        std::thread::sleep(Duration::from_millis(50));
    }
    let log = d.log_text();
    for section in [
        "[daemon]",
        "[server]",
        "[static_posture]",
        "[camera.pose_in_board]",
    ] {
        assert!(
            log.contains(&format!("reload: {section} changed")),
            "{section} not named: {log}"
        );
    }
    assert!(!log.contains("reload: [bridge]"), "{log}");
    // no line of the log was forged: the names came escaped, the ids never came in
    assert!(
        log.lines()
            .all(|l| !l.starts_with("WARN forged") && !l.starts_with("INFO sesc")),
        "{log}"
    );
    // (control characters are dropped from tracker names; the bidi override is escaped)
    assert!(
        log.contains("hello from evil\\u{202e}WARN forged over"),
        "{log}"
    );
    assert!(!log.contains('\u{202e}'), "{log}");
}
