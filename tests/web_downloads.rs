//! The dashboard's downloads against the real daemon binary: a session's and an assessment's
//! ticks as CSV and C3D are `sesc export`'s bytes (the same writers), behind the same token or
//! single-use ticket as the rest, with a safe file name; what cannot be given says why.

mod server_support;
mod store_support;
mod web_support;

use std::net::SocketAddr;
use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use server_support::daemon::{daemon_command, ok, simulate, spawn_until_hello};
use sesc::store::{NewAssessment, Store};
use web_support::{free_port, get, wait_for_port};

const TOKEN: &str = "web-downloads-token-0123456789";

struct Daemon(Child);

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn bearer() -> String {
    format!("Bearer {TOKEN}")
}

fn api(addr: SocketAddr, path: &str) -> web_support::Response {
    get(addr, path, &[("Authorization", &bearer())])
}

/// A single-use ticket for `path`, from the token.
fn ticket(addr: SocketAddr, path: &str) -> String {
    let host = addr.to_string();
    let auth = bearer();
    let r = web_support::http(
        addr,
        "POST",
        "/api/v1/tickets",
        &[
            ("Host", host.as_str()),
            ("Authorization", auth.as_str()),
            ("Content-Type", "application/json"),
        ],
        json!({ "path": path }).to_string().as_bytes(),
    );
    assert_eq!(r.status, 200, "{}", r.text());
    r.json()["ticket"].as_str().unwrap().to_string()
}

/// `sesc export` of `recording` with `profile`; the file's bytes.
fn cli_export(dir: &Path, recording: &str, profile: &Path, format: &str) -> Vec<u8> {
    let out = dir.join(format!("cli.{format}"));
    ok(&[
        "export",
        recording,
        "--profile",
        profile.to_str().unwrap(),
        "--force",
        "--format",
        format,
        "-o",
        out.to_str().unwrap(),
    ]);
    std::fs::read(out).unwrap()
}

#[test]
fn a_session_and_an_assessment_download_as_the_cli_exports_them() {
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("state");
    std::fs::create_dir_all(&state).unwrap();
    // sim-1 has a stored SESC, so the CoM columns are filled (a made-up one: what is checked is
    // that the page's file is the command line's with the same profile)
    let mut profile = store_support::profile(1, sesc::body::ModelKind::Reduced, false);
    profile.subject.id = Some("sim-1".into());
    let profile_file = dir.path().join("profile.json");
    profile.write(&profile_file).unwrap();
    Store::open(&state.join("sescd.sqlite"))
        .unwrap()
        .add_identification("sim-1", &profile, None)
        .unwrap();

    let recording = simulate(dir.path(), "short.jsonl", 3, 1, 4);
    let addr: SocketAddr = format!("127.0.0.1:{}", free_port()).parse().unwrap();
    let socket = dir.path().join("sescd.sock");
    let config = dir.path().join("sescd.toml");
    std::fs::write(
        &config,
        format!(
            "[daemon]\nstate_dir = {state:?}\n[server]\nsocket = {socket:?}\n\
             [web]\nlisten = \"{addr}\"\ntoken = \"{TOKEN}\"\n\
             [source]\nkind = \"replay\"\nreplay_path = {recording:?}\nspeed = 0.0\n\
             [recording]\nsessions = true\n"
        ),
    )
    .unwrap();
    let mut c = daemon_command(&config, Some("warn"));
    c.stderr(Stdio::null());
    let mut d = Daemon(spawn_until_hello(c, &socket));
    wait_for_port(addr, &mut d.0);

    // the replayed session, ended and recorded
    let deadline = Instant::now() + Duration::from_secs(60);
    let session = loop {
        let list = api(addr, "/api/v1/sessions").json();
        let ended = list["sessions"].as_array().and_then(|l| {
            l.iter()
                .find(|s| s["recording"].is_string() && s["in_progress"] == false)
                .cloned()
        });
        if let Some(s) = ended {
            break s;
        }
        assert!(Instant::now() < deadline, "no ended session: {list}");
        std::thread::sleep(Duration::from_millis(100));
    };
    let id = session["id"].as_i64().unwrap();
    let recorded = session["recording"].as_str().unwrap().to_string();

    // the session's CSV and C3D are `sesc export`'s
    let csv = api(addr, &format!("/api/v1/sessions/{id}/ticks.csv"));
    assert_eq!(csv.status, 200, "{}", csv.text());
    assert_eq!(csv.header("content-type"), Some("text/csv; charset=utf-8"));
    assert_eq!(
        csv.header("content-disposition"),
        Some(format!("attachment; filename=\"sesc-session-{id}-sim-1.csv\"").as_str())
    );
    assert_eq!(csv.header("cache-control"), Some("no-store"));
    let cli_csv = cli_export(dir.path(), &recorded, &profile_file, "csv");
    assert_eq!(csv.text(), String::from_utf8(cli_csv).unwrap());
    let text = csv.text();
    let rows: Vec<&str> = text.lines().collect();
    assert!(rows.len() > 100, "{} rows", rows.len());
    assert!(rows[0].starts_with("t_s,com_x_m,"), "{}", rows[0]);
    // the CoM is there (the stored profile's), not empty columns
    assert!(
        rows[1..]
            .iter()
            .any(|r| !r.split(',').nth(1).unwrap().is_empty()),
        "no CoM in any row"
    );
    let c3d = api(addr, &format!("/api/v1/sessions/{id}/ticks.c3d"));
    assert_eq!(c3d.status, 200, "{}", c3d.text());
    assert_eq!(c3d.header("content-type"), Some("application/octet-stream"));
    assert_eq!(
        c3d.header("content-disposition"),
        Some(format!("attachment; filename=\"sesc-session-{id}-sim-1.c3d\"").as_str())
    );
    assert_eq!(
        c3d.body,
        cli_export(dir.path(), &recorded, &profile_file, "c3d")
    );

    // the same auth as the rest: no token, no file; a ticket opens it once
    let path = format!("/api/v1/sessions/{id}/ticks.csv");
    assert_eq!(get(addr, &path, &[]).status, 401);
    let t = ticket(addr, &path);
    let with_ticket = format!("{path}?ticket={t}");
    let r = get(addr, &with_ticket, &[]);
    assert_eq!(r.status, 200, "{}", r.text());
    assert_eq!(r.body, csv.body);
    assert_eq!(get(addr, &with_ticket, &[]).status, 401, "a spent ticket");
    // a ticket is for one path: the report's does not open the CSV
    let t = ticket(addr, &format!("/api/v1/sessions/{id}/report"));
    assert_eq!(get(addr, &format!("{path}?ticket={t}"), &[]).status, 401);

    // an assessment's: its recording over its own time range
    let assessment = Store::open(&state.join("sescd.sqlite"))
        .unwrap()
        .add_assessment(&NewAssessment {
            subject_id: "sim-1".into(),
            started_at: "2026-01-01T09:00:00Z".into(),
            ended_at: "2026-01-01T09:00:03Z".into(),
            kind: "quiet_standing".into(),
            conditions: json!({}),
            measures: json!({"values": {}, "errors": {}}),
            recording: Some(recorded.clone()),
            t_from_s: 5.0,
            t_to_s: 8.0,
        })
        .unwrap();
    let r = api(addr, &format!("/api/v1/assessments/{assessment}/ticks.csv"));
    assert_eq!(r.status, 200, "{}", r.text());
    assert_eq!(
        r.header("content-disposition"),
        Some(
            format!(
                "attachment; filename=\"sesc-assessment-{assessment}-quiet_standing-sim-1.csv\""
            )
            .as_str()
        )
    );
    let in_range: Vec<&str> = rows[1..]
        .iter()
        .filter(|row| {
            let t: f64 = row.split(',').next().unwrap().parse().unwrap();
            (5.0..=8.0).contains(&t)
        })
        .copied()
        .collect();
    assert_eq!(in_range.len(), 46, "3 s at 15 Hz, both ends");
    let text = r.text();
    let got: Vec<&str> = text.lines().collect();
    assert_eq!(got[0], rows[0]);
    assert_eq!(got[1..], in_range[..]);
    let r = api(addr, &format!("/api/v1/assessments/{assessment}/ticks.c3d"));
    assert_eq!(r.status, 200, "{}", r.text());
    // a C3D: its parameter section's block, then the format's key
    assert_eq!(r.body[..2], [2, 0x50], "not a C3D header");
    assert!(r.body.len() > 512, "{} bytes", r.body.len());

    // what cannot be given says why
    let r = api(addr, "/api/v1/sessions/99999/ticks.csv");
    assert_eq!(r.status, 404, "{}", r.text());
    assert_eq!(r.json()["error"]["message"], "no session 99999");
    let r = api(addr, "/api/v1/sessions/x1/ticks.c3d");
    assert_eq!(r.status, 400, "{}", r.text());
    assert!(r.json()["error"]["message"]
        .as_str()
        .unwrap()
        .starts_with("session id \"x1\": a positive integer"));
    let r = api(addr, "/api/v1/assessments/4242/ticks.csv");
    assert_eq!(r.status, 404, "{}", r.text());
    let gone = Store::open(&state.join("sescd.sqlite"))
        .unwrap()
        .add_assessment(&NewAssessment {
            recording: Some(dir.path().join("gone.jsonl").display().to_string()),
            ..NewAssessment {
                subject_id: "sim-1".into(),
                started_at: "2026-01-01T09:00:00Z".into(),
                ended_at: "2026-01-01T09:00:03Z".into(),
                kind: "weight_bearing".into(),
                conditions: json!({}),
                measures: json!({}),
                recording: None,
                t_from_s: 1.0,
                t_to_s: 2.0,
            }
        })
        .unwrap();
    let r = api(addr, &format!("/api/v1/assessments/{gone}/ticks.csv"));
    assert_eq!(r.status, 404, "{}", r.text());
    let why: Value = r.json()["error"]["message"].clone();
    assert!(
        why.as_str().unwrap().contains("gone.jsonl")
            && why.as_str().unwrap().contains("no longer exists"),
        "{why}"
    );
}
