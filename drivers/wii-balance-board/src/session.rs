//! The driver state machine on a report [`Transport`] (hidraw or the emulator).
//!
//! [`BoardSession::open`] runs the initialisation of the doc's §1.4/§7: status request,
//! `0x55 → 0xA400F0` and `0x00 → 0xA400FB` (each waiting for its 0x22 ack), extension id at
//! 0xA400FA (`.. .. A4 20 04 02`), the 32-byte calibration block at 0xA40020 (two 16-byte replies)
//! and 0xA40060 (2 bytes), CRC check, DRM `04 34` (continuous 0x34), LED1 on. While streaming,
//! every 0x20 status report is answered by re-sending the DRM (the board otherwise stops).

use std::time::{Duration, Instant};

use thiserror::Error;
use tracing::{debug, warn};

use crate::calibration::{Calibration, CalibrationError, Conversion};
use crate::protocol::{
    self, in_id, out_id, Buttons, DataReport, InputReport, ProtocolError, ReportMode, StatusReport,
    WriteRequest,
};
use crate::transport::{Transport, TransportError, MAX_REPORT};

/// Errors of a board session (and of any board stream).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SessionError {
    /// The link failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A request could not be encoded (e.g. a refused write).
    #[error(transparent)]
    Protocol(#[from] ProtocolError),
    /// The calibration block is unusable.
    #[error(transparent)]
    Calibration(#[from] CalibrationError),
    /// The extension id is not a Balance Board's.
    #[error("not a Balance Board: extension id {0:02X?}")]
    NotABalanceBoard([u8; 6]),
    /// The extension id stayed all 0xFF / 0x00 after every initialisation attempt.
    #[error("extension did not initialise (id {0:02X?})")]
    ExtensionNotInitialised([u8; 6]),
    /// The board did not answer a request in time.
    #[error("no reply to {0}")]
    NoReply(&'static str),
    /// A memory read was answered with an error nibble.
    #[error("read of 0x{addr:06X} failed with error {error}")]
    ReadFailed {
        /// Address read.
        addr: u32,
        /// Error nibble (7 write-only, 8 no such address).
        error: u8,
    },
    /// A memory write was acknowledged with an error.
    #[error("write to 0x{addr:06X} failed with error {error}")]
    WriteFailed {
        /// Address written.
        addr: u32,
        /// Error code of the ack.
        error: u8,
    },
    /// No data report for this long, even after re-sending the DRM.
    #[error("no data for {0:?}")]
    Stalled(Duration),
    /// This many undecodable reports in a row.
    #[error("{0} undecodable reports in a row")]
    Garbage(u32),
    /// No device to connect to.
    #[error("no board found: {0}")]
    NotFound(String),
}

/// Session settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionConfig {
    /// How long to wait for each ack or read reply.
    pub reply_timeout: Duration,
    /// Initialisation attempts while the extension id reads as all 0xFF / 0x00.
    pub init_attempts: u32,
    /// Raw → kg options (temperature compensation off by default).
    pub conversion: Conversion,
    /// LEDs to light after initialisation (bit0 = LED1, the board's only LED).
    pub leds: u8,
    /// Without data for this long, re-send the DRM (once per such gap).
    pub resend_drm_after: Duration,
    /// Without data for this long, give up ([`SessionError::Stalled`]).
    pub stall_timeout: Duration,
    /// Undecodable reports in a row before giving up ([`SessionError::Garbage`]).
    pub max_consecutive_bad: u32,
}

impl Default for SessionConfig {
    fn default() -> Self {
        Self {
            reply_timeout: Duration::from_millis(1000),
            init_attempts: 3,
            conversion: Conversion::default(),
            leds: 0x01,
            resend_drm_after: Duration::from_millis(500),
            stall_timeout: Duration::from_secs(3),
            max_consecutive_bad: 200,
        }
    }
}

/// One data report, decoded and converted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardReading {
    /// When the report was received (host clock).
    pub at: Instant,
    /// Core buttons; [`Buttons::front`] is the front button.
    pub buttons: Buttons,
    /// Raw counts, TR, BR, TL, BL.
    pub raw: [u16; 4],
    /// Kilograms after the factory calibration (no tare), TR, BR, TL, BL.
    pub kg: [f64; 4],
    /// Temperature byte (0x34 only).
    pub temperature: Option<u8>,
    /// Extension battery byte (0x34 only).
    pub battery: Option<u8>,
}

/// Counters of a session.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SessionStats {
    /// Data reports turned into readings.
    pub data_reports: u64,
    /// Status reports seen.
    pub status_reports: u64,
    /// DRM reports sent (the first one included).
    pub drm_sent: u64,
    /// Undecodable (short, garbage) reports.
    pub bad_reports: u64,
    /// Data reports whose extension bytes were all 0xFF.
    pub not_ready: u64,
    /// Reports of no use here (0x30, other ids, unsolicited replies).
    pub ignored: u64,
}

/// A live, initialised connection to one board.
pub struct BoardSession<T: Transport> {
    transport: T,
    config: SessionConfig,
    calibration: Option<Calibration>,
    extension_id: [u8; 6],
    status: Option<StatusReport>,
    streaming: bool,
    stats: SessionStats,
    consecutive_bad: u32,
    last_data: Instant,
    drm_resent_in_gap: bool,
    last_drm: Option<Instant>,
}

impl<T: Transport> BoardSession<T> {
    /// Initialises the board on `transport` and starts continuous 0x34 reporting.
    pub fn open(transport: T, config: SessionConfig) -> Result<Self, SessionError> {
        let mut s = Self {
            transport,
            config,
            calibration: None,
            extension_id: [0xFF; 6],
            status: None,
            streaming: false,
            stats: SessionStats::default(),
            consecutive_bad: 0,
            last_data: Instant::now(),
            drm_resent_in_gap: false,
            last_drm: None,
        };
        s.initialise()?;
        Ok(s)
    }

    fn initialise(&mut self) -> Result<(), SessionError> {
        // 1. Status request (optional in the doc: a missing reply is only logged).
        self.send(&protocol::encode_status_request())?;
        match self.wait_for("status request", |r| match r {
            InputReport::Status(st) => Some(Ok(*st)),
            _ => None,
        }) {
            Ok(st) if !st.extension => warn!("status report without the extension bit"),
            Ok(_) => {}
            Err(SessionError::NoReply(what)) => warn!("no reply to {what}; going on"),
            Err(e) => return Err(e),
        }

        // 2.–3. Initialise the extension without encryption, then read its id.
        let mut id = [0xFF; 6];
        for attempt in 1..=self.config.init_attempts.max(1) {
            self.write_register(protocol::REG_EXT_INIT1, &[0x55])?;
            self.write_register(protocol::REG_EXT_INIT2, &[0x00])?;
            let bytes = self.read_memory(protocol::REG_EXT_ID, 6)?;
            id.copy_from_slice(&bytes);
            if id[2..6] == protocol::BALANCE_BOARD_ID_TAIL {
                break;
            }
            if id.iter().all(|&b| b == 0xFF) || id.iter().all(|&b| b == 0) {
                warn!(attempt, "extension id {id:02X?}: not initialised yet");
                if attempt == self.config.init_attempts.max(1) {
                    return Err(SessionError::ExtensionNotInitialised(id));
                }
                continue;
            }
            return Err(SessionError::NotABalanceBoard(id));
        }
        self.extension_id = id;

        // 4. Calibration (32 bytes at 0x20 as two replies, 2 bytes at 0x60) and its CRC.
        let mut last_err = None;
        for _ in 0..self.config.init_attempts.max(1) {
            let block = self.read_memory(protocol::REG_CALIBRATION, 32)?;
            let tail = self.read_memory(protocol::REG_CALIBRATION_TAIL, 2)?;
            match Calibration::parse(&block, &tail) {
                Ok(cal) => {
                    if !cal.is_monotonic() {
                        warn!(?cal.points, "calibration points are not increasing");
                    }
                    self.calibration = Some(cal);
                    last_err = None;
                    break;
                }
                Err(e) => {
                    warn!("{e}; reading the calibration again");
                    last_err = Some(e);
                }
            }
        }
        if let Some(e) = last_err {
            return Err(e.into());
        }

        // 5. Continuous 0x34, LED on.
        self.streaming = true;
        self.send_drm()?;
        self.send(&protocol::encode_leds(self.config.leds))?;
        self.last_data = Instant::now();
        Ok(())
    }

    /// The factory calibration read at initialisation.
    pub fn calibration(&self) -> &Calibration {
        self.calibration
            .as_ref()
            .expect("a session only exists once initialised")
    }

    /// The extension id read at 0xA400FA.
    pub fn extension_id(&self) -> [u8; 6] {
        self.extension_id
    }

    /// The last status report.
    pub fn status(&self) -> Option<StatusReport> {
        self.status
    }

    /// Counters.
    pub fn stats(&self) -> SessionStats {
        self.stats
    }

    /// The transport, e.g. to close it.
    pub fn into_transport(self) -> T {
        self.transport
    }

    fn send(&mut self, report: &[u8]) -> Result<(), SessionError> {
        if report.first() == Some(&out_id::DRM) {
            self.stats.drm_sent += 1;
            self.last_drm = Some(Instant::now());
        }
        self.transport.send(report)?;
        Ok(())
    }

    fn send_drm(&mut self) -> Result<(), SessionError> {
        self.send(&protocol::encode_drm(ReportMode::Ext19, true))
    }

    /// Waits up to the reply timeout for a report that `pick` accepts; status reports and
    /// everything else are handled on the way (a status report re-sends the DRM when streaming).
    fn wait_for<R>(
        &mut self,
        what: &'static str,
        mut pick: impl FnMut(&InputReport) -> Option<Result<R, SessionError>>,
    ) -> Result<R, SessionError> {
        let deadline = Instant::now() + self.config.reply_timeout;
        let mut buf = [0u8; MAX_REPORT];
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Err(SessionError::NoReply(what));
            }
            let n = match self.transport.recv(&mut buf, deadline - now) {
                Ok(n) => n,
                Err(TransportError::Timeout) => continue,
                Err(e) => return Err(e.into()),
            };
            let report = match protocol::decode_input(&buf[..n.min(buf.len())]) {
                Ok(r) => r,
                Err(e) => {
                    self.stats.bad_reports += 1;
                    debug!("while waiting for {what}: {e}");
                    continue;
                }
            };
            if let InputReport::Status(st) = &report {
                self.on_status(*st)?;
            }
            if let Some(result) = pick(&report) {
                return result;
            }
        }
    }

    fn on_status(&mut self, st: StatusReport) -> Result<(), SessionError> {
        self.stats.status_reports += 1;
        self.status = Some(st);
        if st.battery_low {
            warn!(battery = st.battery, "board reports a low battery");
        }
        if self.streaming {
            debug!("status report: re-sending the DRM");
            self.send_drm()?;
        }
        Ok(())
    }

    /// Writes `data` (1..=16 bytes) to register space at `addr` and waits for the ack. Refuses
    /// 0xA40020–0xA4006F (the factory calibration) without sending anything.
    pub fn write_register(&mut self, addr: u32, data: &[u8]) -> Result<(), SessionError> {
        let req = WriteRequest::new(addr, data)?;
        self.send(&req.encode())?;
        self.wait_for("memory write", |r| match r {
            InputReport::Ack(a) if a.report == out_id::WRITE_MEMORY => Some(if a.error == 0 {
                Ok(())
            } else {
                Err(SessionError::WriteFailed {
                    addr,
                    error: a.error,
                })
            }),
            _ => None,
        })
    }

    /// Reads `len` bytes of register space at `addr` (replies of up to 16 bytes each). Replies
    /// for other addresses (e.g. the kernel driver's reads) are skipped.
    pub fn read_memory(&mut self, addr: u32, len: u16) -> Result<Vec<u8>, SessionError> {
        let req = protocol::encode_read(addr, len)?;
        self.send(&req)?;
        let len = usize::from(len);
        let mut out = Vec::with_capacity(len);
        while out.len() < len {
            let expected = ((addr as usize + out.len()) & 0xFFFF) as u16;
            let chunk = self.wait_for("memory read", |r| match r {
                InputReport::ReadReply(rep) if rep.error != 0 => {
                    Some(Err(SessionError::ReadFailed {
                        addr,
                        error: rep.error,
                    }))
                }
                InputReport::ReadReply(rep) if rep.addr_lo == expected => {
                    Some(Ok(rep.data.clone()))
                }
                _ => None,
            })?;
            let take = chunk.len().min(len - out.len());
            out.extend_from_slice(&chunk[..take]);
        }
        Ok(out)
    }

    /// Handles one received input report (`buf[0]` = id): a data report becomes a reading, a
    /// status report re-sends the DRM, garbage is counted and skipped until too much of it
    /// arrives in a row. Never panics on any input.
    pub fn handle_input(&mut self, buf: &[u8]) -> Result<Option<BoardReading>, SessionError> {
        self.handle_input_at(buf, Instant::now())
    }

    fn handle_input_at(
        &mut self,
        buf: &[u8],
        at: Instant,
    ) -> Result<Option<BoardReading>, SessionError> {
        match protocol::decode_input(buf) {
            Ok(InputReport::Data(d)) => {
                self.consecutive_bad = 0;
                Ok(Some(self.reading(d, at)))
            }
            Ok(InputReport::Status(st)) => {
                self.consecutive_bad = 0;
                self.on_status(st)?;
                Ok(None)
            }
            Ok(InputReport::Buttons(_)) => {
                // Core-only reports mean someone (kernel driver, power cycle) reset the mode.
                self.consecutive_bad = 0;
                self.stats.ignored += 1;
                let recent = self
                    .last_drm
                    .is_some_and(|t| t.elapsed() < Duration::from_millis(100));
                if self.streaming && !recent {
                    debug!("0x30 report while streaming: re-sending the DRM");
                    self.send_drm()?;
                }
                Ok(None)
            }
            Ok(_) => {
                self.consecutive_bad = 0;
                self.stats.ignored += 1;
                Ok(None)
            }
            Err(ProtocolError::ExtensionNotReady) => {
                self.stats.not_ready += 1;
                Ok(None)
            }
            Err(e) => {
                self.stats.bad_reports += 1;
                self.consecutive_bad += 1;
                debug!("skipping report: {e}");
                if self.consecutive_bad >= self.config.max_consecutive_bad.max(1) {
                    Err(SessionError::Garbage(self.consecutive_bad))
                } else {
                    Ok(None)
                }
            }
        }
    }

    fn reading(&mut self, d: DataReport, at: Instant) -> BoardReading {
        self.stats.data_reports += 1;
        self.last_data = at;
        self.drm_resent_in_gap = false;
        let kg = self
            .calibration()
            .convert(d.raw, d.temperature, self.config.conversion);
        BoardReading {
            at,
            buttons: d.buttons,
            raw: d.raw,
            kg,
            temperature: d.temperature,
            battery: d.battery,
        }
    }

    /// Receives and handles at most one report, waiting up to `timeout`. `Ok(None)` when nothing
    /// useful arrived; an error when the link failed, the stream stalled or only garbage came.
    pub fn poll(&mut self, timeout: Duration) -> Result<Option<BoardReading>, SessionError> {
        let mut buf = [0u8; MAX_REPORT];
        let result = match self.transport.recv(&mut buf, timeout) {
            Ok(n) => {
                let at = Instant::now();
                self.handle_input_at(&buf[..n.min(buf.len())], at)?
            }
            Err(TransportError::Timeout) => None,
            Err(e) => return Err(e.into()),
        };
        if result.is_none() {
            self.check_stall()?;
        }
        Ok(result)
    }

    /// Waits up to `timeout` for the next reading.
    pub fn next_reading(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<BoardReading>, SessionError> {
        let deadline = Instant::now() + timeout;
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            // Short slices, so that gaps are noticed (DRM re-send, stall) while waiting.
            let slice = (deadline - now).min(Duration::from_millis(20));
            if let Some(r) = self.poll(slice)? {
                return Ok(Some(r));
            }
        }
    }

    fn check_stall(&mut self) -> Result<(), SessionError> {
        let gap = self.last_data.elapsed();
        if gap >= self.config.stall_timeout {
            return Err(SessionError::Stalled(gap));
        }
        if gap >= self.config.resend_drm_after && !self.drm_resent_in_gap {
            self.drm_resent_in_gap = true;
            warn!(?gap, "no data: re-sending the DRM");
            self.send_drm()?;
        }
        Ok(())
    }
}

/// Report ids a session understands (for documentation and tests).
pub const HANDLED_INPUT_IDS: [u8; 6] = [
    in_id::STATUS,
    in_id::READ_REPLY,
    in_id::ACK,
    in_id::BUTTONS,
    in_id::DATA_32,
    in_id::DATA_34,
];
