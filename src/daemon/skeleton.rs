//! Skeleton sources: every way the daemon gets a skeleton (the built-in depth tracker on a
//! Kinect, an external tracker over a socket, a recording) behind one trait. Each gives the 15
//! canonical joints (recording-format.md) in the camera frame, in metres, stamped on arrival on
//! the daemon's clock; the pipeline never knows which one it is fed by.
//!
//! A [`SkeletonSource`] is pulled: [`SkeletonSource::poll`] waits a bounded time for its next
//! events. [`SkeletonSourceTask`] runs any of them on a source thread behind the daemon's
//! [`Source`] trait, so a skeleton source is tested without threads and run with them.

use std::time::Duration;

use crate::daemon::source::{SampleSink, Source, SourceEvent, StopFlag};
use crate::recording::{AccelSample, CameraPose, SkeletonFrame};

/// The camera's pose worked out from the scene (gravity and the floor, and the board where it
/// was found), for the pipeline when the configuration gives none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPoseEstimate {
    pub pose: CameraPose,
    /// Height of the camera's optical centre above the floor (m).
    pub height_above_floor_m: f64,
    /// Camera pitch and roll from the vertical (degrees), for the logs and `sesc devices`.
    pub pitch_degs: f64,
    pub roll_degs: f64,
    /// True when the board was found in the depth image (its centre and heading); false when
    /// only gravity and the floor were (the horizontal placement then comes from settings).
    pub board_found: bool,
}

/// What a skeleton source yields. Times are seconds on the daemon's clock.
#[derive(Debug, Clone, PartialEq)]
pub enum SkeletonEvent {
    Skeleton(SkeletonFrame),
    /// The camera's accelerometer (gravity, camera frame, pointing down).
    Accel(AccelSample),
    CameraPose(CameraPoseEstimate),
    /// Streaming (a device opened, a tracker connected).
    Connected(String),
    /// Stopped streaming; the source keeps trying by itself.
    Disconnected(String),
    /// A finite source (a recording) reached its end.
    Ended,
}

/// One way to get skeletons.
pub trait SkeletonSource: Send {
    /// Short name for logs and status (`kinect`, `bridge`, `skeleton-replay`).
    fn name(&self) -> String;

    /// Waits at most `timeout` for events and appends them to `out` (possibly none). Returns
    /// false once the source has ended for good (the task then stops calling it).
    fn poll(&mut self, timeout: Duration, out: &mut Vec<SkeletonEvent>) -> bool;

    /// Called once when the task stops (close devices, sockets).
    fn close(&mut self) {}
}

/// Runs a [`SkeletonSource`] as a daemon [`Source`].
pub struct SkeletonSourceTask {
    pub source: Box<dyn SkeletonSource>,
}

impl SkeletonSourceTask {
    pub fn new(source: impl SkeletonSource + 'static) -> SkeletonSourceTask {
        SkeletonSourceTask {
            source: Box::new(source),
        }
    }
}

/// Maps one skeleton event onto the daemon's source events.
pub fn to_source_event(name: &str, event: SkeletonEvent) -> SourceEvent {
    match event {
        SkeletonEvent::Skeleton(s) => SourceEvent::Skeleton(s),
        SkeletonEvent::Accel(a) => SourceEvent::Accel(a),
        SkeletonEvent::CameraPose(c) => SourceEvent::CameraPose(c),
        SkeletonEvent::Connected(detail) => SourceEvent::Connected {
            source: name.to_string(),
            detail,
        },
        SkeletonEvent::Disconnected(reason) => SourceEvent::Disconnected {
            source: name.to_string(),
            reason,
        },
        SkeletonEvent::Ended => SourceEvent::Ended {
            source: name.to_string(),
        },
    }
}

impl Source for SkeletonSourceTask {
    fn name(&self) -> String {
        self.source.name()
    }

    fn run(mut self: Box<Self>, sink: SampleSink, stop: StopFlag) {
        let name = self.source.name();
        let mut events = Vec::new();
        while !stop.is_stopped() {
            let alive = self.source.poll(Duration::from_millis(100), &mut events);
            for e in events.drain(..) {
                sink.send(to_source_event(&name, e));
            }
            if !alive {
                break;
            }
        }
        self.source.close();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Yields three frames, then ends.
    struct Three(u32);

    impl SkeletonSource for Three {
        fn name(&self) -> String {
            "three".into()
        }
        fn poll(&mut self, _timeout: Duration, out: &mut Vec<SkeletonEvent>) -> bool {
            if self.0 == 3 {
                out.push(SkeletonEvent::Ended);
                return false;
            }
            out.push(SkeletonEvent::Skeleton(SkeletonFrame::empty(self.0 as f64)));
            self.0 += 1;
            true
        }
    }

    #[test]
    fn the_task_forwards_every_event_and_stops_at_the_end() {
        let (sink, rx) = SampleSink::channel(16);
        Box::new(SkeletonSourceTask::new(Three(0))).run(sink, StopFlag::new());
        let got: Vec<SourceEvent> = rx.try_iter().collect();
        assert_eq!(got.len(), 4);
        assert_eq!(got[2].sample_t(), Some(2.0));
        assert_eq!(
            got[3],
            SourceEvent::Ended {
                source: "three".into()
            }
        );
    }
}
