//! Sources: one thread each (a device driver, a replayed recording, the simulator), sending
//! stamped samples to the pipeline over a bounded channel. A full channel drops its oldest
//! sample and counts it: a device reader never blocks.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use crossbeam_channel::{Receiver, Sender, TrySendError};

use crate::recording::CameraPoseEstimate;
use crate::recording::{AccelSample, BoardSample, Header, SkeletonFrame};

/// What a source sends. Sample times are seconds on the pipeline's clock (stamped on arrival).
// Skeleton frames are ~1 kB inline; events move through the channel one at a time, boxing
// would cost an allocation per frame.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum SourceEvent {
    Board(BoardSample),
    Skeleton(SkeletonFrame),
    Accel(AccelSample),
    /// The device (or recording) is streaming.
    Connected {
        source: String,
        detail: String,
    },
    /// It stopped; a device source retries by itself.
    Disconnected {
        source: String,
        reason: String,
    },
    /// What a recording's header says about the session (subject, board, camera).
    Header(Box<Header>),
    /// The camera's pose as a skeleton source worked it out from the scene.
    CameraPose(CameraPoseEstimate),
    /// A replayed recording or a simulated session reached its end.
    Ended {
        source: String,
    },
}

impl SourceEvent {
    /// The time of a sample (board, skeleton, accel); None for the other events.
    pub fn sample_t(&self) -> Option<f64> {
        match self {
            SourceEvent::Board(b) => Some(b.t),
            SourceEvent::Skeleton(s) => Some(s.t),
            SourceEvent::Accel(a) => Some(a.t),
            _ => None,
        }
    }
}

/// The sending half handed to a source: never blocks.
#[derive(Clone)]
pub struct SampleSink {
    tx: Sender<SourceEvent>,
    // a clone of the receiver, to drop the oldest sample when the channel is full
    rx: Receiver<SourceEvent>,
    dropped: Arc<AtomicU64>,
}

impl SampleSink {
    /// A channel of `capacity` events; the receiver is the pipeline's.
    pub fn channel(capacity: usize) -> (SampleSink, Receiver<SourceEvent>) {
        let (tx, rx) = crossbeam_channel::bounded(capacity.max(1));
        (
            SampleSink {
                tx,
                rx: rx.clone(),
                dropped: Arc::new(AtomicU64::new(0)),
            },
            rx,
        )
    }

    /// Sends; when full, drops the oldest queued event first. Never blocks. (The sink holds a
    /// receiver itself, so the channel never disconnects: sources end on their `StopFlag`.)
    pub fn send(&self, mut event: SourceEvent) {
        loop {
            match self.tx.try_send(event) {
                Ok(()) => return,
                Err(TrySendError::Disconnected(_)) => return,
                Err(TrySendError::Full(e)) => {
                    event = e;
                    if self.rx.try_recv().is_ok() {
                        self.dropped.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        }
    }

    /// Sends, waiting for room: for replays played as fast as possible, where dropping would
    /// lose data and waiting costs nothing.
    pub fn send_blocking(&self, event: SourceEvent) {
        let _ = self.tx.send(event);
    }

    /// Events dropped because the pipeline fell behind.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// Asks a source thread to stop.
#[derive(Debug, Clone, Default)]
pub struct StopFlag(Arc<AtomicBool>);

impl StopFlag {
    pub fn new() -> StopFlag {
        StopFlag::default()
    }
    pub fn stop(&self) {
        self.0.store(true, Ordering::Release);
    }
    pub fn is_stopped(&self) -> bool {
        self.0.load(Ordering::Acquire)
    }
}

/// A request from the pipeline to a device source (the Balance Board's tare).
#[derive(Debug, Clone, Default)]
pub struct TareRequest(Arc<AtomicBool>);

impl TareRequest {
    pub fn request(&self) {
        self.0.store(true, Ordering::Release);
    }
    /// True once per request.
    pub fn take(&self) -> bool {
        self.0.swap(false, Ordering::AcqRel)
    }
}

/// A source of samples. `run` is called on its own thread and returns when the source ends or
/// `stop` is set.
pub trait Source: Send {
    fn name(&self) -> String;
    fn run(self: Box<Self>, sink: SampleSink, stop: StopFlag);
}

/// Starts a source on its own named thread.
pub fn spawn_source(
    source: Box<dyn Source>,
    sink: SampleSink,
    stop: StopFlag,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    let name = source.name();
    std::thread::Builder::new()
        .name(format!("source-{name}"))
        .spawn(move || source.run(sink, stop))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_channel_drops_the_oldest() {
        let (sink, rx) = SampleSink::channel(3);
        for i in 0..10 {
            sink.send(SourceEvent::Ended {
                source: i.to_string(),
            });
        }
        assert_eq!(sink.dropped(), 7);
        let left: Vec<String> = rx
            .try_iter()
            .map(|e| match e {
                SourceEvent::Ended { source } => source,
                _ => unreachable!(),
            })
            .collect();
        assert_eq!(left, ["7", "8", "9"]);
        drop(rx);
    }
}
