//! The sources the daemon can run: a recording replayed, the simulated subject, the Balance
//! Board. Each runs on its own thread behind the [`Source`] trait.
//!
//! Replayed and simulated samples keep the times they were recorded with (their arrival stamps
//! at recording time), shifted to follow one another; the pipeline then runs on a clock that its
//! own events advance, whatever the replay speed, so the signal path sees the session exactly as
//! recorded. Device samples are stamped on arrival with the host's monotonic clock.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use wii_balance_board::{BoardEvent, BoardSource, Connector, JsonTareStore, SourceConfig};

use crate::daemon::clock::MonotonicClock;
use crate::daemon::source::{SampleSink, Source, SourceEvent, StopFlag, TareRequest};
use crate::recording::{BoardSample, Header, Record, RecordingError, RecordingReader};
use crate::simulate::{simulate, SimulationConfig};

/// Sleeps until `due`, waking every 50 ms to look at the stop flag. False if stopped.
fn sleep_until(due: Instant, stop: &StopFlag) -> bool {
    loop {
        if stop.is_stopped() {
            return false;
        }
        let now = Instant::now();
        if now >= due {
            return true;
        }
        std::thread::sleep((due - now).min(Duration::from_millis(50)));
    }
}

/// Sleeps `seconds` (the configured start delay), unless stopped first.
fn sleep_for(seconds: f64, stop: &StopFlag) -> bool {
    sleep_until(
        Instant::now() + Duration::from_secs_f64(seconds.max(0.0)),
        stop,
    )
}

/// Plays records: record time `t` becomes `base + t − first_t`. `speed` 0 = as fast as the
/// pipeline takes them (back-pressure instead of dropping). Returns the last time sent, or None
/// if stopped.
fn play(
    name: &str,
    header: Header,
    records: impl Iterator<Item = Result<Record, RecordingError>>,
    speed: f64,
    base: f64,
    sink: &SampleSink,
    stop: &StopFlag,
) -> Option<f64> {
    sink.send(SourceEvent::Header(Box::new(header)));
    sink.send(SourceEvent::Connected {
        source: name.to_string(),
        detail: if speed > 0.0 {
            format!("replaying at {speed}× real time")
        } else {
            "replaying as fast as possible".to_string()
        },
    });
    let wall0 = Instant::now();
    let mut first_t: Option<f64> = None;
    let mut last = base;
    for r in records {
        if stop.is_stopped() {
            return None;
        }
        let r = match r {
            Ok(r) => r,
            Err(e) => {
                tracing::error!("{name}: {e}");
                sink.send(SourceEvent::Disconnected {
                    source: name.to_string(),
                    reason: e.to_string(),
                });
                break;
            }
        };
        let t0 = *first_t.get_or_insert(r.t());
        let rel = (r.t() - t0).max(0.0);
        if speed > 0.0 && !sleep_until(wall0 + Duration::from_secs_f64(rel / speed), stop) {
            return None;
        }
        let t = base + rel;
        let event = match r {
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
            Record::Mark(_) => continue,
        };
        last = last.max(t);
        if speed > 0.0 {
            sink.send(event);
        } else {
            sink.send_blocking(event);
        }
    }
    Some(last)
}

/// A recording replayed into the pipeline.
pub struct ReplaySource {
    pub path: PathBuf,
    pub speed: f64,
    pub repeat: bool,
    pub start_delay_s: f64,
}

impl Source for ReplaySource {
    fn name(&self) -> String {
        "replay".to_string()
    }

    fn run(self: Box<Self>, sink: SampleSink, stop: StopFlag) {
        if !sleep_for(self.start_delay_s, &stop) {
            return;
        }
        let mut base = 0.0;
        loop {
            let reader = match RecordingReader::open(&self.path) {
                Ok(r) => r,
                Err(e) => {
                    tracing::error!("replay: {e}");
                    sink.send(SourceEvent::Disconnected {
                        source: "replay".into(),
                        reason: e.to_string(),
                    });
                    return;
                }
            };
            let header = reader.header().clone();
            let Some(last) = play(
                "replay",
                header,
                reader.merged(),
                self.speed,
                base,
                &sink,
                &stop,
            ) else {
                return;
            };
            send_ended(&sink, "replay", self.speed);
            base = last + 3.0;
            if !self.repeat || stop.is_stopped() {
                return;
            }
            if !sleep_until(Instant::now() + Duration::from_secs(1), &stop) {
                return;
            }
        }
    }
}

/// The simulated subject: sessions of `subject_seed` with seeds `seed`, `seed + 1`, …, one after
/// the other with a few seconds of empty board between them.
pub struct SimulatedSource {
    pub subject_seed: u64,
    pub seed: u64,
    /// 0 = forever.
    pub sessions: u64,
    pub speed: f64,
    pub start_delay_s: f64,
}

/// The end of a stream: waits for the pipeline to take everything before it when unpaced.
fn send_ended(sink: &SampleSink, name: &str, speed: f64) {
    let e = SourceEvent::Ended {
        source: name.to_string(),
    };
    if speed > 0.0 {
        sink.send(e);
    } else {
        sink.send_blocking(e);
    }
}

impl Source for SimulatedSource {
    fn name(&self) -> String {
        "simulated".to_string()
    }

    fn run(self: Box<Self>, sink: SampleSink, stop: StopFlag) {
        if !sleep_for(self.start_delay_s, &stop) {
            return;
        }
        let mut n = 0u64;
        let mut base = 0.0;
        while self.sessions == 0 || n < self.sessions {
            let mut config = SimulationConfig::new(self.seed + n);
            config.subject_seed = self.subject_seed;
            let session = match simulate(&config) {
                Ok(s) => s,
                Err(e) => {
                    tracing::error!("simulated: {e}");
                    return;
                }
            };
            let name = format!(
                "simulated (subject {}, session seed {})",
                self.subject_seed,
                self.seed + n
            );
            let Some(last) = play(
                &name,
                session.header,
                session.records.into_iter().map(Ok),
                self.speed,
                base,
                &sink,
                &stop,
            ) else {
                return;
            };
            send_ended(&sink, &name, self.speed);
            n += 1;
            // a few seconds of empty board (at the same speed) before the next session
            let gap_s = 3.0;
            if self.speed > 0.0
                && !sleep_until(
                    Instant::now() + Duration::from_secs_f64(gap_s / self.speed),
                    &stop,
                )
            {
                return;
            }
            base = last + gap_s;
        }
    }
}

/// The Wii Balance Board through its driver crate (any [`Connector`]: the system's devices,
/// or the emulated board in tests), samples stamped on arrival with the monotonic clock.
pub struct BoardDeviceSource<C: Connector + 'static> {
    pub connector: C,
    pub tare_path: PathBuf,
    pub clock: MonotonicClock,
    pub config: SourceConfig,
    /// Set by the pipeline's `tare` command.
    pub tare: TareRequest,
}

impl<C: Connector + 'static> Source for BoardDeviceSource<C> {
    fn name(&self) -> String {
        "board".to_string()
    }

    fn run(self: Box<Self>, sink: SampleSink, stop: StopFlag) {
        let this = *self;
        let board = match BoardSource::spawn(
            this.connector,
            JsonTareStore::new(this.tare_path),
            this.config,
        ) {
            Ok(b) => b,
            Err(e) => {
                tracing::error!("board: cannot start the driver thread: {e}");
                return;
            }
        };
        while !stop.is_stopped() {
            if this.tare.take() {
                board.request_tare();
            }
            let Ok(event) = board.events().recv_timeout(Duration::from_millis(100)) else {
                continue;
            };
            match event {
                BoardEvent::Sample(s) => {
                    let mut b = BoardSample::new(this.clock.seconds_at(s.at), s.kg);
                    b.raw = s.raw;
                    b.temp = s.temp.map(f64::from);
                    b.battery = s.battery.map(f64::from);
                    b.device_t = s.device_t.map(|d| d.as_secs_f64());
                    sink.send(SourceEvent::Board(b));
                }
                BoardEvent::Connected { address, transport } => sink.send(SourceEvent::Connected {
                    source: "board".into(),
                    detail: format!("{address} over {transport:?}"),
                }),
                BoardEvent::Disconnected { reason } => sink.send(SourceEvent::Disconnected {
                    source: "board".into(),
                    reason,
                }),
                BoardEvent::Rate { hz } => tracing::debug!("board: {hz:.1} samples/s"),
                BoardEvent::Tared {
                    address,
                    offsets_kg,
                } => {
                    tracing::info!("board {address}: tare {offsets_kg:?} kg");
                    sink.send(SourceEvent::Connected {
                        source: "board".into(),
                        detail: format!("{address}: tared, offsets {offsets_kg:.3?} kg"),
                    });
                }
                BoardEvent::TareRejected { reason } => {
                    tracing::warn!("board: tare refused: {reason}");
                    sink.send(SourceEvent::Connected {
                        source: "board".into(),
                        detail: format!("tare refused: {reason}"),
                    });
                }
            }
        }
        board.stop();
    }
}
