//! Accelerometer axes: freenect's sensor axes → the recording format's camera frame.
//!
//! libfreenect reports the KXSD9 counts as `accelerometer_x/y/z` and converts them with
//! `freenect_get_mks_accel` (counts / 819 · 9.80665 m/s²). The recording format wants the
//! gravity vector in the camera frame (+x = y × z, +y up, +z into the scene), pointing **down**:
//! about `[0, −9.81, 0]` for a level camera.
//!
//! Default mapping: **identity** (camera = freenect x, y, z, same signs). This is the assumption
//! of docs/spec/kinect-v1.md §2.5 ("(0, −819, 0) for a level sensor; check that on hardware")
//! and matches the Microsoft SDK's documented convention for the same sensor (gravity direction,
//! level = (0, −1, 0) g, +z forward). **It is not verified on hardware**: if a level unit reads
//! +819 on y (an accelerometer measures specific force, which points up), configure
//! [`AxisMap::NEGATED`] or whatever a bench test shows. The renderer writes `.dump` counts
//! through the inverse of the same map, so synthetic recordings are always consistent.

use serde::{Deserialize, Serialize};

/// Counts per g of the Kinect's accelerometer.
pub const COUNTS_PER_G: f64 = 819.0;
/// Standard gravity used by libfreenect's conversion.
pub const GRAVITY: f64 = 9.80665;

/// A signed axis permutation: `camera[i] = sign[i] · freenect[source[i]]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AxisMap {
    pub source: [usize; 3],
    pub sign: [f64; 3],
}

impl AxisMap {
    /// camera = freenect (the documented default; see the module docs).
    pub const IDENTITY: AxisMap = AxisMap {
        source: [0, 1, 2],
        sign: [1.0, 1.0, 1.0],
    };
    /// camera = −freenect (if the sensor reports specific force, i.e. +g up when level).
    pub const NEGATED: AxisMap = AxisMap {
        source: [0, 1, 2],
        sign: [-1.0, -1.0, -1.0],
    };

    /// freenect-axis vector → camera-frame vector.
    pub fn to_camera(&self, f: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|i| self.sign[i] * f[self.source[i]])
    }

    /// camera-frame vector → freenect-axis vector (inverse of [`Self::to_camera`]).
    pub fn to_freenect(&self, c: [f64; 3]) -> [f64; 3] {
        let mut f = [0.0; 3];
        for i in 0..3 {
            f[self.source[i]] = c[i] / self.sign[i];
        }
        f
    }

    /// Whether `source` is a permutation and every sign is ±1.
    pub fn is_valid(&self) -> bool {
        let mut seen = [false; 3];
        for &s in &self.source {
            if s > 2 || seen[s] {
                return false;
            }
            seen[s] = true;
        }
        self.sign.iter().all(|s| *s == 1.0 || *s == -1.0)
    }
}

impl Default for AxisMap {
    fn default() -> Self {
        Self::IDENTITY
    }
}

/// Raw counts → m/s² in freenect's axes (the same formula as `freenect_get_mks_accel`).
pub fn counts_to_mps2(c: [i16; 3]) -> [f64; 3] {
    c.map(|v| v as f64 / COUNTS_PER_G * GRAVITY)
}

/// m/s² in freenect's axes → raw counts (rounded, saturating).
pub fn mps2_to_counts(a: [f64; 3]) -> [i16; 3] {
    a.map(|v| {
        (v / GRAVITY * COUNTS_PER_G)
            .round()
            .clamp(-32768.0, 32767.0) as i16
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_invert() {
        let m = AxisMap {
            source: [2, 0, 1],
            sign: [-1.0, 1.0, -1.0],
        };
        assert!(m.is_valid());
        let c = [0.1, -9.7, 1.3];
        let back = m.to_camera(m.to_freenect(c));
        assert_eq!(back, c);
        assert!(!AxisMap {
            source: [0, 0, 1],
            sign: [1.0; 3]
        }
        .is_valid());
    }

    #[test]
    fn counts_convert_like_libfreenect() {
        // doc §2.4: (10, −819, 20) read back as (0.120, −9.807, 0.239)
        let a = counts_to_mps2([10, -819, 20]);
        assert!((a[0] - 0.1197).abs() < 1e-3 && (a[1] + 9.80665).abs() < 1e-9);
        assert_eq!(mps2_to_counts(a), [10, -819, 20]);
    }
}
