//! sesc: whole-body centre of mass from a Kinect v1 skeleton and a Wii Balance Board, with a
//! subject-specific statically equivalent serial chain (González et al., Sensors 2014).
//!
//! Data flows one way through the modules: `recording` (the versioned file format) →
//! `signal` (CoP, 15 Hz resampling, zero-phase Butterworth) → `analysis` (records to 15 Hz
//! `Tick`s, the whole-run path and the live one) → `body` (segments, SESC regressor) →
//! `posture` (static windows) → `identify` (SVD least squares and its quality report) →
//! `validate`; `model` names the models (the SESC or a `literature` table); `simulate` produces
//! recordings with a known truth. See docs/ARCHITECTURE.md.

pub mod analysis;
pub mod body;
pub mod daemon;
pub mod identify;
pub mod literature;
pub mod model;
pub mod posture;
pub mod profile;
pub mod protocol;
pub mod recording;
pub mod server;
pub mod settings;
pub mod signal;
pub mod simulate;
pub mod store;
pub mod validate;
