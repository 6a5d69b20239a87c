//! SESC identification: `D·R = Y` from static postures, solved with the SVD pseudo-inverse, and
//! the quality report of the paper's section 2.4 (cond(D), σρ², covariance, relative standard
//! deviations, κ, Student's t and p).
//!
//! `(DᵀD)⁻¹` is never formed: the solution and the covariance both come from the SVD
//! `D = U·Σ·Vᵀ`, as `R = V·Σ⁻¹·Uᵀ·Y` and `C = σρ²·V·Σ⁻²·Vᵀ`.

use nalgebra::{DMatrix, DVector};
use statrs::distribution::{ContinuousCDF, StudentsT};

use crate::body::{is_device_correction, ParameterInfo, SescModel};
use crate::posture::StaticPosture;

/// Limits of the identification; settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IdentificationSettings {
    /// Fewer static postures are refused (the paper needs at least 11 independent ones).
    pub min_postures: usize,
    /// A configuration matrix with a larger condition number is refused as rank-deficient.
    pub max_condition_number: f64,
    /// κ above this flags a parameter as poorly identified (10 in the paper).
    pub kappa_flag: f64,
    /// p above this flags a parameter as not significant (0.01 in the paper).
    pub p_value_flag: f64,
    /// A fit with a prior (map-robust) flags a parameter whose posterior std is above this
    /// fraction of its prior std: the data taught little beyond the population's value. κ and
    /// p are not used there (a value near 0, r1x, has a large κ and p however well it is known).
    pub prior_max_sd_ratio: f64,
    /// A fit with a prior also flags a parameter whose relative std is above this, where its
    /// value is not near 0 (|value| at least [`NEAR_ZERO_PRIOR_SDS`] prior stds: a value the
    /// population's spread could put at 0 has a meaningless relative std; the offset and trunk
    /// terms are never flagged, nor, with the trunk terms, r1: `SescModel::is_split_by_prior`).
    pub prior_max_relative_std_percent: f64,
}

impl Default for IdentificationSettings {
    fn default() -> Self {
        IdentificationSettings {
            min_postures: 11,
            max_condition_number: 100.0,
            kappa_flag: 10.0,
            p_value_flag: 0.01,
            prior_max_sd_ratio: PRIOR_MAX_SD_RATIO,
            prior_max_relative_std_percent: PRIOR_MAX_RELATIVE_STD_PERCENT,
        }
    }
}

/// The default of [`IdentificationSettings::prior_max_sd_ratio`] (docs/accuracy.md, "The
/// quality flags of a prior fit": chosen on the tuning subjects).
pub const PRIOR_MAX_SD_RATIO: f64 = 0.98;
/// A value within this many prior stds of 0 is "near 0": its relative std is not tested.
pub const NEAR_ZERO_PRIOR_SDS: f64 = 2.0;
/// The default of [`IdentificationSettings::prior_max_relative_std_percent`].
pub const PRIOR_MAX_RELATIVE_STD_PERCENT: f64 = 30.0;

/// Why an identification was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentificationError {
    #[error("too few static postures: {found} found, at least {needed} needed")]
    TooFewPostures { found: usize, needed: usize },
    #[error(
        "the postures do not excite every parameter: cond(D) = {condition_number:.3e} is above the limit {limit}; \
         lacking excitation: {}", lacking.join(", ")
    )]
    RankDeficient {
        condition_number: f64,
        limit: f64,
        /// Parameters (with their segment) that the postures leave undetermined.
        lacking: Vec<String>,
    },
    #[error(
        "the configuration matrix has {rows} rows for {columns} parameters: more rows are needed"
    )]
    TooFewRows { rows: usize, columns: usize },
    #[error("the least-squares solution failed: {0}")]
    Numerical(String),
}

/// A least-squares solution and its statistics (the paper's equations 16–22).
#[derive(Debug, Clone, PartialEq)]
pub struct LeastSquares {
    pub x: DVector<f64>,
    /// Descending.
    pub singular_values: Vec<f64>,
    pub condition_number: f64,
    /// Numerical rank with numpy's default tolerance σmax·max(r, c)·ε.
    pub rank: usize,
    pub residual: DVector<f64>,
    /// Degrees of freedom r − c.
    pub degrees_of_freedom: usize,
    /// σρ² = ‖Y − D·X‖² / (r − c).
    pub sigma_rho_sq: f64,
    pub covariance: DMatrix<f64>,
    /// √C_jj.
    pub std: Vec<f64>,
    /// 100·σ_j/|X_j| (infinite for X_j = 0).
    pub relative_std_percent: Vec<f64>,
    /// relative std / its minimum.
    pub kappa: Vec<f64>,
    /// X_j/σ_j.
    pub t: Vec<f64>,
    /// Two-sided, Student's t with r − c degrees of freedom.
    pub p: Vec<f64>,
}

/// Solves `D·X = Y` with the SVD and computes the statistics. Requires more rows than columns
/// and full rank (the caller checks the condition number against its limit first).
pub fn solve_least_squares(
    d: &DMatrix<f64>,
    y: &DVector<f64>,
) -> Result<LeastSquares, IdentificationError> {
    let (rows, cols) = d.shape();
    if rows <= cols || cols == 0 {
        return Err(IdentificationError::TooFewRows {
            rows,
            columns: cols,
        });
    }
    let svd = d.clone().svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u.as_ref(), svd.v_t.as_ref()) else {
        return Err(IdentificationError::Numerical(
            "the SVD gave no singular vectors".to_string(),
        ));
    };
    let s = &svd.singular_values;
    let s_max = s.iter().copied().fold(0.0, f64::max);
    let tol = s_max * rows.max(cols) as f64 * f64::EPSILON;
    let rank = s.iter().filter(|&&v| v > tol).count();
    let condition_number = condition_number_of(s);
    let mut singular_values: Vec<f64> = s.iter().copied().collect();
    singular_values.sort_by(|a, b| b.total_cmp(a));

    // X = V Σ⁺ Uᵀ Y, with Σ⁺ zeroing singular values under the rank tolerance.
    let uty = u.transpose() * y;
    let scaled = DVector::from_iterator(
        s.len(),
        uty.iter()
            .zip(s.iter())
            .map(|(a, &sv)| if sv > tol { a / sv } else { 0.0 }),
    );
    let x = v_t.transpose() * scaled;
    let residual = y - d * &x;
    let dof = rows - cols;
    let sigma_rho_sq = residual.norm_squared() / dof as f64;
    // C = σρ² V Σ⁻² Vᵀ
    let inv_sq = DVector::from_iterator(
        s.len(),
        s.iter().map(|&sv| {
            if sv > tol {
                1.0 / (sv * sv)
            } else {
                f64::INFINITY
            }
        }),
    );
    let v = v_t.transpose();
    let covariance = &v * DMatrix::from_diagonal(&inv_sq) * v.transpose() * sigma_rho_sq;
    let std: Vec<f64> = (0..cols)
        .map(|j| covariance[(j, j)].max(0.0).sqrt())
        .collect();
    let relative_std_percent: Vec<f64> = (0..cols)
        .map(|j| {
            if x[j] != 0.0 {
                100.0 * std[j] / x[j].abs()
            } else {
                f64::INFINITY
            }
        })
        .collect();
    let min_rel = relative_std_percent
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    let kappa: Vec<f64> = relative_std_percent.iter().map(|r| r / min_rel).collect();
    let t: Vec<f64> = (0..cols).map(|j| x[j] / std[j]).collect();
    let dist = StudentsT::new(0.0, 1.0, dof as f64).expect("dof > 0 checked above");
    let p: Vec<f64> = t
        .iter()
        .map(|tj| {
            if tj.is_finite() {
                (2.0 * dist.sf(tj.abs())).min(1.0)
            } else if tj.is_nan() {
                1.0
            } else {
                0.0
            }
        })
        .collect();
    Ok(LeastSquares {
        x,
        singular_values,
        condition_number,
        rank,
        residual,
        degrees_of_freedom: dof,
        sigma_rho_sq,
        covariance,
        std,
        relative_std_percent,
        kappa,
        t,
        p,
    })
}

/// Per-parameter line of the quality report.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ParameterReport {
    pub name: String,
    pub segment: String,
    pub value_m: f64,
    /// value / subject height, as the paper's Table 1 (None without a height).
    pub value_per_height: Option<f64>,
    pub std_m: f64,
    /// None where the value is exactly 0.
    pub relative_std_percent: Option<f64>,
    pub kappa: Option<f64>,
    pub t: Option<f64>,
    pub p: f64,
    /// κ above the limit.
    pub poorly_identified: bool,
    /// p above the limit.
    pub not_significant: bool,
    /// The prior's std of this parameter (fits with a prior only), m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior_sd_m: Option<f64>,
    /// Posterior std / prior std at the fit's posture misfit σ (fits with a prior only): 1
    /// where the postures taught nothing about the parameter, smaller the more they did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sd_ratio_to_prior: Option<f64>,
    /// A fit with a prior: the ratio above `prior_max_sd_ratio` (the value is the prior's
    /// more than the data's).
    #[serde(default)]
    pub prior_dominated: bool,
}

/// What a subject does to excite parameter `name` (`r3`, or `r3L` for the left side): the
/// postures that move its segment.
pub fn excitation_advice(name: &str) -> String {
    let side = match name.chars().last() {
        Some('L') => "left ",
        Some('R') => "right ",
        _ => "",
    };
    let your = "your ";
    let them = if side.is_empty() { "them" } else { "it" };
    match name.trim_end_matches(['L', 'R']) {
        "r1x" | "r1y" | "r1z" => "lean your trunk forward, back or sideways, or twist it".to_string(),
        "r2" => format!("move {your}{side}upper arm{s}: raise {them} forward, sideways or up", s = plural(side)),
        "r3" => format!("bend {your}{side}elbow{s} and point {your}{side}forearm{s} in new directions", s = plural(side)),
        "r6" => format!("move {your}{side}thigh{s}: squat, or lift {knee}", s = plural(side), knee = if side.is_empty() { "one knee".to_string() } else { format!("the {side}knee") }),
        "r7" => format!("move {your}{side}shank{s}: squat deeper, or stand on one leg with the {other}knee bent", s = plural(side), other = if side.is_empty() { "other " } else { side }),
        _ => "hold a new posture still".to_string(),
    }
}

fn plural(side: &str) -> &'static str {
    if side.is_empty() {
        "s"
    } else {
        ""
    }
}

/// The parameters that fail the quality limits (κ or p flagged), each said in words with what
/// to do: "forearms (r3): poorly identified (relative std 48 %, κ = 12.1, p = 0.33); hold more
/// still postures that excite it: bend your elbows …".
pub fn weak_parameters(report: &QualityReport) -> Vec<String> {
    report
        .parameters
        .iter()
        .filter(|p| p.poorly_identified || p.not_significant || p.prior_dominated)
        .map(|p| {
            if let Some(ratio) = p.sd_ratio_to_prior {
                // a fit with a prior: what the data taught, and the relative std where it counts
                let mut why = vec![format!("std {:.0} % of the prior's", 100.0 * ratio)];
                if p.poorly_identified {
                    if let Some(r) = p.relative_std_percent {
                        why.push(format!("relative std {r:.0} %"));
                    }
                }
                let verdict = match (p.prior_dominated, p.poorly_identified) {
                    (true, true) => "mostly the prior's value, and poorly identified",
                    (true, false) => "mostly the prior's value (the postures taught little)",
                    _ => "poorly identified",
                };
                return format!(
                    "{} ({}): {verdict} ({}); hold more still postures that excite it: {}",
                    p.segment,
                    p.name,
                    why.join(", "),
                    excitation_advice(&p.name)
                );
            }
            let mut why = Vec::new();
            if let Some(r) = p.relative_std_percent {
                why.push(format!("relative std {r:.0} %"));
            }
            if let Some(k) = p.kappa {
                why.push(format!("κ = {k:.1}"));
            }
            why.push(format!("p = {:.2}", p.p));
            let verdict = match (p.poorly_identified, p.not_significant) {
                (true, true) => "poorly identified and not significant",
                (true, false) => "poorly identified",
                _ => "not significant",
            };
            format!(
                "{} ({}): {verdict} ({}); hold more still postures that excite it: {}",
                p.segment,
                p.name,
                why.join(", "),
                excitation_advice(&p.name)
            )
        })
        .collect()
}

/// One posture used in the identification.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PostureUsed {
    pub index: usize,
    pub t_start: f64,
    pub t_end: f64,
    pub mean_cop_mm: [f64; 2],
    pub mean_load_kg: f64,
    /// CoP − estimated CoM projection after identification, mm.
    pub residual_mm: [f64; 2],
}

/// The full quality report of an identification.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct QualityReport {
    pub model: SescModel,
    pub postures: Vec<PostureUsed>,
    pub rows: usize,
    /// cond(D) = σmax / σmin: of the whole system without a prior (the paper's); with one, of
    /// the data rows' body columns, what the postures excite (the prior rows and the device
    /// corrections left out). Older profiles hold the augmented system's for prior fits
    /// (about 100 with the trunk terms).
    pub condition_number: f64,
    pub rank: usize,
    pub degrees_of_freedom: usize,
    /// σρ², m².
    pub sigma_rho_sq_m2: f64,
    /// √(‖Y − D·R‖² / r), mm.
    pub residual_rmse_mm: f64,
    pub parameters: Vec<ParameterReport>,
    /// How the parameters were estimated beyond the paper's plain least squares (prior, robust
    /// weights) and the validation error this fit predicts. Absent in older profiles: the
    /// paper's method.
    #[serde(default)]
    pub estimation: EstimationReport,
}

/// A Gaussian prior on the parameters (MAP / ridge): each parameter independent, with its
/// mean and standard deviation, in the model's parameter order.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ParameterPrior {
    pub mean_m: Vec<f64>,
    pub sd_m: Vec<f64>,
}

/// What the estimator adds to the paper's least squares. The default is the paper's method.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EstimationOptions {
    /// Pull the parameters towards this prior (maximum a posteriori).
    pub prior: Option<ParameterPrior>,
    /// Huber weights on the postures: a posture whose residual distance is above `k` robust
    /// per-axis standard deviations gets weight k·s/e (IRLS).
    pub huber_k: Option<f64>,
}

/// The estimator used and what it found; part of the quality report.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EstimationReport {
    /// The prior used (None: plain least squares, the paper's method).
    #[serde(default)]
    pub prior: Option<ParameterPrior>,
    /// The Huber threshold used (None: every posture weight 1).
    #[serde(default)]
    pub huber_k: Option<f64>,
    /// Each posture's final weight, in the order of `postures` (empty: all 1).
    #[serde(default)]
    pub posture_weights: Vec<f64>,
    /// The per-axis standard deviation of a posture's CoP − CoM misfit the fit estimates, m.
    #[serde(default)]
    pub posture_sd_m: Option<f64>,
    /// The rms horizontal CoM error this fit predicts on postures it has not seen,
    /// `catalogue_rmse_mm` (`leave_one_out_rmse_mm` without a catalogue), mm. Older profiles
    /// hold the larger of the two (see docs/accuracy.md).
    #[serde(default)]
    pub predicted_validation_rmse_mm: Option<f64>,
    /// Where the rmse measured on [`VALIDATION_POSTURES`] new postures lies with 90 %
    /// probability, mm: the prediction times the 5 % and 95 % points of √F(ν_v, ν), the ratio
    /// of the validation's and the calibration's mean squares, with their effective degrees
    /// of freedom; ν_v counts the parameters' error as one draw (`predicted_rmse_range`;
    /// docs/accuracy.md, "How sure the prediction is"). Absent in older profiles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub predicted_validation_rmse_range_mm: Option<[f64; 2]>,
    /// The leave-one-posture-out residuals' rms, mm (the prediction of profiles before the
    /// catalogue's; a fit without one posture, so above the prediction from few postures).
    #[serde(default)]
    pub leave_one_out_rmse_mm: Option<f64>,
    /// √(2σ² + mean over a catalogue of held postures of tr(B·Σ·Bᵀ)), mm: the error expected
    /// on postures unlike the calibration's.
    #[serde(default)]
    pub catalogue_rmse_mm: Option<f64>,
    /// The posture misfit σ the prior rows were weighted with (`(σ/sd_j)·R_j = (σ/sd_j)·mean_j`),
    /// m: with the posture weights it gives the information form of the same estimate
    /// (`calibration_plan`). Absent without a prior and in older profiles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior_row_sigma_m: Option<f64>,
    /// The parameters' covariance Σ (rows of the model's parameter order), m²: what the
    /// per-sample CoM standard deviation is propagated from (`Estimator::com_sd_mm`). Absent
    /// in older profiles, which then give no sd.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parameter_covariance_m2: Option<Vec<Vec<f64>>>,
    /// The per-frame sd of the CoM projection within a held posture, per board axis (x, y), m:
    /// the joints' frame-to-frame noise after the signal path, measured on the calibration's
    /// own ticks ([`FrameScatter`]). It adds to the per-sample sd beside the posture misfit
    /// (which is of posture means). Absent in older profiles and where no ticks were kept.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame_sd_m: Option<[f64; 2]>,
}

/// The number of validation postures [`EstimationReport::predicted_validation_rmse_range_mm`]
/// is for (the paper's validation and the evaluation's hold 40).
pub const VALIDATION_POSTURES: usize = 40;

/// The 90 % range of the rmse a validation of [`VALIDATION_POSTURES`] postures would measure,
/// given the prediction `predicted_mm`, the calibration's leave-one-out squared residual
/// distances `loo_squared_m2` (m², one per posture) and the fit's residual degrees of freedom.
///
/// Both the prediction and the measurement are means of squared misfits: with Gaussian
/// misfits, ν σ̂²/σ² ~ χ²_ν, and the measured/predicted mean square ~ F(ν_v, ν). The tracker's
/// misfits are heavier-tailed than Gaussian, which leaves fewer effective degrees of freedom:
/// a 2-D Gaussian distance has var(q)/mean(q)² = 1 for q = |e|², so each is divided by that
/// ratio as measured on the calibration's own residuals (at least 1; the same subject's
/// misfits in both sessions).
///
/// The validation's mean square also holds the parameters' error, and that is one draw
/// δR ~ N(0, Σ) for the whole validation, not one per posture: its share is δRᵀ·M·δR, M the
/// catalogue's mean BᵀB, a sum of λ_i·χ²₁ with λ_i the eigenvalues of Σ^½·M·Σ^½
/// (`parameter_eigen_m2`, m²; empty: none). The numerator's degrees of freedom are then the
/// Satterthwaite match of the misfits' share (P² − Σλ, with ν_v) and that sum: a fit whose
/// error is mostly a few parameters held by the prior gets a wider range.
pub fn predicted_rmse_range(
    predicted_mm: f64,
    loo_squared_m2: &[f64],
    residual_dof: f64,
    parameter_eigen_m2: &[f64],
) -> Option<[f64; 2]> {
    use statrs::distribution::FisherSnedecor;
    let n = loo_squared_m2.len();
    if n < 2 || !predicted_mm.is_finite() || predicted_mm <= 0.0 {
        return None;
    }
    let mean = loo_squared_m2.iter().sum::<f64>() / n as f64;
    let var = loo_squared_m2
        .iter()
        .map(|q| (q - mean).powi(2))
        .sum::<f64>()
        / (n - 1) as f64;
    if mean <= 0.0 {
        return None;
    }
    let dispersion = (var / (mean * mean)).max(1.0);
    let nu = (residual_dof / dispersion).max(1.0);
    let nu_v = (2.0 * VALIDATION_POSTURES as f64 / dispersion).max(1.0);
    // mm² throughout, so the fourth powers stay well inside f64's range
    let total = predicted_mm * predicted_mm;
    let lambda_mm2: Vec<f64> = parameter_eigen_m2
        .iter()
        .map(|l| (l * 1e6).max(0.0))
        .collect();
    let misfit = (total - lambda_mm2.iter().sum::<f64>()).max(0.0);
    let variance =
        misfit * misfit * 2.0 / nu_v + 2.0 * lambda_mm2.iter().map(|l| l * l).sum::<f64>();
    let nu_numerator = if variance > 0.0 {
        (2.0 * total * total / variance).clamp(1.0, nu_v)
    } else {
        nu_v
    };
    let f = FisherSnedecor::new(nu_numerator, nu).ok()?;
    let lo = predicted_mm * f.inverse_cdf(0.05).sqrt();
    let hi = predicted_mm * f.inverse_cdf(0.95).sqrt();
    (lo.is_finite() && hi.is_finite()).then_some([lo, hi])
}

/// σmax / σmin of these singular values (infinite when σmin is 0).
fn condition_number_of(singular_values: &DVector<f64>) -> f64 {
    let s_max = singular_values.iter().copied().fold(0.0, f64::max);
    let s_min = singular_values
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    if s_min > 0.0 {
        s_max / s_min
    } else {
        f64::INFINITY
    }
}

/// cond of the first `columns` columns of `d` (infinite with fewer rows than columns).
fn body_condition_number(d: &DMatrix<f64>, columns: usize) -> f64 {
    if columns == 0 || columns > d.ncols() || d.nrows() < columns {
        return f64::INFINITY;
    }
    condition_number_of(&d.columns(0, columns).singular_values())
}

/// M, the mean over `catalogue` of B_xyᵀ·B_xy (the regressor's ground rows): a parameter
/// error δR adds δRᵀ·M·δR to the mean square of the CoM's ground error on such postures.
/// None without a catalogue.
pub(crate) fn catalogue_ground_gram(
    model: &SescModel,
    catalogue: &[crate::body::BodyPose],
) -> Option<DMatrix<f64>> {
    if catalogue.is_empty() {
        return None;
    }
    let p = model.parameter_count();
    let mut m = DMatrix::<f64>::zeros(p, p);
    for pose in catalogue {
        let ground = model.regressor(pose).rows(0, 2).into_owned();
        m += ground.transpose() * ground;
    }
    Some(m / catalogue.len() as f64)
}

/// The eigenvalues λ_i of Σ^½·M·Σ^½ (m²), M of [`catalogue_ground_gram`]: the parameters'
/// error δR ~ N(0, Σ) adds δRᵀ·M·δR = Σ λ_i·z_i² to a validation's mean square on such
/// postures, tr(M·Σ) = Σ λ_i on average. None without a catalogue or with a Σ not finite or
/// not of the model's size.
fn catalogue_parameter_eigenvalues(
    model: &SescModel,
    catalogue: &[crate::body::BodyPose],
    covariance: &DMatrix<f64>,
) -> Option<Vec<f64>> {
    let p = model.parameter_count();
    if covariance.shape() != (p, p) || covariance.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let m = catalogue_ground_gram(model, catalogue)?;
    // Σ^½ from Σ's own eigen-decomposition (Σ is symmetric positive semi-definite; rounding
    // below zero is clipped)
    let e = covariance.clone().symmetric_eigen();
    let root = &e.eigenvectors
        * DMatrix::from_diagonal(&e.eigenvalues.map(|v| v.max(0.0).sqrt()))
        * e.eigenvectors.transpose();
    let lambda = (&root * m * &root).symmetric_eigen().eigenvalues;
    Some(lambda.iter().map(|v| v.max(0.0)).collect())
}

/// The within-posture scatter of the CoM projection, kept in regressor form so that it can be
/// evaluated at any parameters: per board axis, the sum over the ticks of each held posture of
/// (a_t − ā)(a_t − ā)ᵀ with a_t = [d1_axis, b_axis] (the hip centre and the pose's regressor
/// row), so that the CoM's within-posture variance is [1, R]·S·[1, R]ᵀ / dof. What moves
/// within a posture is the joints' per-frame noise and the body's sway; the sway's share over
/// a posture of 1–3 s is small (docs/accuracy.md, "Per-sample CoM standard deviation"), and
/// counting it errs on the side of a larger sd.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameScatter {
    scatter: [DMatrix<f64>; 2],
    /// Σ over the postures of (ticks − 1).
    degrees_of_freedom: usize,
}

impl FrameScatter {
    pub fn new(model: &SescModel) -> FrameScatter {
        let c = model.parameter_count() + 1;
        FrameScatter {
            scatter: [DMatrix::zeros(c, c), DMatrix::zeros(c, c)],
            degrees_of_freedom: 0,
        }
    }

    /// Adds one held posture's poses (at least two; fewer add nothing).
    pub fn add_posture<'a>(
        &mut self,
        model: &SescModel,
        poses: impl IntoIterator<Item = &'a crate::body::BodyPose>,
    ) {
        let c = model.parameter_count() + 1;
        let rows: Vec<[DVector<f64>; 2]> = poses
            .into_iter()
            .map(|pose| {
                let b = model.regressor(pose);
                std::array::from_fn(|axis| {
                    DVector::from_iterator(
                        c,
                        std::iter::once(pose.hip_centre_m[axis]).chain(b.row(axis).iter().copied()),
                    )
                })
            })
            .collect();
        if rows.len() < 2 {
            return;
        }
        for axis in 0..2 {
            let mean =
                rows.iter().fold(DVector::zeros(c), |acc, r| acc + &r[axis]) / rows.len() as f64;
            for r in &rows {
                let d = &r[axis] - &mean;
                self.scatter[axis] += &d * d.transpose();
            }
        }
        self.degrees_of_freedom += rows.len() - 1;
    }

    /// The per-frame sd of the CoM projection per board axis at these parameters, m; None
    /// without ticks or with parameters of another model.
    pub fn sd_m(&self, parameters_m: &[f64]) -> Option<[f64; 2]> {
        let c = self.scatter[0].nrows();
        if self.degrees_of_freedom == 0 || parameters_m.len() + 1 != c {
            return None;
        }
        let w = DVector::from_iterator(c, std::iter::once(1.0).chain(parameters_m.iter().copied()));
        let sd = std::array::from_fn(|axis| {
            ((w.transpose() * &self.scatter[axis] * &w)[(0, 0)].max(0.0)
                / self.degrees_of_freedom as f64)
                .sqrt()
        });
        sd.iter().all(|v: &f64| v.is_finite()).then_some(sd)
    }

    /// The scatter of the postures `postures` found in `ticks` (each posture's ticks from
    /// `t_start` to `t_end` that have a pose).
    pub fn from_ticks(
        model: &SescModel,
        ticks: &[crate::analysis::Tick],
        postures: &[StaticPosture],
    ) -> FrameScatter {
        let mut s = FrameScatter::new(model);
        for p in postures {
            let lo = ticks.partition_point(|t| t.t < p.t_start - 1e-9);
            let poses = ticks[lo..]
                .iter()
                .take_while(|t| t.t <= p.t_end + 1e-9)
                .filter_map(|t| t.pose.as_ref())
                .filter(|p| !p.is_inferred());
            s.add_posture(model, poses);
        }
        s
    }
}

/// The poses of the last [`RecentPoses::KEEP_S`] seconds of ticks, so that a streaming
/// detector's posture (emitted after its last tick) can be given its own ticks' poses.
#[derive(Debug, Clone, Default)]
pub struct RecentPoses {
    recent: std::collections::VecDeque<(f64, crate::body::BodyPose)>,
}

impl RecentPoses {
    /// Longer than any posture the detector closes (its holds last seconds).
    pub const KEEP_S: f64 = 60.0;

    pub fn push(&mut self, t: f64, pose: Option<&crate::body::BodyPose>) {
        // measured skeletons only, as the posture detector's (an inferred forearm is a guess)
        if let Some(p) = pose.filter(|p| !p.is_inferred()) {
            self.recent.push_back((t, *p));
        }
        while self
            .recent
            .front()
            .is_some_and(|(t0, _)| *t0 < t - Self::KEEP_S)
        {
            self.recent.pop_front();
        }
    }

    /// The poses of the ticks from the posture's `t_start` to its `t_end`.
    pub fn of(&self, posture: &StaticPosture) -> Vec<crate::body::BodyPose> {
        self.recent
            .iter()
            .filter(|(t, _)| posture.t_start - 1e-9 <= *t && *t <= posture.t_end + 1e-9)
            .map(|(_, p)| *p)
            .collect()
    }
}

impl Identification {
    /// Stores the per-frame term measured on the calibration's ticks (`frame_sd_m`).
    pub fn with_frame_noise(mut self, scatter: &FrameScatter) -> Identification {
        self.report.estimation.frame_sd_m = scatter.sd_m(&self.parameters_m);
        self
    }
}

/// The catalogue of postures a person holds (the simulator's 14 categories, three rounds, one
/// generic subject), for the predicted validation rmse; the SESC regressor depends on the
/// segments' directions only, so one subject's postures serve for all.
pub fn typical_poses() -> &'static [crate::body::BodyPose] {
    static CATALOGUE: std::sync::OnceLock<Vec<crate::body::BodyPose>> = std::sync::OnceLock::new();
    CATALOGUE.get_or_init(|| match crate::simulate::posture_catalogue(0, 0, 3) {
        Ok(v) => v.into_iter().map(|(_, p)| p).collect(),
        Err(e) => {
            tracing::warn!("no posture catalogue ({e}): the prediction is leave-one-out only");
            Vec::new()
        }
    })
}

/// How `sesc identify` and the daemon's calibration estimate the parameters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EstimationMethod {
    /// The board offset and the trunk-orientation terms identified too, a prior towards the
    /// Winter SESC of the subject's measured segments (and 0 for the corrections), Huber
    /// weights on the postures (docs/accuracy.md): the default.
    #[default]
    MapRobust,
    /// The paper's plain least squares.
    Paper,
}

/// The Huber threshold of `map-robust`, in robust per-axis standard deviations of a posture's
/// residual (chosen on the tuning subjects, docs/accuracy.md).
pub const MAP_ROBUST_HUBER_K: f64 = 2.0;

impl EstimationMethod {
    /// The model this method identifies: map-robust always adds the board offset and the
    /// trunk-orientation terms; the paper's least squares cannot hold the trunk terms (they
    /// need the prior), so it never has them.
    pub fn model(self, model: SescModel) -> SescModel {
        self.model_with(model, true)
    }

    /// [`EstimationMethod::model`] with the trunk terms only if `trunk_terms` asks for them
    /// (`sesc identify --no-trunk-terms`, `calibration.trunk_terms = false`).
    pub fn model_with(self, model: SescModel, trunk_terms: bool) -> SescModel {
        match self {
            EstimationMethod::MapRobust => {
                SescModel::new(model.kind, true).with_trunk_terms(trunk_terms)
            }
            EstimationMethod::Paper => model.with_trunk_terms(false),
        }
    }

    /// The options of this method for `model`, given the literature SESC per side (r1x r1y r1z
    /// r2L r2R r3L r3R r6L r6R r7L r7R) the prior is centred on; without it map-robust fits
    /// without a prior (and so with the paper's κ/p flags).
    pub fn options(
        self,
        model: &SescModel,
        literature_per_side_m: Option<&[f64; 11]>,
    ) -> EstimationOptions {
        match self {
            EstimationMethod::Paper => EstimationOptions::default(),
            EstimationMethod::MapRobust => EstimationOptions {
                prior: literature_per_side_m
                    .map(|l| literature_prior(l, model, &PriorSpread::default())),
                huber_k: Some(MAP_ROBUST_HUBER_K),
            },
        }
    }
}

/// A successful identification.
#[derive(Debug, Clone, PartialEq)]
pub struct Identification {
    pub parameters_m: Vec<f64>,
    pub report: QualityReport,
}

/// The configuration matrix D (2 rows per posture: x then y) and Y = CoP − d1, metres.
pub fn configuration_matrix(
    postures: &[StaticPosture],
    model: &SescModel,
) -> (DMatrix<f64>, DVector<f64>) {
    let c = model.parameter_count();
    let mut d = DMatrix::zeros(2 * postures.len(), c);
    let mut y = DVector::zeros(2 * postures.len());
    for (i, p) in postures.iter().enumerate() {
        let b = model.regressor(&p.mean_pose);
        for axis in 0..2 {
            d.set_row(2 * i + axis, &b.row(axis));
            y[2 * i + axis] = p.mean_cop_mm[axis] / 1000.0 - p.mean_pose.hip_centre_m[axis];
        }
    }
    (d, y)
}

/// The parameters a badly conditioned D leaves undetermined: the large components of the right
/// singular vectors whose singular values are below σmax / limit, weakest first.
pub fn lacking_excitation(d: &DMatrix<f64>, model: &SescModel, limit: f64) -> Vec<ParameterInfo> {
    let svd = d.clone().svd(false, true);
    let Some(v_t) = svd.v_t else {
        return Vec::new();
    };
    let s_max = svd.singular_values.iter().copied().fold(0.0, f64::max);
    let info = model.parameters();
    let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
    order.sort_by(|&a, &b| svd.singular_values[a].total_cmp(&svd.singular_values[b]));
    let mut found: Vec<ParameterInfo> = Vec::new();
    for i in order {
        if svd.singular_values[i] * limit >= s_max {
            continue;
        }
        for (j, p) in info.iter().enumerate() {
            if v_t[(i, j)].abs() >= 0.3 && !found.contains(p) {
                found.push(*p);
            }
        }
    }
    found
}

/// The spread of the population around the literature SESC: the prior's standard deviations.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PriorSpread {
    /// r1x, r1y, r1z (the trunk's CoM in the torso frame), m.
    pub r1_sd_m: f64,
    /// The limb parameters r2, r3, r6, r7: a fraction of the literature value.
    pub limb_relative_sd: f64,
    /// The board offset terms ox, oy (mean 0), m.
    pub offset_sd_m: f64,
    /// The trunk-orientation terms W (mean 0), m per unit of an entry of A1.
    #[serde(default = "default_trunk_term_sd_m")]
    pub trunk_term_sd_m: f64,
}

/// The prior sd of each trunk-orientation term (m per unit of an entry of A1): the order of a
/// tracker's posture-dependent trunk-joint offsets, a few cm over the trunk's range. Chosen
/// on the tuning subjects with all 18 of W's entries (20, 30 and 50 mm run; docs/accuracy.md,
/// "The outliers"), kept for the 12 of the model (not tuned again).
pub const TRUNK_TERM_SD_M: f64 = 0.03;

fn default_trunk_term_sd_m() -> f64 {
    TRUNK_TERM_SD_M
}

/// How much wider than the population's spread ([`PriorSpread::population`]) a prior for a
/// tracker's joints may be made ([`PriorSpread::for_tracker`]): the SESC a tracker's joints
/// identify is not the body's alone, it also absorbs the tracker's joint offsets (a hip placed
/// on the pelvis moves r1z, a bias toward the camera the offset), so it lies farther from the
/// literature SESC than bodies differ. On the tuning subjects (Kinect-like joints, LS + offset
/// from 40 postures against the literature SESC) the parameters lay 0.8–3.9 population sds from
/// the prior's mean (rms per parameter); 2 was the best of 1, 1.5, 2, 2.5 and 3 there. **Not the
/// default**: with it the calibration's gate and stop rule, chosen with the population's
/// spread, ask for more postures (docs/accuracy.md, "The prior's weight").
pub const TRACKER_PRIOR_FACTOR: f64 = 2.0;

impl PriorSpread {
    /// The population's spread (docs/accuracy.md, "Prior"): segment masses and CoM positions
    /// vary by about 10–20 % between adults, the trunk's CoM by a few cm: 20 mm on r1, 25 % on
    /// the limbs, 50 mm on the offset; 30 mm per unit on the trunk terms (not a population's
    /// spread: the tracker's, [`TRUNK_TERM_SD_M`]). The default.
    pub fn population() -> PriorSpread {
        PriorSpread {
            r1_sd_m: 0.02,
            limb_relative_sd: 0.25,
            offset_sd_m: 0.05,
            trunk_term_sd_m: TRUNK_TERM_SD_M,
        }
    }

    /// Every standard deviation times `factor`.
    pub fn scaled(&self, factor: f64) -> PriorSpread {
        PriorSpread {
            r1_sd_m: self.r1_sd_m * factor,
            limb_relative_sd: self.limb_relative_sd * factor,
            offset_sd_m: self.offset_sd_m * factor,
            trunk_term_sd_m: self.trunk_term_sd_m * factor,
        }
    }

    /// The population's spread widened by [`TRACKER_PRIOR_FACTOR`]: 40 mm on r1, 50 % on the
    /// limbs, 100 mm on the offset.
    pub fn for_tracker() -> PriorSpread {
        PriorSpread::population().scaled(TRACKER_PRIOR_FACTOR)
    }
}

impl Default for PriorSpread {
    /// The population's spread ([`PriorSpread::population`]).
    fn default() -> Self {
        PriorSpread::population()
    }
}

/// The prior of `model` centred on a literature SESC given per side (r1x r1y r1z r2L r2R r3L
/// r3R r6L r6R r7L r7R, as `profile::Estimator::literature` gives them); the reduced model
/// takes the mean of the two sides, the offset and trunk terms 0.
pub fn literature_prior(
    literature_per_side_m: &[f64; 11],
    model: &SescModel,
    spread: &PriorSpread,
) -> ParameterPrior {
    let p = literature_per_side_m;
    let mut mean_m: Vec<f64> = match model.kind {
        crate::body::ModelKind::Reduced => vec![
            p[0],
            p[1],
            p[2],
            0.5 * (p[3] + p[4]),
            0.5 * (p[5] + p[6]),
            0.5 * (p[7] + p[8]),
            0.5 * (p[9] + p[10]),
        ],
        crate::body::ModelKind::PerSide => p.to_vec(),
    };
    let mut sd_m: Vec<f64> = mean_m
        .iter()
        .enumerate()
        .map(|(j, m)| {
            if j < 3 {
                spread.r1_sd_m
            } else {
                (spread.limb_relative_sd * m.abs()).max(1e-4)
            }
        })
        .collect();
    if model.board_offset {
        mean_m.extend([0.0, 0.0]);
        sd_m.extend([spread.offset_sd_m, spread.offset_sd_m]);
    }
    if model.trunk_terms {
        mean_m.extend([0.0; crate::body::TRUNK_TERMS]);
        sd_m.extend([spread.trunk_term_sd_m; crate::body::TRUNK_TERMS]);
    }
    ParameterPrior { mean_m, sd_m }
}

/// Identifies the SESC parameters of `model` from static postures with the paper's plain
/// least squares.
pub fn identify(
    postures: &[StaticPosture],
    model: SescModel,
    settings: &IdentificationSettings,
    height_m: Option<f64>,
) -> Result<Identification, IdentificationError> {
    identify_with(
        postures,
        model,
        settings,
        height_m,
        &EstimationOptions::default(),
    )
}

/// The system actually solved: posture rows scaled by √weight, then one row per parameter of
/// the prior, `(σ/sd_j)·R_j = (σ/sd_j)·mean_j`. Plain least squares on it is the estimate (and
/// its statistics are those an independent WLS on the same rows gives).
#[derive(Debug, Clone, PartialEq)]
pub struct SolvedSystem {
    pub d: DMatrix<f64>,
    pub y: DVector<f64>,
}

/// Builds the augmented, weighted system of [`SolvedSystem`].
pub fn augmented_system(
    d: &DMatrix<f64>,
    y: &DVector<f64>,
    posture_weights: &[f64],
    prior: Option<(&ParameterPrior, f64)>,
) -> SolvedSystem {
    let (rows, cols) = d.shape();
    let extra = if prior.is_some() { cols } else { 0 };
    let mut da = DMatrix::zeros(rows + extra, cols);
    let mut ya = DVector::zeros(rows + extra);
    for i in 0..rows {
        let w = posture_weights.get(i / 2).copied().unwrap_or(1.0).sqrt();
        for j in 0..cols {
            da[(i, j)] = w * d[(i, j)];
        }
        ya[i] = w * y[i];
    }
    if let Some((p, sigma)) = prior {
        for j in 0..cols {
            let a = sigma / p.sd_m[j];
            da[(rows + j, j)] = a;
            ya[rows + j] = a * p.mean_m[j];
        }
    }
    SolvedSystem { d: da, y: ya }
}

/// The median (of an even count, the mean of the middle two; 0 for none).
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return 0.0;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// `(DᵀD)⁻¹` from the SVD (never by inverting DᵀD), for the leverages.
fn gram_inverse(d: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let svd = d.clone().svd(false, true);
    let v = svd.v_t?.transpose();
    let s = &svd.singular_values;
    if s.iter().any(|&x| x <= 0.0) {
        return None;
    }
    let inv = DVector::from_iterator(s.len(), s.iter().map(|x| 1.0 / (x * x)));
    Some(&v * DMatrix::from_diagonal(&inv) * v.transpose())
}

/// The estimate's fixed point: weights (Huber) and σ (for the prior rows) iterated until they
/// settle. Returns the solved system, its least squares, the weights and σ.
fn estimate(
    d: &DMatrix<f64>,
    y: &DVector<f64>,
    options: &EstimationOptions,
) -> Result<(SolvedSystem, LeastSquares, Vec<f64>, f64), IdentificationError> {
    let (rows, cols) = d.shape();
    let n = rows / 2;
    let mut weights = vec![1.0; n];
    // σ starts at a typical misfit; the prior rows need it before the data can give it.
    let mut sigma = 0.01;
    let iterative = options.prior.is_some() || options.huber_k.is_some();
    let max_iterations = if iterative { 50 } else { 1 };
    let mut last = None;
    for _ in 0..max_iterations {
        let used = (weights.clone(), sigma);
        let prior = options.prior.as_ref().map(|p| (p, sigma));
        let system = augmented_system(d, y, &weights, prior);
        let ls = solve_least_squares(&system.d, &system.y)?;
        let residual = y - d * &ls.x;
        // σ² = Σ w r² / (rows − effective data dof), the dof from the data rows' leverages.
        let edf = match gram_inverse(&system.d) {
            Some(g) => (0..rows)
                .map(|i| {
                    let w = weights[i / 2];
                    let row = d.row(i);
                    w * (row * &g * row.transpose())[(0, 0)]
                })
                .sum::<f64>(),
            None => cols as f64,
        };
        let rss_w: f64 = (0..rows)
            .map(|i| weights[i / 2] * residual[i].powi(2))
            .sum();
        let new_sigma = (rss_w / (rows as f64 - edf).max(1.0)).sqrt().max(1e-6);
        let mut new_weights = weights.clone();
        if let Some(k) = options.huber_k {
            let e: Vec<f64> = (0..n)
                .map(|i| residual[2 * i].hypot(residual[2 * i + 1]))
                .collect();
            // the median distance of a 2-D normal misfit is 1.1774 σ per axis
            let s = (median(e.clone()) / 1.1774).max(1e-9);
            for (w, ei) in new_weights.iter_mut().zip(&e) {
                *w = if *ei <= k * s { 1.0 } else { k * s / ei };
            }
        }
        let settled = new_weights
            .iter()
            .zip(&weights)
            .all(|(a, b)| (a - b).abs() < 1e-9)
            && (new_sigma - sigma).abs() < 1e-9 * sigma;
        last = Some((system, ls, used));
        if !iterative || settled {
            break;
        }
        weights = new_weights;
        sigma = new_sigma;
    }
    // The weights and σ the returned system was built with (not the next iteration's, should
    // the limit stop it unsettled): the statistics and the online update must match the system.
    let (system, ls, (weights, sigma)) =
        last.ok_or_else(|| IdentificationError::Numerical("no iteration".into()))?;
    Ok((system, ls, weights, sigma))
}

/// Identifies the SESC parameters of `model` from static postures, with the paper's least
/// squares extended by `options` (a prior, robust weights). With the default options this is
/// exactly [`identify`].
pub fn identify_with(
    postures: &[StaticPosture],
    model: SescModel,
    settings: &IdentificationSettings,
    height_m: Option<f64>,
    options: &EstimationOptions,
) -> Result<Identification, IdentificationError> {
    // Two rows per posture must outnumber the parameters the data alone determine: all of
    // them without a prior; with one, all but the trunk terms, which only a prior can hold
    // (on the horizontal rows they overlap r1's, docs/spec/sesc-model.md).
    let determined = if options.prior.is_some() {
        model.with_trunk_terms(false).parameter_count()
    } else {
        model.parameter_count()
    };
    let needed = settings.min_postures.max(determined / 2 + 1);
    if postures.len() < needed {
        return Err(IdentificationError::TooFewPostures {
            found: postures.len(),
            needed,
        });
    }
    if let Some(p) = &options.prior {
        let c = model.parameter_count();
        if p.mean_m.len() != c
            || p.sd_m.len() != c
            || p.sd_m.iter().any(|s| !s.is_finite() || *s <= 0.0)
        {
            return Err(IdentificationError::Numerical(format!(
                "the prior needs {c} means and {c} positive standard deviations"
            )));
        }
    }
    let (d, y) = configuration_matrix(postures, &model);
    let (system, ls, weights, sigma) = estimate(&d, &y, options)?;
    let data_residual = &y - &d * &ls.x;
    // With a prior every parameter is determined (its prior row); what the data leave
    // undetermined shows as a posterior std near the prior's (`prior_dominated`), so cond(D)
    // refuses only fits without a prior.
    let prior = options.prior.as_ref();
    if ls.condition_number.is_nan()
        || (prior.is_none() && ls.condition_number > settings.max_condition_number)
    {
        return Err(IdentificationError::RankDeficient {
            condition_number: ls.condition_number,
            limit: settings.max_condition_number,
            lacking: lacking_excitation(&d, &model, settings.max_condition_number)
                .iter()
                .map(|p| format!("{} ({})", p.name, p.segment))
                .collect(),
        });
    }
    let finite = |v: f64| if v.is_finite() { Some(v) } else { None };
    // What the data taught: the posterior std over the prior's at the fit's own posture misfit
    // σ, √((D̃ᵀD̃)⁻¹_jj)·a_j with a_j = σ/sd_j the prior row's coefficient. 1 where the postures
    // say nothing about parameter j, never above (data only add information).
    let gram = gram_inverse(&system.d);
    let rows = d.nrows();
    let information_ratio: Vec<f64> = (0..model.parameter_count())
        .map(|j| match (&gram, options.prior.is_some()) {
            (Some(g), true) => g[(j, j)].max(0.0).sqrt() * system.d[(rows + j, j)],
            _ => f64::NAN,
        })
        .collect();
    let parameters = model
        .parameters()
        .iter()
        .enumerate()
        .map(|(j, info)| ParameterReport {
            name: info.name.to_string(),
            segment: info.segment.to_string(),
            value_m: ls.x[j],
            value_per_height: height_m.map(|h| ls.x[j] / h),
            std_m: ls.std[j],
            relative_std_percent: finite(ls.relative_std_percent[j]),
            kappa: finite(ls.kappa[j]),
            t: finite(ls.t[j]),
            p: ls.p[j],
            // An offset of 0 is an answer (the board needs none), not a weak parameter: the
            // offset terms are never flagged; their std is in the report. With a prior, κ and
            // p are not the test (see `prior_flags`).
            poorly_identified: !is_device_correction(info.name)
                && !model.is_split_by_prior(info.name)
                && match prior {
                    None => ls.kappa[j].is_nan() || ls.kappa[j] > settings.kappa_flag,
                    Some(pr) => {
                        let rel = ls.relative_std_percent[j];
                        ls.x[j].abs() >= NEAR_ZERO_PRIOR_SDS * pr.sd_m[j]
                            && (rel.is_nan() || rel > settings.prior_max_relative_std_percent)
                    }
                },
            not_significant: !is_device_correction(info.name)
                && prior.is_none()
                && (ls.p[j].is_nan() || ls.p[j] > settings.p_value_flag),
            prior_sd_m: prior.map(|pr| pr.sd_m[j]),
            sd_ratio_to_prior: prior.map(|_| information_ratio[j]),
            prior_dominated: !is_device_correction(info.name)
                && prior.is_some()
                && (information_ratio[j].is_nan()
                    || information_ratio[j] > settings.prior_max_sd_ratio),
        })
        .collect();
    let used = postures
        .iter()
        .enumerate()
        .map(|(i, p)| PostureUsed {
            index: p.index,
            t_start: p.t_start,
            t_end: p.t_end,
            mean_cop_mm: p.mean_cop_mm,
            mean_load_kg: p.mean_load_kg,
            residual_mm: [
                data_residual[2 * i] * 1000.0,
                data_residual[2 * i + 1] * 1000.0,
            ],
        })
        .collect();
    // σ² of a posture's misfit from the data residuals over the data's residual degrees of
    // freedom (rows − the data rows' leverages).
    let edf = gram
        .as_ref()
        .map(|g| {
            (0..rows)
                .map(|i| {
                    let w = weights[i / 2];
                    let row = d.row(i);
                    w * (row * g * row.transpose())[(0, 0)]
                })
                .sum::<f64>()
        })
        .unwrap_or(model.parameter_count() as f64);
    let sigma_data_sq = data_residual.norm_squared() / (rows as f64 - edf).max(1.0);
    // Leave-one-posture-out: posture p's residual had it not been used, e_p = (I − H_pp)⁻¹·r_p
    // with H_pp = w_p·D_p(D̃ᵀD̃)⁻¹D_pᵀ (2 × 2; exact for the final weights and prior rows).
    // Its rms over the postures predicts the error on unseen postures (all count fully).
    let loo_squared_m2: Option<Vec<f64>> = gram.as_ref().and_then(|g| {
        (0..rows / 2)
            .map(|i| {
                let dp = d.rows(2 * i, 2);
                let h = (dp * g * dp.transpose()) * weights[i];
                let a = nalgebra::Matrix2::new(
                    1.0 - h[(0, 0)],
                    -h[(0, 1)],
                    -h[(1, 0)],
                    1.0 - h[(1, 1)],
                );
                let r = nalgebra::Vector2::new(data_residual[2 * i], data_residual[2 * i + 1]);
                Some((a.try_inverse()? * r).norm_squared())
            })
            .collect()
    });
    let loo_rmse_mm = loo_squared_m2
        .as_ref()
        .map(|q| (q.iter().sum::<f64>() / q.len() as f64).sqrt() * 1000.0);
    // The prediction: the parameters' covariance propagated over a catalogue of postures a
    // person holds (the simulator's 14 categories), mean tr(B_c·Σ·B_cᵀ), plus the posture
    // misfit 2σ² (two axes): the expected squared error of this fit on such a posture.
    // Leave-one-out is kept beside it, not as a floor: it is the error of a fit without one
    // posture, E|e_p|² ≈ σ²·tr((I − H_pp)⁻¹) against this fit's σ²·tr(I + H_pp): about 1.3
    // times too large from 12 postures (leverages near 0.5). With the leverage corrected it
    // exceeded the catalogue's in 12 of 243 tuning fits, by at most 12 % (docs/accuracy.md,
    // "The prediction from the catalogue"). Without a catalogue, leave-one-out.
    let catalogue = typical_poses();
    let parameter_eigen_m2 = catalogue_parameter_eigenvalues(&model, catalogue, &ls.covariance);
    let catalogue_rmse_mm = parameter_eigen_m2.as_ref().map(|l| {
        (l.iter().sum::<f64>() + 2.0 * sigma_data_sq)
            .max(0.0)
            .sqrt()
            * 1000.0
    });
    let predicted = catalogue_rmse_mm.or(loo_rmse_mm);
    let residual_dof = rows as f64 - edf;
    let predicted_range = match (predicted, &loo_squared_m2) {
        (Some(p), Some(q)) => predicted_rmse_range(
            p,
            q,
            residual_dof,
            parameter_eigen_m2.as_deref().unwrap_or(&[]),
        ),
        _ => None,
    };
    let estimation = EstimationReport {
        predicted_validation_rmse_range_mm: predicted_range,
        prior: options.prior.clone(),
        huber_k: options.huber_k,
        posture_weights: if options.huber_k.is_some() {
            weights.clone()
        } else {
            Vec::new()
        },
        posture_sd_m: Some(sigma_data_sq.sqrt()),
        predicted_validation_rmse_mm: predicted,
        leave_one_out_rmse_mm: loo_rmse_mm,
        catalogue_rmse_mm,
        prior_row_sigma_m: options.prior.as_ref().map(|_| sigma),
        parameter_covariance_m2: ls.covariance.iter().all(|v| v.is_finite()).then(|| {
            (0..ls.covariance.nrows())
                .map(|i| ls.covariance.row(i).iter().copied().collect())
                .collect()
        }),
        frame_sd_m: None,
    };
    let report = QualityReport {
        model,
        postures: used,
        rows: d.nrows(),
        // With a prior, the augmented system's cond is the prior rows' against the data's
        // (about 100 with the trunk terms, whatever the postures); what the postures excite
        // is the data rows' body columns, the paper's cond(D) for the body's model.
        condition_number: if prior.is_some() {
            body_condition_number(&d, model.body_parameter_count())
        } else {
            ls.condition_number
        },
        rank: ls.rank,
        degrees_of_freedom: ls.degrees_of_freedom,
        sigma_rho_sq_m2: ls.sigma_rho_sq,
        residual_rmse_mm: (data_residual.norm_squared() / d.nrows() as f64).sqrt() * 1000.0,
        parameters,
        estimation,
    };
    Ok(Identification {
        parameters_m: ls.x.iter().copied().collect(),
        report,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::{BodyPose, Limb, ModelKind};
    use nalgebra::{Matrix3, Rotation3, Vector3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Postures with the torso and legs moving; the arms optionally always hanging straight.
    fn postures(n: usize, arms_move: bool, truth: &[f64]) -> Vec<StaticPosture> {
        let model = SescModel::REDUCED;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        (0..n)
            .map(|i| {
                let a = i as f64;
                let mut angle = |amp: f64| rng.random_range(-amp..amp);
                let torso: Matrix3<f64> =
                    Rotation3::from_euler_angles(angle(0.4), angle(0.3), angle(0.5)).into_inner();
                let mut limb_directions = [Vector3::new(0.0, 0.0, -1.0); 8];
                for l in Limb::ALL {
                    let is_arm = matches!(
                        l,
                        Limb::UpperArmLeft
                            | Limb::UpperArmRight
                            | Limb::ForearmLeft
                            | Limb::ForearmRight
                    );
                    if !is_arm || arms_move {
                        limb_directions[l.index()] =
                            Vector3::new(angle(1.2), angle(1.2), -1.0).normalize();
                    }
                }
                let pose = BodyPose {
                    hip_centre_m: Vector3::new(0.01 * a.sin(), 0.02 * a.cos(), 0.9),
                    torso_frame: torso,
                    limb_directions,
                    inferred_direction_sd: [0.0; 8],
                };
                let com = model.centre_of_mass(&pose, truth);
                StaticPosture {
                    index: i,
                    t_start: a * 5.0,
                    t_end: a * 5.0 + 2.0,
                    ticks: 30,
                    mean_cop_mm: [com.x * 1000.0, com.y * 1000.0],
                    mean_load_kg: 70.0,
                    mean_pose: pose,
                }
            })
            .collect()
    }

    const TRUTH: [f64; 7] = [0.004, 0.012, 0.23, 0.011, 0.0038, 0.045, 0.015];

    #[test]
    fn exact_postures_give_the_true_parameters() {
        let p = postures(40, true, &TRUTH);
        let id = identify(
            &p,
            SescModel::REDUCED,
            &IdentificationSettings::default(),
            Some(1.75),
        )
        .unwrap();
        for (got, want) in id.parameters_m.iter().zip(TRUTH) {
            assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        }
        assert!(id.report.residual_rmse_mm < 1e-9);
        assert_eq!(id.report.rank, 7);
        assert_eq!(id.report.postures.len(), 40);
        assert!((id.report.parameters[2].value_per_height.unwrap() - 0.23 / 1.75).abs() < 1e-12);
    }

    #[test]
    fn too_few_postures_are_refused() {
        let p = postures(8, true, &TRUTH);
        let e = identify(
            &p,
            SescModel::REDUCED,
            &IdentificationSettings::default(),
            None,
        )
        .unwrap_err();
        assert_eq!(
            e,
            IdentificationError::TooFewPostures {
                found: 8,
                needed: 11
            }
        );
    }

    #[test]
    fn still_arms_are_named_as_lacking_excitation() {
        let p = postures(40, false, &TRUTH);
        let e = identify(
            &p,
            SescModel::REDUCED,
            &IdentificationSettings::default(),
            None,
        )
        .unwrap_err();
        let IdentificationError::RankDeficient { lacking, .. } = &e else {
            panic!("expected a rank-deficiency refusal, got {e}");
        };
        assert!(lacking.iter().any(|s| s.starts_with("r2 ")), "{lacking:?}");
        assert!(lacking.iter().any(|s| s.starts_with("r3 ")), "{lacking:?}");
        assert!(!lacking.iter().any(|s| s.starts_with("r6 ")), "{lacking:?}");
        assert!(e.to_string().contains("upper arms"), "{e}");
    }

    #[test]
    fn per_side_with_offset_recovers_an_asymmetric_subject() {
        let model = SescModel::new(ModelKind::PerSide, true);
        let truth = [
            0.004, 0.012, 0.23, 0.011, 0.009, 0.0038, 0.003, 0.045, 0.05, 0.015, 0.012, 0.006,
            -0.004,
        ];
        let mut p = postures(40, true, &[0.0; 7]);
        for q in p.iter_mut() {
            let com = model.centre_of_mass(&q.mean_pose, &truth);
            q.mean_cop_mm = [com.x * 1000.0, com.y * 1000.0];
        }
        let id = identify(&p, model, &IdentificationSettings::default(), None).unwrap();
        for (got, want) in id.parameters_m.iter().zip(truth) {
            assert!((got - want).abs() < 1e-10, "{got} vs {want}");
        }
        assert_eq!(id.report.parameters.len(), 13);
        assert_eq!(id.report.parameters[11].name, "ox");
    }

    #[test]
    fn default_options_are_the_papers_least_squares() {
        let mut p = postures(30, true, &TRUTH);
        for (i, q) in p.iter_mut().enumerate() {
            q.mean_cop_mm[0] += 3.0 * (i as f64 * 1.7).sin();
            q.mean_cop_mm[1] += 2.0 * (i as f64 * 0.9).cos();
        }
        let s = IdentificationSettings::default();
        let a = identify(&p, SescModel::REDUCED, &s, None).unwrap();
        let (d, y) = configuration_matrix(&p, &SescModel::REDUCED);
        let ls = solve_least_squares(&d, &y).unwrap();
        assert_eq!(a.parameters_m, ls.x.iter().copied().collect::<Vec<_>>());
        assert_eq!(a.report.parameters[3].std_m, ls.std[3]);
        assert!(a.report.estimation.prior.is_none());
        assert!(a.report.estimation.posture_weights.is_empty());
        // the predicted validation rmse is the leave-one-posture-out rms: refit without each
        let mut sum = 0.0;
        for k in 0..p.len() {
            let rest: Vec<StaticPosture> = p
                .iter()
                .enumerate()
                .filter(|(i, _)| *i != k)
                .map(|(_, q)| q.clone())
                .collect();
            let fit = identify(&rest, SescModel::REDUCED, &s, None).unwrap();
            let (dk, yk) = configuration_matrix(&p[k..=k], &SescModel::REDUCED);
            let r = yk - dk * DVector::from_vec(fit.parameters_m);
            sum += r.norm_squared();
        }
        let want = (sum / p.len() as f64).sqrt() * 1000.0;
        let got = a.report.estimation.leave_one_out_rmse_mm.unwrap();
        assert!((got - want).abs() < 1e-8 * want, "{got} vs {want}");
    }

    #[test]
    fn map_and_huber_recover_the_truth_from_exact_postures() {
        let p = postures(40, true, &TRUTH);
        let model = SescModel::new(ModelKind::Reduced, true);
        let truth: Vec<f64> = TRUTH.iter().copied().chain([0.0, 0.0]).collect();
        // a prior 30 % off every parameter: exact data must still win
        let prior = ParameterPrior {
            mean_m: truth.iter().map(|v| v * 1.3 + 0.002).collect(),
            sd_m: vec![0.01; 9],
        };
        let options = EstimationOptions {
            prior: Some(prior),
            huber_k: Some(2.0),
        };
        let id = identify_with(
            &p,
            model,
            &IdentificationSettings::default(),
            None,
            &options,
        )
        .unwrap();
        for (got, want) in id.parameters_m.iter().zip(&truth) {
            assert!((got - want).abs() < 1e-7, "{got} vs {want}");
        }
        assert_eq!(id.report.estimation.posture_weights.len(), 40);
    }

    #[test]
    fn huber_weights_play_down_a_posture_where_the_cop_is_not_the_com() {
        let mut p = postures(30, true, &TRUTH);
        for (i, q) in p.iter_mut().enumerate() {
            q.mean_cop_mm[0] += 2.0 * (i as f64 * 1.7).sin();
            q.mean_cop_mm[1] += 2.0 * (i as f64 * 0.9).cos();
        }
        p[7].mean_cop_mm[0] += 80.0; // e.g. still settling: the CoP is not the CoM
        let s = IdentificationSettings::default();
        let plain = identify(&p, SescModel::REDUCED, &s, None).unwrap();
        let options = EstimationOptions {
            prior: None,
            huber_k: Some(2.0),
        };
        let robust = identify_with(&p, SescModel::REDUCED, &s, None, &options).unwrap();
        let err = |x: &[f64]| {
            x.iter()
                .zip(TRUTH)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        assert!(
            err(&robust.parameters_m) < 0.3 * err(&plain.parameters_m),
            "robust {} plain {}",
            err(&robust.parameters_m),
            err(&plain.parameters_m)
        );
        let w = &robust.report.estimation.posture_weights;
        assert!(w[7] < 0.1, "outlier weight {}", w[7]);
        assert!(
            w.iter().enumerate().all(|(i, &v)| i == 7 || v > 0.5),
            "{w:?}"
        );
    }

    /// `postures` with a few mm of CoP misfit (the data's σ sets how much a prior row weighs).
    fn noisy_postures(n: usize, arms_move: bool) -> Vec<StaticPosture> {
        let mut p = postures(n, arms_move, &TRUTH);
        for (i, q) in p.iter_mut().enumerate() {
            q.mean_cop_mm[0] += 4.0 * (i as f64 * 1.7).sin();
            q.mean_cop_mm[1] += 4.0 * (i as f64 * 0.9).cos();
        }
        p
    }

    fn map_robust(model: &SescModel) -> EstimationOptions {
        // a literature SESC 20 % off the truth, per side
        let t = TRUTH.map(|v| 1.2 * v);
        let per_side = [
            t[0], t[1], t[2], t[3], t[3], t[4], t[4], t[5], t[5], t[6], t[6],
        ];
        EstimationMethod::MapRobust.options(model, Some(&per_side))
    }

    #[test]
    fn the_prior_fit_passes_a_good_calibration_and_names_what_a_weak_one_lacks() {
        let model = EstimationMethod::MapRobust.model(SescModel::REDUCED);
        let s = IdentificationSettings::default();
        let good = identify_with(
            &noisy_postures(40, true),
            model,
            &s,
            None,
            &map_robust(&model),
        )
        .unwrap();
        assert!(
            weak_parameters(&good.report).is_empty(),
            "{:?}",
            weak_parameters(&good.report)
        );
        let r2 = &good.report.parameters[3];
        assert!(r2.sd_ratio_to_prior.unwrap() < 0.5, "{r2:?}");
        // arms never moving: the paper's fit is refused (cond), the prior fit is identified
        // but says the arms are the prior's values
        let still = noisy_postures(40, false);
        assert!(identify(&still, model, &s, None).is_err());
        let weak = identify_with(&still, model, &s, None, &map_robust(&model)).unwrap();
        let names: Vec<&str> = weak
            .report
            .parameters
            .iter()
            .filter(|p| p.prior_dominated)
            .map(|p| p.name.as_str())
            .collect();
        assert_eq!(names, ["r2", "r3"], "{:?}", weak.report.parameters);
        let words = weak_parameters(&weak.report);
        assert_eq!(words.len(), 2, "{words:?}");
        assert!(words[0].contains("mostly the prior's value"), "{words:?}");
        assert!(words[0].contains("upper arms"), "{words:?}");
        // every ratio in (0, 1]: data only add information
        for p in &weak.report.parameters {
            let r = p.sd_ratio_to_prior.unwrap();
            assert!(r > 0.0 && r <= 1.0 + 1e-9, "{p:?}");
        }
        // the offsets are never flagged, whatever their value
        assert!(weak.report.parameters[7..]
            .iter()
            .all(|p| !p.prior_dominated && !p.poorly_identified && !p.not_significant));
    }

    #[test]
    fn the_tracker_spread_pulls_an_atypical_fit_less_at_40_and_still_pulls_at_12() {
        // The limbs' literature values 70 % above the truth (2.8 population sds: an atypical
        // subject, or a tracker's effective SESC), 40 postures of 12 mm misfits: the tracker's
        // spread (×2) leaves the estimate nearer the data's own (no prior), and says the data
        // taught more. From 12 postures of a typical subject (literature 10 % off) the wider
        // prior still pulls: every posterior std below its prior's, the limbs' at least half.
        // the prior's spread on R; the trunk terms cannot be fitted without a prior
        let model = EstimationMethod::MapRobust
            .model(SescModel::REDUCED)
            .with_trunk_terms(false);
        let s = IdentificationSettings::default();
        let wide = PriorSpread::for_tracker();
        let population = PriorSpread::population();
        assert!((wide.r1_sd_m - TRACKER_PRIOR_FACTOR * population.r1_sd_m).abs() < 1e-12);
        let per_side = |k: f64| {
            let t = TRUTH;
            [
                t[0],
                t[1],
                t[2],
                k * t[3],
                k * t[3],
                k * t[4],
                k * t[4],
                k * t[5],
                k * t[5],
                k * t[6],
                k * t[6],
            ]
        };
        let fit = |n: usize, k: f64, spread: Option<&PriorSpread>| {
            let options = EstimationOptions {
                prior: spread.map(|sp| literature_prior(&per_side(k), &model, sp)),
                huber_k: Some(MAP_ROBUST_HUBER_K),
            };
            let mut p = postures(n, true, &TRUTH);
            for (i, q) in p.iter_mut().enumerate() {
                q.mean_cop_mm[0] += 12.0 * (i as f64 * 1.7).sin();
                q.mean_cop_mm[1] += 12.0 * (i as f64 * 0.9).cos();
            }
            identify_with(&p, model, &s, None, &options).unwrap()
        };
        let data = fit(40, 1.7, None);
        let pull = |id: &Identification| {
            (3..7)
                .map(|j| ((id.parameters_m[j] - data.parameters_m[j]) / TRUTH[j]).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let narrow = fit(40, 1.7, Some(&population));
        let wider = fit(40, 1.7, Some(&wide));
        let (pn, pw) = (pull(&narrow), pull(&wider));
        assert!(pw < 0.6 * pn, "pull: wide {pw} population {pn}");
        let ratio =
            |id: &Identification, j: usize| id.report.parameters[j].sd_ratio_to_prior.unwrap();
        assert!((3..7).all(|j| ratio(&wider, j) < ratio(&narrow, j)));
        // 12 postures of a typical subject: still a prior
        let typical = fit(12, 1.1, Some(&wide));
        for p in &typical.report.parameters {
            let r = p.sd_ratio_to_prior.unwrap();
            assert!(r > 0.0 && r < 1.0, "{p:?}");
        }
        let weakest = (3..7).map(|j| ratio(&typical, j)).fold(0.0, f64::max);
        assert!(weakest > 0.5, "{weakest}");
    }

    #[test]
    fn the_frame_scatter_measures_the_com_s_jitter_within_a_posture() {
        // each posture's poses jitter about its mean: the hip centre by 3 mm (x) and 5 mm (y),
        // the trunk's up axis by a few mrad; the CoM's per-frame sd is then that of
        // hip + A1·r1 (+ the limbs), which the scatter gives at the parameters
        let model = SescModel::REDUCED;
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut normal = move || {
            // Box–Muller: a standard normal from two uniforms
            let (u1, u2): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random());
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        };
        let base = postures(10, true, &TRUTH);
        let mut scatter = FrameScatter::new(&model);
        let (mut sum, mut count) = ([0.0; 2], 0usize);
        for p in &base {
            let poses: Vec<BodyPose> = (0..30)
                .map(|_| {
                    let mut q = p.mean_pose;
                    q.hip_centre_m.x += 0.003 * normal();
                    q.hip_centre_m.y += 0.005 * normal();
                    let tilt =
                        Rotation3::from_euler_angles(0.004 * normal(), 0.004 * normal(), 0.0);
                    q.torso_frame = tilt.into_inner() * q.torso_frame;
                    q
                })
                .collect();
            let com: Vec<Vector3<f64>> = poses
                .iter()
                .map(|q| model.centre_of_mass(q, &TRUTH))
                .collect();
            let mean = com.iter().sum::<Vector3<f64>>() / com.len() as f64;
            for c in &com {
                for axis in 0..2 {
                    sum[axis] += (c[axis] - mean[axis]).powi(2);
                }
            }
            count += com.len() - 1;
            scatter.add_posture(&model, &poses);
        }
        let sd = scatter.sd_m(&TRUTH).unwrap();
        for axis in 0..2 {
            // the same pooled within-posture sd as the CoMs computed directly
            let want = (sum[axis] / count as f64).sqrt();
            assert!((sd[axis] - want).abs() < 1e-9, "{sd:?} vs {want}");
        }
        // hip 3 / 5 mm plus the trunk's 0.23 m · 4 mrad ≈ 0.9 mm in quadrature
        assert!((0.0028..0.0036).contains(&sd[0]), "{sd:?}");
        assert!((0.0046..0.0058).contains(&sd[1]), "{sd:?}");
        // parameters of another model, or no posture: no term
        assert_eq!(scatter.sd_m(&[0.0; 9]), None);
        assert_eq!(FrameScatter::new(&model).sd_m(&TRUTH), None);
        // a posture of one tick adds nothing
        let mut one = FrameScatter::new(&model);
        one.add_posture(&model, &[base[0].mean_pose]);
        assert_eq!(one.sd_m(&TRUTH), None);
    }

    #[test]
    fn the_predicted_range_holds_the_measured_rmse_about_90_percent_of_the_time() {
        // 12 calibration postures with 2-D misfits of σ per axis: the prediction is their rms
        // over the residual dof (here 24 − 0: no parameters); a validation of 40 postures
        // measures its rms. Gaussian misfits: the range holds the measurement 90 % of the time.
        // Heavy-tailed ones (a 20 % share 3 times larger): the range widens, but 12 postures
        // underrate the tails (the dispersion is estimated on them), so it holds less often.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut mean_width = Vec::new();
        for heavy in [false, true] {
            let draw = |rng: &mut ChaCha8Rng| {
                let (u1, u2): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random());
                let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
                let scale = if heavy && rng.random_bool(0.2) {
                    3.0
                } else {
                    1.0
                };
                0.005 * scale * z
            };
            let trials = 2000;
            let mut inside = 0;
            let mut widths = 0.0;
            for _ in 0..trials {
                let q: Vec<f64> = (0..12)
                    .map(|_| draw(&mut rng).powi(2) + draw(&mut rng).powi(2))
                    .collect();
                let predicted_mm = (q.iter().sum::<f64>() / 12.0).sqrt() * 1000.0;
                let [lo, hi] = predicted_rmse_range(predicted_mm, &q, 24.0, &[]).unwrap();
                assert!(
                    lo < predicted_mm && predicted_mm < hi,
                    "{lo} {predicted_mm} {hi}"
                );
                let measured_mm = ((0..VALIDATION_POSTURES)
                    .map(|_| draw(&mut rng).powi(2) + draw(&mut rng).powi(2))
                    .sum::<f64>()
                    / VALIDATION_POSTURES as f64)
                    .sqrt()
                    * 1000.0;
                inside += usize::from((lo..=hi).contains(&measured_mm));
                widths += hi / lo;
            }
            let share = inside as f64 / trials as f64;
            eprintln!(
                "heavy {heavy}: {:.1} % inside, mean hi/lo {:.2}",
                100.0 * share,
                widths / trials as f64
            );
            let want = if heavy { 0.75..=0.92 } else { 0.87..=0.93 };
            assert!(want.contains(&share), "heavy {heavy}: {share}");
            mean_width.push(widths / trials as f64);
        }
        assert!(mean_width[1] > 1.1 * mean_width[0], "{mean_width:?}");
        // nothing to go on: no range
        assert_eq!(predicted_rmse_range(5.0, &[1e-5], 1.0, &[]), None);
        assert_eq!(
            predicted_rmse_range(f64::NAN, &[1e-5, 2e-5], 1.0, &[]),
            None
        );
    }

    /// Postures of random poses whose mean CoP is the true CoM plus Gaussian misfits of
    /// `sd_m` per axis: the ideal case the prediction's statistics assume.
    #[test]
    fn a_prior_fit_reports_the_cond_of_the_body_columns() {
        // The paper's cond(D) of the body's model on the same postures, not the augmented
        // system's (the prior rows against the data, about 100 with the trunk terms).
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let postures = gaussian_postures(&mut rng, 12, 0.004);
        let settings = IdentificationSettings {
            min_postures: 12,
            ..IdentificationSettings::default()
        };
        let paper = identify(&postures, SescModel::REDUCED, &settings, None).unwrap();
        let model = SescModel::new(ModelKind::Reduced, true).with_trunk_terms(true);
        let p = model.parameter_count();
        let mut mean_m = TRUTH.to_vec();
        mean_m.resize(p, 0.0);
        let options = EstimationOptions {
            prior: Some(ParameterPrior {
                mean_m,
                sd_m: vec![0.02; p],
            }),
            huber_k: Some(2.0),
        };
        let map = identify_with(&postures, model, &settings, None, &options).unwrap();
        let (want, got) = (paper.report.condition_number, map.report.condition_number);
        assert!(want.is_finite() && want > 1.0, "{want}");
        assert!((got - want).abs() < 1e-9 * want, "{got} against {want}");
        // the augmented system's is another number
        let (d, y) = configuration_matrix(&postures, &model);
        let (_, ls, _, _) = estimate(&d, &y, &options).unwrap();
        assert!(
            (ls.condition_number - want).abs() > 0.01 * want,
            "{}",
            ls.condition_number
        );
    }

    #[test]
    fn the_range_counts_the_parameters_error_as_one_draw() {
        // The default's model (offset and trunk terms) with its prior true: each subject's
        // parameters drawn from the prior, 12 calibration postures with Gaussian misfits, a
        // validation of 40 postures of the catalogue the prediction is for. Much of the
        // validation's error is then the parameters' (the trunk terms are held by the prior),
        // one draw per subject: the report's range must still hold the measured rmse 90 % of
        // the time, and be wider than a range that counts only the misfits (`&[]`).
        let model = SescModel::new(ModelKind::Reduced, true).with_trunk_terms(true);
        let p = model.parameter_count();
        let mut mean_m = TRUTH.to_vec();
        mean_m.resize(p, 0.0);
        let sd_m: Vec<f64> = (0..p)
            .map(|j| if j < TRUTH.len() { 0.01 } else { 0.03 })
            .collect();
        let options = EstimationOptions {
            prior: Some(ParameterPrior {
                mean_m: mean_m.clone(),
                sd_m: sd_m.clone(),
            }),
            huber_k: None,
        };
        let settings = IdentificationSettings {
            min_postures: 12,
            ..IdentificationSettings::default()
        };
        let catalogue = typical_poses();
        assert!(!catalogue.is_empty());
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let trials = 400;
        let (mut inside, mut inside_misfits_only) = (0, 0);
        for _ in 0..trials {
            let truth: Vec<f64> = (0..p)
                .map(|j| mean_m[j] + sd_m[j] * gauss(&mut rng))
                .collect();
            let calibration: Vec<StaticPosture> = (0..12)
                .map(|i| {
                    let pose = random_pose(&mut rng);
                    posture_of(&mut rng, i, pose, model, &truth, 0.006)
                })
                .collect();
            let id = identify_with(&calibration, model, &settings, None, &options).unwrap();
            let e = &id.report.estimation;
            let predicted_mm = e.predicted_validation_rmse_mm.unwrap();
            let [lo, hi] = e.predicted_validation_rmse_range_mm.unwrap();
            let measured_mm = ((0..VALIDATION_POSTURES)
                .map(|i| {
                    let pose = catalogue[rng.random_range(0..catalogue.len())];
                    let v = posture_of(&mut rng, i, pose, model, &truth, 0.006);
                    let c = model.centre_of_mass(&v.mean_pose, &id.parameters_m);
                    (c.x * 1000.0 - v.mean_cop_mm[0]).powi(2)
                        + (c.y * 1000.0 - v.mean_cop_mm[1]).powi(2)
                })
                .sum::<f64>()
                / VALIDATION_POSTURES as f64)
                .sqrt();
            inside += usize::from((lo..=hi).contains(&measured_mm));
            // The same prediction with the misfits' share alone: its leave-one-out residuals
            // and residual dof (rows − the data rows' leverages) from the augmented system
            // [D; diag(σ/sd)], as `identify_with` has them.
            let (d, y) = configuration_matrix(&calibration, &model);
            let sigma = e.prior_row_sigma_m.unwrap();
            let prior = options.prior.as_ref().map(|pr| (pr, sigma));
            let augmented = augmented_system(&d, &y, &[], prior);
            let g = gram_inverse(&augmented.d).unwrap();
            let leverages = &d * &g * d.transpose();
            let q: Vec<f64> = (0..calibration.len())
                .map(|i| {
                    let h = leverages.fixed_view::<2, 2>(2 * i, 2 * i).into_owned();
                    let r = nalgebra::Vector2::from(id.report.postures[i].residual_mm) * 1e-3;
                    ((nalgebra::Matrix2::identity() - h).try_inverse().unwrap() * r).norm_squared()
                })
                .collect();
            let dof = d.nrows() as f64 - leverages.trace();
            let narrow = predicted_rmse_range(predicted_mm, &q, dof, &[]).unwrap();
            inside_misfits_only += usize::from((narrow[0]..=narrow[1]).contains(&measured_mm));
        }
        let share = inside as f64 / trials as f64;
        let share_misfits_only = inside_misfits_only as f64 / trials as f64;
        eprintln!(
            "inside the range {:.1} %, with the misfits alone {:.1} %",
            100.0 * share,
            100.0 * share_misfits_only
        );
        assert!((0.85..=0.96).contains(&share), "{share}");
        assert!(
            share_misfits_only < share - 0.05,
            "{share_misfits_only} {share}"
        );
    }

    fn gaussian_postures(rng: &mut ChaCha8Rng, n: usize, sd_m: f64) -> Vec<StaticPosture> {
        (0..n)
            .map(|i| {
                let pose = random_pose(rng);
                posture_of(rng, i, pose, SescModel::REDUCED, &TRUTH, sd_m)
            })
            .collect()
    }

    fn gauss(rng: &mut ChaCha8Rng) -> f64 {
        let (u1, u2): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// A posture held in `pose`: its CoP the model's CoM with `parameters_m` plus a Gaussian
    /// misfit of `sd_m` per axis.
    fn posture_of(
        rng: &mut ChaCha8Rng,
        i: usize,
        pose: BodyPose,
        model: SescModel,
        parameters_m: &[f64],
        sd_m: f64,
    ) -> StaticPosture {
        let com = model.centre_of_mass(&pose, parameters_m);
        let cop = [com.x + sd_m * gauss(rng), com.y + sd_m * gauss(rng)];
        StaticPosture {
            index: i,
            t_start: i as f64 * 5.0,
            t_end: i as f64 * 5.0 + 2.0,
            ticks: 30,
            mean_cop_mm: [cop[0] * 1000.0, cop[1] * 1000.0],
            mean_load_kg: 70.0,
            mean_pose: pose,
        }
    }

    fn random_pose(rng: &mut ChaCha8Rng) -> BodyPose {
        let mut angle = |amp: f64| rng.random_range(-amp..amp);
        let torso: Matrix3<f64> =
            Rotation3::from_euler_angles(angle(0.4), angle(0.3), angle(0.5)).into_inner();
        let mut limb_directions = [Vector3::new(0.0, 0.0, -1.0); 8];
        for l in Limb::ALL {
            limb_directions[l.index()] = Vector3::new(angle(1.2), angle(1.2), -1.0).normalize();
        }
        BodyPose {
            hip_centre_m: Vector3::new(angle(0.02), angle(0.02), 0.9),
            torso_frame: torso,
            limb_directions,
            inferred_direction_sd: [0.0; 8],
        }
    }

    #[test]
    fn from_12_postures_no_point_prediction_is_within_30_percent_nine_times_in_ten() {
        // The ceiling of the quality report's point prediction, in the ideal case: Gaussian
        // misfits, the true model. The measured/predicted mean square of a 40-posture
        // validation is then ~ F(2·40, ν) with ν the fit's residual dof, so the prediction can
        // be within 30 % (F in [0.7², 1.3²]) only as often as that F allows: about 87 % from
        // 12 postures (ν ≈ 17), about 99 % from 40. The predictor must reach that ceiling
        // (it wastes nothing) and cannot pass it (docs/accuracy.md, "How sure the prediction
        // is").
        use statrs::distribution::{ContinuousCDF, FisherSnedecor};
        let settings = IdentificationSettings {
            min_postures: 12,
            ..IdentificationSettings::default()
        };
        let sd_m = 0.008;
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for (n, trials) in [(12, 500), (40, 300)] {
            let options = EstimationOptions {
                prior: None,
                huber_k: None,
            };
            let (mut within, mut dof) = (0usize, 0.0);
            for _ in 0..trials {
                let calibration = gaussian_postures(&mut rng, n, sd_m);
                let id = identify_with(&calibration, SescModel::REDUCED, &settings, None, &options)
                    .unwrap();
                let predicted_mm = id.report.estimation.predicted_validation_rmse_mm.unwrap();
                dof += id.report.rows as f64 - SescModel::REDUCED.parameter_count() as f64;
                let validation = gaussian_postures(&mut rng, VALIDATION_POSTURES, sd_m);
                let ms = validation
                    .iter()
                    .map(|p| {
                        let c = SescModel::REDUCED.centre_of_mass(&p.mean_pose, &id.parameters_m);
                        (c.x * 1000.0 - p.mean_cop_mm[0]).powi(2)
                            + (c.y * 1000.0 - p.mean_cop_mm[1]).powi(2)
                    })
                    .sum::<f64>()
                    / validation.len() as f64;
                let ratio = ms.sqrt() / predicted_mm;
                within += usize::from((0.7..=1.3).contains(&ratio));
            }
            let share = within as f64 / trials as f64;
            let nu = dof / trials as f64;
            let f = FisherSnedecor::new(2.0 * VALIDATION_POSTURES as f64, nu).unwrap();
            let ceiling = f.cdf(1.69) - f.cdf(0.49);
            eprintln!(
                "{n} postures: within 30 % {:.1} %, F ceiling {:.1} % (ν {nu:.0})",
                100.0 * share,
                100.0 * ceiling
            );
            // binomial sd at 500 trials ≈ 1.6 points
            assert!(
                share <= ceiling + 0.045,
                "{n}: {share} above the ceiling {ceiling}"
            );
            assert!(
                share >= ceiling - 0.06,
                "{n}: {share} wastes the ceiling {ceiling}"
            );
            if n == 12 {
                assert!(ceiling < 0.9, "{ceiling}");
            } else {
                assert!(share > 0.95, "{share}");
            }
        }
    }

    #[test]
    fn a_prior_of_the_wrong_size_is_refused() {
        let p = postures(20, true, &TRUTH);
        let options = EstimationOptions {
            prior: Some(ParameterPrior {
                mean_m: vec![0.0; 3],
                sd_m: vec![0.01; 3],
            }),
            huber_k: None,
        };
        let e = identify_with(
            &p,
            SescModel::REDUCED,
            &IdentificationSettings::default(),
            None,
            &options,
        )
        .unwrap_err();
        assert!(e.to_string().contains("7 means"), "{e}");
    }
}
