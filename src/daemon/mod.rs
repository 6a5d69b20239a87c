//! The live daemon. See docs/ARCHITECTURE.md.
//!
//! - [`sources`]: every way samples arrive (the board, the Kinect, the bridge, replays, the
//!   simulator) behind one polled trait, built by `sources::from_config`, each on its own thread.
//! - [`pipeline_thread`]: the one thread that owns the signal path, the [`state`] machine, the
//!   session recording (`recorder`), and the one command dispatcher; the store is written on
//!   its own thread (`store_thread`).
//! - `status`: the typed replies and session summaries.
//! - [`lock`]: one daemon per state directory (an exclusive `flock`, taken first).
//! - [`config`]: `sescd.toml`, validated (errors name the key); [`run`]: the process's life
//!   (systemd, signals), wiring the parts and the socket server (`crate::server`).

pub mod clock;
pub mod config;
pub mod lock;
pub mod pipeline_thread;
pub(crate) mod recorder;
pub mod run;
pub mod sources;
pub mod state;
pub(crate) mod status;
pub(crate) mod store_thread;
