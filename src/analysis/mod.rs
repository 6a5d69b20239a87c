//! From records to 15 Hz ticks: the one signal path, offline and live.
//!
//! Both paths share every step but the filter:
//!
//! 1. The assembler: each board sample gives the total load and (when loaded) the centre of
//!    pressure, each skeleton its joints moved into the board frame by the camera pose; every
//!    channel group (load, CoP, one per joint) is resampled onto `t_k = k / rate`.
//! 2. The zero-phase Butterworth low-pass, designed once for all channels from the
//!    [`SignalSettings`]: offline ([`process_records`]) each valid run of the whole recording
//!    is filtered forward and backward (equal to `scipy.signal.filtfilt`); live
//!    ([`LiveSignalPath`]) a sliding window refilters the newest ticks and emits them
//!    `live_lag_ticks` late.
//! 3. A [`Tick`] per grid tick: load, CoP, joints and, where every joint it needs is valid, the
//!    SESC [`BodyPose`].
//!
//! Each path takes only what it uses: the signal settings and a camera pose (not the posture
//! detector's or the identification's settings).

mod assembler;
mod live;
mod offline;

use nalgebra::Vector3;

use crate::body::{BodyPose, JointPositions};
use crate::recording::JOINT_COUNT;

#[cfg(test)]
pub(crate) use live::run_live;
pub use live::LiveSignalPath;
pub use offline::{
    process_recording, process_records, process_records_whole_run, stream_recording,
    stream_records, ProcessError, ProcessedRecording, RecordCounts, RecordingSummary, EXPIRY_LAG_S,
};

#[cfg(doc)]
use crate::signal::SignalSettings;

/// One 15 Hz tick of the processed series (board frame).
#[derive(Debug, Clone, PartialEq)]
pub struct Tick {
    pub k: i64,
    /// k / rate, seconds.
    pub t: f64,
    pub load_kg: Option<f64>,
    pub cop_mm: Option<[f64; 2]>,
    /// Filtered joint centres in the board frame, metres.
    pub joints: JointPositions,
    /// The SESC pose, where every joint it needs is valid; an absent hand's forearm is
    /// inferred and the pose says so ([`BodyPose::from_joints_inferring_hands`],
    /// [`BodyPose::is_inferred`]).
    pub pose: Option<BodyPose>,
}

impl Tick {
    /// The tick `k` from its filtered channel values; the pose where the joints allow one.
    pub(crate) fn from_channels(
        k: i64,
        rate_hz: f64,
        load_kg: Option<f64>,
        cop_mm: Option<[f64; 2]>,
        joints: &[Option<[f64; 3]>; JOINT_COUNT],
    ) -> Tick {
        let joints: JointPositions = joints.map(|j| j.map(Vector3::from));
        Tick {
            k,
            t: k as f64 / rate_hz,
            load_kg,
            cop_mm,
            pose: BodyPose::from_joints_inferring_hands(&joints).ok(),
            joints,
        }
    }
}
