//! The transport abstraction: a byte pipe of HID reports, hidapi-framed (`buffer[0]` = report id).

use std::time::Duration;
use thiserror::Error;

/// Longest input report of the Wii Remote protocol (id + 21 bytes), with room to spare.
pub const MAX_REPORT: usize = 32;

/// Transport errors. A timeout is not a fault; a disconnection is.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum TransportError {
    /// No report arrived within the timeout.
    #[error("timed out")]
    Timeout,
    /// The device is gone (switched off, out of range, node removed, I/O error).
    #[error("disconnected: {0}")]
    Disconnected(String),
}

/// Which kind of link a connection uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TransportKind {
    /// hidapi on /dev/hidrawN: our own protocol session.
    Hidraw,
    /// The kernel's hid-wiimote input device (already calibrated, 10 g units).
    Evdev,
    /// The in-process [`crate::emulator::EmulatedBoard`].
    Emulator,
}

impl TransportKind {
    /// The name users see (and `--transport` takes): `hidraw`, `evdev`, `emulator`.
    pub fn name(self) -> &'static str {
        match self {
            TransportKind::Hidraw => "hidraw",
            TransportKind::Evdev => "evdev",
            TransportKind::Emulator => "emulator",
        }
    }
}

impl std::fmt::Display for TransportKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Hidraw => "hidraw",
            Self::Evdev => "evdev",
            Self::Emulator => "emulator",
        })
    }
}

/// A link that carries output reports to the board and input reports back.
pub trait Transport: Send {
    /// Sends one output report; `report[0]` is the report id.
    fn send(&mut self, report: &[u8]) -> Result<(), TransportError>;

    /// Receives one input report into `buf` (`buf[0]` = report id), waiting at most `timeout`.
    /// Returns the number of bytes written; [`TransportError::Timeout`] when nothing arrived.
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError>;
}

impl<T: Transport + ?Sized> Transport for Box<T> {
    fn send(&mut self, report: &[u8]) -> Result<(), TransportError> {
        (**self).send(report)
    }
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        (**self).recv(buf, timeout)
    }
}
