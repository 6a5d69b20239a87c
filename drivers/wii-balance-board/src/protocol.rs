//! Wii Remote protocol as spoken by the Balance Board, one small pure function per report.
//!
//! Framing is hidapi's (hidraw on Linux): `buffer[0]` is the report id, the Bluetooth HID
//! transaction byte (`A1`/`A2`) is not part of the buffer. Multi-byte values are big-endian.
//! Every decoder returns a [`ProtocolError`] for short or foreign input; none of them panics on any
//! byte sequence.

use thiserror::Error;

/// Output report ids (host → board).
pub mod out_id {
    /// Player LEDs.
    pub const LEDS: u8 = 0x11;
    /// Data reporting mode.
    pub const DRM: u8 = 0x12;
    /// Status request.
    pub const STATUS_REQUEST: u8 = 0x15;
    /// Write memory / registers.
    pub const WRITE_MEMORY: u8 = 0x16;
    /// Read memory / registers.
    pub const READ_MEMORY: u8 = 0x17;
}

/// Input report ids (board → host).
pub mod in_id {
    /// Status report.
    pub const STATUS: u8 = 0x20;
    /// Memory read reply.
    pub const READ_REPLY: u8 = 0x21;
    /// Acknowledgement of an output report (here: of a memory write).
    pub const ACK: u8 = 0x22;
    /// Core buttons only.
    pub const BUTTONS: u8 = 0x30;
    /// Core buttons + 8 extension bytes.
    pub const DATA_32: u8 = 0x32;
    /// Core buttons + 19 extension bytes.
    pub const DATA_34: u8 = 0x34;
}

/// Extension register: write 0x55 here to initialise the extension.
pub const REG_EXT_INIT1: u32 = 0xA4_00F0;
/// Extension register: write 0x00 here to finish initialisation (no encryption).
pub const REG_EXT_INIT2: u32 = 0xA4_00FB;
/// Extension id, 6 bytes.
pub const REG_EXT_ID: u32 = 0xA4_00FA;
/// Calibration block, 32 bytes (0x20..=0x3F).
pub const REG_CALIBRATION: u32 = 0xA4_0020;
/// Reference temperature and a constant 0x01 (0x60..=0x61).
pub const REG_CALIBRATION_TAIL: u32 = 0xA4_0060;
/// First byte of the register range that this crate never writes (factory calibration).
pub const PROTECTED_START: u32 = 0xA4_0020;
/// One past the last protected byte (0xA4006F is the last one).
pub const PROTECTED_END: u32 = 0xA4_0070;
/// The extension id of a Balance Board: only bytes 2..6 are meaningful.
pub const BALANCE_BOARD_ID_TAIL: [u8; 4] = [0xA4, 0x20, 0x04, 0x02];

/// Core button bit of the board's front (power) button, reported as the Wii Remote's "A".
pub const BUTTON_A: u16 = 0x0008;

/// Errors of encoding and decoding reports.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ProtocolError {
    /// The buffer was empty.
    #[error("empty report")]
    Empty,
    /// The buffer is shorter than the report id needs.
    #[error("report 0x{id:02X} too short: {got} bytes, need {need}")]
    Short {
        /// Report id.
        id: u8,
        /// Bytes needed, id included.
        need: usize,
        /// Bytes received, id included.
        got: usize,
    },
    /// A decoder was given a report of another id.
    #[error("expected report 0x{expected:02X}, got 0x{got:02X}")]
    UnexpectedReport {
        /// Id the decoder handles.
        expected: u8,
        /// Id found in the buffer.
        got: u8,
    },
    /// The extension payload is all 0xFF: the extension is not (yet) initialised.
    #[error("extension payload is all 0xFF (extension not initialised)")]
    ExtensionNotReady,
    /// A memory access length outside what one report carries.
    #[error("invalid length {0} for this request")]
    InvalidLength(usize),
    /// An address beyond the 24-bit register space.
    #[error("address 0x{0:X} is outside the 24-bit register space")]
    AddressOutOfRange(u32),
    /// Refused: the write would touch the factory calibration (0xA40020–0xA4006F).
    #[error("refusing to write {len} byte(s) at 0x{addr:06X}: 0xA40020–0xA4006F holds the factory calibration")]
    ProtectedAddress {
        /// Start address of the refused write.
        addr: u32,
        /// Its length.
        len: usize,
    },
}

/// Data reporting modes the board supports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReportMode {
    /// 0x30: core buttons only.
    Buttons = 0x30,
    /// 0x32: buttons + 8 extension bytes (the four sensors).
    Ext8 = 0x32,
    /// 0x34: buttons + 19 extension bytes (sensors, temperature, battery).
    Ext19 = 0x34,
}

/// Encodes 0x11: `leds` bits 0..=3 are LED1..LED4 (the board has only LED1).
pub fn encode_leds(leds: u8) -> [u8; 2] {
    [out_id::LEDS, (leds & 0x0F) << 4]
}

/// Encodes 0x12: data reporting mode; `continuous` sets flag 0x04 (report even when unchanged).
pub fn encode_drm(mode: ReportMode, continuous: bool) -> [u8; 3] {
    [
        out_id::DRM,
        if continuous { 0x04 } else { 0x00 },
        mode as u8,
    ]
}

/// Encodes 0x15: status request (the board answers with 0x20).
pub fn encode_status_request() -> [u8; 2] {
    [out_id::STATUS_REQUEST, 0x00]
}

/// True when `[addr, addr+len)` overlaps the protected calibration range.
pub fn touches_protected(addr: u32, len: usize) -> bool {
    let start = u64::from(addr);
    let end = start + len as u64;
    start < u64::from(PROTECTED_END) && end > u64::from(PROTECTED_START)
}

/// A validated 0x16 register write. The constructor refuses the factory calibration range, so a
/// value of this type can never overwrite it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WriteRequest {
    addr: u32,
    len: u8,
    data: [u8; 16],
}

impl WriteRequest {
    /// Validates a register-space write of 1..=16 bytes at a 24-bit address.
    pub fn new(addr: u32, data: &[u8]) -> Result<Self, ProtocolError> {
        if data.is_empty() || data.len() > 16 {
            return Err(ProtocolError::InvalidLength(data.len()));
        }
        if u64::from(addr) + data.len() as u64 > 0x100_0000 {
            return Err(ProtocolError::AddressOutOfRange(addr));
        }
        if touches_protected(addr, data.len()) {
            return Err(ProtocolError::ProtectedAddress {
                addr,
                len: data.len(),
            });
        }
        let mut buf = [0u8; 16];
        buf[..data.len()].copy_from_slice(data);
        Ok(Self {
            addr,
            len: data.len() as u8,
            data: buf,
        })
    }

    /// Start address.
    pub fn addr(&self) -> u32 {
        self.addr
    }

    /// Bytes written.
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    /// Encodes 0x16: `[0x16, 0x04 (register space), A2 A1 A0, len, 16 data bytes]`.
    pub fn encode(&self) -> [u8; 22] {
        let mut out = [0u8; 22];
        out[0] = out_id::WRITE_MEMORY;
        out[1] = 0x04;
        out[2..5].copy_from_slice(&addr_bytes(self.addr));
        out[5] = self.len;
        out[6..22].copy_from_slice(&self.data);
        out
    }
}

/// Encodes 0x17: read `len` bytes of register space at `addr`.
pub fn encode_read(addr: u32, len: u16) -> Result<[u8; 7], ProtocolError> {
    if len == 0 {
        return Err(ProtocolError::InvalidLength(0));
    }
    if u64::from(addr) + u64::from(len) > 0x100_0000 {
        return Err(ProtocolError::AddressOutOfRange(addr));
    }
    let a = addr_bytes(addr);
    let l = len.to_be_bytes();
    Ok([out_id::READ_MEMORY, 0x04, a[0], a[1], a[2], l[0], l[1]])
}

fn addr_bytes(addr: u32) -> [u8; 3] {
    let b = addr.to_be_bytes();
    [b[1], b[2], b[3]]
}

/// Core buttons (the two bytes after the report id, big-endian).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Buttons(pub u16);

impl Buttons {
    /// The front (power) button, reported as "A".
    pub fn front(self) -> bool {
        self.0 & BUTTON_A != 0
    }
}

/// 0x20 status report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StatusReport {
    /// Core buttons.
    pub buttons: Buttons,
    /// LED bits, bit0 = LED1.
    pub leds: u8,
    /// Battery nearly empty flag.
    pub battery_low: bool,
    /// Extension connected flag (always set on a board).
    pub extension: bool,
    /// Battery level byte (kernel capacity: value·100/255 %).
    pub battery: u8,
}

/// 0x21 memory read reply (one chunk of up to 16 bytes).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReadReply {
    /// Core buttons.
    pub buttons: Buttons,
    /// Error nibble: 0 ok, 7 write-only, 8 no such address.
    pub error: u8,
    /// Low 16 bits of the address of the first byte.
    pub addr_lo: u16,
    /// The data (1..=16 bytes; empty when `error != 0`).
    pub data: Vec<u8>,
}

/// 0x22 acknowledgement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ack {
    /// Core buttons.
    pub buttons: Buttons,
    /// Output report acknowledged.
    pub report: u8,
    /// Error code, 0 ok.
    pub error: u8,
}

/// 0x32 / 0x34 sensor data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DataReport {
    /// Core buttons.
    pub buttons: Buttons,
    /// Raw counts, order TR, BR, TL, BL.
    pub raw: [u16; 4],
    /// Temperature byte (0x34 only).
    pub temperature: Option<u8>,
    /// Extension battery byte (0x34 only).
    pub battery: Option<u8>,
}

/// Any input report.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum InputReport {
    /// 0x20.
    Status(StatusReport),
    /// 0x21.
    ReadReply(ReadReply),
    /// 0x22.
    Ack(Ack),
    /// 0x30.
    Buttons(Buttons),
    /// 0x32 or 0x34.
    Data(DataReport),
    /// Any other id: not used by the board driver.
    Other {
        /// Report id.
        id: u8,
    },
}

fn check(buf: &[u8], id: u8, need: usize) -> Result<(), ProtocolError> {
    let got_id = *buf.first().ok_or(ProtocolError::Empty)?;
    if got_id != id {
        return Err(ProtocolError::UnexpectedReport {
            expected: id,
            got: got_id,
        });
    }
    if buf.len() < need {
        return Err(ProtocolError::Short {
            id,
            need,
            got: buf.len(),
        });
    }
    Ok(())
}

fn buttons(buf: &[u8]) -> Buttons {
    Buttons(u16::from_be_bytes([buf[1], buf[2]]))
}

/// Decodes 0x20: `20 BB BB LF 00 00 VV`.
pub fn decode_status(buf: &[u8]) -> Result<StatusReport, ProtocolError> {
    check(buf, in_id::STATUS, 7)?;
    let lf = buf[3];
    Ok(StatusReport {
        buttons: buttons(buf),
        leds: lf >> 4,
        battery_low: lf & 0x01 != 0,
        extension: lf & 0x02 != 0,
        battery: buf[6],
    })
}

/// Decodes 0x21: `21 BB BB SE OO OO D×16`.
pub fn decode_read_reply(buf: &[u8]) -> Result<ReadReply, ProtocolError> {
    check(buf, in_id::READ_REPLY, 22)?;
    let se = buf[3];
    let error = se & 0x0F;
    let size = usize::from(se >> 4) + 1;
    let data = if error == 0 {
        buf[6..6 + size].to_vec()
    } else {
        Vec::new()
    };
    Ok(ReadReply {
        buttons: buttons(buf),
        error,
        addr_lo: u16::from_be_bytes([buf[4], buf[5]]),
        data,
    })
}

/// Decodes 0x22: `22 BB BB RR EE`.
pub fn decode_ack(buf: &[u8]) -> Result<Ack, ProtocolError> {
    check(buf, in_id::ACK, 5)?;
    Ok(Ack {
        buttons: buttons(buf),
        report: buf[3],
        error: buf[4],
    })
}

/// Decodes 0x30: core buttons only.
pub fn decode_buttons(buf: &[u8]) -> Result<Buttons, ProtocolError> {
    check(buf, in_id::BUTTONS, 3)?;
    Ok(buttons(buf))
}

fn sensors(buf: &[u8]) -> [u16; 4] {
    let be = |i: usize| u16::from_be_bytes([buf[i], buf[i + 1]]);
    [be(3), be(5), be(7), be(9)]
}

/// Decodes 0x32: buttons + TR, BR, TL, BL (u16 BE).
pub fn decode_data_32(buf: &[u8]) -> Result<DataReport, ProtocolError> {
    check(buf, in_id::DATA_32, 11)?;
    if buf[3..11].iter().all(|&b| b == 0xFF) {
        return Err(ProtocolError::ExtensionNotReady);
    }
    Ok(DataReport {
        buttons: buttons(buf),
        raw: sensors(buf),
        temperature: None,
        battery: None,
    })
}

/// Decodes 0x34: buttons + TR, BR, TL, BL (u16 BE), temperature (11), padding (12), battery (13).
pub fn decode_data_34(buf: &[u8]) -> Result<DataReport, ProtocolError> {
    check(buf, in_id::DATA_34, 22)?;
    if buf[3..22].iter().all(|&b| b == 0xFF) {
        return Err(ProtocolError::ExtensionNotReady);
    }
    Ok(DataReport {
        buttons: buttons(buf),
        raw: sensors(buf),
        temperature: Some(buf[11]),
        battery: Some(buf[13]),
    })
}

/// Decodes any input report by its id.
pub fn decode_input(buf: &[u8]) -> Result<InputReport, ProtocolError> {
    match *buf.first().ok_or(ProtocolError::Empty)? {
        in_id::STATUS => decode_status(buf).map(InputReport::Status),
        in_id::READ_REPLY => decode_read_reply(buf).map(InputReport::ReadReply),
        in_id::ACK => decode_ack(buf).map(InputReport::Ack),
        in_id::BUTTONS => decode_buttons(buf).map(InputReport::Buttons),
        in_id::DATA_32 => decode_data_32(buf).map(InputReport::Data),
        in_id::DATA_34 => decode_data_34(buf).map(InputReport::Data),
        id => Ok(InputReport::Other { id }),
    }
}

/// Encodes a 0x34 report (used by the emulator and tests): the inverse of [`decode_data_34`].
pub fn encode_data_34(buttons: Buttons, raw: [u16; 4], temperature: u8, battery: u8) -> [u8; 22] {
    let mut out = [0u8; 22];
    out[0] = in_id::DATA_34;
    out[1..3].copy_from_slice(&buttons.0.to_be_bytes());
    for (i, r) in raw.iter().enumerate() {
        out[3 + 2 * i..5 + 2 * i].copy_from_slice(&r.to_be_bytes());
    }
    out[11] = temperature;
    out[13] = battery;
    out
}

/// Encodes a 0x32 report (used by the emulator and tests).
pub fn encode_data_32(buttons: Buttons, raw: [u16; 4]) -> [u8; 11] {
    let mut out = [0u8; 11];
    out[0] = in_id::DATA_32;
    out[1..3].copy_from_slice(&buttons.0.to_be_bytes());
    for (i, r) in raw.iter().enumerate() {
        out[3 + 2 * i..5 + 2 * i].copy_from_slice(&r.to_be_bytes());
    }
    out
}

/// Encodes a 0x20 status report (used by the emulator and tests).
pub fn encode_status(status: &StatusReport) -> [u8; 7] {
    let b = status.buttons.0.to_be_bytes();
    let lf = (status.leds << 4)
        | if status.battery_low { 0x01 } else { 0 }
        | if status.extension { 0x02 } else { 0 };
    [in_id::STATUS, b[0], b[1], lf, 0, 0, status.battery]
}

/// Encodes a 0x21 read reply chunk (used by the emulator and tests); `data` is at most 16 bytes.
pub fn encode_read_reply(buttons: Buttons, error: u8, addr_lo: u16, data: &[u8]) -> [u8; 22] {
    let mut out = [0u8; 22];
    let n = data.len().clamp(1, 16);
    out[0] = in_id::READ_REPLY;
    out[1..3].copy_from_slice(&buttons.0.to_be_bytes());
    out[3] = (((n - 1) as u8) << 4) | (error & 0x0F);
    out[4..6].copy_from_slice(&addr_lo.to_be_bytes());
    let m = data.len().min(16);
    out[6..6 + m].copy_from_slice(&data[..m]);
    out
}

/// Encodes a 0x22 ack (used by the emulator and tests).
pub fn encode_ack(buttons: Buttons, report: u8, error: u8) -> [u8; 5] {
    let b = buttons.0.to_be_bytes();
    [in_id::ACK, b[0], b[1], report, error]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_reports_have_hidapi_framing() {
        assert_eq!(encode_leds(0x01), [0x11, 0x10]);
        assert_eq!(encode_drm(ReportMode::Ext19, true), [0x12, 0x04, 0x34]);
        assert_eq!(encode_drm(ReportMode::Ext8, false), [0x12, 0x00, 0x32]);
        assert_eq!(encode_status_request(), [0x15, 0x00]);
        let w = WriteRequest::new(REG_EXT_INIT1, &[0x55]).unwrap().encode();
        assert_eq!(&w[..7], &[0x16, 0x04, 0xA4, 0x00, 0xF0, 0x01, 0x55]);
        assert!(w[7..].iter().all(|&b| b == 0));
        assert_eq!(
            encode_read(REG_CALIBRATION, 32).unwrap(),
            [0x17, 0x04, 0xA4, 0x00, 0x20, 0x00, 0x20]
        );
    }

    #[test]
    fn writes_into_calibration_are_refused() {
        for (addr, len) in [
            (0xA4_0020, 1),
            (0xA4_0024, 16),
            (0xA4_006F, 1),
            (0xA4_0011, 16),
        ] {
            let r = WriteRequest::new(addr, &vec![0; len]);
            assert!(
                matches!(r, Err(ProtocolError::ProtectedAddress { .. })),
                "{addr:X}+{len}"
            );
        }
        // 0xA40010..=0xA4001F ends just before the protected range.
        assert!(WriteRequest::new(0xA4_0010, &[0; 16]).is_ok());
        assert!(WriteRequest::new(0xA4_0070, &[0; 16]).is_ok());
        assert!(WriteRequest::new(REG_EXT_INIT2, &[0]).is_ok());
        assert_eq!(
            WriteRequest::new(0xA4_0000, &[]),
            Err(ProtocolError::InvalidLength(0))
        );
        assert_eq!(
            WriteRequest::new(0xA4_0000, &[0; 17]),
            Err(ProtocolError::InvalidLength(17))
        );
        assert!(WriteRequest::new(0xFF_FFFF, &[0; 2]).is_err());
    }

    #[test]
    fn tv2_status_report() {
        // A1 20 00 00 02 00 00 D5, transaction byte stripped.
        let s = decode_status(&[0x20, 0x00, 0x00, 0x02, 0x00, 0x00, 0xD5]).unwrap();
        assert!(s.extension);
        assert!(!s.battery_low);
        assert_eq!(s.leds, 0);
        assert_eq!(s.battery, 0xD5);
        assert!(!s.buttons.front());
        let s = decode_status(&[0x20, 0x00, 0x00, 0x13, 0x00, 0x00, 0x10]).unwrap();
        assert_eq!(s.leds, 1);
        assert!(s.battery_low);
        assert_eq!(
            encode_status(&s),
            [0x20, 0x00, 0x00, 0x13, 0x00, 0x00, 0x10]
        );
    }

    #[test]
    fn tv2_button_report() {
        let b = decode_buttons(&[0x30, 0x00, 0x08]).unwrap();
        assert!(b.front());
        assert!(!decode_buttons(&[0x30, 0x08, 0x00]).unwrap().front());
    }

    const TV2_34: [u8; 22] = [
        0x34, 0x00, 0x00, 0x09, 0xBA, 0x4B, 0xB2, 0x1E, 0x86, 0x3F, 0x4F, 0x17, 0x00, 0x98, 0, 0,
        0, 0, 0, 0, 0, 0,
    ];

    #[test]
    fn tv2_data_report_decodes_big_endian() {
        let d = decode_data_34(&TV2_34).unwrap();
        assert_eq!(d.raw, [2490, 19378, 7814, 16207]);
        assert_eq!(d.temperature, Some(23));
        assert_eq!(d.battery, Some(0x98));
        assert!(!d.buttons.front());
        // The printed numbers came from a little-endian decode: TopRight = 47625.
        let le = u16::from_le_bytes([TV2_34[3], TV2_34[4]]);
        assert_eq!(le, 47625);
        assert_ne!(d.raw[0], le);
        assert_eq!(encode_data_34(d.buttons, d.raw, 23, 0x98), TV2_34);
        let second = [
            0x34, 0x00, 0x00, 0x09, 0xB3, 0x4B, 0xBA, 0x1E, 0x7F, 0x3F, 0x4E, 0x17, 0x00, 0x98, 0,
            0, 0, 0, 0, 0, 0, 0,
        ];
        assert_eq!(
            decode_data_34(&second).unwrap().raw,
            [0x09B3, 0x4BBA, 0x1E7F, 0x3F4E]
        );
    }

    #[test]
    fn tv3_bad_state_capture() {
        let mut b = [0u8; 22];
        b[..14].copy_from_slice(&[
            0x34, 0x00, 0x00, 0x03, 0xd0, 0x19, 0x1a, 0x00, 0x17, 0x15, 0x23, 0x19, 0x00, 0x6e,
        ]);
        let d = decode_data_34(&b).unwrap();
        assert_eq!(d.raw, [0x03D0, 0x191A, 0x0017, 0x1523]);
        assert_eq!(d.temperature, Some(0x19));
        assert_eq!(d.battery, Some(0x6E));
    }

    #[test]
    fn data_32_layout() {
        let b = encode_data_32(Buttons(BUTTON_A), [1, 2, 3, 0xABCD]);
        let d = decode_data_32(&b).unwrap();
        assert_eq!(d.raw, [1, 2, 3, 0xABCD]);
        assert!(d.buttons.front());
        assert_eq!(d.temperature, None);
        assert_eq!(d.battery, None);
    }

    #[test]
    fn read_reply_and_ack() {
        let r = encode_read_reply(Buttons(0), 0, 0x00FA, &[0, 0, 0xA4, 0x20, 0x04, 0x02]);
        let d = decode_read_reply(&r).unwrap();
        assert_eq!(d.addr_lo, 0x00FA);
        assert_eq!(d.error, 0);
        assert_eq!(d.data, vec![0, 0, 0xA4, 0x20, 0x04, 0x02]);
        let mut r = r;
        r[3] = 0xF8; // size 16, error 8
        let d = decode_read_reply(&r).unwrap();
        assert_eq!(d.error, 8);
        assert!(d.data.is_empty());
        let a = decode_ack(&[0x22, 0x00, 0x00, 0x16, 0x00]).unwrap();
        assert_eq!((a.report, a.error), (0x16, 0));
    }

    #[test]
    fn short_and_foreign_input_is_an_error() {
        assert_eq!(decode_input(&[]), Err(ProtocolError::Empty));
        assert!(matches!(
            decode_data_34(&TV2_34[..21]),
            Err(ProtocolError::Short {
                id: 0x34,
                need: 22,
                got: 21
            })
        ));
        assert!(matches!(
            decode_status(&TV2_34),
            Err(ProtocolError::UnexpectedReport {
                expected: 0x20,
                got: 0x34
            })
        ));
        assert_eq!(decode_input(&[0x3D]), Ok(InputReport::Other { id: 0x3D }));
        let mut ff = [0xFFu8; 22];
        ff[0] = 0x34;
        assert_eq!(decode_data_34(&ff), Err(ProtocolError::ExtensionNotReady));
    }
}
