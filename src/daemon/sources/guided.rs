//! The guided simulated subject as a source (`source.kind = "guided"`): it steps onto the board
//! and follows the assessments' prompts (`SubjectCue`), produced as the clock goes, so what it
//! does next depends on what it was asked (src/simulate/guided.rs).

use std::time::{Duration, Instant};

use super::{Delivery, Source, SourceEvent, SubjectCue};
use crate::recording::Record;
use crate::simulate::guided::REACTION_S;
use crate::simulate::GuidedSubject;

/// Sample time produced per poll when unpaced.
const UNPACED_STEP_S: f64 = 0.1;
/// Paced, the least sample time produced at once (the board's interval).
const MIN_PACED_STEP_S: f64 = 0.01;
/// How far the subject may run ahead of the ticks the pipeline has processed, sample seconds,
/// until the pipeline says how far it needs ([`SubjectCue::set_lead_s`]). A person hears a
/// prompt when it is said; a subject that has produced less than its reaction time
/// ([`REACTION_S`]) past a prompt follows it exactly then, whatever the wall clock did.
const DEFAULT_LEAD_S: f64 = 0.5;
/// Without news from the pipeline for this long (wall time), run on regardless: a pipeline
/// stalled this long is not waiting for samples.
const STALL_WAIT: Duration = Duration::from_secs(10);
/// With `pause_while_waiting`: how long the subject goes on standing after the daemon began to
/// wait for a command, sample seconds (more than the pipeline's lead, so its ticks reach there).
pub const WAITING_HOLD_S: f64 = 1.0;

pub struct GuidedSource {
    subject_seed: u64,
    seed: u64,
    speed: f64,
    /// Stop the subject's time while the daemon waits for a command (tests: each command then
    /// lands on the same sample time whatever the wall clock).
    pause_while_waiting: bool,
    start: Instant,
    subject: Option<GuidedSubject>,
    cue: SubjectCue,
    seen: u64,
    wall0: Option<Instant>,
    produced_s: f64,
    records: Vec<Record>,
    /// The pipeline's progress as last seen, and when it last moved.
    processed: (Option<f64>, Instant),
    /// Paused while the daemon waits (told to `status` through the source's counters).
    paused: bool,
}

impl GuidedSource {
    pub fn new(
        subject_seed: u64,
        seed: u64,
        speed: f64,
        start_delay_s: f64,
        pause_while_waiting: bool,
        cue: SubjectCue,
    ) -> GuidedSource {
        GuidedSource {
            subject_seed,
            seed,
            speed,
            pause_while_waiting,
            start: Instant::now() + Duration::from_secs_f64(start_delay_s.max(0.0)),
            subject: None,
            cue,
            seen: 0,
            wall0: None,
            produced_s: 0.0,
            records: Vec::new(),
            processed: (None, Instant::now()),
            paused: false,
        }
    }
}

/// The source's counters in `status`: whether the subject's time stands while the daemon
/// waits for a command, and where.
fn paused_counters(paused: bool, sample_t: f64) -> SourceEvent {
    SourceEvent::Counters {
        source: "guided".to_string(),
        counters: serde_json::json!({
            "waiting_for_a_command": paused,
            "sample_t": sample_t,
        }),
    }
}

impl Source for GuidedSource {
    fn name(&self) -> String {
        "guided".to_string()
    }

    fn delivery(&self) -> Delivery {
        if self.speed > 0.0 {
            Delivery::DropOldest
        } else {
            Delivery::Wait
        }
    }

    fn poll(&mut self, timeout: Duration, out: &mut Vec<SourceEvent>) -> bool {
        let now = Instant::now();
        if now < self.start {
            std::thread::sleep((self.start - now).min(timeout));
            return true;
        }
        let Some(subject) = self.subject.as_mut() else {
            match GuidedSubject::new(self.subject_seed, self.seed) {
                Ok(s) => {
                    out.push(SourceEvent::Header(Box::new(s.header().clone())));
                    out.push(SourceEvent::connected(
                        "guided",
                        format!(
                            "simulated subject {} following the assessments' prompts",
                            self.subject_seed
                        ),
                    ));
                    self.subject = Some(s);
                    self.wall0 = Some(Instant::now());
                    return true;
                }
                Err(e) => {
                    tracing::error!("guided: {e}");
                    out.push(SourceEvent::disconnected("guided", e.to_string()));
                    return false;
                }
            }
        };
        // the progress first: a prompt said before it is taken below
        let progress = self.cue.progress();
        if let Some((said_t, cue)) = self.cue.take_new(&mut self.seen) {
            // heard when said; never before what was already produced (a subject far ahead
            // of the pipeline, which the lead below prevents, follows it late)
            subject.cue(said_t.max(self.produced_s - REACTION_S), cue);
        }
        let paced_until = (self.speed > 0.0).then(|| {
            let wall0 = *self.wall0.get_or_insert(now);
            wall0.elapsed().as_secs_f64() * self.speed
        });
        let mut until = paced_until.unwrap_or(self.produced_s + UNPACED_STEP_S);
        if progress.processed_t != self.processed.0 {
            self.processed = (progress.processed_t, Instant::now());
        }
        if let Some(p) = progress.processed_t {
            if self.processed.1.elapsed() < STALL_WAIT {
                until = until.min(p + progress.lead_s.unwrap_or(DEFAULT_LEAD_S));
            }
        }
        let waiting = progress.waiting_from_t.filter(|_| self.pause_while_waiting);
        if let Some(w) = waiting {
            until = until.min(w + WAITING_HOLD_S);
        }
        // the wall clock is the limit: produce a board interval at least, not slivers
        let wall_bound = paced_until.is_some_and(|p| until >= p);
        if until <= self.produced_s || (wall_bound && until - self.produced_s < MIN_PACED_STEP_S) {
            let held = waiting.is_some_and(|w| until >= w + WAITING_HOLD_S);
            if held && !self.paused {
                self.paused = true;
                out.push(paused_counters(true, self.produced_s));
            }
            // nothing to produce yet: the wall clock, the pipeline or a command moves it on
            let nap = if wall_bound { 10 } else { 1 };
            std::thread::sleep(timeout.min(Duration::from_millis(nap)));
            return true;
        }
        if self.paused {
            self.paused = false;
            // paced again from here, not from before the pause
            if self.speed > 0.0 {
                self.wall0 = Instant::now()
                    .checked_sub(Duration::from_secs_f64(self.produced_s / self.speed));
            }
            out.push(paused_counters(false, self.produced_s));
        }
        subject.advance(until, &mut self.records);
        self.produced_s = self.produced_s.max(until);
        for r in self.records.drain(..) {
            out.push(match r {
                Record::Board(b) => SourceEvent::Board(b),
                Record::Skeleton(s) => SourceEvent::Skeleton(s),
                Record::Accel(a) => SourceEvent::Accel(a),
                Record::Mark(_) => continue,
            });
        }
        true
    }
}
