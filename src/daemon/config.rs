//! The daemon's configuration: `config/sescd.toml` documents every key and its default.
//! Unknown keys and bad values are errors that name the key (and the line, from toml).
//! The analysis sections (`signal`, `static_posture`, `identification`, `camera`) are the same
//! as the offline commands read.

use std::path::{Path, PathBuf};

use wii_balance_board::TransportChoice;

use crate::daemon::sources::bridge::{BridgeError, BridgeSettings};
use crate::daemon::sources::kinect::{KinectConfigError, KinectSettings};
use crate::daemon::sources::{BoardDevice, BoardSpec, EmulatedLoads, SkeletonSpec, SourcesSpec};
use crate::daemon::state::{CalibrationSettings, PresenceSettings};
use crate::identify::IdentificationSettings;
use crate::posture::PostureSettings;
use crate::server::{ServerConfig, ServerConfigError};
use crate::settings::{AnalysisSettings, CameraSettings, SettingsError};
use crate::signal::SignalSettings;
use crate::web::{WebConfig, WebConfigError};

/// A configuration the daemon cannot run with. Each names the key it is about (and, read from
/// a file, the file: see [`DaemonConfig::from_toml`]).
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A value out of range or missing; `key` is the dotted key (`source.speed`).
    #[error("{message}")]
    Invalid { key: &'static str, message: String },
    /// The analysis sections (signal, static_posture, identification, camera).
    #[error(transparent)]
    Analysis(#[from] crate::settings::InvalidSetting),
    #[error(transparent)]
    Server(#[from] ServerConfigError),
    /// The dashboard's `[web]` section.
    #[error(transparent)]
    Web(#[from] WebConfigError),
    #[error(transparent)]
    Kinect(#[from] KinectConfigError),
    #[error("bridge: {0}")]
    Bridge(#[from] BridgeError),
}

impl ConfigError {
    fn invalid(key: &'static str, message: impl Into<String>) -> ConfigError {
        ConfigError::Invalid {
            key,
            message: message.into(),
        }
    }

    /// The key the error is about (None: the analysis sections, whose message names it).
    pub fn key(&self) -> Option<&str> {
        match self {
            ConfigError::Invalid { key, .. } => Some(key),
            ConfigError::Analysis(e) => Some(e.key()),
            ConfigError::Server(e) => Some(e.key),
            ConfigError::Web(e) => Some(e.key),
            ConfigError::Kinect(e) => Some(e.key()),
            ConfigError::Bridge(e) => e.key(),
        }
    }
}

/// `[daemon]`
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonSection {
    /// The store (sescd.sqlite), the board's tare and recordings live here.
    pub state_dir: PathBuf,
    /// The subject tracked until a client selects another (a recording's header may name one).
    pub subject: Option<crate::subject_id::SubjectId>,
    /// systemd watchdog pings come from the pipeline thread when WATCHDOG_USEC is set.
    pub watchdog: bool,
}

impl Default for DaemonSection {
    fn default() -> Self {
        DaemonSection {
            state_dir: PathBuf::from("/var/lib/sescd"),
            subject: None,
            watchdog: true,
        }
    }
}

/// Where samples come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SourceKind {
    /// The simulated subject (no device needed): calibration sessions, then tracking sessions.
    Simulated,
    /// A recording replayed into the pipeline.
    Replay,
    /// The simulated subject standing on the board and following the assessments' prompts
    /// (`source.subject_seed`, `source.seed`, `source.speed`).
    Guided,
    /// The devices: the Balance Board (and, with its driver, the Kinect).
    Devices,
}

/// How the Balance Board is reached.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoardChoice {
    /// evdev when the kernel's hid-wiimote owns the board, else hidraw.
    Auto,
    Hidraw,
    Evdev,
    /// The emulated board (the driver's own emulator behind the same driver code), loaded
    /// with the board records of a simulated session (`source.seed`, `source.subject_seed`).
    Emulated,
    /// No board.
    None,
}

/// Where skeletons come from when `source.kind = "devices"` (docs/devices.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SkeletonChoice {
    /// The Kinect v1 through libfreenect and the built-in depth tracker ([kinect]).
    Kinect,
    /// An external body tracker over a socket ([bridge], docs/bridge.md).
    Bridge,
    /// The skeleton stream of `source.skeleton_recording`, played in real time.
    Recording,
    /// No skeleton (the board alone: CoP, presence; no CoM).
    None,
}

/// `[source]`
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SourceSection {
    pub kind: SourceKind,
    /// Replay: the recording.
    pub replay_path: Option<PathBuf>,
    /// Replay and simulation: 1.0 = real time, 4.0 = four times faster, 0 = as fast as possible.
    pub speed: f64,
    /// Replay: start again at the end.
    pub repeat: bool,
    /// Simulation: the subject, and the first session's seed (each next session adds one).
    pub subject_seed: u64,
    pub seed: u64,
    /// Simulation: how many sessions to run (0 = forever).
    pub sessions: u64,
    /// Devices: the Balance Board.
    pub board: BoardChoice,
    /// Devices: the skeleton.
    pub skeleton: SkeletonChoice,
    /// Devices with `skeleton = "recording"`: the recording whose skeletons are played.
    pub skeleton_recording: Option<PathBuf>,
    /// Samples queued between the sources and the pipeline (oldest dropped when full).
    pub channel_capacity: usize,
    /// Replay and simulation: wait this long before the first sample (lets clients connect).
    pub start_delay_s: f64,
    /// Guided: stop the subject's time while the daemon waits for a command (no assessment
    /// runs, or one awaits the therapist's confirmation), so that a command lands on the same
    /// sample time whatever the wall clock did (tests; a demo leaves it off).
    pub pause_while_waiting: bool,
}

impl Default for SourceSection {
    fn default() -> Self {
        SourceSection {
            kind: SourceKind::Simulated,
            replay_path: None,
            speed: 1.0,
            repeat: false,
            subject_seed: 1,
            seed: 1,
            sessions: 0,
            board: BoardChoice::Auto,
            skeleton: SkeletonChoice::Kinect,
            skeleton_recording: None,
            channel_capacity: 4096,
            start_delay_s: 0.0,
            pause_while_waiting: false,
        }
    }
}

/// `[recording]`
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordingSection {
    /// Record every session's raw streams (also startable by the start_recording command).
    pub sessions: bool,
    /// Relative to `daemon.state_dir` unless absolute.
    pub directory: PathBuf,
    /// Flush the file this often, so a killed daemon leaves a file readable up to here.
    pub flush_interval_s: f64,
    /// Raw samples kept before a session starts, written at its beginning.
    pub pre_roll_s: f64,
    /// Recordings older than this are deleted (0: no age limit).
    pub max_age_days: f64,
    /// The oldest recordings are deleted while the directory holds more than this (0: no limit).
    pub max_total_gb: f64,
}

impl Default for RecordingSection {
    fn default() -> Self {
        RecordingSection {
            sessions: false,
            directory: PathBuf::from("recordings"),
            flush_interval_s: 1.0,
            pre_roll_s: 3.0,
            // Raw recording runs to GB per day on the board (issue 12 saw ~3.6): a home disk is
            // not filled by default.
            max_age_days: 90.0,
            max_total_gb: 20.0,
        }
    }
}

/// The whole configuration file.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    pub daemon: DaemonSection,
    pub server: ServerConfig,
    pub web: WebConfig,
    pub source: SourceSection,
    pub presence: PresenceSettings,
    pub calibration: CalibrationSettings,
    pub recording: RecordingSection,
    pub signal: SignalSettings,
    pub static_posture: PostureSettings,
    pub identification: IdentificationSettings,
    pub camera: CameraSettings,
    pub kinect: KinectSettings,
    pub bridge: BridgeSettings,
}

impl DaemonConfig {
    pub fn from_file(path: &Path) -> Result<DaemonConfig, SettingsError> {
        let text =
            crate::regular_file::read_to_string(path).map_err(|source| SettingsError::Io {
                path: path.display().to_string(),
                source,
            })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    pub fn from_toml(text: &str, name: &str) -> Result<DaemonConfig, SettingsError> {
        let invalid = |message: String| SettingsError::Invalid {
            path: name.to_string(),
            message,
        };
        let config: DaemonConfig =
            toml::from_str(text).map_err(|e| invalid(toml_error(text, &e)))?;
        config.check().map_err(|e| invalid(e.to_string()))?;
        for key in config.ignored_keys(text) {
            tracing::warn!("{name}: {key}");
        }
        Ok(config)
    }

    /// Keys the file gives that this configuration does not use, each with why (old files
    /// keep loading): `calibration.target_postures` with the stop rule (`map-robust`), which
    /// decides from `min_postures` on.
    pub fn ignored_keys(&self, text: &str) -> Vec<String> {
        let given = toml::from_str::<toml::Table>(text)
            .ok()
            .and_then(|t| {
                t.get("calibration")?
                    .as_table()?
                    .get("target_postures")
                    .cloned()
            })
            .is_some();
        let mut ignored = Vec::new();
        if given && self.calibration.stop_rule_from().is_some() {
            ignored.push(
                "calibration.target_postures is ignored with calibration.estimator = \
                 \"map-robust\": the stop rule decides from calibration.min_postures on (the \
                 target is the paper gate's)"
                    .to_string(),
            );
        }
        ignored
    }

    /// The analysis part, as the offline commands use it.
    pub fn analysis(&self) -> AnalysisSettings {
        AnalysisSettings {
            signal: self.signal,
            static_posture: self.static_posture.clone(),
            identification: self.identification.clone(),
            camera: self.camera.clone(),
        }
    }

    /// The sections of `self` that differ from `running` and that a reload (SIGHUP) cannot
    /// apply: all but `[recording]`, `[presence]` and `[calibration]`. Every field of the
    /// file is in one of these or in those three (the destructuring makes a new section a
    /// compile error here until it is placed).
    pub fn sections_needing_restart(&self, running: &DaemonConfig) -> Vec<&'static str> {
        let DaemonConfig {
            daemon,
            server,
            web,
            source,
            presence: _,
            calibration: _,
            recording: _,
            signal,
            static_posture,
            identification,
            camera,
            kinect,
            bridge,
        } = self;
        let mut changed = Vec::new();
        let mut check = |name: &'static str, differs: bool| {
            if differs {
                changed.push(name);
            }
        };
        check("daemon", *daemon != running.daemon);
        check("server", *server != running.server);
        check("web", *web != running.web);
        check("source", *source != running.source);
        check("signal", *signal != running.signal);
        check("static_posture", *static_posture != running.static_posture);
        check("identification", *identification != running.identification);
        // [camera] holds only pose_in_board
        check("camera.pose_in_board", *camera != running.camera);
        check("kinect", *kinect != running.kinect);
        check("bridge", *bridge != running.bridge);
        changed
    }

    pub fn store_path(&self) -> PathBuf {
        self.daemon.state_dir.join("sescd.sqlite")
    }

    pub fn recording_dir(&self) -> PathBuf {
        self.daemon.state_dir.join(&self.recording.directory)
    }

    /// `[recording] max_age_days / max_total_gb`, checked by [`DaemonConfig::check`].
    pub(crate) fn retention(&self) -> crate::daemon::recorder::Retention {
        let r = &self.recording;
        crate::daemon::recorder::Retention {
            max_age_s: (r.max_age_days > 0.0).then_some(r.max_age_days * 86_400.0),
            max_total_bytes: (r.max_total_gb > 0.0).then_some((r.max_total_gb * 1e9) as u64),
        }
    }

    /// Checks that serde cannot express; messages name the key.
    pub fn check(&self) -> Result<(), ConfigError> {
        self.analysis().check()?;
        self.server.check()?;
        self.web.check()?;
        if self.source.channel_capacity == 0 {
            return Err(ConfigError::invalid(
                "source.channel_capacity",
                "source.channel_capacity must be at least 1",
            ));
        }
        if !(self.source.speed.is_finite() && self.source.speed >= 0.0) {
            return Err(ConfigError::invalid(
                "source.speed",
                format!(
                    "source.speed must be ≥ 0 (0: as fast as possible), got {}",
                    self.source.speed
                ),
            ));
        }
        if !(self.source.start_delay_s.is_finite() && self.source.start_delay_s >= 0.0) {
            return Err(ConfigError::invalid(
                "source.start_delay_s",
                format!(
                    "source.start_delay_s must be ≥ 0, got {}",
                    self.source.start_delay_s
                ),
            ));
        }
        if self.source.kind == SourceKind::Replay && self.source.replay_path.is_none() {
            return Err(ConfigError::invalid(
                "source.replay_path",
                "source.kind = \"replay\" needs source.replay_path",
            ));
        }
        if self.source.kind == SourceKind::Devices
            && self.source.skeleton == SkeletonChoice::Recording
            && self.source.skeleton_recording.is_none()
        {
            return Err(ConfigError::invalid(
                "source.skeleton_recording",
                "source.skeleton = \"recording\" needs source.skeleton_recording",
            ));
        }
        self.kinect.check()?;
        self.bridge.validate()?;
        let p = &self.presence;
        for (key, v) in [
            ("presence.min_load_kg", p.min_load_kg),
            ("presence.enter_s", p.enter_s),
            ("presence.leave_s", p.leave_s),
            (
                "calibration.max_duration_s",
                self.calibration.max_duration_s,
            ),
            (
                "calibration.gate_max_condition_number",
                self.calibration.gate_max_condition_number,
            ),
            (
                "calibration.gate_max_kappa",
                self.calibration.gate_max_kappa,
            ),
            (
                "recording.flush_interval_s",
                self.recording.flush_interval_s,
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError::invalid(
                    key,
                    format!("{key} must be a positive number, got {v}"),
                ));
            }
        }
        if !(self.recording.pre_roll_s.is_finite() && self.recording.pre_roll_s >= 0.0) {
            return Err(ConfigError::invalid(
                "recording.pre_roll_s",
                format!(
                    "recording.pre_roll_s must be ≥ 0, got {}",
                    self.recording.pre_roll_s
                ),
            ));
        }
        for (key, v) in [
            ("recording.max_age_days", self.recording.max_age_days),
            ("recording.max_total_gb", self.recording.max_total_gb),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ConfigError::invalid(
                    key,
                    format!("{key} must be ≥ 0 (0: no limit), got {v}"),
                ));
            }
        }
        let c = &self.calibration;
        if c.model.trunk_terms {
            return Err(ConfigError::invalid(
                "calibration.model.trunk_terms",
                "calibration.model.trunk_terms is not a setting: the trunk-orientation terms are \
                 calibration.trunk_terms (on by default with estimator = \"map-robust\")"
                    .to_string(),
            ));
        }
        let needed = c.model.parameter_count() / 2 + 1;
        if c.min_postures < needed {
            return Err(ConfigError::invalid(
                "calibration.min_postures",
                format!(
                    "calibration.min_postures must be at least {needed} for the {} model",
                    c.model.kind.name()
                ),
            ));
        }
        if c.stop_rule_from().is_some() && c.min_postures > c.max_postures {
            return Err(ConfigError::invalid(
                "calibration.max_postures",
                format!(
                    "calibration.max_postures must be at least calibration.min_postures, got {} < {}",
                    c.max_postures, c.min_postures
                ),
            ));
        }
        // the target is the paper gate's only (the stop rule ignores it)
        if c.stop_rule_from().is_none()
            && !(c.min_postures <= c.target_postures && c.target_postures <= c.max_postures)
        {
            return Err(ConfigError::invalid(
                "calibration.target_postures",
                format!(
                    "calibration needs min_postures ≤ target_postures ≤ max_postures, got {} ≤ {} ≤ {}",
                    c.min_postures, c.target_postures, c.max_postures
                ),
            ));
        }
        let rule = &c.stop_rule;
        for (key, v, max) in [
            ("calibration.stop_rule.max_sd_ratio", rule.max_sd_ratio, 1.0),
            (
                "calibration.stop_rule.max_predicted_rmse_mm",
                rule.max_predicted_rmse_mm,
                f64::INFINITY,
            ),
            (
                "calibration.stop_rule.max_parameter_rmse_mm",
                rule.max_parameter_rmse_mm,
                f64::INFINITY,
            ),
            (
                "calibration.stop_rule.max_parameter_fraction",
                rule.max_parameter_fraction,
                1.0,
            ),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= max) {
                return Err(ConfigError::invalid(
                    key,
                    format!("{key} must be positive and finite, at most {max}, got {v}"),
                ));
            }
        }
        Ok(())
    }
}

impl DaemonConfig {
    /// What sources `[source]` (with `[kinect]` and `[bridge]`) asks for, for
    /// [`sources::from_config`](crate::daemon::sources::from_config).
    pub fn sources(&self) -> SourcesSpec {
        let config = self;
        let s = &config.source;
        match s.kind {
            SourceKind::Simulated => SourcesSpec::Simulated {
                subject_seed: s.subject_seed,
                seed: s.seed,
                sessions: s.sessions,
                speed: s.speed,
                start_delay_s: s.start_delay_s,
            },
            SourceKind::Guided => SourcesSpec::Guided {
                subject_seed: s.subject_seed,
                seed: s.seed,
                speed: s.speed,
                start_delay_s: s.start_delay_s,
                pause_while_waiting: s.pause_while_waiting,
            },
            SourceKind::Replay => SourcesSpec::Replay {
                path: s.replay_path.clone().unwrap_or_default(),
                speed: s.speed,
                repeat: s.repeat,
                start_delay_s: s.start_delay_s,
            },
            SourceKind::Devices => {
                let device = match s.board {
                    BoardChoice::Auto => Some(BoardDevice::System(TransportChoice::Auto)),
                    BoardChoice::Hidraw => Some(BoardDevice::System(TransportChoice::Hidraw)),
                    BoardChoice::Evdev => Some(BoardDevice::System(TransportChoice::Evdev)),
                    BoardChoice::Emulated => {
                        Some(BoardDevice::Emulated(EmulatedLoads::Simulated {
                            seed: s.seed,
                            subject_seed: s.subject_seed,
                        }))
                    }
                    BoardChoice::None => None,
                };
                let skeleton = match s.skeleton {
                    SkeletonChoice::None => None,
                    SkeletonChoice::Kinect => {
                        let mut kinect = config.kinect.clone();
                        if kinect.forest_cache_dir.is_none() {
                            kinect.forest_cache_dir = Some(config.daemon.state_dir.join("cache"));
                        }
                        Some(SkeletonSpec::Kinect(kinect))
                    }
                    SkeletonChoice::Bridge => Some(SkeletonSpec::Bridge(config.bridge.clone())),
                    SkeletonChoice::Recording => Some(SkeletonSpec::Recording {
                        path: s.skeleton_recording.clone().unwrap_or_default(),
                        repeat: s.repeat,
                    }),
                };
                SourcesSpec::Devices {
                    board: device.map(|device| BoardSpec {
                        device,
                        tare_path: config.daemon.state_dir.join("board-tare.json"),
                    }),
                    skeleton,
                }
            }
        }
    }
}

/// A TOML error as the toml crate renders it (the line, the caret under the bad value), with
/// the section it is in named first.
fn toml_error(text: &str, e: &toml::de::Error) -> String {
    let rendered = e.to_string();
    let rendered = rendered.trim_end();
    match e.span().and_then(|span| section_at(text, span.start)) {
        Some(section) => format!("in [{section}]: {rendered}"),
        None => rendered.to_string(),
    }
}

/// The `[section]` (or `[[section]]`) header last opened before byte `offset`.
fn section_at(text: &str, offset: usize) -> Option<String> {
    text.get(..offset)?
        .lines()
        .filter_map(|l| {
            let l = l.trim();
            let inner = l.strip_prefix('[')?.split(']').next()?;
            Some(inner.trim_start_matches('[').trim().to_string())
        })
        .next_back()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped file documents the defaults: if one changes, both must.
    #[test]
    fn the_shipped_config_states_the_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sescd.toml");
        let c = DaemonConfig::from_file(&path).unwrap();
        assert_eq!(c, DaemonConfig::default());
        // the commented-out camera example is valid too
        let text = std::fs::read_to_string(&path).unwrap();
        let uncommented = text
            .replace("# [camera.pose_in_board]", "[camera.pose_in_board]")
            .replace("# rotation =", "rotation =")
            .replace("# translation_m =", "translation_m =");
        let c = DaemonConfig::from_toml(&uncommented, "uncommented").unwrap();
        assert!(c.camera.pose_in_board.is_some());
    }

    #[test]
    fn a_stop_rule_that_could_never_hold_is_refused_by_key() {
        let e = DaemonConfig::from_toml(
            "[calibration.stop_rule]\nmax_parameter_fraction = 0.0\n",
            "s.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("calibration.stop_rule.max_parameter_fraction"),
            "{e}"
        );
        let e = DaemonConfig::from_toml("[calibration.stop_rule]\nmax_sd_ratio = 1.5\n", "s.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("calibration.stop_rule.max_sd_ratio"), "{e}");
    }

    #[test]
    fn errors_name_the_key() {
        let e = DaemonConfig::from_toml("[server]\nsocket_mode = 0o1777\n", "a.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("a.toml") && e.contains("server.socket_mode"),
            "{e}"
        );
        let e = DaemonConfig::from_toml("[source]\nkind = \"replay\"\n", "b.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("source.replay_path"), "{e}");
        let e = DaemonConfig::from_toml("[presence]\nmin_load = 3\n", "c.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("min_load") && e.contains("line 2"), "{e}");
        let e = DaemonConfig::from_toml(
            "[calibration]\nestimator = \"paper\"\nmin_postures = 50\n",
            "d.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("target_postures"), "{e}");
        // with the stop rule the target is not used: min_postures is checked against the limit
        let e = DaemonConfig::from_toml("[calibration]\nmin_postures = 90\n", "d.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("calibration.max_postures"), "{e}");
        assert!(DaemonConfig::from_toml("[calibration]\nmin_postures = 50\n", "d.toml").is_ok());
        let e = DaemonConfig::from_toml("[signal]\ncutoff_hz = 9.0\n", "e.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("signal.cutoff_hz"), "{e}");
        let c = DaemonConfig {
            source: SourceSection {
                speed: -1.0,
                ..SourceSection::default()
            },
            ..DaemonConfig::default()
        };
        assert_eq!(c.check().unwrap_err().key(), Some("source.speed"));
    }

    #[test]
    fn a_reload_names_every_section_it_cannot_apply() {
        let running = DaemonConfig::default();
        let edited = DaemonConfig::from_toml(
            "[daemon]\nsubject = \"p017\"\n[server]\nmax_clients = 8\n\
             [static_posture]\nwindow_s = 1.5\n\
             [camera.pose_in_board]\nrotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n\
             translation_m = [0.0, 1.0, 2.0]\n[presence]\nenter_s = 2.0\n",
            "edited.toml",
        )
        .unwrap();
        assert_eq!(
            edited.sections_needing_restart(&running),
            ["daemon", "server", "static_posture", "camera.pose_in_board"]
        );
        // [presence] is applied: no warning for it
        assert!(running.sections_needing_restart(&running).is_empty());
    }

    #[test]
    fn an_old_target_postures_loads_and_is_named_as_ignored_with_the_stop_rule() {
        let text = "[calibration]\ntarget_postures = 40\n";
        let c = DaemonConfig::from_toml(text, "old.toml").unwrap();
        let ignored = c.ignored_keys(text);
        assert_eq!(ignored.len(), 1, "{ignored:?}");
        assert!(ignored[0].starts_with("calibration.target_postures is ignored"));
        // with the paper's gate it is the count aimed at: used, no warning
        let paper = "[calibration]\nestimator = \"paper\"\ntarget_postures = 30\n";
        let c = DaemonConfig::from_toml(paper, "paper.toml").unwrap();
        assert_eq!(c.calibration.target_postures, 30);
        assert!(c.ignored_keys(paper).is_empty());
        // not given: nothing to say
        assert!(DaemonConfig::default().ignored_keys("").is_empty());
    }

    #[test]
    fn toml_errors_keep_their_caret_and_name_the_section() {
        let text = "[daemon]\nwatchdog = true\n\n[signal]\nrate_hz = \"x\"\n";
        let e = DaemonConfig::from_toml(text, "sescd.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("sescd.toml: in [signal]: "), "{e}");
        assert!(e.contains("line 5"), "{e}");
        let caret = e.lines().find(|l| l.contains('^')).expect("a caret line");
        let value = e.lines().find(|l| l.contains("rate_hz")).unwrap();
        // the caret stands under the bad value
        assert_eq!(caret.find('^'), value.find('"'), "{e}");
    }
}
