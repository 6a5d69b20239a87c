//! Live zero-phase filtering: a sliding-window approximation of [`super::filtfilt_runs`].
//!
//! At every tick the current run of consecutive valid ticks (at most `window_ticks` of it) is
//! filtered forward and backward with [`Butterworth2::filtfilt`], and the value `lag_ticks`
//! before the newest tick is emitted: it has `lag_ticks` ticks of future to settle the backward
//! pass. With the paper's filter (5 Hz at 15 Hz, pole radius ≈ 0.49) the backward pass's start-up
//! has decayed to ≈ 0.49⁵ ≈ 3 % after 5 ticks; see `docs/signal.md` for the measured error.

use std::collections::VecDeque;

use super::{Butterworth2, SignalError};

/// A sliding-window zero-phase filter for `N` channels on the tick grid.
#[derive(Debug, Clone)]
pub struct SlidingZeroPhase<const N: usize> {
    filter: Butterworth2,
    window_ticks: usize,
    lag_ticks: usize,
    /// The newest `window_ticks` values of the current run, oldest first.
    run: VecDeque<[f64; N]>,
    /// The tick of the newest value in `run` (meaningful when `run` is not empty).
    run_last: i64,
    /// How many of the newest values in `run` have not been emitted yet (≤ `lag_ticks`).
    pending: usize,
    /// The last tick given to `push`, to ignore repeated or out-of-order ticks.
    last_k: Option<i64>,
    /// Scratch buffers, reused (the filter runs at every tick: no allocation per tick).
    scratch: Vec<f64>,
    filtered_scratch: Vec<f64>,
    values_scratch: Vec<[f64; N]>,
}

/// Default window: 30 ticks = 2 s at 15 Hz.
pub const DEFAULT_WINDOW_TICKS: usize = 30;
/// Default lag: 5 ticks = 0.333 s at 15 Hz.
pub const DEFAULT_LAG_TICKS: usize = 5;

impl<const N: usize> SlidingZeroPhase<N> {
    /// A live filter that refilters the newest `window_ticks` ticks of the current run at every
    /// tick and emits with a delay of `lag_ticks`. Needs `lag_ticks < window_ticks`.
    pub fn new(
        filter: Butterworth2,
        window_ticks: usize,
        lag_ticks: usize,
    ) -> Result<Self, SignalError> {
        if window_ticks == 0 || lag_ticks >= window_ticks {
            return Err(SignalError::InvalidLiveWindow {
                window_ticks,
                lag_ticks,
            });
        }
        Ok(Self {
            filter,
            window_ticks,
            lag_ticks,
            run: VecDeque::with_capacity(window_ticks + 1),
            run_last: 0,
            pending: 0,
            last_k: None,
            scratch: Vec::with_capacity(window_ticks),
            filtered_scratch: Vec::new(),
            values_scratch: Vec::new(),
        })
    }

    /// The delay of the output, in ticks.
    pub fn lag_ticks(&self) -> usize {
        self.lag_ticks
    }

    /// The window length, in ticks.
    pub fn window_ticks(&self) -> usize {
        self.window_ticks
    }

    /// Filters the current run (each channel on its own) and calls `emit(position, value)` for
    /// the `count` positions from `from` (0 = oldest in the buffer).
    fn filtered(&mut self, from: usize, count: usize, mut emit: impl FnMut(usize, [f64; N])) {
        let mut values = std::mem::take(&mut self.values_scratch);
        values.clear();
        values.resize(count, [0.0; N]);
        for c in 0..N {
            self.scratch.clear();
            self.scratch.extend(self.run.iter().map(|v| v[c]));
            self.filter
                .filtfilt_into(&self.scratch, &mut self.filtered_scratch);
            for (i, v) in values.iter_mut().enumerate() {
                v[c] = self.filtered_scratch[from + i];
            }
        }
        for (i, v) in values.iter().enumerate() {
            emit(from + i, *v);
        }
        self.values_scratch = values;
    }

    /// Emits every pending tick of the current run, filtered with the run as it is, and ends
    /// the run.
    fn end_run(&mut self, out: &mut Vec<(i64, Option<[f64; N]>)>) {
        if self.pending > 0 {
            let len = self.run.len();
            let from = len - self.pending;
            let first_k = self.run_last - (self.pending as i64 - 1);
            self.filtered(from, self.pending, |i, v| {
                out.push((first_k + (i - from) as i64, Some(v)))
            });
        }
        self.run.clear();
        self.pending = 0;
    }

    /// Adds tick `k` (`None` = invalid) and appends the output ticks now known to `out`.
    ///
    /// Normally one tick comes out, `k − lag_ticks`. When `x` is `None`, or `k` skips ticks, the
    /// run ends: its pending ticks are emitted at once (filtered with the run as it is), then
    /// every skipped tick and, if `x` is `None`, tick `k` itself, as `None`. So the output is
    /// every tick from the first input on, in order, each exactly once. Ticks `k` not after the
    /// previous one are ignored.
    pub fn push(&mut self, k: i64, x: Option<[f64; N]>, out: &mut Vec<(i64, Option<[f64; N]>)>) {
        if let Some(last) = self.last_k {
            if k <= last {
                return;
            }
            if k > last + 1 || x.is_none() {
                self.end_run(out);
                out.extend((last + 1..k).map(|j| (j, None)));
            }
        }
        self.last_k = Some(k);
        let x = match x {
            Some(x) if x.iter().all(|v| v.is_finite()) => x,
            _ => {
                // A non-finite value is treated as an invalid tick: it must not poison the run.
                self.end_run(out);
                out.push((k, None));
                return;
            }
        };
        self.run.push_back(x);
        if self.run.len() > self.window_ticks {
            self.run.pop_front();
        }
        self.run_last = k;
        self.pending += 1;
        if self.pending > self.lag_ticks {
            let pos = self.run.len() - self.pending;
            let kk = k - (self.pending as i64 - 1);
            self.filtered(pos, 1, |_, v| out.push((kk, Some(v))));
            self.pending -= 1;
        }
    }

    /// Emits the pending ticks at the end of the stream (filtered with the run as it is).
    /// Later `push`es continue after the flushed ticks as after a gap.
    pub fn flush(&mut self, out: &mut Vec<(i64, Option<[f64; N]>)>) {
        self.end_run(out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn filter() -> Butterworth2 {
        Butterworth2::lowpass(5.0, 15.0).unwrap()
    }

    #[test]
    fn refuses_bad_windows() {
        assert!(SlidingZeroPhase::<1>::new(filter(), 0, 0).is_err());
        assert!(SlidingZeroPhase::<1>::new(filter(), 5, 5).is_err());
        assert!(SlidingZeroPhase::<1>::new(filter(), 1, 0).is_ok());
    }

    #[test]
    fn one_output_per_input_delayed_by_lag() {
        let mut f = SlidingZeroPhase::<1>::new(filter(), 30, 5).unwrap();
        let mut out = Vec::new();
        for k in 0..5 {
            f.push(k, Some([k as f64]), &mut out);
            assert!(out.is_empty());
        }
        for k in 5..100 {
            f.push(k, Some([k as f64]), &mut out);
            assert_eq!(out.len(), (k - 4) as usize);
            assert_eq!(out.last().unwrap().0, k - 5);
        }
        f.flush(&mut out);
        let ks: Vec<i64> = out.iter().map(|(k, _)| *k).collect();
        assert_eq!(ks, (0..100).collect::<Vec<_>>());
        // A ramp is kept up to the passes' start-up transients (scipy gives 0.0039 for the
        // first output, filtfilt of 6 ticks with padlen 5).
        for (k, v) in &out {
            assert!((v.unwrap()[0] - *k as f64).abs() < 5e-3, "{k}: {v:?}");
        }
    }

    #[test]
    fn lag_zero_window_one_is_the_identity() {
        let mut f = SlidingZeroPhase::<2>::new(filter(), 1, 0).unwrap();
        let mut out = Vec::new();
        f.push(3, Some([1.0, 2.0]), &mut out);
        f.push(4, Some([5.0, -2.0]), &mut out);
        assert_eq!(out, vec![(3, Some([1.0, 2.0])), (4, Some([5.0, -2.0]))]);
    }
}
