//! Wii Balance Board driver for `sesc`.
//!
//! Layers, bottom up:
//! - [`protocol`]: one pure encode/decode function per report (hidapi framing, `buf[0]` = id).
//! - [`calibration`]: the factory block, its CRC-32, raw counts → kg (no clamping).
//! - [`transport`]: the [`Transport`] trait; [`hidraw::HidrawTransport`] (hidapi) and
//!   [`emulator::EmulatedBoard`] implement it. [`evdev_board::EvdevBoard`] reads the kernel's
//!   input device instead when hid-wiimote owns the board.
//! - [`session`]: the initialisation and streaming state machine on a transport.
//! - [`tare`]: zero offsets per board, with a file-backed store.
//! - [`source`]: [`BoardSource`], the thread that owns the link and sends [`BoardEvent`]s.
//!
//! Sensor order is always the board's own: TR, BR, TL, BL ("bottom" = power-button edge).

#![warn(missing_docs)]

pub mod calibration;
pub mod emulator;
pub mod evdev_board;
pub mod hidraw;
pub mod protocol;
pub mod session;
pub mod source;
pub mod tare;
pub mod transport;

pub use calibration::{Calibration, CalibrationError, Conversion};
pub use emulator::{EmulatedBoard, EmulatorConfig, Fault, HostCommand, Pacing};
pub use evdev_board::EvdevBoard;
pub use hidraw::HidrawTransport;
pub use protocol::ProtocolError;
pub use session::{BoardReading, BoardSession, SessionConfig, SessionError};
pub use source::{
    BoardEvent, BoardSource, BoardStream, Connection, Connector, Sample, SourceConfig,
    SourceControl, SystemConnector, TransportChoice,
};
pub use tare::{JsonTareStore, MemoryTareStore, Tare, TareConfig, TareStore};
pub use transport::{Transport, TransportError, TransportKind};
