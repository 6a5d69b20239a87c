//! `sesc watch` and `sesc ctl`: clients of the daemon's socket (docs/protocol.md).

use std::io::{self, BufRead, BufReader, IsTerminal, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde_json::Value;

use sesc::protocol::{
    posture_progress, CommandName, Request, RequestLine, ServerMessage, Stream, PROTOCOL_NAME,
    PROTOCOL_VERSION,
};
use sesc::server::DEFAULT_SOCKET;

use super::CliResult;

/// The environment variable naming the daemon's socket.
const SOCKET_ENV: &str = "SESC_SOCKET";

#[derive(clap::Args, Debug)]
#[command(
    after_help = "The socket is --socket, else $SESC_SOCKET, else /run/sescd/sescd.sock.\n\
By default one status line (state, subject, model, CoM, calibration progress), updated in place \
on a terminal; state changes and accepted postures are printed above it as lines of their own. \
When stdout is not a terminal, the status is printed at most once per second and on every state \
change. --streams prints every message of those streams as a line instead:\n  \
com     t=12.400 s  sesc    CoM x=  +12.3 y=  -45.6 mm  p017\n  \
state   t=12.400 s  tracking  subject p017, model sesc\n\
--json prints every line the daemon sends, as sent (hello, replies, messages, dropped, bye). \
See docs/protocol.md."
)]
pub struct WatchArgs {
    /// The daemon's socket.
    #[arg(long, value_name = "PATH")]
    pub socket: Option<PathBuf>,
    /// Print every message of these streams as a line (comma-separated: com, cop, state,
    /// posture, quality, raw) instead of the one-line status.
    #[arg(long, alias = "stream", value_name = "LIST", value_delimiter = ',',
          value_parser = parse_stream)]
    pub streams: Option<Vec<Stream>>,
    /// Print the raw JSON lines instead of the human form.
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args, Debug)]
#[command(
    after_help = "Examples:\n  sesc ctl status\n  sesc ctl select_subject p017\n  \
sesc ctl set_model winter\n  sesc ctl create_subject p018 --height-m 1.72 --mass-kg 64.5 --sex f\n\
The reply's result is printed as JSON; an error reply is reported and \
the exit status is 2."
)]
pub struct CtlArgs {
    /// The daemon's socket.
    #[arg(long, value_name = "PATH")]
    pub socket: Option<PathBuf>,
    /// Print the reply line as sent.
    #[arg(long)]
    pub json: bool,
    /// Present the control token in this file first (for a user whose credentials give only
    /// read access; docs/protocol.md, Roles).
    #[arg(long, value_name = "PATH")]
    pub token_file: Option<PathBuf>,
    /// The command.
    #[arg(value_parser = parse_command, value_name = "COMMAND",
          help = command_help())]
    pub command: CommandName,
    /// Its argument (select_subject: the subject's id; set_model: sesc, winter or deleva).
    pub arg: Option<String>,
    /// create_subject: the subject's height in metres (0.5–2.5; the literature tables scale
    /// by it).
    #[arg(long, value_name = "M")]
    pub height_m: Option<f64>,
    /// create_subject: the subject's mass in kilograms (10–300).
    #[arg(long, value_name = "KG")]
    pub mass_kg: Option<f64>,
    /// create_subject: the subject's sex, f or m (chooses de Leva's table).
    #[arg(long, value_name = "f|m")]
    pub sex: Option<String>,
}

/// The request `sesc ctl` sends: `create_subject` with its optional fields, checked by the
/// protocol's own parser (as the daemon will), before any connection.
fn ctl_request(args: &CtlArgs) -> Result<Request, String> {
    let name = args.command.name();
    let refuse = |e: sesc::protocol::ProtocolError| format!("{name}: {}: {}", e.code, e.message);
    let fields = [
        ("height_m", args.height_m.map(Value::from)),
        ("mass_kg", args.mass_kg.map(Value::from)),
        ("sex", args.sex.clone().map(Value::from)),
    ];
    if args.command != CommandName::CreateSubject {
        if let Some((key, _)) = fields.iter().find(|(_, v)| v.is_some()) {
            return Err(format!(
                "{name}: --{} is for create_subject only",
                key.replace('_', "-")
            ));
        }
        return Request::from_parts(args.command, args.arg.as_deref()).map_err(refuse);
    }
    // the id's own refusal (missing, bad characters) first, as for the other commands
    Request::from_parts(args.command, args.arg.as_deref()).map_err(refuse)?;
    let mut obj = serde_json::Map::new();
    obj.insert("cmd".into(), Value::from(name));
    obj.insert("subject".into(), Value::from(args.arg.clone()));
    for (key, v) in fields {
        if let Some(v) = v {
            obj.insert(key.into(), v);
        }
    }
    sesc::protocol::parse_request(&Value::Object(obj).to_string())
        .1
        .map_err(refuse)
}

fn parse_stream(s: &str) -> Result<Stream, String> {
    Stream::from_name(s.trim()).ok_or_else(|| {
        let names: Vec<&str> = Stream::ALL.iter().map(|s| s.name()).collect();
        format!("unknown stream \"{s}\"; streams are {}", names.join(", "))
    })
}

/// The commands `sesc ctl` sends: the protocol's, but the subscriptions (`sesc watch`'s).
fn ctl_commands() -> impl Iterator<Item = CommandName> {
    CommandName::ALL.into_iter().filter(|c| {
        !matches!(
            c,
            CommandName::Subscribe | CommandName::Unsubscribe | CommandName::Auth
        )
    })
}

fn parse_command(s: &str) -> Result<CommandName, String> {
    CommandName::from_name(s)
        .filter(|c| ctl_commands().any(|x| x == *c))
        .ok_or_else(|| {
            let names: Vec<&str> = ctl_commands().map(CommandName::name).collect();
            format!("unknown command \"{s}\"; commands are {}", names.join(", "))
        })
}

fn command_help() -> String {
    let lines: Vec<String> = ctl_commands()
        .map(|c| format!("{}: {}", c.name(), c.help()))
        .collect();
    format!("The command: {}", lines.join("; "))
}

fn socket_path(arg: Option<PathBuf>) -> PathBuf {
    arg.or_else(|| std::env::var_os(SOCKET_ENV).map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from(DEFAULT_SOCKET))
}

/// A connection after the hello.
struct Connection {
    reader: BufReader<UnixStream>,
    writer: UnixStream,
    path: PathBuf,
    line: String,
}

impl Connection {
    fn open(path: &Path) -> CliResult<(Connection, String, ServerMessage)> {
        let stream = UnixStream::connect(path).map_err(|e| -> Box<dyn std::error::Error> {
            match e.kind() {
                io::ErrorKind::NotFound | io::ErrorKind::ConnectionRefused => format!(
                    "no daemon listening on {}: is sescd running?",
                    path.display()
                )
                .into(),
                io::ErrorKind::PermissionDenied => format!(
                    "{}: permission denied (the socket is for its owner and group)",
                    path.display()
                )
                .into(),
                _ => format!("{}: cannot connect: {e}", path.display()).into(),
            }
        })?;
        let writer = stream.try_clone()?;
        let mut c = Connection {
            reader: BufReader::new(stream),
            writer,
            path: path.to_path_buf(),
            line: String::new(),
        };
        let Some((raw, first)) = c.next()? else {
            return Err(format!("{}: the daemon closed the connection", path.display()).into());
        };
        match &first {
            ServerMessage::Hello {
                protocol, version, ..
            } if protocol == PROTOCOL_NAME && *version == PROTOCOL_VERSION => {}
            ServerMessage::Hello {
                protocol, version, ..
            } => {
                return Err(format!(
                    "{}: the daemon speaks {protocol} v{version}, this sesc speaks \
                     {PROTOCOL_NAME} v{PROTOCOL_VERSION}",
                    path.display()
                )
                .into())
            }
            ServerMessage::Bye { reason } => {
                return Err(format!(
                    "{}: the daemon refused the connection: {reason}",
                    path.display()
                )
                .into())
            }
            other => {
                return Err(format!(
                    "{}: expected a hello first, got {}",
                    path.display(),
                    other.to_line()
                )
                .into())
            }
        }
        Ok((c, raw, first))
    }

    /// The next line, raw and parsed; None at the end. Lines of an unknown type (a newer
    /// daemon) are skipped.
    fn next(&mut self) -> CliResult<Option<(String, ServerMessage)>> {
        loop {
            self.line.clear();
            let n = match self.reader.read_line(&mut self.line) {
                Ok(n) => n,
                Err(e) if e.kind() == io::ErrorKind::ConnectionReset => 0,
                Err(e) => return Err(format!("{}: {e}", self.path.display()).into()),
            };
            if n == 0 {
                return Ok(None);
            }
            let raw = self.line.trim_end_matches(['\n', '\r']).to_string();
            match serde_json::from_str::<ServerMessage>(&raw) {
                Ok(m) => return Ok(Some((raw, m))),
                Err(e) => tracing::debug!("skipping a line this sesc does not know ({e}): {raw}"),
            }
        }
    }

    fn send(&mut self, id: u64, request: Request) -> CliResult<()> {
        let mut line = RequestLine {
            id: Value::from(id),
            request,
        }
        .to_line();
        line.push('\n');
        self.writer
            .write_all(line.as_bytes())
            .map_err(|e| format!("{}: {e}", self.path.display()).into())
    }
}

/// Writes one line to stdout; a closed pipe (`| head`) ends quietly.
fn emit(out: &mut impl Write, line: &str) -> io::Result<bool> {
    match writeln!(out, "{line}").and_then(|()| out.flush()) {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => Ok(false),
        Err(e) => Err(e),
    }
}

fn opt<T: std::fmt::Display>(v: &Option<T>) -> String {
    v.as_ref().map_or("-".to_string(), |v| v.to_string())
}

/// The human form of one message (None: nothing to show).
fn human(m: &ServerMessage) -> Option<String> {
    Some(match m {
        ServerMessage::Hello {
            protocol,
            version,
            daemon,
            streams,
            state,
            role,
        } => {
            let streams: Vec<&str> = streams.iter().map(|s| s.name()).collect();
            format!(
                "connected to sescd {daemon} ({protocol} protocol v{version}), state {}; \
                 streams {}; this connection: {}",
                json_name(state),
                streams.join(", "),
                role.name()
            )
        }
        ServerMessage::Com {
            t,
            com_board_mm,
            model,
            literature,
            subject,
            ..
        } => format!(
            "com     t={t:.3} s  {:<7} CoM x={:+7.1} y={:+7.1} mm{}{}",
            model.name(),
            com_board_mm[0],
            com_board_mm[1],
            if *literature { "  [literature]" } else { "" },
            subject.as_ref().map_or(String::new(), |s| format!("  {s}")),
        ),
        ServerMessage::Cop {
            t,
            cop_board_mm,
            load_kg,
        } => format!(
            "cop     t={t:.3} s  CoP {}  load {} kg",
            cop_board_mm.map_or("-".to_string(), |c| format!(
                "x={:+7.1} y={:+7.1} mm",
                c[0], c[1]
            )),
            load_kg.map_or("-".to_string(), |l| format!("{l:.1}")),
        ),
        ServerMessage::State {
            t,
            state,
            subject,
            model,
            detail,
        } => format!(
            "state   t={t:.3} s  {}  subject {}, model {}{}",
            json_name(state),
            opt(subject),
            model.map_or("-", |m| m.name()),
            detail.as_ref().map_or(String::new(), |d| format!(": {d}")),
        ),
        ServerMessage::Assessment {
            t,
            event,
            kind,
            trial,
            trials,
            condition,
            phase,
            remaining_s,
            text,
            result,
            id,
            ..
        } => {
            let what = match (event, phase, text, result) {
                (sesc::protocol::AssessmentEvent::Stored, _, _, _) => {
                    format!(
                        "stored: assessment {}",
                        id.map_or("?".into(), |i| i.to_string())
                    )
                }
                (_, _, _, Some(r)) => format!(
                    "finished: {} measures, {} not computed",
                    r.measures.values.len(),
                    r.measures.errors.len()
                ),
                (_, Some(p), _, _) => format!(
                    "{}{}",
                    json_name(p),
                    remaining_s.map_or(String::new(), |r| format!(" for {r:.0} s"))
                ),
                (_, _, Some(text), _) => format!("{}: {text}", json_name(event)),
                _ => json_name(event),
            };
            format!(
                "assess  t={t:.3} s  {} trial {}/{trials} {}  {what}",
                kind.name(),
                trial + 1,
                condition.map_or(String::new(), |c| c.key()),
            )
        }
        ServerMessage::Posture {
            t,
            index,
            mean_cop_mm,
            mean_load_kg,
            accepted,
            target,
            min_postures,
            ..
        } => format!(
            "posture t={t:.3} s  #{index} accepted: {}  CoP x={:+.1} y={:+.1} mm, \
             load {mean_load_kg:.1} kg",
            posture_progress(*accepted, *target, *min_postures, None, None, false),
            mean_cop_mm[0],
            mean_cop_mm[1]
        ),
        ServerMessage::Quality {
            t,
            accepted,
            target,
            min_postures,
            condition_number,
            suggestion,
            predicted_rmse_mm,
            predicted_rmse_range_mm,
            complete,
            ..
        } => format!(
            "quality t={t:.3} s  {}, cond {}{}",
            posture_progress(
                *accepted,
                *target,
                *min_postures,
                *predicted_rmse_mm,
                *predicted_rmse_range_mm,
                *complete,
            ),
            condition_number.map_or("-".to_string(), |c| format!("{c:.1}")),
            suggestion
                .as_ref()
                .map_or(String::new(), |s| format!("; next: {s}")),
        ),
        ServerMessage::Raw { source, t, .. } => format!("raw     t={t:.3} s  {source}"),
        ServerMessage::Dropped { count } => {
            format!("(dropped {count} messages: this client reads too slowly)")
        }
        ServerMessage::Reply {
            ok: false, error, ..
        } => format!(
            "error: {}",
            error
                .as_ref()
                .map_or("?".to_string(), |e| format!("{}: {}", e.code, e.message))
        ),
        ServerMessage::Reply { .. } => return None,
        ServerMessage::Bye { reason } => format!("daemon closed the connection: {reason}"),
    })
}

/// A unit enum's wire name (`subject_present`).
fn json_name<T: serde::Serialize>(v: &T) -> String {
    match serde_json::to_value(v) {
        Ok(Value::String(s)) => s,
        _ => "?".to_string(),
    }
}

/// The streams the status line is made of.
const STATUS_STREAMS: [Stream; 4] = [Stream::Com, Stream::State, Stream::Posture, Stream::Quality];

/// On a pipe or file, the status is written at most this often (and on every state change).
const STATUS_INTERVAL: Duration = Duration::from_secs(1);

/// The one-line status: what the latest messages say.
#[derive(Default)]
struct Status {
    state: String,
    subject: Option<String>,
    model: Option<String>,
    com: Option<String>,
    progress: Option<String>,
}

impl Status {
    /// Takes in a message; true when it changed the state.
    fn update(&mut self, m: &ServerMessage) -> bool {
        match m {
            ServerMessage::Hello { state, .. } => self.state = json_name(state),
            ServerMessage::State {
                state,
                subject,
                model,
                ..
            } => {
                let state = json_name(state);
                let changed = state != self.state;
                self.state = state;
                self.subject.clone_from(subject);
                self.model = model.map(|m| m.name().to_string());
                if self.state != "calibrating" {
                    self.progress = None;
                }
                if self.state == "idle" {
                    self.com = None;
                }
                return changed;
            }
            ServerMessage::Com {
                t,
                com_board_mm,
                literature,
                ..
            } => {
                self.com = Some(format!(
                    "t={t:.1} s  CoM x={:+7.1} y={:+7.1} mm{}",
                    com_board_mm[0],
                    com_board_mm[1],
                    if *literature { " (literature)" } else { "" }
                ))
            }
            ServerMessage::Quality {
                accepted,
                target,
                min_postures,
                condition_number,
                suggestion,
                predicted_rmse_mm,
                predicted_rmse_range_mm,
                complete,
                ..
            } => {
                self.progress = Some(format!(
                    "{}, cond {}{}",
                    posture_progress(
                        *accepted,
                        *target,
                        *min_postures,
                        *predicted_rmse_mm,
                        *predicted_rmse_range_mm,
                        *complete,
                    ),
                    condition_number.map_or("-".to_string(), |c| format!("{c:.1}")),
                    suggestion
                        .as_ref()
                        .map_or(String::new(), |s| format!("; next: {s}"))
                ))
            }
            _ => {}
        }
        false
    }

    fn line(&self) -> String {
        let mut parts = vec![if self.state.is_empty() {
            "-".to_string()
        } else {
            self.state.clone()
        }];
        parts.push(format!("subject {}", opt(&self.subject)));
        parts.push(format!("model {}", self.model.as_deref().unwrap_or("-")));
        parts.extend(self.com.clone());
        parts.extend(self.progress.clone());
        parts.join("  ")
    }
}

/// Lines that stay in the scroll-back in status mode: state changes, postures, the end.
fn status_event(m: &ServerMessage) -> Option<String> {
    match m {
        ServerMessage::State { .. }
        | ServerMessage::Posture { .. }
        | ServerMessage::Dropped { .. }
        | ServerMessage::Bye { .. }
        | ServerMessage::Reply { ok: false, .. } => human(m),
        _ => None,
    }
}

/// Writes the status: in place on a terminal (carriage return, clear to the end of the line),
/// else as a line.
fn write_status(out: &mut impl Write, line: &str, terminal: bool) -> io::Result<bool> {
    let written = if terminal {
        write!(out, "\r{line}\x1b[K").and_then(|()| out.flush())
    } else {
        writeln!(out, "{line}").and_then(|()| out.flush())
    };
    match written {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => Ok(false),
        Err(e) => Err(e),
    }
}

pub fn run_watch(args: WatchArgs) -> CliResult<()> {
    let path = socket_path(args.socket);
    let (mut conn, raw, hello) = Connection::open(&path)?;
    let stdout = io::stdout();
    let terminal = stdout.is_terminal();
    let mut out = stdout.lock();
    let lines_mode = args.json || args.streams.is_some();
    let show = |out: &mut io::StdoutLock, raw: &str, m: &ServerMessage| -> io::Result<bool> {
        if args.json {
            emit(out, raw)
        } else {
            human(m).map_or(Ok(true), |l| emit(out, &l))
        }
    };
    if !show(&mut out, &raw, &hello)? {
        return Ok(());
    }
    let mut streams = args
        .streams
        .clone()
        .unwrap_or_else(|| STATUS_STREAMS.to_vec());
    streams.sort();
    streams.dedup();
    conn.send(1, Request::Subscribe { streams })?;
    let mut status = StatusView {
        status: Status::default(),
        written: None,
    };
    status.status.update(&hello);
    while let Some((raw, m)) = conn.next()? {
        if let ServerMessage::Reply {
            id,
            ok: false,
            error,
            ..
        } = &m
        {
            if *id == 1 {
                let e = error
                    .as_ref()
                    .map_or("?".to_string(), |e| e.message.clone());
                return Err(format!("{}: subscribe refused: {e}", path.display()).into());
            }
        }
        if lines_mode {
            if !show(&mut out, &raw, &m)? {
                return Ok(());
            }
        } else if !status.show(&mut out, &m, terminal)? {
            return Ok(());
        }
        if matches!(m, ServerMessage::Bye { .. }) {
            break;
        }
    }
    if !lines_mode && terminal {
        let _ = writeln!(out);
    }
    Ok(())
}

/// Sends `auth` with the token in `file` (request id 0) and waits for its reply.
fn authenticate(conn: &mut Connection, file: &Path) -> CliResult<()> {
    let token = sesc::server::Token::from_file(file).map_err(|e| format!("--token-file: {e}"))?;
    conn.send(
        0,
        Request::Auth {
            token: token.expose().to_string(),
        },
    )?;
    while let Some((_, m)) = conn.next()? {
        match m {
            ServerMessage::Reply { id, ok: true, .. } if id == 0 => return Ok(()),
            ServerMessage::Reply { id, error, .. } if id == 0 => {
                let why = error.map_or("refused".to_string(), |e| e.message);
                return Err(format!("{}: {why}", file.display()).into());
            }
            ServerMessage::Bye { reason } => {
                return Err(format!("the daemon closed the connection: {reason}").into())
            }
            _ => {}
        }
    }
    Err("the daemon closed the connection before answering auth".into())
}

/// The status line and when it was last written.
struct StatusView {
    status: Status,
    written: Option<(Instant, String)>,
}

impl StatusView {
    /// Takes in a message and writes what it changes; false when stdout closed.
    fn show(
        &mut self,
        out: &mut impl Write,
        m: &ServerMessage,
        terminal: bool,
    ) -> io::Result<bool> {
        let state_changed = self.status.update(m);
        if let Some(event) = status_event(m) {
            // above the status line: clear it, print the event, redraw below
            let event = if terminal {
                format!("\r\x1b[K{event}")
            } else {
                event
            };
            if !emit(out, &event)? {
                return Ok(false);
            }
            if terminal {
                self.written = None;
            }
        }
        let line = self.status.line();
        let due = match &self.written {
            None => true,
            Some((_, last)) if *last == line => false,
            // a terminal redraws in place, at most 10 times a second
            Some((at, _)) if terminal => at.elapsed() >= Duration::from_millis(100),
            Some((at, _)) => state_changed || at.elapsed() >= STATUS_INTERVAL,
        };
        if !due || matches!(m, ServerMessage::Bye { .. }) {
            return Ok(true);
        }
        self.written = Some((Instant::now(), line.clone()));
        write_status(out, &line, terminal)
    }
}

pub fn run_ctl(args: CtlArgs) -> CliResult<()> {
    let name = args.command.name();
    let request = ctl_request(&args)?;
    let path = socket_path(args.socket);
    let (mut conn, _, _) = Connection::open(&path)?;
    conn.reader
        .get_ref()
        .set_read_timeout(Some(Duration::from_secs(10)))?;
    if let Some(file) = &args.token_file {
        authenticate(&mut conn, file)?;
    }
    conn.send(1, request)?;
    while let Some((raw, m)) = conn.next()? {
        match m {
            ServerMessage::Reply {
                id,
                ok,
                result,
                error,
                ..
            } if id == 1 => {
                let mut out = io::stdout().lock();
                if args.json {
                    emit(&mut out, &raw)?;
                } else if ok {
                    let shown = match result {
                        None | Some(Value::Null) => "ok".to_string(),
                        Some(v) => serde_json::to_string_pretty(&v)?,
                    };
                    emit(&mut out, &shown)?;
                }
                return match (ok, error) {
                    (true, _) => Ok(()),
                    (false, Some(e)) => Err(format!("{name}: {}: {}", e.code, e.message).into()),
                    (false, None) => Err(format!("{name}: refused").into()),
                };
            }
            ServerMessage::Bye { reason } => {
                return Err(format!(
                    "{}: the daemon closed the connection: {reason}",
                    path.display()
                )
                .into())
            }
            _ => {}
        }
    }
    Err(format!(
        "{}: the daemon closed the connection without a reply",
        path.display()
    )
    .into())
}
