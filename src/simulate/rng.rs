//! Reproducible random streams: every independent random quantity has its own ChaCha stream, so
//! that switching one error source on or off never changes the draws of another.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A ChaCha8 generator for `seed`, on stream `stream`.
pub(crate) fn stream_rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// Streams of `subject_seed`.
pub(crate) mod subject {
    /// Tracker biases fixed to the subject.
    pub const TRACKER: u64 = 2;
    /// The hip-centre and depth biases (added later: their own stream keeps the others).
    pub const TRACKER_HIP_DEPTH: u64 = 3;
}

/// Streams of `seed`.
pub(crate) mod session {
    pub const POSTURES: u64 = 10;
    pub const FEET: u64 = 11;
    pub const TIMING: u64 = 12;
    pub const BOARD_TIMES: u64 = 13;
    pub const SKELETON_TIMES: u64 = 14;
    pub const ACCEL_TIMES: u64 = 15;
    pub const BOARD_NOISE: u64 = 16;
    pub const BOARD_OFFSET: u64 = 17;
    pub const ACCEL_NOISE: u64 = 18;
    pub const FRAME_NOISE: u64 = 19;
    pub const DROPOUTS: u64 = 20;
    pub const SWAY: u64 = 21;
    /// The settling bumps (added later: their own stream keeps the others).
    pub const SETTLING: u64 = 22;
}
