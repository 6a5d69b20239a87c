//! The safe wrapper: one OS thread owns the libfreenect context and device, pumps events and
//! hands frames and accelerometer samples over a bounded channel.

use std::os::raw::{c_int, c_void};
use std::path::PathBuf;
use std::ptr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex};

use crossbeam_channel::{bounded, unbounded, Receiver, RecvTimeoutError, Sender};

use crate::accel::AxisMap;
use crate::depth::{FRAME_BYTES, HEIGHT, PIXELS, WIDTH};
use crate::ffi;

/// Which libfreenect the process has loaded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// The USB library (`libfreenect.so.0.5`).
    Hardware,
    /// Debian's fakenect (`/usr/lib/x86_64-linux-gnu/fakenect/libfreenect.so.0.5`), which plays
    /// the recording in `$FAKENECT_PATH`. Recognised by the absence of a symbol only the real
    /// library exports ([`ffi::REAL_ONLY_PROBE_SYMBOL`]), looked up with `dlsym`.
    Fakenect,
}

impl Backend {
    /// The name users see: `libfreenect` or `fakenect`.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Hardware => "libfreenect",
            Backend::Fakenect => "fakenect",
        }
    }
}

/// The backend linked into this process.
pub fn backend() -> Backend {
    if ffi::symbol_loaded(ffi::REAL_ONLY_PROBE_SYMBOL) {
        Backend::Hardware
    } else {
        Backend::Fakenect
    }
}

/// One 11-bit depth frame, 640×480, row-major, raw disparity (2047 = no value).
#[derive(Clone)]
pub struct DepthFrame {
    /// The device's frame timestamp (the `uint32` passed to the depth callback).
    pub device_timestamp: u32,
    /// Host monotonic time at which the callback ran.
    pub host_time: Instant,
    /// Frame counter since the driver started (across reconnections).
    pub seq: u64,
    /// `WIDTH * HEIGHT` raw values.
    pub raw: Vec<u16>,
}

impl DepthFrame {
    pub const WIDTH: usize = WIDTH;
    pub const HEIGHT: usize = HEIGHT;

    /// Raw value at column `u`, row `v`.
    pub fn get(&self, u: usize, v: usize) -> u16 {
        self.raw[v * WIDTH + u]
    }
}

impl std::fmt::Debug for DepthFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DepthFrame")
            .field("device_timestamp", &self.device_timestamp)
            .field("seq", &self.seq)
            .field("pixels", &self.raw.len())
            .finish()
    }
}

/// Tilt motor status (`freenect_tilt_status_code`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TiltStatus {
    Stopped,
    Limit,
    Moving,
    Other(i32),
}

impl TiltStatus {
    fn from_raw(v: c_int) -> Self {
        match v {
            0 => TiltStatus::Stopped,
            1 => TiltStatus::Limit,
            4 => TiltStatus::Moving,
            o => TiltStatus::Other(o),
        }
    }
}

/// One accelerometer/tilt reading.
#[derive(Debug, Clone, PartialEq)]
pub struct AccelSample {
    /// Host monotonic time of the reading.
    pub host_time: Instant,
    /// Gravity in the recording format's camera frame, m/s², pointing down (level ≈ [0, −9.81, 0]),
    /// after [`Config::accel_axes`]. `None` when unavailable: `freenect_update_tilt_state`
    /// failed (no motor subdevice, e.g. model 1473 / K4W) or the state is all zero (fakenect
    /// before the first `a` record; a real sensor at rest never reads exactly 0 on all axes).
    pub mps2: Option<[f64; 3]>,
    /// The raw counts as libfreenect reported them, in freenect's axes.
    pub raw_counts: Option<[i16; 3]>,
    /// Motor angle from `freenect_get_tilt_degs` (raw / 2).
    pub tilt_degs: Option<f64>,
    pub tilt_status: Option<TiltStatus>,
    /// The device timestamp of the last depth frame before this reading.
    pub last_depth_timestamp: Option<u32>,
}

/// Why the driver is not (or no longer) streaming.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DisconnectReason {
    /// `freenect_num_devices` was 0, or (fakenect) `$FAKENECT_PATH/INDEX.txt` does not exist.
    NoDevice,
    /// A libfreenect call failed while connecting.
    OpenFailed { call: &'static str, code: i32 },
    /// `freenect_process_events_timeout` returned an error while streaming (camera unplugged,
    /// libusb error).
    ProcessEvents { code: i32 },
    /// No depth frame for [`Config::stall_timeout`] (hardware only).
    Stalled { after: Duration },
}

impl std::fmt::Display for DisconnectReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DisconnectReason::NoDevice => write!(f, "no Kinect found"),
            DisconnectReason::OpenFailed { call, code } => write!(f, "{call} failed ({code})"),
            DisconnectReason::ProcessEvents { code } => {
                write!(f, "freenect_process_events_timeout failed ({code})")
            }
            DisconnectReason::Stalled { after } => write!(f, "no depth frame for {after:?}"),
        }
    }
}

/// What the driver thread reports.
#[derive(Debug, Clone)]
pub enum Event {
    /// The device was opened and depth streaming started (also after a reconnection).
    Connected {
        backend: Backend,
        attempt: u64,
    },
    DepthFrame(DepthFrame),
    Accel(AccelSample),
    /// The camera is not available; the driver keeps retrying with backoff. Sent once per
    /// transition, not once per failed retry.
    Disconnected {
        reason: DisconnectReason,
    },
    /// fakenect reached the end of its recording (`process_events` returned −1). Debian 0.5.3
    /// plays once and its state cannot be rewound in-process, so the driver thread ends after
    /// this event and the channel closes.
    EndOfStream,
}

/// LED states (`freenect_led_options`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Led {
    Off = 0,
    Green = 1,
    Red = 2,
    Yellow = 3,
    BlinkGreen = 4,
    BlinkRedYellow = 6,
}

/// Driver settings.
#[derive(Debug, Clone)]
pub struct Config {
    /// Device index for `freenect_open_device`.
    pub index: u32,
    /// Capacity of the event channel; when full, the oldest event is dropped (and counted).
    pub queue_capacity: usize,
    /// Timeout passed to `freenect_process_events_timeout` (fakenect ignores it).
    pub poll_timeout: Duration,
    /// Read the accelerometer after every N-th depth frame (0 = never). Each read is a blocking
    /// USB control transfer on hardware.
    pub accel_every_frames: u32,
    /// freenect axes → camera frame (see [`crate::accel`]).
    pub accel_axes: AxisMap,
    /// First and maximum delay between reconnection attempts (doubling).
    pub reconnect_min: Duration,
    pub reconnect_max: Duration,
    /// Declare the camera gone after this long without a depth frame (hardware only, since
    /// fakenect sleeps inside `process_events` to reproduce the recording's gaps).
    pub stall_timeout: Option<Duration>,
    /// Ask for the motor subdevice too (tilt, LED, accelerometer). If opening with it fails, the
    /// driver retries with the camera only.
    pub motor: bool,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            index: 0,
            queue_capacity: 8,
            poll_timeout: Duration::from_millis(20),
            accel_every_frames: 3,
            accel_axes: AxisMap::IDENTITY,
            reconnect_min: Duration::from_millis(250),
            reconnect_max: Duration::from_secs(5),
            stall_timeout: Some(Duration::from_secs(3)),
            motor: true,
        }
    }
}

/// Errors of the control calls.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("the Kinect is not connected")]
    NotConnected,
    #[error("{call} failed ({code})")]
    Freenect { call: &'static str, code: i32 },
    #[error("the driver thread is gone")]
    ThreadGone,
    #[error("cannot start the driver thread: {0}")]
    Spawn(#[from] std::io::Error),
    #[error("the driver thread panicked")]
    Panicked,
}

/// Counters shared with the driver thread.
#[derive(Debug, Default)]
pub struct Stats {
    pub frames: AtomicU64,
    pub dropped: AtomicU64,
    pub connects: AtomicU64,
}

enum Command {
    Tilt(f64, Sender<Result<(), Error>>),
    Led(Led, Sender<Result<(), Error>>),
}

/// The queue between the driver thread and its consumer: bounded for data (frames and
/// accelerometer readings: the oldest is dropped when full, and counted), never dropping a state
/// event (`Connected`, `Disconnected`, `EndOfStream`), and in order.
struct EventQueue {
    inner: Mutex<QueueState>,
    ready: Condvar,
    capacity: usize,
}

struct QueueState {
    events: VecDeque<Event>,
    /// The driver thread has ended: nothing more will come.
    closed: bool,
}

/// Why [`Kinect::recv_timeout`] returned no event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecvError {
    Timeout,
    /// The driver thread has ended and every event was received.
    Closed,
}

fn is_data(e: &Event) -> bool {
    matches!(e, Event::DepthFrame(_) | Event::Accel(_))
}

impl EventQueue {
    fn new(capacity: usize) -> EventQueue {
        EventQueue {
            inner: Mutex::new(QueueState {
                events: VecDeque::new(),
                closed: false,
            }),
            ready: Condvar::new(),
            capacity: capacity.max(1),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, QueueState> {
        // a panic while holding the lock cannot leave the deque inconsistent: keep going
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Queues `ev`; when the data events fill the capacity, the oldest data event goes.
    /// Returns whether one was dropped.
    fn push(&self, ev: Event) -> bool {
        let mut q = self.lock();
        let mut dropped = false;
        if is_data(&ev) && q.events.iter().filter(|e| is_data(e)).count() >= self.capacity {
            if let Some(i) = q.events.iter().position(is_data) {
                q.events.remove(i);
                dropped = true;
            }
        }
        q.events.push_back(ev);
        drop(q);
        self.ready.notify_one();
        dropped
    }

    fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }

    fn recv_timeout(&self, timeout: Duration) -> Result<Event, RecvError> {
        let deadline = Instant::now() + timeout;
        let mut q = self.lock();
        loop {
            if let Some(e) = q.events.pop_front() {
                return Ok(e);
            }
            if q.closed {
                return Err(RecvError::Closed);
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(RecvError::Timeout);
            }
            q = self
                .ready
                .wait_timeout(q, deadline - now)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    fn drain(&self) -> Vec<Event> {
        self.lock().events.drain(..).collect()
    }
}

/// A running Kinect v1 driver. Dropping it shuts the thread down cleanly.
pub struct Kinect {
    events: Arc<EventQueue>,
    commands: Sender<Command>,
    stop: Arc<AtomicBool>,
    stats: Arc<Stats>,
    thread: Option<JoinHandle<()>>,
}

impl Kinect {
    /// Starts the driver for device `index` with default settings. Returns at once; a missing
    /// camera is reported as [`Event::Disconnected`] and retried.
    pub fn open(index: u32) -> Result<Kinect, Error> {
        Self::open_with(Config {
            index,
            ..Config::default()
        })
    }

    /// [`Kinect::open`] with index 0.
    pub fn open_first() -> Result<Kinect, Error> {
        Self::open(0)
    }

    pub fn open_with(config: Config) -> Result<Kinect, Error> {
        let queue = Arc::new(EventQueue::new(config.queue_capacity));
        let (ctx, crx) = unbounded();
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(Stats::default());
        let sink = Sink {
            queue: queue.clone(),
            stats: stats.clone(),
        };
        let st = stop.clone();
        let thread = std::thread::Builder::new()
            .name("kinect-v1".into())
            .spawn(move || Pump::new(config, sink, crx, st).run())?;
        Ok(Kinect {
            events: queue,
            commands: ctx,
            stop,
            stats,
            thread: Some(thread),
        })
    }

    /// The next event, in the order the driver sent them, waiting at most `timeout`.
    /// [`RecvError::Closed`] once the driver thread has stopped and everything was received.
    pub fn recv_timeout(&self, timeout: Duration) -> Result<Event, RecvError> {
        self.events.recv_timeout(timeout)
    }

    /// Every event queued now, without waiting.
    pub fn drain(&self) -> Vec<Event> {
        self.events.drain()
    }

    /// Frames received, events dropped because the queue was full, successful connections.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// Whether the driver thread is still running (it ends after [`Event::EndOfStream`] or
    /// [`Kinect::shutdown`]).
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }

    /// Tilt the motor (libfreenect clamps to ±31°).
    pub fn set_tilt_degs(&self, degs: f64) -> Result<(), Error> {
        self.command(|r| Command::Tilt(degs, r))
    }

    pub fn set_led(&self, led: Led) -> Result<(), Error> {
        self.command(|r| Command::Led(led, r))
    }

    fn command(
        &self,
        make: impl FnOnce(Sender<Result<(), Error>>) -> Command,
    ) -> Result<(), Error> {
        let (rtx, rrx) = bounded(1);
        self.commands
            .send(make(rtx))
            .map_err(|_| Error::ThreadGone)?;
        rrx.recv_timeout(Duration::from_secs(5))
            .map_err(|_| Error::ThreadGone)?
    }

    /// Stops depth, closes the device, shuts the context down and joins the thread.
    pub fn shutdown(mut self) -> Result<(), Error> {
        self.stop_and_join()
    }

    fn stop_and_join(&mut self) -> Result<(), Error> {
        self.stop.store(true, Ordering::SeqCst);
        match self.thread.take() {
            Some(t) => t.join().map_err(|_| Error::Panicked),
            None => Ok(()),
        }
    }
}

impl Drop for Kinect {
    fn drop(&mut self) {
        let _ = self.stop_and_join();
    }
}

/// The sending side: never blocks; drops the oldest data event when full (see [`EventQueue`]).
struct Sink {
    queue: Arc<EventQueue>,
    stats: Arc<Stats>,
}

impl Sink {
    fn push(&self, ev: Event) {
        if self.queue.push(ev) {
            self.stats.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

impl Drop for Sink {
    /// The pump owns the sink: when it ends, the consumer learns that nothing more will come.
    fn drop(&mut self) {
        self.queue.close();
    }
}

/// State reachable from the depth callback through `freenect_set_user`.
struct CallbackState {
    sink: *const Sink,
    stats: *const Stats,
    bytes: usize,
    seq: u64,
    last_timestamp: Option<u32>,
    last_frame: Instant,
    frames_since_accel: u32,
}

unsafe extern "C" fn depth_callback(dev: *mut ffi::freenect_device, data: *mut c_void, ts: u32) {
    let _ = std::panic::catch_unwind(|| {
        // SAFETY: the user pointer is the CallbackState the pump set before starting depth; it
        // lives until after the device is closed, and callbacks only run on the pump thread
        // inside freenect_process_events_timeout.
        let st = unsafe { (ffi::freenect_get_user(dev) as *mut CallbackState).as_mut() };
        let Some(st) = st else { return };
        if data.is_null() {
            return;
        }
        let host_time = Instant::now();
        let mut raw = vec![0u16; PIXELS];
        let n = st.bytes.min(FRAME_BYTES);
        // SAFETY: libfreenect passes a buffer of the mode's `bytes` (614400); fakenect's pointer
        // may be unaligned (it points just past the PGM header), so copy bytes, not u16s.
        unsafe { ptr::copy_nonoverlapping(data as *const u8, raw.as_mut_ptr() as *mut u8, n) };
        if cfg!(target_endian = "big") {
            for v in &mut raw {
                *v = u16::from_le(*v);
            }
        }
        let seq = st.seq;
        st.seq += 1;
        st.last_timestamp = Some(ts);
        st.last_frame = host_time;
        st.frames_since_accel += 1;
        // SAFETY: as above, both outlive the session.
        let (sink, stats) = unsafe { (&*st.sink, &*st.stats) };
        stats.frames.fetch_add(1, Ordering::Relaxed);
        sink.push(Event::DepthFrame(DepthFrame {
            device_timestamp: ts,
            host_time,
            seq,
            raw,
        }));
    });
}

/// An open context + device. Dropping it stops depth, closes and shuts down.
struct Session {
    ctx: *mut ffi::freenect_context,
    dev: *mut ffi::freenect_device,
    depth_started: bool,
    cb: Box<CallbackState>,
    motor: bool,
}

impl Drop for Session {
    fn drop(&mut self) {
        // SAFETY: ctx/dev came from freenect_init/open_device on this thread and are released once.
        unsafe {
            if !self.dev.is_null() {
                if self.depth_started {
                    ffi::freenect_stop_depth(self.dev);
                }
                ffi::freenect_set_depth_callback(self.dev, None);
                ffi::freenect_close_device(self.dev);
            }
            if !self.ctx.is_null() {
                ffi::freenect_shutdown(self.ctx);
            }
        }
    }
}

enum SessionEnd {
    Stopped,
    Lost(DisconnectReason),
    EndOfStream,
}

struct Pump {
    config: Config,
    sink: Sink,
    commands: Receiver<Command>,
    stop: Arc<AtomicBool>,
    backend: Backend,
    seq: u64,
}

impl Pump {
    fn new(config: Config, sink: Sink, commands: Receiver<Command>, stop: Arc<AtomicBool>) -> Self {
        Pump {
            config,
            sink,
            commands,
            stop,
            backend: backend(),
            seq: 0,
        }
    }

    fn run(mut self) {
        let mut backoff = self.config.reconnect_min;
        let mut connected_before: Option<bool> = None; // None: no attempt yet
        let mut attempt = 0u64;
        while !self.stop.load(Ordering::SeqCst) {
            attempt += 1;
            match self.connect() {
                Ok(mut session) => {
                    backoff = self.config.reconnect_min;
                    self.sink.stats.connects.fetch_add(1, Ordering::Relaxed);
                    tracing::info!(backend = ?self.backend, attempt, "kinect connected");
                    self.sink.push(Event::Connected {
                        backend: self.backend,
                        attempt,
                    });
                    let end = self.stream(&mut session);
                    self.seq = session.cb.seq;
                    drop(session);
                    match end {
                        SessionEnd::Stopped => return,
                        SessionEnd::EndOfStream => {
                            tracing::info!("fakenect: end of recording");
                            self.sink.push(Event::EndOfStream);
                            return;
                        }
                        SessionEnd::Lost(reason) => {
                            tracing::warn!(%reason, "kinect lost");
                            self.sink.push(Event::Disconnected { reason });
                            connected_before = Some(false);
                        }
                    }
                }
                Err(reason) => {
                    if connected_before != Some(false) {
                        tracing::warn!(%reason, "kinect unavailable");
                        self.sink.push(Event::Disconnected { reason });
                        connected_before = Some(false);
                    } else {
                        tracing::debug!(%reason, "kinect still unavailable");
                    }
                    if self.idle(backoff) {
                        return;
                    }
                    backoff = (backoff * 2).min(self.config.reconnect_max);
                }
            }
        }
    }

    /// Waits `d` while answering commands with NotConnected; true when asked to stop.
    fn idle(&self, d: Duration) -> bool {
        let until = Instant::now() + d;
        loop {
            if self.stop.load(Ordering::SeqCst) {
                return true;
            }
            let now = Instant::now();
            if now >= until {
                return false;
            }
            let slice = (until - now).min(Duration::from_millis(50));
            match self.commands.recv_timeout(slice) {
                Ok(Command::Tilt(_, r)) | Ok(Command::Led(_, r)) => {
                    let _ = r.send(Err(Error::NotConnected));
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => std::thread::sleep(slice),
            }
        }
    }

    /// fakenect calls `exit(1)` from the first `process_events` if `$FAKENECT_PATH` is unset or
    /// has no INDEX.txt, and always claims one device; so under fakenect a device is "present"
    /// exactly when the recording's index exists.
    fn fake_device_present() -> bool {
        match std::env::var_os("FAKENECT_PATH") {
            Some(p) => PathBuf::from(p).join("INDEX.txt").is_file(),
            None => false,
        }
    }

    fn connect(&self) -> Result<Session, DisconnectReason> {
        if self.backend == Backend::Fakenect && !Self::fake_device_present() {
            return Err(DisconnectReason::NoDevice);
        }
        let mut ctx = ptr::null_mut();
        // SAFETY: plain C calls with valid out-pointers; everything is released by Session::drop.
        let r = unsafe { ffi::freenect_init(&mut ctx, ptr::null_mut()) };
        if r < 0 || ctx.is_null() {
            return Err(DisconnectReason::OpenFailed {
                call: "freenect_init",
                code: r,
            });
        }
        let mut session = Session {
            ctx,
            dev: ptr::null_mut(),
            depth_started: false,
            cb: Box::new(CallbackState {
                sink: &self.sink,
                stats: &*self.sink.stats,
                bytes: FRAME_BYTES,
                seq: self.seq,
                last_timestamp: None,
                last_frame: Instant::now(),
                frames_since_accel: 0,
            }),
            motor: false,
        };
        unsafe { ffi::freenect_set_log_level(ctx, ffi::FREENECT_LOG_WARNING) };
        let n = unsafe { ffi::freenect_num_devices(ctx) };
        if n <= 0 || (self.config.index as c_int) >= n {
            return Err(DisconnectReason::NoDevice);
        }
        let mut flags = vec![ffi::FREENECT_DEVICE_CAMERA];
        if self.config.motor {
            flags.insert(0, ffi::FREENECT_DEVICE_MOTOR | ffi::FREENECT_DEVICE_CAMERA);
        }
        let mut last = 0;
        for f in flags {
            unsafe { ffi::freenect_select_subdevices(ctx, f) };
            let mut dev = ptr::null_mut();
            last = unsafe { ffi::freenect_open_device(ctx, &mut dev, self.config.index as c_int) };
            if last >= 0 && !dev.is_null() {
                session.dev = dev;
                session.motor = f & ffi::FREENECT_DEVICE_MOTOR != 0;
                break;
            }
        }
        if session.dev.is_null() {
            return Err(DisconnectReason::OpenFailed {
                call: "freenect_open_device",
                code: last,
            });
        }
        let dev = session.dev;
        let mode = unsafe {
            ffi::freenect_find_depth_mode(
                ffi::FREENECT_RESOLUTION_MEDIUM,
                ffi::FREENECT_DEPTH_11BIT,
            )
        };
        if mode.is_valid == 0 || mode.bytes as usize != FRAME_BYTES {
            return Err(DisconnectReason::OpenFailed {
                call: "freenect_find_depth_mode",
                code: mode.bytes,
            });
        }
        session.cb.bytes = mode.bytes as usize;
        let r = unsafe { ffi::freenect_set_depth_mode(dev, mode) };
        if r < 0 {
            return Err(DisconnectReason::OpenFailed {
                call: "freenect_set_depth_mode",
                code: r,
            });
        }
        unsafe {
            ffi::freenect_set_user(dev, &mut *session.cb as *mut CallbackState as *mut c_void);
            ffi::freenect_set_depth_callback(dev, Some(depth_callback));
        }
        let r = unsafe { ffi::freenect_start_depth(dev) };
        if r < 0 {
            return Err(DisconnectReason::OpenFailed {
                call: "freenect_start_depth",
                code: r,
            });
        }
        session.depth_started = true;
        session.cb.last_frame = Instant::now();
        Ok(session)
    }

    fn stream(&self, s: &mut Session) -> SessionEnd {
        let mut tv = libc::timeval {
            tv_sec: 0,
            tv_usec: 0,
        };
        loop {
            if self.stop.load(Ordering::SeqCst) {
                return SessionEnd::Stopped;
            }
            while let Ok(cmd) = self.commands.try_recv() {
                self.handle(s, cmd);
            }
            tv.tv_sec = self.config.poll_timeout.as_secs() as libc::time_t;
            tv.tv_usec = self.config.poll_timeout.subsec_micros() as libc::suseconds_t;
            // SAFETY: ctx is live; callbacks run on this thread during the call.
            let r = unsafe { ffi::freenect_process_events_timeout(s.ctx, &mut tv) };
            if r < 0 {
                if self.backend == Backend::Fakenect && r == -1 {
                    return SessionEnd::EndOfStream;
                }
                // LIBUSB_ERROR_INTERRUPTED (−10): a signal, not a lost device.
                if r == -10 {
                    continue;
                }
                return SessionEnd::Lost(DisconnectReason::ProcessEvents { code: r });
            }
            let every = self.config.accel_every_frames;
            if every > 0 && s.cb.frames_since_accel >= every {
                s.cb.frames_since_accel = 0;
                let sample = self.read_accel(s);
                self.sink.push(Event::Accel(sample));
            }
            if self.backend == Backend::Hardware {
                if let Some(limit) = self.config.stall_timeout {
                    let since = s.cb.last_frame.elapsed();
                    if since > limit {
                        return SessionEnd::Lost(DisconnectReason::Stalled { after: since });
                    }
                }
            }
        }
    }

    fn read_accel(&self, s: &Session) -> AccelSample {
        let host_time = Instant::now();
        let unavailable = AccelSample {
            host_time,
            mps2: None,
            raw_counts: None,
            tilt_degs: None,
            tilt_status: None,
            last_depth_timestamp: s.cb.last_timestamp,
        };
        if !s.motor {
            return unavailable;
        }
        // SAFETY: dev is live; the state pointer points into the device (or fakenect's static).
        unsafe {
            if ffi::freenect_update_tilt_state(s.dev) < 0 {
                return unavailable;
            }
            let st = ffi::freenect_get_tilt_state(s.dev);
            if st.is_null() {
                return unavailable;
            }
            let raw = [
                (*st).accelerometer_x,
                (*st).accelerometer_y,
                (*st).accelerometer_z,
            ];
            let (mut x, mut y, mut z) = (0.0, 0.0, 0.0);
            ffi::freenect_get_mks_accel(st, &mut x, &mut y, &mut z);
            let mps2 = (raw != [0, 0, 0]).then(|| self.config.accel_axes.to_camera([x, y, z]));
            AccelSample {
                host_time,
                mps2,
                raw_counts: Some(raw),
                tilt_degs: Some(ffi::freenect_get_tilt_degs(st)),
                tilt_status: Some(TiltStatus::from_raw(ffi::freenect_get_tilt_status(st))),
                last_depth_timestamp: s.cb.last_timestamp,
            }
        }
    }

    fn handle(&self, s: &Session, cmd: Command) {
        let check = |call, r: c_int| {
            if r < 0 {
                Err(Error::Freenect { call, code: r })
            } else {
                Ok(())
            }
        };
        match cmd {
            Command::Tilt(d, reply) => {
                let res = if s.motor {
                    check("freenect_set_tilt_degs", unsafe {
                        ffi::freenect_set_tilt_degs(s.dev, d)
                    })
                } else {
                    Err(Error::NotConnected)
                };
                let _ = reply.send(res);
            }
            Command::Led(l, reply) => {
                let res = if s.motor {
                    check("freenect_set_led", unsafe {
                        ffi::freenect_set_led(s.dev, l as c_int)
                    })
                } else {
                    Err(Error::NotConnected)
                };
                let _ = reply.send(res);
            }
        }
    }
}

/// Microsoft's USB vendor id and the Kinect v1 camera's product ids: 02ae (model 1414, in the
/// udev rule) and 02bf (libfreenect's `PID_K4W_CAMERA`, Kinect for Windows; untested here).
pub const USB_VENDOR: u16 = 0x045e;
pub const USB_CAMERA_PRODUCTS: [u16; 2] = [0x02ae, 0x02bf];

/// A Kinect camera seen on the USB bus (sysfs), whether or not libfreenect can open it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UsbCamera {
    /// The sysfs device directory name (`1-1.2`).
    pub bus_path: String,
    pub product: u16,
    /// Its device node (`/dev/bus/usb/001/005`) and whether this process may open it.
    pub node: Option<PathBuf>,
    pub accessible: bool,
}

/// Kinect cameras under `sysfs_usb` (normally `/sys/bus/usb/devices`). Needs no library and no
/// permission: it explains an empty `freenect_num_devices` (no camera, or no access).
pub fn list_usb_cameras(sysfs_usb: &std::path::Path) -> Vec<UsbCamera> {
    let Ok(entries) = std::fs::read_dir(sysfs_usb) else {
        return Vec::new();
    };
    let read_hex = |p: PathBuf| -> Option<u16> {
        u16::from_str_radix(std::fs::read_to_string(p).ok()?.trim(), 16).ok()
    };
    let read_num =
        |p: PathBuf| -> Option<u32> { std::fs::read_to_string(p).ok()?.trim().parse().ok() };
    let mut found: Vec<UsbCamera> = entries
        .flatten()
        .filter_map(|e| {
            let dir = e.path();
            if read_hex(dir.join("idVendor"))? != USB_VENDOR {
                return None;
            }
            let product = read_hex(dir.join("idProduct"))?;
            if !USB_CAMERA_PRODUCTS.contains(&product) {
                return None;
            }
            let node = match (read_num(dir.join("busnum")), read_num(dir.join("devnum"))) {
                (Some(b), Some(d)) => Some(PathBuf::from(format!("/dev/bus/usb/{b:03}/{d:03}"))),
                _ => None,
            };
            let accessible = node.as_ref().is_some_and(|n| {
                std::fs::OpenOptions::new()
                    .read(true)
                    .write(true)
                    .open(n)
                    .is_ok()
            });
            Some(UsbCamera {
                bus_path: e.file_name().to_string_lossy().into_owned(),
                product,
                node,
                accessible,
            })
        })
        .collect();
    found.sort_by(|a, b| a.bus_path.cmp(&b.bus_path));
    found
}

/// How many cameras libfreenect sees (opens and closes a context). Under the fake library
/// without `$FAKENECT_PATH` it returns 0 instead of calling it, since fakenect would `exit(1)`.
pub fn count_devices() -> Result<u32, Error> {
    if backend() == Backend::Fakenect && std::env::var_os("FAKENECT_PATH").is_none() {
        return Ok(0);
    }
    let mut ctx = ptr::null_mut();
    let rc = unsafe { ffi::freenect_init(&mut ctx, ptr::null_mut()) };
    if rc < 0 || ctx.is_null() {
        return Err(Error::Freenect {
            call: "freenect_init",
            code: rc,
        });
    }
    unsafe { ffi::freenect_set_log_level(ctx, ffi::FREENECT_LOG_WARNING) };
    let n = unsafe { ffi::freenect_num_devices(ctx) };
    unsafe { ffi::freenect_shutdown(ctx) };
    Ok(n.max(0) as u32)
}

#[cfg(test)]
mod usb_tests {
    use super::*;

    #[test]
    fn finds_cameras_in_a_sysfs_tree() {
        let d = tempfile::tempdir().unwrap();
        let dev = |name: &str, vendor: &str, product: &str| {
            let p = d.path().join(name);
            std::fs::create_dir_all(&p).unwrap();
            std::fs::write(p.join("idVendor"), format!("{vendor}\n")).unwrap();
            std::fs::write(p.join("idProduct"), format!("{product}\n")).unwrap();
            std::fs::write(p.join("busnum"), "1\n").unwrap();
            std::fs::write(p.join("devnum"), "7\n").unwrap();
        };
        dev("1-1.2", "045e", "02ae");
        dev("1-1.1", "045e", "02b0"); // the motor: not a camera
        dev("2-1", "1d6b", "0002");
        let cams = list_usb_cameras(d.path());
        assert_eq!(cams.len(), 1);
        assert_eq!(cams[0].bus_path, "1-1.2");
        assert_eq!(cams[0].product, 0x02ae);
        assert_eq!(
            cams[0].node.as_deref(),
            Some(std::path::Path::new("/dev/bus/usb/001/007"))
        );
        assert!(list_usb_cameras(&d.path().join("missing")).is_empty());
    }
}
