//! Hostile and careless clients against the real daemon (issue 12): a connect/close flood, idle
//! connections, one user taking every place, slow readers, and clients without the right to
//! change the daemon's state. In each, a good client subscribed before the attack must still
//! receive every tick.

mod server_support;

use std::io::BufReader;
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use server_support::daemon::{
    assert_every_tick, output_within, sesc, simulate, spawn_until_hello_within,
    tcp_listening_ports, Daemon,
};
use server_support::TestClient;
use sesc::protocol::CommandName;

/// A client subscribed to `com` and `state`, reading on a thread until the session ends.
fn good_client(socket: &Path) -> JoinHandle<(Vec<Value>, TestClient)> {
    let (mut good, _) = TestClient::connect_hello(socket);
    let r = good.request(json!({"id": 1, "cmd": "subscribe", "streams": ["com", "state"]}));
    assert_eq!(r["ok"], true, "{r}");
    std::thread::spawn(move || {
        let mut seen = Vec::new();
        loop {
            let m = good.next().expect("the good client was disconnected");
            let end = m["type"] == "state" && m["state"] == "idle";
            seen.push(m);
            if end && seen.iter().filter(|m| m["type"] == "com").count() > 0 {
                return (seen, good);
            }
        }
    })
}

/// Reads to the end of the connection; the last line, which must be a bye: its reason.
fn bye_reason(c: &mut TestClient) -> String {
    let mut last = None;
    while let Some(v) = c.next() {
        last = Some(v);
    }
    let last = last.expect("a bye before the close");
    assert_eq!(last["type"], "bye", "{last}");
    last["reason"].as_str().unwrap().to_string()
}

/// `n` connections opened and closed at once, from four threads.
fn flood(socket: &Path, n: usize) {
    let threads: Vec<_> = (0..4)
        .map(|_| {
            let socket = socket.to_path_buf();
            std::thread::spawn(move || {
                for _ in 0..n / 4 {
                    drop(UnixStream::connect(&socket));
                }
            })
        })
        .collect();
    for t in threads {
        t.join().unwrap();
    }
}

#[test]
fn a_connect_close_flood_keeps_memory_bounded_and_the_good_client_gets_every_tick() {
    let dir = tempfile::tempdir().unwrap();
    let session = simulate(dir.path(), "session.jsonl", 3, 2, 10);
    // speed 2: ~60 s of session in ~30 s, the flood inside it
    let daemon = Daemon::start(dir.path(), &session, 2.0, "");
    // test daemons run side by side: none may take the dashboard's port (the check itself
    // sees a port this process listens on)
    let probe = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let probe_port = probe.local_addr().unwrap().port();
    assert!(tcp_listening_ports(std::process::id()).contains(&probe_port));
    assert_eq!(tcp_listening_ports(daemon.child.id()), Vec::<u16>::new());
    let good = good_client(&daemon.socket);
    // Warm up (thread stacks, the allocator's arenas), then measure across a longer flood: with
    // finished connections piling up this grew by ~0.4 KiB a connection (40 MiB here).
    flood(&daemon.socket, 20_000);
    let before = daemon.rss_kib();
    flood(&daemon.socket, 100_000);
    let after = daemon.rss_kib();
    eprintln!("RSS {before} KiB before 100000 connections, {after} KiB after");
    assert!(
        after < before + 16 * 1024,
        "RSS grew from {before} KiB to {after} KiB over 100000 connections"
    );
    let (seen, mut good) = good.join().unwrap();
    assert_every_tick(&seen, 300);
    assert_eq!(good.request(json!({"id": 2, "cmd": "status"}))["ok"], true);
}

#[test]
fn idle_connections_are_closed_and_one_user_cannot_take_every_place() {
    let dir = tempfile::tempdir().unwrap();
    let session = simulate(dir.path(), "session.jsonl", 3, 2, 10);
    let daemon = Daemon::start(
        dir.path(),
        &session,
        4.0,
        "idle_timeout_s = 1.0\nmax_clients_per_uid = 4\n",
    );
    let good = good_client(&daemon.socket);
    // Connections that say nothing, until this user's places are taken.
    let mut idle = Vec::new();
    let refusal = loop {
        let (mut c, first) = TestClient::connect_hello_or_bye(&daemon.socket);
        if first["type"] == "bye" {
            assert!(c.next().is_none());
            break first["reason"].as_str().unwrap().to_string();
        }
        idle.push(c);
        assert!(
            idle.len() <= 3,
            "a fifth connection of one user was accepted"
        );
    };
    assert!(
        refusal.contains("too many connections from uid")
            && refusal.contains("max_clients_per_uid"),
        "{refusal}"
    );
    assert!(!idle.is_empty());
    // Each is closed with a bye saying why; the subscribed good client, silent too, is not.
    for c in &mut idle {
        let reason = bye_reason(c);
        assert!(
            reason.contains("idle for 1 s") && reason.contains("no subscription"),
            "{reason}"
        );
    }
    // Their places are free again (once their tasks have ended); a client that keeps sending
    // stays.
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut busy = loop {
        let (c, first) = TestClient::connect_hello_or_bye(&daemon.socket);
        if first["type"] == "hello" {
            break c;
        }
        assert!(
            Instant::now() < deadline,
            "the idle clients' places stay taken"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    for id in 1..=3 {
        std::thread::sleep(Duration::from_millis(400));
        assert_eq!(busy.request(json!({"id": id, "cmd": "status"}))["ok"], true);
    }
    let (seen, mut good) = good.join().unwrap();
    assert_every_tick(&seen, 300);
    assert_eq!(good.request(json!({"id": 2, "cmd": "status"}))["ok"], true);
}

#[test]
fn a_slow_reader_loses_its_oldest_messages_and_stays_connected() {
    let dir = tempfile::tempdir().unwrap();
    let session = simulate(dir.path(), "session.jsonl", 3, 2, 10);
    // A 2 s write timeout: the batch write (up to 64 lines at once) used to cut a reader like
    // this within seconds.
    let daemon = Daemon::start(
        dir.path(),
        &session,
        2.0,
        "write_timeout_s = 2.0\nqueue_capacity = 64\n",
    );
    let good = good_client(&daemon.socket);
    // It reads 512 bytes at a time: the daemon sees every few lines read as progress.
    let stream = UnixStream::connect(&daemon.socket).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let mut slow = TestClient {
        writer: stream.try_clone().unwrap(),
        reader: BufReader::with_capacity(512, stream),
    };
    assert_eq!(slow.next().unwrap()["type"], "hello");
    let r = slow.request(json!({"id": 1, "cmd": "subscribe", "streams": ["com", "cop", "raw"]}));
    assert_eq!(r["ok"], true, "{r}");
    // ~20 lines/s, far below the ~300 messages/s of these streams, for 5 write timeouts at
    // least and until the daemon has told it what it lost.
    let t0 = Instant::now();
    let (mut lines, mut dropped, mut notices) = (0u64, 0u64, 0u64);
    while t0.elapsed() < Duration::from_secs(10) || notices < 2 {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "no dropped notices"
        );
        let m = slow.next().expect("the slow reader was disconnected");
        match m["type"].as_str().unwrap() {
            "dropped" => {
                dropped += m["count"].as_u64().unwrap();
                notices += 1;
            }
            "bye" => panic!("the slow reader was closed: {m}"),
            _ => lines += 1,
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    eprintln!("slow reader: {lines} lines read, {dropped} dropped in {notices} notices");
    assert!(dropped > 0);
    // Still connected: a request is answered (after what is queued before it).
    slow.send(json!({"id": 2, "cmd": "status"}));
    let (r, _) = slow.reply(2);
    assert_eq!(r["ok"], true, "{r}");
    let (seen, _) = good.join().unwrap();
    assert_every_tick(&seen, 300);
}

/// Every command that changes the daemon's state.
fn control_commands() -> Vec<Value> {
    CommandName::ALL
        .iter()
        .filter(|c| c.changes_state())
        .map(|c| match c {
            CommandName::SelectSubject => json!({"cmd": c.name(), "subject": "p099"}),
            CommandName::SetModel => json!({"cmd": c.name(), "model": "winter"}),
            CommandName::CreateSubject | CommandName::DeleteSubject => {
                json!({"cmd": c.name(), "subject": "p098"})
            }
            CommandName::AssessStart => json!({"cmd": c.name(), "kind": "quiet_standing"}),
            _ => json!({"cmd": c.name()}),
        })
        .collect()
}

fn ctl(socket: &Path, args: &[&str]) -> std::process::Output {
    sesc()
        .arg("ctl")
        .arg("--socket")
        .arg(socket)
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn read_only_clients_are_refused_control_commands_and_the_token_grants_them() {
    let dir = tempfile::tempdir().unwrap();
    let session = simulate(dir.path(), "session.jsonl", 3, 2, 10);
    let token = dir.path().join("control.token");
    std::fs::write(&token, "correct-horse-battery-staple\n").unwrap();
    std::fs::set_permissions(&token, std::fs::Permissions::from_mode(0o640)).unwrap();
    // Nobody gets control from credentials: this test's user is the daemon's.
    let daemon = Daemon::start(
        dir.path(),
        &session,
        4.0,
        &format!("control_peers = \"none\"\ntoken_file = {token:?}\nidle_timeout_s = 600.0\n"),
    );
    let good = good_client(&daemon.socket);
    let (mut c, _) = TestClient::connect_hello(&daemon.socket);
    let commands = control_commands();
    // 8 for the pipeline, 2 for the store, 3 for the assessments
    assert_eq!(commands.len(), 13);
    for (id, mut cmd) in commands.iter().cloned().enumerate() {
        cmd["id"] = json!(id);
        let r = c.request(cmd.clone());
        assert_eq!(r["error"]["code"], "forbidden", "{cmd}: {r}");
        let message = r["error"]["message"].as_str().unwrap();
        assert!(
            message.contains(cmd["cmd"].as_str().unwrap()) && message.contains("auth"),
            "{message}"
        );
    }
    // Reading is allowed.
    assert_eq!(c.request(json!({"id": 20, "cmd": "status"}))["ok"], true);
    let r = c.request(json!({"id": 21, "cmd": "subscribe", "streams": ["com"]}));
    assert_eq!(r["ok"], true, "{r}");
    let deadline = Instant::now() + Duration::from_secs(60);
    while c.next().expect("streams")["type"] != "com" {
        assert!(Instant::now() < deadline, "no com message");
    }
    // (Not reading while the session runs: a subscribed client would be closed for that.)
    let r = c.request(json!({"id": 24, "cmd": "unsubscribe", "streams": ["com"]}));
    assert_eq!(r["ok"], true, "{r}");
    // A wrong token changes nothing.
    let r = c.request(json!({"id": 22, "cmd": "auth", "token": "correct-horse"}));
    assert_eq!(r["error"]["code"], "forbidden", "{r}");
    let r = c.request(json!({"id": 23, "cmd": "stop_recording"}));
    assert_eq!(r["error"]["code"], "forbidden", "{r}");
    let out = ctl(&daemon.socket, &["select_subject", "p099"]);
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("forbidden") && e.contains("select_subject"),
        "{e}"
    );

    // After the session (so the good client's ticks are the session's), the token's holder
    // may: every command reaches the pipeline (which may still say wrong_state).
    let (seen, _) = good.join().unwrap();
    assert_every_tick(&seen, 300);
    let r = c.request(json!({"id": 30, "cmd": "auth", "token": "correct-horse-battery-staple"}));
    assert_eq!(r["result"]["role"], "control", "{r}");
    for (id, mut cmd) in commands.into_iter().enumerate() {
        cmd["id"] = json!(100 + id);
        let r = c.request(cmd.clone());
        assert_ne!(r["error"]["code"], "forbidden", "{cmd}: {r}");
        // the store commands went through: p098 created, then deleted
        if cmd["cmd"] == "create_subject" {
            assert_eq!(r["result"]["subject"]["id"], "p098", "{r}");
        }
        if cmd["cmd"] == "delete_subject" {
            assert_eq!(r["result"]["deleted"], "p098", "{r}");
        }
    }
    let out = ctl(
        &daemon.socket,
        &[
            "--token-file",
            token.to_str().unwrap(),
            "select_subject",
            "p017",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = ctl(&daemon.socket, &["status"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let status: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(status["subject"], "p017", "{status}");
}

/// Runs as root only: a second, unprivileged user (nobody) connects.
#[test]
fn another_user_can_read_but_not_control_and_has_room_when_ours_is_full() {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipping: needs root to run a client as another user");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
    let session = simulate(dir.path(), "session.jsonl", 3, 2, 10);
    let daemon = Daemon::start(
        dir.path(),
        &session,
        4.0,
        "socket_mode = 0o666\nmax_clients_per_uid = 2\n",
    );
    let good = good_client(&daemon.socket);
    let (_second, _) = TestClient::connect_hello(&daemon.socket);
    // This user (root) has both its places; a third is refused.
    let refused = ctl(&daemon.socket, &["status"]);
    let e = String::from_utf8_lossy(&refused.stderr);
    assert!(e.contains("too many connections from uid 0"), "{e}");
    // nobody runs a copy of the binary in the test's own 0755 directory: the build's target
    // directory may sit under one only its owner can enter (a clone in a private temp dir).
    let binary = dir.path().join("sesc");
    std::fs::copy(env!("CARGO_BIN_EXE_sesc"), &binary).unwrap();
    let nobody = |args: &[&str]| {
        use std::os::unix::process::CommandExt;
        std::process::Command::new(&binary)
            .env_remove("SESC_SOCKET")
            .arg("ctl")
            .arg("--socket")
            .arg(&daemon.socket)
            .args(args)
            .uid(65534)
            .gid(65534)
            .output()
            .unwrap()
    };
    let out = nobody(&["status"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = nobody(&["select_subject", "p099"]);
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("forbidden") && e.contains("uid 0"), "{e}");
    let (seen, _) = good.join().unwrap();
    assert_every_tick(&seen, 300);
}

#[test]
fn a_token_file_every_user_can_read_stops_the_start_with_the_key_named() {
    let dir = tempfile::tempdir().unwrap();
    let token = dir.path().join("control.token");
    std::fs::write(&token, "correct-horse-battery-staple\n").unwrap();
    std::fs::set_permissions(&token, std::fs::Permissions::from_mode(0o644)).unwrap();
    let config = dir.path().join("sescd.toml");
    let socket = dir.path().join("sescd.sock");
    std::fs::write(
        &config,
        format!(
            "[web]\nenabled = false\n[daemon]\nstate_dir = {:?}\n[server]\nsocket = {socket:?}\ntoken_file = {token:?}\n",
            dir.path().join("state")
        ),
    )
    .unwrap();
    let out = sesc()
        .args(["daemon", "--config"])
        .arg(&config)
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{e}");
    assert!(
        e.contains("server.token_file") && e.contains("every user") && e.contains("sescd.toml"),
        "{e}"
    );
    assert!(!socket.exists(), "nothing was started");
}

#[test]
fn a_daemon_that_never_says_hello_is_killed_and_its_stderr_shown() {
    // a child that writes to stderr and then never listens: the harness must not leave it
    let dir = tempfile::tempdir().unwrap();
    let mut child = std::process::Command::new("sh");
    child
        .args(["-c", "echo 'the last words' >&2; exec sleep 600"])
        .stderr(std::process::Stdio::piped());
    let socket = dir.path().join("never.sock");
    let failed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        spawn_until_hello_within(child, &socket, Duration::from_secs(2))
    }));
    let message = *failed
        .expect_err("no hello, so a panic")
        .downcast::<String>()
        .unwrap();
    assert!(message.contains("never said hello"), "{message}");
    assert!(message.contains("the last words"), "{message}");
    let pid: u32 = message
        .split("pid ")
        .nth(1)
        .and_then(|r| r.split(',').next())
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("no pid in {message:?}"));
    // killed and reaped: not even a zombie is left
    assert!(
        !Path::new(&format!("/proc/{pid}")).exists(),
        "pid {pid} still exists"
    );
}

#[test]
fn a_child_writing_more_than_a_pipe_holds_to_stderr_is_not_blocked() {
    // ~2.2 MB, far more than a pipe's 64 kB: unread, the child would block on its writes
    let mut child = std::process::Command::new("sh");
    child.args([
        "-c",
        "yes 'a log line of about fifty bytes, again and again' | head -n 40000 >&2; \
         echo 'the last line' >&2",
    ]);
    let out = output_within(child, Duration::from_secs(60));
    assert!(out.status.success());
    let kept = String::from_utf8(out.stderr).unwrap();
    // the end is kept, in whole lines, at most a megabyte of it
    assert!(
        kept.ends_with("again and again\nthe last line\n"),
        "{}",
        &kept[kept.len() - 200..]
    );
    assert!(kept.len() <= 1 << 20, "{} bytes kept", kept.len());
    assert!(kept.len() > 1 << 19, "{} bytes kept", kept.len());
    assert!(kept.starts_with("a log line"), "{}", &kept[..100]);
}
