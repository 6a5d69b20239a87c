//! The registry of connected clients and their bounded, drop-oldest queues.
//!
//! The pipeline's std thread calls [`Hub::publish`]; each connection's writer task takes what was
//! queued for it. Publishing never awaits and does no I/O: per subscribed client it takes that
//! client's queue lock (held by the writer only to move a few messages out), pushes one
//! `Arc<str>`, and wakes the writer.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, AtomicU8, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError, RwLock};

use tokio::sync::Notify;

use super::api::Publisher;
use crate::protocol::{DaemonState, ServerMessage, Stream};

/// Messages queued per client before the oldest are dropped.
pub const DEFAULT_QUEUE_CAPACITY: usize = 1024;

/// Nothing under these locks can be left half-updated by a panic, so a poisoned lock is used as is.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

fn bit(s: Stream) -> u8 {
    1 << (s as u8)
}

/// The 15 Hz and raw streams, whose next message soon replaces a lost one.
fn is_periodic(s: Stream) -> bool {
    matches!(s, Stream::Com | Stream::Cop | Stream::Raw)
}

fn streams_of(mask: u8) -> Vec<Stream> {
    Stream::ALL
        .iter()
        .copied()
        .filter(|s| mask & bit(*s) != 0)
        .collect()
}

/// One serialised broadcast message waiting for a client's writer.
#[derive(Debug, Clone)]
pub(crate) struct Queued {
    pub(crate) stream: Stream,
    pub(crate) line: Arc<str>,
}

#[derive(Debug, Default)]
struct Outbox {
    /// Checked under this lock by `publish`, so that after `unsubscribe` returns nothing of the
    /// removed streams is queued any more.
    subscriptions: u8,
    items: VecDeque<Queued>,
    /// Dropped since the writer last took the queue.
    dropped: u64,
}

/// A connected client as the hub sees it.
#[derive(Debug)]
pub(crate) struct Client {
    pub(crate) id: u64,
    capacity: usize,
    /// Mirror of `Outbox::subscriptions` for a lock-free first check in `publish`.
    subscriptions: AtomicU8,
    outbox: Mutex<Outbox>,
    notify: Notify,
}

impl Client {
    pub(crate) fn subscribe(&self, streams: &[Stream]) -> Vec<Stream> {
        let mut outbox = lock(&self.outbox);
        for s in streams {
            outbox.subscriptions |= bit(*s);
        }
        self.subscriptions
            .store(outbox.subscriptions, Ordering::Release);
        streams_of(outbox.subscriptions)
    }

    /// Removes the streams and everything of theirs still queued.
    pub(crate) fn unsubscribe(&self, streams: &[Stream]) -> Vec<Stream> {
        let mut outbox = lock(&self.outbox);
        for s in streams {
            outbox.subscriptions &= !bit(*s);
        }
        let keep = outbox.subscriptions;
        outbox.items.retain(|q| keep & bit(q.stream) != 0);
        self.subscriptions.store(keep, Ordering::Release);
        streams_of(keep)
    }

    /// Swaps the queue into `into` (which must be empty) and returns how many messages were
    /// dropped before the first of them.
    pub(crate) fn take(&self, into: &mut VecDeque<Queued>) -> u64 {
        debug_assert!(into.is_empty());
        let mut outbox = lock(&self.outbox);
        std::mem::swap(&mut outbox.items, into);
        std::mem::take(&mut outbox.dropped)
    }

    /// Moves at most `max` of the oldest messages into `into` and returns how many were dropped
    /// before the first of them. The rest stay queued, where a full queue drops the oldest: a
    /// slow reader loses old messages instead of falling ever further behind.
    pub(crate) fn take_up_to(&self, into: &mut VecDeque<Queued>, max: usize) -> u64 {
        let mut outbox = lock(&self.outbox);
        let n = max.min(outbox.items.len());
        into.extend(outbox.items.drain(..n));
        std::mem::take(&mut outbox.dropped)
    }

    /// Whether the client is subscribed to any stream.
    pub(crate) fn is_subscribed(&self) -> bool {
        self.subscriptions.load(Ordering::Acquire) != 0
    }

    /// Resolves once something was queued since the last call (or immediately if a wake-up is
    /// pending).
    pub(crate) async fn queued(&self) {
        self.notify.notified().await
    }

    /// Queues one message if the client is subscribed to its stream; true if it had to drop the
    /// oldest to make room.
    fn offer(&self, stream: Stream, line: &Arc<str>) -> Option<bool> {
        let mut outbox = lock(&self.outbox);
        if outbox.subscriptions & bit(stream) == 0 {
            return None;
        }
        let mut dropped = false;
        if outbox.items.len() >= self.capacity {
            // The periodic streams go first: a slow dashboard may lose CoM points, but not the
            // state change, posture or assessment prompt between them (rare, and not repeated).
            let oldest_periodic = outbox.items.iter().position(|q| is_periodic(q.stream));
            outbox.items.remove(oldest_periodic.unwrap_or(0));
            outbox.dropped += 1;
            dropped = true;
        }
        outbox.items.push_back(Queued {
            stream,
            line: Arc::clone(line),
        });
        drop(outbox);
        self.notify.notify_one();
        Some(dropped)
    }
}

/// The registry of connected clients; the pipeline publishes through it.
///
/// Shared as `Arc<Hub>` between the pipeline thread (as its [`Publisher`]) and the server.
#[derive(Debug)]
pub struct Hub {
    clients: RwLock<Vec<Arc<Client>>>,
    next_id: AtomicU64,
    capacity: usize,
    last_state: Mutex<Option<ServerMessage>>,
    published: AtomicU64,
    dropped: AtomicU64,
}

impl Default for Hub {
    fn default() -> Hub {
        Hub::new(DEFAULT_QUEUE_CAPACITY)
    }
}

impl Hub {
    /// A hub whose clients each queue at most `queue_capacity` messages (at least 1).
    pub fn new(queue_capacity: usize) -> Hub {
        Hub {
            clients: RwLock::new(Vec::new()),
            next_id: AtomicU64::new(1),
            capacity: queue_capacity.max(1),
            last_state: Mutex::new(None),
            published: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
        }
    }

    pub fn queue_capacity(&self) -> usize {
        self.capacity
    }

    /// Connected clients.
    pub fn clients(&self) -> usize {
        self.clients
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .len()
    }

    /// The last `State` message published, if any.
    pub fn last_state(&self) -> Option<ServerMessage> {
        lock(&self.last_state).clone()
    }

    /// The state the hello carries: the last published one, `idle` before any.
    pub fn current_state(&self) -> DaemonState {
        match &*lock(&self.last_state) {
            Some(ServerMessage::State { state, .. }) => *state,
            _ => DaemonState::Idle,
        }
    }

    /// Broadcast messages published so far (whether or not anyone was subscribed).
    pub fn published(&self) -> u64 {
        self.published.load(Ordering::Relaxed)
    }

    /// Messages dropped from full client queues so far, over all clients.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    pub(crate) fn register(self: &Arc<Self>) -> Registration {
        let client = Arc::new(Client {
            id: self.next_id.fetch_add(1, Ordering::Relaxed),
            capacity: self.capacity,
            subscriptions: AtomicU8::new(0),
            outbox: Mutex::new(Outbox::default()),
            notify: Notify::new(),
        });
        self.clients
            .write()
            .unwrap_or_else(PoisonError::into_inner)
            .push(Arc::clone(&client));
        Registration {
            hub: Arc::clone(self),
            client,
        }
    }

    fn unregister(&self, id: u64) {
        self.clients
            .write()
            .unwrap_or_else(PoisonError::into_inner)
            .retain(|c| c.id != id);
    }
}

impl Publisher for Hub {
    /// Serialises the message once (only if someone is subscribed) and queues it for every
    /// client subscribed to its stream. Messages without a stream (hello, reply, dropped, bye)
    /// are per-connection and ignored here.
    fn publish(&self, msg: &ServerMessage) {
        let Some(stream) = msg.stream() else {
            tracing::debug!("hub: ignoring a per-connection message published as a broadcast");
            return;
        };
        self.published.fetch_add(1, Ordering::Relaxed);
        if stream == Stream::State {
            *lock(&self.last_state) = Some(msg.clone());
        }
        let clients = self.clients.read().unwrap_or_else(PoisonError::into_inner);
        let mut line: Option<Arc<str>> = None;
        for client in clients.iter() {
            if client.subscriptions.load(Ordering::Acquire) & bit(stream) == 0 {
                continue;
            }
            let line = line.get_or_insert_with(|| Arc::from(msg.to_line()));
            if client.offer(stream, line) == Some(true) {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Whether any client is subscribed to `stream` (the pipeline skips building raw messages
    /// nobody wants).
    fn wants(&self, stream: Stream) -> bool {
        let clients = self.clients.read().unwrap_or_else(PoisonError::into_inner);
        clients
            .iter()
            .any(|c| c.subscriptions.load(Ordering::Acquire) & bit(stream) != 0)
    }
}

/// A client's place in the hub; leaving the hub when dropped.
#[derive(Debug)]
pub(crate) struct Registration {
    hub: Arc<Hub>,
    pub(crate) client: Arc<Client>,
}

impl Drop for Registration {
    fn drop(&mut self) {
        self.hub.unregister(self.client.id);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn com(t: f64) -> ServerMessage {
        ServerMessage::Com {
            t,
            com_m: [0.0, 0.0, 1.0],
            com_board_mm: [1.0, 2.0],
            model: crate::protocol::Model::Sesc,
            literature: false,
            subject: None,
            com_sd_mm: None,
            inferred: false,
        }
    }

    fn ts(q: &VecDeque<Queued>) -> Vec<f64> {
        q.iter()
            .map(|q| match serde_json::from_str(&q.line).unwrap() {
                ServerMessage::Com { t, .. } => t,
                other => panic!("{other:?}"),
            })
            .collect()
    }

    #[test]
    fn full_queue_drops_the_oldest_and_counts() {
        let hub = Arc::new(Hub::new(3));
        let reg = hub.register();
        reg.client.subscribe(&[Stream::Com]);
        for i in 0..5 {
            hub.publish(&com(i as f64));
        }
        let mut q = VecDeque::new();
        assert_eq!(reg.client.take(&mut q), 2);
        assert_eq!(ts(&q), vec![2.0, 3.0, 4.0]);
        assert_eq!(hub.dropped(), 2);
        q.clear();
        assert_eq!(reg.client.take(&mut q), 0);
        assert!(q.is_empty());
    }

    #[test]
    fn taking_a_few_leaves_the_rest_where_the_oldest_are_dropped() {
        let hub = Arc::new(Hub::new(3));
        let reg = hub.register();
        reg.client.subscribe(&[Stream::Com]);
        assert!(reg.client.is_subscribed());
        for i in 0..3 {
            hub.publish(&com(i as f64));
        }
        let mut q = VecDeque::new();
        assert_eq!(reg.client.take_up_to(&mut q, 1), 0);
        assert_eq!(ts(&q), vec![0.0]);
        for i in 3..6 {
            hub.publish(&com(i as f64));
        }
        q.clear();
        assert_eq!(reg.client.take_up_to(&mut q, 2), 2);
        assert_eq!(ts(&q), vec![3.0, 4.0]);
        reg.client.unsubscribe(&[Stream::Com]);
        assert!(!reg.client.is_subscribed());
    }

    #[test]
    fn only_subscribed_streams_are_queued_and_unsubscribe_purges() {
        let hub = Arc::new(Hub::new(10));
        let reg = hub.register();
        hub.publish(&com(0.0));
        reg.client.subscribe(&[Stream::Com, Stream::State]);
        hub.publish(&com(1.0));
        hub.publish(&ServerMessage::Cop {
            t: 1.0,
            cop_board_mm: None,
            load_kg: None,
        });
        assert_eq!(reg.client.unsubscribe(&[Stream::Com]), vec![Stream::State]);
        hub.publish(&com(2.0));
        let mut q = VecDeque::new();
        reg.client.take(&mut q);
        assert!(q.is_empty(), "{q:?}");
        assert_eq!(hub.clients(), 1);
        drop(reg);
        assert_eq!(hub.clients(), 0);
    }

    fn state(t: f64) -> ServerMessage {
        ServerMessage::State {
            t,
            state: DaemonState::Tracking,
            subject: None,
            model: None,
            detail: None,
        }
    }

    #[test]
    fn a_full_queue_drops_periodic_messages_before_events() {
        let hub = Arc::new(Hub::new(3));
        let reg = hub.register();
        reg.client.subscribe(&[Stream::Com, Stream::State]);
        hub.publish(&state(0.0));
        hub.publish(&com(1.0));
        hub.publish(&state(2.0));
        // full: the CoM at 1 goes, not the older state at 0
        hub.publish(&com(3.0));
        // full of [state 0, state 2, com 3]: the CoM at 3 goes
        hub.publish(&com(4.0));
        let mut q = VecDeque::new();
        assert_eq!(reg.client.take(&mut q), 2);
        let kinds: Vec<(Stream, f64)> = q
            .iter()
            .map(|q| match serde_json::from_str(&q.line).unwrap() {
                ServerMessage::Com { t, .. } => (Stream::Com, t),
                ServerMessage::State { t, .. } => (Stream::State, t),
                other => panic!("{other:?}"),
            })
            .collect();
        assert_eq!(
            kinds,
            vec![
                (Stream::State, 0.0),
                (Stream::State, 2.0),
                (Stream::Com, 4.0)
            ]
        );
        // a queue of events only still drops its oldest
        q.clear();
        for t in 5..9 {
            hub.publish(&state(t as f64));
        }
        assert_eq!(reg.client.take(&mut q), 1);
        assert_eq!(q.len(), 3);
    }

    #[test]
    fn the_last_state_is_remembered() {
        let hub = Hub::default();
        assert_eq!(hub.current_state(), DaemonState::Idle);
        hub.publish(&ServerMessage::State {
            t: 3.0,
            state: DaemonState::Tracking,
            subject: Some("p017".into()),
            model: None,
            detail: None,
        });
        assert_eq!(hub.current_state(), DaemonState::Tracking);
        assert_eq!(hub.published(), 1);
    }
}
