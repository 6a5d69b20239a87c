//! The real `sesc` binary: `sesc daemon` started from a config and ready once a connection gets
//! its hello, its line-JSON client, simulated recordings from `sesc simulate`, and the CLI
//! helpers (`run`, `ok`, `fails`, `p`).

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use super::connect_when_listening;

pub fn sesc() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sesc"));
    c.env_remove("SESC_SOCKET");
    c
}

/// `sesc args…` run to completion.
pub fn run(args: &[&str]) -> Output {
    sesc().args(args).output().unwrap()
}

/// `sesc args…`, which must succeed; its stdout.
pub fn ok(args: &[&str]) -> String {
    let out = run(args);
    assert!(
        out.status.success(),
        "sesc {args:?} failed: {}\n{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// `sesc args…`, which must fail with status 2 (a refusal); its stderr.
pub fn fails(args: &[&str]) -> String {
    let out = run(args);
    assert_eq!(
        out.status.code(),
        Some(2),
        "sesc {args:?} should fail with status 2"
    );
    String::from_utf8(out.stderr).unwrap()
}

/// `dir/name` as an argument.
pub fn p(dir: &Path, name: &str) -> String {
    dir.join(name).display().to_string()
}

/// `sesc daemon --config config` with stdout to null and `RUST_LOG` set to `log` (`None`: unset,
/// the default level); stderr is the caller's choice.
pub fn daemon_command(config: &Path, log: Option<&str>) -> Command {
    let mut c = sesc();
    c.args(["daemon", "--config"])
        .arg(config)
        .stdout(Stdio::null());
    match log {
        Some(level) => c.env("RUST_LOG", level),
        None => c.env_remove("RUST_LOG"),
    };
    c
}

/// Spawns `daemon` (serving on `socket`) once a stale socket file from a killed daemon is gone,
/// and waits (up to 60 s) for its hello.
pub fn spawn_until_hello(daemon: Command, socket: &Path) -> Child {
    spawn_until_hello_within(daemon, socket, Duration::from_secs(60))
}

/// [`spawn_until_hello`] with its own limit. When the hello does not come (the limit, an exit
/// first, a panic while waiting) the child is killed and reaped before the panic, which
/// carries its stderr's tail when that is piped: a failed start leaves no daemon behind.
pub fn spawn_until_hello_within(mut daemon: Command, socket: &Path, limit: Duration) -> Child {
    let _ = std::fs::remove_file(socket);
    let mut guard = KillUnlessHello(Some(daemon.spawn().unwrap()));
    let child = guard.0.as_mut().unwrap();
    if let Err(why) = wait_for_hello(socket, child, limit) {
        let mut child = guard.0.take().unwrap();
        let pid = child.id();
        let tail = kill_and_reap(&mut child);
        panic!("the daemon (pid {pid}, now killed) {why}; its stderr ends:\n{tail}");
    }
    guard.0.take().unwrap()
}

/// Holds a child until its hello: dropped with the child still inside (a panic while
/// waiting), it kills and reaps it and prints its stderr's tail.
struct KillUnlessHello(Option<Child>);

impl Drop for KillUnlessHello {
    fn drop(&mut self) {
        if let Some(mut child) = self.0.take() {
            let pid = child.id();
            let tail = kill_and_reap(&mut child);
            eprintln!(
                "the daemon (pid {pid}) was killed before its hello; its stderr ends:\n{tail}"
            );
        }
    }
}

/// Kills `child`, waits for it, and returns the last 20 lines of its stderr (when piped).
fn kill_and_reap(child: &mut Child) -> String {
    let _ = child.kill();
    let _ = child.wait();
    let Some(mut stderr) = child.stderr.take() else {
        return "(not piped)".into();
    };
    let mut text = String::new();
    let _ = std::io::Read::read_to_string(&mut stderr, &mut text);
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(20)..].join("\n")
}

/// The most of a child's stderr a [`StderrDrain`] keeps (its end).
const STDERR_KEEP_BYTES: usize = 1 << 20;

/// A child's piped stderr read on a thread to its end, so a chatty child (a daemon logging at
/// info) never blocks on a full pipe; the last [`STDERR_KEEP_BYTES`] are kept for messages.
pub struct StderrDrain {
    text: std::sync::Arc<std::sync::Mutex<String>>,
    reader: Option<std::thread::JoinHandle<()>>,
}

impl StderrDrain {
    /// Takes `child`'s stderr (None when it was not piped) and starts reading it.
    pub fn start(child: &mut Child) -> Option<StderrDrain> {
        let stderr = child.stderr.take()?;
        let text = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        let kept = text.clone();
        let reader = std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                let mut t = kept.lock().unwrap();
                t.push_str(&line);
                t.push('\n');
                if t.len() > STDERR_KEEP_BYTES {
                    // drop whole lines from the front
                    let over = t.len() - STDERR_KEEP_BYTES;
                    let cut = t.as_bytes()[over..]
                        .iter()
                        .position(|&b| b == b'\n')
                        .map_or(t.len(), |i| over + i + 1);
                    t.drain(..cut);
                }
            }
        });
        Some(StderrDrain {
            text,
            reader: Some(reader),
        })
    }

    /// What was read so far.
    pub fn text(&self) -> String {
        self.text.lock().unwrap().clone()
    }

    /// The last `n` lines read so far.
    pub fn tail(&self, n: usize) -> String {
        let text = self.text();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(n)..].join("\n")
    }

    /// Everything kept, once the child has closed its stderr (call after it exited).
    pub fn finish(mut self) -> String {
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        self.text()
    }
}

/// Runs `command` to its end, stdout to null, stderr read all along ([`StderrDrain`]); killed
/// after `limit`, a guard against a hang (a named pipe opened for reading, a full pipe), not a
/// measurement. Its `stdout` is empty.
pub fn output_within(mut command: Command, limit: Duration) -> Output {
    let mut child = command
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = StderrDrain::start(&mut child).unwrap();
    let deadline = Instant::now() + limit;
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "{command:?} did not end within {limit:?}; its stderr ends:\n{}",
                stderr.tail(20)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Output {
        status,
        stdout: Vec::new(),
        stderr: stderr.finish().into_bytes(),
    }
}

/// `sesc simulate` into `dir/name`.
pub fn simulate(dir: &Path, name: &str, seed: u64, subject_seed: u64, postures: usize) -> PathBuf {
    let path = dir.join(name);
    let out = sesc()
        .args(["simulate", "--seed", &seed.to_string()])
        .args(["--subject-seed", &subject_seed.to_string()])
        .args(["--postures", &postures.to_string(), "-o"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    path
}

/// Waits until a connection to `socket` gets its hello: the file appears at `bind`, before the
/// daemon accepts, so its existence alone is not readiness (a client connecting then could be
/// refused). Err: why it never came (the child exited, or `limit` passed).
fn wait_for_hello(socket: &Path, child: &mut Child, limit: Duration) -> Result<(), String> {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return Err(format!("exited before listening: {status}"));
        }
        if let Ok(s) = UnixStream::connect(socket) {
            s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
            let mut line = String::new();
            let mut reader = BufReader::new(s);
            if reader.read_line(&mut line).is_ok()
                && serde_json::from_str::<Value>(&line).is_ok_and(|v| v["type"] == "hello")
            {
                // Hang up and wait for the daemon to close its side too, so that this probe no
                // longer counts against the test's own connections (`max_clients_per_uid`).
                let _ = reader.get_ref().shutdown(std::net::Shutdown::Write);
                let _ = std::io::copy(&mut reader, &mut std::io::sink());
                return Ok(());
            }
        }
        if Instant::now() >= deadline {
            return Err(format!(
                "never said hello on {} within {} s",
                socket.display(),
                limit.as_secs_f64()
            ));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The TCP ports process `pid` listens on: its socket inodes (`/proc/PID/fd`) matched against
/// the LISTEN entries of `/proc/net/tcp` and `tcp6`. Test daemons write `[web] enabled =
/// false` (the dashboard's default port is one for the machine, and test daemons run side by
/// side); this is how a test sees that they did.
pub fn tcp_listening_ports(pid: u32) -> Vec<u16> {
    let inodes: Vec<String> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .unwrap()
        .filter_map(|e| std::fs::read_link(e.ok()?.path()).ok())
        .filter_map(|l| {
            let l = l.to_string_lossy().into_owned();
            Some(l.strip_prefix("socket:[")?.strip_suffix(']')?.to_string())
        })
        .collect();
    let mut ports = Vec::new();
    for table in ["/proc/net/tcp", "/proc/net/tcp6"] {
        let Ok(text) = std::fs::read_to_string(table) else {
            continue;
        };
        for line in text.lines().skip(1) {
            // sl local_address rem_address st tx:rx tr:when retrnsmt uid timeout inode
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() > 9 && f[3] == "0A" && inodes.iter().any(|i| i == f[9]) {
                let port = f[1].rsplit(':').next().unwrap();
                ports.push(u16::from_str_radix(port, 16).unwrap());
            }
        }
    }
    ports
}

pub struct Daemon {
    pub child: Child,
    pub socket: PathBuf,
}

impl Daemon {
    /// Replays `recording` at `speed` with `server` (TOML lines) added to `[server]`.
    pub fn start(dir: &Path, recording: &Path, speed: f64, server: &str) -> Daemon {
        let socket = dir.join("sescd.sock");
        let config = dir.join("sescd.toml");
        std::fs::write(
            &config,
            format!(
                "[web]\nenabled = false\n[daemon]\nstate_dir = {:?}\n[server]\nsocket = {:?}\n{server}\n\
                 [source]\nkind = \"replay\"\nreplay_path = {:?}\nspeed = {speed}\n\
                 start_delay_s = 1.0\n",
                dir.join("state"),
                socket,
                recording
            ),
        )
        .unwrap();
        let mut daemon = daemon_command(&config, Some("warn"));
        daemon.stderr(Stdio::null());
        let child = spawn_until_hello(daemon, &socket);
        Daemon { child, socket }
    }

    /// The daemon's resident memory (VmRSS), in KiB.
    pub fn rss_kib(&self) -> u64 {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())).unwrap();
        status
            .lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
            .expect("VmRSS in /proc/PID/status")
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Checks that a good client got every tick of `com` (more than `min_ticks`): no `dropped`, times increasing, and the
/// steps between them one 15 Hz tick (the simulated skeleton has a few stalls, which are gaps
/// in the data, not in the delivery).
pub fn assert_every_tick(seen: &[Value], min_ticks: usize) {
    assert!(
        !seen.iter().any(|m| m["type"] == "dropped"),
        "the good client lost messages"
    );
    let ticks: Vec<f64> = seen
        .iter()
        .filter(|m| m["type"] == "com")
        .map(|m| m["t"].as_f64().unwrap())
        .collect();
    assert!(ticks.len() > min_ticks, "{} ticks", ticks.len());
    let steps: Vec<i64> = ticks
        .windows(2)
        .map(|w| ((w[1] - w[0]) * 15.0).round() as i64)
        .collect();
    assert!(steps.iter().all(|&s| s >= 1), "ticks out of order");
    let consecutive = steps.iter().filter(|&&s| s == 1).count();
    assert!(
        consecutive as f64 > 0.97 * steps.len() as f64,
        "{consecutive} of {} steps are one tick",
        steps.len()
    );
}

/// `kill -s sig` to the process.
pub fn signal(child: &Child, sig: &str) {
    let ok = Command::new("kill")
        .args(["-s", sig, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
}

/// A daemon's line-JSON client: connected once the daemon listens, its hello checked and kept;
/// requests get numbered ids.
pub struct Client {
    stream: UnixStream,
    reader: BufReader<UnixStream>,
    next_id: u64,
    pub hello: Value,
}

impl Client {
    pub fn connect(socket: &Path) -> Client {
        let stream = connect_when_listening(socket);
        stream
            .set_read_timeout(Some(Duration::from_secs(60)))
            .unwrap();
        let reader = BufReader::new(stream.try_clone().unwrap());
        let mut c = Client {
            stream,
            reader,
            next_id: 1,
            hello: Value::Null,
        };
        c.hello = c.recv().expect("hello");
        assert_eq!(c.hello["type"], "hello");
        c
    }

    /// The next message; None at the end of the connection.
    pub fn recv(&mut self) -> Option<Value> {
        let mut line = String::new();
        match self.reader.read_line(&mut line) {
            Ok(0) | Err(_) => None,
            Ok(_) => Some(
                serde_json::from_str(&line).unwrap_or_else(|e| panic!("bad line {line:?}: {e}")),
            ),
        }
    }

    pub fn send_raw(&mut self, bytes: &[u8]) {
        self.stream.write_all(bytes).unwrap();
    }

    /// Sends a request and returns its reply (stream messages before it are returned too).
    pub fn request(&mut self, mut req: Value) -> (Value, Vec<Value>) {
        let id = self.next_id;
        self.next_id += 1;
        req["id"] = json!(id);
        self.send_raw(format!("{req}\n").as_bytes());
        let mut others = Vec::new();
        loop {
            let m = self.recv().expect("connection closed before the reply");
            if m["type"] == "reply" && m["id"] == json!(id) {
                return (m, others);
            }
            others.push(m);
        }
    }

    pub fn subscribe(&mut self, streams: &[&str]) -> Vec<Value> {
        let (r, others) = self.request(json!({"cmd": "subscribe", "streams": streams}));
        assert_eq!(r["ok"], true, "{r}");
        others
    }

    /// Reads until `stop` says so or the connection ends; everything read.
    pub fn read_until(&mut self, mut stop: impl FnMut(&Value) -> bool) -> Vec<Value> {
        let mut all = Vec::new();
        while let Some(m) = self.recv() {
            let done = stop(&m);
            all.push(m);
            if done {
                break;
            }
        }
        all
    }

    /// Reads until `stop` says so; everything read. Panics if the connection ends first.
    pub fn wait_for(&mut self, mut stop: impl FnMut(&Value) -> bool) -> Vec<Value> {
        let mut all = Vec::new();
        while let Some(m) = self.recv() {
            let done = stop(&m);
            all.push(m);
            if done {
                return all;
            }
        }
        panic!("the connection closed first: {all:?}");
    }

    /// Waits for a `state` message saying `state`; everything read.
    pub fn wait_for_state(&mut self, state: &str) -> Vec<Value> {
        self.wait_for(|m| m["type"] == "state" && m["state"] == state)
    }

    /// The daemon's state, from `status`.
    pub fn state(&mut self) -> String {
        let (r, _) = self.request(json!({"cmd": "status"}));
        r["result"]["state"].as_str().unwrap().to_string()
    }
}
