//! The protocols: which trials each assessment runs, how long, and what the subject is told.

use serde::{Deserialize, Serialize};

/// The guided assessments (docs/assessments.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// Quiet standing, eyes open then eyes closed; the Romberg quotients.
    QuietStanding,
    /// The modified Clinical Test of Sensory Interaction on Balance: firm and foam × eyes open
    /// and closed, each condition confirmed by the therapist.
    Mctsib,
    /// Limits of stability: the CoM's furthest lean in 8 directions.
    LimitsOfStability,
    /// Weight-bearing symmetry: the left/right share of the load.
    WeightBearing,
}

impl Kind {
    pub const ALL: [Kind; 4] = [
        Kind::QuietStanding,
        Kind::Mctsib,
        Kind::LimitsOfStability,
        Kind::WeightBearing,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Kind::QuietStanding => "quiet_standing",
            Kind::Mctsib => "mctsib",
            Kind::LimitsOfStability => "limits_of_stability",
            Kind::WeightBearing => "weight_bearing",
        }
    }

    pub fn from_name(s: &str) -> Option<Kind> {
        Kind::ALL.into_iter().find(|k| k.name() == s)
    }

    /// The default unmeasured time to follow a prompt: limits of stability also need the
    /// return from the last lean done before the reference stance (its last second).
    pub fn default_settle_s(self) -> f64 {
        match self {
            Kind::LimitsOfStability => 5.0,
            _ => DEFAULT_SETTLE_S,
        }
    }

    /// The default length of one trial, seconds.
    pub fn default_trial_s(self) -> f64 {
        match self {
            // 30 s per condition: the usual quiet-standing and mCTSIB trial (Shumway-Cook &
            // Horak 1986 used 30 s per condition).
            Kind::QuietStanding | Kind::Mctsib => 30.0,
            // 8 s per direction, as the NeuroCom LOS test gives each target.
            Kind::LimitsOfStability => 8.0,
            Kind::WeightBearing => 20.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Eyes {
    Open,
    Closed,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Surface {
    Firm,
    Foam,
}

/// The 8 lean directions, clockwise from forward (as seen from above, the subject facing +y).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    Forward,
    ForwardRight,
    Right,
    BackwardRight,
    Backward,
    BackwardLeft,
    Left,
    ForwardLeft,
}

impl Direction {
    pub const ALL: [Direction; 8] = [
        Direction::Forward,
        Direction::ForwardRight,
        Direction::Right,
        Direction::BackwardRight,
        Direction::Backward,
        Direction::BackwardLeft,
        Direction::Left,
        Direction::ForwardLeft,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Direction::Forward => "forward",
            Direction::ForwardRight => "forward_right",
            Direction::Right => "right",
            Direction::BackwardRight => "backward_right",
            Direction::Backward => "backward",
            Direction::BackwardLeft => "backward_left",
            Direction::Left => "left",
            Direction::ForwardLeft => "forward_left",
        }
    }

    /// Clockwise from forward, degrees.
    pub fn bearing_deg(self) -> f64 {
        45.0 * Direction::ALL.iter().position(|d| *d == self).unwrap_or(0) as f64
    }

    /// The unit vector in the board frame (x toward the subject's right, y anterior).
    pub fn unit(self) -> [f64; 2] {
        let (s, c) = self.bearing_deg().to_radians().sin_cos();
        [s, c]
    }

    fn words(self) -> &'static str {
        match self {
            Direction::Forward => "forward",
            Direction::ForwardRight => "forward and to your right",
            Direction::Right => "to your right",
            Direction::BackwardRight => "backward and to your right",
            Direction::Backward => "backward",
            Direction::BackwardLeft => "backward and to your left",
            Direction::Left => "to your left",
            Direction::ForwardLeft => "forward and to your left",
        }
    }
}

/// What one trial asks of the subject.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Condition {
    pub eyes: Eyes,
    pub surface: Surface,
    /// Limits of stability: the lean's direction.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub direction: Option<Direction>,
}

impl Condition {
    /// `eo_firm`, `ec_foam`, `lean_forward`, …: the key of the trial's measures.
    pub fn key(&self) -> String {
        if let Some(d) = self.direction {
            return format!("lean_{}", d.name());
        }
        let eyes = match self.eyes {
            Eyes::Open => "eo",
            Eyes::Closed => "ec",
        };
        let surface = match self.surface {
            Surface::Firm => "firm",
            Surface::Foam => "foam",
        };
        format!("{eyes}_{surface}")
    }
}

/// What the subject is asked to do now: the prompt's meaning, for a listener that is not a
/// person (the simulated subject follows it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "do", rename_all = "snake_case")]
pub enum Cue {
    /// Stand still, arms by the sides, as the condition says.
    Stand { eyes: Eyes, surface: Surface },
    /// Lean as far as possible in `direction` without lifting the heels or toes, and hold.
    Lean { direction: Direction },
    /// The assessment is over (or waits for the therapist): stand at ease, eyes open.
    Rest,
}

/// One trial of a protocol.
#[derive(Debug, Clone, PartialEq)]
pub struct Trial {
    pub condition: Condition,
    /// Measured for this long, seconds, after `settle_s` of following the prompt unmeasured.
    pub duration_s: f64,
    pub settle_s: f64,
    /// The therapist must `assess_confirm` before it starts (e.g. the foam is in place).
    pub needs_confirm: bool,
    /// What the therapist is asked to confirm (when `needs_confirm`).
    pub confirm_prompt: Option<String>,
    /// What the subject hears as the settle begins.
    pub prompt: String,
    /// What the subject is asked to do during settle and trial.
    pub cue: Cue,
}

/// `assess_start`'s options (all optional; unknown keys are refused).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Options {
    /// Each trial's measured length, seconds (default: the kind's).
    pub trial_s: Option<f64>,
    /// Unmeasured time to follow each prompt before a trial, seconds (default 3; limits of
    /// stability 5, the reference stance being its last second).
    pub settle_s: Option<f64>,
}

/// The default settle: long enough to close the eyes or step onto the foam and stop moving.
pub const DEFAULT_SETTLE_S: f64 = 3.0;
/// The shortest trial the measures accept (the spectra need 256 samples at 25 Hz ≈ 10 s; a
/// shorter trial still gives the positional and dynamic ones).
pub const MIN_TRIAL_S: f64 = 2.0;
pub const MAX_TRIAL_S: f64 = 600.0;

impl Options {
    /// The checked lengths, or why not (naming the option).
    pub fn resolve(&self, kind: Kind) -> Result<(f64, f64), String> {
        let trial = self.trial_s.unwrap_or(kind.default_trial_s());
        let settle = self.settle_s.unwrap_or(kind.default_settle_s());
        if !(trial.is_finite() && (MIN_TRIAL_S..=MAX_TRIAL_S).contains(&trial)) {
            return Err(format!(
                "options.trial_s = {trial}: must be between {MIN_TRIAL_S} and {MAX_TRIAL_S} s"
            ));
        }
        if !(settle.is_finite() && (1.0..=60.0).contains(&settle)) {
            return Err(format!(
                "options.settle_s = {settle}: must be between 1 and 60 s (limits of stability \
                 measure the reference stance over it)"
            ));
        }
        Ok((trial, settle))
    }
}

fn stand_prompt(eyes: Eyes, surface: Surface) -> String {
    let place = match surface {
        Surface::Firm => "on the board",
        Surface::Foam => "on the foam",
    };
    let eyes = match eyes {
        Eyes::Open => "keep your eyes open and look straight ahead",
        Eyes::Closed => "close your eyes and keep them closed",
    };
    format!("Stand still {place}, feet where they are, arms by your sides; {eyes}.")
}

/// The trials of `kind` with `options`.
pub fn plan(kind: Kind, options: &Options) -> Result<Vec<Trial>, String> {
    let (duration_s, settle_s) = options.resolve(kind)?;
    let stand = |eyes, surface, needs_confirm, confirm: Option<&str>| Trial {
        condition: Condition {
            eyes,
            surface,
            direction: None,
        },
        duration_s,
        settle_s,
        needs_confirm,
        confirm_prompt: confirm.map(str::to_string),
        prompt: stand_prompt(eyes, surface),
        cue: Cue::Stand { eyes, surface },
    };
    Ok(match kind {
        Kind::QuietStanding => vec![
            stand(Eyes::Open, Surface::Firm, false, None),
            stand(Eyes::Closed, Surface::Firm, false, None),
        ],
        Kind::Mctsib => vec![
            stand(
                Eyes::Open,
                Surface::Firm,
                true,
                Some("Condition 1, firm surface, eyes open: confirm when the subject stands on the board without the foam."),
            ),
            stand(
                Eyes::Closed,
                Surface::Firm,
                true,
                Some("Condition 2, firm surface, eyes closed: confirm when the subject is ready."),
            ),
            stand(
                Eyes::Open,
                Surface::Foam,
                true,
                Some("Condition 3, foam, eyes open: place the foam on the board, help the subject onto it, then confirm."),
            ),
            stand(
                Eyes::Closed,
                Surface::Foam,
                true,
                Some("Condition 4, foam, eyes closed: confirm when the subject is ready."),
            ),
        ],
        Kind::LimitsOfStability => Direction::ALL
            .into_iter()
            .map(|d| Trial {
                condition: Condition {
                    eyes: Eyes::Open,
                    surface: Surface::Firm,
                    direction: Some(d),
                },
                duration_s,
                settle_s,
                needs_confirm: false,
                confirm_prompt: None,
                prompt: format!(
                    "Stand straight and centred. At the signal, lean {} as far as you can \
                     without lifting your heels or toes, moving at the ankles, and hold.",
                    d.words()
                ),
                cue: Cue::Lean { direction: d },
            })
            .collect(),
        Kind::WeightBearing => vec![stand(Eyes::Open, Surface::Firm, false, None)],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn protocols_have_their_conditions_and_defaults() {
        let q = plan(Kind::QuietStanding, &Options::default()).unwrap();
        assert_eq!(
            q.iter().map(|t| t.condition.key()).collect::<Vec<_>>(),
            ["eo_firm", "ec_firm"]
        );
        assert!(q.iter().all(|t| t.duration_s == 30.0 && !t.needs_confirm));
        let m = plan(Kind::Mctsib, &Options::default()).unwrap();
        assert_eq!(
            m.iter().map(|t| t.condition.key()).collect::<Vec<_>>(),
            ["eo_firm", "ec_firm", "eo_foam", "ec_foam"]
        );
        assert!(m
            .iter()
            .all(|t| t.needs_confirm && t.confirm_prompt.is_some()));
        let l = plan(Kind::LimitsOfStability, &Options::default()).unwrap();
        assert_eq!(l.len(), 8);
        assert_eq!(l[2].condition.key(), "lean_right");
        let r = Direction::Right.unit();
        assert!((r[0] - 1.0).abs() < 1e-12 && r[1].abs() < 1e-12);
        let b = Direction::Backward.unit();
        assert!(b[0].abs() < 1e-12 && (b[1] + 1.0).abs() < 1e-12);
        for k in Kind::ALL {
            assert_eq!(Kind::from_name(k.name()), Some(k));
        }
    }

    #[test]
    fn bad_options_are_refused_by_name() {
        let e = plan(
            Kind::QuietStanding,
            &Options {
                trial_s: Some(0.5),
                settle_s: None,
            },
        )
        .unwrap_err();
        assert!(e.contains("options.trial_s = 0.5"), "{e}");
        let e = plan(
            Kind::LimitsOfStability,
            &Options {
                trial_s: None,
                settle_s: Some(f64::NAN),
            },
        )
        .unwrap_err();
        assert!(e.contains("options.settle_s"), "{e}");
        let e = serde_json::from_str::<Options>(r#"{"trial":3}"#).unwrap_err();
        assert!(e.to_string().contains("unknown field `trial`"), "{e}");
    }
}
