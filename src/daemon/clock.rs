//! The clock the pipeline and the sources read: the host's monotonic clock live, a clock the
//! replay drives when it runs as fast as possible. Injected, so the pipeline code is the same.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// Seconds since the daemon's start, monotonic.
pub trait Clock: Send + Sync {
    fn now_s(&self) -> f64;
}

/// The host's monotonic clock, counted from `origin`.
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    origin: Instant,
}

impl MonotonicClock {
    pub fn new() -> MonotonicClock {
        MonotonicClock {
            origin: Instant::now(),
        }
    }

    /// Seconds from the origin to `at` (a driver's arrival stamp); 0 for instants before it.
    pub fn seconds_at(&self, at: Instant) -> f64 {
        at.saturating_duration_since(self.origin).as_secs_f64()
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for MonotonicClock {
    fn now_s(&self) -> f64 {
        self.origin.elapsed().as_secs_f64()
    }
}

/// A clock that only moves when told to (replay as fast as possible, tests). Never goes back.
#[derive(Debug, Clone, Default)]
pub struct ManualClock {
    bits: Arc<AtomicU64>,
}

impl ManualClock {
    pub fn new() -> ManualClock {
        ManualClock::default()
    }

    /// Moves the clock to `t` if that is later than now.
    pub fn advance_to(&self, t: f64) {
        let mut cur = self.bits.load(Ordering::Acquire);
        while f64::from_bits(cur) < t {
            match self
                .bits
                .compare_exchange(cur, t.to_bits(), Ordering::AcqRel, Ordering::Acquire)
            {
                Ok(_) => break,
                Err(actual) => cur = actual,
            }
        }
    }
}

impl Clock for ManualClock {
    fn now_s(&self) -> f64 {
        f64::from_bits(self.bits.load(Ordering::Acquire))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manual_clock_never_goes_back() {
        let c = ManualClock::new();
        c.advance_to(2.0);
        c.advance_to(1.0);
        assert_eq!(c.now_s(), 2.0);
        let d = c.clone();
        d.advance_to(3.5);
        assert_eq!(c.now_s(), 3.5);
    }
}
