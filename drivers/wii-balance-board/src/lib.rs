//! Wii Balance Board driver for `sesc`.
//!
//! Sensor order is always the board's own: TR, BR, TL, BL ("bottom" = power-button edge).

#![warn(missing_docs)]

pub mod calibration;
pub mod protocol;
pub mod transport;
pub mod emulator;
pub mod session;
pub mod evdev_board;
pub mod hidraw;
