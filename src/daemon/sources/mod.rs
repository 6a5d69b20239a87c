//! Sources: every way the daemon gets samples (the Balance Board, the Kinect through the built-in
//! depth tracker, an external tracker over the bridge, a recording replayed, the simulator, a
//! recording's skeletons beside live devices) behind one trait, run by one thread runner, sending
//! one event type to the pipeline over a bounded channel. A full channel drops its oldest sample
//! and counts it: a device reader never blocks.
//!
//! A [`Source`] is polled: [`Source::poll`] waits a bounded time for its next events, so a source
//! is tested without threads and run with them ([`spawn`]). [`from_config`] builds the
//! configured ones: the daemon and `sesc record` both go through it.
//!
//! Each skeleton source gives the 15 canonical joints (docs/spec/) in the camera frame, in
//! metres, stamped on arrival on the daemon's clock; the pipeline never knows which one it is
//! fed by.

mod board;
pub mod bridge;
mod build;
mod channel;
mod deferred;
mod guided;
pub mod kinect;
mod playback;
mod recorded_skeleton;

use std::time::Duration;

pub(crate) use board::BoardDeviceSource;
pub use build::{
    from_config, BoardDevice, BoardSpec, Built, EmulatedLoads, SkeletonSpec, SlowLoad, SourceError,
    SourcesSpec,
};
pub use channel::{SampleSink, StopFlag, SubjectCue, TareRequest};
pub(crate) use guided::GuidedSource;
pub(crate) use playback::{ReplaySource, SimulatedSource};
pub(crate) use recorded_skeleton::RecordingSkeletonSource;

use crate::recording::CameraPoseEstimate;
use crate::recording::{AccelSample, BoardSample, Header, SkeletonFrame};

/// What a source sends. Sample times are seconds on the pipeline's clock (stamped on arrival).
// The skeleton is boxed as in `Record` (drivers/types/src/lib.rs): a frame is ~1 kB inline and
// every event would be that size; boxed, an event is moved through the channel, its queue and
// the pipeline cheaply, and a frame from a recording moves its box on without a copy.
#[derive(Debug, Clone, PartialEq)]
pub enum SourceEvent {
    Board(BoardSample),
    Skeleton(Box<SkeletonFrame>),
    /// The camera's accelerometer (gravity, camera frame, pointing down).
    Accel(AccelSample),
    /// The device (or recording) is streaming.
    Connected {
        source: String,
        detail: String,
    },
    /// It is getting ready (the Kinect's forest loading) and streams nothing yet.
    Loading {
        source: String,
        detail: String,
    },
    /// It stopped; a device source retries by itself.
    Disconnected {
        source: String,
        reason: String,
    },
    /// The outcome of a tare request (done, with the offsets; or refused, and why). The source
    /// stays connected either way.
    Tare {
        source: String,
        detail: String,
    },
    /// What a recording's header says about the session (subject, board, camera).
    Header(Box<Header>),
    /// The camera's pose as a skeleton source worked it out from the scene.
    CameraPose(CameraPoseEstimate),
    /// A finite source (a replayed recording, a simulated session) reached its end.
    Ended {
        source: String,
    },
    /// The source's own counts (the bridge's refused lines and frames), for `status`; sent
    /// when they change, at most twice a second.
    Counters {
        source: String,
        counters: serde_json::Value,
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

    pub fn connected(source: &str, detail: impl Into<String>) -> SourceEvent {
        SourceEvent::Connected {
            source: source.to_string(),
            detail: detail.into(),
        }
    }

    pub fn disconnected(source: &str, reason: impl Into<String>) -> SourceEvent {
        SourceEvent::Disconnected {
            source: source.to_string(),
            reason: reason.into(),
        }
    }

    pub fn ended(source: &str) -> SourceEvent {
        SourceEvent::Ended {
            source: source.to_string(),
        }
    }
}

/// How the runner hands a source's events to the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Never wait: a full channel drops its oldest event (devices, paced replays).
    DropOldest,
    /// Wait for room: replays played as fast as possible, where dropping would lose data and
    /// waiting costs nothing.
    Wait,
}

/// One way to get samples. The runner calls [`poll`](Source::poll) on the source's own thread
/// until it returns false or the daemon stops, then [`close`](Source::close).
pub trait Source: Send {
    /// Short name for logs and status (`board`, `kinect`, `bridge`, `replay`, …).
    fn name(&self) -> String;

    /// Waits at most about `timeout` for events and appends them to `out` (possibly none).
    /// Returns false once the source has ended for good.
    fn poll(&mut self, timeout: Duration, out: &mut Vec<SourceEvent>) -> bool;

    /// Called once when the runner stops (close devices, sockets).
    fn close(&mut self) {}

    fn delivery(&self) -> Delivery {
        Delivery::DropOldest
    }
}

/// How long one poll may wait: the stop flag is looked at between polls.
const POLL_TIMEOUT: Duration = Duration::from_millis(100);

/// Runs `source` on the calling thread until it ends or `stop` is set.
pub(crate) fn run(mut source: Box<dyn Source>, sink: SampleSink, stop: StopFlag) {
    let delivery = source.delivery();
    let mut events = Vec::new();
    while !stop.is_stopped() {
        let alive = source.poll(POLL_TIMEOUT, &mut events);
        for e in events.drain(..) {
            match delivery {
                Delivery::DropOldest => sink.send(e),
                Delivery::Wait => sink.send_blocking(e),
            }
        }
        if !alive {
            break;
        }
    }
    source.close();
}

/// Starts a source on its own named thread.
pub fn spawn(
    source: Box<dyn Source>,
    sink: SampleSink,
    stop: StopFlag,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    let name = source.name();
    std::thread::Builder::new()
        .name(format!("source-{name}"))
        .spawn(move || run(source, sink, stop))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Yields three frames, then ends.
    struct Three(u32);

    impl Source for Three {
        fn name(&self) -> String {
            "three".into()
        }
        fn poll(&mut self, _timeout: Duration, out: &mut Vec<SourceEvent>) -> bool {
            if self.0 == 3 {
                out.push(SourceEvent::ended("three"));
                return false;
            }
            out.push(SourceEvent::Skeleton(Box::new(SkeletonFrame::empty(
                self.0 as f64,
            ))));
            self.0 += 1;
            true
        }
    }

    #[test]
    fn the_runner_forwards_every_event_and_stops_at_the_end() {
        let (sink, rx) = SampleSink::channel(16);
        run(Box::new(Three(0)), sink, StopFlag::new());
        let got: Vec<SourceEvent> = rx.try_iter().collect();
        assert_eq!(got.len(), 4);
        assert_eq!(got[2].sample_t(), Some(2.0));
        assert_eq!(got[3], SourceEvent::ended("three"));
    }
}
