//! The guided assessments end to end: the real daemon binary, its socket and store, with the
//! guided simulated subject (`source.kind = "guided"`) following the prompts at 10× real time.
//! Each kind runs, is stored, and `sesc assessments` lists it; the values are checked against
//! what the simulated subject does (more sway eyes closed and on foam, leans of 70 % of its
//! support, even weight bearing).
//!
//! What they measure depends only on the prompts, never on the wall clock: the subject hears a
//! prompt at the sample time it was said (it never runs further ahead of the pipeline than its
//! reaction time), and its time stands while the daemon waits for a command
//! (`source.pause_while_waiting`), each command sent once it stands, so every assessment starts
//! and every trial is confirmed at the same sample time in every run.

mod server_support;
mod web_support;

use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use serde_json::{json, Value};
use server_support::daemon::{daemon_command, ok, sesc, signal, spawn_until_hello, Client};

struct Daemon {
    child: Child,
    socket: PathBuf,
    state_dir: PathBuf,
    /// The dashboard's address.
    web: std::net::SocketAddr,
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start(dir: &Path) -> Daemon {
    let socket = dir.join("sescd.sock");
    let state_dir = dir.join("state");
    let config = dir.join("sescd.toml");
    let web: std::net::SocketAddr = format!("127.0.0.1:{}", web_support::free_port())
        .parse()
        .unwrap();
    std::fs::write(
        &config,
        format!(
            "[daemon]\nstate_dir = {state_dir:?}\n[server]\nsocket = {socket:?}\n\
             write_timeout_s = 60.0\n[web]\nlisten = \"{web}\"\n[source]\nkind = \"guided\"\nspeed = 10.0\n\
             start_delay_s = 1.0\nsubject_seed = 1\nseed = 1\npause_while_waiting = true\n\
             [calibration]\nauto_start = false\n\
             [recording]\nsessions = true\nflush_interval_s = 0.2\n"
        ),
    )
    .unwrap();
    let mut daemon = daemon_command(&config, Some("info"));
    daemon.stderr(Stdio::null());
    let mut child = spawn_until_hello(daemon, &socket);
    web_support::wait_for_port(web, &mut child);
    Daemon {
        child,
        socket,
        state_dir,
        web,
    }
}

/// Waits until the guided subject's time stands, the daemon waiting for a command (its
/// `status` counters say so once every sample before has been processed); the stream
/// messages read meanwhile.
fn wait_until_the_subject_waits(client: &mut Client) -> Vec<Value> {
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut seen = Vec::new();
    loop {
        let (s, more) = client.request(json!({"cmd": "status"}));
        seen.extend(more);
        let waits = s["result"]["sources"]
            .as_array()
            .into_iter()
            .flatten()
            .any(|src| {
                src["source"] == "guided" && src["counters"]["waiting_for_a_command"] == true
            });
        if waits {
            return seen;
        }
        assert!(Instant::now() < deadline, "the subject never waited: {s}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The store's row ids the daemon's `stored` messages gave, in order (checked against the
/// store's list at the end).
static STORED_IDS: std::sync::Mutex<Vec<i64>> = std::sync::Mutex::new(Vec::new());

/// Runs `kind` to its end, confirming each condition when asked; the `finished` message's
/// result, after the `stored` message that follows it (its id kept in [`STORED_IDS`]).
fn run(client: &mut Client, kind: &str, options: Value) -> (Value, Vec<Value>) {
    wait_until_the_subject_waits(client);
    let (r, before) =
        client.request(json!({"cmd": "assess_start", "kind": kind, "options": options}));
    assert_eq!(r["ok"], true, "{r}");
    assert_eq!(r["result"]["assessment"]["kind"], kind, "{r}");
    // the first prompts are published before the reply
    let mut pending: std::collections::VecDeque<Value> = before.into();
    let mut seen = Vec::new();
    loop {
        let m = next_assessment_message(client, &mut pending);
        seen.push(m.clone());
        match m["event"].as_str().unwrap() {
            "finished" => {
                let result = m["result"].clone();
                // then the store's row, from the store's thread once written
                let m = next_assessment_message(client, &mut pending);
                assert_eq!(m["event"], "stored", "after finished: {m}");
                assert_eq!(m["kind"], kind, "{m}");
                assert!(m.get("result").is_none(), "{m}");
                let id = m["id"].as_i64().unwrap_or_else(|| panic!("no id: {m}"));
                STORED_IDS.lock().unwrap().push(id);
                seen.push(m);
                return (result, seen);
            }
            "cancelled" => panic!("{kind} cancelled: {m}"),
            "prompt" if m["audience"] == "therapist" => {
                // confirming is refused while a trial runs, accepted when asked for
                let more = wait_until_the_subject_waits(client);
                pending.extend(more);
                let (r, more) = client.request(json!({"cmd": "assess_confirm"}));
                assert_eq!(r["ok"], true, "{r}");
                pending.extend(more);
                let (r, more) = client.request(json!({"cmd": "assess_confirm"}));
                assert_eq!(r["error"]["code"], "wrong_state", "{r}");
                pending.extend(more);
            }
            _ => {}
        }
    }
}

/// The next `assessment` message: from those that came with a reply first, then the socket.
fn next_assessment_message(
    client: &mut Client,
    pending: &mut std::collections::VecDeque<Value>,
) -> Value {
    loop {
        let m = match pending.pop_front() {
            Some(m) => m,
            None => client.recv().expect("the daemon closed the connection"),
        };
        if m["type"] == "assessment" {
            return m;
        }
    }
}

fn value(result: &Value, name: &str) -> f64 {
    result["measures"]["values"][name]["value"]
        .as_f64()
        .unwrap_or_else(|| panic!("no {name}: {}", result["measures"]["errors"]))
}

fn stored(state_dir: &Path, n: usize) -> Value {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let out = ok(&[
            "assessments",
            "sim-1",
            "--json",
            "--state-dir",
            state_dir.to_str().unwrap(),
        ]);
        let v: Value = serde_json::from_str(&out).unwrap();
        if v.as_array().unwrap().len() >= n || Instant::now() > deadline {
            return v;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn every_assessment_runs_end_to_end_through_the_daemon_and_is_stored() {
    let dir = tempfile::tempdir().unwrap();
    let d = start(dir.path());
    let mut client = Client::connect(&d.socket);

    // nobody on the board yet: refused, saying why
    let (r, _) = client.request(json!({"cmd": "assess_start", "kind": "quiet_standing"}));
    assert_eq!(r["ok"], false, "{r}");
    assert_eq!(r["error"]["code"], "wrong_state");
    assert!(
        r["error"]["message"]
            .as_str()
            .unwrap()
            .contains("nobody is on the board"),
        "{r}"
    );
    let (r, _) = client.request(json!({"cmd": "assess_start", "kind": "quiet_standing",
                                       "options": {"trial_s": 0.1}}));
    assert_eq!(r["error"]["code"], "bad_argument", "{r}");

    client.subscribe(&["state", "assessment"]);
    client.wait_for_state("tracking");

    // quiet standing, eyes open then closed
    let (qs, seen) = run(
        &mut client,
        "quiet_standing",
        json!({"trial_s": 20, "settle_s": 3}),
    );
    assert!(
        seen.iter()
            .any(|m| m["event"] == "prompt"
                && m["text"].as_str().unwrap().contains("close your eyes"))
    );
    // the simulated sway is 1.6× larger eyes closed; over 20 s its slowest components (0.1 Hz)
    // make one window's spread vary, and the CoM adds the tracker's noise: the margins are wide
    for (signal, factor) in [("cop", 1.1), ("com", 1.0)] {
        let spread = |c: &str| {
            value(&qs, &format!("{c}.{signal}.rms_AP"))
                + value(&qs, &format!("{c}.{signal}.rms_ML"))
        };
        let (eo, ec) = (spread("eo_firm"), spread("ec_firm"));
        eprintln!(
            "quiet standing {signal} rms_ML + rms_AP: eyes open {eo:.3} cm, closed {ec:.3} cm"
        );
        assert!(
            ec > factor * eo,
            "{signal}: eyes closed {ec} cm vs open {eo} cm"
        );
    }
    // the CoP's speed; the CoM's (15 Hz, from the skeleton) is dominated by the tracker's noise,
    // so its quotient is near 1 and is not checked
    let q = value(&qs, "romberg.firm.cop.mean_velocity_ML_AND_AP");
    eprintln!("Romberg quotient of the CoP's mean velocity: {q:.2}");
    assert!(q > 1.1 && q < 4.0, "Romberg quotient {q}");

    // status shows the running assessment; mCTSIB waits for each confirmation
    wait_until_the_subject_waits(&mut client);
    let (r, _) = client.request(json!({"cmd": "assess_start", "kind": "mctsib",
                                       "options": {"trial_s": 10, "settle_s": 3}}));
    assert_eq!(r["ok"], true, "{r}");
    let (s, _) = client.request(json!({"cmd": "status"}));
    assert_eq!(s["result"]["assessment"]["kind"], "mctsib", "{s}");
    assert_eq!(
        s["result"]["assessment"]["phase"], "awaiting_confirm",
        "{s}"
    );
    let (r, _) = client.request(json!({"cmd": "assess_start", "kind": "mctsib"}));
    assert!(
        r["error"]["message"]
            .as_str()
            .unwrap()
            .contains("is running"),
        "{r}"
    );
    let (r, _) = client.request(json!({"cmd": "assess_cancel"}));
    assert_eq!(r["ok"], true, "{r}");
    let (m, _) = run(&mut client, "mctsib", json!({"trial_s": 10, "settle_s": 3}));
    let eo_firm = value(&m, "eo_firm.cop.rms_AP");
    let ec_foam = value(&m, "ec_foam.cop.rms_AP");
    eprintln!("mCTSIB cop rms_AP: eo firm {eo_firm:.3} cm, ec foam {ec_foam:.3} cm");
    assert!(
        ec_foam > 2.0 * eo_firm,
        "foam eyes closed {ec_foam} vs {eo_firm}"
    );
    assert!(value(&m, "romberg.foam.cop.rms_AP") > 1.1);

    // limits of stability
    let (los, _) = run(&mut client, "limits_of_stability", json!({"trial_s": 5}));
    let foot_mm = 0.152 * 1000.0 * 1.75;
    for d in [
        "forward",
        "forward_right",
        "right",
        "backward_right",
        "backward",
        "backward_left",
        "left",
        "forward_left",
    ] {
        let e = value(&los, &format!("lean_{d}.excursion_mm"));
        let pct = value(&los, &format!("lean_{d}.excursion_pct_support"));
        let dc = value(&los, &format!("lean_{d}.directional_control_pct"));
        eprintln!("lean {d}: {e:.1} mm, {pct:.0} % of the support, directional control {dc:.0} %");
        assert!(e > 10.0 && e < foot_mm, "{d}: excursion {e} mm");
        assert!(pct > 35.0 && pct < 110.0, "{d}: {pct} % of the support");
        // the 15 Hz CoM from the skeleton jitters sideways: a lean's directional control is
        // well below a force plate's, and can be negative along AP (docs/assessments.md)
        assert!(dc <= 100.0, "{d}: directional control {dc} %");
    }
    let dc = value(&los, "los.mean_directional_control_pct");
    assert!(dc > 0.0 && dc <= 100.0, "mean directional control {dc} %");
    // no "forward beyond backward": the simulated subject leans to the same share (70 %) of
    // its support in every direction, and where its CoM stands over the feet decides which
    // distance is longer (a fresh-clone run gave forward 80.1 mm, backward 84.0 mm, 97 % and
    // 93 % of the support); the share of the support is checked per direction above
    let area = value(&los, "los.area_mm2");
    eprintln!("LoS area {area:.0} mm²");
    assert!(area > 1000.0, "{area}");
    assert_eq!(los["los_polygon_mm"].as_array().unwrap().len(), 8);

    // weight-bearing symmetry: the simulated subject stands evenly
    let (wb, _) = run(&mut client, "weight_bearing", json!({"trial_s": 6}));
    let right = value(&wb, "right_share_pct");
    eprintln!(
        "weight bearing: {right:.1} % on the right, sd {:.2} %",
        value(&wb, "share_sd_pct")
    );
    assert!(right > 40.0 && right < 60.0, "{right} % on the right");
    assert!(value(&wb, "share_sd_pct") < 5.0);

    // a cancelled one is not stored
    let (r, _) = client.request(json!({"cmd": "assess_start", "kind": "weight_bearing"}));
    assert_eq!(r["ok"], true, "{r}");
    let (r, _) = client.request(json!({"cmd": "assess_cancel"}));
    assert_eq!(r["ok"], true, "{r}");
    assert!(r["result"]["assessment"].is_null(), "{r}");

    let list = stored(&d.state_dir, 4);
    // the ids the daemon's `stored` messages gave are the store's rows
    let ids: Vec<i64> = list
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["id"].as_i64().unwrap())
        .collect();
    assert_eq!(*STORED_IDS.lock().unwrap(), ids);
    let spans: Vec<String> = list
        .as_array()
        .unwrap()
        .iter()
        .map(|a| format!("{}–{} s", a["t_from_s"], a["t_to_s"]))
        .collect();
    eprintln!("stored assessments from–to: {}", spans.join(", "));
    let kinds: Vec<&str> = list
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["kind"].as_str().unwrap())
        .collect();
    assert_eq!(
        kinds,
        [
            "quiet_standing",
            "mctsib",
            "limits_of_stability",
            "weight_bearing"
        ]
    );
    let first = &list[0];
    assert!(
        first["recording"].as_str().unwrap().contains("sim-1"),
        "{first}"
    );
    assert!(first["t_to_s"].as_f64().unwrap() > first["t_from_s"].as_f64().unwrap());
    assert_eq!(first["conditions"]["trials"][1]["key"], "ec_firm");
    assert_eq!(
        first["measures"]["values"]["romberg.firm.cop.mean_velocity_ML_AND_AP"]["unit"],
        "ratio"
    );

    // the dashboard's route lists the same
    let r = web_support::get(d.web, "/api/v1/subjects/sim-1/assessments", &[]);
    let body = r.json();
    assert_eq!(body["assessments"], list, "{}", r.text());

    // the trend of one measure over the assessments that have it
    let out = ok(&[
        "assessments",
        "sim-1",
        "--json",
        "--measure",
        "romberg.firm.cop.mean_velocity_ML_AND_AP",
        "--state-dir",
        d.state_dir.to_str().unwrap(),
    ]);
    let trend: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(trend["points"].as_array().unwrap().len(), 2, "{trend}");
    assert_eq!(trend["unit"], "ratio");

    // the report of the session shows the latest LoS polygon and the trends (the daemon
    // stopped first, so the recording is complete)
    signal(&d.child, "TERM");
    let deadline = Instant::now() + Duration::from_secs(10);
    while std::fs::metadata(&d.socket).is_ok() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    let from = first["t_from_s"].as_f64().unwrap();
    let html = dir.path().join("report.html");
    ok(&[
        "report",
        first["recording"].as_str().unwrap(),
        "--state-dir",
        d.state_dir.to_str().unwrap(),
        "--from",
        &from.to_string(),
        "--to",
        &(from + 20.0).to_string(),
        "-o",
        html.to_str().unwrap(),
    ]);
    let page = std::fs::read_to_string(&html).unwrap();
    let polygon = page
        .split("<polygon points=\"")
        .nth(1)
        .and_then(|p| p.split('"').next())
        .expect("a LoS polygon");
    assert_eq!(polygon.split(' ').count(), 8, "{polygon}");
    assert!(page.contains("id=\"los-polygon\""));
    for name in [
        "romberg.firm.cop.mean_velocity_ML_AND_AP",
        "los.area_mm2",
        "right_share_pct",
    ] {
        assert!(
            page.contains(&format!("id=\"trend-{name}\"")),
            "no trend of {name}"
        );
    }
    let out = sesc()
        .args(["assessments", "nobody", "--state-dir"])
        .arg(&d.state_dir)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("\"nobody\" is not in the store"));
}
