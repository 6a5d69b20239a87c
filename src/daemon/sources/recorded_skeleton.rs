//! A recording's skeleton and accelerometer streams as a live skeleton source, beside live
//! devices: a board session against a recorded skeleton.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use super::{Source, SourceEvent};
use crate::daemon::clock::{Clock, MonotonicClock};
use crate::recording::{CameraPoseEstimate, Record, RecordingReader};

const NAME: &str = "skeleton-replay";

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

    fn start(&mut self, out: &mut Vec<SourceEvent>) -> bool {
        match RecordingReader::open(&self.path) {
            Ok(reader) => {
                if let Some(pose) = reader.header().camera.pose_in_board {
                    out.push(SourceEvent::CameraPose(CameraPoseEstimate {
                        pose,
                        height_above_floor_m: f64::NAN,
                        pitch_degs: f64::NAN,
                        roll_degs: f64::NAN,
                        board_found: false,
                    }));
                }
                out.push(SourceEvent::connected(
                    NAME,
                    format!("replaying the skeletons of {}", self.path.display()),
                ));
                self.state = Some(Playing {
                    records: Box::new(reader.merged()),
                    wall0: Instant::now(),
                    t0: None,
                    pending: None,
                });
                true
            }
            Err(e) => {
                out.push(SourceEvent::disconnected(NAME, e.to_string()));
                self.ended = true;
                false
            }
        }
    }
}

impl Source for RecordingSkeletonSource {
    fn name(&self) -> String {
        NAME.into()
    }

    fn poll(&mut self, timeout: Duration, out: &mut Vec<SourceEvent>) -> bool {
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
                    out.push(SourceEvent::disconnected(NAME, e.to_string()));
                    self.state = None;
                    self.ended = !self.repeat;
                    return !self.ended;
                }
                None => {
                    out.push(SourceEvent::ended(NAME));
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
                    SourceEvent::Skeleton(s)
                }
                Record::Accel(mut a) => {
                    a.device_t = Some(a.t);
                    a.t = t;
                    SourceEvent::Accel(a)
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

    #[test]
    fn a_recording_replays_its_skeletons_in_real_time_on_the_daemon_clock() {
        use crate::recording::{
            AccelSample, BoardSample, Header, Joint, RecordingWriter, SkeletonFrame,
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rec.jsonl");
        let mut w = RecordingWriter::create(&path, &Header::new()).unwrap();
        for i in 0..4 {
            let t = 5.0 + i as f64 * 0.1;
            w.write(&Record::Board(BoardSample::new(t, [10.0; 4])))
                .unwrap();
            let mut s = SkeletonFrame::empty(t);
            s.set_joint(Joint::Head, [0.0, 0.6, 2.5 + i as f64]);
            w.write(&Record::Skeleton(Box::new(s))).unwrap();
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
        assert!(matches!(out[0], SourceEvent::Connected { .. }));
        assert_eq!(out.last(), Some(&SourceEvent::ended(NAME)));
        let frames: Vec<&SkeletonFrame> = out
            .iter()
            .filter_map(|e| match e {
                SourceEvent::Skeleton(s) => Some(&**s),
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
            .any(|e| matches!(e, SourceEvent::Accel(a) if a.device_t == Some(5.35))));
        // a missing file is reported, and the source ends
        let mut src = RecordingSkeletonSource::new(dir.path().join("nope.jsonl"), clock, true);
        let mut out = Vec::new();
        assert!(!src.poll(Duration::from_millis(10), &mut out));
        assert!(
            matches!(&out[0], SourceEvent::Disconnected { reason, .. } if reason.contains("nope.jsonl"))
        );
    }
}
