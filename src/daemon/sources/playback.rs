//! Sessions played into the pipeline: a recording replayed, and the simulated subject.
//!
//! Replayed and simulated samples keep the times they were recorded with (their arrival stamps
//! at recording time), shifted to follow one another; the pipeline then runs on a clock that its
//! own events advance, whatever the replay speed, so the signal path sees the session exactly as
//! recorded.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use super::{Delivery, Source, SourceEvent};
use crate::recording::{Header, Record, RecordingError, RecordingReader};
use crate::simulate::{simulate, SimulationConfig};

/// Records played per poll when unpaced (the runner then waits for room in the channel).
const UNPACED_BATCH: usize = 512;
/// Seconds of session time between two replays of a recording, and two simulated sessions.
const GAP_S: f64 = 3.0;
/// Wall time between two replays of a recording.
const REPEAT_PAUSE: Duration = Duration::from_secs(1);

type Records = Box<dyn Iterator<Item = Result<Record, RecordingError>> + Send>;

/// Sleeps until `due` or for `timeout`, whichever comes first; true once `due` has passed.
fn wait_until(due: Instant, timeout: Duration) -> bool {
    let now = Instant::now();
    if now >= due {
        return true;
    }
    std::thread::sleep((due - now).min(timeout));
    Instant::now() >= due
}

/// One session's records on their way out: record time `t` becomes `base + t − first_t`.
/// `speed` 0 = as fast as the pipeline takes them.
struct Player {
    name: String,
    records: Records,
    speed: f64,
    base: f64,
    wall0: Instant,
    first_t: Option<f64>,
    last: f64,
    pending: Option<Record>,
}

impl Player {
    /// Announces the session (its header, then the connection) and starts the clock.
    fn start(
        name: String,
        header: Header,
        records: Records,
        speed: f64,
        base: f64,
        out: &mut Vec<SourceEvent>,
    ) -> Player {
        out.push(SourceEvent::Header(Box::new(header)));
        out.push(SourceEvent::connected(
            &name,
            if speed > 0.0 {
                format!("replaying at {speed}× real time")
            } else {
                "replaying as fast as possible".to_string()
            },
        ));
        Player {
            name,
            records,
            speed,
            base,
            wall0: Instant::now(),
            first_t: None,
            last: base,
            pending: None,
        }
    }

    /// Plays what is due within `timeout`. Some(the last time sent) once the records are done
    /// (or unreadable: reported, and the session ends there).
    fn poll(&mut self, timeout: Duration, out: &mut Vec<SourceEvent>) -> Option<f64> {
        let deadline = Instant::now() + timeout;
        let mut played = 0usize;
        loop {
            let next = match self.pending.take() {
                Some(r) => Ok(r),
                None => match self.records.next() {
                    Some(r) => r,
                    None => return Some(self.last),
                },
            };
            let r = match next {
                Ok(Record::Mark(_)) => continue,
                Ok(r) => r,
                Err(e) => {
                    tracing::error!("{}: {e}", self.name);
                    out.push(SourceEvent::disconnected(&self.name, e.to_string()));
                    return Some(self.last);
                }
            };
            let t0 = *self.first_t.get_or_insert(r.t());
            let rel = (r.t() - t0).max(0.0);
            if self.speed > 0.0 {
                let due = self.wall0 + Duration::from_secs_f64(rel / self.speed);
                if due > Instant::now() {
                    // hand over what is due now, and wait at most until the deadline
                    let wait = deadline.saturating_duration_since(Instant::now());
                    if !out.is_empty() || !wait_until(due, wait) {
                        self.pending = Some(r);
                        return None;
                    }
                }
            } else if played == UNPACED_BATCH {
                self.pending = Some(r);
                return None;
            }
            let t = self.base + rel;
            out.push(match r {
                Record::Board(mut b) => {
                    b.t = t;
                    SourceEvent::Board(b)
                }
                Record::Skeleton(mut s) => {
                    s.t = t;
                    SourceEvent::Skeleton(s)
                }
                Record::Accel(mut a) => {
                    a.t = t;
                    SourceEvent::Accel(a)
                }
                Record::Mark(_) => unreachable!("skipped above"),
            });
            self.last = self.last.max(t);
            played += 1;
        }
    }
}

/// Where a finite source stands.
enum Phase {
    /// The configured start delay, or the pause between two sessions: the next one starts at
    /// `base` when the wall clock reaches `until`.
    Waiting {
        until: Instant,
        base: f64,
    },
    Playing(Box<Player>),
    Done,
}

fn delivery(speed: f64) -> Delivery {
    if speed > 0.0 {
        Delivery::DropOldest
    } else {
        Delivery::Wait
    }
}

fn start_delay(seconds: f64) -> Instant {
    Instant::now() + Duration::from_secs_f64(seconds.max(0.0))
}

/// A recording replayed into the pipeline.
pub struct ReplaySource {
    path: PathBuf,
    speed: f64,
    repeat: bool,
    phase: Phase,
}

impl ReplaySource {
    pub fn new(path: PathBuf, speed: f64, repeat: bool, start_delay_s: f64) -> ReplaySource {
        ReplaySource {
            path,
            speed,
            repeat,
            phase: Phase::Waiting {
                until: start_delay(start_delay_s),
                base: 0.0,
            },
        }
    }
}

impl Source for ReplaySource {
    fn name(&self) -> String {
        "replay".to_string()
    }

    fn delivery(&self) -> Delivery {
        delivery(self.speed)
    }

    fn poll(&mut self, timeout: Duration, out: &mut Vec<SourceEvent>) -> bool {
        match &mut self.phase {
            Phase::Done => false,
            Phase::Waiting { until, base } => {
                if !wait_until(*until, timeout) {
                    return true;
                }
                let base = *base;
                let reader = match RecordingReader::open(&self.path) {
                    Ok(r) => r,
                    Err(e) => {
                        tracing::error!("replay: {e}");
                        out.push(SourceEvent::disconnected("replay", e.to_string()));
                        self.phase = Phase::Done;
                        return false;
                    }
                };
                let header = reader.header().clone();
                let records: Records = Box::new(reader.merged());
                self.phase = Phase::Playing(Box::new(Player::start(
                    "replay".into(),
                    header,
                    records,
                    self.speed,
                    base,
                    out,
                )));
                true
            }
            Phase::Playing(player) => {
                let Some(last) = player.poll(timeout, out) else {
                    return true;
                };
                out.push(SourceEvent::ended("replay"));
                self.phase = if self.repeat {
                    Phase::Waiting {
                        until: Instant::now() + REPEAT_PAUSE,
                        base: last + GAP_S,
                    }
                } else {
                    Phase::Done
                };
                self.repeat
            }
        }
    }
}

/// The simulated subject: sessions of `subject_seed` with seeds `seed`, `seed + 1`, …, one after
/// the other with a few seconds of empty board between them.
pub struct SimulatedSource {
    subject_seed: u64,
    seed: u64,
    /// 0 = forever.
    sessions: u64,
    speed: f64,
    /// Sessions played so far.
    played: u64,
    phase: Phase,
}

impl SimulatedSource {
    pub fn new(
        subject_seed: u64,
        seed: u64,
        sessions: u64,
        speed: f64,
        start_delay_s: f64,
    ) -> SimulatedSource {
        SimulatedSource {
            subject_seed,
            seed,
            sessions,
            speed,
            played: 0,
            phase: Phase::Waiting {
                until: start_delay(start_delay_s),
                base: 0.0,
            },
        }
    }
}

impl Source for SimulatedSource {
    fn name(&self) -> String {
        "simulated".to_string()
    }

    fn delivery(&self) -> Delivery {
        delivery(self.speed)
    }

    fn poll(&mut self, timeout: Duration, out: &mut Vec<SourceEvent>) -> bool {
        match &mut self.phase {
            Phase::Done => false,
            Phase::Waiting { until, base } => {
                if !wait_until(*until, timeout) {
                    return true;
                }
                let base = *base;
                let seed = self.seed + self.played;
                let mut config = SimulationConfig::new(seed);
                config.subject_seed = self.subject_seed;
                let session = match simulate(&config) {
                    Ok(s) => s,
                    Err(e) => {
                        tracing::error!("simulated: {e}");
                        self.phase = Phase::Done;
                        return false;
                    }
                };
                let name = format!(
                    "simulated (subject {}, session seed {seed})",
                    self.subject_seed
                );
                let records: Records = Box::new(session.records.into_iter().map(Ok));
                self.phase = Phase::Playing(Box::new(Player::start(
                    name,
                    session.header,
                    records,
                    self.speed,
                    base,
                    out,
                )));
                true
            }
            Phase::Playing(player) => {
                let Some(last) = player.poll(timeout, out) else {
                    return true;
                };
                out.push(SourceEvent::ended(&player.name));
                self.played += 1;
                if self.sessions != 0 && self.played >= self.sessions {
                    self.phase = Phase::Done;
                    return false;
                }
                // a few seconds of empty board (at the same speed) before the next session
                let pause = if self.speed > 0.0 {
                    Duration::from_secs_f64(GAP_S / self.speed)
                } else {
                    Duration::ZERO
                };
                self.phase = Phase::Waiting {
                    until: Instant::now() + pause,
                    base: last + GAP_S,
                };
                true
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::{BoardSample, Mark, RecordingWriter};

    fn poll_all(src: &mut dyn Source) -> Vec<SourceEvent> {
        let mut out = Vec::new();
        while src.poll(Duration::from_millis(50), &mut out) {}
        out
    }

    #[test]
    fn a_replay_plays_every_sample_from_zero_then_ends() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rec.jsonl");
        let mut w = RecordingWriter::create(&path, &Header::new()).unwrap();
        for i in 0..4 {
            let t = 7.0 + i as f64 * 0.05;
            w.write(&Record::Board(BoardSample::new(t, [10.0; 4])))
                .unwrap();
        }
        w.write(&Record::Mark(Mark {
            t: 7.2,
            label: "end".into(),
        }))
        .unwrap();
        w.finish().unwrap();

        // unpaced: the runner waits for room instead of dropping
        let mut src = ReplaySource::new(path.clone(), 0.0, false, 0.0);
        assert_eq!(src.delivery(), Delivery::Wait);
        let out = poll_all(&mut src);
        assert!(matches!(out[0], SourceEvent::Header(_)));
        assert!(matches!(&out[1], SourceEvent::Connected { source, .. } if source == "replay"));
        let ts: Vec<f64> = out.iter().filter_map(SourceEvent::sample_t).collect();
        assert_eq!(ts.len(), 4, "marks are not replayed: {out:?}");
        assert!(
            (ts[0] - 0.0).abs() < 1e-9 && (ts[3] - 0.15).abs() < 1e-9,
            "{ts:?}"
        );
        assert_eq!(out.last(), Some(&SourceEvent::ended("replay")));

        // paced: real time
        let mut src = ReplaySource::new(path, 1.0, false, 0.0);
        assert_eq!(src.delivery(), Delivery::DropOldest);
        let started = Instant::now();
        let out = poll_all(&mut src);
        assert!(started.elapsed() >= Duration::from_millis(140));
        assert_eq!(out.iter().filter_map(SourceEvent::sample_t).count(), 4);
    }

    #[test]
    fn simulated_sessions_follow_one_another_on_one_timeline() {
        let mut src = SimulatedSource::new(1, 1, 2, 0.0, 0.0);
        let out = poll_all(&mut src);
        let ended: Vec<usize> = out
            .iter()
            .enumerate()
            .filter_map(|(i, e)| matches!(e, SourceEvent::Ended { .. }).then_some(i))
            .collect();
        assert_eq!(ended.len(), 2, "two sessions, then the source ends");
        let last_first = out[..ended[0]]
            .iter()
            .filter_map(SourceEvent::sample_t)
            .fold(f64::MIN, f64::max);
        let first_second = out[ended[0]..]
            .iter()
            .find_map(SourceEvent::sample_t)
            .unwrap();
        assert!(
            (first_second - (last_first + GAP_S)).abs() < 1e-9,
            "{last_first} then {first_second}"
        );
    }
}
