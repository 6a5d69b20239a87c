//! The guided simulated subject as a source (`source.kind = "guided"`): it steps onto the board
//! and follows the assessments' prompts (`SubjectCue`), produced as the clock goes, so what it
//! does next depends on what it was asked (src/simulate/guided.rs).

use std::time::{Duration, Instant};

use super::{Delivery, Source, SourceEvent, SubjectCue};
use crate::recording::Record;
use crate::simulate::GuidedSubject;

/// Sample time produced per poll when unpaced.
const UNPACED_STEP_S: f64 = 0.1;
/// How far the subject may run ahead of the ticks the pipeline has processed, sample seconds:
/// a person hears a prompt when it is said, so a subject far ahead of the pipeline (a slow
/// machine, a fast speed) would follow it late, outside the trial it was meant for.
const MAX_LEAD_S: f64 = 1.5;
/// Without news from the pipeline for this long (wall time), run on regardless.
const STALL_WAIT: Duration = Duration::from_secs(2);

pub struct GuidedSource {
    subject_seed: u64,
    seed: u64,
    speed: f64,
    start: Instant,
    subject: Option<GuidedSubject>,
    cue: SubjectCue,
    seen: u64,
    wall0: Option<Instant>,
    produced_s: f64,
    records: Vec<Record>,
    /// The pipeline's progress as last seen, and when it last moved.
    processed: (Option<f64>, Instant),
}

impl GuidedSource {
    pub fn new(
        subject_seed: u64,
        seed: u64,
        speed: f64,
        start_delay_s: f64,
        cue: SubjectCue,
    ) -> GuidedSource {
        GuidedSource {
            subject_seed,
            seed,
            speed,
            start: Instant::now() + Duration::from_secs_f64(start_delay_s.max(0.0)),
            subject: None,
            cue,
            seen: 0,
            wall0: None,
            produced_s: 0.0,
            records: Vec::new(),
            processed: (None, Instant::now()),
        }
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
        if let Some((_, cue)) = self.cue.take_new(&mut self.seen) {
            // heard now: at the newest sample time produced
            subject.cue(self.produced_s, cue);
        }
        let mut until = if self.speed > 0.0 {
            let wall0 = self.wall0.unwrap_or(now);
            // small steps, so a cue is followed within a few hundredths of sample time
            std::thread::sleep(timeout.min(Duration::from_millis(10)));
            wall0.elapsed().as_secs_f64() * self.speed
        } else {
            self.produced_s + UNPACED_STEP_S
        };
        let processed = self.cue.processed_t();
        if processed != self.processed.0 {
            self.processed = (processed, Instant::now());
        }
        if let Some(p) = processed {
            if self.processed.1.elapsed() < STALL_WAIT {
                until = until.min(p + MAX_LEAD_S);
            }
        }
        if until <= self.produced_s {
            return true;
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
