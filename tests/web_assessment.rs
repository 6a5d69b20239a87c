//! The dashboard's Assessments view in headless Chromium (WebDriver, tests/web_support) against
//! the real daemon binary on the guided simulated subject (`source.kind = "guided"`, which
//! follows the prompts): started from the page, the prompts shown in order, the result and
//! its report, the subject's past assessments, mCTSIB's Confirm, Cancel, a refusal with the
//! daemon's reason, limits of stability's plot; and a read-only page, which shows a running
//! assessment without its buttons, and the "nobody on the board" banner.

mod server_support;
mod web_support;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use serde_json::json;

use server_support::daemon::{daemon_command, spawn_until_hello, Client};
use web_support::{
    chromium_or_skip, free_port, one_browser_at_a_time, screenshot_dir, wait_for_port, Browser,
};

const TOKEN: &str = "web-assess-token-0123456789";

struct WebDaemon {
    child: Child,
    socket: PathBuf,
    addr: SocketAddr,
}

impl Drop for WebDaemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl WebDaemon {
    fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }
}

/// The daemon on the guided subject at `speed`, its source starting `delay_s` (wall clock)
/// after the daemon; `web` the `[web]` section's extra lines.
fn start(dir: &Path, speed: f64, delay_s: f64, web: &str) -> WebDaemon {
    let addr: SocketAddr = format!("127.0.0.1:{}", free_port()).parse().unwrap();
    let socket = dir.join("sescd.sock");
    let config = dir.join("sescd.toml");
    std::fs::write(
        &config,
        format!(
            "[daemon]\nstate_dir = {:?}\n[server]\nsocket = {socket:?}\n\
             [web]\nlisten = \"{addr}\"\n{web}\n\
             [source]\nkind = \"guided\"\nspeed = {speed}\nstart_delay_s = {delay_s}\n\
             subject_seed = 1\nseed = 1\n\
             [calibration]\nauto_start = false\n\
             [recording]\nsessions = true\nflush_interval_s = 0.2\n",
            dir.join("state"),
        ),
    )
    .unwrap();
    let mut c = daemon_command(&config, Some("warn"));
    c.stderr(Stdio::null());
    let mut child = spawn_until_hello(c, &socket);
    wait_for_port(addr, &mut child);
    WebDaemon {
        child,
        socket,
        addr,
    }
}

/// `path` through the API with the token.
fn api(addr: SocketAddr, path: &str) -> web_support::Response {
    let host = addr.to_string();
    let auth = format!("Bearer {TOKEN}");
    web_support::http(
        addr,
        "GET",
        path,
        &[("Host", host.as_str()), ("Authorization", auth.as_str())],
        b"",
    )
}

fn wait_for_state(socket: &Path, state: &str, timeout: Duration) {
    let deadline = Instant::now() + timeout;
    let mut c = Client::connect(socket);
    loop {
        let (r, _) = c.request(json!({"cmd": "status"}));
        if r["result"]["state"] == state {
            return;
        }
        assert!(Instant::now() < deadline, "never {state}: {r}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Picks the kind in the page (its defaults shown).
fn pick_kind(browser: &Browser, kind: &str) {
    browser.eval(&format!(
        "const k = document.getElementById('assess-kind'); k.value = '{kind}';
         k.dispatchEvent(new Event('change')); return null;"
    ));
}

/// Picks the kind and sets its options in the page.
fn choose(browser: &Browser, kind: &str, trial_s: f64, settle_s: f64) {
    pick_kind(browser, kind);
    browser.eval(&format!(
        "document.getElementById('assess-trial-s').value = '{trial_s}';
         document.getElementById('assess-settle-s').value = '{settle_s}';
         return null;"
    ));
}

#[test]
fn an_assessment_runs_from_the_page_in_a_real_browser() {
    if !chromium_or_skip("an_assessment_runs_from_the_page_in_a_real_browser") {
        return;
    }
    let _one = one_browser_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    // the subject steps on 15 s after the daemon starts: the page is open before (a refusal
    // first), then everything runs at 10× real time
    let d = start(dir.path(), 10.0, 15.0, &format!("token = \"{TOKEN}\""));
    let browser = Browser::start();
    browser.goto(&d.url(&format!("/#token={TOKEN}")));
    browser.wait_until(
        "the page to connect with control",
        Duration::from_secs(20),
        "return window.sescDashboard.connected && window.sescDashboard.role === 'control';",
    );
    browser.click("nav button[data-view='assess']");
    browser.wait_until(
        "the kinds and the daemon's defaults",
        Duration::from_secs(10),
        "return document.getElementById('assess-kind').options.length === 4 && \
         document.getElementById('assess-defaults').textContent.length > 0;",
    );
    // the defaults shown are the daemon's (src/assessment/kinds.rs)
    pick_kind(&browser, "mctsib");
    let defaults = browser.text("#assess-defaults");
    assert!(
        defaults.contains("30 s measured per trial after 3 s")
            && defaults.contains("4 trials")
            && defaults.contains("confirm"),
        "{defaults}"
    );
    assert_eq!(
        browser.eval("return document.getElementById('assess-trial-s').placeholder;"),
        json!("30")
    );
    pick_kind(&browser, "limits_of_stability");
    assert!(browser
        .text("#assess-defaults")
        .contains("8 s measured per trial after 5 s"));

    // nobody on the board yet: the daemon's refusal, in the page, with its reason
    let mut socket = Client::connect(&d.socket);
    let (s, _) = socket.request(json!({"cmd": "status"}));
    assert_eq!(
        s["result"]["state"], "idle",
        "the subject stepped on before the page was ready"
    );
    choose(&browser, "quiet_standing", 4.0, 1.0);
    browser.click("#assess-start");
    browser.wait_until(
        "the refusal",
        Duration::from_secs(10),
        "return !!window.sescDashboard.assess.refusal;",
    );
    let message = browser.text("#assess-message");
    assert!(
        message.starts_with("assess_start refused: nobody is on the board"),
        "{message}"
    );
    let refusal = browser.eval("return window.sescDashboard.assess.refusal;");
    assert_eq!(refusal["code"], "wrong_state", "{refusal}");

    // quiet standing, from the page, to its result
    wait_for_state(&d.socket, "tracking", Duration::from_secs(60));
    browser.click("#assess-start");
    browser.wait_until(
        "the quiet standing's result in the page",
        Duration::from_secs(60),
        "return !document.getElementById('assess-result').hidden && \
         document.querySelectorAll('#assess-measures tbody tr').length > 0;",
    );
    let prompts = browser.eval(
        "return window.sescDashboard.assess.prompts.filter(p => p.audience === 'subject').map(p => p.text);",
    );
    let prompts: Vec<&str> = prompts
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p.as_str().unwrap())
        .collect();
    // eyes open, measured, eyes closed, measured, done: in this order
    let order = [
        "keep your eyes open",
        "Measuring now",
        "close your eyes",
        "Measuring now",
        "Done",
    ];
    let mut at = 0;
    for want in order {
        let found = prompts[at..]
            .iter()
            .position(|p| p.contains(want))
            .unwrap_or_else(|| panic!("no {want:?} after {:?}: {prompts:?}", &prompts[..at]));
        at += found + 1;
    }
    // the big prompt is the daemon's last one to the subject
    assert_eq!(browser.text("#assess-prompt"), *prompts.last().unwrap());
    // the key measures with their units, the same numbers as the stream's result
    let result = browser.eval("return window.sescDashboard.assess.result;");
    let row = browser.eval(
        "const r = document.querySelector('#assess-measures tr[data-measure=\"romberg.firm.cop.mean_velocity_ML_AND_AP\"]');
         return r ? [...r.cells].map(c => c.textContent) : null;",
    );
    let stream = result["measures"]["values"]["romberg.firm.cop.mean_velocity_ML_AND_AP"]["value"]
        .as_f64()
        .unwrap();
    assert_eq!(row[1], json!(format!("{stream:.3}")), "{row}");
    assert_eq!(row[2], "ratio");
    let velocity = browser.eval(
        "const r = document.querySelector('#assess-measures tr[data-measure=\"eo_firm.cop.mean_velocity_ML_AND_AP\"]');
         return r ? r.cells[2].textContent : null;",
    );
    assert!(velocity.as_str().unwrap().contains("cm"), "{velocity}");
    // the stored row is found and its report linked
    browser.wait_until(
        "the report link",
        Duration::from_secs(15),
        "return !!window.sescDashboard.assess.resultId && !document.getElementById('assess-report-link').hidden;",
    );
    let id = browser
        .eval("return window.sescDashboard.assess.resultId;")
        .as_i64()
        .unwrap();
    let stored = api(d.addr, "/api/v1/subjects/sim-1/assessments").json();
    let stored = stored["assessments"].as_array().unwrap().clone();
    assert_eq!(stored.len(), 1, "{stored:?}");
    assert_eq!(stored[0]["id"], json!(id));
    // as numbers: the page's JSON gives 5 where the store's gives 5.0
    assert_eq!(
        stored[0]["t_from_s"].as_f64(),
        result["t_from_s"].as_f64(),
        "{stored:?} against {result}"
    );
    // the result's ticks download through real links: a ticket in the address, never the
    // token; the file is the assessment's own time range
    browser.wait_until(
        "the download links",
        Duration::from_secs(15),
        "return document.getElementById('assess-csv').dataset.ready === 'true' && \
         document.getElementById('assess-c3d').dataset.ready === 'true';",
    );
    let href = browser.eval("return document.getElementById('assess-csv').getAttribute('href');");
    let href = href.as_str().unwrap();
    assert!(
        href.starts_with(&format!("/api/v1/assessments/{id}/ticks.csv?ticket=")),
        "{href}"
    );
    assert!(!href.contains(TOKEN), "{href}");
    let csv = web_support::get(d.addr, href, &[]);
    assert_eq!(csv.status, 200, "{}", csv.text());
    assert!(csv
        .header("content-disposition")
        .unwrap()
        .contains(&format!("sesc-assessment-{id}-quiet_standing-sim-1.csv")));
    let text = csv.text();
    let (from, to) = (
        result["t_from_s"].as_f64().unwrap(),
        result["t_to_s"].as_f64().unwrap(),
    );
    let times: Vec<f64> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert!(!times.is_empty(), "{text:.300}");
    assert!(
        times.iter().all(|t| *t >= from && *t <= to),
        "ticks outside {from}–{to} s"
    );
    browser.screenshot(&screenshot_dir().join("assessment-result.png"));
    browser.click("#assess-report-link");
    browser.wait_until(
        "the report framed",
        Duration::from_secs(10),
        "return !document.getElementById('assess-report').hidden;",
    );
    browser.wait_until(
        "the report's address in the frame",
        Duration::from_secs(10),
        "return !!document.getElementById('assess-report').getAttribute('src');",
    );
    // the frame's address holds a single-use ticket, never the token; spent once loaded
    let src = browser.eval("return document.getElementById('assess-report').getAttribute('src');");
    let src = src.as_str().unwrap();
    assert!(
        src.starts_with(&format!("/api/v1/assessments/{id}/report?ticket=")),
        "{src}"
    );
    assert!(!src.contains(TOKEN), "{src}");
    browser.wait_until(
        "the report in the frame",
        Duration::from_secs(30),
        "return document.getElementById('assess-report').dataset.loaded === 'true';",
    );
    let again = web_support::get(d.addr, src, &[]);
    assert_eq!(again.status, 401, "a spent ticket opened the report again");
    assert!(
        again.text().contains("spent or expired"),
        "{}",
        again.text()
    );
    // "open in a new tab" opens the same report, through a ticket of its own
    browser.assert_report_opens_in_a_new_tab(
        "#assess-report-newtab",
        TOKEN,
        &format!("its own: {:.2} s to", result["t_from_s"].as_f64().unwrap()),
    );
    browser.assert_no_address_holds(TOKEN);
    let report = api(d.addr, &format!("/api/v1/assessments/{id}/report"));
    assert_eq!(report.status, 200, "{}", report.text());
    let html = report.text();
    assert!(
        html.contains(&format!("data-assessment=\"{id}\"")),
        "{html}"
    );
    let from = result["t_from_s"].as_f64().unwrap();
    assert!(
        html.contains(&format!("its own: {from:.2} s to")),
        "the report's window is the assessment's ({from:.2} s on)"
    );
    let missing = api(d.addr, "/api/v1/assessments/999/report");
    assert_eq!(missing.status, 404, "{}", missing.text());
    assert!(
        missing.json()["error"]["message"]
            .as_str()
            .unwrap()
            .contains("no assessment 999"),
        "{}",
        missing.text()
    );

    // the History view lists it for sim-1, with a trend of the chosen measure
    browser.click("nav button[data-view='history']");
    browser.wait_until(
        "sim-1 in the history's subjects",
        Duration::from_secs(10),
        "return [...document.getElementById('history-subject').options].some(o => o.value === 'sim-1');",
    );
    browser.eval(
        "const p = document.getElementById('history-subject'); p.value = 'sim-1';
         p.dispatchEvent(new Event('change')); return null;",
    );
    browser.wait_until(
        "the assessment in the subject's list",
        Duration::from_secs(10),
        &format!(
            "return !!document.querySelector('#assessment-list tr[data-assessment=\"{id}\"]');"
        ),
    );
    let points = browser.eval("return window.sescDashboard.assess.trendPoints;");
    assert_eq!(points.as_array().unwrap().len(), 1, "{points}");
    browser.screenshot(&screenshot_dir().join("assessment-history.png"));

    // mCTSIB: Confirm appears when the daemon waits for the therapist, then Cancel
    browser.click("nav button[data-view='assess']");
    assert_eq!(
        browser.eval("return document.getElementById('assess-confirm').hidden;"),
        json!(true),
        "no Confirm while nothing waits"
    );
    choose(&browser, "mctsib", 2.0, 1.0);
    browser.click("#assess-start");
    browser.wait_until(
        "Confirm for condition 1",
        Duration::from_secs(10),
        "return !document.getElementById('assess-confirm').hidden && \
         document.getElementById('assess-therapist').textContent.startsWith('Condition 1');",
    );
    browser.screenshot(&screenshot_dir().join("assessment-confirm.png"));
    browser.click("#assess-confirm");
    browser.wait_until(
        "Confirm for condition 2",
        Duration::from_secs(30),
        "return !document.getElementById('assess-confirm').hidden && \
         document.getElementById('assess-therapist').textContent.startsWith('Condition 2');",
    );
    browser.click("#assess-cancel");
    browser.wait_until(
        "the cancel",
        Duration::from_secs(10),
        "return !!window.sescDashboard.assess.cancelled && !window.sescDashboard.assess.running;",
    );
    assert!(browser.text("#assess-message").contains("assess_cancel"));
    assert_eq!(
        browser.eval("return document.getElementById('assess-confirm').hidden;"),
        json!(true)
    );

    // limits of stability: the live plot, the 8 targets reached
    // the settle is the return from the last lean and then the reference stance: 3 s (the
    // default is 5; with 1 s a lean came out under 10 mm, the subject still coming back)
    choose(&browser, "limits_of_stability", 3.0, 3.0);
    browser.click("#assess-start");
    browser.wait_until(
        "the limits of stability's result",
        Duration::from_secs(90),
        "const a = window.sescDashboard.assess; return !!a.result && a.result.kind === 'limits_of_stability';",
    );
    let los = browser.eval(
        "const a = window.sescDashboard.assess; return {drawn: a.losDrawn, reached: a.reached, \
         polygon: a.result.los_polygon_mm, hidden: document.getElementById('assess-los-figure').hidden};",
    );
    assert_eq!(los["hidden"], false, "{los}");
    assert!(los["drawn"].as_u64().unwrap() > 0, "{los}");
    let reached = los["reached"].as_array().unwrap();
    assert_eq!(reached.len(), 8);
    assert!(
        reached.iter().all(|e| e.as_f64().is_some_and(|e| e > 10.0)),
        "every lean reached out: {los}"
    );
    browser.eval("document.getElementById('assess-los-figure').scrollIntoView(); return null;");
    browser.screenshot(&screenshot_dir().join("assessment-los.png"));
    browser.wait_until(
        "the second stored row",
        Duration::from_secs(15),
        "return window.sescDashboard.assess.resultId !== null;",
    );
    // the cancelled mCTSIB was not stored
    let kinds: Vec<String> = api(d.addr, "/api/v1/subjects/sim-1/assessments").json()
        ["assessments"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["kind"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(kinds, ["quiet_standing", "limits_of_stability"]);
    browser.assert_no_console_errors(|_| false);
}

#[test]
fn a_read_only_page_shows_the_running_assessment_and_the_empty_board() {
    if !chromium_or_skip("a_read_only_page_shows_the_running_assessment_and_the_empty_board") {
        return;
    }
    let _one = one_browser_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    // no token: the page is read-only; the guided subject at half speed stands 2 s (wall
    // clock) on the board's empty top first, 12 s after the start
    let d = start(dir.path(), 0.5, 12.0, "");
    let browser = Browser::start();
    browser.goto(&d.url("/"));
    browser.wait_until(
        "the page to connect",
        Duration::from_secs(20),
        "return window.sescDashboard.connected;",
    );
    browser.wait_until(
        "the banner to say nobody is on the board",
        Duration::from_secs(30),
        "return document.getElementById('presence').textContent === 'nobody on the board';",
    );
    browser.screenshot(&screenshot_dir().join("nobody-on-the-board.png"));
    wait_for_state(&d.socket, "tracking", Duration::from_secs(60));
    browser.click("nav button[data-view='assess']");
    assert_eq!(
        browser.eval("return window.sescDashboard.role;"),
        json!("read_only")
    );
    // started over the socket (its owner's uid has control)
    let mut socket = Client::connect(&d.socket);
    let (r, _) = socket.request(json!({"cmd": "assess_start", "kind": "weight_bearing",
                                       "options": {"trial_s": 3, "settle_s": 1}}));
    assert_eq!(r["ok"], true, "{r}");
    browser.wait_until(
        "the running assessment in the read-only page",
        Duration::from_secs(10),
        "return document.getElementById('assess-title').textContent.startsWith('Weight-bearing symmetry, subject sim-1') && \
         document.getElementById('assess-prompt').textContent.length > 0;",
    );
    let view = browser.eval(
        "return {controls: document.getElementById('assess-controls').hidden, \
         note: document.getElementById('assess-readonly').hidden, \
         visibleButtons: [...document.querySelectorAll('#view-assess button')].filter(b => b.offsetParent !== null).length};",
    );
    assert_eq!(
        view,
        json!({"controls": true, "note": false, "visibleButtons": 0}),
        "{view}"
    );
    browser.screenshot(&screenshot_dir().join("assessment-read-only.png"));
    browser.wait_until(
        "the result in the read-only page",
        Duration::from_secs(30),
        "return !document.getElementById('assess-result').hidden;",
    );
    let right = browser.eval(
        "const r = document.querySelector('#assess-measures tr[data-measure=\"right_share_pct\"]');
         return r ? [r.cells[1].textContent, r.cells[2].textContent] : null;",
    );
    assert_eq!(right[1], "%", "{right}");
    let share: f64 = right[0].as_str().unwrap().parse().unwrap();
    assert!(share > 40.0 && share < 60.0, "{share} % on the right");
    browser.assert_no_console_errors(|_| false);
}
