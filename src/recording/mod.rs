//! Recording format version 1: the contract in `docs/spec/recording-format.md`.
//!
//! [`RecordingReader`] streams a file (plain or `.zst`) record by record and refuses, with file
//! and line, anything the contract does not allow; [`MergedRecords`] orders its records by `t`
//! across sources; [`RecordingWriter`] writes files the reader accepts. See docs/recording.md.

mod error;
mod fast;
mod json;
mod merge;
mod reader;
mod writer;

pub use error::{ErrorKind, RecordingError};
pub use merge::{MergedRecords, DEFAULT_REORDER_WINDOW_S};
pub use reader::{ReaderStats, RecordingReader, MAX_LINE_BYTES};
pub use sesc_types::{
    AccelSample, BoardInfo, BoardSample, CameraInfo, CameraPose, CameraPoseEstimate, Header, Joint,
    Mark, Record, Sex, SkeletonFrame, Source, Subject, SubjectFaces, DEFAULT_SENSOR_SPACING_MM,
    FORMAT_NAME, FORMAT_VERSION, JOINT_COUNT,
};
pub use writer::{RecordingWriter, ZSTD_LEVEL};

/// Tolerance on `R·Rᵀ = I` and `det R = 1` for `camera.pose_in_board.rotation`.
pub const ROTATION_TOLERANCE: f64 = 1e-6;

/// Why `r` is not a proper rotation within [`ROTATION_TOLERANCE`], or `None` if it is.
pub fn rotation_defect(r: &[[f64; 3]; 3]) -> Option<String> {
    let mut worst: f64 = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| r[i][k] * r[j][k]).sum();
            let want = if i == j { 1.0 } else { 0.0 };
            worst = worst.max((dot - want).abs());
        }
    }
    if worst.is_nan() || worst > ROTATION_TOLERANCE {
        return Some(format!(
            "is not a rotation: R·Rᵀ differs from the identity by {worst:e} (tolerance {ROTATION_TOLERANCE:e})"
        ));
    }
    let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
        - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
    if det.is_nan() || (det - 1.0).abs() > ROTATION_TOLERANCE {
        return Some(format!(
            "is not a proper rotation: determinant {det} (a reflection), must be +1"
        ));
    }
    None
}

/// Index of a time-monotonic source in per-source arrays; marks are free.
pub(crate) fn monotonic_index(source: Source) -> Option<usize> {
    match source {
        Source::Board => Some(0),
        Source::Skeleton => Some(1),
        Source::Accel => Some(2),
        Source::Mark => None,
    }
}
