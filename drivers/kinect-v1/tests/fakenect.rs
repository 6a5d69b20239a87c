//! The real driver code against Debian's fake libfreenect.
//!
//! The library is bound at process start (the test binary links libfreenect), so each test
//! re-executes this test binary with `--exact <its own name>`, `LD_LIBRARY_PATH` pointing at
//! the fake library, `FAKENECT_PATH` at a rendered recording, and [`CHILD`] set; the child runs
//! the driver and asserts, the parent checks the child's exit status and its "ok" marker.
//!
//! When the fake library is missing: with `CI=true` the tests fail; otherwise they are skipped
//! with a message.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use kinect_v1::render::{self, RenderedRecording, TRUTH_FILE};
use kinect_v1::{
    depth, ffi, Backend, Config, DisconnectReason, Error, Event, Kinect, Led, Pose, RenderOptions,
};

const FAKE_DIR: &str = "/usr/lib/x86_64-linux-gnu/fakenect";
const CHILD: &str = "SESC_KINECT_FAKENECT_CHILD";
const OK_MARKER: &str = "SESC-KINECT-CHILD-OK";
const STEP: Duration = Duration::from_secs(15);

fn fake_lib() -> PathBuf {
    Path::new(FAKE_DIR).join("libfreenect.so.0.5")
}

fn fake_available() -> bool {
    if fake_lib().exists() {
        return true;
    }
    if std::env::var("CI").as_deref() == Ok("true") {
        panic!(
            "CI=true but the fake libfreenect is missing ({}): apt-get install libfreenect0.5",
            fake_lib().display()
        );
    }
    eprintln!(
        "skipping: {} missing (apt-get install libfreenect0.5)",
        fake_lib().display()
    );
    false
}

fn is_child() -> bool {
    std::env::var_os(CHILD).is_some()
}

/// Re-runs test `name` in a child bound to the fake library.
fn run_child(name: &str, fakenect_path: &Path, extra: &[(&str, &str)]) {
    let mut ld = FAKE_DIR.to_string();
    if let Some(old) = std::env::var_os("LD_LIBRARY_PATH") {
        ld = format!("{ld}:{}", old.to_string_lossy());
    }
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    cmd.args(["--exact", name, "--nocapture", "--test-threads=1"])
        .env(CHILD, "1")
        .env("LD_LIBRARY_PATH", ld)
        .env("FAKENECT_PATH", fakenect_path);
    for (k, v) in extra {
        cmd.env(k, v);
    }
    let out = cmd.output().expect("spawn the test binary");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && stdout.contains(OK_MARKER),
        "child {name} failed ({:?})\n--- stdout\n{stdout}\n--- stderr\n{stderr}",
        out.status
    );
}

fn child_done() {
    println!("{OK_MARKER}");
}

fn read_truth(dir: &Path) -> RenderedRecording {
    serde_json::from_slice(&std::fs::read(dir.join(TRUTH_FILE)).unwrap()).unwrap()
}

/// The depth payload of a `.pgm` record as the renderer wrote it.
fn read_pgm(path: &Path) -> Vec<u16> {
    let bytes = std::fs::read(path).unwrap();
    let nl = bytes.iter().position(|b| *b == b'\n').unwrap();
    assert_eq!(&bytes[..nl], b"P5 640 480 65535");
    bytes[nl + 1..]
        .chunks_exact(2)
        .map(|c| u16::from_le_bytes([c[0], c[1]]))
        .collect()
}

fn walking_poses(n: usize) -> Vec<Pose> {
    let base = Pose::standing(2.6, 0.75);
    (0..n)
        .map(|i| base.translated([0.02 * i as f64, 0.0, -0.03 * i as f64]))
        .collect()
}

fn next(k: &Kinect) -> Event {
    k.recv_timeout(STEP)
        .expect("no event from the driver within 15 s")
}

const GRAVITY: [f64; 3] = [0.61, -9.72, 1.13];

#[test]
fn plays_rendered_frames_and_accel_then_ends() {
    const NAME: &str = "plays_rendered_frames_and_accel_then_ends";
    if is_child() {
        let dir = PathBuf::from(std::env::var_os("FAKENECT_PATH").unwrap());
        assert_eq!(
            kinect_v1::backend(),
            Backend::Fakenect,
            "fake library not loaded"
        );
        let truth = read_truth(&dir);
        let k = Kinect::open_with(Config {
            accel_every_frames: 1,
            queue_capacity: 64,
            ..Config::default()
        })
        .unwrap();
        match next(&k) {
            Event::Connected { backend, .. } => assert_eq!(backend, Backend::Fakenect),
            e => panic!("expected Connected, got {e:?}"),
        }
        let mut frames = Vec::new();
        let mut accels = Vec::new();
        let mut controlled = false;
        loop {
            match next(&k) {
                Event::DepthFrame(f) => {
                    frames.push(f);
                    if !controlled {
                        // playback sleeps 0.1 s before the next record: the commands land then
                        k.set_led(Led::Green).unwrap();
                        k.set_tilt_degs(5.0).unwrap();
                        controlled = true;
                    }
                }
                Event::Accel(a) => accels.push(a),
                Event::EndOfStream => break,
                e => panic!("unexpected {e:?}"),
            }
        }
        // the thread ends after EndOfStream and the channel closes
        assert!(k.recv_timeout(STEP).is_err());
        assert!(matches!(k.set_led(Led::Off), Err(Error::ThreadGone)));

        assert_eq!(frames.len(), truth.frames.len());
        for (f, t) in frames.iter().zip(&truth.frames) {
            assert_eq!(f.device_timestamp, t.device_timestamp);
            assert_eq!(f.seq, t.index as u64);
            let want = read_pgm(&dir.join(&t.depth_file));
            assert!(f.raw == want, "frame {} differs from its .pgm", t.index);
        }
        for w in frames.windows(2) {
            // 0.1 s between records in the recording; fakenect reproduces the gap
            let gap = w[1].host_time - w[0].host_time;
            assert!(gap >= Duration::from_millis(80), "gap {gap:?}");
        }
        // known pixels: the torso's front surface, decoded by the driver-side model
        let k0 = truth.intrinsics;
        for (f, t) in frames.iter().zip(&truth.frames) {
            let torso = t.joints["torso"];
            let (u, v, _) = k0.point_to_pixel(torso).unwrap();
            let (u, v) = (u.round() as usize, v.round() as usize);
            let raw = f.get(u, v);
            let surface = torso[2] - 0.13;
            // the renderer's ray hits at the pixel centre; expect the quantised surface depth
            let z = depth::raw_to_m(raw).expect("torso pixel has a value");
            assert!((z - surface).abs() < 0.02, "torso z {z} vs {surface}");
            let p = depth::raw_pixel_to_point(&k0, u, v, raw).unwrap();
            // on the ray through the torso joint, at the decoded depth (±1 px rounding)
            let s = z / torso[2];
            assert!((p[0] - s * torso[0]).abs() < 0.008, "{p:?} vs {torso:?}");
            assert!((p[1] - s * torso[1]).abs() < 0.008, "{p:?} vs {torso:?}");
            // top-left corner (above the floor's horizon, away from the body): no return
            assert_eq!(f.get(5, 5), depth::RAW_NO_VALUE);
            // bottom-left corner: the floor, perpendicular to gravity, one foot radius and the
            // board's height below the lower foot joint
            let floor = depth::raw_pixel_to_point(&k0, 5, 475, f.get(5, 475)).unwrap();
            let g = (GRAVITY.iter().map(|x| x * x).sum::<f64>()).sqrt();
            let up = GRAVITY.map(|x| -x / g);
            let h = |p: [f64; 3]| p[0] * up[0] + p[1] * up[1] + p[2] * up[2];
            let feet = h(t.joints["left_foot"]).min(h(t.joints["right_foot"]));
            let want = feet - 0.04 - render::BOARD_SIZE_M[2];
            assert!(
                (h(floor) - want).abs() < 0.01,
                "floor {floor:?}: {} vs {want}",
                h(floor)
            );
        }

        assert_eq!(accels.len(), frames.len());
        let counts = truth.frames[0].accel_counts;
        for a in &accels {
            assert_eq!(a.raw_counts, Some(counts));
            let m = a.mps2.unwrap();
            for i in 0..3 {
                assert_eq!(m[i], counts[i] as f64 / 819.0 * 9.80665);
                assert!((m[i] - GRAVITY[i]).abs() < 0.007, "{m:?}");
            }
            assert_eq!(a.tilt_degs, Some(3.0));
        }
        assert_eq!(
            k.stats().dropped.load(std::sync::atomic::Ordering::Relaxed),
            0
        );
        k.shutdown().unwrap();
        child_done();
        return;
    }
    if !fake_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("rec");
    let opts = RenderOptions {
        frame_interval_s: 0.1,
        gravity_mps2: GRAVITY,
        tilt_degs: 3.0,
        ..RenderOptions::default()
    };
    let r = render::render_fakenect_dir(&rec, &walking_poses(3), &opts).unwrap();
    assert_eq!(r.frames.len(), 3);
    let index = std::fs::read_to_string(rec.join("INDEX.txt")).unwrap();
    assert_eq!(index.lines().count(), 6);
    assert!(index.starts_with("a-1290000000.000000-0.dump\nd-1290000000.000000-7.pgm\n"));
    run_child(NAME, &rec, &[]);
}

#[test]
fn reports_missing_camera_then_reconnects_when_it_appears() {
    const NAME: &str = "reports_missing_camera_then_reconnects_when_it_appears";
    if is_child() {
        let path = PathBuf::from(std::env::var_os("FAKENECT_PATH").unwrap());
        let staged = PathBuf::from(std::env::var_os("STAGED_RECORDING").unwrap());
        assert_eq!(
            kinect_v1::backend(),
            Backend::Fakenect,
            "fake library not loaded"
        );
        assert!(!path.exists());
        let k = Kinect::open_with(Config {
            reconnect_min: Duration::from_millis(20),
            reconnect_max: Duration::from_millis(80),
            ..Config::default()
        })
        .unwrap();
        match next(&k) {
            Event::Disconnected { reason } => assert_eq!(reason, DisconnectReason::NoDevice),
            e => panic!("expected Disconnected, got {e:?}"),
        }
        assert!(matches!(k.set_led(Led::Red), Err(Error::NotConnected)));
        // several retries fail silently meanwhile (one Disconnected per transition)
        assert!(k.recv_timeout(Duration::from_millis(400)).is_err());
        assert!(k.is_running());
        // the camera "returns": the recording appears atomically
        std::fs::rename(&staged, &path).unwrap();
        let t0 = Instant::now();
        match next(&k) {
            Event::Connected { backend, attempt } => {
                assert_eq!(backend, Backend::Fakenect);
                assert!(attempt > 2, "attempt {attempt}");
            }
            e => panic!("expected Connected, got {e:?}"),
        }
        assert!(t0.elapsed() < Duration::from_secs(2));
        let truth = read_truth(&path);
        let mut n = 0;
        loop {
            match next(&k) {
                Event::DepthFrame(f) => {
                    let t = &truth.frames[n];
                    assert_eq!(f.device_timestamp, t.device_timestamp);
                    assert!(f.raw == read_pgm(&path.join(&t.depth_file)));
                    n += 1;
                }
                Event::Accel(_) => {}
                Event::EndOfStream => break,
                e => panic!("unexpected {e:?}"),
            }
        }
        assert_eq!(n, truth.frames.len());
        assert_eq!(
            k.stats()
                .connects
                .load(std::sync::atomic::Ordering::Relaxed),
            1
        );
        k.shutdown().unwrap();
        child_done();
        return;
    }
    if !fake_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let staged = tmp.path().join("staged");
    let opts = RenderOptions {
        frame_interval_s: 0.0,
        noise_sigma_raw: 0.5,
        dropout: 0.01,
        ..RenderOptions::default()
    };
    render::render_fakenect_dir(&staged, &walking_poses(2), &opts).unwrap();
    run_child(
        NAME,
        &tmp.path().join("rec"),
        &[("STAGED_RECORDING", staged.to_str().unwrap())],
    );
}

#[test]
fn a_full_queue_drops_the_oldest_frames_never_a_state_event() {
    const NAME: &str = "a_full_queue_drops_the_oldest_frames_never_a_state_event";
    if is_child() {
        assert_eq!(
            kinect_v1::backend(),
            Backend::Fakenect,
            "fake library not loaded"
        );
        let k = Kinect::open_with(Config {
            queue_capacity: 2,
            accel_every_frames: 0,
            ..Config::default()
        })
        .unwrap();
        // read nothing until the pump has played the whole recording and stopped
        let t0 = Instant::now();
        while k.is_running() {
            assert!(t0.elapsed() < STEP, "driver did not finish");
            std::thread::sleep(Duration::from_millis(10));
        }
        // the last 2 frames survive; the state events all do, in order
        let left: Vec<Event> = k.drain();
        assert_eq!(left.len(), 4, "{left:?}");
        assert!(matches!(left[0], Event::Connected { .. }), "{left:?}");
        for (e, seq) in left[1..3].iter().zip([4, 5]) {
            match e {
                Event::DepthFrame(f) => assert_eq!(f.seq, seq),
                e => panic!("expected frame {seq}, got {e:?}"),
            }
        }
        assert!(matches!(left[3], Event::EndOfStream));
        assert!(matches!(
            k.recv_timeout(Duration::from_millis(10)),
            Err(kinect_v1::RecvError::Closed)
        ));
        let st = k.stats();
        assert_eq!(st.frames.load(std::sync::atomic::Ordering::Relaxed), 6);
        assert_eq!(st.dropped.load(std::sync::atomic::Ordering::Relaxed), 4);
        k.shutdown().unwrap();
        child_done();
        return;
    }
    if !fake_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("rec");
    let opts = RenderOptions {
        frame_interval_s: 0.0,
        scene: render::SceneChoice::BodyOnly,
        ..RenderOptions::default()
    };
    render::render_fakenect_dir(&rec, &walking_poses(6), &opts).unwrap();
    run_child(NAME, &rec, &[]);
}

/// Every imported symbol exists in the fake library, and the probe that tells the real library
/// apart does not; and the test binary itself imports no other `freenect_` symbol.
#[test]
fn fake_library_exports_every_imported_symbol() {
    if is_child() || !fake_available() {
        return;
    }
    let path = std::ffi::CString::new(fake_lib().to_str().unwrap()).unwrap();
    // SAFETY: dlopen/dlsym/dlclose on a library path; nothing from it is called.
    unsafe {
        let h = libc::dlopen(path.as_ptr(), libc::RTLD_NOW | libc::RTLD_LOCAL);
        assert!(!h.is_null(), "dlopen {}", fake_lib().display());
        for s in ffi::IMPORTED_SYMBOLS {
            let c = std::ffi::CString::new(*s).unwrap();
            assert!(!libc::dlsym(h, c.as_ptr()).is_null(), "fake lacks {s}");
        }
        let probe = std::ffi::CString::new(ffi::REAL_ONLY_PROBE_SYMBOL).unwrap();
        assert!(libc::dlsym(h, probe.as_ptr()).is_null());
        libc::dlclose(h);
    }
    // the parent runs against the real library (linked through pkg-config)
    assert_eq!(kinect_v1::backend(), Backend::Hardware);
    let exe = std::env::current_exe().unwrap();
    match Command::new("nm")
        .arg("-D")
        .arg("--undefined-only")
        .arg(&exe)
        .output()
    {
        Ok(out) if out.status.success() => {
            let text = String::from_utf8_lossy(&out.stdout);
            let imported: BTreeMap<&str, ()> = text
                .lines()
                .filter_map(|l| l.split_whitespace().last())
                .filter(|s| s.starts_with("freenect_"))
                .map(|s| (s, ()))
                .collect();
            assert!(
                !imported.is_empty(),
                "test binary imports no freenect_ symbol?"
            );
            for s in imported.keys() {
                assert!(ffi::IMPORTED_SYMBOLS.contains(s), "unexpected import {s}");
            }
        }
        _ => eprintln!("nm not available: symbol list of the binary not checked"),
    }
}
