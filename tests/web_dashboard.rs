//! The dashboard (src/web/) against the real daemon binary: its HTTP and WebSocket checks with
//! plain clients (tests/web_support), and the page itself in headless Chromium driven over
//! WebDriver (chromedriver), on the simulated subject.

mod server_support;
mod web_support;

use std::net::SocketAddr;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use server_support::daemon::{daemon_command, run, signal, simulate, spawn_until_hello, Client};
use web_support::{
    chromium_or_skip, free_port, get, one_browser_at_a_time, screenshot_dir, wait_for_port,
    websocket, Browser,
};

const TOKEN: &str = "web-test-token-0123456789";

/// The real daemon with a `[web]` section, on the simulated subject or a replay.
struct WebDaemon {
    child: Child,
    socket: PathBuf,
    addr: SocketAddr,
    config: PathBuf,
}

impl WebDaemon {
    /// `source` and `web` are TOML lines for those sections; the dashboard listens on a free
    /// loopback port.
    fn start(dir: &Path, source: &str, web: &str) -> WebDaemon {
        let port = free_port();
        let addr: SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
        let socket = dir.join("sescd.sock");
        let config = dir.join("sescd.toml");
        std::fs::write(
            &config,
            format!(
                "[daemon]\nstate_dir = {:?}\n[server]\nsocket = {:?}\n\
                 [web]\nlisten = \"{addr}\"\n{web}\n[source]\n{source}\n",
                dir.join("state"),
                socket,
            ),
        )
        .unwrap();
        let mut d = WebDaemon {
            child: Self::spawn(&config, &socket),
            socket,
            addr,
            config,
        };
        wait_for_port(d.addr, &mut d.child);
        d
    }

    fn spawn(config: &Path, socket: &Path) -> Child {
        let mut c = daemon_command(config, Some("warn"));
        c.stderr(Stdio::null());
        spawn_until_hello(c, socket)
    }

    /// SIGTERM (the daemon stops and exits 0 with WebSockets open), and start
    /// again on the same configuration and port.
    fn restart(&mut self, while_stopped: impl FnOnce()) {
        let asked = Instant::now();
        signal(&self.child, "TERM");
        let status = self.child.wait().unwrap();
        let took = asked.elapsed();
        assert!(status.success(), "SIGTERM: {status}");
        // the unit's TimeoutStopSec; tests/daemon.rs bounds the stop itself at 2 s
        assert!(took < Duration::from_secs(5), "SIGTERM took {took:?}");
        while_stopped();
        self.child = Self::spawn(&self.config, &self.socket);
        wait_for_port(self.addr, &mut self.child);
    }

    fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }
}

impl Drop for WebDaemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn bearer() -> String {
    format!("Bearer {TOKEN}")
}

/// A simulated session at `speed`, starting after `delay_s`.
fn simulated(speed: f64, delay_s: f64) -> String {
    format!(
        "kind = \"simulated\"\nsubject_seed = 1\nseed = 1\nsessions = 1\nspeed = {speed}\n\
         start_delay_s = {delay_s}"
    )
}

#[test]
fn the_api_checks_host_origin_and_token() {
    let dir = tempfile::tempdir().unwrap();
    let d = WebDaemon::start(
        dir.path(),
        &simulated(1.0, 60.0),
        &format!("token = \"{TOKEN}\""),
    );
    let auth = bearer();
    let authed = [("Authorization", auth.as_str())];

    // the page itself holds no data and loads without the token
    let page = get(d.addr, "/", &[]);
    assert_eq!(page.status, 200);
    assert!(
        page.text().contains("<canvas id=\"board\""),
        "{}",
        page.text()
    );
    assert!(page
        .header("content-security-policy")
        .is_some_and(|c| c.contains("default-src 'self'")));
    let js = get(d.addr, "/app.js", &[]);
    assert_eq!(js.status, 200);
    assert!(js
        .header("content-type")
        .unwrap()
        .starts_with("text/javascript"));

    // the API needs the token, as a header or a query parameter
    let r = get(d.addr, "/api/v1/status", &[]);
    assert_eq!(r.status, 401, "{}", r.text());
    assert_eq!(r.json()["error"]["code"], "unauthorized");
    let r = get(
        d.addr,
        "/api/v1/status",
        &[("Authorization", "Bearer not-the-token-at-all")],
    );
    assert_eq!(r.status, 401);
    let r = get(d.addr, &format!("/api/v1/status?token={TOKEN}"), &[]);
    assert_eq!(r.status, 200, "{}", r.text());

    // the same status object as the socket's (sesc ctl status prints the reply's result)
    let web_status = get(d.addr, "/api/v1/status", &authed).json();
    let mut socket = Client::connect(&d.socket);
    let (reply, _) = socket.request(json!({"cmd": "status"}));
    let socket_status = &reply["result"];
    let keys = |v: &Value| {
        let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
        k.sort();
        k
    };
    assert_eq!(keys(&web_status), keys(socket_status));
    assert_eq!(web_status["state"], socket_status["state"]);
    assert_eq!(web_status["sources"], socket_status["sources"]);
    assert_eq!(
        get(d.addr, "/api/v1/status", &authed).header("cache-control"),
        Some("no-store")
    );

    // a rebound name is refused, an IP address or localhost is not
    let r = get(d.addr, "/", &[]);
    assert_eq!(r.status, 200);
    let host = format!("evil.example:{}", d.addr.port());
    let r = web_support::http(
        d.addr,
        "GET",
        "/api/v1/status",
        &[("Host", &host), ("Authorization", &auth)],
        b"",
    );
    assert_eq!(r.status, 403, "{}", r.text());
    assert!(r.text().contains("evil.example"), "{}", r.text());
    let r = web_support::http(d.addr, "GET", "/", &[("Host", &host)], b"");
    assert_eq!(r.status, 403);
    let localhost = format!("localhost:{}", d.addr.port());
    let r = web_support::http(
        d.addr,
        "GET",
        "/api/v1/status",
        &[("Host", &localhost), ("Authorization", &auth)],
        b"",
    );
    assert_eq!(r.status, 200);
    let r = web_support::http(d.addr, "GET", "/", &[], b"");
    assert_eq!(r.status, 403, "no Host at all");

    // the WebSocket: a cross-site Origin is refused, so is a missing token
    let stream = format!("/api/v1/stream?token={TOKEN}");
    let refused = websocket(d.addr, &stream, &[("Origin", "http://evil.example")])
        .err()
        .expect("refused");
    assert_eq!(refused.status, 403);
    assert!(String::from_utf8_lossy(&refused.body).contains("cross-site"));
    let own_origin = format!("http://{}", d.addr);
    let refused = websocket(d.addr, "/api/v1/stream", &[("Origin", &own_origin)])
        .err()
        .expect("refused");
    assert_eq!(refused.status, 401);

    // the page opens the WebSocket with a single-use ticket, asked for with the token in the
    // header, so that the token is in no address: a ticket opens its one path once, read-only
    let ticket_for = |path: &str, headers: &[(&str, &str)]| {
        let mut h = vec![("Host", d.addr.to_string())];
        h.extend(headers.iter().map(|(k, v)| (*k, v.to_string())));
        let h: Vec<(&str, &str)> = h.iter().map(|(k, v)| (*k, v.as_str())).collect();
        let body = json!({ "path": path }).to_string();
        web_support::http(d.addr, "POST", "/api/v1/tickets", &h, body.as_bytes())
    };
    assert_eq!(ticket_for("/api/v1/stream", &[]).status, 401);
    let refused = ticket_for("/api/v1/subjects", &authed);
    assert_eq!(refused.status, 400, "{}", refused.text());
    assert!(
        refused.text().contains("/api/v1/subjects"),
        "{}",
        refused.text()
    );
    let issued = ticket_for("/api/v1/stream", &authed);
    assert_eq!(issued.status, 200, "{}", issued.text());
    let ticket = issued.json()["ticket"].as_str().unwrap().to_string();
    assert_eq!(issued.json()["expires_in_s"], 60);
    let on_status = get(d.addr, &format!("/api/v1/status?ticket={ticket}"), &[]);
    assert_eq!(on_status.status, 401, "a stream's ticket opened the status");
    let issued = ticket_for("/api/v1/stream", &authed);
    let ticket = issued.json()["ticket"].as_str().unwrap().to_string();
    let by_ticket = format!("/api/v1/stream?ticket={ticket}");
    let mut ticketed = websocket(d.addr, &by_ticket, &[("Origin", &own_origin)]).expect("open");
    assert_eq!(ticketed.recv().unwrap()["type"], "hello");
    let (r, _) = ticketed.request(1, json!({"cmd": "start_calibration"}));
    assert_eq!(
        r["error"]["code"], "forbidden",
        "a ticket is read-only: {r}"
    );
    let (r, _) = ticketed.request(2, json!({"cmd": "auth", "token": TOKEN}));
    assert_eq!(r["result"]["role"], "control");
    drop(ticketed);
    let spent = websocket(d.addr, &by_ticket, &[("Origin", &own_origin)])
        .err()
        .expect("a spent ticket is refused");
    assert_eq!(spent.status, 401);
    assert!(String::from_utf8_lossy(&spent.body).contains("spent or expired"));

    // with the token from its own origin: the socket's protocol, and control
    let mut ws = websocket(d.addr, &stream, &[("Origin", &own_origin)]).expect("open");
    let hello = ws.recv().unwrap();
    assert_eq!(hello["type"], "hello");
    assert_eq!(hello["protocol"], "sesc");
    assert_eq!(hello["version"], 1);
    assert_eq!(hello["streams"], socket.hello["streams"]);
    let (r, _) = ws.request(1, json!({"cmd": "subscribe", "streams": ["state", "com"]}));
    assert_eq!(
        r,
        json!({"type": "reply", "id": 1, "ok": true, "result": {"streams": ["com", "state"]}})
    );
    let (r, _) = ws.request(2, json!({"cmd": "no_such_thing"}));
    assert_eq!(r["error"]["code"], "unknown_command");
    let (r, _) = ws.request(3, json!({"cmd": "auth", "token": TOKEN}));
    assert_eq!(r["result"]["role"], "control");
    // a control command reaches the pipeline (which says nobody is on the board yet)
    let (r, _) = ws.request(4, json!({"cmd": "start_calibration"}));
    assert_eq!(r["error"]["code"], "wrong_state", "{r}");
    // one WebSocket message is one request, even with a newline inside
    ws.send_text("{\"id\":5,\n\"cmd\":\"status\"}");
    let r = loop {
        let m = ws.recv().unwrap();
        if m["type"] == "reply" {
            break m;
        }
    };
    assert_eq!(r["id"], 5);
    assert_eq!(r["ok"], true, "{r}");

    // the store's reads
    let subjects = get(d.addr, "/api/v1/subjects", &authed);
    assert_eq!(subjects.status, 200, "{}", subjects.text());
    assert!(subjects.json()["subjects"].is_array());
    let sessions = get(d.addr, "/api/v1/sessions?subject=sim-1", &authed);
    assert_eq!(sessions.status, 200, "{}", sessions.text());
    assert!(sessions.json()["sessions"].is_array());
    let profile = get(d.addr, "/api/v1/subjects/sim-1/profile", &authed);
    assert_eq!(profile.status, 200);
    assert_eq!(profile.json()["profile"], Value::Null);
    assert_eq!(get(d.addr, "/api/v1/subjects", &[]).status, 401);
    assert_eq!(get(d.addr, "/nothing", &[]).status, 404);
}

#[test]
fn without_a_token_the_dashboard_is_read_only() {
    let dir = tempfile::tempdir().unwrap();
    let d = WebDaemon::start(dir.path(), &simulated(1.0, 60.0), "");
    let r = get(d.addr, "/api/v1/status", &[]);
    assert_eq!(r.status, 200, "{}", r.text());
    let mut ws = websocket(d.addr, "/api/v1/stream", &[]).expect("open");
    assert_eq!(ws.recv().unwrap()["type"], "hello");
    let (r, _) = ws.request(1, json!({"cmd": "select_subject", "subject": "p017"}));
    assert_eq!(r["ok"], false);
    assert_eq!(r["error"]["code"], "forbidden", "{r}");
    let (r, _) = ws.request(2, json!({"cmd": "auth", "token": "anything-anything"}));
    assert_eq!(r["error"]["code"], "forbidden");
    let (r, _) = ws.request(3, json!({"cmd": "status"}));
    assert_eq!(r["ok"], true);
}

#[test]
fn a_non_loopback_address_without_a_token_stops_the_start() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("sescd.toml");
    std::fs::write(
        &config,
        format!(
            "[daemon]\nstate_dir = {:?}\n[server]\nsocket = {:?}\n[web]\nlisten = \"0.0.0.0:{}\"\n",
            dir.path().join("state"),
            dir.path().join("sescd.sock"),
            free_port()
        ),
    )
    .unwrap();
    let out = run(&["daemon", "--config", config.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("sescd.toml") && err.contains("web.token") && err.contains("not a loopback"),
        "{err}"
    );
    assert!(!dir.path().join("state").exists(), "nothing was touched");

    // a token file readable by everyone is refused too
    let token = dir.path().join("web.token");
    std::fs::write(&token, format!("{TOKEN}\n")).unwrap();
    std::fs::set_permissions(&token, std::fs::Permissions::from_mode(0o644)).unwrap();
    let text = std::fs::read_to_string(&config).unwrap();
    std::fs::write(&config, format!("{text}token_file = {token:?}\n")).unwrap();
    let out = run(&["daemon", "--config", config.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("web.token_file") && err.contains("every user"),
        "{err}"
    );
}

#[test]
fn the_page_follows_a_calibration_in_a_real_browser() {
    if !chromium_or_skip("the_page_follows_a_calibration_in_a_real_browser") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // a simulated subject who holds 70 postures (the stop rule is tried from 12 on), played at
    // 6 times real time once the page is open: long enough that on a loaded machine the
    // subject is still on the board at the last check (with 40 the replay ran out first)
    let _one_browser = one_browser_at_a_time();
    let recording = simulate(dir.path(), "calibration.jsonl", 1, 1, 70);
    // 12 s before the replay starts: the page is open and shows "Idle" first even when the
    // browser takes seconds to start on a loaded machine (5 s was not always enough)
    let source = format!(
        "kind = \"replay\"\nreplay_path = {recording:?}\nspeed = 6.0\nstart_delay_s = 12.0"
    );
    let mut d = WebDaemon::start(dir.path(), &source, &format!("token = \"{TOKEN}\""));
    // a page that stops reading (a slow tablet): subscribed to everything, read later
    let stream_path = format!("/api/v1/stream?token={TOKEN}");
    let mut slow = websocket(d.addr, &stream_path, &[]).expect("open");
    slow.shrink_receive_buffer();
    assert_eq!(slow.recv().unwrap()["type"], "hello");
    slow.send(&json!({"id": 1, "cmd": "subscribe", "streams": ["com", "cop", "raw", "state"]}));
    let browser = Browser::start();
    browser.goto(&d.url(&format!("/#token={TOKEN}")));
    browser.wait_until(
        "the page to connect",
        Duration::from_secs(20),
        "return window.sescDashboard && window.sescDashboard.connected && window.sescDashboard.role === 'control';",
    );
    // the token left the address bar
    assert_eq!(browser.eval("return location.hash;"), json!(""));
    assert_eq!(browser.text("#state"), "Idle");
    // every word the banner says about what is missing, with the state it said it in
    browser.eval(
        "window.presenceLog = []; \
         new MutationObserver(() => window.presenceLog.push([window.sescDashboard.state, \
           document.getElementById('presence').textContent])) \
           .observe(document.getElementById('presence'), {childList: true, characterData: true, subtree: true}); \
         return true;",
    );

    // the simulated subject steps on and calibrates; the banner follows
    let mut socket = Client::connect(&d.socket);
    socket.subscribe(&["com", "state"]);
    browser.wait_until(
        "the banner to say calibrating",
        Duration::from_secs(90),
        "return document.getElementById('state').textContent === 'Calibrating';",
    );
    assert_eq!(
        browser.eval("return document.getElementById('banner').dataset.state;"),
        json!("calibrating")
    );
    browser.click("nav button[data-view='calibration']");
    browser.wait_until(
        "an accepted posture on the page",
        Duration::from_secs(60),
        "return Number(document.getElementById('postures-accepted').textContent) >= 2;",
    );
    // with the stop rule the count shown is its floor, not the 40 postures of the old gate
    assert_eq!(browser.text("#postures-target"), "at least 12");
    // each accepted posture a thumbnail from the pose the message carries
    browser.wait_until(
        "the postures' thumbnails",
        Duration::from_secs(10),
        "return document.querySelectorAll('#posture-list canvas.thumbnail').length >= 2;",
    );
    let pose = browser.eval("return window.sescDashboard.postures[0].pose;");
    let up = pose["torso_axes"][2][2].as_f64().expect("the trunk's axis");
    assert!(up > 0.8, "a standing subject's trunk points up: {pose}");
    browser.screenshot(&screenshot_dir().join("calibration.png"));

    browser.click("nav button[data-view='live']");
    browser.wait_until(
        "the banner to say tracking",
        Duration::from_secs(120),
        "return document.getElementById('state').textContent === 'Tracking';",
    );
    assert!(
        browser.text("#model").contains("this subject's own SESC"),
        "{}",
        browser.text("#model")
    );

    browser.wait_until(
        "the support polygon while tracking",
        Duration::from_secs(10),
        "return Array.isArray(window.sescDashboard.supportPolygon);",
    );
    // the camera was there all along: in tracking the banner never said "no camera"
    let log = browser.eval("return window.presenceLog;");
    assert!(
        !log.as_array()
            .unwrap()
            .iter()
            .any(|e| e[0] == "tracking" && e[1] == "no camera"),
        "{log}"
    );
    // the page's own words in the cases a run does not reach on cue: tracking begun, no CoM
    // since (the skeleton after the board), then the CoM gone stale, then the camera's status
    // saying it is disconnected
    let words = browser.eval(
        "const w = window.sescPage.presenceWords; \
         const p = {connected: true, sources: [], state: 'tracking', copFresh: true, loadKg: 70, \
           copXY: [0, 0], comFresh: false, comSinceState: false}; \
         return [w(p), w({...p, comSinceState: true}), w({...p, state: 'calibrating'}), \
           w({...p, sources: [{source: 'kinect', connected: false}]}), w({...p, comFresh: true})];",
    );
    assert_eq!(
        words,
        json!([
            "waiting for the first skeleton",
            "no camera",
            "no camera",
            "no camera",
            ""
        ])
    );
    browser.screenshot(&screenshot_dir().join("live-tracking.png"));

    // identified: the calibration view shows the stored profile's quality report (the default
    // map-robust fit: the 7 body parameters and the board's offset ox, oy in the table, the 12
    // trunk-orientation terms in one line below it)
    browser.click("nav button[data-view='calibration']");
    browser.wait_until(
        "the quality report",
        // fetched from the store once identified; 10 s was not enough beside a full test run,
        // and 30 s timed out once beside other engineers' builds: patience, not a bound
        Duration::from_secs(90),
        "return !document.getElementById('report').hidden && \
         document.querySelectorAll('#report-parameters tbody tr').length === 9;",
    );
    let trunk = browser.text("#report-trunk-terms");
    assert!(trunk.starts_with("12 trunk-orientation terms"), "{trunk}");
    let verdict = browser.text("#report-verdict");
    assert!(verdict.contains("passed"), "{verdict}");
    let cond: f64 = browser.text("#report-cond").parse().expect("cond(D)");
    assert!(cond > 1.0, "cond(D) {cond}");
    // the prediction and its range, from the stored profile's quality report
    let predicted: f64 = browser
        .text("#report-predicted")
        .parse()
        .expect("the predicted rmse");
    let range = browser.text("#report-predicted-range");
    let bounds: Vec<f64> = range
        .rsplit(':')
        .next()
        .unwrap_or_default()
        .trim()
        .trim_end_matches(" mm)")
        .split('–')
        .filter_map(|v| v.trim().parse().ok())
        .collect();
    assert!(
        bounds.len() == 2 && bounds[0] < predicted && predicted < bounds[1],
        "{predicted} {range}"
    );
    browser.screenshot(&screenshot_dir().join("calibration-report.png"));

    // the Body view: the skeleton front and side, every limb coloured by the stored report
    browser.click("nav button[data-view='body']");
    browser.wait_until(
        "the stick figures",
        Duration::from_secs(10),
        "const c = window.sescDashboard.bodyColours; return !!c && Object.keys(c).length >= 12;",
    );
    let colours = browser.eval("return Object.values(window.sescDashboard.bodyColours);");
    let colours: Vec<String> = serde_json::from_value(colours).unwrap();
    assert!(
        colours.iter().all(|c| c == "green" || c == "amber")
            && colours.iter().any(|c| c == "green"),
        "identified: {colours:?}"
    );
    browser.screenshot(&screenshot_dir().join("body.png"));
    browser.click("nav button[data-view='calibration']");

    // a click on restart calibrates again: the command went through the WebSocket, the count
    // starts from zero and rises with the subject's next postures
    browser.click("#restart-calibration");
    browser.wait_until(
        "the restart's reply",
        Duration::from_secs(10),
        "return document.getElementById('command-result').textContent.startsWith('restart_calibration: ');",
    );
    let result = browser.text("#command-result");
    assert!(
        !result.contains("error") && !result.contains("forbidden"),
        "{result}"
    );
    browser.wait_until(
        "the banner to say calibrating again",
        Duration::from_secs(10),
        "return document.getElementById('state').textContent === 'Calibrating';",
    );
    let after: u64 = browser.text("#postures-accepted").parse().unwrap();
    assert!(after <= 1, "restart: {after} postures");
    browser.wait_until(
        "postures counted again after the restart",
        Duration::from_secs(60),
        &format!(
            "return Number(document.getElementById('postures-accepted').textContent) > {after};"
        ),
    );

    // the CoM dot moves
    browser.click("nav button[data-view='live']");
    let px = |b: &Browser| b.eval("return window.sescDashboard.comPx;");
    let first = px(&browser);
    assert!(first.is_array(), "no CoM dot drawn: {first}");
    let deadline = Instant::now() + Duration::from_secs(10);
    while px(&browser) == first {
        assert!(
            Instant::now() < deadline,
            "the CoM dot did not move from {first}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    // the numbers shown are the socket's: the page's CoM at its t equals the socket's message
    // at that t (rounded as shown)
    let mut coms: Vec<Value> = Vec::new();
    let mut checked = 0;
    let deadline = Instant::now() + Duration::from_secs(15);
    while checked < 3 {
        assert!(
            Instant::now() < deadline,
            "the page's numbers never matched the socket's"
        );
        let shown = browser.eval(
            "return ['com-t','com-x','com-y'].map(id => document.getElementById(id).textContent);",
        );
        let shown: Vec<String> = serde_json::from_value(shown).unwrap();
        let Ok(t) = shown[0].parse::<f64>() else {
            continue;
        };
        // read the socket until it has passed that t
        while coms.last().is_none_or(|c| c["t"].as_f64().unwrap() < t) {
            let m = socket.recv().expect("the socket closed");
            if m["type"] == "com" {
                coms.push(m);
            }
        }
        if let Some(c) = coms
            .iter()
            .find(|c| format!("{:.3}", c["t"].as_f64().unwrap()) == shown[0])
        {
            let xy = &c["com_board_mm"];
            assert_eq!(
                shown[1],
                format!("{:.1}", xy[0].as_f64().unwrap()),
                "x at t {t}"
            );
            assert_eq!(
                shown[2],
                format!("{:.1}", xy[1].as_f64().unwrap()),
                "y at t {t}"
            );
            checked += 1;
        }
        std::thread::sleep(Duration::from_millis(150));
    }
    let distance: f64 = browser.text("#distance").parse().unwrap_or_else(|_| {
        panic!(
            "no CoM–CoP distance: {}",
            browser.eval(
                "const d = window.sescDashboard; return [document.getElementById('state').textContent, \
                 document.getElementById('presence').textContent, d.lastCop, d.lastCom && d.lastCom.t, \
                 performance.now() - d.comReceivedAt, performance.now() - d.copReceivedAt, d.sources];"
            )
        )
    });
    assert!((0.0..200.0).contains(&distance), "{distance} mm");
    let load: f64 = browser.text("#load").parse().expect("a load");
    assert!(load > 20.0, "{load} kg");
    // the feet from the skeleton's foot joints (through the camera pose of status) and the
    // support polygon around them: a standing subject's CoP lies inside it
    browser.wait_until(
        "the support polygon",
        Duration::from_secs(10),
        "return Array.isArray(window.sescDashboard.supportPolygon);",
    );
    let inside = browser.eval(
        "const d = window.sescDashboard, h = d.supportPolygon, p = d.lastCop.cop_board_mm;
         let inside = true;
         for (let i = 0; i < h.length; i++) {
           const a = h[i], b = h[(i + 1) % h.length];
           if ((b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) < 0) inside = false;
         }
         return [inside, h, p];",
    );
    assert_eq!(
        inside[0],
        json!(true),
        "CoP outside the support polygon: {inside}"
    );
    browser.screenshot(&screenshot_dir().join("live.png"));

    // the slow page was never waited for (the browser got every tick meanwhile: the numbers
    // above), it is still connected, and it is told what it lost
    let mut dropped = 0;
    for _ in 0..20_000 {
        let m = slow.recv().expect("the slow page was disconnected");
        if m["type"] == "dropped" {
            dropped += m["count"].as_u64().unwrap();
            break;
        }
    }
    assert!(
        dropped > 0,
        "no dropped notice for the page that did not read"
    );

    browser.assert_no_console_errors(|_| false);

    // the daemon restarts: the page says so and reconnects by itself
    drop(socket);
    restart_and_reconnect(
        &mut d,
        &browser,
        "document.getElementById('connection').textContent.startsWith('connected')",
    );
}

/// Restarts the daemon under the open page: the page says "Reconnecting…" while it is down,
/// then is connected again with `and_then` (a JavaScript condition) true.
fn restart_and_reconnect(d: &mut WebDaemon, browser: &web_support::Browser, and_then: &str) {
    d.restart(|| {
        browser.wait_until(
            "the page to say it reconnects",
            Duration::from_secs(10),
            "return !window.sescDashboard.connected && \
             document.getElementById('state').textContent === 'Reconnecting…';",
        );
    });
    browser.wait_until(
        "the page to reconnect",
        Duration::from_secs(20),
        &format!("return window.sescDashboard.connected && {and_then};"),
    );
}

/// `path` through the API with the token (and a JSON body when given).
fn api(addr: SocketAddr, method: &str, path: &str, body: Option<&Value>) -> web_support::Response {
    let host = addr.to_string();
    let auth = bearer();
    let mut headers = vec![("Host", host.as_str()), ("Authorization", auth.as_str())];
    let text = body.map(|b| b.to_string()).unwrap_or_default();
    if body.is_some() {
        headers.push(("Content-Type", "application/json"));
    }
    web_support::http(addr, method, path, &headers, text.as_bytes())
}

#[test]
fn the_subjects_and_history_views_in_a_real_browser() {
    if !chromium_or_skip("the_subjects_and_history_views_in_a_real_browser") {
        return;
    }
    let _one_browser = one_browser_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    // a short session of sim-1 replayed as fast as possible, recorded by the daemon
    let recording = simulate(dir.path(), "short.jsonl", 3, 1, 6);
    let source = format!(
        "kind = \"replay\"\nreplay_path = {recording:?}\nspeed = 0.0\n[recording]\nsessions = true"
    );
    let mut d = WebDaemon::start(dir.path(), &source, &format!("token = \"{TOKEN}\""));

    // the REST routes refuse what they must, naming the field or the reason
    let r = api(
        d.addr,
        "POST",
        "/api/v1/subjects",
        Some(&json!({"subject": "p900", "height_m": 18.0})),
    );
    assert_eq!(r.status, 400, "{}", r.text());
    assert_eq!(
        r.json()["error"]["message"],
        "create_subject: field \"height_m\" is 18 m, outside 0.5–2.5 m"
    );
    let host = d.addr.to_string();
    let r = web_support::http(
        d.addr,
        "POST",
        "/api/v1/subjects",
        &[
            ("Host", host.as_str()),
            ("Content-Type", "application/json"),
        ],
        br#"{"subject":"p901"}"#,
    );
    assert_eq!(r.status, 401, "a change without the token: {}", r.text());
    let r = api(d.addr, "DELETE", "/api/v1/subjects/nobody", None);
    assert_eq!(r.status, 400, "{}", r.text());
    assert!(
        r.json()["error"]["message"]
            .as_str()
            .unwrap()
            .ends_with("no subject \"nobody\""),
        "{}",
        r.text()
    );

    let browser = Browser::start();
    browser.goto(&d.url(&format!("/#token={TOKEN}")));
    browser.wait_until(
        "the page to connect",
        Duration::from_secs(20),
        "return window.sescDashboard.connected && window.sescDashboard.role === 'control';",
    );

    // a subject created in the page
    browser.click("nav button[data-view='subjects']");
    browser.eval(
        "document.getElementById('new-subject-id').value = 'p900';
         document.getElementById('new-subject-height').value = '1.81';
         document.getElementById('new-subject-mass').value = '76.5';
         document.getElementById('new-subject-sex').value = 'm';
         return null;",
    );
    browser.click("#create-subject");
    browser.wait_until(
        "the new subject in the list",
        Duration::from_secs(10),
        "return !!document.querySelector('#subject-list tr[data-subject=\"p900\"]');",
    );
    assert_eq!(browser.text("#subject-result"), "p900 created");
    // the same id again: refused, and the page says why
    browser.eval("document.getElementById('new-subject-id').value = 'p900'; return null;");
    browser.click("#create-subject");
    browser.wait_until(
        "the refusal of a second p900",
        Duration::from_secs(10),
        "return document.getElementById('subject-result').textContent.includes('exists already');",
    );

    // the history: the replayed session, ended, opens its plot from its recording
    browser.click("nav button[data-view='history']");
    browser.wait_until(
        "the ended session with its recording",
        Duration::from_secs(60),
        "const b = document.querySelector('#session-list button.open-session');
         if (b) return true;
         document.getElementById('history-subject').dispatchEvent(new Event('change'));
         return false;",
    );
    let session: i64 = browser
        .eval("return Number(document.querySelector('#session-list button.open-session').closest('tr').dataset.session);")
        .as_i64()
        .unwrap();
    browser.click("#session-list button.open-session");
    browser.wait_until(
        "the session's series drawn",
        Duration::from_secs(30),
        "return !!window.sescDashboard.sessionSeries && window.sescDashboard.sessionPointsDrawn > 0;",
    );
    let series = browser.eval("return window.sescDashboard.sessionSeries;");
    assert_eq!(series["session"], json!(session));
    assert_eq!(series["subject"], "sim-1");
    let ticks = series["ticks"].as_u64().unwrap();
    let points = series["t_s"].as_array().unwrap().len() as u64;
    assert!(ticks > 100, "{ticks} ticks");
    assert!(points <= 1200 && points > 0, "{points} points");
    // the CoP of a person standing on the board is under them
    let cop = series["cop_board_mm"].as_array().unwrap();
    let loaded = cop.iter().filter(|p| p.is_array()).count();
    assert!(
        loaded * 2 > cop.len(),
        "{loaded} of {} with a CoP",
        cop.len()
    );
    // the session's ticks download through real links (a middle-click or "save link as" works
    // too): a ticket in the address, never the token, renewed once the link is used
    browser.wait_until(
        "the download links",
        Duration::from_secs(20),
        "return document.getElementById('session-csv').dataset.ready === 'true' && \
         document.getElementById('session-c3d').dataset.ready === 'true';",
    );
    let link = |id: &str| {
        browser
            .eval(&format!(
                "return document.getElementById('{id}').getAttribute('href');"
            ))
            .as_str()
            .unwrap()
            .to_string()
    };
    let first = link("session-csv");
    assert!(
        first.starts_with(&format!("/api/v1/sessions/{session}/ticks.csv?ticket=")),
        "{first}"
    );
    assert!(!first.contains(TOKEN), "{first}");
    assert_eq!(
        browser.eval("return document.getElementById('session-csv').hasAttribute('download');"),
        json!(true)
    );
    browser.click("#session-csv");
    browser.wait_until(
        "a fresh ticket after the download",
        Duration::from_secs(10),
        &format!(
            "return document.getElementById('session-csv').getAttribute('href') !== {first:?};"
        ),
    );
    let by_link = get(d.addr, &link("session-csv"), &[]);
    assert_eq!(by_link.status, 200, "{}", by_link.text());
    let by_token = api(
        d.addr,
        "GET",
        &format!("/api/v1/sessions/{session}/ticks.csv"),
        None,
    );
    assert_eq!(by_link.body, by_token.body);
    assert!(by_link.text().starts_with("t_s,com_x_m,"));
    let c3d = get(d.addr, &link("session-c3d"), &[]);
    assert_eq!(c3d.status, 200, "{}", c3d.text());
    assert_eq!(c3d.body[..2], [2, 0x50], "not a C3D");
    // the new-tab report is a link of its own
    assert!(link("session-report-newtab")
        .starts_with(&format!("/api/v1/sessions/{session}/report?ticket=")));
    // the report is `sesc report SESSION_ID`'s, and the page frames it
    let report = api(
        d.addr,
        "GET",
        &format!("/api/v1/sessions/{session}/report"),
        None,
    );
    assert_eq!(report.status, 200, "{}", report.text());
    assert!(report
        .text()
        .contains(&format!("<p id=\"session\">Session {session} of the store")));
    assert!(report
        .header("content-security-policy")
        .unwrap()
        .contains("frame-ancestors 'self'"));
    browser.wait_until(
        "the session's report in the frame",
        Duration::from_secs(60),
        "return document.getElementById('session-report').dataset.loaded === 'true';",
    );
    let src = browser.eval("return document.getElementById('session-report').getAttribute('src');");
    let src = src.as_str().unwrap();
    assert!(
        src.starts_with(&format!("/api/v1/sessions/{session}/report?ticket=")),
        "{src}"
    );
    assert!(!src.contains(TOKEN), "{src}");
    // the frame's ticket is spent: the address the developer tools show opens nothing
    let again = web_support::get(d.addr, src, &[]);
    assert_eq!(again.status, 401, "a spent ticket opened the report again");
    browser.assert_report_opens_in_a_new_tab(
        "#session-report-newtab",
        TOKEN,
        &format!("Session {session} of the store"),
    );
    browser.assert_no_address_holds(TOKEN);
    browser.screenshot(&screenshot_dir().join("history.png"));
    let r = api(d.addr, "GET", "/api/v1/sessions/99999/series", None);
    assert_eq!(r.status, 404, "{}", r.text());

    // the daemon restarts: the page reconnects by itself, and p900 is still there
    restart_and_reconnect(&mut d, &browser, "window.sescDashboard.role === 'control'");
    browser.click("nav button[data-view='subjects']");
    browser.wait_until(
        "p900 after the restart",
        Duration::from_secs(10),
        "return !!document.querySelector('#subject-list tr[data-subject=\"p900\"]');",
    );
    let row = browser.text("#subject-list tr[data-subject=\"p900\"]");
    assert!(row.contains("1.81") && row.contains("76.5"), "{row}");

    // select it: the banner names it; deleting the selected subject is refused
    browser.click("#subject-list tr[data-subject=\"p900\"] button.select-subject");
    browser.wait_until(
        "p900 selected",
        Duration::from_secs(10),
        "return document.getElementById('subject').textContent === 'p900';",
    );
    browser.click("#subject-list tr[data-subject=\"p900\"] button.delete-subject");
    assert_eq!(
        browser.eval("return document.getElementById('delete-confirm').hidden;"),
        json!(false),
        "delete asks first"
    );
    browser.screenshot(&screenshot_dir().join("subjects.png"));
    browser.click("#delete-yes");
    browser.wait_until(
        "the refusal to delete the selected subject",
        Duration::from_secs(10),
        "return document.getElementById('subject-result').textContent.includes('selected now');",
    );
    // sim-1's identifications, the one in use marked (or none yet, said so)
    browser.click("#subject-list tr[data-subject=\"sim-1\"] button.show-identifications");
    browser.wait_until(
        "sim-1's identifications",
        Duration::from_secs(10),
        "return !document.getElementById('identifications').hidden;",
    );
    let listed = api(
        d.addr,
        "GET",
        "/api/v1/subjects/sim-1/identifications",
        None,
    )
    .json();
    let n = listed["identifications"].as_array().unwrap().len();
    let in_use =
        browser.eval("return document.querySelectorAll('#identification-list tr.in-use').length;");
    assert_eq!(in_use, json!(if n > 0 { 1 } else { 0 }), "{listed}");

    // select sim-1, then p900 goes: asked twice, then gone from the page and the store
    browser.click("#subject-list tr[data-subject=\"sim-1\"] button.select-subject");
    browser.wait_until(
        "sim-1 selected",
        Duration::from_secs(10),
        "return document.getElementById('subject').textContent === 'sim-1';",
    );
    browser.click("#subject-list tr[data-subject=\"p900\"] button.delete-subject");
    browser.click("#delete-no");
    assert!(
        browser.eval("return !!document.querySelector('#subject-list tr[data-subject=\"p900\"]');")
            == json!(true)
    );
    browser.click("#subject-list tr[data-subject=\"p900\"] button.delete-subject");
    browser.click("#delete-yes");
    browser.wait_until(
        "p900 deleted",
        Duration::from_secs(10),
        "return document.getElementById('subject-result').textContent.startsWith('p900 deleted') && \
         !document.querySelector('#subject-list tr[data-subject=\"p900\"]');",
    );
    let subjects = api(d.addr, "GET", "/api/v1/subjects", None).json();
    assert!(
        !subjects["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .any(|s| s["id"] == "p900"),
        "{subjects}"
    );

    // no console errors but Chromium's notes of the two refusals provoked above (a second
    // p900: 400; deleting the selected subject: 409)
    let expected = |m: &str| {
        (m.contains("/api/v1/subjects - ") && m.contains("status of 400"))
            || (m.contains("/api/v1/subjects/p900 - ") && m.contains("status of 409"))
    };
    browser.assert_no_console_errors(expected);
    // a wrong token in the address: the page says so, instead of "reconnecting…" as if the
    // daemon were down (a page loaded anew: a changed fragment alone does not reload it)
    browser.goto("about:blank");
    browser.goto(&d.url("/#token=not-the-dashboards-token-0123"));
    browser.wait_until(
        "the page to say its token is wrong",
        Duration::from_secs(20),
        "return document.getElementById('connection').textContent.includes(\"is not the dashboard's\");",
    );
    // and stops: a refused token is not tried again (a page that retried would have asked
    // again within its 0.5–5 s backoff)
    let attempts = browser.eval("return window.sescDashboard.connectAttempts;");
    assert_eq!(
        browser.eval("return window.sescDashboard.refused;"),
        json!("unauthorized")
    );
    std::thread::sleep(Duration::from_secs(3));
    assert_eq!(
        browser.eval("return window.sescDashboard.connectAttempts;"),
        attempts,
        "the page retried a refused token"
    );
    assert!(browser.text("#connection").contains("not trying again"));
    browser.screenshot(&screenshot_dir().join("wrong-token.png"));
    // the address the daemon printed, opened in the same page: it connects
    browser.eval(&format!("location.hash = '#token={TOKEN}'; return null;"));
    browser.wait_until(
        "the page to connect with the right token",
        Duration::from_secs(20),
        "return window.sescDashboard.connected && window.sescDashboard.role === 'control';",
    );
    drop(d);

    // a source without a board, then one without a camera: the banner says which instead of
    // showing frozen numbers
    let text = std::fs::read_to_string(&recording).unwrap();
    for (name, removed, presence) in [
        ("no-board", "\"type\":\"board\"", "no board"),
        ("no-camera", "\"type\":\"skeleton\"", "no camera"),
    ] {
        let case_dir = dir.path().join(name);
        std::fs::create_dir(&case_dir).unwrap();
        let kept: String = text
            .lines()
            .filter(|l| !l.contains(removed))
            .map(|l| format!("{l}\n"))
            .collect();
        assert!(kept.len() < text.len(), "no {removed} records removed");
        let replayed = case_dir.join("replayed.jsonl");
        std::fs::write(&replayed, kept).unwrap();
        let source = format!("kind = \"replay\"\nreplay_path = {replayed:?}\nspeed = 1.0");
        let d = WebDaemon::start(&case_dir, &source, &format!("token = \"{TOKEN}\""));
        browser.goto(&d.url(&format!("/#token={TOKEN}")));
        browser.wait_until(
            &format!("the banner to say {presence}"),
            Duration::from_secs(20),
            &format!(
                "return window.sescDashboard.connected && \
                 document.getElementById('presence').textContent === '{presence}';"
            ),
        );
        browser.screenshot(&screenshot_dir().join(format!("{name}.png")));
    }
}
