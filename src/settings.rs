//! Analysis settings: the signal path, the static-posture detector, the identification limits
//! and a fallback camera pose: the sections of `config/sescd.toml` that the offline commands
//! share with the daemon (read by `daemon::config::DaemonConfig`).

use crate::identify::IdentificationSettings;
use crate::posture::PostureSettings;
use crate::recording::{rotation_defect, CameraPose};
use crate::signal::{SignalError, SignalSettings};

/// The camera pose to use when a recording's header has none.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSettings {
    /// `p_board = rotation · p_camera + translation_m`, rotation row by row.
    pub pose_in_board: Option<CameraPose>,
}

/// Everything the offline analysis (and the daemon's pipeline) is configured by.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AnalysisSettings {
    pub signal: SignalSettings,
    pub static_posture: PostureSettings,
    pub identification: IdentificationSettings,
    pub camera: CameraSettings,
}

/// A settings file that could not be used.
#[derive(Debug, thiserror::Error)]
pub enum SettingsError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
}

/// A setting out of range; [`InvalidSetting::key`] names it (`signal.cutoff_hz`, …).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidSetting {
    /// A signal setting, with the signal path's own reason.
    #[error("{key}: {source}")]
    Signal {
        key: &'static str,
        source: SignalError,
    },
    #[error("{key} must be a positive number, got {value}")]
    NotPositive { key: &'static str, value: f64 },
    #[error("{key} must be ≥ 0, got {value}")]
    Negative { key: &'static str, value: f64 },
    /// Outside a closed range, written as a range: "must be in 0..=1".
    #[error("{key} must be in {min}..={max}, got {value}")]
    OutOfRange {
        key: &'static str,
        value: f64,
        min: f64,
        max: f64,
    },
    /// The camera's rotation is not one (what is wrong with it).
    #[error("{key} {defect}")]
    NotARotation { key: &'static str, defect: String },
}

impl InvalidSetting {
    /// The configuration key (or keys, comma-separated) that is wrong.
    pub fn key(&self) -> &'static str {
        match self {
            InvalidSetting::Signal { key, .. }
            | InvalidSetting::NotPositive { key, .. }
            | InvalidSetting::Negative { key, .. }
            | InvalidSetting::OutOfRange { key, .. }
            | InvalidSetting::NotARotation { key, .. } => key,
        }
    }

    /// The key a signal setting's error is about.
    fn signal(source: SignalError) -> InvalidSetting {
        let key = match source {
            SignalError::InvalidCutoff { .. } => "signal.cutoff_hz",
            SignalError::InvalidRate { .. } => "signal.rate_hz",
            SignalError::InvalidMaxGap { .. } => "signal.max_gap_s",
            SignalError::InvalidLiveWindow { .. } => "signal.live_window_s, signal.live_lag_ticks",
            SignalError::InvalidMinLoad { .. } => "signal.min_load_kg",
        };
        InvalidSetting::Signal { key, source }
    }
}

impl AnalysisSettings {
    /// Range checks that serde cannot express; the error names the key.
    pub fn check(&self) -> Result<(), InvalidSetting> {
        self.signal.validate().map_err(InvalidSetting::signal)?;
        let positive = [
            ("static_posture.window_s", self.static_posture.window_s),
            (
                "static_posture.cop_std_max_mm",
                self.static_posture.cop_std_max_mm,
            ),
            (
                "static_posture.angle_std_max_deg",
                self.static_posture.angle_std_max_deg,
            ),
            (
                "identification.max_condition_number",
                self.identification.max_condition_number,
            ),
            ("identification.kappa_flag", self.identification.kappa_flag),
            (
                "identification.p_value_flag",
                self.identification.p_value_flag,
            ),
            (
                "identification.prior_max_sd_ratio",
                self.identification.prior_max_sd_ratio,
            ),
            (
                "identification.prior_max_relative_std_percent",
                self.identification.prior_max_relative_std_percent,
            ),
        ];
        for (key, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(InvalidSetting::NotPositive { key, value });
            }
        }
        // a probability
        let p = self.identification.p_value_flag;
        if p > 1.0 {
            return Err(InvalidSetting::OutOfRange {
                key: "identification.p_value_flag",
                value: p,
                min: 0.0,
                max: 1.0,
            });
        }
        // 0 switches the window tests off
        let non_negative = [
            (
                "static_posture.min_load_kg",
                self.static_posture.min_load_kg,
            ),
            (
                "static_posture.com_offset_max_mm",
                self.static_posture.com_offset_max_mm,
            ),
            (
                "static_posture.load_trend_max_kg",
                self.static_posture.load_trend_max_kg,
            ),
            // 0: the paper's CoP test alone
            (
                "static_posture.sway_cop_std_max_mm",
                self.static_posture.sway_cop_std_max_mm,
            ),
            (
                "static_posture.cop_drift_max_mm",
                self.static_posture.cop_drift_max_mm,
            ),
        ];
        for (key, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(InvalidSetting::Negative { key, value });
            }
        }
        if let Some(p) = &self.camera.pose_in_board {
            if let Some(defect) = rotation_defect(&p.rotation) {
                return Err(InvalidSetting::NotARotation {
                    key: "camera.pose_in_board.rotation",
                    defect,
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_name_the_key() {
        AnalysisSettings::default().check().unwrap();
        let mut s = AnalysisSettings::default();
        s.signal.cutoff_hz = 9.0;
        assert!(s
            .check()
            .unwrap_err()
            .to_string()
            .contains("signal.cutoff_hz"));
        let mut s = AnalysisSettings::default();
        s.static_posture.window_s = -1.0;
        assert!(s
            .check()
            .unwrap_err()
            .to_string()
            .contains("static_posture.window_s"));
        // the window tests: 0 switches one off, a negative or non-finite value is refused
        let mut s = AnalysisSettings::default();
        s.static_posture.com_offset_max_mm = 0.0;
        s.static_posture.load_trend_max_kg = 0.0;
        s.check().unwrap();
        s.static_posture.com_offset_max_mm = -2.0;
        assert!(s
            .check()
            .unwrap_err()
            .to_string()
            .contains("static_posture.com_offset_max_mm"));
        s.static_posture.com_offset_max_mm = 5.0;
        s.static_posture.load_trend_max_kg = f64::NAN;
        assert!(s
            .check()
            .unwrap_err()
            .to_string()
            .contains("static_posture.load_trend_max_kg"));
        // sway kept: 0 is the paper's test, a negative limit is refused
        let mut s = AnalysisSettings::default();
        s.static_posture.sway_cop_std_max_mm = 0.0;
        s.check().unwrap();
        s.static_posture.cop_drift_max_mm = -1.0;
        assert!(s
            .check()
            .unwrap_err()
            .to_string()
            .contains("static_posture.cop_drift_max_mm"));
        let mut s = AnalysisSettings::default();
        s.camera.pose_in_board = Some(CameraPose {
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]],
            translation_m: [0.0, 2.8, 0.8],
        });
        assert!(s
            .check()
            .unwrap_err()
            .to_string()
            .contains("camera.pose_in_board.rotation"));
    }
}
