//! The external-tracker bridge: a skeleton [`Source`] fed by any body tracker (NiTE/OpenNI2,
//! Kinect v2, Azure Kinect Body Tracking, MediaPipe lifted with depth, one's own) as JSON lines
//! over a Unix socket or a loopback UDP socket. docs/bridge.md is the wire format (version 1).
//!
//! The bridge converts each tracker's joint names, units and axes to the recording's canonical
//! joints in the camera frame in metres, stamps every frame on arrival with the daemon's clock
//! and keeps the tracker's own time in `device_t`. Bad input is counted and logged (rate
//! limited) and never costs the good part of a line: an unknown joint or a non-finite
//! coordinate drops that joint only.
//!
//! The socket work runs on a small current-thread tokio runtime owned by the source, driven only
//! inside [`BridgeSource`]'s `poll` (so poll it from a plain thread, as the source runner does,
//! never from inside another tokio runtime); the decoding ([`BridgeCore`]) is plain code, tested
//! without sockets.
//!
//! One file per concern: `settings` (the `[bridge]` table, where it listens), `conventions`
//! (joint names, units, axes), `wire` (a line parsed), `frame` (a message to a canonical frame),
//! `framing` (bytes to lines), `limits` (physical limits of a frame), `auth` (UDP datagrams'
//! HMAC tags), `decode` (senders and counts, no sockets), `socket` (the source).

mod auth;
mod conventions;
mod decode;
mod frame;
mod framing;
mod limits;
mod settings;
mod socket;
#[cfg(test)]
mod tests;
mod wire;

pub use auth::*;
pub use conventions::*;
pub(crate) use decode::*;
use frame::*;
pub(crate) use framing::*;
pub use limits::*;
pub use settings::*;
pub(crate) use socket::*;
pub(crate) use wire::*;

/// The source's name in logs and status.
const NAME: &str = "bridge";

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde_json::{Map, Value};
use tokio::io::AsyncReadExt;
use tokio::sync::mpsc;

use super::{Source, SourceEvent};
use crate::daemon::clock::Clock;
use crate::recording::{Joint, SkeletonFrame, JOINT_COUNT};

/// The wire format's version; a `hello` with a newer one is refused.
pub const WIRE_VERSION: u64 = 1;
/// Where the bridge listens unless configured otherwise.
pub const DEFAULT_LISTEN: &str = "unix:/run/sescd/tracker.sock";
/// Owner and group may connect.
pub const DEFAULT_SOCKET_MODE: u32 = 0o660;

/// Warnings logged one by one per peer (uid or address) before the rest are only counted and
/// summarised; one more is allowed every `BAD_SUMMARY_INTERVAL_S`.
const LOGGED_BAD_LINES: u32 = 5;
/// How often the count of unlogged warnings is logged.
const BAD_SUMMARY_INTERVAL_S: f64 = 10.0;
/// UDP senders remembered at once; the longest silent is forgotten first.
const MAX_UDP_SENDERS: usize = 64;
/// Frames checked for a subject facing away before the mirroring warning is decided.
const FACING_CHECK_FRAMES: u32 = 15;
/// Inputs queued between the socket tasks and the decoder.
const INPUT_CAPACITY: usize = 256;
/// A tracker name longer than this is cut (it is logged and shown in status).
const MAX_TRACKER_NAME: usize = 64;
