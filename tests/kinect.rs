//! The Kinect path as a user runs it: a rendered depth recording (fakenect format) through the
//! real `sesc` binary, the real driver code on Debian's fake libfreenect, the built-in tracker
//! with the real PCL forest, the daemon's socket.

mod server_support;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use kinect_v1::render::{render_fakenect_dir, Pose, RenderOptions};
use serde_json::json;
use server_support::daemon::StderrDrain;
use server_support::TestClient;
use sesc::recording::{Joint, Record, RecordingReader};

const FAKE_DIR: &str = "/usr/lib/x86_64-linux-gnu/fakenect";

fn sesc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sesc"))
}

fn ci() -> bool {
    std::env::var("CI").as_deref() == Ok("true")
}

/// The forest from the shared models (fails under CI=true when missing, else skips).
fn forest() -> Option<PathBuf> {
    match depth_tracker::forest::locate_shared_forest() {
        Some(p) => Some(p),
        None if ci() => panic!("CI=true but the PCL forest is missing: set SESC_FOREST_DIR"),
        None => {
            eprintln!("skipping: the PCL forest was not found (SESC_FOREST_DIR)");
            None
        }
    }
}

fn fake_lib() -> bool {
    let ok = Path::new(FAKE_DIR).join("libfreenect.so.0.5").exists();
    if !ok && ci() {
        panic!("CI=true but the fake libfreenect is missing: apt-get install libfreenect0.5");
    }
    ok
}

/// A subject standing 2.5 m in front of a level camera 0.8 m above the floor, swaying gently
/// forward and back about the ankles, `frames` frames at 30 fps, noise on.
fn render(dir: &Path, frames: usize) {
    let base = Pose::standing(2.5, 0.8);
    let ankle = base.joints[Joint::LeftFoot.index()];
    let poses: Vec<Pose> = (0..frames)
        .map(|i| {
            let a = 2f64.to_radians() * (i as f64 / 30.0 * 1.5).sin();
            let (s, c) = a.sin_cos();
            let mut p = base;
            for j in &mut p.joints {
                let (y, z) = (j[1] - ankle[1], j[2] - ankle[2]);
                *j = [j[0], ankle[1] + c * y - s * z, ankle[2] + s * y + c * z];
            }
            p
        })
        .collect();
    let options = RenderOptions {
        noise_sigma_raw: 0.5,
        dropout: 0.02,
        ..RenderOptions::default()
    };
    render_fakenect_dir(dir, &poses, &options).unwrap();
}

#[test]
fn sesc_track_recovers_the_rendered_joints_and_the_camera_pose() {
    let Some(forest) = forest() else { return };
    let dir = tempfile::tempdir().unwrap();
    let depth = dir.path().join("depth");
    render(&depth, 60);
    let out_path = dir.path().join("tracked.jsonl");
    let out = sesc()
        .arg("track")
        .arg(&depth)
        .arg("-o")
        .arg(&out_path)
        .arg("--forest")
        .arg(&forest)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("60 skeletons from 60 depth frames"),
        "{stderr}"
    );

    // the per-joint table against the renderer's truth
    let rms: Vec<(String, f64)> = stdout
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            (f[0].to_string(), f[1].parse().unwrap())
        })
        .collect();
    assert_eq!(rms.len(), 15, "{stdout}");
    let mean = rms.iter().map(|r| r.1).sum::<f64>() / 15.0;
    assert!(mean < 80.0, "mean joint rms {mean:.0} mm\n{stdout}");
    for (name, e) in &rms {
        let limit = if name.ends_with("hand") { 200.0 } else { 120.0 };
        assert!(*e < limit, "{name}: {e} mm\n{stdout}");
    }

    // the recording: every frame a skeleton with the trunk and legs, the pose from the scene
    let reader = RecordingReader::open(&out_path).unwrap();
    let pose = reader.header().camera.pose_in_board.expect("camera pose");
    // the board's top centre is ~2.5 m ahead and 0.8 − 0.053 m below the camera
    let t = pose.translation_m;
    assert!(t[0].abs() < 0.05 && (t[1] - 2.5).abs() < 0.1, "{t:?}");
    assert!((t[2] - 0.747).abs() < 0.02, "{t:?}");
    let skeletons: Vec<_> = reader
        .merged()
        .filter_map(|r| match r.unwrap() {
            Record::Skeleton(s) => Some(s),
            _ => None,
        })
        .collect();
    assert_eq!(skeletons.len(), 60);
    for s in &skeletons[10..] {
        for j in [
            Joint::LeftHip,
            Joint::RightHip,
            Joint::LeftKnee,
            Joint::RightKnee,
            Joint::Neck,
        ] {
            assert!(s.joint(j).is_some(), "{} missing at t = {}", j.name(), s.t);
        }
    }
}

fn wait_for_socket(socket: &Path) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while !socket.exists() {
        assert!(
            Instant::now() < deadline,
            "the daemon did not create its socket"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn the_daemon_streams_kinect_skeletons_through_the_fake_library() {
    let Some(forest) = forest() else { return };
    if !fake_lib() {
        eprintln!("skipping: no fake libfreenect");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let depth = dir.path().join("depth");
    render(&depth, 120);
    let socket = dir.path().join("sescd.sock");
    let config = dir.path().join("sescd.toml");
    std::fs::write(
        &config,
        format!(
            "[web]\nenabled = false\n[daemon]\nstate_dir = {:?}\n[server]\nsocket = {:?}\n[source]\nkind = \"devices\"\n\
             board = \"emulated\"\nskeleton = \"kinect\"\n[kinect]\nforest_dir = {:?}\n",
            dir.path().join("state"),
            socket,
            forest
        ),
    )
    .unwrap();
    let mut child = sesc()
        .args(["daemon", "--config"])
        .arg(&config)
        .env("LD_LIBRARY_PATH", FAKE_DIR)
        .env("FAKENECT_PATH", &depth)
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // read all along: the info log would fill the pipe and block the daemon
    let stderr = StderrDrain::start(&mut child).unwrap();
    wait_for_socket(&socket);
    let mut c = TestClient::connect(&socket);
    // the hello comes at once; the forest loads meanwhile on the Kinect's thread, from its bz2
    // source on a fresh machine (no cache yet), which took more than 30 s on a loaded 2-core
    // CI machine: the skeletons' deadline covers that
    c.writer
        .set_read_timeout(Some(Duration::from_secs(120)))
        .unwrap();
    assert_eq!(c.next().expect("a hello")["type"], "hello");
    c.request(json!({"id": 1, "cmd": "subscribe", "streams": ["raw"]}));
    let mut skeletons = 0;
    let mut accels = 0;
    let deadline = Instant::now() + Duration::from_secs(180);
    while skeletons < 30 && Instant::now() < deadline {
        let Some(m) = c.next() else { break };
        if m["type"] == "raw" && m["source"] == "skeleton" {
            let joints = m["sample"]["joints"].as_object().unwrap();
            assert!(joints.len() >= 13, "{m}");
            let z = joints["torso"][2].as_f64().unwrap();
            assert!((z - 2.5).abs() < 0.2, "torso depth {z}: {m}");
            skeletons += 1;
        }
        if m["type"] == "raw" && m["source"] == "accel" {
            let y = m["sample"]["mps2"][1].as_f64().unwrap();
            assert!((y + 9.8).abs() < 0.1, "{m}");
            accels += 1;
        }
    }
    assert!(skeletons >= 30, "{skeletons} skeleton samples");
    assert!(accels > 0, "no accelerometer sample");
    let status = c.request(json!({"id": 2, "cmd": "status"}));
    let sources = status["result"]["sources"].as_array().unwrap();
    assert!(sources.iter().any(|s| s["source"] == "kinect"), "{status}");
    // the camera pose the pipeline uses came from the scene: 0.8 m above the floor, level
    let camera = &status["result"]["camera"];
    assert_eq!(camera["from"], "scene", "{status}");
    let h = camera["height_above_floor_m"].as_f64().unwrap();
    assert!((h - 0.8).abs() < 0.02, "{camera}");
    assert!(
        camera["pitch_degs"].as_f64().unwrap().abs() < 1.0,
        "{camera}"
    );
    assert_eq!(camera["board_found"], true, "{camera}");
    let _ = Command::new("kill")
        .args(["-s", "TERM", &child.id().to_string()])
        .status();
    let deadline = Instant::now() + Duration::from_secs(10);
    let code = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s.code();
        }
        assert!(Instant::now() < deadline, "no exit after SIGTERM");
        std::thread::sleep(Duration::from_millis(20));
    };
    let log = stderr.finish();
    assert_eq!(code, Some(0), "{log}");
    assert!(log.contains("camera pose from the scene"), "{log}");
}

#[test]
fn missing_forest_and_bad_recordings_are_refused_with_the_place() {
    let dir = tempfile::tempdir().unwrap();
    // no forest: the message names the setting and where to read how to get it
    let out = sesc()
        .args(["record", "--kinect", "--seconds", "1", "-o"])
        .arg(dir.path().join("k.jsonl"))
        .arg("--forest")
        .arg(dir.path().join("no-forest"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("kinect.forest_dir") && err.contains("docs/tracker.md"),
        "{err}"
    );
    assert!(!dir.path().join("k.jsonl").exists());
    // a directory that is not a fakenect recording
    let Some(forest) = forest() else { return };
    let out = sesc()
        .arg("track")
        .arg(dir.path())
        .arg("-o")
        .arg(dir.path().join("t.jsonl"))
        .arg("--forest")
        .arg(&forest)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("INDEX.txt"), "{err}");
}

#[test]
fn record_says_there_is_no_camera_before_loading_the_forest_and_track_reads_sesc_forest_dir() {
    let Some(forest) = forest() else { return };
    if !fake_lib() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // the fake library without FAKENECT_PATH sees no camera
    let out = sesc()
        .args(["record", "--kinect", "--seconds", "1", "-o"])
        .arg(dir.path().join("k.jsonl"))
        .arg("--forest")
        .arg(&forest)
        .env("LD_LIBRARY_PATH", FAKE_DIR)
        .env_remove("FAKENECT_PATH")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("finds no Kinect v1"), "{err}");
    assert!(
        !err.contains("forest loaded"),
        "the forest was loaded first: {err}"
    );
    assert!(!dir.path().join("k.jsonl").exists());
    // sesc track takes the forest from SESC_FOREST_DIR when --forest is not given, and caches
    // it in the user's cache directory
    let rec = dir.path().join("rec");
    render(&rec, 3);
    let cache = dir.path().join("cache");
    let out = sesc()
        .arg("track")
        .arg(&rec)
        .arg("-o")
        .arg(dir.path().join("t.jsonl"))
        .env("SESC_FOREST_DIR", &forest)
        .env("XDG_CACHE_HOME", &cache)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let cached = std::fs::read_dir(cache.join("sesc"))
        .map(|d| d.count())
        .unwrap_or(0);
    assert_eq!(cached, 3, "one cache copy per tree: {err}");
}
