//! sesc: whole-body centre of mass from a Kinect v1 skeleton and a Wii Balance Board, with a
//! subject-specific statically equivalent serial chain (González et al., Sensors 2014).
//!
//! Data flows one way through the modules: `recording` (the versioned file format) →
//! `signal` (CoP, 15 Hz resampling, zero-phase Butterworth) → `analysis` (records to 15 Hz
//! `Tick`s, the whole-run path and the live one) → `body` (segments, SESC regressor) →
//! `posture` (static windows) → `identify` (SVD least squares and its quality report) →
//! `validate`; `model` names the models (the SESC or a `literature` table); `simulate` produces
//! recordings with a known truth. See docs/ARCHITECTURE.md.
//!
//! The re-exports below are the face for a program that uses sesc as a library: read a
//! recording, turn it into 15 Hz ticks, find the static postures, identify a subject's SESC,
//! validate it, or estimate the CoM with a profile or a literature table. The modules hold the
//! rest; the daemon, its server and its store are the `sesc daemon` command's parts, public so
//! that the binary, the tests and the benches drive the real thing.

pub mod accuracy;
pub mod analysis;
pub mod assessment;
pub mod body;
pub mod c3d;
pub mod calibration_plan;
pub mod daemon;
pub mod export;
pub mod identify;
pub mod literature;
pub mod model;
pub mod posture;
pub mod posturography;
pub mod profile;
pub mod protocol;
pub mod recording;
pub mod regular_file;
pub mod server;
pub mod settings;
pub mod signal;
pub mod simulate;
pub mod store;
pub mod subject_id;
pub mod validate;
pub mod web;

pub use analysis::{process_recording, LiveSignalPath, ProcessedRecording, Tick};
pub use body::{BodyPose, ModelKind, SescModel};
pub use identify::{identify, Identification, QualityReport};
pub use model::{Model, Table};
pub use posture::{find_static_postures, StaticPosture};
pub use profile::{Estimator, Profile};
pub use recording::{Header, Joint, Record, RecordingReader, RecordingWriter, SkeletonFrame};
pub use settings::AnalysisSettings;
pub use signal::CentreOfPressure;
pub use simulate::{simulate, SimulationConfig};
pub use validate::{validate, ValidationReport};
