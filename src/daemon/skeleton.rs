//! Skeleton sources: every way the daemon gets a skeleton (the built-in depth tracker on a
//! Kinect, an external tracker over a socket, a recording) behind one trait. Each gives the 15
//! canonical joints (recording-format.md) in the camera frame, in metres, stamped on arrival on
//! the daemon's clock; the pipeline never knows which one it is fed by.
//!
//! A [`SkeletonSource`] is pulled: [`SkeletonSource::poll`] waits a bounded time for its next
//! events. [`SkeletonSourceTask`] runs any of them on a source thread behind the daemon's
//! [`Source`] trait, so a skeleton source is tested without threads and run with them.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use crate::daemon::clock::{Clock, MonotonicClock};
use crate::daemon::source::{SampleSink, Source, SourceEvent, StopFlag};
use crate::recording::{AccelSample, CameraPoseEstimate, Record, RecordingReader, SkeletonFrame};

/// What a skeleton source yields. Times are seconds on the daemon's clock.
// Frames are ~1 kB inline, as in SourceEvent: boxing would cost an allocation per frame.
#[allow(clippy::large_enum_variant)]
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

/// The skeleton and accelerometer streams of a recording, played in real time as if a tracker
/// sent them now (stamped with the daemon's clock on sending; the recorded time goes to
/// `device_t`), beside live devices: a board session against a recorded skeleton. The
/// recording's camera pose, if its header has one, is announced first.
pub struct RecordingSkeletonSource {
    path: PathBuf,
    clock: MonotonicClock,
    repeat: bool,
    state: Option<Playing>,
    ended: bool,
}

struct Playing {
    records: Box<dyn Iterator<Item = Result<Record, crate::recording::RecordingError>> + Send>,
    /// Wall instant of the recording's first sample, and that sample's time.
    wall0: Instant,
    t0: Option<f64>,
    pending: Option<Record>,
}

impl RecordingSkeletonSource {
    pub fn new(path: PathBuf, clock: MonotonicClock, repeat: bool) -> RecordingSkeletonSource {
        RecordingSkeletonSource {
            path,
            clock,
            repeat,
            state: None,
            ended: false,
        }
    }

    fn start(&mut self, out: &mut Vec<SkeletonEvent>) -> bool {
        match RecordingReader::open(&self.path) {
            Ok(reader) => {
                if let Some(pose) = reader.header().camera.pose_in_board {
                    out.push(SkeletonEvent::CameraPose(CameraPoseEstimate {
                        pose,
                        height_above_floor_m: f64::NAN,
                        pitch_degs: f64::NAN,
                        roll_degs: f64::NAN,
                        board_found: false,
                    }));
                }
                out.push(SkeletonEvent::Connected(format!(
                    "replaying the skeletons of {}",
                    self.path.display()
                )));
                self.state = Some(Playing {
                    records: Box::new(reader.merged()),
                    wall0: Instant::now(),
                    t0: None,
                    pending: None,
                });
                true
            }
            Err(e) => {
                out.push(SkeletonEvent::Disconnected(e.to_string()));
                self.ended = true;
                false
            }
        }
    }
}

impl SkeletonSource for RecordingSkeletonSource {
    fn name(&self) -> String {
        "skeleton-replay".into()
    }

    fn poll(&mut self, timeout: Duration, out: &mut Vec<SkeletonEvent>) -> bool {
        if self.ended {
            return false;
        }
        if self.state.is_none() && !self.start(out) {
            return false;
        }
        let deadline = Instant::now() + timeout;
        loop {
            let Some(p) = self.state.as_mut() else {
                return true;
            };
            let next = match p.pending.take() {
                Some(r) => Some(Ok(r)),
                None => p.records.next(),
            };
            let record = match next {
                Some(Ok(r @ (Record::Skeleton(_) | Record::Accel(_)))) => r,
                Some(Ok(_)) => continue,
                Some(Err(e)) => {
                    out.push(SkeletonEvent::Disconnected(e.to_string()));
                    self.state = None;
                    self.ended = !self.repeat;
                    return !self.ended;
                }
                None => {
                    out.push(SkeletonEvent::Ended);
                    self.state = None;
                    self.ended = !self.repeat;
                    return !self.ended;
                }
            };
            let t0 = *p.t0.get_or_insert(record.t());
            let due = p.wall0 + Duration::from_secs_f64((record.t() - t0).max(0.0));
            let now = Instant::now();
            if due > now {
                if due > deadline {
                    p.pending = Some(record);
                    std::thread::sleep(deadline.saturating_duration_since(now));
                    return true;
                }
                std::thread::sleep(due - now);
            }
            let t = self.clock.now_s();
            out.push(match record {
                Record::Skeleton(mut s) => {
                    s.device_t = Some(s.t);
                    s.t = t;
                    SkeletonEvent::Skeleton(s)
                }
                Record::Accel(mut a) => {
                    a.device_t = Some(a.t);
                    a.t = t;
                    SkeletonEvent::Accel(a)
                }
                _ => unreachable!("filtered above"),
            });
            if Instant::now() >= deadline {
                return true;
            }
        }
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
    fn a_recording_replays_its_skeletons_in_real_time_on_the_daemon_clock() {
        use crate::recording::{BoardSample, Header, Joint, RecordingWriter};
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rec.jsonl");
        let mut w = RecordingWriter::create(&path, &Header::new()).unwrap();
        for i in 0..4 {
            let t = 5.0 + i as f64 * 0.1;
            w.write(&Record::Board(BoardSample::new(t, [10.0; 4])))
                .unwrap();
            let mut s = SkeletonFrame::empty(t);
            s.set_joint(Joint::Head, [0.0, 0.6, 2.5 + i as f64]);
            w.write(&Record::Skeleton(s)).unwrap();
        }
        w.write(&Record::Accel(AccelSample {
            t: 5.35,
            mps2: [0.0, -9.8, 0.0],
            device_t: None,
        }))
        .unwrap();
        w.finish().unwrap();
        let clock = MonotonicClock::new();
        let mut src = RecordingSkeletonSource::new(path, clock, false);
        let started = Instant::now();
        let mut out = Vec::new();
        while src.poll(Duration::from_millis(50), &mut out) {}
        let wall = started.elapsed().as_secs_f64();
        assert!(wall >= 0.3, "played in real time: {wall} s");
        assert!(matches!(out[0], SkeletonEvent::Connected(_)));
        assert_eq!(out.last(), Some(&SkeletonEvent::Ended));
        let frames: Vec<&SkeletonFrame> = out
            .iter()
            .filter_map(|e| match e {
                SkeletonEvent::Skeleton(s) => Some(s),
                _ => None,
            })
            .collect();
        assert_eq!(frames.len(), 4, "board records are not a skeleton source's");
        assert_eq!(frames[3].device_t, Some(5.3));
        assert_eq!(frames[2].joint(Joint::Head), Some([0.0, 0.6, 4.5]));
        let gap = frames[3].t - frames[0].t;
        assert!(
            (gap - 0.3).abs() < 0.05,
            "stamped on the daemon clock: {gap}"
        );
        assert!(out
            .iter()
            .any(|e| matches!(e, SkeletonEvent::Accel(a) if a.device_t == Some(5.35))));
        // a missing file is reported, and the source ends
        let mut src = RecordingSkeletonSource::new(dir.path().join("nope.jsonl"), clock, true);
        let mut out = Vec::new();
        assert!(!src.poll(Duration::from_millis(10), &mut out));
        assert!(matches!(&out[0], SkeletonEvent::Disconnected(m) if m.contains("nope.jsonl")));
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
