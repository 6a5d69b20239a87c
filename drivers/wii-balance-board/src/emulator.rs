//! An emulated Balance Board behind the [`Transport`] trait, for tests here and in the daemon.
//!
//! It speaks the protocol as the doc describes a real board and the kernel driver's effect on it:
//! register memory with the calibration block (default: the real block TV1, tail `1A 01`), an
//! extension id that reads as all 0xFF until `0x55 → 0xA400F0` and `0x00 → 0xA400FB`, acks for
//! writes (writes into 0xA40020–0xA4006F are refused and recorded), status reports with a battery
//! level, 0x32/0x34 data reports from a load source (kg TR, BR, TL, BL through the inverse
//! calibration), and after every status report the mode falls back to 0x30 until the host sends
//! the DRM again. Faults can be injected: garbage, short and all-0xFF reports, unsolicited
//! status, drop-outs for a while or for ever.
//!
//! `EmulatedBoard` is a cheap handle: clones share one board, so a test keeps one clone to steer
//! and inspect while a driver owns another as its transport.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use crate::calibration::Calibration;
use crate::protocol::{self, in_id, out_id, Buttons, StatusReport, BUTTON_A};
use crate::transport::{Transport, TransportError};

/// A source of loads: `(data report index, time since the board was created) → kg`.
pub type LoadFn = Box<dyn FnMut(u64, Duration) -> [f64; 4] + Send>;

/// How fast data reports come out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    /// At this rate on the host's clock (`recv` sleeps until the next report is due).
    RealTime {
        /// Reports per second.
        hz: f64,
    },
    /// One report per `recv`, immediately.
    Unpaced,
}

/// A fault to inject.
#[derive(Debug, Clone, PartialEq)]
pub enum Fault {
    /// This exact byte sequence as an input report.
    Garbage(Vec<u8>),
    /// A truncated 0x34 report (9 bytes).
    Short,
    /// A 0x34 report whose extension bytes are all 0xFF.
    AllFf,
    /// An unsolicited status report (the mode then falls back to 0x30).
    Status,
    /// The board goes away for this long, then comes back powered up afresh (not initialised,
    /// mode 0x30).
    Disconnect(Duration),
    /// The board goes away and never comes back.
    DisconnectForever,
}

/// An output report the emulator received, decoded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum HostCommand {
    /// 0x11, LED bits (bit0 = LED1).
    Leds(u8),
    /// 0x12.
    Drm {
        /// Flag 0x04.
        continuous: bool,
        /// Mode id.
        mode: u8,
    },
    /// 0x15.
    StatusRequest,
    /// 0x16 (register space).
    Write {
        /// Start address.
        addr: u32,
        /// Data.
        data: Vec<u8>,
    },
    /// 0x17 (register space).
    Read {
        /// Start address.
        addr: u32,
        /// Length.
        len: u16,
    },
    /// Anything else, as sent.
    Unknown(Vec<u8>),
}

/// Emulator settings.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// Calibration in register memory (its CRC is stored as given).
    pub calibration: Calibration,
    /// Extension id at 0xA400FA once initialised.
    pub extension_id: [u8; 6],
    /// Battery byte of status reports.
    pub battery: u8,
    /// Battery byte of 0x34 reports.
    pub ext_battery: u8,
    /// Temperature byte of 0x34 reports.
    pub temperature: u8,
    /// Report pacing.
    pub pacing: Pacing,
    /// Bluetooth address this board claims.
    pub address: String,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            calibration: Calibration::tv1(),
            extension_id: [0x00, 0x00, 0xA4, 0x20, 0x04, 0x02],
            battery: 0xD5,
            ext_battery: 0x98,
            temperature: 0x19,
            pacing: Pacing::RealTime { hz: 100.0 },
            address: "00:1F:C5:00:00:01".into(),
        }
    }
}

enum Outage {
    Until(Instant),
    Forever,
}

struct State {
    config: EmulatorConfig,
    memory: [u8; 256],
    init_step: u8,
    mode: u8,
    continuous: bool,
    leds: u8,
    button: bool,
    queue: VecDeque<Vec<u8>>,
    log: Vec<HostCommand>,
    protected_writes: Vec<(u32, Vec<u8>)>,
    loads: LoadFn,
    created: Instant,
    next_due: Instant,
    data_sent: u64,
    scheduled: Vec<(u64, Fault)>,
    outage: Option<Outage>,
    outages: u32,
    silent: bool,
}

impl State {
    fn power_up(&mut self) {
        self.init_step = 0;
        self.mode = in_id::BUTTONS;
        self.continuous = false;
        self.leds = 0;
        self.queue.clear();
    }

    fn extension_ready(&self) -> bool {
        self.init_step >= 2
    }

    fn read_byte(&self, lo: u8) -> u8 {
        if (0xFA..=0xFF).contains(&lo) {
            if self.extension_ready() {
                self.config.extension_id[usize::from(lo - 0xFA)]
            } else {
                0xFF
            }
        } else {
            self.memory[usize::from(lo)]
        }
    }

    fn status(&self) -> Vec<u8> {
        protocol::encode_status(&StatusReport {
            buttons: self.buttons(),
            leds: self.leds,
            battery_low: self.config.battery < 0x20,
            extension: true,
            battery: self.config.battery,
        })
        .to_vec()
    }

    fn buttons(&self) -> Buttons {
        Buttons(if self.button { BUTTON_A } else { 0 })
    }

    /// A status report goes out; like the real board with hid-wiimote's logic, the data
    /// reporting falls back to core buttons until the host sends the DRM again.
    fn push_status(&mut self) {
        let s = self.status();
        self.queue.push_back(s);
        self.mode = in_id::BUTTONS;
        self.continuous = false;
    }

    fn start_outage(&mut self, outage: Outage) {
        self.outage = Some(outage);
        self.outages += 1;
        self.power_up();
    }

    fn apply(&mut self, fault: Fault) {
        match fault {
            Fault::Garbage(bytes) => self.queue.push_back(bytes),
            Fault::Short => {
                let full = protocol::encode_data_34(self.buttons(), [0x1234; 4], 0x19, 0x98);
                self.queue.push_back(full[..9].to_vec());
            }
            Fault::AllFf => {
                let mut r = vec![0xFF; 22];
                r[0] = in_id::DATA_34;
                r[1] = 0;
                r[2] = 0;
                self.queue.push_back(r);
            }
            Fault::Status => self.push_status(),
            Fault::Disconnect(d) => self.start_outage(Outage::Until(Instant::now() + d)),
            Fault::DisconnectForever => self.start_outage(Outage::Forever),
        }
    }

    /// Ends a finished outage; errors while one lasts.
    fn check_link(&mut self, now: Instant) -> Result<(), TransportError> {
        match self.outage {
            Some(Outage::Forever) => Err(TransportError::Disconnected(
                "emulated board is gone".into(),
            )),
            Some(Outage::Until(t)) if now < t => {
                Err(TransportError::Disconnected("emulated drop-out".into()))
            }
            Some(Outage::Until(_)) => {
                self.outage = None;
                Ok(())
            }
            None => Ok(()),
        }
    }

    fn streaming(&self) -> bool {
        self.mode == in_id::DATA_32 || self.mode == in_id::DATA_34
    }

    fn data_report(&mut self, now: Instant) -> Vec<u8> {
        let kg = (self.loads)(self.data_sent, now.saturating_duration_since(self.created));
        let raw = self.config.calibration.to_raw(kg);
        self.data_sent += 1;
        if self.mode == in_id::DATA_32 {
            protocol::encode_data_32(self.buttons(), raw).to_vec()
        } else {
            protocol::encode_data_34(
                self.buttons(),
                raw,
                self.config.temperature,
                self.config.ext_battery,
            )
            .to_vec()
        }
    }

    /// The next report if one is ready, else the instant to look again.
    fn produce(
        &mut self,
        now: Instant,
    ) -> Result<Result<Vec<u8>, Option<Instant>>, TransportError> {
        self.check_link(now)?;
        // Faults scheduled at this data report index.
        let due: Vec<Fault> = {
            let (now_faults, later): (Vec<_>, Vec<_>) = std::mem::take(&mut self.scheduled)
                .into_iter()
                .partition(|(at, _)| *at <= self.data_sent);
            self.scheduled = later;
            now_faults.into_iter().map(|(_, f)| f).collect()
        };
        for f in due {
            self.apply(f);
        }
        self.check_link(now)?;
        if let Some(r) = self.queue.pop_front() {
            return Ok(Ok(r));
        }
        if !self.streaming() || self.silent {
            return Ok(Err(None));
        }
        match self.config.pacing {
            Pacing::Unpaced => Ok(Ok(self.data_report(now))),
            Pacing::RealTime { hz } => {
                let period = Duration::from_secs_f64(1.0 / hz.max(0.001));
                if now >= self.next_due {
                    // Keep the schedule, but do not burst after a long pause.
                    self.next_due = if now - self.next_due > period * 4 {
                        now + period
                    } else {
                        self.next_due + period
                    };
                    Ok(Ok(self.data_report(now)))
                } else {
                    Ok(Err(Some(self.next_due)))
                }
            }
        }
    }

    fn handle_output(&mut self, report: &[u8]) {
        let cmd = match report {
            [out_id::LEDS, flags, ..] => HostCommand::Leds(flags >> 4),
            [out_id::DRM, flags, mode, ..] => HostCommand::Drm {
                continuous: flags & 0x04 != 0,
                mode: *mode,
            },
            [out_id::STATUS_REQUEST, _, ..] => HostCommand::StatusRequest,
            [out_id::WRITE_MEMORY, _, a2, a1, a0, len, data @ ..] if data.len() >= 16 => {
                HostCommand::Write {
                    addr: u32::from_be_bytes([0, *a2, *a1, *a0]),
                    data: data[..usize::from(*len).min(16)].to_vec(),
                }
            }
            [out_id::READ_MEMORY, _, a2, a1, a0, l1, l0, ..] => HostCommand::Read {
                addr: u32::from_be_bytes([0, *a2, *a1, *a0]),
                len: u16::from_be_bytes([*l1, *l0]),
            },
            other => HostCommand::Unknown(other.to_vec()),
        };
        self.log.push(cmd.clone());
        match cmd {
            HostCommand::Leds(l) => self.leds = l & 0x0F,
            HostCommand::Drm { continuous, mode } => {
                if matches!(mode, in_id::BUTTONS | in_id::DATA_32 | in_id::DATA_34) {
                    self.mode = mode;
                    self.continuous = continuous;
                    self.next_due = Instant::now();
                }
            }
            HostCommand::StatusRequest => self.push_status(),
            HostCommand::Write { addr, data } => self.write(addr, &data),
            HostCommand::Read { addr, len } => self.read(addr, len),
            HostCommand::Unknown(_) => {}
        }
    }

    fn write(&mut self, addr: u32, data: &[u8]) {
        let b = self.buttons();
        if protocol::touches_protected(addr, data.len()) {
            self.protected_writes.push((addr, data.to_vec()));
            self.queue
                .push_back(protocol::encode_ack(b, out_id::WRITE_MEMORY, 0x08).to_vec());
            return;
        }
        if addr >> 8 == 0xA400 && data.len() == 1 {
            match (addr & 0xFF, data[0], self.init_step) {
                (0xF0, 0x55, _) => self.init_step = 1,
                (0xFB, 0x00, 1) => self.init_step = 2,
                _ => {}
            }
        }
        if addr >> 8 == 0xA400 {
            for (i, &d) in data.iter().enumerate() {
                let lo = (addr as usize & 0xFF) + i;
                if lo < 0xF0 {
                    self.memory[lo] = d;
                }
            }
        }
        self.queue
            .push_back(protocol::encode_ack(b, out_id::WRITE_MEMORY, 0).to_vec());
    }

    fn read(&mut self, addr: u32, len: u16) {
        let b = self.buttons();
        let lo = addr & 0xFFFF;
        if addr >> 8 != 0xA400 || len == 0 || (addr & 0xFF) + u32::from(len) > 0x100 {
            self.queue
                .push_back(protocol::encode_read_reply(b, 0x08, lo as u16, &[0]).to_vec());
            return;
        }
        let mut offset = 0u32;
        while offset < u32::from(len) {
            let n = (u32::from(len) - offset).min(16);
            let start = (addr & 0xFF) + offset;
            let data: Vec<u8> = (start..start + n)
                .map(|a| self.read_byte(a as u8))
                .collect();
            self.queue.push_back(
                protocol::encode_read_reply(b, 0, ((lo + offset) & 0xFFFF) as u16, &data).to_vec(),
            );
            offset += n;
        }
    }
}

/// An emulated board (a shared handle: clones are the same board).
#[derive(Clone)]
pub struct EmulatedBoard {
    state: Arc<Mutex<State>>,
}

impl std::fmt::Debug for EmulatedBoard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let st = self.lock();
        f.debug_struct("EmulatedBoard")
            .field("address", &st.config.address)
            .field("mode", &st.mode)
            .field("data_sent", &st.data_sent)
            .finish()
    }
}

impl EmulatedBoard {
    /// A board whose loads come from `loads(report index, time since creation)`.
    pub fn new(
        config: EmulatorConfig,
        loads: impl FnMut(u64, Duration) -> [f64; 4] + Send + 'static,
    ) -> Self {
        let mut memory = [0u8; 256];
        let (block, tail) = config.calibration.to_bytes();
        memory[0x20..0x40].copy_from_slice(&block);
        memory[0x60..0x62].copy_from_slice(&tail);
        let now = Instant::now();
        let mut st = State {
            config,
            memory,
            init_step: 0,
            mode: in_id::BUTTONS,
            continuous: false,
            leds: 0,
            button: false,
            queue: VecDeque::new(),
            log: Vec::new(),
            protected_writes: Vec::new(),
            loads: Box::new(loads),
            created: now,
            next_due: now,
            data_sent: 0,
            scheduled: Vec::new(),
            outage: None,
            outages: 0,
            silent: false,
        };
        st.power_up();
        Self {
            state: Arc::new(Mutex::new(st)),
        }
    }

    /// A board with a constant load.
    pub fn constant(config: EmulatorConfig, kg: [f64; 4]) -> Self {
        Self::new(config, move |_, _| kg)
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic elsewhere while holding the lock must not take the emulator down with it.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The Bluetooth address the board claims.
    pub fn address(&self) -> String {
        self.lock().config.address.clone()
    }

    /// Replaces the load source (the report index keeps counting).
    pub fn set_loads(&self, loads: impl FnMut(u64, Duration) -> [f64; 4] + Send + 'static) {
        self.lock().loads = Box::new(loads);
    }

    /// Presses or releases the front button.
    pub fn set_button(&self, down: bool) {
        self.lock().button = down;
    }

    /// Stops (or resumes) data reports while still answering requests: the "connected but no
    /// weights" failure users report (xwiimote#84).
    pub fn set_silent(&self, silent: bool) {
        self.lock().silent = silent;
    }

    /// Sets the battery bytes of status and 0x34 reports.
    pub fn set_battery(&self, status: u8, ext: u8) {
        let mut st = self.lock();
        st.config.battery = status;
        st.config.ext_battery = ext;
    }

    /// Injects a fault at the next `recv`.
    pub fn inject(&self, fault: Fault) {
        self.inject_after(0, fault);
    }

    /// Injects a fault once `reports` more data reports have been sent.
    pub fn inject_after(&self, reports: u64, fault: Fault) {
        let mut st = self.lock();
        let at = st.data_sent + reports;
        st.scheduled.push((at, fault));
    }

    /// Every output report received so far, decoded, in order.
    pub fn log(&self) -> Vec<HostCommand> {
        self.lock().log.clone()
    }

    /// Forgets the log.
    pub fn clear_log(&self) {
        self.lock().log.clear();
    }

    /// Refused writes into 0xA40020–0xA4006F (should stay empty).
    pub fn protected_writes(&self) -> Vec<(u32, Vec<u8>)> {
        self.lock().protected_writes.clone()
    }

    /// Current data reporting mode and continuous flag.
    pub fn mode(&self) -> (u8, bool) {
        let st = self.lock();
        (st.mode, st.continuous)
    }

    /// Data reports sent so far.
    pub fn data_reports_sent(&self) -> u64 {
        self.lock().data_sent
    }

    /// Drop-outs so far.
    pub fn outages(&self) -> u32 {
        self.lock().outages
    }

    /// Register memory 0xA40000..=0xA400FF as the board would answer reads now.
    pub fn register_page(&self) -> [u8; 256] {
        let st = self.lock();
        std::array::from_fn(|i| st.read_byte(i as u8))
    }
}

impl Transport for EmulatedBoard {
    fn send(&mut self, report: &[u8]) -> Result<(), TransportError> {
        let mut st = self.lock();
        st.check_link(Instant::now())?;
        st.handle_output(report);
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            let now = Instant::now();
            let wake = match self.lock().produce(now)? {
                Ok(report) => {
                    let n = report.len().min(buf.len());
                    buf[..n].copy_from_slice(&report[..n]);
                    return Ok(n);
                }
                Err(wake) => wake,
            };
            let now = Instant::now();
            if now >= deadline {
                return Err(TransportError::Timeout);
            }
            // Sleep until the next report is due, but look again every 5 ms for injected faults.
            let mut nap = (deadline - now).min(Duration::from_millis(5));
            if let Some(w) = wake {
                nap = nap.min(w.saturating_duration_since(now));
            }
            std::thread::sleep(nap);
        }
    }
}
