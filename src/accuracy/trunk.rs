//! The trunk-orientation terms: an experimental estimator of the accuracy harness only
//! (docs/accuracy.md, "The outliers"), not in the profile, the daemon or `sesc identify`.
//!
//! A tracker's joints on the trunk (shoulders, hips) can be off by an amount that changes with
//! the trunk's orientation; the hips' offset moves `d1` and the shoulders' tilt `A1`, so the CoM
//! estimate is off by a smooth function of the trunk's orientation. The SESC's own trunk term
//! `A1·r1` absorbs only the part of the form r1x·x + r1y·y + r1z·z of A1's columns (three numbers);
//! to first order the error is W·vec(A1) with a general 2 × 9 matrix W. This estimator adds W's
//! 18 entries to the SESC with offset (a 2 × 9 block of columns on the horizontal rows), with a
//! Gaussian prior N(0, [`TRUNK_TERM_SD_M`]) on each, beside the default's literature prior on
//! R, Huber weights and σ re-estimated as in `identify::identify_with`. With exact joints W is 0.

use nalgebra::{DMatrix, DVector, Vector3};

use crate::body::{BodyPose, SescModel};
use crate::identify::{configuration_matrix, ParameterPrior};
use crate::posture::StaticPosture;

/// The number of trunk terms: W is 2 (CoM x, y) × 9 (A1's entries).
pub const TRUNK_TERMS: usize = 18;

/// The prior sd of each trunk term (m per unit of an entry of A1). Chosen on the tuning
/// subjects (0.02, 0.03 and 0.05 run; docs/accuracy.md, "The outliers"): the order of the
/// posture-dependent offsets of a Kinect's trunk joints, a few cm over the trunk's range.
pub const TRUNK_TERM_SD_M: f64 = 0.03;

/// The trunk columns of one posture: row `axis` (0 = board x, 1 = y) of the 2 × 18 block,
/// entry `axis·9 + 3k + c` = A1[c, k].
pub fn trunk_columns(pose: &BodyPose) -> [[f64; TRUNK_TERMS]; 2] {
    let a = pose.torso_frame;
    let mut out = [[0.0; TRUNK_TERMS]; 2];
    for (axis, row) in out.iter_mut().enumerate() {
        for k in 0..3 {
            for c in 0..3 {
                row[axis * 9 + k * 3 + c] = a[(c, k)];
            }
        }
    }
    out
}

/// A fit with trunk terms.
#[derive(Debug, Clone, PartialEq)]
pub struct TrunkFit {
    pub model: SescModel,
    /// R (the model's parameters, m).
    pub parameters_m: Vec<f64>,
    /// W's entries in [`trunk_columns`]' order (m).
    pub trunk_m: [f64; TRUNK_TERMS],
    /// The per-axis posture misfit σ the fit settled at (m).
    pub sigma_m: f64,
    /// The postures' Huber weights (1 without Huber).
    pub weights: Vec<f64>,
}

impl TrunkFit {
    /// The CoM (board frame, m): the SESC's, its horizontal part plus W·vec(A1).
    pub fn centre_of_mass(&self, pose: &BodyPose) -> Vector3<f64> {
        let mut c = self.model.centre_of_mass(pose, &self.parameters_m);
        let cols = trunk_columns(pose);
        for (axis, row) in cols.iter().enumerate() {
            c[axis] += row
                .iter()
                .zip(&self.trunk_m)
                .map(|(a, w)| a * w)
                .sum::<f64>();
        }
        c
    }
}

/// The MAP fit of `model`'s R (prior `prior`, one mean and sd per parameter of `model`) and the
/// trunk terms (prior N(0, `term_sd_m`)), Huber weights with `huber_k` (none: all 1), σ
/// re-estimated from the weighted residuals over the residual degrees of freedom until it
/// settles (at most 50 iterations). None for fewer postures than half the data's parameters, a
/// prior of the wrong length, a non-positive or non-finite sd, or a system that cannot be solved.
pub fn fit(
    postures: &[StaticPosture],
    model: SescModel,
    prior: &ParameterPrior,
    term_sd_m: f64,
    huber_k: Option<f64>,
) -> Option<TrunkFit> {
    let nb = model.parameter_count();
    let np = nb + TRUNK_TERMS;
    if prior.mean_m.len() != nb
        || prior.sd_m.len() != nb
        || postures.len() < nb / 2 + 1
        || !(term_sd_m > 0.0 && term_sd_m.is_finite())
        || prior.sd_m.iter().any(|s| !(*s > 0.0 && s.is_finite()))
    {
        return None;
    }
    let (d, y) = configuration_matrix(postures, &model);
    let n = d.nrows();
    let mut dd = DMatrix::zeros(n, np);
    dd.view_mut((0, 0), (n, nb)).copy_from(&d);
    for (i, p) in postures.iter().enumerate() {
        for (axis, row) in trunk_columns(&p.mean_pose).iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                dd[(2 * i + axis, nb + j)] = *v;
            }
        }
    }
    let mean: Vec<f64> = prior
        .mean_m
        .iter()
        .copied()
        .chain(std::iter::repeat_n(0.0, TRUNK_TERMS))
        .collect();
    let sd: Vec<f64> = prior
        .sd_m
        .iter()
        .copied()
        .chain(std::iter::repeat_n(term_sd_m, TRUNK_TERMS))
        .collect();
    let mut sigma = 0.01;
    let mut weights: Vec<f64> = vec![1.0; postures.len()];
    let mut x = DVector::zeros(np);
    for _ in 0..50 {
        let mut a = DMatrix::zeros(n + np, np);
        let mut b = DVector::zeros(n + np);
        for i in 0..n {
            let w = weights[i / 2].sqrt();
            for j in 0..np {
                a[(i, j)] = w * dd[(i, j)];
            }
            b[i] = w * y[i];
        }
        for j in 0..np {
            a[(n + j, j)] = sigma / sd[j];
            b[n + j] = sigma / sd[j] * mean[j];
        }
        let normal = a.transpose() * &a;
        let inv = normal.clone().try_inverse()?;
        x = &inv * (a.transpose() * &b);
        if !x.iter().all(|v| v.is_finite()) {
            return None;
        }
        let r = &dd * &x - &y;
        // the data rows' share of the hat matrix: their residual degrees of freedom
        let data = a.rows(0, n).into_owned();
        let h = (&data * &inv * data.transpose()).trace();
        let dof = (n as f64 - h).max(1.0);
        let wss: f64 = (0..n).map(|i| weights[i / 2] * r[i] * r[i]).sum();
        let new_sigma = (wss / dof).sqrt().max(1e-6);
        let e: Vec<f64> = (0..postures.len())
            .map(|p| (r[2 * p].powi(2) + r[2 * p + 1].powi(2)).sqrt())
            .collect();
        let new_weights: Vec<f64> = match huber_k {
            Some(k) => {
                // the median distance of a 2-D normal misfit is 1.1774 σ per axis
                let s = (crate::identify::median(e.clone()) / 1.1774).max(1e-9);
                e.iter()
                    .map(|&ei| if ei <= k * s { 1.0 } else { k * s / ei })
                    .collect()
            }
            None => vec![1.0; postures.len()],
        };
        let settled = (new_sigma - sigma).abs() < 1e-7
            && new_weights
                .iter()
                .zip(&weights)
                .all(|(a, b)| (a - b).abs() < 1e-6);
        sigma = new_sigma;
        weights = new_weights;
        if settled {
            break;
        }
    }
    let mut trunk_m = [0.0; TRUNK_TERMS];
    trunk_m.copy_from_slice(&x.as_slice()[nb..]);
    Some(TrunkFit {
        model,
        parameters_m: x.as_slice()[..nb].to_vec(),
        trunk_m,
        sigma_m: sigma,
        weights,
    })
}
