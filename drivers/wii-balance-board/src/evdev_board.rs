//! Reading the board through the kernel's hid-wiimote input device, for when the kernel driver
//! owns it. Values arrive already calibrated by the kernel, in 10 g units, clamped at 0, with no
//! raw counts and no temperature: `ABS_HAT0X` = TR, `ABS_HAT0Y` = BR, `ABS_HAT1X` = TL,
//! `ABS_HAT1Y` = BL, `BTN_A` = front button. Opening the node makes the kernel switch the board
//! to 0x34 reporting.
//!
//! The event decoding is a pure state machine ([`EvdevDecoder`]) tested on synthetic sequences;
//! [`EvdevBoard`] is the thin part that opens the node and reads it.

use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, UNIX_EPOCH};

use evdev::raw_stream::RawDevice;
use evdev::{AbsoluteAxisCode, KeyCode};
use tracing::debug;

use crate::transport::TransportError;

/// Name of the board's input device under hid-wiimote.
pub const EVDEV_NAME: &str = "Nintendo Wii Remote Balance Board";

/// `EV_SYN`.
pub const EV_SYN: u16 = 0x00;
/// `EV_KEY`.
pub const EV_KEY: u16 = 0x01;
/// `EV_ABS`.
pub const EV_ABS: u16 = 0x03;
/// `SYN_REPORT`.
pub const SYN_REPORT: u16 = 0;
/// `SYN_DROPPED`.
pub const SYN_DROPPED: u16 = 3;
/// `ABS_HAT0X` (TR).
pub const ABS_HAT0X: u16 = 0x10;
/// `ABS_HAT0Y` (BR).
pub const ABS_HAT0Y: u16 = 0x11;
/// `ABS_HAT1X` (TL).
pub const ABS_HAT1X: u16 = 0x12;
/// `ABS_HAT1Y` (BL).
pub const ABS_HAT1Y: u16 = 0x13;
/// `BTN_A` (= `BTN_SOUTH`).
pub const BTN_A: u16 = 0x130;

/// The four axis codes in the board's order TR, BR, TL, BL.
pub const AXES: [u16; 4] = [ABS_HAT0X, ABS_HAT0Y, ABS_HAT1X, ABS_HAT1Y];

/// One `input_event`, as plain values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawEvent {
    /// Kernel timestamp (CLOCK_REALTIME unless changed), since the UNIX epoch.
    pub time: Duration,
    /// `type`.
    pub kind: u16,
    /// `code`.
    pub code: u16,
    /// `value`.
    pub value: i32,
}

/// The board's state after one `SYN_REPORT`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EvdevFrame {
    /// Loads in 10 g units, TR, BR, TL, BL.
    pub centi_kg: [i32; 4],
    /// Front button.
    pub button: bool,
    /// Timestamp of the `SYN_REPORT`.
    pub time: Duration,
}

impl EvdevFrame {
    /// Loads in kg, TR, BR, TL, BL.
    pub fn kg(&self) -> [f64; 4] {
        self.centi_kg.map(|v| f64::from(v) / 100.0)
    }
}

/// What a fed event produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decoded {
    /// A complete frame.
    Frame(EvdevFrame),
    /// Events were lost (`SYN_DROPPED`): re-read the full state (`EVIOCGABS`/`EVIOCGKEY`) and
    /// call [`EvdevDecoder::set_state`].
    Resync,
}

/// Turns an event sequence into frames: changes are collected and committed on `SYN_REPORT`
/// (the kernel sends only changed axes, so unchanged ones keep their last value); after
/// `SYN_DROPPED` everything up to and including the next `SYN_REPORT` is discarded and a resync
/// is asked for.
#[derive(Debug, Clone, Default)]
pub struct EvdevDecoder {
    state: [i32; 4],
    button: bool,
    pending: [i32; 4],
    pending_button: bool,
    dropping: bool,
}

impl EvdevDecoder {
    /// A decoder starting from a known state (e.g. read with `EVIOCGABS` at open).
    pub fn new(centi_kg: [i32; 4], button: bool) -> Self {
        Self {
            state: centi_kg,
            button,
            pending: centi_kg,
            pending_button: button,
            dropping: false,
        }
    }

    /// Replaces the state after a resync.
    pub fn set_state(&mut self, centi_kg: [i32; 4], button: bool) {
        *self = Self::new(centi_kg, button);
    }

    /// The last committed loads (10 g) and button.
    pub fn state(&self) -> ([i32; 4], bool) {
        (self.state, self.button)
    }

    /// Feeds one event.
    pub fn feed(&mut self, ev: RawEvent) -> Option<Decoded> {
        match (ev.kind, ev.code) {
            (EV_SYN, SYN_DROPPED) => {
                self.dropping = true;
                self.pending = self.state;
                self.pending_button = self.button;
                None
            }
            (EV_SYN, SYN_REPORT) => {
                if self.dropping {
                    self.dropping = false;
                    self.pending = self.state;
                    self.pending_button = self.button;
                    return Some(Decoded::Resync);
                }
                self.state = self.pending;
                self.button = self.pending_button;
                Some(Decoded::Frame(EvdevFrame {
                    centi_kg: self.state,
                    button: self.button,
                    time: ev.time,
                }))
            }
            _ if self.dropping => None,
            (EV_ABS, code) => {
                if let Some(i) = AXES.iter().position(|&a| a == code) {
                    self.pending[i] = ev.value;
                }
                None
            }
            (EV_KEY, BTN_A) => {
                // 0 release, 1 press, 2 autorepeat (still down).
                self.pending_button = ev.value != 0;
                None
            }
            _ => None,
        }
    }
}

/// The board's hid-wiimote input device.
pub struct EvdevBoard {
    device: RawDevice,
    path: PathBuf,
    address: String,
    decoder: EvdevDecoder,
    ready: std::collections::VecDeque<EvdevFrame>,
}

impl std::fmt::Debug for EvdevBoard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EvdevBoard")
            .field("path", &self.path)
            .field("address", &self.address)
            .finish()
    }
}

fn io_err(e: std::io::Error) -> TransportError {
    TransportError::Disconnected(e.to_string())
}

impl EvdevBoard {
    /// Finds and opens the first input device named [`EVDEV_NAME`].
    pub fn find() -> Result<Self, TransportError> {
        let (path, device) = evdev::raw_stream::enumerate()
            .find(|(_, d)| d.name() == Some(EVDEV_NAME))
            .ok_or_else(|| {
                TransportError::Disconnected(format!("no input device named \"{EVDEV_NAME}\""))
            })?;
        Self::from_device(path, device)
    }

    /// Opens a given node (e.g. `/dev/input/event7`).
    pub fn open(path: impl AsRef<Path>) -> Result<Self, TransportError> {
        let device = RawDevice::open(path.as_ref()).map_err(io_err)?;
        Self::from_device(path.as_ref().to_path_buf(), device)
    }

    fn from_device(path: PathBuf, device: RawDevice) -> Result<Self, TransportError> {
        let address = device
            .unique_name()
            .filter(|u| !u.is_empty())
            .map(str::to_owned)
            .unwrap_or_else(|| path.display().to_string());
        let mut board = Self {
            device,
            path,
            address,
            decoder: EvdevDecoder::default(),
            ready: Default::default(),
        };
        board.resync()?;
        Ok(board)
    }

    /// Node path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The board's Bluetooth address (the input device's `uniq`), else the node path.
    pub fn address(&self) -> &str {
        &self.address
    }

    fn resync(&mut self) -> Result<(), TransportError> {
        let abs = self.device.get_abs_state().map_err(io_err)?;
        let keys = self.device.get_key_state().map_err(io_err)?;
        let centi_kg = AXES.map(|code| abs[usize::from(AbsoluteAxisCode(code).0)].value);
        self.decoder
            .set_state(centi_kg, keys.contains(KeyCode::BTN_SOUTH));
        Ok(())
    }

    /// Waits up to `timeout` for the next frame. The kernel only sends changes, so silence is not
    /// a fault here; a vanished node is.
    pub fn next_frame(&mut self, timeout: Duration) -> Result<Option<EvdevFrame>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(f) = self.ready.pop_front() {
                return Ok(Some(f));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            let ms = (deadline - now)
                .as_micros()
                .div_ceil(1000)
                .min(i32::MAX as u128) as i32;
            let mut pfd = libc::pollfd {
                fd: self.device.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            };
            // SAFETY: one valid pollfd for the duration of the call.
            let rc = unsafe { libc::poll(&mut pfd, 1, ms) };
            if rc < 0 {
                let e = std::io::Error::last_os_error();
                if e.kind() == std::io::ErrorKind::Interrupted {
                    continue;
                }
                return Err(io_err(e));
            }
            if rc == 0 {
                continue;
            }
            if pfd.revents & (libc::POLLERR | libc::POLLHUP | libc::POLLNVAL) != 0 {
                return Err(TransportError::Disconnected(format!(
                    "{}: device gone",
                    self.path.display()
                )));
            }
            let events: Vec<RawEvent> = self
                .device
                .fetch_events()
                .map_err(io_err)?
                .map(|e| RawEvent {
                    time: e.timestamp().duration_since(UNIX_EPOCH).unwrap_or_default(),
                    kind: e.event_type().0,
                    code: e.code(),
                    value: e.value(),
                })
                .collect();
            for ev in events {
                match self.decoder.feed(ev) {
                    Some(Decoded::Frame(f)) => self.ready.push_back(f),
                    Some(Decoded::Resync) => {
                        debug!("SYN_DROPPED: resynchronising");
                        self.resync()?;
                    }
                    None => {}
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(ms: u64, kind: u16, code: u16, value: i32) -> RawEvent {
        RawEvent {
            time: Duration::from_millis(ms),
            kind,
            code,
            value,
        }
    }

    fn run(dec: &mut EvdevDecoder, events: &[RawEvent]) -> Vec<Decoded> {
        events.iter().filter_map(|e| dec.feed(*e)).collect()
    }

    #[test]
    fn frames_commit_on_syn_report_and_keep_unchanged_axes() {
        let mut dec = EvdevDecoder::default();
        let out = run(
            &mut dec,
            &[
                ev(1, EV_ABS, ABS_HAT0X, 2103),
                ev(1, EV_ABS, ABS_HAT0Y, 1877),
                ev(1, EV_ABS, ABS_HAT1X, 1940),
                ev(1, EV_ABS, ABS_HAT1Y, 1702),
                ev(1, EV_SYN, SYN_REPORT, 0),
                // Only TL changes, then the button goes down.
                ev(2, EV_ABS, ABS_HAT1X, 1950),
                ev(2, EV_KEY, BTN_A, 1),
                ev(2, EV_SYN, SYN_REPORT, 0),
                ev(3, EV_KEY, BTN_A, 0),
                ev(3, EV_SYN, SYN_REPORT, 0),
            ],
        );
        assert_eq!(out.len(), 3);
        let Decoded::Frame(f0) = out[0] else { panic!() };
        assert_eq!(f0.centi_kg, [2103, 1877, 1940, 1702]);
        assert_eq!(f0.kg(), [21.03, 18.77, 19.40, 17.02]);
        assert!(!f0.button);
        assert_eq!(f0.time, Duration::from_millis(1));
        let Decoded::Frame(f1) = out[1] else { panic!() };
        assert_eq!(f1.centi_kg, [2103, 1877, 1950, 1702]);
        assert!(f1.button);
        let Decoded::Frame(f2) = out[2] else { panic!() };
        assert!(!f2.button);
        assert_eq!(f2.centi_kg, f1.centi_kg);
    }

    #[test]
    fn nothing_is_committed_before_syn_report() {
        let mut dec = EvdevDecoder::new([100; 4], false);
        assert!(dec.feed(ev(1, EV_ABS, ABS_HAT0X, 5)).is_none());
        assert_eq!(dec.state().0, [100; 4]);
        assert!(matches!(
            dec.feed(ev(1, EV_SYN, SYN_REPORT, 0)),
            Some(Decoded::Frame(_))
        ));
        assert_eq!(dec.state().0, [5, 100, 100, 100]);
    }

    #[test]
    fn syn_dropped_discards_until_the_next_report_and_asks_for_resync() {
        let mut dec = EvdevDecoder::new([100; 4], false);
        let out = run(
            &mut dec,
            &[
                ev(1, EV_ABS, ABS_HAT0X, 111),
                ev(1, EV_SYN, SYN_DROPPED, 0),
                ev(1, EV_ABS, ABS_HAT0Y, 999),
                ev(1, EV_KEY, BTN_A, 1),
                ev(1, EV_SYN, SYN_REPORT, 0),
            ],
        );
        assert_eq!(out, vec![Decoded::Resync]);
        assert_eq!(dec.state(), ([100; 4], false), "partial frame discarded");
        dec.set_state([1, 2, 3, 4], true);
        let out = run(
            &mut dec,
            &[ev(2, EV_ABS, ABS_HAT1Y, 40), ev(2, EV_SYN, SYN_REPORT, 0)],
        );
        let Decoded::Frame(f) = out[0] else { panic!() };
        assert_eq!(f.centi_kg, [1, 2, 3, 40]);
        assert!(f.button);
    }

    #[test]
    fn other_events_are_ignored() {
        let mut dec = EvdevDecoder::new([7; 4], false);
        let out = run(
            &mut dec,
            &[
                ev(1, EV_ABS, 0x00 /* ABS_X */, 123),
                ev(1, EV_KEY, 0x131 /* BTN_B */, 1),
                ev(1, 0x04 /* EV_MSC */, 0, 9),
                ev(1, EV_SYN, 2 /* SYN_MT_REPORT */, 0),
                ev(1, EV_SYN, SYN_REPORT, 0),
            ],
        );
        let Decoded::Frame(f) = out[0] else { panic!() };
        assert_eq!(f.centi_kg, [7; 4]);
        assert!(!f.button);
        // Autorepeat (value 2) keeps the button down.
        let out = run(
            &mut dec,
            &[ev(2, EV_KEY, BTN_A, 2), ev(2, EV_SYN, SYN_REPORT, 0)],
        );
        let Decoded::Frame(f) = out[0] else { panic!() };
        assert!(f.button);
    }

    #[test]
    fn constants_match_the_evdev_crate() {
        assert_eq!(AbsoluteAxisCode::ABS_HAT0X.0, ABS_HAT0X);
        assert_eq!(AbsoluteAxisCode::ABS_HAT0Y.0, ABS_HAT0Y);
        assert_eq!(AbsoluteAxisCode::ABS_HAT1X.0, ABS_HAT1X);
        assert_eq!(AbsoluteAxisCode::ABS_HAT1Y.0, ABS_HAT1Y);
        assert_eq!(KeyCode::BTN_SOUTH.0, BTN_A);
        assert_eq!(evdev::EventType::ABSOLUTE.0, EV_ABS);
        assert_eq!(evdev::EventType::KEY.0, EV_KEY);
        assert_eq!(evdev::EventType::SYNCHRONIZATION.0, EV_SYN);
    }

    #[test]
    fn finding_without_a_board_is_a_disconnection() {
        assert!(matches!(
            EvdevBoard::find(),
            Err(TransportError::Disconnected(_))
        ));
    }
}
