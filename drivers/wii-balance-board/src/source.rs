//! [`BoardSource`]: a thread that owns the link to the board, stamps every sample on arrival,
//! applies calibration and tare, and sends [`BoardEvent`]s over a bounded channel. It never
//! blocks on the consumer: when the channel is full the oldest event is dropped and counted.
//! Faults end the connection with [`BoardEvent::Disconnected`]; it reconnects with capped
//! exponential backoff and streams again.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TrySendError};
use tracing::{debug, info, warn};

use crate::emulator::EmulatedBoard;
use crate::evdev_board::EvdevBoard;
use crate::hidraw::{HidrawTransport, PRODUCT_ID, VENDOR_ID};
use crate::session::{BoardSession, SessionConfig, SessionError};
use crate::tare::{normalize_address, Tare, TareAccumulator, TareConfig, TareStore};
use crate::transport::{Transport, TransportError, TransportKind};

/// One sample as a stream yields it: calibrated, not tared.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamSample {
    /// Host time of arrival.
    pub at: Instant,
    /// Device's own timestamp, if the link has one (evdev: kernel event time since the epoch).
    pub device_t: Option<Duration>,
    /// Kilograms after the factory calibration, TR, BR, TL, BL.
    pub kg: [f64; 4],
    /// Raw counts (hidraw only).
    pub raw: Option<[u16; 4]>,
    /// Temperature byte (hidraw 0x34 only).
    pub temp: Option<u8>,
    /// Extension battery byte (hidraw 0x34 only).
    pub battery: Option<u8>,
    /// Front button.
    pub button: bool,
}

/// A connected board yielding samples.
pub trait BoardStream: Send {
    /// Waits up to `timeout` for the next sample; `Ok(None)` when none came; an error is a fault
    /// that ends the connection.
    fn next_sample(&mut self, timeout: Duration) -> Result<Option<StreamSample>, SessionError>;
}

impl<T: Transport> BoardStream for BoardSession<T> {
    fn next_sample(&mut self, timeout: Duration) -> Result<Option<StreamSample>, SessionError> {
        Ok(self.next_reading(timeout)?.map(|r| StreamSample {
            at: r.at,
            device_t: None,
            kg: r.kg,
            raw: Some(r.raw),
            temp: r.temperature,
            battery: r.battery,
            button: r.buttons.front(),
        }))
    }
}

impl BoardStream for EvdevBoard {
    fn next_sample(&mut self, timeout: Duration) -> Result<Option<StreamSample>, SessionError> {
        Ok(self.next_frame(timeout)?.map(|f| StreamSample {
            at: Instant::now(),
            device_t: Some(f.time),
            kg: f.kg(),
            raw: None,
            temp: None,
            battery: None,
            button: f.button,
        }))
    }
}

/// An established connection.
pub struct Connection {
    /// The board's Bluetooth address (or another stable id).
    pub address: String,
    /// The link used.
    pub transport: TransportKind,
    /// The samples.
    pub stream: Box<dyn BoardStream>,
}

impl std::fmt::Debug for Connection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Connection")
            .field("address", &self.address)
            .field("transport", &self.transport)
            .finish()
    }
}

/// Makes connections (called again after every fault).
pub trait Connector: Send {
    /// Finds, opens and initialises a board.
    fn connect(&mut self) -> Result<Connection, SessionError>;
}

/// Which link to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TransportChoice {
    /// evdev when hid-wiimote is bound to a board, else hidraw.
    #[default]
    Auto,
    /// Always hidraw (our own protocol session; unbind hid-wiimote for a clean link).
    Hidraw,
    /// Always the kernel's input device.
    Evdev,
}

/// Where hid-wiimote's bound devices appear.
pub const WIIMOTE_DRIVER_DIR: &str = "/sys/bus/hid/drivers/wiimote";

/// True when `driver_dir` (normally [`WIIMOTE_DRIVER_DIR`]) lists a bound `xxxx:057E:0306.nnnn`
/// device that is a balance board (its `devtype` says `balanceboard`, or cannot be read).
pub fn kernel_driver_bound(driver_dir: &Path) -> bool {
    let Ok(entries) = std::fs::read_dir(driver_dir) else {
        return false;
    };
    let id = format!(":{VENDOR_ID:04X}:{PRODUCT_ID:04X}.");
    entries.flatten().any(|e| {
        let name = e.file_name().to_string_lossy().to_ascii_uppercase();
        if !name.contains(&id) {
            return false;
        }
        match std::fs::read_to_string(e.path().join("devtype")) {
            Ok(t) => t.trim() == "balanceboard",
            Err(_) => true,
        }
    })
}

/// The link [`TransportChoice::Auto`] resolves to, given the wiimote driver directory.
pub fn choose_transport(choice: TransportChoice, driver_dir: &Path) -> TransportKind {
    match choice {
        TransportChoice::Hidraw => TransportKind::Hidraw,
        TransportChoice::Evdev => TransportKind::Evdev,
        TransportChoice::Auto if kernel_driver_bound(driver_dir) => TransportKind::Evdev,
        TransportChoice::Auto => TransportKind::Hidraw,
    }
}

/// Connects to a real board through hidraw or evdev.
#[derive(Debug, Clone)]
pub struct SystemConnector {
    /// Link choice.
    pub choice: TransportChoice,
    /// Session settings (hidraw).
    pub session: SessionConfig,
    /// hid-wiimote's sysfs directory (for [`TransportChoice::Auto`]).
    pub driver_dir: PathBuf,
    /// Use this hidraw path instead of the first board found.
    pub hidraw_path: Option<String>,
    /// Use this input node instead of searching by name.
    pub evdev_path: Option<PathBuf>,
}

impl SystemConnector {
    /// Defaults with the given choice.
    pub fn new(choice: TransportChoice) -> Self {
        Self {
            choice,
            session: SessionConfig::default(),
            driver_dir: PathBuf::from(WIIMOTE_DRIVER_DIR),
            hidraw_path: None,
            evdev_path: None,
        }
    }
}

impl Connector for SystemConnector {
    fn connect(&mut self) -> Result<Connection, SessionError> {
        match choose_transport(self.choice, &self.driver_dir) {
            TransportKind::Evdev => {
                let board = match &self.evdev_path {
                    Some(p) => EvdevBoard::open(p)?,
                    None => EvdevBoard::find()?,
                };
                Ok(Connection {
                    address: board.address().to_owned(),
                    transport: TransportKind::Evdev,
                    stream: Box::new(board),
                })
            }
            _ => {
                if kernel_driver_bound(&self.driver_dir) {
                    warn!(
                        "hid-wiimote is bound to the board: it re-sends its own DRM and reads \
                         memory; unbind it (see docs/devices.md) for a clean hidraw link"
                    );
                }
                let t = HidrawTransport::open_first(self.hidraw_path.as_deref())?;
                let address = t.address();
                let session = BoardSession::open(t, self.session.clone())?;
                Ok(Connection {
                    address,
                    transport: TransportKind::Hidraw,
                    stream: Box::new(session),
                })
            }
        }
    }
}

/// Connects a [`BoardSession`] over any transport that `open` yields with its address.
pub struct TransportConnector<F> {
    kind: TransportKind,
    session: SessionConfig,
    open: F,
}

impl<F, T> TransportConnector<F>
where
    F: FnMut() -> Result<(T, String), TransportError> + Send,
    T: Transport + 'static,
{
    /// A connector that calls `open` for every attempt.
    pub fn new(kind: TransportKind, session: SessionConfig, open: F) -> Self {
        Self {
            kind,
            session,
            open,
        }
    }
}

impl<F, T> Connector for TransportConnector<F>
where
    F: FnMut() -> Result<(T, String), TransportError> + Send,
    T: Transport + 'static,
{
    fn connect(&mut self) -> Result<Connection, SessionError> {
        let (t, address) = (self.open)()?;
        let session = BoardSession::open(t, self.session.clone())?;
        Ok(Connection {
            address,
            transport: self.kind,
            stream: Box::new(session),
        })
    }
}

/// A connector to an [`EmulatedBoard`] (a clone of it becomes each connection's transport).
pub fn emulator_connector(board: EmulatedBoard, session: SessionConfig) -> impl Connector {
    TransportConnector::new(TransportKind::Emulator, session, move || {
        Ok((board.clone(), board.address()))
    })
}

/// One sample, stamped, calibrated and tared.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Host time of arrival.
    pub at: Instant,
    /// The device's own timestamp, if any.
    pub device_t: Option<Duration>,
    /// Kilograms after calibration and tare, TR, BR, TL, BL.
    pub kg: [f64; 4],
    /// Raw counts (hidraw only).
    pub raw: Option<[u16; 4]>,
    /// Temperature byte.
    pub temp: Option<u8>,
    /// Battery byte.
    pub battery: Option<u8>,
    /// Front button.
    pub button: bool,
}

/// What the source reports.
#[derive(Debug, Clone, PartialEq)]
pub enum BoardEvent {
    /// A sample.
    Sample(Sample),
    /// A board is connected and initialised.
    Connected {
        /// Its address.
        address: String,
        /// The link.
        transport: TransportKind,
    },
    /// No board (once per outage: a lost connection, or the first failed attempt).
    Disconnected {
        /// Why.
        reason: String,
    },
    /// Samples per second observed over the last rate interval.
    Rate {
        /// Hz.
        hz: f64,
    },
    /// A new tare is in force (and stored).
    Tared {
        /// The board's address.
        address: String,
        /// Offsets, TR, BR, TL, BL.
        offsets_kg: [f64; 4],
    },
    /// A tare attempt failed; the previous offsets stay.
    TareRejected {
        /// Why.
        reason: String,
    },
}

/// Source settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceConfig {
    /// Channel capacity (events).
    pub capacity: usize,
    /// First reconnection delay.
    pub backoff_initial: Duration,
    /// Longest reconnection delay.
    pub backoff_max: Duration,
    /// How often [`BoardEvent::Rate`] is sent.
    pub rate_interval: Duration,
    /// How long one read waits (bounds the reaction time to stop and tare requests).
    pub poll_timeout: Duration,
    /// Tare from the first [`TareConfig::duration`] of the first connection.
    pub tare_on_start: bool,
    /// Tare settings.
    pub tare: TareConfig,
}

impl Default for SourceConfig {
    fn default() -> Self {
        Self {
            capacity: 1024,
            backoff_initial: Duration::from_millis(250),
            backoff_max: Duration::from_secs(10),
            rate_interval: Duration::from_secs(5),
            poll_timeout: Duration::from_millis(100),
            tare_on_start: true,
            tare: TareConfig::default(),
        }
    }
}

struct Shared {
    stop: AtomicBool,
    tare: AtomicBool,
    dropped: AtomicU64,
}

/// A cloneable handle to stop the source or ask for a tare from anywhere.
#[derive(Clone)]
pub struct SourceControl {
    shared: Arc<Shared>,
}

impl SourceControl {
    /// Asks the thread to stop (it exits within about one poll timeout).
    pub fn stop(&self) {
        self.shared.stop.store(true, Ordering::SeqCst);
    }

    /// Asks for a tare over the next [`TareConfig::duration`] (the board must be empty).
    pub fn request_tare(&self) {
        self.shared.tare.store(true, Ordering::SeqCst);
    }

    /// Events dropped because the channel was full.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::SeqCst)
    }
}

/// The running source: its events and its control.
pub struct BoardSource {
    events: Receiver<BoardEvent>,
    control: SourceControl,
    thread: Option<JoinHandle<()>>,
}

impl BoardSource {
    /// Starts the thread.
    pub fn spawn(
        connector: impl Connector + 'static,
        tare_store: impl TareStore + 'static,
        config: SourceConfig,
    ) -> std::io::Result<Self> {
        let (tx, rx) = crossbeam_channel::bounded(config.capacity.max(1));
        let shared = Arc::new(Shared {
            stop: AtomicBool::new(false),
            tare: AtomicBool::new(false),
            dropped: AtomicU64::new(0),
        });
        let worker = Worker {
            connector: Box::new(connector),
            store: Box::new(tare_store),
            config,
            tx,
            own_rx: rx.clone(),
            shared: shared.clone(),
        };
        let thread = std::thread::Builder::new()
            .name("wii-balance-board".into())
            .spawn(move || worker.run())?;
        Ok(Self {
            events: rx,
            control: SourceControl { shared },
            thread: Some(thread),
        })
    }

    /// The events.
    pub fn events(&self) -> &Receiver<BoardEvent> {
        &self.events
    }

    /// A handle for stopping and taring.
    pub fn control(&self) -> SourceControl {
        self.control.clone()
    }

    /// Events dropped because the channel was full.
    pub fn dropped(&self) -> u64 {
        self.control.dropped()
    }

    /// Asks for a tare (see [`SourceControl::request_tare`]).
    pub fn request_tare(&self) {
        self.control.request_tare();
    }

    /// Stops the thread and waits for it.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.control.stop();
        if let Some(t) = self.thread.take() {
            if t.join().is_err() {
                warn!("board source thread panicked");
            }
        }
    }
}

impl Drop for BoardSource {
    fn drop(&mut self) {
        self.shutdown();
    }
}

struct Worker {
    connector: Box<dyn Connector>,
    store: Box<dyn TareStore>,
    config: SourceConfig,
    tx: Sender<BoardEvent>,
    own_rx: Receiver<BoardEvent>,
    shared: Arc<Shared>,
}

/// Sends without blocking: when full, drops the oldest queued event (counted) to make room.
/// Returns false when the consumer is gone.
fn send_drop_oldest(
    tx: &Sender<BoardEvent>,
    own_rx: &Receiver<BoardEvent>,
    dropped: &AtomicU64,
    mut ev: BoardEvent,
) -> bool {
    loop {
        match tx.try_send(ev) {
            Ok(()) => return true,
            Err(TrySendError::Disconnected(_)) => return false,
            Err(TrySendError::Full(back)) => {
                if own_rx.try_recv().is_ok() {
                    dropped.fetch_add(1, Ordering::Relaxed);
                }
                ev = back;
            }
        }
    }
}

impl Worker {
    fn stopped(&self) -> bool {
        self.shared.stop.load(Ordering::SeqCst)
    }

    fn emit(&self, ev: BoardEvent) -> bool {
        // `own_rx` keeps the channel open, so this only fails if the channel itself is gone;
        // the consumer going away is handled by `BoardSource`'s drop, which stops the thread.
        let alive = send_drop_oldest(&self.tx, &self.own_rx, &self.shared.dropped, ev);
        if !alive {
            self.shared.stop.store(true, Ordering::SeqCst);
        }
        alive
    }

    /// Sleeps up to `d`, waking early on stop.
    fn nap(&self, d: Duration) {
        let end = Instant::now() + d;
        while !self.stopped() {
            let now = Instant::now();
            if now >= end {
                break;
            }
            std::thread::sleep((end - now).min(Duration::from_millis(20)));
        }
    }

    fn run(mut self) {
        let mut backoff = self.config.backoff_initial;
        let mut announced_down = false;
        let mut first = true;
        while !self.stopped() {
            match self.connector.connect() {
                Err(e) => {
                    if !announced_down {
                        announced_down = true;
                        self.emit(BoardEvent::Disconnected {
                            reason: e.to_string(),
                        });
                    }
                    debug!(?backoff, "connection failed: {e}");
                    self.nap(backoff);
                    backoff = (backoff * 2).min(self.config.backoff_max);
                }
                Ok(conn) => {
                    backoff = self.config.backoff_initial;
                    announced_down = false;
                    let tare_now = first && self.config.tare_on_start;
                    first = false;
                    let reason = self.stream(conn, tare_now);
                    if let Some(reason) = reason {
                        announced_down = true;
                        self.emit(BoardEvent::Disconnected { reason });
                    }
                }
            }
        }
        debug!("board source stopped");
    }

    /// Streams one connection; returns the fault, or None when stopped.
    fn stream(&mut self, mut conn: Connection, tare_now: bool) -> Option<String> {
        let address = normalize_address(&conn.address);
        info!(%address, transport = %conn.transport, "board connected");
        let mut tare = match self.store.load(&address) {
            Ok(Some(t)) => t,
            Ok(None) => Tare::ZERO,
            Err(e) => {
                warn!("{e}");
                Tare::ZERO
            }
        };
        if !self.emit(BoardEvent::Connected {
            address: address.clone(),
            transport: conn.transport,
        }) {
            return None;
        }
        let mut tarer = tare_now.then(|| TareAccumulator::new(self.config.tare));
        let mut window_start = Instant::now();
        let mut window_count = 0u64;
        loop {
            if self.stopped() {
                return None;
            }
            if self.shared.tare.swap(false, Ordering::SeqCst) {
                tarer = Some(TareAccumulator::new(self.config.tare));
            }
            match conn.stream.next_sample(self.config.poll_timeout) {
                Ok(Some(s)) => {
                    if let Some(acc) = tarer.as_mut() {
                        if let Some(outcome) = acc.push(s.at, s.kg) {
                            tarer = None;
                            match outcome {
                                Ok(t) => {
                                    tare = t;
                                    if let Err(e) = self.store.save(&address, &t) {
                                        warn!("{e}");
                                    }
                                    info!(?t.offsets_kg, "tare taken");
                                    self.emit(BoardEvent::Tared {
                                        address: address.clone(),
                                        offsets_kg: t.offsets_kg,
                                    });
                                }
                                Err(e) => {
                                    warn!("tare rejected: {e}");
                                    self.emit(BoardEvent::TareRejected {
                                        reason: e.to_string(),
                                    });
                                }
                            }
                        }
                    }
                    window_count += 1;
                    self.emit(BoardEvent::Sample(Sample {
                        at: s.at,
                        device_t: s.device_t,
                        kg: tare.apply(s.kg),
                        raw: s.raw,
                        temp: s.temp,
                        battery: s.battery,
                        button: s.button,
                    }));
                }
                Ok(None) => {}
                Err(e) => {
                    warn!(%address, "board lost: {e}");
                    return Some(e.to_string());
                }
            }
            let elapsed = window_start.elapsed();
            if elapsed >= self.config.rate_interval {
                let hz = window_count as f64 / elapsed.as_secs_f64();
                self.emit(BoardEvent::Rate { hz });
                window_start = Instant::now();
                window_count = 0;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drop_oldest_keeps_the_newest_and_counts() {
        let (tx, rx) = crossbeam_channel::bounded(3);
        let dropped = AtomicU64::new(0);
        for i in 0..10 {
            assert!(send_drop_oldest(
                &tx,
                &rx,
                &dropped,
                BoardEvent::Rate { hz: f64::from(i) }
            ));
        }
        assert_eq!(dropped.load(Ordering::SeqCst), 7);
        let left: Vec<_> = rx.try_iter().collect();
        assert_eq!(
            left,
            vec![
                BoardEvent::Rate { hz: 7.0 },
                BoardEvent::Rate { hz: 8.0 },
                BoardEvent::Rate { hz: 9.0 }
            ]
        );
    }

    #[test]
    fn auto_choice_follows_the_wiimote_driver_binding() {
        let dir = tempfile::tempdir().unwrap();
        let drv = dir.path().join("wiimote");
        // No driver directory at all (module not loaded): hidraw.
        assert_eq!(
            choose_transport(TransportChoice::Auto, &drv),
            TransportKind::Hidraw
        );
        std::fs::create_dir_all(&drv).unwrap();
        std::fs::write(drv.join("bind"), "").unwrap();
        std::fs::write(drv.join("unbind"), "").unwrap();
        assert_eq!(
            choose_transport(TransportChoice::Auto, &drv),
            TransportKind::Hidraw
        );
        // A Wii Remote bound: still hidraw for the board.
        let remote = drv.join("0005:057E:0306.0001");
        std::fs::create_dir_all(&remote).unwrap();
        std::fs::write(remote.join("devtype"), "gen10\n").unwrap();
        assert_eq!(
            choose_transport(TransportChoice::Auto, &drv),
            TransportKind::Hidraw
        );
        // The board bound: evdev.
        let board = drv.join("0005:057E:0306.0002");
        std::fs::create_dir_all(&board).unwrap();
        std::fs::write(board.join("devtype"), "balanceboard\n").unwrap();
        assert_eq!(
            choose_transport(TransportChoice::Auto, &drv),
            TransportKind::Evdev
        );
        // Forced choices ignore sysfs.
        assert_eq!(
            choose_transport(TransportChoice::Hidraw, &drv),
            TransportKind::Hidraw
        );
        assert_eq!(
            choose_transport(TransportChoice::Evdev, &dir.path().join("nope")),
            TransportKind::Evdev
        );
    }

    #[test]
    fn a_bound_device_without_devtype_counts() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("0005:057e:0306.000A")).unwrap();
        assert!(kernel_driver_bound(dir.path()));
    }
}
