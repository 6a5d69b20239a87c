//! The live daemon: sources, the 15 Hz pipeline and its state machine, the socket server, the
//! store. See docs/ARCHITECTURE.md.

pub mod bridge;
pub mod clock;
pub mod config;
pub mod interfaces;
pub mod kinect;
pub mod pipeline;
pub mod recorder;
pub mod run;
pub mod skeleton;
pub mod source;
pub mod sources;
pub mod state;
