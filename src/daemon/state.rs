//! The identification state machine (docs/state-machine.md): idle → subject present →
//! calibrating → identified → tracking → idle when the subject leaves.
//!
//! Pure logic over 15 Hz ticks and commands; what must reach the outside (messages, the store,
//! session boundaries) comes out as [`Effect`]s, so tests can drive it without a socket or a
//! database and the daemon interprets them.

use crate::analysis::Tick;
use crate::body::SescModel;
use crate::calibration_plan::{OnlineCalibration, PromptPolicy, StopRule, PROMPTS};
use crate::daemon::status::{MachineStatus, SessionTotals};
use crate::identify::{
    configuration_matrix, identify_with, lacking_excitation, solve_least_squares, EstimationMethod,
    FrameScatter, Identification, IdentificationError, IdentificationSettings, RecentPoses,
};
use crate::literature::BodyMeasurements;
use crate::model::Model;
use crate::posture::{StaticPosture, StaticPostureDetector};
use crate::profile::{Estimator, Profile, ProfileSubject};
use crate::protocol::{DaemonState, ProtocolError, SegmentQuality, ServerMessage};
use crate::recording::Subject;
use crate::settings::AnalysisSettings;

/// When someone counts as on the board, and as gone.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PresenceSettings {
    /// Total load above which someone stands on the board.
    pub min_load_kg: f64,
    /// Load and a complete skeleton for this long: the subject is present.
    pub enter_s: f64,
    /// Load or skeleton missing for this long: the subject has left.
    pub leave_s: f64,
}

impl Default for PresenceSettings {
    fn default() -> Self {
        PresenceSettings {
            min_load_kg: 20.0,
            enter_s: 1.0,
            leave_s: 1.0,
        }
    }
}

/// How calibration runs and when its result is good enough.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationSettings {
    /// Start calibrating when a subject without a profile steps on.
    pub auto_start: bool,
    /// The SESC to identify (reduced or per-side) and whether with board offsets.
    pub model: SescModel,
    /// Identification is first tried at this many postures...
    pub min_postures: usize,
    /// ...with `estimator = "paper"` the subject is asked for this many (progress is reported
    /// against it); the stop rule of `map-robust` does not use it (a config that gives it is
    /// loaded with a warning naming the key)...
    pub target_postures: usize,
    /// ...and calibration gives up at this many, or after `max_duration_s`.
    pub max_postures: usize,
    pub max_duration_s: f64,
    /// The quality gate of `estimator = "paper"`: cond(D) and every κ at most these.
    pub gate_max_condition_number: f64,
    pub gate_max_kappa: f64,
    /// How the parameters are estimated: "map-robust" (the default: board offset, a prior
    /// towards the Winter SESC of the measured segments, Huber weights; its gate is
    /// identification.prior_max_sd_ratio and prior_max_relative_std_percent on every body
    /// parameter) or "paper" (plain least squares, the κ gate above).
    pub estimator: EstimationMethod,
    /// With "map-robust": when the calibration is complete, beyond those flags (the predicted
    /// rmse and the parameters' share of it; docs/accuracy.md, "Calibration in 90 seconds").
    pub stop_rule: StopRule,
    /// With "map-robust": how the next posture is chosen ("catalogue" or "informative").
    pub prompts: PromptPolicy,
    /// With "map-robust": identify the 12 trunk-orientation terms too (the default; the CoM's
    /// error that follows the trunk's orientation, a tracker's trunk joints';
    /// docs/spec/sesc-model.md). "paper" never has them.
    pub trunk_terms: bool,
}

impl Default for CalibrationSettings {
    fn default() -> Self {
        CalibrationSettings {
            auto_start: true,
            model: SescModel::REDUCED,
            // the stop rule decides from here (docs/accuracy.md, "Calibration in 90 seconds")
            min_postures: 12,
            target_postures: 40,
            max_postures: 80,
            max_duration_s: 900.0,
            gate_max_condition_number: 30.0,
            gate_max_kappa: 30.0,
            estimator: EstimationMethod::MapRobust,
            stop_rule: StopRule::default(),
            prompts: PromptPolicy::default(),
            trunk_terms: true,
        }
    }
}

impl CalibrationSettings {
    /// The model the calibration identifies: the estimator's (`EstimationMethod::model_with`),
    /// without the trunk terms when `trunk_terms` is off.
    pub fn identified_model(&self) -> SescModel {
        self.estimator.model_with(self.model, self.trunk_terms)
    }

    /// With the stop rule (`map-robust`), the posture count from which the calibration ends
    /// as soon as the fit is good; `None` with the paper's gate.
    pub fn stop_rule_from(&self) -> Option<usize> {
        (self.estimator == EstimationMethod::MapRobust).then_some(self.min_postures)
    }
}

/// What the state machine asks the daemon to do.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Effect {
    Publish(ServerMessage),
    /// A subject stepped on: open a session (and its recording, if configured).
    SessionStarted {
        t: f64,
        subject: Option<String>,
    },
    /// The subject left: close the session with this summary.
    SessionEnded {
        t: f64,
        summary: SessionTotals,
    },
    /// A calibration passed the quality gate: store this profile.
    Identified {
        profile: Box<Profile>,
    },
    /// A note for the session's recording (`mark` record).
    Mark {
        t: f64,
        label: String,
    },
    /// A calibration began: with `resumed` postures kept from one cut short (0: a new one).
    CalibrationStarted {
        resumed: usize,
    },
    /// Posture `index` (0-based) was accepted: store it, so a stop does not lose it.
    PostureAccepted {
        index: usize,
        posture: Box<StaticPosture>,
    },
    /// The calibration is over (`identified`, `gave_up`, `cancelled`): it is not to be resumed.
    CalibrationEnded {
        outcome: &'static str,
    },
}

/// A calibration in progress.
struct Calibration {
    started_t: f64,
    postures: Vec<StaticPosture>,
    detector: StaticPostureDetector,
    /// The prompt suggested last (`calibration_plan::PROMPTS`), not suggested again next.
    last_prompt: Option<usize>,
    /// The map-robust fit of `postures`, updated at each accepted one (None until a prior can
    /// be made: no segments measured yet, or the paper's estimator).
    online: Option<OnlineCalibration>,
    /// The last ticks' poses (at most `RecentPoses::KEEP_S`), so that an accepted posture can
    /// be given its own ticks'.
    recent: RecentPoses,
    /// The within-posture scatter of the accepted postures' ticks, in `frame_model`'s regressor
    /// form, added to at each one (resumed postures have no ticks and add nothing): the
    /// per-frame term of the profile's CoM sd (`identify::FrameScatter`), in constant memory.
    frames: FrameScatter,
    /// The model the calibration identifies (`CalibrationSettings::identified_model`).
    frame_model: SescModel,
}

/// The running totals of a session, for its summary.
#[derive(Default)]
struct SessionStats {
    started_t: f64,
    ticks: u64,
    com_ticks: u64,
    cop_path_mm: f64,
    last_cop: Option<[f64; 2]>,
    com_sum_mm: [f64; 2],
}

/// The identification state machine of one board.
pub(crate) struct StateMachine {
    settings: AnalysisSettings,
    presence: PresenceSettings,
    calibration_settings: CalibrationSettings,
    rate_hz: f64,
    state: DaemonState,
    subject: Option<String>,
    subject_info: Subject,
    profile: Option<Profile>,
    /// The stored profile refused in this session (another person's lengths): given back at
    /// the next session, to be checked again.
    refused_profile: Option<Profile>,
    requested_model: Model,
    calibration: Option<Calibration>,
    present_ticks: u64,
    absent_ticks: u64,
    measurements: Vec<crate::body::JointPositions>,
    body: Option<BodyMeasurements>,
    session: SessionStats,
    last_t: f64,
    /// Postures of a calibration cut short (a daemon stop, the subject stepping off): the next
    /// calibration of this subject starts from them.
    resume: Vec<StaticPosture>,
}

/// What a posture's regressor column moves by (the std of its x, y entries over postures).
fn excitation(postures: &[StaticPosture], model: &SescModel) -> Vec<f64> {
    let (d, _) = configuration_matrix(postures, model);
    (0..d.ncols())
        .map(|j| {
            let col = d.column(j);
            let n = col.len().max(1) as f64;
            let mean = col.iter().sum::<f64>() / n;
            (col.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt()
        })
        .collect()
}

fn hint(parameter: &str) -> String {
    crate::identify::excitation_advice(parameter)
}

/// Calibration progress: how well each parameter is excited and identified so far, and what
/// to do next (the worst-identified parameter once κ exists, before that the segment that has
/// not moved at all).
fn quality_feedback(t: f64, postures: &[StaticPosture], cs: &CalibrationSettings) -> ServerMessage {
    let model = cs.model;
    let exc = excitation(postures, &model);
    let (d, y) = configuration_matrix(postures, &model);
    let ls = solve_least_squares(&d, &y).ok();
    let params = model.parameters();
    let segments: Vec<SegmentQuality> = params
        .iter()
        .enumerate()
        .map(|(j, info)| SegmentQuality {
            parameter: info.name.to_string(),
            segment: info.segment.to_string(),
            excitation: exc[j],
            kappa: ls.as_ref().map(|l| l.kappa[j]).filter(|k| k.is_finite()),
            posterior_sd_m: None,
            prior_sd_m: None,
            sd_ratio_to_prior: None,
        })
        .collect();
    let body_parts = || segments.iter().filter(|s| !s.parameter.starts_with('o'));
    let worst_kappa = body_parts()
        .filter(|s| s.kappa.is_some_and(|k| k > cs.gate_max_kappa))
        .max_by(|a, b| a.kappa.unwrap_or(0.0).total_cmp(&b.kappa.unwrap_or(0.0)));
    let still = body_parts()
        .filter(|s| s.excitation < 0.1)
        .min_by(|a, b| a.excitation.total_cmp(&b.excitation));
    let ill_conditioned = ls
        .as_ref()
        .filter(|l| l.condition_number > cs.gate_max_condition_number)
        .and_then(|_| {
            lacking_excitation(&d, &model, cs.gate_max_condition_number)
                .into_iter()
                .next()
        });
    let suggestion = match (worst_kappa, still, ls.is_some()) {
        _ if ill_conditioned.is_some() => {
            let p = ill_conditioned.unwrap_or(params[0]);
            format!("{}: {}", p.segment, hint(p.name))
        }
        (Some(k), _, _) => format!("{}: {}", k.segment, hint(&k.parameter)),
        (None, Some(w), false) => format!("{}: {}", w.segment, hint(&w.parameter)),
        _ => "hold a new, different posture still".to_string(),
    };
    ServerMessage::Quality {
        t,
        accepted: postures.len(),
        target: cs.target_postures,
        min_postures: cs.stop_rule_from(),
        condition_number: ls
            .as_ref()
            .map(|l| l.condition_number)
            .filter(|c| c.is_finite()),
        segments,
        suggestion: Some(suggestion),
        predicted_rmse_mm: None,
        predicted_rmse_range_mm: None,
        parameter_rmse_mm: None,
        complete: false,
    }
}

/// Brings the calibration's online fit up to its postures: the newest pushed, or, the first
/// time a prior can be made (or when the measured segments, so the prior, changed), a new fit
/// from all of them. None without a prior (no segments measured yet, or the paper's
/// estimator).
fn update_online<'a>(
    online: &'a mut Option<OnlineCalibration>,
    postures: &[StaticPosture],
    cs: &CalibrationSettings,
    id_settings: &IdentificationSettings,
    body: Option<&BodyMeasurements>,
    height_m: Option<f64>,
) -> Option<&'a OnlineCalibration> {
    let model = cs.identified_model();
    let options = crate::profile::estimation_options(cs.estimator, &model, body, height_m);
    let prior = options.prior.as_ref()?;
    let current = online.as_ref().is_some_and(|o| {
        o.prior() == prior && o.model() == model && o.postures().len() + 1 == postures.len()
    });
    match (current, online.as_mut(), postures.last()) {
        (true, Some(o), Some(newest)) => o.push(newest.clone()),
        _ => {
            let mut fresh =
                OnlineCalibration::new(model, options, id_settings.clone(), height_m).ok()?;
            fresh.extend(postures.iter().cloned());
            *online = Some(fresh);
        }
    }
    online.as_ref()
}

/// What a map-robust calibration tells the subject and its gate, from the online fit
/// (`calibration_plan`): per body parameter the posterior std and its ratio to the prior's,
/// the predicted rmse, the next posture by the configured prompt policy, and whether the stop
/// rule holds (then the identification to store).
fn planned_feedback(
    t: f64,
    online: &OnlineCalibration,
    cs: &CalibrationSettings,
    last_prompt: Option<usize>,
) -> (ServerMessage, Option<usize>, Result<Identification, String>) {
    let postures = online.postures();
    let model = online.model();
    let gate = online.complete(&cs.stop_rule).and_then(|()| {
        online
            .identification()
            .cloned()
            .ok_or_else(|| "no identification".to_string())
    });
    let exc = excitation(postures, &model);
    let sd = online.posterior_sd_m();
    let ratios = online.sd_ratio_to_prior();
    let report = online.identification().map(|id| &id.report);
    // the board's offsets and the trunk terms are not segments: the subject cannot move them
    let segments = model
        .parameters()
        .iter()
        .enumerate()
        .filter(|(_, p)| !crate::body::is_device_correction(p.name))
        .map(|(j, info)| SegmentQuality {
            parameter: info.name.to_string(),
            segment: info.segment.to_string(),
            excitation: exc[j],
            kappa: report.and_then(|r| r.parameters[j].kappa),
            posterior_sd_m: sd.as_ref().map(|v| v[j]),
            prior_sd_m: Some(online.prior().sd_m[j]),
            sd_ratio_to_prior: ratios.as_ref().map(|v| v[j]),
        })
        .collect();
    let complete = gate.is_ok();
    let next = (!complete)
        .then(|| online.next_prompt(cs.prompts, &cs.stop_rule, last_prompt))
        .flatten();
    let suggestion = match (&next, complete) {
        (_, true) => "calibration complete".to_string(),
        (Some(s), _) => PROMPTS[s.prompt].words.to_string(),
        (None, _) => "hold a new, different posture still".to_string(),
    };
    let message = ServerMessage::Quality {
        t,
        accepted: postures.len(),
        target: cs.target_postures,
        min_postures: cs.stop_rule_from(),
        condition_number: report.map(|r| r.condition_number).filter(|c| c.is_finite()),
        segments,
        suggestion: Some(suggestion),
        predicted_rmse_mm: online.predicted_rmse_mm(),
        predicted_rmse_range_mm: online.predicted_rmse_range_mm(),
        parameter_rmse_mm: online.parameter_rmse_mm(),
        complete,
    };
    (message, next.map(|s| s.prompt), gate)
}

/// The identification from these postures, if it passes the quality gate (with a prior:
/// every body parameter's std against its prior's and its relative std; the paper's method:
/// cond(D) and every κ); else why not.
fn quality_gate(
    postures: &[StaticPosture],
    cs: &CalibrationSettings,
    id_settings: &IdentificationSettings,
    body: Option<&BodyMeasurements>,
    height_m: Option<f64>,
) -> Result<Identification, String> {
    let model = cs.identified_model();
    let options = crate::profile::estimation_options(cs.estimator, &model, body, height_m);
    match identify_with(postures, model, id_settings, height_m, &options) {
        Ok(id) if id.report.estimation.prior.is_some() => {
            let weak = crate::identify::weak_parameters(&id.report);
            if weak.is_empty() {
                Ok(id)
            } else {
                Err(weak.join("; "))
            }
        }
        Ok(id) => {
            let worst = id
                .report
                .parameters
                .iter()
                .filter(|p| p.kappa.is_none_or(|k| k > cs.gate_max_kappa))
                .map(|p| {
                    format!(
                        "κ({}) = {}",
                        p.name,
                        p.kappa.map_or("∞".to_string(), |k| format!("{k:.1}"))
                    )
                })
                .collect::<Vec<_>>();
            if worst.is_empty() {
                Ok(id)
            } else {
                Err(format!("{} above {}", worst.join(", "), cs.gate_max_kappa))
            }
        }
        Err(IdentificationError::RankDeficient {
            condition_number,
            lacking,
            ..
        }) => Err(format!(
            "cond(D) = {condition_number:.1} above {}; lacking excitation: {}",
            cs.gate_max_condition_number,
            lacking.join(", ")
        )),
        Err(e) => Err(e.to_string()),
    }
}

impl StateMachine {
    pub fn new(
        settings: AnalysisSettings,
        presence: PresenceSettings,
        calibration: CalibrationSettings,
    ) -> Self {
        StateMachine {
            rate_hz: settings.signal.rate_hz,
            settings,
            presence,
            calibration_settings: calibration,
            state: DaemonState::Idle,
            subject: None,
            subject_info: Subject::default(),
            profile: None,
            refused_profile: None,
            requested_model: Model::Sesc,
            calibration: None,
            present_ticks: 0,
            absent_ticks: 0,
            measurements: Vec::new(),
            body: None,
            session: SessionStats::default(),
            last_t: 0.0,
            resume: Vec::new(),
        }
    }

    pub fn state(&self) -> DaemonState {
        self.state
    }

    /// The subject's height, as the store or a recording's header gave it.
    pub fn subject_height_m(&self) -> Option<f64> {
        self.subject_info.height_m
    }

    pub fn subject(&self) -> Option<&str> {
        self.subject.as_deref()
    }

    /// The postures of the subject's calibration cut short (from the store): call before
    /// [`StateMachine::set_subject`]; the next calibration resumes from them.
    pub fn set_resumable_calibration(&mut self, postures: Vec<StaticPosture>) {
        self.resume = postures;
    }

    /// Who is (or will be) on the board, with their stored profile if any.
    pub fn set_subject(
        &mut self,
        id: Option<String>,
        info: Subject,
        profile: Option<Profile>,
        effects: &mut Vec<Effect>,
    ) {
        let changed = id != self.subject;
        self.subject = id;
        self.subject_info = info;
        self.profile = profile;
        self.refused_profile = None;
        if changed && self.state == DaemonState::Calibrating {
            self.calibration = None;
        }
        if matches!(self.state, DaemonState::Tracking | DaemonState::Calibrating) && changed {
            self.enter_tracking_or_calibration(self.last_t, effects);
        }
    }

    fn model(&self) -> Option<Model> {
        match self.state {
            DaemonState::Idle | DaemonState::SubjectPresent => None,
            _ => Some(self.effective_model()),
        }
    }

    /// The model asked for where it can be built for this subject, else Winter's table.
    fn effective_model(&self) -> Model {
        let usable = match self.requested_model {
            Model::Sesc => self.profile.is_some(),
            Model::Literature(table) => {
                !table.for_sex(self.subject_info.sex).needs_sex()
                    && (!table.needs_height() || self.subject_info.height_m.is_some())
            }
        };
        if usable {
            self.requested_model
        } else {
            Model::WINTER
        }
    }

    fn set_state(
        &mut self,
        t: f64,
        state: DaemonState,
        detail: Option<String>,
        effects: &mut Vec<Effect>,
    ) {
        self.state = state;
        effects.push(Effect::Mark {
            t,
            label: format!(
                "state {}{}",
                serde_json::to_value(state)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_string))
                    .unwrap_or_default(),
                detail
                    .as_deref()
                    .map(|d| format!(": {d}"))
                    .unwrap_or_default()
            ),
        });
        effects.push(Effect::Publish(ServerMessage::State {
            t,
            state,
            subject: self.subject.clone(),
            model: self.model(),
            detail,
        }));
    }

    fn enter_tracking_or_calibration(&mut self, t: f64, effects: &mut Vec<Effect>) {
        let refused = self.refused_profile.is_some();
        if self.profile.is_none() && !refused && self.calibration_settings.auto_start {
            self.begin_calibration(t, false, effects);
        } else {
            let detail = if self.profile.is_some() {
                "tracking with the subject's SESC".to_string()
            } else {
                "no profile for this subject: literature model".to_string()
            };
            self.set_state(t, DaemonState::Tracking, Some(detail), effects);
        }
    }

    /// `fresh`: a restart, the postures of one cut short are dropped.
    fn begin_calibration(&mut self, t: f64, fresh: bool, effects: &mut Vec<Effect>) {
        let postures = if fresh {
            self.resume.clear();
            Vec::new()
        } else {
            std::mem::take(&mut self.resume)
        };
        let resumed = postures.len();
        let cs = &self.calibration_settings;
        let frame_model = cs.identified_model();
        self.calibration = Some(Calibration {
            started_t: t,
            postures,
            detector: StaticPostureDetector::new(&self.settings.static_posture, self.rate_hz),
            last_prompt: None,
            online: None,
            recent: RecentPoses::default(),
            frames: FrameScatter::new(&frame_model),
            frame_model,
        });
        effects.push(Effect::CalibrationStarted { resumed });
        // with the stop rule the count aimed at is a floor, not a number to reach
        let (aim, until) = match cs.stop_rule_from() {
            Some(min) => (
                min,
                format!(
                    ", then more until the fit is good (at most {})",
                    cs.max_postures
                ),
            ),
            None => (cs.target_postures, String::new()),
        };
        let detail = if resumed > 0 {
            format!(
                "resuming the calibration cut short: {resumed} postures kept, hold {} more \
                 different postures still{until}",
                aim.saturating_sub(resumed).max(1)
            )
        } else {
            format!("hold at least {aim} different postures still, a few seconds each{until}")
        };
        self.set_state(t, DaemonState::Calibrating, Some(detail), effects);
    }

    /// The CoM estimator for the current model, where one can be built.
    fn estimator(&mut self) -> Option<Estimator> {
        match self.effective_model() {
            Model::Sesc => self.profile.as_ref().map(Estimator::from_profile),
            Model::Literature(table) => {
                let body = self.body.as_ref()?;
                let table = table.for_sex(self.subject_info.sex);
                Estimator::literature(table, body, self.subject_info.height_m).ok()
            }
        }
    }

    /// One filtered 15 Hz tick.
    pub fn on_tick(&mut self, tick: &Tick, effects: &mut Vec<Effect>) {
        self.last_t = tick.t;
        effects.push(Effect::Publish(ServerMessage::Cop {
            t: tick.t,
            cop_board_mm: tick.cop_mm,
            load_kg: tick.load_kg,
        }));
        // On the board with a skeleton; or, with a stored SESC and no board at all (no load
        // samples), the skeleton alone: the Kinect alone is enough to track.
        let board_missing = tick.load_kg.is_none();
        let present_now = tick.pose.is_some()
            && (tick.load_kg.is_some_and(|l| l >= self.presence.min_load_kg)
                || (board_missing && self.profile.is_some()));
        if present_now {
            self.present_ticks += 1;
            self.absent_ticks = 0;
        } else {
            self.absent_ticks += 1;
            self.present_ticks = 0;
        }
        let enter = (self.presence.enter_s * self.rate_hz).round().max(1.0) as u64;
        let leave = (self.presence.leave_s * self.rate_hz).round().max(1.0) as u64;

        if self.state == DaemonState::Idle {
            if self.present_ticks >= enter {
                self.session = SessionStats {
                    started_t: tick.t,
                    ..SessionStats::default()
                };
                self.measurements.clear();
                self.body = None;
                if let Some(p) = self.refused_profile.take() {
                    self.profile = Some(p);
                }
                effects.push(Effect::SessionStarted {
                    t: tick.t,
                    subject: self.subject.clone(),
                });
                self.set_state(tick.t, DaemonState::SubjectPresent, None, effects);
                self.enter_tracking_or_calibration(tick.t, effects);
            } else {
                return;
            }
        } else if self.absent_ticks >= leave {
            let detail = (self.state == DaemonState::Calibrating).then(|| {
                let n = self.calibration.as_ref().map_or(0, |c| c.postures.len());
                format!("the subject left: calibration interrupted after {n} postures")
            });
            // Kept: the same subject stepping back on resumes (they are also in the store).
            if let Some(cal) = self.calibration.take() {
                self.resume = cal.postures;
            }
            effects.push(Effect::SessionEnded {
                t: tick.t,
                summary: self.session_summary(tick.t),
            });
            self.set_state(tick.t, DaemonState::Idle, detail, effects);
            return;
        }

        self.session.ticks += 1;
        if let Some(c) = tick.cop_mm {
            if let Some(p) = self.session.last_cop {
                self.session.cop_path_mm += (c[0] - p[0]).hypot(c[1] - p[1]);
            }
            self.session.last_cop = Some(c);
        }
        if tick.pose.is_some() && self.measurements.len() < 150 {
            self.measurements.push(tick.joints);
            if self.measurements.len().is_multiple_of(30) {
                self.body = BodyMeasurements::from_skeletons(self.measurements.iter());
                self.check_profile_body(tick.t, effects);
            }
        }

        if self.state == DaemonState::Calibrating {
            self.calibrate(tick, effects);
        }
        if let (Some(pose), Some(e)) = (tick.pose.as_ref(), self.estimator()) {
            let com = e.centre_of_mass(pose);
            self.session.com_ticks += 1;
            self.session.com_sum_mm[0] += com.x * 1000.0;
            self.session.com_sum_mm[1] += com.y * 1000.0;
            effects.push(Effect::Publish(ServerMessage::Com {
                t: tick.t,
                com_m: [com.x, com.y, com.z],
                com_board_mm: [com.x * 1000.0, com.y * 1000.0],
                model: self.effective_model(),
                literature: self.effective_model().is_literature(),
                subject: self.subject.clone(),
                com_sd_mm: e.com_sd_mm(pose),
                inferred: pose.is_inferred(),
            }));
        }
    }

    /// Refuses the subject's stored profile when the segments measured on the board are not its
    /// subject's: the operator selected the wrong person, or two people share an id. Tracking
    /// goes on with the literature model; no calibration starts (it would be stored under the
    /// wrong person's id).
    fn check_profile_body(&mut self, t: f64, effects: &mut Vec<Effect>) {
        let (Some(profile), Some(body)) = (&self.profile, &self.body) else {
            return;
        };
        let Err(mismatch) = profile.check_subject(None, Some(body)) else {
            return;
        };
        let detail = format!(
            "refused subject {}'s stored profile: {mismatch}; literature model until the right \
subject is selected",
            self.subject.as_deref().unwrap_or("-")
        );
        tracing::warn!("{detail}");
        self.refused_profile = self.profile.take();
        if self.state == DaemonState::Tracking {
            self.set_state(t, DaemonState::Tracking, Some(detail), effects);
        }
    }

    /// One tick of calibration: a posture accepted (marked and published), the progress fed
    /// back, and, with enough postures, the quality gate tried.
    fn calibrate(&mut self, tick: &Tick, effects: &mut Vec<Effect>) {
        let cs = self.calibration_settings.clone();
        let Some(accepted) = self.accept_posture(tick, &cs, effects) else {
            return;
        };
        let id_settings = IdentificationSettings {
            min_postures: cs.min_postures,
            max_condition_number: cs.gate_max_condition_number,
            ..self.settings.identification.clone()
        };
        let Some(cal) = self.calibration.as_mut() else {
            return;
        };
        let height_m = self.subject_info.height_m;
        let online = update_online(
            &mut cal.online,
            &cal.postures,
            &cs,
            &id_settings,
            self.body.as_ref(),
            height_m,
        );
        let gate = match online.map(|o| planned_feedback(tick.t, o, &cs, cal.last_prompt)) {
            Some((message, prompt, gate)) => {
                effects.push(Effect::Publish(message));
                cal.last_prompt = prompt;
                (accepted >= cs.min_postures).then_some(gate)
            }
            None => {
                effects.push(Effect::Publish(quality_feedback(
                    tick.t,
                    &cal.postures,
                    &cs,
                )));
                (accepted >= cs.min_postures).then(|| {
                    quality_gate(
                        &cal.postures,
                        &cs,
                        &id_settings,
                        self.body.as_ref(),
                        height_m,
                    )
                })
            }
        };
        match gate {
            None => {}
            Some(Ok(id)) => self.identified(tick.t, id, accepted, effects),
            Some(Err(why)) if accepted >= cs.max_postures => self.give_up(
                tick.t,
                format!("{accepted} postures, the quality gate still fails: {why}"),
                effects,
            ),
            Some(Err(why)) => tracing::debug!("calibration goes on ({accepted} postures): {why}"),
        }
    }

    /// Feeds the tick to the posture detector. Some(postures accepted so far) when it closed
    /// a posture (marked and published); gives up at the time limit.
    fn accept_posture(
        &mut self,
        tick: &Tick,
        cs: &CalibrationSettings,
        effects: &mut Vec<Effect>,
    ) -> Option<usize> {
        let cal = self.calibration.as_mut()?;
        cal.recent.push(tick.t, tick.pose.as_ref());
        let Some(posture) = cal.detector.push(tick) else {
            if tick.t - cal.started_t > cs.max_duration_s {
                let n = cal.postures.len();
                self.give_up(
                    tick.t,
                    format!(
                        "time limit of {:.0} s reached with {n} postures",
                        cs.max_duration_s
                    ),
                    effects,
                );
            }
            return None;
        };
        cal.frames
            .add_posture(&cal.frame_model, &cal.recent.of(&posture));
        cal.postures.push(posture);
        let accepted = cal.postures.len();
        let p = &cal.postures[accepted - 1];
        effects.push(Effect::PostureAccepted {
            index: accepted - 1,
            posture: Box::new(p.clone()),
        });
        effects.push(Effect::Mark {
            t: tick.t,
            label: format!(
                "posture {accepted} accepted ({:.2}–{:.2} s)",
                p.t_start, p.t_end
            ),
        });
        effects.push(Effect::Publish(ServerMessage::Posture {
            t: tick.t,
            index: accepted - 1,
            t_start: p.t_start,
            t_end: p.t_end,
            mean_cop_mm: p.mean_cop_mm,
            mean_load_kg: p.mean_load_kg,
            accepted,
            target: cs.target_postures,
            min_postures: cs.stop_rule_from(),
            pose: Some(Box::new(posture_figure(&p.mean_pose))),
        }));
        Some(accepted)
    }

    /// The gate passed: the profile is stored and tracking starts with it.
    fn identified(
        &mut self,
        t: f64,
        id: Identification,
        accepted: usize,
        effects: &mut Vec<Effect>,
    ) {
        // the scatter is of the model identified (the same settings chose both)
        let id = &match self
            .calibration
            .as_ref()
            .filter(|c| c.frame_model == id.report.model)
        {
            Some(c) => id.with_frame_noise(&c.frames),
            None => id,
        };
        let profile = Profile::new(
            &format!("sescd {}", env!("CARGO_PKG_VERSION")),
            ProfileSubject {
                id: self.subject.clone(),
                ..ProfileSubject::from(&self.subject_info)
            },
            id,
            self.settings.clone(),
            Vec::new(),
        )
        .with_body(self.body.clone());
        self.calibration = None;
        effects.push(Effect::CalibrationEnded {
            outcome: "identified",
        });
        self.profile = Some(profile.clone());
        self.requested_model = Model::Sesc;
        effects.push(Effect::Identified {
            profile: Box::new(profile),
        });
        let detail = format!(
            "{} postures, cond(D) = {:.1}, residual rmse = {:.1} mm",
            accepted, id.report.condition_number, id.report.residual_rmse_mm
        );
        self.set_state(t, DaemonState::Identified, Some(detail), effects);
        self.set_state(
            t,
            DaemonState::Tracking,
            Some("tracking with the subject's SESC".to_string()),
            effects,
        );
    }

    fn give_up(&mut self, t: f64, why: String, effects: &mut Vec<Effect>) {
        self.calibration = None;
        effects.push(Effect::CalibrationEnded { outcome: "gave_up" });
        self.set_state(
            t,
            DaemonState::Tracking,
            Some(format!("calibration stopped: {why}; literature model")),
            effects,
        );
    }

    fn session_summary(&self, t: f64) -> SessionTotals {
        let s = &self.session;
        let n = s.com_ticks.max(1) as f64;
        SessionTotals {
            duration_s: t - s.started_t,
            ticks: s.ticks,
            com_ticks: s.com_ticks,
            mean_com_board_mm: [s.com_sum_mm[0] / n, s.com_sum_mm[1] / n],
            cop_path_mm: s.cop_path_mm,
            model: self.effective_model(),
            subject: self.subject.clone(),
        }
    }

    /// `start_calibration` (`restart`: `restart_calibration`, which may interrupt one).
    pub fn start_calibration(
        &mut self,
        restart: bool,
        effects: &mut Vec<Effect>,
    ) -> Result<MachineStatus, ProtocolError> {
        if self.state == DaemonState::Idle {
            return Err(ProtocolError::new("wrong_state", "nobody is on the board"));
        }
        if !restart && self.state == DaemonState::Calibrating {
            return Err(ProtocolError::new(
                "wrong_state",
                "already calibrating (use restart_calibration)",
            ));
        }
        self.begin_calibration(self.last_t, restart, effects);
        Ok(self.status())
    }

    /// `cancel_calibration`: tracking goes on with a literature model.
    pub fn cancel_calibration(
        &mut self,
        effects: &mut Vec<Effect>,
    ) -> Result<MachineStatus, ProtocolError> {
        if self.state != DaemonState::Calibrating {
            return Err(ProtocolError::new("wrong_state", "not calibrating"));
        }
        self.calibration = None;
        effects.push(Effect::CalibrationEnded {
            outcome: "cancelled",
        });
        self.set_state(
            self.last_t,
            DaemonState::Tracking,
            Some("calibration cancelled".to_string()),
            effects,
        );
        Ok(self.status())
    }

    /// `set_model`: the SESC only once the subject has a profile.
    pub fn set_model(
        &mut self,
        model: Model,
        effects: &mut Vec<Effect>,
    ) -> Result<MachineStatus, ProtocolError> {
        if model == Model::Sesc && self.profile.is_none() {
            return Err(ProtocolError::new(
                "wrong_state",
                format!(
                    "no SESC profile for subject {}: calibrate first",
                    self.subject.as_deref().unwrap_or("-")
                ),
            ));
        }
        self.requested_model = model;
        if self.state == DaemonState::Tracking {
            self.set_state(
                self.last_t,
                DaemonState::Tracking,
                Some(format!("model set to {}", model.name())),
                effects,
            );
        }
        Ok(self.status())
    }

    pub fn status(&self) -> MachineStatus {
        MachineStatus {
            state: self.state,
            subject: self.subject.clone(),
            model: self.model(),
            literature: self.model().is_some_and(Model::is_literature),
            has_profile: self.profile.is_some(),
            postures_accepted: self.calibration.as_ref().map(|c| c.postures.len()),
            t: self.last_t,
        }
    }
}

/// A posture's mean pose as the protocol sends it.
fn posture_figure(pose: &crate::body::BodyPose) -> crate::protocol::PostureFigure {
    let v = |x: &nalgebra::Vector3<f64>| [x.x, x.y, x.z];
    let a = &pose.torso_frame;
    crate::protocol::PostureFigure {
        hip_centre_m: v(&pose.hip_centre_m),
        torso_axes: [0, 1, 2].map(|c| [a[(0, c)], a[(1, c)], a[(2, c)]]),
        limb_directions: pose.limb_directions.map(|d| v(&d)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::run_live;
    use crate::simulate::{simulate, SimulationConfig};

    /// A simulated session through the live path and the machine; returns the effects and
    /// the ticks it was fed.
    fn run_session(
        s: &crate::simulate::SimulatedSession,
        machine: &mut StateMachine,
    ) -> (Vec<Effect>, Vec<Tick>) {
        let mut effects = Vec::new();
        let mut ticks = Vec::new();
        run_live(
            &s.header,
            &s.records,
            &AnalysisSettings::default().signal,
            |t| {
                machine.on_tick(&t, &mut effects);
                ticks.push(t);
            },
        );
        (effects, ticks)
    }

    /// The second session of simulated subject 1: six holds, as good as 40 for tracking (a
    /// calibration of 40 holds takes about 10 s in a debug build), simulated once.
    fn second_session() -> &'static crate::simulate::SimulatedSession {
        static SESSION: std::sync::OnceLock<crate::simulate::SimulatedSession> =
            std::sync::OnceLock::new();
        SESSION.get_or_init(|| {
            let mut config = SimulationConfig::new(2);
            config.subject_seed = 1;
            config.postures = 6;
            simulate(&config).unwrap()
        })
    }

    /// The postures a run accepted, in order.
    fn accepted(effects: &[Effect]) -> Vec<StaticPosture> {
        effects
            .iter()
            .filter_map(|e| match e {
                Effect::PostureAccepted { posture, .. } => Some((**posture).clone()),
                _ => None,
            })
            .collect()
    }

    /// The per-frame term of a profile computed again in one batch from the ticks of
    /// `postures` (`FrameScatter::from_ticks`), against the one the machine accumulated.
    fn assert_frame_term_is_the_batch_one(
        profile: &Profile,
        ticks: &[Tick],
        postures: &[StaticPosture],
    ) {
        let parameters: Vec<f64> = profile.parameters.iter().map(|p| p.value_m).collect();
        let batch = FrameScatter::from_ticks(&profile.model, ticks, postures)
            .sd_m(&parameters)
            .expect("a batch per-frame term");
        let got = profile
            .report
            .estimation
            .frame_sd_m
            .expect("a per-frame term");
        for axis in 0..2 {
            assert!(
                (got[axis] - batch[axis]).abs() <= 1e-12 * batch[axis],
                "axis {axis}: {got:?} accumulated, {batch:?} in one batch"
            );
        }
    }

    fn states(effects: &[Effect]) -> Vec<DaemonState> {
        effects
            .iter()
            .filter_map(|e| match e {
                Effect::Publish(ServerMessage::State { state, .. }) => Some(*state),
                _ => None,
            })
            .collect()
    }

    /// The effects and ticks of a calibration session of simulated subject 1 (id "sim-1", no
    /// profile), run once for every test that needs one. 20 holds: the stop rule identifies
    /// the subject at 12 and the rest is tracking; the simulator's default 40 only added more
    /// tracking, and as long again to simulate and run.
    fn calibration_run() -> &'static (Vec<Effect>, Vec<Tick>) {
        static RUN: std::sync::OnceLock<(Vec<Effect>, Vec<Tick>)> = std::sync::OnceLock::new();
        RUN.get_or_init(|| {
            let mut m = machine();
            let mut e = Vec::new();
            m.set_subject(Some("sim-1".into()), Subject::default(), None, &mut e);
            let mut config = SimulationConfig::new(1);
            config.postures = 20;
            run_session(&simulate(&config).unwrap(), &mut m)
        })
    }

    fn calibration_session() -> &'static [Effect] {
        &calibration_run().0
    }

    #[test]
    fn a_calibration_session_goes_from_idle_to_tracking_and_back() {
        let effects = calibration_session();
        use DaemonState::*;
        assert_eq!(
            states(effects),
            [SubjectPresent, Calibrating, Identified, Tracking, Idle]
        );
        let profile = effects
            .iter()
            .find_map(|e| match e {
                Effect::Identified { profile } => Some(profile.clone()),
                _ => None,
            })
            .unwrap();
        // the stop rule decides from calibration.min_postures (12) on
        assert!(profile.report.postures.len() >= 12);
        // with the prior cond(D) is no gate; with the trunk terms (near upright their columns
        // are nearly the offset's and r1's) it is about 100, finite all the same
        assert!(profile.model.trunk_terms);
        assert!(profile.report.condition_number.is_finite());
        // the per-frame term of the CoM sd, from the accepted postures' own ticks: mm-sized
        let frame = profile
            .report
            .estimation
            .frame_sd_m
            .expect("a per-frame term");
        assert!(
            frame.iter().all(|f| (0.001..0.015).contains(f)),
            "{frame:?}"
        );
        // accumulated posture by posture, it is the batch computation's over the same ticks
        let accepted = accepted(effects);
        assert_eq!(accepted.len(), profile.report.postures.len());
        assert_frame_term_is_the_batch_one(&profile, &calibration_run().1, &accepted);
        // postures and quality were published during calibration, with suggestions
        let postures = effects
            .iter()
            .filter(|e| matches!(e, Effect::Publish(ServerMessage::Posture { .. })))
            .count();
        assert_eq!(postures, profile.report.postures.len());
        // the stop rule's floor reaches the subject and the clients, not the old target
        assert!(effects.iter().any(|e| matches!(
            e,
            Effect::Publish(ServerMessage::Posture {
                min_postures: Some(12),
                ..
            })
        )));
        assert!(effects.iter().any(|e| matches!(e,
            Effect::Publish(ServerMessage::State { detail: Some(d), .. })
                if d.starts_with("hold at least 12 different postures"))));
        assert!(effects.iter().any(|e| matches!(e,
            Effect::Publish(ServerMessage::Quality { suggestion: Some(_), segments, .. }) if segments.len() == 7)));
        // the default prompt policy: the catalogue's order, from its first prompt
        let prompted: Vec<&str> = effects
            .iter()
            .filter_map(|e| match e {
                Effect::Publish(ServerMessage::Quality {
                    suggestion: Some(s),
                    ..
                }) => PROMPTS.iter().find(|p| p.words == s).map(|p| p.words),
                _ => None,
            })
            .collect();
        let order = crate::calibration_plan::CATALOGUE_ORDER;
        assert!(prompted.len() >= 2, "{prompted:?}");
        assert_eq!(
            prompted[..2],
            [PROMPTS[order[0]].words, PROMPTS[order[1]].words]
        );
        // CoM streamed: literature while calibrating, the SESC afterwards
        let coms: Vec<(Model, bool)> = effects
            .iter()
            .filter_map(|e| match e {
                Effect::Publish(ServerMessage::Com {
                    model, literature, ..
                }) => Some((*model, *literature)),
                _ => None,
            })
            .collect();
        assert!(coms.contains(&(Model::WINTER, true)));
        assert!(coms.contains(&(Model::Sesc, false)));
        // a literature table has no covariance: no sd on its CoM
        assert!(effects.iter().all(|e| !matches!(
            e,
            Effect::Publish(ServerMessage::Com {
                literature: true,
                com_sd_mm: Some(_),
                ..
            })
        )));
        assert!(matches!(
            effects.first(),
            Some(Effect::Publish(ServerMessage::Cop { .. }))
        ));
        let ended = effects
            .iter()
            .filter(|e| matches!(e, Effect::SessionEnded { .. }))
            .count();
        assert_eq!(ended, 1);
    }

    fn machine() -> StateMachine {
        StateMachine::new(
            AnalysisSettings::default(),
            PresenceSettings::default(),
            CalibrationSettings::default(),
        )
    }

    /// The profile a calibration session of simulated subject 1 gives.
    fn calibrated_profile() -> Profile {
        calibration_session()
            .iter()
            .find_map(|e| match e {
                Effect::Identified { profile } => Some(*profile.clone()),
                _ => None,
            })
            .expect("the calibration session passes the quality gate")
    }

    #[test]
    fn with_a_stored_profile_the_subject_goes_straight_to_tracking() {
        let profile = calibrated_profile();
        let mut m = machine();
        let mut e = Vec::new();
        m.set_subject(
            Some("sim-1".into()),
            Subject::default(),
            Some(profile),
            &mut e,
        );
        let (second, _) = run_session(second_session(), &mut m);
        use DaemonState::*;
        assert_eq!(states(&second), [SubjectPresent, Tracking, Idle]);
        assert!(second.iter().all(|e| !matches!(
            e,
            Effect::Publish(ServerMessage::Com {
                literature: true,
                ..
            })
        )));
        // the stored profile has the parameters' covariance: every CoM carries its sd
        let sds: Vec<Option<[f64; 2]>> = second
            .iter()
            .filter_map(|e| match e {
                Effect::Publish(ServerMessage::Com { com_sd_mm, .. }) => Some(*com_sd_mm),
                _ => None,
            })
            .collect();
        assert!(!sds.is_empty());
        assert!(
            sds.iter()
                .all(|sd| sd.is_some_and(|sd| sd.iter().all(|v| *v > 0.5 && *v < 100.0))),
            "{:?}",
            sds.iter().find(|sd| sd.is_none())
        );
    }

    #[test]
    fn with_a_profile_the_skeleton_alone_is_enough_to_track() {
        let profile = calibrated_profile();
        let mut s = second_session().clone();
        s.records
            .retain(|r| !matches!(r, crate::recording::Record::Board(_)));
        for with_profile in [true, false] {
            let mut m = machine();
            let mut effects = Vec::new();
            m.set_subject(
                Some("sim-1".into()),
                Subject::default(),
                with_profile.then(|| profile.clone()),
                &mut effects,
            );
            run_live(
                &s.header,
                &s.records,
                &AnalysisSettings::default().signal,
                |t| m.on_tick(&t, &mut effects),
            );
            let coms = effects
                .iter()
                .filter(|e| matches!(e, Effect::Publish(ServerMessage::Com { .. })))
                .count();
            if with_profile {
                use DaemonState::*;
                assert_eq!(states(&effects), [SubjectPresent, Tracking, Idle]);
                assert!(coms > 300, "{coms}");
            } else {
                // without a profile nothing can be done without the board
                assert!(states(&effects).is_empty());
                assert_eq!(coms, 0);
            }
        }
    }

    #[test]
    fn a_resumed_calibration_s_per_frame_term_is_of_its_new_postures_only() {
        // the first session's postures resumed (they come from the store, without ticks): the
        // gate passes again once new ones come, and the term is of their ticks alone
        let resumed = accepted(calibration_session());
        let mut m = machine();
        let mut e = Vec::new();
        m.set_resumable_calibration(resumed.clone());
        m.set_subject(Some("sim-1".into()), Subject::default(), None, &mut e);
        let (effects, ticks) = run_session(second_session(), &mut m);
        assert!(effects.contains(&Effect::CalibrationStarted {
            resumed: resumed.len()
        }));
        let new = accepted(&effects);
        let profile = effects
            .iter()
            .find_map(|e| match e {
                Effect::Identified { profile } => Some(profile),
                _ => None,
            })
            .expect("identified with the resumed postures");
        assert_eq!(profile.report.postures.len(), resumed.len() + new.len());
        assert!(!new.is_empty());
        assert_frame_term_is_the_batch_one(profile, &ticks, &new);
    }

    #[test]
    fn commands_check_the_state() {
        let mut m = machine();
        let mut e = Vec::new();
        assert_eq!(
            m.start_calibration(false, &mut e).unwrap_err().code,
            "wrong_state"
        );
        assert_eq!(
            m.cancel_calibration(&mut e).unwrap_err().code,
            "wrong_state"
        );
        assert_eq!(
            m.set_model(Model::Sesc, &mut e).unwrap_err().code,
            "wrong_state"
        );
        assert!(m.set_model(Model::WINTER, &mut e).is_ok());
        assert_eq!(serde_json::to_value(m.status()).unwrap()["state"], "idle");
    }
}
