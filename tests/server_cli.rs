//! `sesc watch` and `sesc ctl` (the real binary) against a test server.

mod server_support;

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde_json::Value;

use server_support::daemon::StderrDrain;
use server_support::{com, TestServer};
use sesc::protocol::{DaemonState, ServerMessage};
use sesc::server::Publisher;

fn sesc() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sesc"));
    c.env_remove("SESC_SOCKET");
    c
}

/// The child's stdout, line by line, on a channel.
fn lines_of(child: &mut Child) -> mpsc::Receiver<String> {
    let out = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines() {
            if tx.send(line.unwrap()).is_err() {
                break;
            }
        }
    });
    rx
}

fn wait_exit(child: &mut Child) -> std::process::ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if t0.elapsed() > Duration::from_secs(10) {
            child.kill().unwrap();
            panic!("sesc watch did not exit after the daemon's bye");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Publishes Com at ~200 Hz (t = 0, 1, …) until stopped.
fn ticking(server: &TestServer) -> (Arc<AtomicBool>, JoinHandle<()>) {
    let stop = Arc::new(AtomicBool::new(false));
    let hub = Arc::clone(&server.hub);
    let s = Arc::clone(&stop);
    let h = std::thread::spawn(move || {
        let mut t = 0.0;
        while !s.load(Ordering::Relaxed) {
            hub.publish(&com(t));
            t += 1.0;
            std::thread::sleep(Duration::from_millis(5));
        }
    });
    (stop, h)
}

#[test]
fn watch_json_prints_the_daemons_lines_and_exits_on_bye() {
    let mut server = TestServer::start();
    let (stop, ticker) = ticking(&server);
    let mut child = sesc()
        .args(["watch", "--json", "--streams", "com", "--socket"])
        .arg(&server.path)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // stderr read all along (a full pipe would block a chatty child), shown on a failure
    let stderr = StderrDrain::start(&mut child).expect("stderr is piped");
    let rx = lines_of(&mut child);
    let mut lines: Vec<Value> = Vec::new();
    while lines.iter().filter(|l| l["type"] == "com").count() < 5 {
        let line = rx
            .recv_timeout(Duration::from_secs(10))
            .expect("sesc watch printed nothing");
        lines.push(serde_json::from_str(&line).expect("--json prints JSON lines"));
    }
    server.shutdown().0.unwrap();
    stop.store(true, Ordering::Relaxed);
    ticker.join().unwrap();
    let status = wait_exit(&mut child);
    lines.extend(
        rx.iter()
            .map(|l| serde_json::from_str::<Value>(&l).unwrap()),
    );
    let err = stderr.finish();
    assert!(status.success(), "{status:?}: {err}");

    assert_eq!(lines[0]["type"], "hello");
    assert_eq!(lines[0]["version"], 1);
    assert_eq!(lines[1]["type"], "reply");
    assert_eq!(lines[1]["result"]["streams"], serde_json::json!(["com"]));
    let last = lines.last().unwrap();
    assert_eq!(last["type"], "bye");
    assert_eq!(last["reason"], "daemon shutting down");
    let ts: Vec<f64> = lines
        .iter()
        .filter(|l| l["type"] == "com")
        .map(|l| l["t"].as_f64().unwrap())
        .collect();
    assert!(ts.windows(2).all(|w| w[1] == w[0] + 1.0), "{ts:?}");
    assert!(lines.iter().all(|l| l["type"] != "state"));
}

#[test]
fn watch_streams_prints_a_human_line_per_message_using_sesc_socket() {
    let mut server = TestServer::start();
    server.publish(&ServerMessage::State {
        t: 0.0,
        state: DaemonState::Tracking,
        subject: Some("p017".into()),
        model: None,
        detail: None,
    });
    let mut child = sesc()
        .args(["watch", "--streams", "com,state,posture,quality"])
        .env("SESC_SOCKET", &server.path)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let rx = lines_of(&mut child);
    let hello = rx.recv_timeout(Duration::from_secs(10)).unwrap();
    assert!(hello.starts_with("connected to sescd"), "{hello}");
    assert!(hello.contains("state tracking"), "{hello}");
    // The streams include com and state; wait for the subscription to take.
    let (stop, ticker) = ticking(&server);
    let com_line = loop {
        let l = rx.recv_timeout(Duration::from_secs(10)).unwrap();
        if l.starts_with("com") {
            break l;
        }
    };
    stop.store(true, Ordering::Relaxed);
    ticker.join().unwrap();
    assert!(
        com_line.contains("CoM x=  +10.0 y=  -20.0 mm"),
        "{com_line}"
    );
    assert!(
        com_line.contains("sesc") && com_line.contains("p017"),
        "{com_line}"
    );
    server.publish(&ServerMessage::State {
        t: 9.5,
        state: DaemonState::Calibrating,
        subject: Some("p017".into()),
        model: None,
        detail: Some("asked by a client".into()),
    });
    let state_line = loop {
        let l = rx.recv_timeout(Duration::from_secs(10)).unwrap();
        if l.starts_with("state") {
            break l;
        }
    };
    assert!(
        state_line.contains("t=9.500 s  calibrating  subject p017")
            && state_line.ends_with(": asked by a client"),
        "{state_line}"
    );
    server.shutdown().0.unwrap();
    assert!(wait_exit(&mut child).success());
    let rest: Vec<String> = rx.iter().collect();
    assert_eq!(
        rest.last().map(String::as_str),
        Some("daemon closed the connection: daemon shutting down")
    );
}

/// Without --streams and with stdout a pipe: a status line at most once a second while com
/// arrives at ~200 Hz, and at once on a state change (with the state's own line above it).
#[test]
fn watch_prints_a_status_line_at_most_once_a_second_when_not_a_terminal() {
    let mut server = TestServer::start();
    let started = Instant::now();
    let mut child = sesc()
        .args(["watch", "--socket"])
        .arg(&server.path)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let rx = lines_of(&mut child);
    let hello = rx.recv_timeout(Duration::from_secs(10)).unwrap();
    assert!(hello.starts_with("connected to sescd"), "{hello}");
    let (stop, ticker) = ticking(&server);
    // Three status lines with a CoM: at least two seconds of ~200 com messages a second.
    let mut status = Vec::new();
    while status.len() < 3 {
        let l = rx.recv_timeout(Duration::from_secs(20)).unwrap();
        assert!(
            !l.starts_with("com "),
            "a stream line without --streams: {l}"
        );
        if l.contains("CoM x=") {
            status.push(l);
        }
    }
    server.publish(&ServerMessage::State {
        t: 9.5,
        state: DaemonState::Calibrating,
        subject: Some("p017".into()),
        model: None,
        detail: Some("asked by a client".into()),
    });
    let mut after = Vec::new();
    loop {
        let l = rx.recv_timeout(Duration::from_secs(20)).unwrap();
        let done = l.starts_with("calibrating");
        after.push(l);
        if done {
            break;
        }
    }
    stop.store(true, Ordering::Relaxed);
    ticker.join().unwrap();
    let elapsed_s = started.elapsed().as_secs_f64();
    server.shutdown().0.unwrap();
    assert!(wait_exit(&mut child).success());
    let rest: Vec<String> = rx.iter().collect();

    assert!(
        status
            .iter()
            .all(|l| l.contains("subject") && l.contains("model")),
        "{status:?}"
    );
    // the state change: its line, then the status at once (not a second later)
    assert!(
        after
            .iter()
            .any(|l| l.starts_with("state   t=9.500 s  calibrating")),
        "{after:?}"
    );
    assert!(after.last().unwrap().contains("subject p017"), "{after:?}");
    // at most one status line per second of the run, plus the one of the state change
    let all_status = status.len()
        + after
            .iter()
            .chain(&rest)
            .filter(|l| l.contains("CoM x="))
            .count();
    assert!(
        (all_status as f64) <= elapsed_s + 2.0,
        "{all_status} status lines in {elapsed_s:.1} s"
    );
    assert_eq!(
        rest.last().map(String::as_str),
        Some("daemon closed the connection: daemon shutting down")
    );
}

#[test]
fn watch_and_ctl_say_when_no_daemon_listens() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("sescd.sock");
    let stale = dir.path().join("stale.sock");
    drop(std::os::unix::net::UnixListener::bind(&stale).unwrap());
    for (args, path) in [
        (vec!["watch", "--socket"], &missing),
        (vec!["watch", "--socket"], &stale),
        (vec!["ctl", "status", "--socket"], &missing),
    ] {
        let out = sesc().args(&args).arg(path).output().unwrap();
        assert_eq!(out.status.code(), Some(2));
        let err = String::from_utf8(out.stderr).unwrap();
        assert!(
            err.contains(&format!(
                "no daemon listening on {}: is sescd running?",
                path.display()
            )),
            "{err}"
        );
    }
}

fn ctl(server: &TestServer, args: &[&str]) -> Output {
    sesc()
        .arg("ctl")
        .args(args)
        .arg("--socket")
        .arg(&server.path)
        .output()
        .unwrap()
}

#[test]
fn ctl_sends_one_command_and_prints_the_reply() {
    let server = TestServer::start();
    let out = ctl(&server, &["status"]);
    assert!(out.status.success(), "{out:?}");
    let result: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(result["state"], "idle");

    let out = ctl(&server, &["select_subject", "p017"]);
    assert!(out.status.success(), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("\"p017\""));

    let out = ctl(&server, &["--json", "set_model", "deleva"]);
    let reply: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(reply["type"], "reply");
    assert_eq!(reply["result"]["model"], "deleva");

    let out = ctl(&server, &["start_calibration"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(
        err.contains("wrong_state: start_calibration: nobody on the board"),
        "{err}"
    );

    let out = ctl(&server, &["set_model"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("needs an argument"));
    let out = ctl(&server, &["set_model", "magic"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("bad_argument"));
}

#[test]
fn ctl_create_subject_sends_height_mass_and_sex_checked_before_connecting() {
    let server = TestServer::start();
    let out = ctl(
        &server,
        &[
            "create_subject",
            "p018",
            "--height-m",
            "1.72",
            "--mass-kg",
            "64.5",
            "--sex",
            "f",
        ],
    );
    assert!(out.status.success(), "{out:?}");
    // the fake pipeline echoes the fields it received
    let result: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        result,
        serde_json::json!({"subject": "p018", "height_m": 1.72, "mass_kg": 64.5, "sex": "f"})
    );
    let out = ctl(&server, &["create_subject", "p019"]);
    let result: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(result["height_m"], Value::Null, "{result}");

    // refused by the protocol's own checks, naming the field; no daemon needed for that
    let nowhere = tempfile::tempdir().unwrap();
    let refused = |args: &[&str]| {
        let out = sesc()
            .arg("ctl")
            .args(args)
            .arg("--socket")
            .arg(nowhere.path().join("none.sock"))
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        String::from_utf8(out.stderr).unwrap()
    };
    let e = refused(&["create_subject", "p018", "--height-m", "17.2"]);
    assert!(e.contains("height_m") && e.contains("17.2"), "{e}");
    let e = refused(&["create_subject", "p018", "--mass-kg", "3"]);
    assert!(e.contains("mass_kg"), "{e}");
    let e = refused(&["create_subject", "p018", "--sex", "x"]);
    assert!(e.contains("sex") && e.contains("\"f\" or \"m\""), "{e}");
    let e = refused(&["create_subject", "--sex", "f"]);
    assert!(e.contains("needs an argument"), "{e}");
    let e = refused(&["status", "--height-m", "1.7"]);
    assert!(e.contains("--height-m is for create_subject only"), "{e}");
}
