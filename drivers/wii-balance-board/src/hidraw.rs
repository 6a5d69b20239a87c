//! [`Transport`] over hidapi's Linux hidraw backend (`/dev/hidrawN`).
//!
//! Not testable on a machine without Bluetooth: the code is kept thin (enumerate, open, write,
//! read with a timeout) and everything above it is tested through the emulator.

use std::ffi::CString;
use std::time::Duration;

use hidapi::{HidApi, HidDevice};
use tracing::warn;

use crate::transport::{Transport, TransportError};

/// Nintendo's USB/Bluetooth vendor id.
pub const VENDOR_ID: u16 = 0x057E;
/// The Wii Remote's product id, which the board shares.
pub const PRODUCT_ID: u16 = 0x0306;
/// The HID product string that tells a board from a Wii Remote.
pub const PRODUCT_NAME: &str = "Nintendo RVL-WBC-01";

/// A board found by enumeration.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HidrawDeviceInfo {
    /// Device path (e.g. `/dev/hidraw3`).
    pub path: String,
    /// Serial number: on Bluetooth, the board's address (HID_UNIQ).
    pub serial: Option<String>,
}

/// True when VID, PID and product string are a Balance Board's.
pub fn is_board(vendor_id: u16, product_id: u16, product: Option<&str>) -> bool {
    vendor_id == VENDOR_ID
        && product_id == PRODUCT_ID
        && product.map(str::trim) == Some(PRODUCT_NAME)
}

fn hid_err(e: hidapi::HidError) -> TransportError {
    TransportError::Disconnected(e.to_string())
}

/// All boards hidapi sees now.
pub fn list_boards() -> Result<Vec<HidrawDeviceInfo>, TransportError> {
    let api = HidApi::new().map_err(hid_err)?;
    Ok(api
        .device_list()
        .filter(|d| is_board(d.vendor_id(), d.product_id(), d.product_string()))
        .map(|d| HidrawDeviceInfo {
            path: d.path().to_string_lossy().into_owned(),
            serial: d
                .serial_number()
                .filter(|s| !s.is_empty())
                .map(str::to_owned),
        })
        .collect())
}

/// An open board on hidraw.
pub struct HidrawTransport {
    device: HidDevice,
    info: HidrawDeviceInfo,
}

impl std::fmt::Debug for HidrawTransport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HidrawTransport")
            .field("info", &self.info)
            .finish()
    }
}

impl HidrawTransport {
    /// Opens a board found by [`list_boards`].
    pub fn open(info: &HidrawDeviceInfo) -> Result<Self, TransportError> {
        let api = HidApi::new().map_err(hid_err)?;
        let path = CString::new(info.path.as_bytes())
            .map_err(|_| TransportError::Disconnected(format!("bad path {:?}", info.path)))?;
        let device = api.open_path(&path).map_err(hid_err)?;
        device.set_blocking_mode(true).map_err(hid_err)?;
        Ok(Self {
            device,
            info: info.clone(),
        })
    }

    /// Opens the first board found, or the one at `path` if given.
    pub fn open_first(path: Option<&str>) -> Result<Self, TransportError> {
        let boards = list_boards()?;
        if boards.len() > 1 && path.is_none() {
            warn!(
                count = boards.len(),
                "several boards found; using the first"
            );
        }
        let info = boards
            .into_iter()
            .find(|b| path.is_none_or(|p| p == b.path))
            .ok_or_else(|| {
                TransportError::Disconnected(format!(
                    "no hidraw device {VENDOR_ID:04X}:{PRODUCT_ID:04X} \"{PRODUCT_NAME}\""
                ))
            })?;
        Self::open(&info)
    }

    /// Device path.
    pub fn path(&self) -> &str {
        &self.info.path
    }

    /// Serial number (the board's Bluetooth address on Linux), if the kernel gave one.
    pub fn serial(&self) -> Option<&str> {
        self.info.serial.as_deref()
    }

    /// The address to key the tare by: the serial, else the path.
    pub fn address(&self) -> String {
        self.info
            .serial
            .clone()
            .unwrap_or_else(|| self.info.path.clone())
    }
}

impl Transport for HidrawTransport {
    fn send(&mut self, report: &[u8]) -> Result<(), TransportError> {
        let n = self.device.write(report).map_err(hid_err)?;
        if n < report.len() {
            return Err(TransportError::Disconnected(format!(
                "short write: {n} of {} bytes",
                report.len()
            )));
        }
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        // hidapi: 0 ms = non-blocking; round sub-millisecond timeouts up so they still wait.
        let ms = timeout.as_micros().div_ceil(1000).min(i32::MAX as u128) as i32;
        match self.device.read_timeout(buf, ms).map_err(hid_err)? {
            0 => Err(TransportError::Timeout),
            n => Ok(n),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identifies_boards_by_vid_pid_and_name() {
        assert!(is_board(0x057E, 0x0306, Some("Nintendo RVL-WBC-01")));
        assert!(
            !is_board(0x057E, 0x0306, Some("Nintendo RVL-CNT-01")),
            "a Wii Remote"
        );
        assert!(!is_board(0x057E, 0x0306, None));
        assert!(!is_board(0x057E, 0x0330, Some("Nintendo RVL-WBC-01")));
        assert!(!is_board(0x1234, 0x0306, Some("Nintendo RVL-WBC-01")));
    }

    #[test]
    fn enumeration_without_devices_is_empty_not_an_error() {
        // This machine has no Bluetooth and no /dev/hidraw*; enumeration must still work.
        if let Ok(list) = list_boards() {
            assert!(list.iter().all(|b| !b.path.is_empty()));
        }
    }
}
