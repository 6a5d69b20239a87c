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
//!
//! ```no_run
//! use wii_balance_board::{
//!     BoardEvent, BoardSource, JsonTareStore, SourceConfig, SystemConnector, TransportChoice,
//! };
//!
//! let source = BoardSource::spawn(
//!     SystemConnector::new(TransportChoice::Auto),
//!     JsonTareStore::new("/var/lib/sesc/board-tare.json"),
//!     SourceConfig::default(),
//! )?;
//! for ev in source.events() {
//!     match ev {
//!         BoardEvent::Sample(s) => println!("{:?} {:?}", s.at, s.kg),
//!         BoardEvent::Connected { address, transport } => println!("{address} via {transport}"),
//!         BoardEvent::Disconnected { reason } => println!("lost: {reason}"),
//!         _ => {}
//!     }
//! }
//! # Ok::<(), std::io::Error>(())
//! ```
//!
//! The same with the emulator (what the tests do):
//!
//! ```
//! use std::time::Duration;
//! use wii_balance_board::emulator::{EmulatedBoard, EmulatorConfig};
//! use wii_balance_board::source::emulator_connector;
//! use wii_balance_board::{BoardEvent, BoardSource, MemoryTareStore, SessionConfig, SourceConfig};
//!
//! let board = EmulatedBoard::constant(EmulatorConfig::default(), [20.0, 19.0, 21.0, 18.0]);
//! let config = SourceConfig { tare_on_start: false, ..SourceConfig::default() };
//! let source = BoardSource::spawn(
//!     emulator_connector(board, SessionConfig::default()),
//!     MemoryTareStore::new(),
//!     config,
//! )?;
//! let sample = source
//!     .events()
//!     .iter()
//!     .find_map(|ev| match ev {
//!         BoardEvent::Sample(s) => Some(s),
//!         _ => None,
//!     })
//!     .unwrap();
//! assert!((sample.kg[0] - 20.0).abs() < 0.01);
//! # Ok::<(), std::io::Error>(())
//! ```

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
