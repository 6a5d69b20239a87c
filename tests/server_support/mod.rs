//! A real server on a real socket in a temporary directory, a fake pipeline answering commands,
//! and a blocking line client for the server tests; in `daemon`, the real `sesc` binary (daemon,
//! simulate, CLI runs) and its line client. Shared by several test binaries, each compiling it
//! separately and using only part of it: hence `allow(dead_code)`.
#![allow(dead_code)]

use std::io::{self, BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use sesc::protocol::{Command, Model, ProtocolError, ServerMessage};
use sesc::server::{bind, serve_with, Hub, ServeOptions};
use sesc::server::{CommandRequest, Publisher};

pub mod daemon;

pub const READ_TIMEOUT: Duration = Duration::from_secs(10);

pub fn com(t: f64) -> ServerMessage {
    ServerMessage::Com {
        t,
        com_m: [0.01, 0.02, 0.95],
        com_board_mm: [10.0, -20.0],
        model: Model::Sesc,
        literature: false,
        com_sd_mm: None,
        subject: Some("p017".into()),
        inferred: false,
    }
}

/// Answers like a pipeline would: status ok, start_calibration wrong_state, cancel_calibration
/// too late (after the command timeout), restart_calibration never (drops the reply).
pub fn fake_pipeline(rx: crossbeam_channel::Receiver<CommandRequest>) {
    for CommandRequest { command, reply } in rx {
        let answer: Result<Value, ProtocolError> = match command {
            Command::Status => Ok(json!({"state": "idle", "subject": null})),
            Command::StartCalibration => Err(ProtocolError::new(
                "wrong_state",
                "start_calibration: nobody on the board",
            )),
            Command::SelectSubject { subject } => Ok(json!({ "subject": subject })),
            Command::SetModel { model } => Ok(json!({ "model": model.name() })),
            Command::CancelCalibration => {
                std::thread::spawn(move || {
                    std::thread::sleep(Duration::from_secs(1));
                    let _ = reply.send(Ok(Value::Null));
                });
                continue;
            }
            Command::RestartCalibration => {
                drop(reply);
                continue;
            }
            Command::StartRecording
            | Command::StopRecording
            | Command::Tare
            | Command::AssessStart { .. }
            | Command::AssessConfirm
            | Command::AssessCancel
            | Command::AssessStatus => Ok(Value::Null),
            Command::CreateSubject {
                subject,
                height_m,
                mass_kg,
                sex,
            } => Ok(
                json!({ "subject": subject, "height_m": height_m, "mass_kg": mass_kg, "sex": sex }),
            ),
            Command::DeleteSubject { subject } | Command::Identifications { subject } => {
                Ok(json!({ "subject": subject }))
            }
        };
        let _ = reply.send(answer);
    }
}

pub struct TestServer {
    pub dir: tempfile::TempDir,
    pub path: PathBuf,
    pub hub: Arc<Hub>,
    stop: tokio::sync::watch::Sender<bool>,
    server: Option<JoinHandle<io::Result<()>>>,
}

pub fn test_options() -> ServeOptions {
    ServeOptions {
        command_timeout: Duration::from_millis(300),
        ..ServeOptions::default()
    }
}

impl TestServer {
    pub fn start() -> TestServer {
        TestServer::start_with(1024, test_options())
    }

    pub fn start_with(capacity: usize, options: ServeOptions) -> TestServer {
        let (tx, rx) = crossbeam_channel::bounded(16);
        std::thread::spawn(move || fake_pipeline(rx));
        TestServer::start_with_commands(capacity, options, tx)
    }

    /// With the caller's command channel (the fake pipeline is not started).
    pub fn start_with_commands(
        capacity: usize,
        options: ServeOptions,
        commands: crossbeam_channel::Sender<CommandRequest>,
    ) -> TestServer {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run").join("sescd.sock");
        let hub = Arc::new(Hub::new(capacity));
        let listener = bind(&path, 0o660).unwrap();
        let (stop, shutdown) = tokio::sync::watch::channel(false);
        let server_hub = Arc::clone(&hub);
        let server = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(2)
                .enable_all()
                .build()
                .unwrap();
            rt.block_on(serve_with(
                listener, server_hub, commands, shutdown, options,
            ))
        });
        TestServer {
            dir,
            path,
            hub,
            stop,
            server: Some(server),
        }
    }

    pub fn connect(&self) -> TestClient {
        TestClient::connect(&self.path)
    }

    pub fn publish(&self, msg: &ServerMessage) {
        self.hub.publish(msg)
    }

    /// Waits until the hub has `n` clients.
    pub fn wait_clients(&self, n: usize) {
        wait_until(|| self.hub.clients() == n, &format!("{n} clients"));
    }

    /// Asks for shutdown; `serve`'s result and how long it took to return.
    pub fn shutdown(&mut self) -> (io::Result<()>, Duration) {
        let t0 = Instant::now();
        let _ = self.stop.send(true);
        let handle = self.server.take().expect("shut down twice");
        wait_until(|| handle.is_finished(), "serve to return");
        (handle.join().unwrap(), t0.elapsed())
    }
}

impl Drop for TestServer {
    fn drop(&mut self) {
        let _ = self.stop.send(true);
        if let Some(h) = self.server.take() {
            let _ = h.join();
        }
    }
}

pub fn wait_until(mut cond: impl FnMut() -> bool, what: &str) {
    let t0 = Instant::now();
    while !cond() {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "timed out waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// A blocking line client.
pub struct TestClient {
    pub reader: BufReader<UnixStream>,
    pub writer: UnixStream,
}

impl TestClient {
    pub fn connect(path: &std::path::Path) -> TestClient {
        let stream = connect_when_listening(path);
        stream.set_read_timeout(Some(READ_TIMEOUT)).unwrap();
        TestClient {
            writer: stream.try_clone().unwrap(),
            reader: BufReader::new(stream),
        }
    }

    /// Connects and checks the hello.
    pub fn connect_hello(path: &std::path::Path) -> (TestClient, Value) {
        let mut c = TestClient::connect(path);
        let hello = c.next().expect("a hello");
        assert_eq!(hello["type"], "hello", "{hello}");
        (c, hello)
    }

    /// Connects and returns the first line, a hello or (refused) a bye.
    pub fn connect_hello_or_bye(path: &std::path::Path) -> (TestClient, Value) {
        let mut c = TestClient::connect(path);
        let first = c.next().expect("a hello or a bye");
        assert!(
            first["type"] == "hello" || first["type"] == "bye",
            "{first}"
        );
        (c, first)
    }

    pub fn send_raw(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.writer.write_all(bytes)
    }

    pub fn send(&mut self, request: Value) {
        let mut line = request.to_string();
        line.push('\n');
        self.writer.write_all(line.as_bytes()).unwrap();
    }

    /// The next line as JSON; None at the end of the connection (EOF, or a reset after the
    /// daemon closed with our unread input).
    pub fn next(&mut self) -> Option<Value> {
        let mut line = String::new();
        match self.reader.read_line(&mut line) {
            Ok(0) => None,
            Ok(_) => Some(serde_json::from_str(&line).unwrap_or_else(|e| {
                panic!("not a JSON line ({e}): {line:?}");
            })),
            Err(e) if e.kind() == io::ErrorKind::ConnectionReset => None,
            Err(e) => panic!("read failed: {e}"),
        }
    }

    /// Reads up to the reply with this id; returns it and the messages before it.
    pub fn reply(&mut self, id: i64) -> (Value, Vec<Value>) {
        let mut before = Vec::new();
        loop {
            let v = self.next().expect("the connection closed before the reply");
            if v["type"] == "reply" && v["id"] == json!(id) {
                return (v, before);
            }
            before.push(v);
        }
    }

    pub fn request(&mut self, request: Value) -> Value {
        let id = request["id"].as_i64().expect("an integer id");
        self.send(request);
        self.reply(id).0
    }
}

/// Connects, retrying while the daemon is between creating its socket file and listening on it
/// (or a stale file from a killed daemon is still there): the file's existence is not readiness.
pub fn connect_when_listening(socket: &std::path::Path) -> UnixStream {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        match UnixStream::connect(socket) {
            Ok(s) => return s,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::ConnectionRefused | std::io::ErrorKind::NotFound
                ) && Instant::now() < deadline =>
            {
                std::thread::sleep(Duration::from_millis(20))
            }
            Err(e) => panic!("{}: {e}", socket.display()),
        }
    }
}
