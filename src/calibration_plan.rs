//! Calibration in 90 seconds (issue 13): the map-robust fit kept live in information form as
//! postures are accepted, the next posture suggested for the information it adds, and the
//! rule that says the calibration is complete (docs/accuracy.md, "Calibration in 90 seconds").
//!
//! The fit is `identify::identify_with`'s map-robust one: the information matrix
//! `Λ = diag(1/sd²) + Σᵢ wᵢ·DᵢᵀDᵢ/σ²` and `η = μ/sd² + Σᵢ wᵢ·Dᵢᵀyᵢ/σ²` (prior mean μ and sd,
//! posture weights wᵢ and misfit σ), so that `Λ·R = η` is the same estimate as the batch
//! solve. The Huber weights and σ are the batch fit's, refreshed by a full solve at each
//! posture (n ≤ ~50: cheap); Λ is rebuilt from them. What the daemon shows is what its gate
//! tests.
//!
//! A suggestion is one of [`PROMPTS`], postures a person holds when asked in words. Each
//! prompt's expected information `E[BᵀB]` is averaged over draws of the simulator's posture of
//! that kind (the regressor B depends on the segments' directions only; the subject enters
//! through the prior, centred on and scaled by their measured segments). The prompt chosen is
//! the one, among those not just asked for, that most increases `log det Λ` (D-optimal: the
//! volume of the posterior's uncertainty shrinks the most, whatever the parameters' units).

use std::sync::OnceLock;

use nalgebra::{DMatrix, DVector};

use crate::body::{is_device_correction, BodyPose, SescModel};
use crate::identify::{
    catalogue_ground_gram, configuration_matrix, identify_with, typical_poses, weak_parameters,
    EstimationOptions, Identification, IdentificationSettings, ParameterPrior,
};
use crate::posture::StaticPosture;
use crate::simulate::{PostureRequest, Side};

/// A posture a person is asked to hold, in words, and the simulator's posture of that kind.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prompt {
    /// Short and stable, for logs and tables: `arms-forward`.
    pub key: &'static str,
    /// What the subject is told.
    pub words: &'static str,
    pub request: PostureRequest,
}

const fn prompt(
    key: &'static str,
    words: &'static str,
    category: usize,
    side: Option<Side>,
) -> Prompt {
    Prompt {
        key,
        words,
        request: PostureRequest { category, side },
    }
}

/// The postures a suggestion chooses from: the simulator's 14 categories after quiet standing,
/// the sided ones split by side.
pub const PROMPTS: [Prompt; 17] = [
    prompt("stand", "stand still, arms hanging down", 0, None),
    prompt("arms-forward", "raise both arms forward", 1, None),
    prompt("arms-sideways", "raise both arms out to the sides", 2, None),
    prompt("arms-up", "raise both arms straight up", 3, None),
    prompt(
        "elbows-bent",
        "bend both elbows, hands up in front or to the sides",
        4,
        None,
    ),
    prompt(
        "arms-different",
        "hold your two arms differently: one forward, the other another way",
        5,
        None,
    ),
    prompt(
        "one-arm-up",
        "raise one arm up and keep the other low",
        6,
        None,
    ),
    prompt(
        "lean-forward",
        "lean the trunk forward, arms down, forward or elbows bent",
        7,
        None,
    ),
    prompt(
        "lean-back",
        "lean the trunk back, arms down, forward or elbows bent",
        8,
        None,
    ),
    prompt(
        "lean-left",
        "lean the trunk to the left, right arm over your head",
        9,
        Some(Side::Left),
    ),
    prompt(
        "lean-right",
        "lean the trunk to the right, left arm over your head",
        9,
        Some(Side::Right),
    ),
    prompt(
        "twist-left",
        "twist the trunk to the left, arms out",
        10,
        Some(Side::Left),
    ),
    prompt(
        "twist-right",
        "twist the trunk to the right, arms out",
        10,
        Some(Side::Right),
    ),
    prompt(
        "squat",
        "bend the knees into a half squat, trunk and arms forward",
        11,
        None,
    ),
    prompt(
        "stand-on-left",
        "stand on your left leg, right knee raised",
        12,
        None,
    ),
    prompt(
        "stand-on-right",
        "stand on your right leg, left knee raised",
        13,
        None,
    ),
    prompt(
        "combination",
        "lean, twist a little and bend the knees slightly, arms as you like",
        14,
        None,
    ),
];

/// How the next posture is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PromptPolicy {
    /// [`CATALOGUE_ORDER`], round after round; after a full round, a body parameter the
    /// postures still have not moved (sd ratio above the stop rule's) gets the prompt that
    /// moves it most. The default: on the tuning subjects variety beat the information the
    /// model sees (docs/accuracy.md, "Calibration in 90 seconds").
    #[default]
    Catalogue,
    /// [`OnlineCalibration::best_prompt`] at every posture.
    Informative,
}

impl PromptPolicy {
    pub fn name(self) -> &'static str {
        match self {
            PromptPolicy::Catalogue => "catalogue",
            PromptPolicy::Informative => "informative",
        }
    }
}

/// The order the catalogue policy asks for the prompts after quiet standing (indices into
/// [`PROMPTS`]). Chosen by reasoning, not fitted: arms, trunk and legs alternate, so that any
/// run of three moves every body part, each side is asked for in the first round, and the
/// elbows bend (which tells the forearm from the upper arm) within the first ten.
pub const CATALOGUE_ORDER: [usize; 16] = [
    1,  // arms-forward
    7,  // lean-forward
    14, // stand-on-left
    3,  // arms-up
    12, // twist-right
    13, // squat
    2,  // arms-sideways
    8,  // lean-back
    15, // stand-on-right
    4,  // elbows-bent
    9,  // lean-left
    6,  // one-arm-up
    11, // twist-left
    5,  // arms-different
    10, // lean-right
    16, // combination
];

/// The catalogue prompt after `last` (the first one when nothing, or a prompt outside the
/// order, was asked for last).
pub fn next_in_catalogue(last: Option<usize>) -> usize {
    let at = last.and_then(|l| CATALOGUE_ORDER.iter().position(|&p| p == l));
    match at {
        Some(i) => CATALOGUE_ORDER[(i + 1) % CATALOGUE_ORDER.len()],
        None => CATALOGUE_ORDER[0],
    }
}

/// Draws of each prompt's posture averaged for its expected information.
const DRAWS_PER_PROMPT: usize = 8;
/// The generic subject and the seed the prompts' postures are drawn for (never a subject of
/// the evaluations: 0 is not a subject seed they use).
const CATALOGUE_SUBJECT: u64 = 0;
const CATALOGUE_SEED: u64 = 77;

/// Each prompt's postures (as the identification sees them), drawn once.
pub fn prompt_poses() -> &'static [Vec<BodyPose>] {
    static POSES: OnceLock<Vec<Vec<BodyPose>>> = OnceLock::new();
    POSES.get_or_init(|| {
        PROMPTS
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let asked = [p.request; DRAWS_PER_PROMPT];
                match crate::simulate::requested_poses(
                    CATALOGUE_SUBJECT,
                    CATALOGUE_SEED + i as u64,
                    &asked,
                ) {
                    // the first is the quiet standing every simulated session starts with
                    Ok(v) => v.into_iter().skip(1).map(|(_, pose)| pose).collect(),
                    Err(e) => {
                        tracing::warn!("prompt {}: no postures ({e}); never suggested", p.key);
                        Vec::new()
                    }
                }
            })
            .collect()
    })
}

/// `E[BᵀB]` of prompt `i` for `model`, over the horizontal rows (x, y) of its regressor.
fn expected_information(model: &SescModel, i: usize) -> Option<DMatrix<f64>> {
    let poses = prompt_poses().get(i)?;
    if poses.is_empty() {
        return None;
    }
    let c = model.parameter_count();
    let mut m = DMatrix::zeros(c, c);
    for pose in poses {
        let b = model.regressor(pose).rows(0, 2).into_owned();
        m += b.transpose() * b;
    }
    Some(m / poses.len() as f64)
}

/// When a calibration is complete.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StopRule {
    /// No body parameter's posterior sd above this fraction of its prior sd.
    pub max_sd_ratio: f64,
    /// The predicted validation rmse (`identify`'s: leave-one-out or the catalogue's, the
    /// larger) at most this, mm.
    pub max_predicted_rmse_mm: f64,
    /// The parameters' share of that prediction, √(mean over the catalogue of tr(B·Σ·Bᵀ)), at
    /// most this, mm: what more postures could still remove (the rest, the posture misfit σ,
    /// they cannot).
    pub max_parameter_rmse_mm: f64,
    /// Or, for a subject whose posture misfit alone is above the target: the parameters' share
    /// at most this fraction of the predicted rmse (more postures would take at most
    /// 1 − √(1 − f²) off it: 5.6 % at 0.33).
    pub max_parameter_fraction: f64,
}

impl Default for StopRule {
    /// Chosen on the tuning subjects 1–6 and 2001–2002 (docs/accuracy.md, "Calibration in 90
    /// seconds").
    fn default() -> Self {
        StopRule {
            max_sd_ratio: crate::identify::PRIOR_MAX_SD_RATIO,
            max_predicted_rmse_mm: 15.0,
            max_parameter_rmse_mm: 5.0,
            max_parameter_fraction: 0.33,
        }
    }
}

/// The next posture to hold.
#[derive(Debug, Clone, PartialEq)]
pub struct Suggestion {
    /// Index into [`PROMPTS`].
    pub prompt: usize,
    /// The increase of log det Λ the prompt is expected to bring (its information, whatever
    /// the choice was made on).
    pub log_det_gain: f64,
}

impl Suggestion {
    pub fn words(&self) -> &'static str {
        PROMPTS[self.prompt].words
    }
}

/// Why an online fit could not start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OnlineError {
    #[error("the online calibration needs a prior (map-robust with measured segment lengths)")]
    NoPrior,
    #[error("the prior has {found} means and sds for a model of {needed} parameters")]
    PriorSize { found: usize, needed: usize },
}

/// The map-robust fit, updated at each accepted posture.
#[derive(Debug, Clone)]
pub struct OnlineCalibration {
    model: SescModel,
    options: EstimationOptions,
    prior: ParameterPrior,
    settings: IdentificationSettings,
    height_m: Option<f64>,
    postures: Vec<StaticPosture>,
    weights: Vec<f64>,
    sigma_m: f64,
    information: DMatrix<f64>,
    eta: DVector<f64>,
    identification: Option<Identification>,
    last_suggested: Option<usize>,
}

/// The posture misfit assumed before the batch fit can estimate it: the estimator's own start
/// (`identify`'s σ iteration starts there too).
const START_SIGMA_M: f64 = 0.01;

impl OnlineCalibration {
    /// A calibration of `model` with `options` (which must carry the prior); `settings` are the
    /// identification's (its flags are the gate's).
    pub fn new(
        model: SescModel,
        options: EstimationOptions,
        settings: IdentificationSettings,
        height_m: Option<f64>,
    ) -> Result<OnlineCalibration, OnlineError> {
        let prior = options.prior.clone().ok_or(OnlineError::NoPrior)?;
        let c = model.parameter_count();
        if prior.mean_m.len() != c || prior.sd_m.len() != c {
            return Err(OnlineError::PriorSize {
                found: prior.mean_m.len().min(prior.sd_m.len()),
                needed: c,
            });
        }
        let mut online = OnlineCalibration {
            model,
            options,
            prior,
            settings,
            height_m,
            postures: Vec::new(),
            weights: Vec::new(),
            sigma_m: START_SIGMA_M,
            information: DMatrix::zeros(c, c),
            eta: DVector::zeros(c),
            identification: None,
            last_suggested: None,
        };
        online.rebuild();
        Ok(online)
    }

    /// Adds an accepted posture: the batch fit refreshes the weights and σ (from the fewest
    /// postures it accepts), then Λ and η are rebuilt with them.
    pub fn push(&mut self, posture: StaticPosture) {
        self.postures.push(posture);
        self.refresh();
    }

    /// Starts from postures kept from a calibration cut short.
    pub fn extend(&mut self, postures: impl IntoIterator<Item = StaticPosture>) {
        self.postures.extend(postures);
        self.refresh();
    }

    fn refresh(&mut self) {
        // the batch fit at any count it can do (with a prior: half the parameters + 1), so the
        // live numbers are the gate's as soon as there are any
        let early = IdentificationSettings {
            min_postures: 1,
            ..self.settings.clone()
        };
        self.identification = identify_with(
            &self.postures,
            self.model,
            &early,
            self.height_m,
            &self.options,
        )
        .ok();
        match &self.identification {
            Some(id) => {
                let e = &id.report.estimation;
                self.weights = if e.posture_weights.len() == self.postures.len() {
                    e.posture_weights.clone()
                } else {
                    vec![1.0; self.postures.len()]
                };
                self.sigma_m = e.prior_row_sigma_m.unwrap_or(self.sigma_m);
            }
            None => self.weights = vec![1.0; self.postures.len()],
        }
        self.rebuild();
    }

    fn rebuild(&mut self) {
        let c = self.model.parameter_count();
        let mut information = DMatrix::from_diagonal(&DVector::from_iterator(
            c,
            self.prior.sd_m.iter().map(|s| 1.0 / (s * s)),
        ));
        let mut eta = DVector::from_iterator(
            c,
            self.prior
                .mean_m
                .iter()
                .zip(&self.prior.sd_m)
                .map(|(m, s)| m / (s * s)),
        );
        let (d, y) = configuration_matrix(&self.postures, &self.model);
        let s2 = self.sigma_m * self.sigma_m;
        for (i, w) in self.weights.iter().enumerate() {
            let di = d.rows(2 * i, 2);
            let yi = y.rows(2 * i, 2);
            information += di.transpose() * di * (w / s2);
            eta += di.transpose() * yi * (w / s2);
        }
        self.information = information;
        self.eta = eta;
    }

    pub fn postures(&self) -> &[StaticPosture] {
        &self.postures
    }

    pub fn model(&self) -> SescModel {
        self.model
    }

    /// The batch fit of the postures so far (None before it can be made).
    pub fn identification(&self) -> Option<&Identification> {
        self.identification.as_ref()
    }

    /// Λ, in 1/m².
    pub fn information(&self) -> &DMatrix<f64> {
        &self.information
    }

    /// The posture misfit σ the information is scaled by, m.
    pub fn sigma_m(&self) -> f64 {
        self.sigma_m
    }

    fn covariance(&self) -> Option<DMatrix<f64>> {
        self.information.clone().cholesky().map(|ch| ch.inverse())
    }

    /// The estimate `Λ⁻¹·η`, m (the prior's mean before any posture).
    pub fn estimate_m(&self) -> Option<Vec<f64>> {
        let ch = self.information.clone().cholesky()?;
        Some(ch.solve(&self.eta).iter().copied().collect())
    }

    /// Each parameter's posterior sd, √(Λ⁻¹)_jj, m.
    pub fn posterior_sd_m(&self) -> Option<Vec<f64>> {
        let cov = self.covariance()?;
        Some(
            (0..cov.nrows())
                .map(|j| cov[(j, j)].max(0.0).sqrt())
                .collect(),
        )
    }

    /// Posterior sd / prior sd per parameter: 1 before a posture moved it.
    pub fn sd_ratio_to_prior(&self) -> Option<Vec<f64>> {
        let sd = self.posterior_sd_m()?;
        Some(
            sd.iter()
                .zip(&self.prior.sd_m)
                .map(|(a, b)| a / b)
                .collect(),
        )
    }

    pub fn prior(&self) -> &ParameterPrior {
        &self.prior
    }

    /// The parameters' share of the predicted CoM error on postures a person holds,
    /// √(mean over `identify::typical_poses` of tr(B·Λ⁻¹·Bᵀ)) over the horizontal rows, mm.
    pub fn parameter_rmse_mm(&self) -> Option<f64> {
        let gram = catalogue_ground_gram(&self.model, typical_poses())?;
        parameter_rmse_mm(&gram, &self.covariance()?)
    }

    /// The predicted validation rmse of the batch fit so far, mm.
    pub fn predicted_rmse_mm(&self) -> Option<f64> {
        self.identification
            .as_ref()
            .and_then(|id| id.report.estimation.predicted_validation_rmse_mm)
    }

    /// The 90 % range of [`Self::predicted_rmse_mm`] for a validation of 40 postures, mm.
    pub fn predicted_rmse_range_mm(&self) -> Option<[f64; 2]> {
        self.identification
            .as_ref()
            .and_then(|id| id.report.estimation.predicted_validation_rmse_range_mm)
    }

    /// The prompt expected to help the stop rule most, never the one suggested last (the
    /// subject has just held it); remembered, so the next call skips it.
    pub fn suggest(&mut self, rule: &StopRule) -> Option<Suggestion> {
        let s = self.best_prompt(rule, self.last_suggested)?;
        self.last_suggested = Some(s.prompt);
        Some(s)
    }

    /// The next prompt by `policy` after `last` (the prompt asked for last), without
    /// remembering it.
    pub fn next_prompt(
        &self,
        policy: PromptPolicy,
        rule: &StopRule,
        last: Option<usize>,
    ) -> Option<Suggestion> {
        match policy {
            PromptPolicy::Informative => self.best_prompt(rule, last),
            PromptPolicy::Catalogue => {
                // before a full round every segment not yet asked for is still at its prior
                let round_done = self.postures.len() > CATALOGUE_ORDER.len();
                let unmoved = self.sd_ratio_to_prior().is_some_and(|r| {
                    self.model
                        .parameters()
                        .iter()
                        .zip(&r)
                        .any(|(p, v)| !is_device_correction(p.name) && *v > rule.max_sd_ratio)
                });
                if round_done && unmoved {
                    return self.best_prompt(rule, last);
                }
                let prompt = next_in_catalogue(last);
                Some(Suggestion {
                    prompt,
                    log_det_gain: self.log_det_gain(prompt)?,
                })
            }
        }
    }

    /// The increase of log det Λ prompt `i` is expected to bring.
    fn log_det_gain(&self, i: usize) -> Option<f64> {
        let m = expected_information(&self.model, i)?;
        let s2 = self.sigma_m * self.sigma_m;
        Some(log_det(&(&self.information + m / s2))? - log_det(&self.information)?)
    }

    /// The best prompt except `skip`, without remembering it. While some body parameter's sd
    /// ratio is above the rule's limit: the prompt that brings the largest of those ratios
    /// lowest (the flag the gate tests); then the one that brings the parameters' share of the
    /// predicted error lowest (the average CoM variance over held postures, I-optimal). Each
    /// prompt's effect is Λ + E[BᵀB]/σ² inverted (9 × 9, 17 prompts: cheap).
    pub fn best_prompt(&self, rule: &StopRule, skip: Option<usize>) -> Option<Suggestion> {
        let base = log_det(&self.information)?;
        let s2 = self.sigma_m * self.sigma_m;
        let body: Vec<usize> = self
            .model
            .parameters()
            .iter()
            .enumerate()
            .filter(|(_, p)| !is_device_correction(p.name))
            .map(|(j, _)| j)
            .collect();
        let ratios = self.sd_ratio_to_prior()?;
        let flagged: Vec<usize> = body
            .iter()
            .copied()
            .filter(|&j| ratios[j] > rule.max_sd_ratio)
            .collect();
        // the same for every prompt: made once
        let gram = catalogue_ground_gram(&self.model, typical_poses());
        (0..PROMPTS.len())
            .filter(|&i| Some(i) != skip)
            .filter_map(|i| {
                let m = expected_information(&self.model, i)?;
                let after = &self.information + m / s2;
                let gain = log_det(&after)? - base;
                let cov = after.cholesky()?.inverse();
                let score = if flagged.is_empty() {
                    parameter_rmse_mm(gram.as_ref()?, &cov)?
                } else {
                    flagged
                        .iter()
                        .map(|&j| cov[(j, j)].max(0.0).sqrt() / self.prior.sd_m[j])
                        .fold(0.0, f64::max)
                };
                Some((
                    score,
                    Suggestion {
                        prompt: i,
                        log_det_gain: gain,
                    },
                ))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, s)| s)
    }

    /// Ok when the stop rule holds: the identification's flags clean (as `identify --strict`
    /// and the daemon's gate), every body parameter's sd ratio at most the rule's, the
    /// predicted rmse and the parameters' share of it under theirs. Else what is lacking.
    pub fn complete(&self, rule: &StopRule) -> Result<(), String> {
        let Some(id) = &self.identification else {
            return Err(format!(
                "{} postures: too few to identify yet",
                self.postures.len()
            ));
        };
        if self.postures.len() < self.settings.min_postures {
            return Err(format!(
                "{} of at least {} postures",
                self.postures.len(),
                self.settings.min_postures
            ));
        }
        let mut lacking = weak_parameters(&id.report);
        for p in &id.report.parameters {
            if let Some(r) = p.sd_ratio_to_prior {
                if !p.prior_dominated && r > rule.max_sd_ratio && !is_device_correction(&p.name) {
                    lacking.push(format!(
                        "{} ({}): std {:.0} % of the prior's, above {:.0} %",
                        p.segment,
                        p.name,
                        100.0 * r,
                        100.0 * rule.max_sd_ratio
                    ));
                }
            }
        }
        match (self.predicted_rmse_mm(), self.parameter_rmse_mm()) {
            (Some(total), Some(share))
                if (total <= rule.max_predicted_rmse_mm && share <= rule.max_parameter_rmse_mm)
                    || share <= rule.max_parameter_fraction * total => {}
            (Some(total), Some(share)) => lacking.push(format!(
                "predicted rmse {total:.1} mm, of which the parameters' uncertainty {share:.1} mm: \
                 more postures would still lower it (complete at ≤ {:.0} mm with ≤ {:.0} mm from \
                 the parameters, or ≤ {:.0} % of it)",
                rule.max_predicted_rmse_mm,
                rule.max_parameter_rmse_mm,
                100.0 * rule.max_parameter_fraction
            )),
            _ => lacking.push("no predicted rmse yet".to_string()),
        }
        if lacking.is_empty() {
            Ok(())
        } else {
            Err(lacking.join("; "))
        }
    }
}

/// √tr(M·Σ), mm: the parameters' share of the CoM error on the catalogue's postures, M of
/// [`catalogue_ground_gram`].
fn parameter_rmse_mm(gram: &DMatrix<f64>, cov: &DMatrix<f64>) -> Option<f64> {
    if gram.shape() != cov.shape() {
        return None;
    }
    // tr(M·Σ) of two symmetric matrices: the sum of their entries' products
    Some(gram.component_mul(cov).sum().max(0.0).sqrt() * 1000.0)
}

fn log_det(m: &DMatrix<f64>) -> Option<f64> {
    let ch = m.clone().cholesky()?;
    Some(2.0 * ch.l().diagonal().iter().map(|v| v.ln()).sum::<f64>())
}

#[cfg(test)]
mod tests;
