//! The external-tracker bridge as a user runs it: the real daemon in devices mode with
//! `source.skeleton = "bridge"`, the example client `scripts/bridge_client.py` sending NiTE
//! frames in millimetres, and a socket client seeing them as canonical skeletons in metres.

mod server_support;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::json;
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
            "[daemon]\nstate_dir = {:?}\n[server]\nsocket = {:?}\n[source]\nkind = \"devices\"\n\
             board = \"emulated\"\nskeleton = \"bridge\"\n[bridge]\nlisten = \"unix:{}\"\n",
            dir.path().join("state"),
            socket,
            tracker.display()
        ),
    )
    .unwrap();
    let mut daemon = Command::new(env!("CARGO_BIN_EXE_sesc"))
        .args(["daemon", "--config"])
        .arg(&config)
        .stdout(Stdio::null())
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
