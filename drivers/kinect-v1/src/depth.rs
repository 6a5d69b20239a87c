//! Depth model: raw 11-bit disparity ↔ millimetres, intrinsics, back-projection.
//!
//! **Model: the Magnenat tangent fit** from the OpenKinect wiki page "Imaging Information"
//! (quoted in docs/spec/kinect-v1.md §3.1):
//!
//! ```text
//! z [m] = 0.1236 · tan(raw / 2842.5 + 1.1863)
//! ```
//!
//! Chosen over the ROS/Burrus 1/z fit because the wiki reports it fits better (0.33 cm against
//! 1.7 cm) and it agrees with libfreenect's own `freenect_raw_to_mm` table to about 1 cm over
//! 0.7–3.8 m (doc §3.1 table). It is **uncalibrated** for any particular unit; the renderer uses
//! the exact inverse of the same function, so synthetic data round-trips through it.
//!
//! The tangent has a pole where `raw/2842.5 + 1.1863 = π/2`, i.e. raw ≈ 1093. Raw values at or
//! beyond [`RAW_MAX_VALID`] (and the sentinel [`RAW_NO_VALUE`] = 2047) decode to `None`.
//!
//! **Intrinsics**: Burrus's depth-camera calibration (doc §3.2): fx 594.214, fy 591.041,
//! cx 339.308, cy 242.739 px, pixel centres at integer coordinates, no distortion.
//!
//! **Frame** (docs/spec/recording-format.md): +z along the optical axis into the scene, +y up,
//! +x = y × z (right-handed). The image has v growing downwards and, for libfreenect's unmirrored
//! depth image, u growing towards the camera's right; so both image axes are flipped:
//! `x = −(u − cx)·z/fx`, `y = −(v − cy)·z/fy`. For a subject facing the sensor, +x is then the
//! subject's right, as the recording format says.

use serde::{Deserialize, Serialize};

/// Frame width of the only mode used (11-bit, MEDIUM).
pub const WIDTH: usize = 640;
/// Frame height.
pub const HEIGHT: usize = 480;
/// Pixels per frame.
pub const PIXELS: usize = WIDTH * HEIGHT;
/// Bytes per 11-bit frame (`uint16` per pixel).
pub const FRAME_BYTES: usize = PIXELS * 2;
/// libfreenect's "no value" sentinel (`FREENECT_DEPTH_RAW_NO_VALUE`).
pub const RAW_NO_VALUE: u16 = 2047;

const K_SCALE_M: f64 = 0.1236;
const K_DIV: f64 = 2842.5;
const K_OFFSET: f64 = 1.1863;

/// First raw value that does not decode (the tangent's pole is at raw ≈ 1093.0).
pub const RAW_MAX_VALID: u16 = 1093;

/// Raw disparity → depth in metres, `None` for the sentinel and for values past the pole.
pub fn raw_to_m(raw: u16) -> Option<f64> {
    if raw >= RAW_MAX_VALID {
        return None;
    }
    let z = K_SCALE_M * (raw as f64 / K_DIV + K_OFFSET).tan();
    (z > 0.0).then_some(z)
}

/// Raw disparity → depth in millimetres (`None` as for [`raw_to_m`]).
pub fn raw_to_mm(raw: u16) -> Option<f64> {
    raw_to_m(raw).map(|z| z * 1000.0)
}

/// The exact inverse of [`raw_to_m`], unquantised: `raw = 2842.5·(atan(z/0.1236) − 1.1863)`.
/// Negative for z < 0.1236·tan(1.1863) ≈ 0.309 m.
pub fn m_to_raw_f64(z_m: f64) -> f64 {
    K_DIV * ((z_m / K_SCALE_M).atan() - K_OFFSET)
}

/// Depth in metres → quantised raw value (rounded to nearest), or [`RAW_NO_VALUE`] when the
/// depth is not finite, not positive, or falls outside `0..RAW_MAX_VALID`.
pub fn m_to_raw(z_m: f64) -> u16 {
    if !(z_m.is_finite() && z_m > 0.0) {
        return RAW_NO_VALUE;
    }
    quantise_raw(m_to_raw_f64(z_m))
}

/// Depth in millimetres → quantised raw value (see [`m_to_raw`]).
pub fn mm_to_raw(z_mm: f64) -> u16 {
    m_to_raw(z_mm / 1000.0)
}

/// Rounds a fractional raw value; out-of-range → [`RAW_NO_VALUE`].
pub fn quantise_raw(raw: f64) -> u16 {
    let r = raw.round();
    if r.is_finite() && r >= 0.0 && r < RAW_MAX_VALID as f64 {
        r as u16
    } else {
        RAW_NO_VALUE
    }
}

/// A 2048-entry lookup table raw → mm (0.0 for no value), for whole-frame conversion.
pub fn mm_table() -> Vec<f32> {
    (0..2048u16)
        .map(|r| raw_to_mm(r).unwrap_or(0.0) as f32)
        .collect()
}

/// Pinhole intrinsics of the depth (IR) camera, in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// Burrus's depth-camera calibration (doc §3.2).
    pub const BURRUS_DEPTH: Intrinsics = Intrinsics {
        fx: 594.214,
        fy: 591.041,
        cx: 339.308,
        cy: 242.739,
    };

    /// Pixel (u, v) at depth z (m) → point in the camera frame (m), +y up (see module docs).
    pub fn pixel_to_point(&self, u: f64, v: f64, z_m: f64) -> [f64; 3] {
        [
            -(u - self.cx) * z_m / self.fx,
            -(v - self.cy) * z_m / self.fy,
            z_m,
        ]
    }

    /// Camera-frame point → pixel (u, v) and depth z; `None` behind the camera.
    pub fn point_to_pixel(&self, p: [f64; 3]) -> Option<(f64, f64, f64)> {
        if p[2] <= 0.0 {
            return None;
        }
        Some((
            self.cx - p[0] * self.fx / p[2],
            self.cy - p[1] * self.fy / p[2],
            p[2],
        ))
    }

    /// Direction of the ray through pixel (u, v), scaled so that its z component is 1.
    pub fn ray(&self, u: f64, v: f64) -> [f64; 3] {
        self.pixel_to_point(u, v, 1.0)
    }
}

impl Default for Intrinsics {
    fn default() -> Self {
        Self::BURRUS_DEPTH
    }
}

/// Pixel (u, v) with raw value → camera-frame point, `None` for no value.
pub fn raw_pixel_to_point(intr: &Intrinsics, u: usize, v: usize, raw: u16) -> Option<[f64; 3]> {
    raw_to_m(raw).map(|z| intr.pixel_to_point(u as f64, v as f64, z))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_docs_table() {
        // doc §3.1: tan fit 600 → 0.706, 800 → 1.195, 900 → 1.818, 950 → 2.456, 1000 → 3.779 m
        for (raw, z) in [
            (600, 0.706),
            (800, 1.195),
            (900, 1.818),
            (950, 2.456),
            (1000, 3.779),
        ] {
            let got = raw_to_m(raw).unwrap();
            assert!((got - z).abs() < 0.0015, "raw {raw}: {got} vs {z}");
        }
    }

    #[test]
    fn sentinel_and_pole() {
        assert_eq!(raw_to_m(RAW_NO_VALUE), None);
        assert_eq!(raw_to_m(RAW_MAX_VALID), None);
        assert!(raw_to_m(RAW_MAX_VALID - 1).unwrap() > 50.0);
        assert_eq!(m_to_raw(f64::NAN), RAW_NO_VALUE);
        assert_eq!(m_to_raw(-1.0), RAW_NO_VALUE);
        assert_eq!(m_to_raw(0.2), RAW_NO_VALUE); // nearer than the model's zero
        assert_eq!(m_to_raw(1e9), RAW_NO_VALUE);
        assert_eq!(mm_table()[2047], 0.0);
    }

    #[test]
    fn inverse_round_trips() {
        for raw in 0..RAW_MAX_VALID {
            let z = raw_to_m(raw).unwrap();
            assert_eq!(m_to_raw(z), raw);
            assert!((m_to_raw_f64(z) - raw as f64).abs() < 1e-6);
        }
        for mm in [500.0, 1234.5, 2500.0, 4000.0] {
            let back = raw_to_mm(mm_to_raw(mm)).unwrap();
            // one quantisation step is < 50 mm up to 4 m
            assert!((back - mm).abs() < 50.0, "{mm} → {back}");
        }
    }

    #[test]
    fn back_projection_frame() {
        let k = Intrinsics::BURRUS_DEPTH;
        // principal point → on the axis
        let p = k.pixel_to_point(k.cx, k.cy, 2.0);
        assert_eq!(p, [0.0, 0.0, 2.0]);
        // top row is up (+y), left column is +x (camera's left = facing subject's right)
        let top_left = k.pixel_to_point(0.0, 0.0, 2.0);
        assert!(top_left[1] > 0.0 && top_left[0] > 0.0);
        let (u, v, z) = k.point_to_pixel([0.3, -0.4, 2.5]).unwrap();
        let q = k.pixel_to_point(u, v, z);
        for i in 0..3 {
            assert!((q[i] - [0.3, -0.4, 2.5][i]).abs() < 1e-12);
        }
        assert!(k.point_to_pixel([0.0, 0.0, -1.0]).is_none());
    }
}
