//! The live daemon: sources, the 15 Hz pipeline and its state machine, the socket server, the
//! store. See docs/ARCHITECTURE.md.

pub mod clock;
pub mod config;
pub mod live;
pub mod pipeline;
pub(crate) mod recorder;
pub mod run;
pub mod sources;
pub mod state;
pub(crate) mod status;
