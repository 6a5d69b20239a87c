//! Guided balance assessments (docs/assessments.md): quiet standing eyes open and closed, the
//! mCTSIB, the limits of stability, weight-bearing symmetry.
//!
//! Pure, like the daemon's state machine: [`Assessment`] is driven by 15 Hz ticks, raw board
//! samples and the therapist's commands, and answers with [`Event`]s (prompts in words, phase
//! changes, the result); the daemon publishes them, stores the result and cues the simulated
//! subject. The measures come from `posturography` and [`measures`].

pub mod kinds;
pub mod measures;

use serde::{Deserialize, Serialize};

pub use kinds::{Condition, Cue, Direction, Eyes, Kind, Options, Surface, Trial};
pub use measures::{LoadSample, MeasureValue, Measures, TickSample};

/// Who a prompt is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Audience {
    Subject,
    Therapist,
}

/// Where the assessment stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Waiting for `assess_confirm`.
    AwaitingConfirm,
    /// Following the prompt, not measured yet.
    Settling,
    Measuring,
    Finished,
    Cancelled,
}

/// What fixes an assessment when it starts.
#[derive(Debug, Clone, PartialEq)]
pub struct Setup {
    pub kind: Kind,
    pub options: Options,
    pub subject: String,
    /// The subject's height (the foot model of the support polygon; limits of stability need it).
    pub height_m: Option<f64>,
    pub sensor_spacing_mm: [f64; 2],
    /// Board samples below this total load are not the subject's (the presence threshold).
    pub min_load_kg: f64,
}

/// One trial as it ran.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialRecord {
    pub key: String,
    pub condition: Condition,
    /// The measured window, seconds of the daemon's timeline (a recording's `t`).
    pub t_from_s: f64,
    pub t_to_s: f64,
    pub settle_from_s: f64,
}

/// The finished assessment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AssessmentResult {
    pub kind: Kind,
    pub subject: String,
    pub options: Options,
    pub trials: Vec<TrialRecord>,
    pub measures: Measures,
    /// Limits of stability: the polygon's vertices, mm from each reference stance, in
    /// [`Direction::ALL`]'s order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub los_polygon_mm: Vec<[f64; 2]>,
    pub t_from_s: f64,
    pub t_to_s: f64,
}

/// What the assessment asks of the daemon.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// Say this, and (for the simulated subject) what it means.
    Prompt {
        t: f64,
        audience: Audience,
        text: String,
        cue: Cue,
    },
    /// A new phase of trial `trial` (0-based).
    Phase {
        t: f64,
        phase: Phase,
        trial: usize,
        condition: Condition,
        /// Seconds until the phase ends by itself (None: until a confirmation).
        remaining_s: Option<f64>,
    },
    Finished(Box<AssessmentResult>),
    Cancelled {
        t: f64,
        reason: String,
    },
}

/// A running assessment.
pub struct Assessment {
    setup: Setup,
    trials: Vec<Trial>,
    index: usize,
    phase: Phase,
    phase_from: f64,
    settle_from: f64,
    started_t: f64,
    /// The current trial's ticks and loads, from its settle on.
    ticks: Vec<TickSample>,
    loads: Vec<LoadSample>,
    records: Vec<TrialRecord>,
    measures: Measures,
    leans: Vec<(Direction, Option<f64>)>,
    support_pct: Vec<f64>,
    last_t: f64,
}

impl Assessment {
    /// Starts `setup.kind` at `t`, or says why it cannot.
    pub fn start(setup: Setup, t: f64, events: &mut Vec<Event>) -> Result<Assessment, String> {
        let trials = kinds::plan(setup.kind, &setup.options)?;
        if setup.kind == Kind::LimitsOfStability
            && !setup.height_m.is_some_and(|h| h.is_finite() && h > 0.5)
        {
            return Err(format!(
                "limits_of_stability needs subject {}'s height (the foot model of the support \
                 polygon): store it with the subject",
                setup.subject
            ));
        }
        let mut a = Assessment {
            setup,
            trials,
            index: 0,
            phase: Phase::AwaitingConfirm,
            phase_from: t,
            settle_from: t,
            started_t: t,
            ticks: Vec::new(),
            loads: Vec::new(),
            records: Vec::new(),
            measures: Measures::default(),
            leans: Vec::new(),
            support_pct: Vec::new(),
            last_t: t,
        };
        a.enter_trial(t, events);
        Ok(a)
    }

    pub fn kind(&self) -> Kind {
        self.setup.kind
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Where it stands, for `assess_status` and `status`.
    pub fn progress(&self) -> Progress {
        let trial = &self.trials[self.index.min(self.trials.len() - 1)];
        let remaining_s = match self.phase {
            Phase::Settling => Some(trial.settle_s - (self.last_t - self.phase_from)),
            Phase::Measuring => Some(trial.duration_s - (self.last_t - self.phase_from)),
            _ => None,
        }
        .map(|r| r.max(0.0));
        Progress {
            kind: self.setup.kind,
            subject: self.setup.subject.clone(),
            phase: self.phase,
            trial: self.index,
            trials: self.trials.len(),
            condition: trial.condition,
            remaining_s,
            started_t: self.started_t,
        }
    }

    fn enter_trial(&mut self, t: f64, events: &mut Vec<Event>) {
        let trial = self.trials[self.index].clone();
        if trial.needs_confirm {
            self.set_phase(Phase::AwaitingConfirm, t, events);
            events.push(Event::Prompt {
                t,
                audience: Audience::Subject,
                text: "Please wait, standing at ease.".into(),
                cue: Cue::Rest,
            });
            events.push(Event::Prompt {
                t,
                audience: Audience::Therapist,
                text: trial.confirm_prompt.clone().unwrap_or_default(),
                cue: Cue::Rest,
            });
        } else {
            self.settle(t, events);
        }
    }

    fn settle(&mut self, t: f64, events: &mut Vec<Event>) {
        let trial = &self.trials[self.index];
        // Limits of stability: centred and still first (the reference stance), then lean.
        let cue = match trial.cue {
            Cue::Lean { .. } => Cue::Stand {
                eyes: Eyes::Open,
                surface: Surface::Firm,
            },
            c => c,
        };
        events.push(Event::Prompt {
            t,
            audience: Audience::Subject,
            text: trial.prompt.clone(),
            cue,
        });
        self.ticks.clear();
        self.loads.clear();
        self.settle_from = t;
        self.set_phase(Phase::Settling, t, events);
    }

    fn set_phase(&mut self, phase: Phase, t: f64, events: &mut Vec<Event>) {
        self.phase = phase;
        self.phase_from = t;
        let trial = &self.trials[self.index];
        events.push(Event::Phase {
            t,
            phase,
            trial: self.index,
            condition: trial.condition,
            remaining_s: match phase {
                Phase::Settling => Some(trial.settle_s),
                Phase::Measuring => Some(trial.duration_s),
                _ => None,
            },
        });
    }

    /// The therapist confirms the next condition.
    pub fn confirm(&mut self, t: f64, events: &mut Vec<Event>) -> Result<(), String> {
        if self.phase != Phase::AwaitingConfirm {
            return Err(format!(
                "nothing to confirm: {} trial {} of {} is {}",
                self.setup.kind.name(),
                self.index + 1,
                self.trials.len(),
                match self.phase {
                    Phase::Settling => "settling",
                    Phase::Measuring => "being measured",
                    _ => "over",
                }
            ));
        }
        self.settle(t, events);
        Ok(())
    }

    /// Stops it, keeping no result.
    pub fn cancel(&mut self, t: f64, reason: &str, events: &mut Vec<Event>) {
        self.phase = Phase::Cancelled;
        events.push(Event::Prompt {
            t,
            audience: Audience::Subject,
            text: "The assessment is stopped. You can relax.".into(),
            cue: Cue::Rest,
        });
        events.push(Event::Cancelled {
            t,
            reason: reason.to_string(),
        });
    }

    /// A raw board sample (they arrive ahead of the ticks, which lag the filter).
    pub fn on_load(&mut self, s: LoadSample) {
        if matches!(self.phase, Phase::Settling | Phase::Measuring) {
            self.loads.push(s);
        }
    }

    /// One tick.
    pub fn on_tick(&mut self, s: TickSample, events: &mut Vec<Event>) {
        self.last_t = s.t_s;
        if !matches!(self.phase, Phase::Settling | Phase::Measuring) {
            return;
        }
        let trial = self.trials[self.index].clone();
        if self.phase == Phase::Settling && s.t_s >= self.phase_from + trial.settle_s {
            self.set_phase(Phase::Measuring, s.t_s, events);
            let text = match trial.condition.direction {
                Some(_) => "Lean now, as far as you can, and hold.".to_string(),
                None => "Measuring now: keep still.".to_string(),
            };
            events.push(Event::Prompt {
                t: s.t_s,
                audience: Audience::Subject,
                text,
                cue: trial.cue,
            });
        }
        if self.phase == Phase::Measuring && s.t_s >= self.phase_from + trial.duration_s {
            self.end_trial(s.t_s, events);
            return;
        }
        self.ticks.push(s);
    }

    fn end_trial(&mut self, t: f64, events: &mut Vec<Event>) {
        let trial = self.trials[self.index].clone();
        let from = self.phase_from;
        let key = trial.condition.key();
        let in_window = |x: f64| x >= from && x < t;
        let ticks: Vec<TickSample> = self
            .ticks
            .iter()
            .copied()
            .filter(|s| in_window(s.t_s))
            .collect();
        let loads: Vec<LoadSample> = self
            .loads
            .iter()
            .copied()
            .filter(|s| in_window(s.t_s))
            .collect();
        let st = &self.setup;
        match (st.kind, trial.condition.direction) {
            (Kind::LimitsOfStability, Some(d)) => {
                let reference: Vec<TickSample> = self
                    .ticks
                    .iter()
                    .copied()
                    .filter(|s| s.t_s < from && s.t_s >= from - 1.0_f64.min(trial.settle_s))
                    .collect();
                let half = [
                    st.sensor_spacing_mm[0] / 2000.0,
                    st.sensor_spacing_mm[1] / 2000.0,
                ];
                let poly = measures::support_polygon(&reference, st.height_m.unwrap_or(0.0), half);
                let r = match poly {
                    None => Err("no support polygon: the foot joints were not seen during the reference stance".to_string()),
                    Some(p) => measures::lean(d, &reference, &ticks, &p),
                };
                let m = &mut self.measures;
                match r {
                    Ok(l) => {
                        m.put(format!("{key}.excursion_mm"), "mm", l.excursion_mm);
                        m.put(format!("{key}.support_mm"), "mm", l.support_mm);
                        let pct = 100.0 * l.excursion_mm / l.support_mm;
                        m.put(format!("{key}.excursion_pct_support"), "%", pct);
                        if pct.is_finite() {
                            self.support_pct.push(pct);
                        }
                        match l.directional_control_pct {
                            Some(dc) => m.put(format!("{key}.directional_control_pct"), "%", dc),
                            None => m.fail(
                                format!("{key}.directional_control_pct"),
                                "the CoM never moved toward the target",
                            ),
                        }
                        m.put(format!("{key}.time_to_max_s"), "s", l.t_max_s - from);
                        self.leans.push((d, Some(l.excursion_mm)));
                    }
                    Err(e) => {
                        m.fail(format!("{key}.excursion_mm"), e);
                        self.leans.push((d, None));
                    }
                }
            }
            (Kind::WeightBearing, _) => {
                self.measures
                    .extend(measures::weight_bearing(&loads, st.min_load_kg));
            }
            _ => self.measures.extend(measures::quiet_standing(
                &key,
                &loads,
                &ticks,
                st.sensor_spacing_mm,
                st.min_load_kg,
            )),
        }
        self.records.push(TrialRecord {
            key,
            condition: trial.condition,
            t_from_s: from,
            t_to_s: t,
            settle_from_s: self.settle_from,
        });
        self.index += 1;
        if self.index < self.trials.len() {
            self.enter_trial(t, events);
        } else {
            self.finish(t, events);
        }
    }

    fn finish(&mut self, t: f64, events: &mut Vec<Event>) {
        self.index = self.trials.len() - 1;
        let mut measures = std::mem::take(&mut self.measures);
        let mut polygon = Vec::new();
        match self.setup.kind {
            Kind::QuietStanding => measures.extend(measures::romberg_quotients("firm", &measures)),
            Kind::Mctsib => {
                let firm = measures::romberg_quotients("firm", &measures);
                let foam = measures::romberg_quotients("foam", &measures);
                measures.extend(firm);
                measures.extend(foam);
            }
            Kind::LimitsOfStability => {
                polygon = measures::los_polygon(&self.leans);
                measures.put("los.area_mm2", "mm²", measures::polygon_area(&polygon));
                if !self.support_pct.is_empty() {
                    let n = self.support_pct.len() as f64;
                    measures.put(
                        "los.mean_excursion_pct_support",
                        "%",
                        self.support_pct.iter().sum::<f64>() / n,
                    );
                }
                let dcs: Vec<f64> = Direction::ALL
                    .iter()
                    .filter_map(|d| {
                        measures.get(&format!("lean_{}.directional_control_pct", d.name()))
                    })
                    .collect();
                if !dcs.is_empty() {
                    measures.put(
                        "los.mean_directional_control_pct",
                        "%",
                        dcs.iter().sum::<f64>() / dcs.len() as f64,
                    );
                }
            }
            Kind::WeightBearing => {}
        }
        self.phase = Phase::Finished;
        events.push(Event::Prompt {
            t,
            audience: Audience::Subject,
            text: "Done, thank you. You can relax.".into(),
            cue: Cue::Rest,
        });
        events.push(Event::Finished(Box::new(AssessmentResult {
            kind: self.setup.kind,
            subject: self.setup.subject.clone(),
            options: self.setup.options,
            trials: std::mem::take(&mut self.records),
            measures,
            los_polygon_mm: polygon,
            t_from_s: self.started_t,
            t_to_s: t,
        })));
    }
}

/// `assess_status`'s answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    pub kind: Kind,
    pub subject: String,
    pub phase: Phase,
    /// 0-based.
    pub trial: usize,
    pub trials: usize,
    pub condition: Condition,
    pub remaining_s: Option<f64>,
    pub started_t: f64,
}

#[cfg(test)]
mod tests;
