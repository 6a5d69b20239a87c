//! Gravity: the accelerometer's running mean and the camera's pitch and roll from it.

#[allow(unused_imports)]
use super::*;

/// Running mean of accelerometer samples (m/s², camera frame, pointing down).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GravityMean {
    sum_mps2: V3,
    count: u64,
}

impl GravityMean {
    pub fn new() -> GravityMean {
        GravityMean::default()
    }

    /// Adds a sample; refuses (returns false) non-finite ones and those whose magnitude is
    /// outside 0.5–1.5 g, which are bumps or a moving camera rather than gravity.
    pub fn push(&mut self, mps2: V3) -> bool {
        let g = norm(mps2);
        let ok = g.is_finite() && (0.5 * 9.80665..=1.5 * 9.80665).contains(&g);
        if ok {
            self.sum_mps2 = add(self.sum_mps2, mps2);
            self.count += 1;
        }
        ok
    }

    /// Samples accepted so far.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The mean gravity vector (m/s²), `None` before the first sample.
    pub fn mean_mps2(&self) -> Option<V3> {
        (self.count > 0).then(|| scale(self.sum_mps2, 1.0 / self.count as f64))
    }

    /// `up` = −gravity, normalised.
    pub fn up(&self) -> Option<V3> {
        self.mean_mps2().and_then(up_from_gravity)
    }

    pub fn reset(&mut self) {
        *self = GravityMean::default();
    }
}

/// `up` (unit) from a gravity reading pointing down; `None` for a zero vector.
pub fn up_from_gravity(gravity_mps2: V3) -> Option<V3> {
    normalize(scale(gravity_mps2, -1.0))
}

/// (pitch, roll) in degrees of the camera whose `up` vector is given (signs: module docs).
pub fn pitch_roll_degs(up: V3) -> (f64, f64) {
    let pitch = (-up[2]).clamp(-1.0, 1.0).asin().to_degrees();
    let roll = (-up[0]).atan2(up[1]).to_degrees();
    (pitch, roll)
}

/// The inverse of [`pitch_roll_degs`]: `up` of a camera pitched and rolled by these angles.
pub fn up_from_pitch_roll_degs(pitch_degs: f64, roll_degs: f64) -> V3 {
    let (sp, cp) = pitch_degs.to_radians().sin_cos();
    let (sr, cr) = roll_degs.to_radians().sin_cos();
    [-cp * sr, cp * cr, -sp]
}
