//! Plain clients for the dashboard's tests, written here on std's TcpStream so that the tests
//! see exactly the bytes on the wire: an HTTP/1.1 request, a WebSocket (RFC 6455: handshake,
//! masked text frames out, frames in), a WebDriver session on chromedriver (its JSON API over
//! the same HTTP), and base64 for its screenshots.
#![allow(dead_code)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{json, Value};

/// The browser tests of one binary run one after the other, not as parallel test threads:
/// their waits follow a daemon in real time, and two Chromiums beside two daemons on a 2-core
/// machine would compete for it.
pub fn one_browser_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static BROWSER: std::sync::Mutex<()> = std::sync::Mutex::new(());
    BROWSER.lock().unwrap_or_else(|e| e.into_inner())
}

/// Screenshots of the views, for the README and for a person checking the page by eye.
pub fn screenshot_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("web-screenshots")
}

/// A port nobody listens on now (bound and released: another process may take it, rarely).
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Waits until something accepts on `addr`.
pub fn wait_for_port(addr: SocketAddr, child: &mut Child) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while TcpStream::connect(addr).is_err() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("exited before listening on {addr}: {status}");
        }
        assert!(Instant::now() < deadline, "nothing listens on {addr}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// An HTTP response: status code, headers (names lower case), body.
#[derive(Debug)]
pub struct Response {
    pub status: u16,
    pub headers: Vec<(String, String)>,
    pub body: Vec<u8>,
}

impl Response {
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }

    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("not JSON ({e}): {:?}", String::from_utf8_lossy(&self.body)))
    }

    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }
}

fn read_head(reader: &mut BufReader<TcpStream>) -> (u16, Vec<(String, String)>) {
    let mut line = String::new();
    reader.read_line(&mut line).unwrap();
    let status: u16 = line
        .split_whitespace()
        .nth(1)
        .unwrap_or_else(|| panic!("not an HTTP status line: {line:?}"))
        .parse()
        .unwrap();
    let mut headers = Vec::new();
    loop {
        line.clear();
        reader.read_line(&mut line).unwrap();
        let l = line.trim_end();
        if l.is_empty() {
            break;
        }
        if let Some((n, v)) = l.split_once(':') {
            headers.push((n.trim().to_ascii_lowercase(), v.trim().to_string()));
        }
    }
    (status, headers)
}

/// One HTTP/1.1 request (`Connection: close`), `headers` as given (a `Host` among them, or
/// none sent).
pub fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: &[u8],
) -> Response {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let mut req = format!("{method} {path} HTTP/1.1\r\nConnection: close\r\n");
    for (n, v) in headers {
        req.push_str(&format!("{n}: {v}\r\n"));
    }
    if !body.is_empty() || method == "POST" {
        req.push_str(&format!("Content-Length: {}\r\n", body.len()));
    }
    req.push_str("\r\n");
    s.write_all(req.as_bytes()).unwrap();
    s.write_all(body).unwrap();
    let mut reader = BufReader::new(s);
    let (status, headers) = read_head(&mut reader);
    let mut body = Vec::new();
    let chunked = headers
        .iter()
        .any(|(n, v)| n == "transfer-encoding" && v.contains("chunked"));
    if chunked {
        loop {
            let mut size = String::new();
            reader.read_line(&mut size).unwrap();
            let n = usize::from_str_radix(size.trim(), 16).unwrap();
            let mut chunk = vec![0; n + 2];
            reader.read_exact(&mut chunk).unwrap();
            if n == 0 {
                break;
            }
            body.extend_from_slice(&chunk[..n]);
        }
    } else if let Some(n) = headers
        .iter()
        .find(|(n, _)| n == "content-length")
        .and_then(|(_, v)| v.parse::<usize>().ok())
    {
        // some servers (chromedriver) keep the connection open despite `Connection: close`
        body.resize(n, 0);
        reader.read_exact(&mut body).unwrap();
    } else {
        reader.read_to_end(&mut body).unwrap();
    }
    Response {
        status,
        headers,
        body,
    }
}

/// `GET path` with `Host: addr` and the extra headers.
pub fn get(addr: SocketAddr, path: &str, extra: &[(&str, &str)]) -> Response {
    let host = addr.to_string();
    let mut headers = vec![("Host", host.as_str())];
    headers.extend_from_slice(extra);
    http(addr, "GET", path, &headers, b"")
}

/// A WebSocket client.
pub struct WebSocket {
    reader: BufReader<TcpStream>,
    writer: TcpStream,
}

/// The WebSocket handshake on `path` with these extra headers: the open socket, or the
/// refusal's response.
pub fn websocket(
    addr: SocketAddr,
    path: &str,
    extra: &[(&str, &str)],
) -> Result<WebSocket, Response> {
    let s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let mut req = format!(
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
    );
    for (n, v) in extra {
        req.push_str(&format!("{n}: {v}\r\n"));
    }
    req.push_str("\r\n");
    let mut writer = s.try_clone().unwrap();
    writer.write_all(req.as_bytes()).unwrap();
    let mut reader = BufReader::new(s);
    let (status, headers) = read_head(&mut reader);
    if status != 101 {
        // the connection stays open (keep-alive): read the body by its length
        let n: usize = headers
            .iter()
            .find(|(n, _)| n == "content-length")
            .and_then(|(_, v)| v.parse().ok())
            .unwrap_or(0);
        let mut body = vec![0; n];
        reader.read_exact(&mut body).unwrap();
        return Err(Response {
            status,
            headers,
            body,
        });
    }
    Ok(WebSocket { reader, writer })
}

impl WebSocket {
    /// Sends one text message (masked, as a client must).
    pub fn send_text(&mut self, text: &str) {
        let payload = text.as_bytes();
        let mut frame = vec![0x81u8];
        let n = payload.len();
        if n < 126 {
            frame.push(0x80 | n as u8);
        } else if n < 65_536 {
            frame.push(0x80 | 126);
            frame.extend_from_slice(&(n as u16).to_be_bytes());
        } else {
            frame.push(0x80 | 127);
            frame.extend_from_slice(&(n as u64).to_be_bytes());
        }
        let mask = [0x37u8, 0xfa, 0x21, 0x3d];
        frame.extend_from_slice(&mask);
        frame.extend(payload.iter().enumerate().map(|(i, b)| b ^ mask[i % 4]));
        self.writer.write_all(&frame).unwrap();
    }

    /// A small receive buffer (4 KiB, `SO_RCVBUF`): a client that stops reading fills its
    /// path at once, like a slow tablet on Wi-Fi.
    pub fn shrink_receive_buffer(&mut self) {
        use std::os::unix::io::AsRawFd;
        let value: libc::c_int = 4096;
        // SAFETY: a connected socket this client owns; the value is a live c_int.
        let r = unsafe {
            libc::setsockopt(
                self.writer.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_RCVBUF,
                (&value as *const libc::c_int).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
        assert_eq!(r, 0, "SO_RCVBUF: {}", std::io::Error::last_os_error());
    }

    pub fn send(&mut self, v: &Value) {
        self.send_text(&v.to_string());
    }

    /// The next text message as JSON; None when the server closed.
    pub fn recv(&mut self) -> Option<Value> {
        loop {
            let mut head = [0u8; 2];
            self.reader.read_exact(&mut head).ok()?;
            let opcode = head[0] & 0x0f;
            let mut n = u64::from(head[1] & 0x7f);
            if n == 126 {
                let mut b = [0u8; 2];
                self.reader.read_exact(&mut b).ok()?;
                n = u64::from(u16::from_be_bytes(b));
            } else if n == 127 {
                let mut b = [0u8; 8];
                self.reader.read_exact(&mut b).ok()?;
                n = u64::from_be_bytes(b);
            }
            let mut payload = vec![0u8; n as usize];
            self.reader.read_exact(&mut payload).ok()?;
            match opcode {
                0x1 => return Some(serde_json::from_slice(&payload).unwrap()),
                0x8 => return None,
                _ => continue, // ping, pong
            }
        }
    }

    /// Sends a request with this id and reads until its reply; (reply, what came before).
    pub fn request(&mut self, id: u64, mut req: Value) -> (Value, Vec<Value>) {
        req["id"] = json!(id);
        self.send(&req);
        let mut before = Vec::new();
        loop {
            let m = self.recv().expect("closed before the reply");
            if m["type"] == "reply" && m["id"] == json!(id) {
                return (m, before);
            }
            before.push(m);
        }
    }
}

/// Where Debian puts the browser and its driver.
pub const CHROMIUM: &str = "/usr/bin/chromium";
pub const CHROMEDRIVER: &str = "/usr/bin/chromedriver";

/// Whether the browser tests can run; outside CI a missing browser skips them with a message,
/// under `CI=true` it fails them.
pub fn chromium_or_skip(test: &str) -> bool {
    let present =
        std::path::Path::new(CHROMIUM).exists() && std::path::Path::new(CHROMEDRIVER).exists();
    if present {
        return true;
    }
    let ci = std::env::var("CI").is_ok_and(|v| v == "true");
    assert!(
        !ci,
        "{test}: {CHROMIUM} or {CHROMEDRIVER} is missing under CI=true: \
         scripts/setup-debian.sh installs chromium and chromium-driver"
    );
    eprintln!(
        "SKIPPED {test}: {CHROMIUM} or {CHROMEDRIVER} is missing \
         (apt-get install chromium chromium-driver; under CI=true this fails)"
    );
    false
}

/// chromedriver and one headless Chromium session.
pub struct Browser {
    driver: Child,
    addr: SocketAddr,
    session: String,
}

impl Browser {
    /// No console errors (Chromium logs failed loads and CSP refusals there too) but those
    /// `expected` names, and none the page itself caught (`window.sescDashboard.errors`).
    pub fn assert_no_console_errors(&self, expected: impl Fn(&str) -> bool) {
        let severe: Vec<_> = self
            .console()
            .into_iter()
            .filter(|(level, m)| level == "SEVERE" && !expected(m))
            .collect();
        assert!(severe.is_empty(), "console errors: {severe:?}");
        assert_eq!(self.eval("return window.sescDashboard.errors;"), json!([]));
    }

    pub fn start() -> Browser {
        let port = free_port();
        let addr: SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
        let mut driver = Command::new(CHROMEDRIVER)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        wait_for_port(addr, &mut driver);
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": CHROMIUM,
                // root in a container has no user namespaces for the sandbox
                "args": ["--headless=new", "--no-sandbox", "--disable-gpu",
                         "--disable-dev-shm-usage", "--window-size=1280,1100"]
            },
            "goog:loggingPrefs": {"browser": "ALL"}
        }}});
        let r = webdriver(addr, "POST", "/session", &caps);
        let session = r["sessionId"]
            .as_str()
            .unwrap_or_else(|| panic!("no WebDriver session: {r}"))
            .to_string();
        Browser {
            driver,
            addr,
            session,
        }
    }

    fn call(&self, method: &str, path: &str, body: &Value) -> Value {
        let r = webdriver(
            self.addr,
            method,
            &format!("/session/{}{path}", self.session),
            body,
        );
        if r.get("error").is_some() {
            panic!("WebDriver {method} {path}: {r}");
        }
        r
    }

    pub fn goto(&self, url: &str) {
        self.call("POST", "/url", &json!({ "url": url }));
    }

    /// Runs `script` (a function body: `return …`) in the page.
    pub fn eval(&self, script: &str) -> Value {
        self.call(
            "POST",
            "/execute/sync",
            &json!({ "script": script, "args": [] }),
        )
    }

    pub fn text(&self, css: &str) -> String {
        let v = self.eval(&format!(
            "const e = document.querySelector({css:?}); return e ? e.textContent : null;"
        ));
        v.as_str()
            .unwrap_or_else(|| panic!("no element {css}"))
            .to_string()
    }

    /// Clicks the element `css` names; found again when the page redrew it between the find
    /// and the click (a list refreshed by a message: "stale element reference").
    pub fn click(&self, css: &str) {
        for attempt in 0.. {
            let e = self.call(
                "POST",
                "/element",
                &json!({ "using": "css selector", "value": css }),
            );
            let id = e["element-6066-11e4-a52e-4f735466cecf"]
                .as_str()
                .unwrap_or_else(|| panic!("no element {css}: {e}"))
                .to_string();
            let path = format!("/session/{}/element/{id}/click", self.session);
            let r = webdriver(self.addr, "POST", &path, &json!({}));
            match r.get("error").and_then(Value::as_str) {
                None => return,
                Some("stale element reference") if attempt < 3 => continue,
                Some(_) => panic!("WebDriver click on {css}: {r}"),
            }
        }
    }

    /// Waits until `script` returns true (or panics after `timeout` with `what`).
    pub fn wait_until(&self, what: &str, timeout: Duration, script: &str) {
        let deadline = Instant::now() + timeout;
        loop {
            if self.eval(script) == json!(true) {
                return;
            }
            if Instant::now() >= deadline {
                let page = self.eval(
                    "const d = window.sescDashboard; return d ? {state: d.state, connected: d.connected, \
                     role: d.role, messages: d.messages, errors: d.errors, banner: \
                     document.getElementById('banner').textContent} : null;",
                );
                panic!(
                    "timed out waiting for {what}; the page: {page}; console: {:?}",
                    self.console()
                );
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// The browser's console messages since the last call (level, message).
    pub fn console(&self) -> Vec<(String, String)> {
        let r = self.call("POST", "/se/log", &json!({ "type": "browser" }));
        r.as_array()
            .map(|a| {
                a.iter()
                    .map(|e| {
                        (
                            e["level"].as_str().unwrap_or("").to_string(),
                            e["message"].as_str().unwrap_or("").to_string(),
                        )
                    })
                    .collect()
            })
            .unwrap_or_default()
    }

    /// The handles of the open windows (tabs).
    pub fn window_handles(&self) -> Vec<String> {
        let r = self.call("GET", "/window/handles", &Value::Null);
        r.as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|h| h.as_str().map(str::to_string))
                    .collect()
            })
            .unwrap_or_default()
    }

    pub fn window_handle(&self) -> String {
        let r = self.call("GET", "/window", &Value::Null);
        r.as_str().expect("a window handle").to_string()
    }

    pub fn switch_to_window(&self, handle: &str) {
        self.call("POST", "/window", &json!({ "handle": handle }));
    }

    /// Clicks `button_css`, which opens a report in a new tab; checks that the tab shows a
    /// report whose text has `expect`, from an address that holds a ticket and not `token`;
    /// closes the tab and comes back.
    pub fn assert_report_opens_in_a_new_tab(&self, button_css: &str, token: &str, expect: &str) {
        let home = self.window_handle();
        let before = self.window_handles();
        self.click(button_css);
        let deadline = Instant::now() + Duration::from_secs(20);
        let tab = loop {
            let now = self.window_handles();
            if let Some(t) = now.iter().find(|h| !before.contains(h)) {
                break t.clone();
            }
            assert!(Instant::now() < deadline, "{button_css} opened no tab");
            std::thread::sleep(Duration::from_millis(100));
        };
        self.switch_to_window(&tab);
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let body = self.eval(
                "return location.href.startsWith('http') && document.readyState === 'complete'                  ? document.body.textContent : null;",
            );
            if let Some(body) = body.as_str() {
                assert!(
                    body.contains(expect),
                    "the new tab is not the report ({expect:?}): {body:.400}"
                );
                break;
            }
            assert!(
                Instant::now() < deadline,
                "the new tab did not load a report"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        let href = self.eval("return location.href;");
        let href = href.as_str().unwrap();
        assert!(href.contains("?ticket="), "{href}");
        assert!(
            !href.contains(token),
            "the token is in the tab's address: {href}"
        );
        self.call("DELETE", "/window", &Value::Null);
        self.switch_to_window(&home);
    }

    /// Every address the page has loaded (its resources, the frames' documents) and the
    /// WebSocket's: none may hold `token`.
    pub fn assert_no_address_holds(&self, token: &str) {
        let addresses = self.eval(
            "return [...performance.getEntriesByType('resource').map((e) => e.name),              ...[...document.querySelectorAll('iframe')].map((f) => f.src),              window.sescDashboard.streamPath, location.href.split('#')[0]];",
        );
        let addresses: Vec<&str> = addresses
            .as_array()
            .unwrap()
            .iter()
            .filter_map(Value::as_str)
            .collect();
        assert!(
            addresses
                .iter()
                .any(|a| a.contains("/api/v1/stream?ticket=")),
            "the WebSocket opened without a ticket: {addresses:?}"
        );
        for a in &addresses {
            assert!(!a.contains(token), "the token is in an address: {a}");
        }
    }

    /// A PNG of the window, saved at `path`.
    pub fn screenshot(&self, path: &std::path::Path) {
        let r = self.call("GET", "/screenshot", &Value::Null);
        let png = base64_decode(r.as_str().expect("base64"));
        assert_eq!(&png[..4], b"\x89PNG");
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).unwrap();
        }
        std::fs::write(path, png).unwrap();
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = webdriver(
            self.addr,
            "DELETE",
            &format!("/session/{}", self.session),
            &Value::Null,
        );
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}

/// One WebDriver call: its `value`.
fn webdriver(addr: SocketAddr, method: &str, path: &str, body: &Value) -> Value {
    let body = if body.is_null() {
        Vec::new()
    } else {
        body.to_string().into_bytes()
    };
    let host = addr.to_string();
    let mut headers = vec![("Host", host.as_str())];
    if !body.is_empty() {
        headers.push(("Content-Type", "application/json"));
    }
    let r = http(addr, method, path, &headers, &body);
    let v = r.json();
    v.get("value").cloned().unwrap_or(v)
}

/// Standard base64 (with padding) decoded.
pub fn base64_decode(s: &str) -> Vec<u8> {
    let value = |c: u8| -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        } as u32)
    };
    let mut out = Vec::with_capacity(s.len() / 4 * 3);
    let (mut acc, mut bits) = (0u32, 0);
    for v in s.bytes().filter_map(value) {
        acc = (acc << 6) | v;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    out
}
