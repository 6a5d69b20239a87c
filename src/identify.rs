//! SESC identification: `D·R = Y` from static postures, solved with the SVD pseudo-inverse, and
//! the quality report of the paper's section 2.4 (cond(D), σρ², covariance, relative standard
//! deviations, κ, Student's t and p).
//!
//! `(DᵀD)⁻¹` is never formed: the solution and the covariance both come from the SVD
//! `D = U·Σ·Vᵀ`, as `R = V·Σ⁻¹·Uᵀ·Y` and `C = σρ²·V·Σ⁻²·Vᵀ`.

use nalgebra::{DMatrix, DVector};
use statrs::distribution::{ContinuousCDF, StudentsT};

use crate::body::{ParameterInfo, SescModel};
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
}

impl Default for IdentificationSettings {
    fn default() -> Self {
        IdentificationSettings {
            min_postures: 11,
            max_condition_number: 100.0,
            kappa_flag: 10.0,
            p_value_flag: 0.01,
        }
    }
}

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
    let s_min = s.iter().copied().fold(f64::INFINITY, f64::min);
    let tol = s_max * rows.max(cols) as f64 * f64::EPSILON;
    let rank = s.iter().filter(|&&v| v > tol).count();
    let condition_number = if s_min > 0.0 {
        s_max / s_min
    } else {
        f64::INFINITY
    };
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
        .filter(|p| p.poorly_identified || p.not_significant)
        .map(|p| {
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
    pub condition_number: f64,
    pub rank: usize,
    pub degrees_of_freedom: usize,
    /// σρ², m².
    pub sigma_rho_sq_m2: f64,
    /// √(‖Y − D·R‖² / r), mm.
    pub residual_rmse_mm: f64,
    pub parameters: Vec<ParameterReport>,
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

/// Identifies the SESC parameters of `model` from static postures.
pub fn identify(
    postures: &[StaticPosture],
    model: SescModel,
    settings: &IdentificationSettings,
    height_m: Option<f64>,
) -> Result<Identification, IdentificationError> {
    let needed = settings.min_postures.max(model.parameter_count() / 2 + 1);
    if postures.len() < needed {
        return Err(IdentificationError::TooFewPostures {
            found: postures.len(),
            needed,
        });
    }
    let (d, y) = configuration_matrix(postures, &model);
    let ls = solve_least_squares(&d, &y)?;
    if ls.condition_number.is_nan() || ls.condition_number > settings.max_condition_number {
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
            poorly_identified: ls.kappa[j].is_nan() || ls.kappa[j] > settings.kappa_flag,
            not_significant: ls.p[j].is_nan() || ls.p[j] > settings.p_value_flag,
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
            residual_mm: [ls.residual[2 * i] * 1000.0, ls.residual[2 * i + 1] * 1000.0],
        })
        .collect();
    let report = QualityReport {
        model,
        postures: used,
        rows: d.nrows(),
        condition_number: ls.condition_number,
        rank: ls.rank,
        degrees_of_freedom: ls.degrees_of_freedom,
        sigma_rho_sq_m2: ls.sigma_rho_sq,
        residual_rmse_mm: (ls.residual.norm_squared() / d.nrows() as f64).sqrt() * 1000.0,
        parameters,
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
}
