//! The signal path: centre of pressure, 15 Hz resampling, zero-phase Butterworth filtering.
//!
//! Data flow (see `docs/signal.md` and `docs/spec/sesc-model.md` §6):
//!
//! 1. [`cop::centre_of_pressure`] turns the board's four loads into a CoP at the board's rate.
//! 2. [`resample::GridResampler`] linearly interpolates each channel group (CoP + load, each
//!    joint) onto the grid `t_k = k / rate`, never across a gap longer than `max_gap_s`.
//! 3. Offline, [`filtfilt_runs`] applies the zero-phase Butterworth
//!    ([`butterworth::Butterworth2::filtfilt`], equal to `scipy.signal.filtfilt`) to each run of
//!    valid ticks ([`streaming::StreamingZeroPhase`] gives the same in constant memory); live,
//!    [`sliding::SlidingZeroPhase`] approximates it with a sliding window and a fixed lag.

pub mod butterworth;
pub mod cop;
pub mod resample;
mod settings;
pub mod sliding;
pub mod streaming;

pub use butterworth::Butterworth2;
pub use cop::{centre_of_pressure, total_load_kg, CentreOfPressure};
pub use resample::{tick_time, GridResampler};
pub use settings::SignalSettings;
pub use sliding::SlidingZeroPhase;
pub use streaming::{StreamingZeroPhase, TickSink};

/// Errors of the signal path: all of them are invalid parameters, found at construction.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SignalError {
    /// The cut-off must be finite and in (0, sample_rate / 2).
    #[error("Butterworth cut-off {cutoff_hz} Hz must be more than 0 and less than {} Hz (half the sample rate of {sample_rate_hz} Hz)", sample_rate_hz / 2.0)]
    InvalidCutoff { cutoff_hz: f64, sample_rate_hz: f64 },
    /// A sample (or grid) rate must be finite and positive.
    #[error("rate {rate_hz} Hz must be finite and positive")]
    InvalidRate { rate_hz: f64 },
    /// The largest gap the resampler may bridge must be finite and non-negative.
    #[error("maximum interpolation gap {max_gap_s} s must be finite and non-negative")]
    InvalidMaxGap { max_gap_s: f64 },
    /// The live filter needs at least one tick of window and a lag shorter than the window.
    #[error("live filter window of {window_ticks} ticks must be at least 1 and longer than its lag of {lag_ticks} ticks")]
    InvalidLiveWindow {
        window_ticks: usize,
        lag_ticks: usize,
    },
    /// The minimum load must be finite and non-negative.
    #[error("minimum board load {min_load_kg} kg must be finite and non-negative")]
    InvalidMinLoad { min_load_kg: f64 },
}

/// Zero-phase filters each maximal run of valid ticks on its own ([`Butterworth2::filtfilt`]);
/// invalid ticks stay invalid, and the filter never runs across one. Runs of length 1 are
/// returned unchanged (see [`Butterworth2::filtfilt`] for short runs).
pub fn filtfilt_runs(filter: &Butterworth2, x: &[Option<f64>]) -> Vec<Option<f64>> {
    let mut out = Vec::with_capacity(x.len());
    let mut run: Vec<f64> = Vec::new();
    for v in x {
        match v {
            Some(v) => run.push(*v),
            None => {
                out.extend(filter.filtfilt(&run).into_iter().map(Some));
                run.clear();
                out.push(None);
            }
        }
    }
    out.extend(filter.filtfilt(&run).into_iter().map(Some));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filtfilt_runs_keeps_gaps_and_filters_runs_alone() {
        let f = Butterworth2::lowpass(5.0, 15.0).unwrap();
        let a: Vec<f64> = (0..20).map(|i| (i as f64 * 0.7).sin()).collect();
        let b: Vec<f64> = (0..3).map(|i| 100.0 + i as f64).collect();
        let mut x: Vec<Option<f64>> = vec![None];
        x.extend(a.iter().copied().map(Some));
        x.push(None);
        x.push(None);
        x.extend(b.iter().copied().map(Some));
        let y = filtfilt_runs(&f, &x);
        assert_eq!(y.len(), x.len());
        let mut expect: Vec<Option<f64>> = vec![None];
        expect.extend(f.filtfilt(&a).into_iter().map(Some));
        expect.push(None);
        expect.push(None);
        expect.extend(f.filtfilt(&b).into_iter().map(Some));
        assert_eq!(y, expect);
        assert_eq!(filtfilt_runs(&f, &[]), vec![]);
        assert_eq!(filtfilt_runs(&f, &[None, Some(2.0)]), vec![None, Some(2.0)]);
    }
}
