//! The software half of the Kinect skeleton source: from one 11-bit depth frame to the 15
//! canonical joints in the camera frame, with no proprietary code.
//!
//! Stages, data flowing one way (each its own module):
//! 1. [`image`]: raw disparity → millimetres (the driver's depth model).
//! 2. `scene`: gravity from the accelerometer refined by the floor plane (RANSAC), the Balance
//!    Board on the floor, and from both the camera's pose in the board frame.
//! 3. `segment`: the person: floor and board removed, the connected component standing on the
//!    board, everything else set to [`image::BACKGROUND_MM`] for the forest.
//! 4. `forest`: per-pixel body-part labels ([`parts::BodyPart`]) from the PCL forest, three
//!    trees, majority vote.
//! 5. `joints` and `fit`: robust part centres moved from the surface to the joint centres, then
//!    a kinematic skeleton with fixed bone lengths, joint limits and temporal smoothing.
//!
//! Test plumbing (`poses`: posture sets; `truth`: an oracle labeller; `heldout`: the held-out
//! evaluation; `forest::locate_shared_forest`)
//! is compiled only with the `testkit` feature, which the workspace's tests, benches and
//! examples turn on; it is not part of the crate's API.
//!
//! Frames and units: docs/spec/recording-format.md (camera frame, +y up, metres).

pub mod fit;
pub mod forest;
#[cfg(test)]
mod forest_offsets;
#[cfg(any(test, feature = "testkit"))]
pub mod heldout;
pub mod image;
pub mod joints;
pub mod parts;
#[cfg(any(test, feature = "testkit"))]
pub mod poses;
pub mod scene;
pub mod segment;
pub mod tracker;
#[cfg(any(test, feature = "testkit"))]
pub mod truth;

pub use forest::Forest;
pub use kinect_v1::Intrinsics;
pub use sesc_types::Joint;
pub use tracker::{FrameStatus, TrackedFrame, Tracker, TrackerSettings};
