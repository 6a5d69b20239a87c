//! A connection's writer: the hello, then replies and `bye`s first and the client's hub queue
//! otherwise, one line per `write` call.
//!
//! Why one line at a time: the kernel frees a Unix socket's send buffer only when the reader has
//! consumed a whole `write`'s worth, so a big batch written at once makes a client that reads a
//! line a second look as if it read nothing for minutes. Written line by line, every line read
//! is progress (seen through `SIOCOUTQ` while the socket is full, [`unread_bytes`]), the
//! no-progress timeout catches only clients that read nothing, and messages not yet taken stay
//! in the hub queue where the oldest are dropped (and counted).

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Duration;

use tokio::io::AsyncWriteExt;
use tokio::net::unix::OwnedWriteHalf;
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;

use super::connection::{reply_ok, shutdown_requested, stopping, streams_result, Control};
use super::hub::{Client, Queued, Registration};
use super::socket::unread_bytes;
use crate::protocol::ServerMessage;

/// Stream messages taken from the hub queue at a time.
const TAKE_AT_A_TIME: usize = 16;
/// How long a `bye` may take to write before the connection is closed anyway.
pub(super) const BYE_TIMEOUT: Duration = Duration::from_secs(1);
/// A client closed for reading nothing gets this long to read what is in its socket and the
/// `bye` (it has left the hub by then: nothing more is queued for it).
const STALLED_BYE_GRACE: Duration = Duration::from_secs(2);

/// Lines waiting to be written, and how much of them is written.
#[derive(Debug, Default)]
struct Outgoing {
    buf: Vec<u8>,
    written: usize,
}

impl Outgoing {
    fn push(&mut self, line: &str) {
        self.buf.extend_from_slice(line.as_bytes());
        self.buf.push(b'\n');
    }

    fn is_empty(&self) -> bool {
        self.written == self.buf.len()
    }

    /// The rest of the line being written.
    fn current_line(&self) -> &[u8] {
        let rest = &self.buf[self.written..];
        match rest.iter().position(|&b| b == b'\n') {
            Some(end) => &rest[..=end],
            None => rest,
        }
    }

    fn advance(&mut self, n: usize) {
        self.written += n;
        if self.is_empty() {
            self.buf.clear();
            self.written = 0;
        }
    }

    /// Forgets every line after the one being written (so that a `bye` can follow it).
    fn keep_only_the_current_line(&mut self) {
        let end = self.written + self.current_line().len();
        self.buf.truncate(end);
    }
}

/// Why the writer stops.
enum Ending {
    /// The client is gone (closed, or a write failed): nothing more can reach it.
    Gone,
    /// Say this and close.
    Bye(String),
    /// The client accepted no bytes for the write timeout.
    Stalled,
}

/// Moves at most `max` stream messages into `out`, after a dropped notice if messages were
/// lost; false if there were none.
fn take_queued(
    client: &Client,
    batch: &mut VecDeque<Queued>,
    out: &mut Outgoing,
    max: usize,
) -> bool {
    let dropped = if max == usize::MAX {
        client.take(batch)
    } else {
        client.take_up_to(batch, max)
    };
    if dropped > 0 {
        out.push(&ServerMessage::Dropped { count: dropped }.to_line());
    }
    let any = dropped > 0 || !batch.is_empty();
    for q in batch.drain(..) {
        out.push(&q.line);
    }
    any
}

/// Applies one message from the reader; Some when the connection is to end.
fn apply(
    c: Control,
    client: &Client,
    batch: &mut VecDeque<Queued>,
    out: &mut Outgoing,
) -> Option<Ending> {
    // Everything queued before the request was answered goes out before its reply.
    take_queued(client, batch, out, usize::MAX);
    match c {
        Control::Line(line) => out.push(&line),
        Control::Subscribe(id, streams) => {
            let now = client.subscribe(&streams);
            out.push(&reply_ok(id, streams_result(&now)));
        }
        Control::Unsubscribe(id, streams) => {
            let now = client.unsubscribe(&streams);
            out.push(&reply_ok(id, streams_result(&now)));
        }
        Control::Bye(reason) => return Some(Ending::Bye(reason)),
    }
    None
}

/// Writes what `out` holds before `deadline`; false if the client is gone or too slow.
async fn write_out(wr: &mut OwnedWriteHalf, out: &mut Outgoing, deadline: Instant) -> bool {
    while !out.is_empty() {
        match tokio::time::timeout_at(deadline, wr.write(out.current_line())).await {
            Ok(Ok(n)) if n > 0 => out.advance(n),
            _ => return false,
        }
    }
    true
}

pub(super) async fn write_loop(
    mut wr: OwnedWriteHalf,
    hello: String,
    registration: Registration,
    mut control: mpsc::Receiver<Control>,
    mut shutdown: watch::Receiver<bool>,
    write_timeout: Duration,
) {
    let client = Arc::clone(&registration.client);
    let mut registration = Some(registration);
    let mut batch: VecDeque<Queued> = VecDeque::new();
    let mut out = Outgoing::default();
    out.push(&hello);
    // The last time the client accepted or read bytes, or something became ready to write.
    let mut progress = Instant::now();
    // What the client had not read yet at the last check while the socket was full.
    let mut unread: Option<usize> = None;
    let check_every = write_timeout / 4;
    let ending = loop {
        if out.is_empty() {
            let next = match control.try_recv() {
                Ok(c) => apply(c, &client, &mut batch, &mut out),
                Err(_) if take_queued(&client, &mut batch, &mut out, TAKE_AT_A_TIME) => None,
                Err(_) => tokio::select! {
                    biased;
                    _ = shutdown_requested(&mut shutdown) => {
                        Some(Ending::Bye("daemon shutting down".to_string()))
                    }
                    c = control.recv() => match c {
                        Some(c) => apply(c, &client, &mut batch, &mut out),
                        // The reader is gone: the client closed, or (the reader saw it first)
                        // shutdown.
                        None if stopping(&shutdown) => {
                            Some(Ending::Bye("daemon shutting down".to_string()))
                        }
                        None => Some(Ending::Gone),
                    },
                    _ = client.queued() => None,
                },
            };
            if let Some(ending) = next {
                break ending;
            }
            progress = Instant::now();
            unread = None;
            continue;
        }
        tokio::select! {
            biased;
            _ = shutdown_requested(&mut shutdown) => {
                break Ending::Bye("daemon shutting down".to_string())
            }
            w = tokio::time::timeout(check_every, wr.write(out.current_line())) => match w {
                Ok(Ok(n)) if n > 0 => {
                    out.advance(n);
                    progress = Instant::now();
                    unread = None;
                }
                Ok(Ok(_)) => break Ending::Gone,
                Ok(Err(e)) => {
                    tracing::debug!("client {}: write failed: {e}", client.id);
                    break Ending::Gone;
                }
                // The socket is full: is the client reading it at all?
                Err(_) => {
                    let now_unread = unread_bytes(wr.as_ref());
                    if let (Some(before), Some(now)) = (unread, now_unread) {
                        if now < before {
                            progress = Instant::now();
                        }
                    }
                    unread = now_unread;
                    if progress.elapsed() >= write_timeout {
                        break Ending::Stalled;
                    }
                }
            },
        }
    };
    match ending {
        Ending::Gone => {}
        Ending::Bye(reason) => {
            out.push(&ServerMessage::Bye { reason }.to_line());
            write_out(
                &mut wr,
                &mut out,
                Instant::now() + BYE_TIMEOUT.min(write_timeout),
            )
            .await;
        }
        Ending::Stalled => {
            let reason = format!(
                "not reading: no bytes accepted for {} s",
                write_timeout.as_secs_f64()
            );
            tracing::info!("client {}: closing: {reason}", client.id);
            // Off the hub at once: nothing more is queued for it, and its place is free.
            drop(registration.take());
            out.keep_only_the_current_line();
            out.push(&ServerMessage::Bye { reason }.to_line());
            write_out(&mut wr, &mut out, Instant::now() + STALLED_BYE_GRACE).await;
        }
    }
    let _ = tokio::time::timeout(BYE_TIMEOUT, wr.shutdown()).await;
    drop(registration);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_go_out_one_at_a_time_and_a_bye_follows_a_whole_line() {
        let mut out = Outgoing::default();
        out.push("{\"a\":1}");
        out.push("{\"b\":2}");
        out.push("{\"c\":3}");
        assert_eq!(out.current_line(), b"{\"a\":1}\n");
        out.advance(8);
        out.advance(5); // a partial write
        assert_eq!(out.current_line(), b"2}\n");
        out.keep_only_the_current_line();
        out.push("{\"type\":\"bye\"}");
        out.advance(3);
        assert_eq!(out.current_line(), b"{\"type\":\"bye\"}\n");
        out.advance(15);
        assert!(out.is_empty());
        assert!(out.buf.is_empty(), "the buffer is reused from its start");
    }
}
