//! The signal path's configuration (read from the daemon's config file).

use serde::{Deserialize, Serialize};

use super::{Butterworth2, SignalError};

/// Settings of the signal path. Every field has a default (the paper's values), so a config file
/// may give any subset of them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SignalSettings {
    /// The grid rate `t_k = k / rate_hz` (15 Hz).
    pub rate_hz: f64,
    /// The Butterworth low-pass cut-off (5 Hz), designed for `rate_hz`.
    pub cutoff_hz: f64,
    /// The longest gap between two samples that is interpolated across (0.25 s).
    pub max_gap_s: f64,
    /// The live filter's window (2 s = 30 ticks at 15 Hz).
    pub live_window_s: f64,
    /// The live filter's lag in ticks (5 = 0.333 s at 15 Hz).
    pub live_lag_ticks: usize,
    /// The total board load below which there is no centre of pressure (5 kg: "the board is
    /// loaded").
    pub min_load_kg: f64,
}

impl Default for SignalSettings {
    fn default() -> Self {
        Self {
            rate_hz: 15.0,
            cutoff_hz: 5.0,
            max_gap_s: 0.25,
            live_window_s: 2.0,
            live_lag_ticks: 5,
            min_load_kg: 5.0,
        }
    }
}

impl SignalSettings {
    /// The live window in ticks, `round(live_window_s · rate_hz)` (30 by default).
    pub fn live_window_ticks(&self) -> usize {
        let t = (self.live_window_s * self.rate_hz).round();
        if t.is_finite() && t >= 0.0 {
            t as usize
        } else {
            0
        }
    }

    /// The Butterworth filter these settings describe.
    pub fn butterworth(&self) -> Result<Butterworth2, SignalError> {
        Butterworth2::lowpass(self.cutoff_hz, self.rate_hz)
    }

    /// Checks every setting; the error names the first one that is wrong.
    pub fn validate(&self) -> Result<(), SignalError> {
        self.butterworth()?;
        if !(self.max_gap_s.is_finite() && self.max_gap_s >= 0.0) {
            return Err(SignalError::InvalidMaxGap {
                max_gap_s: self.max_gap_s,
            });
        }
        let window_ticks = self.live_window_ticks();
        if window_ticks == 0 || self.live_lag_ticks >= window_ticks {
            return Err(SignalError::InvalidLiveWindow {
                window_ticks,
                lag_ticks: self.live_lag_ticks,
            });
        }
        if !(self.min_load_kg.is_finite() && self.min_load_kg >= 0.0) {
            return Err(SignalError::InvalidMinLoad {
                min_load_kg: self.min_load_kg,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_partial_config() {
        let s = SignalSettings::default();
        assert_eq!(s.live_window_ticks(), 30);
        s.validate().unwrap();
        let p: SignalSettings = serde_json::from_str(r#"{"cutoff_hz": 4.0}"#).unwrap();
        assert_eq!(
            p,
            SignalSettings {
                cutoff_hz: 4.0,
                ..SignalSettings::default()
            }
        );
        let back: SignalSettings =
            serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
        assert_eq!(back, s);
        assert!(serde_json::from_str::<SignalSettings>(r#"{"cutof_hz": 4.0}"#).is_err());
    }

    #[test]
    fn validation() {
        let bad = [
            SignalSettings {
                cutoff_hz: 7.5,
                ..Default::default()
            },
            SignalSettings {
                rate_hz: 0.0,
                ..Default::default()
            },
            SignalSettings {
                max_gap_s: -1.0,
                ..Default::default()
            },
            SignalSettings {
                live_lag_ticks: 30,
                ..Default::default()
            },
            SignalSettings {
                live_window_s: 0.0,
                ..Default::default()
            },
            SignalSettings {
                min_load_kg: f64::NAN,
                ..Default::default()
            },
        ];
        for s in bad {
            assert!(s.validate().is_err(), "{s:?}");
        }
    }
}
