//! The accept loop and one reader and one writer per connection.
//!
//! The reader parses request lines and answers them; replies go to the writer through a small
//! per-connection channel. The writer writes the hello, then replies and `bye`s first and the
//! client's hub queue otherwise. Nothing outside a connection ever awaits its socket.

use std::collections::VecDeque;
use std::io;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use crossbeam_channel::{Sender, TrySendError};
use serde_json::Value;
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::unix::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::UnixStream;
use tokio::sync::{mpsc, oneshot, watch};
use tokio::task::JoinSet;

use super::api::CommandRequest;
use super::hub::{Client, Hub, Queued};
use crate::protocol::{
    parse_request, ProtocolError, Request, ServerMessage, Stream, MAX_REQUEST_BYTES, PROTOCOL_NAME,
    PROTOCOL_VERSION,
};

/// Replies waiting for a connection's writer; a client sending requests without reading
/// replies only stalls its own reader.
const CONTROL_CAPACITY: usize = 32;
/// How long a `bye` may take to write before the connection is closed anyway.
const BYE_TIMEOUT: Duration = Duration::from_secs(1);
/// After a fatal line, input is discarded this long (or until the client closes) so that the
/// client can read the `bye` before the close resets the connection.
const DRAIN_AFTER_BYE: Duration = Duration::from_millis(500);

/// Tunables of [`serve_with`]; [`ServerConfig`](super::ServerConfig) builds them from the
/// daemon's configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct ServeOptions {
    /// A forwarded command without an answer for this long gets the error reply `timeout`.
    pub command_timeout: Duration,
    /// A client that accepts no bytes for this long is disconnected.
    pub write_timeout: Duration,
    /// Connections beyond this get a `bye` and are closed.
    pub max_clients: usize,
    /// On shutdown, connections still open after this are aborted.
    pub shutdown_grace: Duration,
}

impl Default for ServeOptions {
    fn default() -> ServeOptions {
        ServeOptions {
            command_timeout: Duration::from_secs(2),
            write_timeout: Duration::from_secs(10),
            max_clients: 64,
            shutdown_grace: Duration::from_secs(2),
        }
    }
}

/// [`serve_with`] with the default options.
pub async fn serve(
    listener: std::os::unix::net::UnixListener,
    hub: Arc<Hub>,
    commands: Sender<CommandRequest>,
    shutdown: watch::Receiver<bool>,
) -> io::Result<()> {
    serve_with(listener, hub, commands, shutdown, ServeOptions::default()).await
}

/// Accepts connections on `listener` (from [`bind`](super::bind)) until `shutdown` becomes true
/// (or its sender is dropped), then says `bye` to every client, closes the connections, removes
/// the socket file and returns. Must run on a tokio runtime with I/O and time enabled.
///
/// Commands other than `subscribe`/`unsubscribe` are forwarded with `try_send` on `commands`;
/// their replies are awaited at most `options.command_timeout`.
pub async fn serve_with(
    listener: std::os::unix::net::UnixListener,
    hub: Arc<Hub>,
    commands: Sender<CommandRequest>,
    mut shutdown: watch::Receiver<bool>,
    options: ServeOptions,
) -> io::Result<()> {
    listener.set_nonblocking(true)?;
    let path: Option<PathBuf> = listener
        .local_addr()
        .ok()
        .and_then(|a| a.as_pathname().map(|p| p.to_path_buf()));
    let listener = tokio::net::UnixListener::from_std(listener)?;
    let options = Arc::new(options);
    let mut tasks = JoinSet::new();
    loop {
        tokio::select! {
            _ = shutdown_requested(&mut shutdown) => break,
            accepted = listener.accept() => match accepted {
                Ok((stream, _)) => {
                    if hub.clients() >= options.max_clients {
                        tracing::warn!("refusing a client: {} connected", hub.clients());
                        let reason = format!("too many clients ({} connected)", hub.clients());
                        tasks.spawn(refuse(stream, reason));
                    } else {
                        tasks.spawn(connection(
                            stream,
                            Arc::clone(&hub),
                            commands.clone(),
                            shutdown.clone(),
                            Arc::clone(&options),
                        ));
                    }
                }
                Err(e) => {
                    // EMFILE and the like: wait instead of spinning.
                    tracing::warn!("accept failed: {e}");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            },
            Some(_) = tasks.join_next(), if !tasks.is_empty() => {}
        }
    }
    drop(listener);
    if let Some(p) = &path {
        if let Err(e) = std::fs::remove_file(p) {
            tracing::debug!("{}: cannot remove the socket: {e}", p.display());
        }
    }
    let drained = tokio::time::timeout(options.shutdown_grace, async {
        while tasks.join_next().await.is_some() {}
    })
    .await;
    if drained.is_err() {
        tracing::warn!(
            "{} connections still open after the shutdown grace: aborted",
            tasks.len()
        );
        tasks.shutdown().await;
    }
    Ok(())
}

/// Resolves when shutdown is asked for (true), or when nobody can ask any more.
async fn shutdown_requested(shutdown: &mut watch::Receiver<bool>) {
    let _ = shutdown.wait_for(|stop| *stop).await;
}

/// Whether shutdown was asked for (or can no longer be), without waiting: the tokio cooperative
/// budget can make `wait_for` pending even when it would be ready.
fn stopping(shutdown: &watch::Receiver<bool>) -> bool {
    *shutdown.borrow() || shutdown.has_changed().is_err()
}

async fn refuse(mut stream: UnixStream, reason: String) {
    let mut line = ServerMessage::Bye { reason }.to_line();
    line.push('\n');
    let _ = tokio::time::timeout(BYE_TIMEOUT, stream.write_all(line.as_bytes())).await;
    let _ = stream.shutdown().await;
}

/// The writer task dies with its connection (aborted at the end of the shutdown grace).
struct AbortOnDrop(tokio::task::JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// What the reader hands to the writer.
enum Control {
    Line(String),
    /// Applied by the writer just before it writes the reply: once the client reads the reply
    /// the change is in effect, messages of an added stream come after the reply, and nothing
    /// of a removed stream follows it.
    Subscribe(Value, Vec<Stream>),
    Unsubscribe(Value, Vec<Stream>),
    Bye(String),
}

async fn connection(
    stream: UnixStream,
    hub: Arc<Hub>,
    commands: Sender<CommandRequest>,
    shutdown: watch::Receiver<bool>,
    options: Arc<ServeOptions>,
) {
    let registration = hub.register();
    let client = Arc::clone(&registration.client);
    tracing::debug!("client {} connected", client.id);
    let hello = ServerMessage::Hello {
        protocol: PROTOCOL_NAME.to_string(),
        version: PROTOCOL_VERSION,
        daemon: env!("CARGO_PKG_VERSION").to_string(),
        streams: Stream::ALL.to_vec(),
        state: hub.current_state(),
    }
    .to_line();
    let (rd, wr) = stream.into_split();
    let (control_tx, control_rx) = mpsc::channel(CONTROL_CAPACITY);
    let mut writer = AbortOnDrop(tokio::spawn(write_loop(
        wr,
        hello,
        Arc::clone(&client),
        control_rx,
        shutdown.clone(),
        options.write_timeout,
    )));
    read_loop(rd, &client, &control_tx, &commands, shutdown, &options).await;
    drop(control_tx);
    let _ = (&mut writer.0).await;
    tracing::debug!("client {} disconnected", client.id);
    drop(registration);
}

async fn read_loop(
    rd: OwnedReadHalf,
    client: &Client,
    out: &mpsc::Sender<Control>,
    commands: &Sender<CommandRequest>,
    mut shutdown: watch::Receiver<bool>,
    options: &ServeOptions,
) {
    let mut reader = BufReader::new(rd);
    let mut buf = Vec::new();
    loop {
        buf.clear();
        let mut limited = (&mut reader).take(MAX_REQUEST_BYTES as u64 + 1);
        let read = tokio::select! {
            biased;
            _ = shutdown_requested(&mut shutdown) => return,
            _ = out.closed() => return,
            r = limited.read_until(b'\n', &mut buf) => r,
        };
        drop(limited);
        match read {
            Ok(0) => return,
            Ok(_) => {}
            Err(e) => {
                tracing::debug!("client {}: read failed: {e}", client.id);
                return;
            }
        }
        if buf.last() == Some(&b'\n') {
            buf.pop();
        } else if buf.len() > MAX_REQUEST_BYTES {
            let reason = format!("request line longer than {MAX_REQUEST_BYTES} bytes");
            return fatal(reader, client, out, reason).await;
        }
        // (Otherwise the client closed after a last line without a newline: answer it too.)
        if buf.last() == Some(&b'\r') {
            buf.pop();
        }
        let Ok(line) = std::str::from_utf8(&buf) else {
            return fatal(reader, client, out, "request line is not UTF-8".to_string()).await;
        };
        if line.trim().is_empty() {
            continue;
        }
        let handled = tokio::select! {
            biased;
            _ = shutdown_requested(&mut shutdown) => return,
            h = handle_line(line, out, commands, options) => h,
        };
        if handled.is_err() {
            return;
        }
    }
}

/// Says why and closes: the rest of the input is discarded for a moment so that the close does
/// not reset the connection before the client read the `bye`.
async fn fatal(
    mut reader: BufReader<OwnedReadHalf>,
    client: &Client,
    out: &mpsc::Sender<Control>,
    reason: String,
) {
    tracing::info!("client {}: closing: {reason}", client.id);
    if out.send(Control::Bye(reason)).await.is_err() {
        return;
    }
    let _ = tokio::time::timeout(DRAIN_AFTER_BYE, async {
        let mut sink = [0u8; 8192];
        loop {
            match reader.get_mut().read(&mut sink).await {
                Ok(0) | Err(_) => break,
                Ok(_) => {}
            }
        }
    })
    .await;
}

fn reply_ok(id: Value, result: Value) -> String {
    ServerMessage::Reply {
        id,
        ok: true,
        result: Some(result),
        error: None,
    }
    .to_line()
}

fn reply_err(id: Value, error: ProtocolError) -> String {
    ServerMessage::Reply {
        id,
        ok: false,
        result: None,
        error: Some(error),
    }
    .to_line()
}

fn streams_result(streams: &[Stream]) -> Value {
    serde_json::json!({ "streams": streams })
}

/// Answers one request. Err: the writer is gone.
async fn handle_line(
    line: &str,
    out: &mpsc::Sender<Control>,
    commands: &Sender<CommandRequest>,
    options: &ServeOptions,
) -> Result<(), ()> {
    let (id, request) = parse_request(line);
    let send = |s: String| async move { out.send(Control::Line(s)).await.map_err(|_| ()) };
    match request {
        Err(e) => send(reply_err(id, e)).await,
        Ok(Request::Subscribe { streams }) => out
            .send(Control::Subscribe(id, streams))
            .await
            .map_err(|_| ()),
        Ok(Request::Unsubscribe { streams }) => out
            .send(Control::Unsubscribe(id, streams))
            .await
            .map_err(|_| ()),
        Ok(Request::Command(command)) => {
            let (tx, rx) = oneshot::channel();
            let reply = match commands.try_send(CommandRequest { command, reply: tx }) {
                Err(TrySendError::Full(_)) => reply_err(
                    id,
                    ProtocolError::new("busy", "the pipeline has too many commands waiting"),
                ),
                Err(TrySendError::Disconnected(_)) => reply_err(
                    id,
                    ProtocolError::new("internal", "the pipeline is not running"),
                ),
                Ok(()) => match tokio::time::timeout(options.command_timeout, rx).await {
                    Ok(Ok(Ok(result))) => reply_ok(id, result),
                    Ok(Ok(Err(error))) => reply_err(id, error),
                    Ok(Err(_)) => reply_err(
                        id,
                        ProtocolError::new("internal", "the pipeline dropped the command"),
                    ),
                    Err(_) => reply_err(
                        id,
                        ProtocolError::new(
                            "timeout",
                            format!(
                                "the pipeline did not answer within {} ms",
                                options.command_timeout.as_millis()
                            ),
                        ),
                    ),
                },
            };
            send(reply).await
        }
    }
}

fn push_line(buf: &mut Vec<u8>, line: &str) {
    buf.extend_from_slice(line.as_bytes());
    buf.push(b'\n');
}

/// Writes and clears `buf`; false if the client is gone or accepted nothing for `limit`.
async fn flush(wr: &mut OwnedWriteHalf, buf: &mut Vec<u8>, limit: Duration, id: u64) -> bool {
    let written = tokio::time::timeout(limit, wr.write_all(buf)).await;
    buf.clear();
    match written {
        Ok(Ok(())) => true,
        Ok(Err(e)) => {
            tracing::debug!("client {id}: write failed: {e}");
            false
        }
        Err(_) => {
            tracing::info!(
                "client {id}: not reading for {} ms: disconnected",
                limit.as_millis()
            );
            false
        }
    }
}

/// Moves the client's queue into `buf`, after a dropped notice if messages were lost.
fn drain(client: &Client, batch: &mut VecDeque<Queued>, buf: &mut Vec<u8>) {
    let dropped = client.take(batch);
    if dropped > 0 {
        push_line(buf, &ServerMessage::Dropped { count: dropped }.to_line());
    }
    for q in batch.drain(..) {
        push_line(buf, &q.line);
    }
}

async fn write_loop(
    mut wr: OwnedWriteHalf,
    hello: String,
    client: Arc<Client>,
    mut control: mpsc::Receiver<Control>,
    mut shutdown: watch::Receiver<bool>,
    write_timeout: Duration,
) {
    let mut buf = Vec::with_capacity(16 * 1024);
    let mut batch: VecDeque<Queued> = VecDeque::new();
    push_line(&mut buf, &hello);
    if !flush(&mut wr, &mut buf, write_timeout, client.id).await {
        return;
    }
    let bye = loop {
        tokio::select! {
            biased;
            _ = shutdown_requested(&mut shutdown) => break Some("daemon shutting down".to_string()),
            c = control.recv() => {
                // The reader is gone: the client closed, or (the reader saw it first) shutdown.
                let Some(c) = c else {
                    break stopping(&shutdown).then(|| "daemon shutting down".to_string());
                };
                // Everything queued before the request was answered goes out before its reply.
                drain(&client, &mut batch, &mut buf);
                match c {
                    Control::Line(line) => push_line(&mut buf, &line),
                    Control::Subscribe(id, streams) => {
                        let now = client.subscribe(&streams);
                        push_line(&mut buf, &reply_ok(id, streams_result(&now)));
                    }
                    Control::Unsubscribe(id, streams) => {
                        let now = client.unsubscribe(&streams);
                        push_line(&mut buf, &reply_ok(id, streams_result(&now)));
                    }
                    Control::Bye(reason) => break Some(reason),
                }
            }
            _ = client.queued() => drain(&client, &mut batch, &mut buf),
        }
        if !buf.is_empty() && !flush(&mut wr, &mut buf, write_timeout, client.id).await {
            return;
        }
    };
    if let Some(reason) = bye {
        push_line(&mut buf, &ServerMessage::Bye { reason }.to_line());
        flush(&mut wr, &mut buf, BYE_TIMEOUT.min(write_timeout), client.id).await;
    }
    let _ = wr.shutdown().await;
}
