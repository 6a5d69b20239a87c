//! The channel from the source threads to the pipeline, and the flags the pipeline and the
//! daemon raise towards the sources.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use crossbeam_channel::{Receiver, Sender, TrySendError};

use super::SourceEvent;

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

/// What the subject is being asked to do (an assessment's prompt, as a [`Cue`]), from the
/// pipeline to a source that plays a subject who follows it (the guided simulated subject). A
/// person hears the prompt; this is the simulator's ear.
#[derive(Debug, Clone, Default)]
pub struct SubjectCue(Arc<std::sync::Mutex<CueState>>);

#[derive(Debug, Default)]
struct CueState {
    said: u64,
    cue: Option<(f64, crate::assessment::Cue)>,
    /// The newest tick the pipeline has processed (a listener stays close behind what it hears).
    processed_t: Option<f64>,
    /// How far past `processed_t` the pipeline needs samples to emit its next tick (its live
    /// lag and a tick), s; `None` until the pipeline says.
    lead_s: Option<f64>,
    /// The daemon waits for a person's command (no assessment runs, or one awaits the
    /// therapist's confirmation) since this tick.
    waiting_from_t: Option<f64>,
}

/// What the pipeline last told the listener, read in one go.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CueProgress {
    pub processed_t: Option<f64>,
    pub lead_s: Option<f64>,
    pub waiting_from_t: Option<f64>,
}

impl SubjectCue {
    fn state(&self) -> std::sync::MutexGuard<'_, CueState> {
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The pipeline has processed its ticks up to `t`. Called after the prompts of those ticks
    /// are said, so a listener that sees `t` also sees every prompt said up to it.
    pub fn processed(&self, t: f64) {
        self.state().processed_t = Some(t);
    }

    pub fn processed_t(&self) -> Option<f64> {
        self.state().processed_t
    }

    /// How far past its newest processed tick the pipeline needs samples, s.
    pub fn set_lead_s(&self, lead_s: f64) {
        self.state().lead_s = Some(lead_s);
    }

    /// The daemon waits for a command since tick `t` (kept while it goes on waiting), or no
    /// longer waits (`None`).
    pub fn set_waiting(&self, t: Option<f64>) {
        let mut g = self.state();
        g.waiting_from_t = match (g.waiting_from_t, t) {
            (Some(since), Some(_)) => Some(since),
            (_, t) => t,
        };
    }

    /// The pipeline's progress. Read before [`take_new`](Self::take_new): a prompt said by
    /// then is taken with it.
    pub fn progress(&self) -> CueProgress {
        let g = self.state();
        CueProgress {
            processed_t: g.processed_t,
            lead_s: g.lead_s,
            waiting_from_t: g.waiting_from_t,
        }
    }

    /// The prompt said at `t` (the pipeline's timeline).
    pub fn say(&self, t: f64, cue: crate::assessment::Cue) {
        let mut g = self.state();
        g.said += 1;
        g.cue = Some((t, cue));
    }

    /// The latest cue if it is newer than `seen` (which is updated).
    pub fn take_new(&self, seen: &mut u64) -> Option<(f64, crate::assessment::Cue)> {
        let g = self.state();
        if g.said == *seen {
            return None;
        }
        *seen = g.said;
        g.cue
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wait_keeps_its_start_until_it_ends() {
        let cue = SubjectCue::default();
        assert_eq!(cue.progress().waiting_from_t, None);
        cue.set_waiting(Some(3.0));
        cue.set_waiting(Some(4.0));
        assert_eq!(cue.progress().waiting_from_t, Some(3.0));
        cue.set_waiting(None);
        cue.set_waiting(Some(5.0));
        assert_eq!(cue.progress().waiting_from_t, Some(5.0));
        cue.processed(5.2);
        cue.set_lead_s(0.4);
        assert_eq!(
            cue.progress(),
            CueProgress {
                processed_t: Some(5.2),
                lead_s: Some(0.4),
                waiting_from_t: Some(5.0),
            }
        );
    }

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
