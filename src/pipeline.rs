//! The offline signal path over a whole recording: CoP and load at the board's rate, every
//! channel resampled onto t_k = k/15 s, each valid run filtered forward and backward (equal to
//! `scipy.signal.filtfilt`), joints moved to the board frame, and a [`BodyPose`] per tick.
//!
//! The live daemon runs the same resamplers with the sliding filter of `signal::live` instead of
//! the whole-run filter.

use std::path::Path;

use nalgebra::Vector3;

use crate::body::{BodyPose, JointPositions};
use crate::recording::{
    CameraPose, Header, Joint, Mark, Record, RecordingError, RecordingReader, JOINT_COUNT,
};
use crate::settings::AnalysisSettings;
use crate::signal::{
    centre_of_pressure, filtfilt_runs, total_load_kg, Butterworth2, GridResampler, SignalError,
};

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
    /// The SESC pose, where every joint it needs is valid.
    pub pose: Option<BodyPose>,
}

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
pub enum PipelineError {
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error("{0}: no camera pose: the header has no camera.pose_in_board and the settings give no [camera.pose_in_board]")]
    NoCameraPose(String),
    #[error("{0}: the signal settings are invalid: {1}")]
    Settings(String, String),
}

/// One channel's resampled values over the ticks it reached.
struct Channel<const N: usize> {
    resampler: GridResampler<N>,
    out: Vec<(i64, Option<[f64; N]>)>,
}

impl<const N: usize> Channel<N> {
    fn new(settings: &AnalysisSettings) -> Result<Self, SignalError> {
        Ok(Channel {
            resampler: GridResampler::new(settings.signal.rate_hz, settings.signal.max_gap_s)?,
            out: Vec::new(),
        })
    }

    fn push(&mut self, t: f64, v: [f64; N]) {
        self.resampler.push(t, v, &mut self.out);
    }

    fn k_range(&self) -> Option<(i64, i64)> {
        Some((self.out.first()?.0, self.out.last()?.0))
    }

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

/// Processes a recording file (plain or `.zst`).
pub fn process_recording(
    path: &Path,
    settings: &AnalysisSettings,
) -> Result<ProcessedRecording, PipelineError> {
    let reader = RecordingReader::open(path)?;
    let header = reader.header().clone();
    process_records(
        &path.display().to_string(),
        header,
        reader.merged(),
        settings,
    )
}

/// Processes records already merged by `t`.
pub fn process_records(
    name: &str,
    header: Header,
    records: impl Iterator<Item = Result<Record, RecordingError>>,
    settings: &AnalysisSettings,
) -> Result<ProcessedRecording, PipelineError> {
    let camera_pose = header
        .camera
        .pose_in_board
        .or(settings.camera.pose_in_board)
        .ok_or_else(|| PipelineError::NoCameraPose(name.to_string()))?;
    let sig = &settings.signal;
    let settings_error = |e: SignalError| PipelineError::Settings(name.to_string(), e.to_string());
    let filter = sig.butterworth().map_err(settings_error)?;
    let spacing = header.board.sensor_spacing_mm;

    let mut load: Channel<1> = Channel::new(settings).map_err(settings_error)?;
    let mut cop: Channel<2> = Channel::new(settings).map_err(settings_error)?;
    let mut joints = (0..JOINT_COUNT)
        .map(|_| Channel::<3>::new(settings))
        .collect::<Result<Vec<_>, _>>()
        .map_err(settings_error)?;
    let mut marks = Vec::new();
    let mut counts = RecordCounts::default();

    for record in records {
        match record? {
            Record::Board(b) => {
                counts.board += 1;
                load.push(b.t, [total_load_kg(b.kg)]);
                if let Some(c) = centre_of_pressure(b.kg, spacing, sig.min_load_kg) {
                    cop.push(b.t, [c.x_mm, c.y_mm]);
                }
            }
            Record::Skeleton(s) => {
                counts.skeleton += 1;
                for (j, p) in s.joints.iter().enumerate() {
                    if let Some(p) = p {
                        joints[j].push(s.t, camera_pose.camera_to_board(*p));
                    }
                }
            }
            Record::Accel(_) => counts.accel += 1,
            Record::Mark(m) => {
                counts.mark += 1;
                marks.push(m);
            }
        }
    }

    let ranges = std::iter::once(load.k_range())
        .chain(std::iter::once(cop.k_range()))
        .chain(joints.iter().map(|c| c.k_range()))
        .flatten();
    let (k0, k1) = ranges.fold((i64::MAX, i64::MIN), |(a, b), (lo, hi)| {
        (a.min(lo), b.max(hi))
    });
    let mut ticks = Vec::new();
    if k0 <= k1 {
        let load_f = load.filtered(&filter, k0, k1);
        let cop_f = cop.filtered(&filter, k0, k1);
        let joints_f: Vec<Vec<Option<[f64; 3]>>> =
            joints.iter().map(|c| c.filtered(&filter, k0, k1)).collect();
        ticks.reserve((k1 - k0 + 1) as usize);
        for (i, k) in (k0..=k1).enumerate() {
            let mut jp: JointPositions = [None; JOINT_COUNT];
            for j in Joint::ALL {
                jp[j.index()] = joints_f[j.index()][i].map(Vector3::from);
            }
            let pose = BodyPose::from_joints(&jp).ok();
            ticks.push(Tick {
                k,
                t: k as f64 / sig.rate_hz,
                load_kg: load_f[i].map(|v| v[0]),
                cop_mm: cop_f[i],
                joints: jp,
                pose,
            });
        }
    }
    Ok(ProcessedRecording {
        header,
        camera_pose,
        ticks,
        marks,
        counts,
    })
}
