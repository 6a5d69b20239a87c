//! Validation as in the paper: on static postures, the estimated CoM ground projection against
//! the measured CoP (the CoP of a still subject is the CoM's ground projection).

use nalgebra::Vector3;

use crate::body::BodyPose;
use crate::posture::StaticPosture;

/// One posture's comparison.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PostureError {
    pub index: usize,
    pub t_start: f64,
    pub t_end: f64,
    pub cop_board_mm: [f64; 2],
    pub com_board_mm: [f64; 2],
    /// Estimate − measurement, board frame, mm.
    pub error_mm: [f64; 2],
}

/// The validation figures of one model on one set of postures.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ValidationReport {
    /// `sesc`, `winter`, `deleva`.
    pub model: String,
    pub postures: usize,
    /// RMS of the horizontal distance, mm.
    pub rmse_mm: f64,
    /// Anterior-posterior (board y) and medio-lateral (board x) RMS errors, mm.
    pub ap_rmse_mm: f64,
    pub ml_rmse_mm: f64,
    /// Coefficient of determination of the estimate against the CoP, per axis
    /// (1 − SS_res/SS_tot, SS_tot about the CoP's mean; None with fewer than 2 postures or no spread).
    pub r2_ap: Option<f64>,
    pub r2_ml: Option<f64>,
    pub per_posture: Vec<PostureError>,
}

fn r_squared(measured: &[f64], estimated: &[f64]) -> Option<f64> {
    let n = measured.len();
    if n < 2 {
        return None;
    }
    let mean = measured.iter().sum::<f64>() / n as f64;
    let ss_tot: f64 = measured.iter().map(|m| (m - mean).powi(2)).sum();
    let ss_res: f64 = measured
        .iter()
        .zip(estimated)
        .map(|(m, e)| (m - e).powi(2))
        .sum();
    if ss_tot > 0.0 {
        Some(1.0 - ss_res / ss_tot)
    } else {
        None
    }
}

/// Compares `estimate` (the CoM, board frame, metres) with the CoP on each posture.
pub fn validate(
    model_name: &str,
    postures: &[StaticPosture],
    estimate: impl Fn(&BodyPose) -> Vector3<f64>,
) -> ValidationReport {
    let mut per_posture = Vec::with_capacity(postures.len());
    for p in postures {
        let com = estimate(&p.mean_pose) * 1000.0;
        let com_mm = [com.x, com.y];
        per_posture.push(PostureError {
            index: p.index,
            t_start: p.t_start,
            t_end: p.t_end,
            cop_board_mm: p.mean_cop_mm,
            com_board_mm: com_mm,
            error_mm: [com_mm[0] - p.mean_cop_mm[0], com_mm[1] - p.mean_cop_mm[1]],
        });
    }
    let n = per_posture.len().max(1) as f64;
    let ms = |f: &dyn Fn(&PostureError) -> f64| (per_posture.iter().map(f).sum::<f64>() / n).sqrt();
    let rmse_mm = ms(&|e| e.error_mm[0].powi(2) + e.error_mm[1].powi(2));
    let ml_rmse_mm = ms(&|e| e.error_mm[0].powi(2));
    let ap_rmse_mm = ms(&|e| e.error_mm[1].powi(2));
    // AP is board ±y (the sign depends on `subject_faces`), ML board x: neither the RMS nor R²
    // depends on the sign, so the per-posture numbers stay in the board frame.
    let axis = |a: usize| -> (Vec<f64>, Vec<f64>) {
        per_posture
            .iter()
            .map(|e| (e.cop_board_mm[a], e.com_board_mm[a]))
            .unzip()
    };
    let (mx, ex) = axis(0);
    let (my, ey) = axis(1);
    ValidationReport {
        model: model_name.to_string(),
        postures: per_posture.len(),
        rmse_mm,
        ap_rmse_mm,
        ml_rmse_mm,
        r2_ap: r_squared(&my, &ey),
        r2_ml: r_squared(&mx, &ex),
        per_posture,
    }
}
