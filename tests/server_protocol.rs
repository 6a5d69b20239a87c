//! The socket server against real clients on a real Unix socket: hello, subscriptions, command
//! replies and errors, fatal lines, slow clients, shutdown.

mod server_support;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use server_support::{com, test_options, wait_until, TestClient, TestServer};
use sesc::protocol::{
    Command, DaemonState, Role, ServerMessage, MAX_REQUEST_BYTES, PROTOCOL_VERSION,
};
use sesc::server::{Access, ControlPeers, ServeOptions};
use sesc::server::{CommandRequest, Publisher};

fn state(t: f64, s: DaemonState) -> ServerMessage {
    ServerMessage::State {
        t,
        state: s,
        subject: Some("p017".into()),
        model: None,
        detail: None,
    }
}

fn cop(t: f64) -> ServerMessage {
    ServerMessage::Cop {
        t,
        cop_board_mm: Some([1.0, 2.0]),
        load_kg: Some(70.0),
    }
}

fn kinds(msgs: &[Value]) -> Vec<(String, f64)> {
    msgs.iter()
        .map(|m| {
            (
                m["type"].as_str().unwrap().to_string(),
                m["t"].as_f64().unwrap_or(f64::NAN),
            )
        })
        .collect()
}

#[test]
fn hello_comes_first_with_the_version_and_the_current_state() {
    let server = TestServer::start();
    let (_c, hello) = TestClient::connect_hello(&server.path);
    assert_eq!(hello["protocol"], "sesc");
    assert_eq!(hello["version"], json!(PROTOCOL_VERSION));
    assert_eq!(hello["daemon"], env!("CARGO_PKG_VERSION"));
    assert_eq!(
        hello["streams"],
        json!([
            "com",
            "cop",
            "state",
            "posture",
            "quality",
            "raw",
            "assessment"
        ])
    );
    assert_eq!(hello["state"], "idle");

    server.publish(&state(1.0, DaemonState::Tracking));
    let (_c2, hello) = TestClient::connect_hello(&server.path);
    assert_eq!(hello["state"], "tracking");
    server.wait_clients(2);
}

#[test]
fn hello_says_the_connections_role() {
    // This test runs as the daemon's own user: control by credentials, unless nobody gets it.
    let server = TestServer::start();
    let (_c, hello) = TestClient::connect_hello(&server.path);
    assert_eq!(hello["role"], "control", "{hello}");
    let options = ServeOptions {
        access: Access::for_this_process(ControlPeers::None, None, None),
        ..test_options()
    };
    let server = TestServer::start_with(1024, options);
    let (_c, hello) = TestClient::connect_hello(&server.path);
    assert_eq!(hello["role"], "read_only", "{hello}");
    // A client reading a daemon from before the field takes the connection as read-only.
    let old = r#"{"type":"hello","protocol":"sesc","version":1,"daemon":"0.1.0","streams":["com"],"state":"idle"}"#;
    match serde_json::from_str::<ServerMessage>(old).unwrap() {
        ServerMessage::Hello { role, .. } => assert_eq!(role, Role::ReadOnly),
        other => panic!("{other:?}"),
    }
}

#[test]
fn only_subscribed_streams_arrive_and_unsubscribe_stops_them() {
    let server = TestServer::start();
    let (mut c, _) = TestClient::connect_hello(&server.path);

    let r = c.request(json!({"id": 1, "cmd": "subscribe", "streams": ["state"]}));
    assert_eq!(r["ok"], true, "{r}");
    assert_eq!(r["result"]["streams"], json!(["state"]));
    server.publish(&com(1.0));
    server.publish(&state(2.0, DaemonState::SubjectPresent));
    server.publish(&cop(3.0));

    let (r, before) = c.reply_to(json!({"id": 2, "cmd": "subscribe", "streams": ["com"]}));
    assert_eq!(r["result"]["streams"], json!(["com", "state"]));
    server.publish(&com(4.0));
    server.publish(&cop(5.0));
    server.publish(&state(6.0, DaemonState::Calibrating));

    let (r, between) =
        c.reply_to(json!({"id": 3, "cmd": "unsubscribe", "streams": ["com", "raw"]}));
    assert_eq!(r["result"]["streams"], json!(["state"]));
    server.publish(&com(7.0));
    server.publish(&state(8.0, DaemonState::Tracking));
    // A command reply as a fence: everything published before it has been written.
    let (r, after) = c.reply_to(json!({"id": 4, "cmd": "status"}));
    assert_eq!(r["ok"], true);

    assert_eq!(kinds(&before), vec![("state".to_string(), 2.0)]);
    assert_eq!(
        kinds(&between),
        vec![("com".to_string(), 4.0), ("state".to_string(), 6.0)]
    );
    assert_eq!(kinds(&after), vec![("state".to_string(), 8.0)]);
    assert_eq!(server.hub.published(), 8);
}

trait ReplyTo {
    fn reply_to(&mut self, request: Value) -> (Value, Vec<Value>);
}

impl ReplyTo for TestClient {
    /// Sends, and returns the reply with what arrived before it.
    fn reply_to(&mut self, request: Value) -> (Value, Vec<Value>) {
        let id = request["id"].as_i64().unwrap();
        self.send(request);
        self.reply(id)
    }
}

#[test]
fn replies_carry_the_request_id_and_errors_keep_the_connection() {
    let server = TestServer::start();
    let (mut c, _) = TestClient::connect_hello(&server.path);

    let r = c.request(json!({"id": 7, "cmd": "status"}));
    assert_eq!(
        r,
        json!({"type": "reply", "id": 7, "ok": true,
                         "result": {"state": "idle", "subject": null}})
    );

    c.send(json!({"id": "abc", "cmd": "start_calibration"}));
    let r = c.next().unwrap();
    assert_eq!(r["id"], "abc");
    assert_eq!(r["ok"], false);
    assert_eq!(r["error"]["code"], "wrong_state");
    assert!(r.get("result").is_none(), "{r}");

    let r = c.request(json!({"id": 3, "cmd": "fly"}));
    assert_eq!(r["error"]["code"], "unknown_command", "{r}");
    let r = c.request(json!({"id": 4, "cmd": "set_model", "model": "magic"}));
    assert_eq!(r["error"]["code"], "bad_argument", "{r}");
    let r = c.request(json!({"id": 5, "cmd": "subscribe", "streams": ["com", "video"]}));
    assert_eq!(r["error"]["code"], "bad_argument", "{r}");

    c.send_raw(b"this is not JSON\n").unwrap();
    let r = c.next().unwrap();
    assert_eq!(
        (r["id"].clone(), r["ok"].clone()),
        (Value::Null, json!(false))
    );
    assert_eq!(r["error"]["code"], "bad_request");
    c.send_raw(b"[1,2]\r\n\n   \n").unwrap();
    let r = c.next().unwrap();
    assert_eq!(r["error"]["code"], "bad_request", "{r}");

    // The pipeline answers too late, or drops the command.
    let t0 = Instant::now();
    let r = c.request(json!({"id": 8, "cmd": "cancel_calibration"}));
    assert_eq!(r["error"]["code"], "timeout", "{r}");
    assert!(t0.elapsed() >= Duration::from_millis(300));
    assert!(t0.elapsed() < Duration::from_secs(3));
    let r = c.request(json!({"id": 9, "cmd": "restart_calibration"}));
    assert_eq!(r["error"]["code"], "internal", "{r}");

    // Pipelined requests: replies in order, each with its id.
    c.send_raw(
        concat!(
            r#"{"id":10,"cmd":"select_subject","subject":"p017"}"#,
            "\n",
            r#"{"id":11,"cmd":"set_model","model":"winter"}"#,
            "\n",
            r#"{"id":12,"cmd":"status"}"#,
            "\n"
        )
        .as_bytes(),
    )
    .unwrap();
    let replies: Vec<Value> = (0..3).map(|_| c.next().unwrap()).collect();
    assert_eq!(replies[0]["id"], 10);
    assert_eq!(replies[0]["result"]["subject"], "p017");
    assert_eq!(replies[1]["id"], 11);
    assert_eq!(replies[1]["result"]["model"], "winter");
    assert_eq!(replies[2]["id"], 12);
    assert_eq!(replies[2]["ok"], true);
    assert_eq!(server.hub.clients(), 1);
}

#[test]
fn a_busy_or_missing_pipeline_gives_error_replies() {
    // Nobody reads the channel and it is full already.
    let (tx, rx) = crossbeam_channel::bounded::<CommandRequest>(1);
    let (reply, _waiting) = tokio::sync::oneshot::channel();
    tx.send(CommandRequest {
        command: Command::Status,
        reply,
    })
    .unwrap();
    let server = TestServer::start_with_commands(16, test_options(), tx);
    let (mut c, _) = TestClient::connect_hello(&server.path);
    let t0 = Instant::now();
    let r = c.request(json!({"id": 1, "cmd": "status"}));
    assert_eq!(r["error"]["code"], "busy", "{r}");
    assert!(
        t0.elapsed() < Duration::from_millis(250),
        "try_send must not wait"
    );
    drop(rx);
    let r = c.request(json!({"id": 2, "cmd": "status"}));
    assert_eq!(r["error"]["code"], "internal", "{r}");
    assert!(r["error"]["message"]
        .as_str()
        .unwrap()
        .contains("not running"));
    // Subscriptions do not need the pipeline.
    let r = c.request(json!({"id": 3, "cmd": "subscribe", "streams": ["cop"]}));
    assert_eq!(r["ok"], true, "{r}");
}

/// Reads to the end of the connection; the last message must be a bye.
fn expect_bye(c: &mut TestClient) -> String {
    let mut last = None;
    loop {
        let mut line = String::new();
        match std::io::BufRead::read_line(&mut c.reader, &mut line) {
            Ok(0) => break,
            Ok(_) => last = Some(serde_json::from_str::<Value>(&line).unwrap()),
            Err(e) => panic!("{e} after {last:?}"),
        }
    }
    let last = last.expect("a bye before the close");
    assert_eq!(last["type"], "bye", "{last}");
    last["reason"].as_str().unwrap().to_string()
}

#[test]
fn an_oversized_or_non_utf8_line_closes_only_that_connection() {
    let server = TestServer::start();
    let (mut good, _) = TestClient::connect_hello(&server.path);
    good.request(json!({"id": 1, "cmd": "subscribe", "streams": ["com"]}));

    // Exactly MAX_REQUEST_BYTES is still a request.
    let (mut edge, _) = TestClient::connect_hello(&server.path);
    let head = r#"{"id":1,"cmd":"status","pad":""#;
    let pad = MAX_REQUEST_BYTES - head.len() - 2;
    let line = format!("{head}{}\"}}", "a".repeat(pad));
    assert_eq!(line.len(), MAX_REQUEST_BYTES);
    edge.send_raw(format!("{line}\n").as_bytes()).unwrap();
    assert_eq!(edge.next().unwrap()["ok"], true);

    let (mut big, _) = TestClient::connect_hello(&server.path);
    let mut huge = vec![b'a'; MAX_REQUEST_BYTES + 1];
    huge.push(b'\n');
    big.send_raw(&huge).unwrap();
    let reason = expect_bye(&mut big);
    assert!(reason.contains("longer than 65536"), "{reason}");

    let (mut binary, _) = TestClient::connect_hello(&server.path);
    binary
        .send_raw(b"{\"id\":1,\"cmd\":\"st\xffatus\"}\n")
        .unwrap();
    let reason = expect_bye(&mut binary);
    assert!(reason.contains("UTF-8"), "{reason}");

    server.wait_clients(2);
    server.publish(&com(1.0));
    let (r, before) = good.reply_to(json!({"id": 2, "cmd": "status"}));
    assert_eq!(r["ok"], true);
    assert_eq!(kinds(&before), vec![("com".to_string(), 1.0)]);
    assert_eq!(edge.request(json!({"id": 2, "cmd": "status"}))["ok"], true);
}

/// The fake pipeline's publish loop: `n` Com messages with t = 0, 1, …, in bursts, timing each
/// publish. Returns (longest publish, total time inside publish).
fn publish_ticks(hub: &dyn Publisher, n: usize, burst: usize) -> (Duration, Duration) {
    let mut longest = Duration::ZERO;
    let mut total = Duration::ZERO;
    for i in 0..n {
        let msg = com(i as f64);
        let t0 = Instant::now();
        hub.publish(&msg);
        let dt = t0.elapsed();
        longest = longest.max(dt);
        total += dt;
        if i % burst == burst - 1 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    (longest, total)
}

#[test]
fn a_client_that_never_reads_disturbs_neither_the_pipeline_nor_other_clients() {
    const N: usize = 8000;
    let server = TestServer::start_with(1024, test_options());

    let (mut slow, _) = TestClient::connect_hello(&server.path);
    assert_eq!(
        slow.request(json!({"id": 1, "cmd": "subscribe", "streams": ["com"]}))["ok"],
        true
    );
    let (mut good, _) = TestClient::connect_hello(&server.path);
    assert_eq!(
        good.request(json!({"id": 1, "cmd": "subscribe", "streams": ["com", "state"]}))["ok"],
        true
    );

    let reader = std::thread::spawn(move || {
        let mut ts = Vec::with_capacity(N);
        while ts.len() < N {
            let v = good.next().expect("the good client was disconnected");
            assert_eq!(v["type"], "com", "the good client got {v}");
            ts.push(v["t"].as_f64().unwrap());
        }
        (ts, good)
    });

    let hub = Arc::clone(&server.hub);
    let t0 = Instant::now();
    let (longest, total) = publish_ticks(&*hub, N, 10);
    let elapsed = t0.elapsed();
    eprintln!("{N} publishes: {elapsed:?} in all, {total:?} in publish, longest {longest:?}");
    assert!(
        longest < Duration::from_millis(100),
        "a publish took {longest:?}"
    );
    assert!(total < Duration::from_secs(2), "publishing took {total:?}");
    assert!(elapsed < Duration::from_secs(20));

    let (ts, mut good) = reader.join().unwrap();
    let expected: Vec<f64> = (0..N).map(|i| i as f64).collect();
    assert!(ts == expected, "the good client missed or reordered ticks");
    assert!(
        hub.dropped() > 0,
        "the slow client's queue never overflowed"
    );
    assert_eq!(
        hub.clients(),
        2,
        "the slow client should still be connected"
    );

    // The slow client finally reads: every gap is announced by a dropped notice.
    let mut next_t = 0u64;
    let mut dropped = 0u64;
    let mut notices = 0;
    while next_t < N as u64 {
        let v = slow.next().expect("the slow client was disconnected");
        match v["type"].as_str().unwrap() {
            "dropped" => {
                let count = v["count"].as_u64().unwrap();
                assert!(count > 0);
                dropped += count;
                next_t += count;
                notices += 1;
            }
            "com" => {
                assert_eq!(
                    v["t"].as_f64().unwrap(),
                    next_t as f64,
                    "after {dropped} dropped"
                );
                next_t += 1;
            }
            other => panic!("unexpected {other}: {v}"),
        }
    }
    assert_eq!(next_t, N as u64);
    assert!(notices >= 1);
    assert_eq!(dropped, hub.dropped());
    assert_eq!(slow.request(json!({"id": 2, "cmd": "status"}))["ok"], true);
    assert_eq!(good.request(json!({"id": 2, "cmd": "status"}))["ok"], true);
}

#[test]
fn a_client_that_never_reads_is_disconnected_after_the_write_timeout() {
    let server = TestServer::start_with(
        64,
        ServeOptions {
            write_timeout: Duration::from_millis(300),
            ..test_options()
        },
    );
    let (mut stuck, _) = TestClient::connect_hello(&server.path);
    stuck.request(json!({"id": 1, "cmd": "subscribe", "streams": ["com"]}));
    let (mut other, _) = TestClient::connect_hello(&server.path);
    let stop = Arc::new(AtomicBool::new(false));
    let publisher = {
        let hub = Arc::clone(&server.hub);
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || {
            let mut i = 0;
            while !stop.load(Ordering::Relaxed) {
                hub.publish(&com(i as f64));
                i += 1;
                if i % 50 == 0 {
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
            i
        })
    };
    server.wait_clients(1);
    stop.store(true, Ordering::Relaxed);
    let published = publisher.join().unwrap();
    assert!(published > 1000);
    // It has left the hub; reading now, it gets what had been written (whole lines) and a bye
    // saying why.
    let mut lines = 0;
    let mut last = None;
    while let Some(v) = stuck.next() {
        lines += 1;
        last = Some(v);
    }
    let last = last.unwrap();
    assert_eq!(last["type"], "bye", "{last}");
    assert_eq!(
        last["reason"], "not reading: no bytes accepted for 0.3 s",
        "after {lines} lines"
    );
    assert_eq!(other.request(json!({"id": 1, "cmd": "status"}))["ok"], true);
}

#[test]
fn shutdown_says_bye_closes_every_connection_and_serve_returns() {
    let mut server = TestServer::start_with(
        64,
        ServeOptions {
            shutdown_grace: Duration::from_millis(500),
            ..test_options()
        },
    );
    let (mut a, _) = TestClient::connect_hello(&server.path);
    a.request(json!({"id": 1, "cmd": "subscribe", "streams": ["com"]}));
    let (mut b, _) = TestClient::connect_hello(&server.path);
    // One that stopped reading with its socket buffer full: must not hold up the shutdown.
    let (mut stuck, _) = TestClient::connect_hello(&server.path);
    stuck.request(json!({"id": 1, "cmd": "subscribe", "streams": ["com"]}));
    for i in 0..20 {
        server.publish(&com(i as f64));
    }
    let (_, before) = a.reply_to(json!({"id": 2, "cmd": "status"}));
    assert_eq!(before.len(), 20);
    a.request(json!({"id": 3, "cmd": "unsubscribe", "streams": ["com"]}));
    for i in 0..5000 {
        server.publish(&com(i as f64));
        if i % 100 == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    wait_until(|| server.hub.dropped() > 0, "the stuck client to overflow");

    let (result, took) = server.shutdown();
    result.unwrap();
    assert!(
        took < Duration::from_secs(5),
        "serve took {took:?} to return"
    );
    assert_eq!(expect_bye(&mut b), "daemon shutting down");
    assert_eq!(expect_bye(&mut a), "daemon shutting down");
    let mut n = 0;
    while stuck.next().is_some() {
        n += 1;
    }
    assert!(n > 20, "the stuck client had {n} lines waiting");
    assert_eq!(server.hub.clients(), 0);
    assert!(!server.path.exists(), "the socket file should be removed");
    assert!(std::os::unix::net::UnixStream::connect(&server.path).is_err());
}

#[test]
fn too_many_clients_are_refused_with_a_bye() {
    let server = TestServer::start_with(
        16,
        ServeOptions {
            max_clients: 2,
            ..test_options()
        },
    );
    let (_a, _) = TestClient::connect_hello(&server.path);
    let (_b, _) = TestClient::connect_hello(&server.path);
    server.wait_clients(2);
    let mut c = TestClient::connect(&server.path);
    let bye = c.next().unwrap();
    assert_eq!(bye["type"], "bye");
    assert!(bye["reason"].as_str().unwrap().contains("too many clients"));
    assert!(c.next().is_none());
    drop(_a);
    server.wait_clients(1);
    let (_d, _) = TestClient::connect_hello(&server.path);
}
