//! The scene around the person: gravity from the accelerometer, the floor plane (RANSAC
//! around gravity, then weighted least squares), the Balance Board lying on it, and from both
//! the camera's pose in the board frame (docs/spec/recording-format.md §7).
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

/// Depth step of one raw unit at depth `z_m` (docs/spec/kinect-v1.md §3.3: ≈ 0.00307·z² m).
pub fn depth_step_m(z_m: f64) -> f64 {
    0.00307 * z_m * z_m
}

/// Angle between two unit vectors, degrees.
pub use sesc_types::vec3::angle_degs;
pub(crate) use sesc_types::vec3::{add, cross, dot, norm, normalize, reject, scale, sub, V3};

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
