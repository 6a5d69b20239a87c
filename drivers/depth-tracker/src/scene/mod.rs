//! The scene around the person: gravity from the accelerometer, the floor plane (RANSAC
//! around gravity, then weighted least squares), the Balance Board lying on it, and from both
//! the camera's pose in the board frame (shared/docs/recording-format.md, "Frames").
//!
//! One file per stage: `gravity.rs`, `floor.rs`, `board.rs`, `pose.rs` (the camera pose in the
//! board frame), `estimator.rs` (refits, averaging, refusals); `tests.rs` and
//! `test_support.rs` (renderer helpers shared with the segmentation tests).
//!
//! All points are in the camera frame (m): +z optical axis, +y up, +x = y × z.
//!
//! Signs used throughout:
//! - `up` is the unit vector opposite to gravity, in the camera frame (level camera: [0, 1, 0]).
//! - **pitch** (degrees) = asin(−up_z): positive when the camera looks **down** (its optical
//!   axis below the horizon).
//! - **roll** (degrees) = atan2(−up_x, up_y): positive when the camera's +x side (its own left,
//!   the facing subject's right) is **lower**.
//! - a plane is `normal · p = offset` with `normal` pointing up, so a point's height above the
//!   floor is `normal · p − offset` and the camera's height above the floor is `−offset`.

use kinect_v1::render::BOARD_SIZE_M;
use kinect_v1::Intrinsics;
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::image::DepthImage;

/// Height of the board's top surface above the floor (m).
pub const BOARD_TOP_M: f64 = BOARD_SIZE_M[2];
/// The board's long side (the subject's left-right), m.
pub const BOARD_LENGTH_M: f64 = BOARD_SIZE_M[0];
/// The board's short side (the subject's front-back), m.
pub const BOARD_WIDTH_M: f64 = BOARD_SIZE_M[1];

/// Depth step of one raw unit at depth `z_m` (shared/docs/kinect-v1.md §3.3: ≈ 0.00307·z² m).
pub fn depth_step_m(z_m: f64) -> f64 {
    0.00307 * z_m * z_m
}

pub(crate) type V3 = [f64; 3];

pub(crate) fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub(crate) fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub(crate) fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub(crate) fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
pub(crate) fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
pub(crate) fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
/// `None` for a (near) zero or non-finite vector.
pub(crate) fn normalize(a: V3) -> Option<V3> {
    let n = norm(a);
    (n.is_finite() && n > 1e-12).then(|| scale(a, 1.0 / n))
}
/// `a` with its component along the unit vector `n` removed.
pub(crate) fn reject(a: V3, n: V3) -> V3 {
    sub(a, scale(n, dot(a, n)))
}
/// Angle between two unit vectors, degrees.
pub fn angle_degs(a: V3, b: V3) -> f64 {
    dot(a, b).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Small deterministic PRNG (xorshift64*): RANSAC must give the same answer on the same frame.
#[derive(Debug, Clone)]
pub(crate) struct XorShift(u64);

impl XorShift {
    pub(crate) fn new(seed: u64) -> XorShift {
        XorShift(seed ^ 0x9E37_79B9_7F4A_7C15 | 1)
    }
    pub(crate) fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in `0..n` (`n` > 0).
    pub(crate) fn below(&mut self, n: usize) -> usize {
        (((self.next_u64() >> 32) * n as u64) >> 32) as usize
    }
}

mod board;
mod estimator;
mod floor;
mod gravity;
mod pose;

pub use board::*;
pub use estimator::*;
pub use floor::*;
pub use gravity::*;
pub use pose::*;

#[cfg(test)]
pub(crate) mod test_support;
#[cfg(test)]
mod tests;
