//! The whole-run path over a recording: every channel resampled onto t_k = k/15 s by the
//! [`Assembler`], each valid run filtered forward and backward (equal to `scipy.signal.filtfilt`),
//! and a [`Tick`] per grid tick.

use std::path::Path;

use super::assembler::{Assembler, GridChannel};
use super::Tick;
use crate::recording::{
    CameraPose, Header, Mark, Record, RecordingError, RecordingReader, JOINT_COUNT,
};
use crate::signal::{filtfilt_runs, Butterworth2, SignalError, SignalSettings};

/// How many records of each kind went into the series.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct RecordCounts {
    pub board: u64,
    pub skeleton: u64,
    pub accel: u64,
    pub mark: u64,
}

/// A processed recording.
#[derive(Debug, Clone)]
pub struct ProcessedRecording {
    pub header: Header,
    pub camera_pose: CameraPose,
    pub ticks: Vec<Tick>,
    pub marks: Vec<Mark>,
    pub counts: RecordCounts,
}

/// Why a recording could not be processed.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error("{0}: no camera pose: the header has no camera.pose_in_board and the settings give no [camera.pose_in_board]")]
    NoCameraPose(String),
    #[error("{0}: the signal settings are invalid: {1}")]
    Settings(String, String),
}

impl<const N: usize> GridChannel<N> {
    /// Dense over `k0..=k1`, each component filtered run by run.
    fn filtered(&self, filter: &Butterworth2, k0: i64, k1: i64) -> Vec<Option<[f64; N]>> {
        let len = (k1 - k0 + 1) as usize;
        let mut dense: Vec<Option<[f64; N]>> = vec![None; len];
        for &(k, v) in &self.out {
            if (k0..=k1).contains(&k) {
                dense[(k - k0) as usize] = v;
            }
        }
        let mut result = dense.clone();
        for c in 0..N {
            let component: Vec<Option<f64>> = dense.iter().map(|v| v.map(|a| a[c])).collect();
            for (r, f) in result.iter_mut().zip(filtfilt_runs(filter, &component)) {
                if let (Some(a), Some(f)) = (r.as_mut(), f) {
                    a[c] = f;
                }
            }
        }
        result
    }
}

/// Processes a recording file (plain or `.zst`). `camera` is the pose used when the header
/// gives none.
pub fn process_recording(
    path: &Path,
    signal: &SignalSettings,
    camera: Option<CameraPose>,
) -> Result<ProcessedRecording, ProcessError> {
    let reader = RecordingReader::open(path)?;
    let header = reader.header().clone();
    process_records(
        &path.display().to_string(),
        header,
        reader.merged(),
        signal,
        camera,
    )
}

/// Processes records already merged by `t`. `camera` is the pose used when the header gives
/// none.
pub fn process_records(
    name: &str,
    header: Header,
    records: impl Iterator<Item = Result<Record, RecordingError>>,
    signal: &SignalSettings,
    camera: Option<CameraPose>,
) -> Result<ProcessedRecording, ProcessError> {
    let camera_pose = header
        .camera
        .pose_in_board
        .or(camera)
        .ok_or_else(|| ProcessError::NoCameraPose(name.to_string()))?;
    let settings_error = |e: SignalError| ProcessError::Settings(name.to_string(), e.to_string());
    let filter = signal.butterworth().map_err(settings_error)?;
    let mut input = Assembler::new(signal, header.board.sensor_spacing_mm, Some(camera_pose))
        .map_err(settings_error)?;
    let mut marks = Vec::new();
    let mut counts = RecordCounts::default();

    for record in records {
        match record? {
            Record::Board(b) => {
                counts.board += 1;
                input.push_board(&b);
            }
            Record::Skeleton(s) => {
                counts.skeleton += 1;
                input.push_skeleton(&s);
            }
            Record::Accel(_) => counts.accel += 1,
            Record::Mark(m) => {
                counts.mark += 1;
                marks.push(m);
            }
        }
    }

    let ticks = match input.k_range() {
        Some((k0, k1)) => filtered_ticks(&input, &filter, signal.rate_hz, k0, k1),
        None => Vec::new(),
    };
    Ok(ProcessedRecording {
        header,
        camera_pose,
        ticks,
        marks,
        counts,
    })
}

/// Every tick of `k0..=k1`, each channel filtered over the whole run.
fn filtered_ticks(
    input: &Assembler,
    filter: &Butterworth2,
    rate_hz: f64,
    k0: i64,
    k1: i64,
) -> Vec<Tick> {
    let load = input.load.filtered(filter, k0, k1);
    let cop = input.cop.filtered(filter, k0, k1);
    let joints: Vec<Vec<Option<[f64; 3]>>> = input
        .joints
        .iter()
        .map(|c| c.filtered(filter, k0, k1))
        .collect();
    (k0..=k1)
        .enumerate()
        .map(|(i, k)| {
            let jp: [Option<[f64; 3]>; JOINT_COUNT] = std::array::from_fn(|j| joints[j][i]);
            Tick::from_channels(k, rate_hz, load[i].map(|v| v[0]), cop[i], &jp)
        })
        .collect()
}
