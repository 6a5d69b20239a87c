//! `sesc devices` (what is connected) and `sesc record` (a live session from the devices,
//! written in the recording format, through the same source the daemon uses).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use crossbeam_channel::Receiver;
use sesc::daemon::clock::MonotonicClock;
use sesc::daemon::sources::{
    self, BoardDevice, BoardSpec, EmulatedLoads, SampleSink, SkeletonSpec, SourceEvent,
    SourcesSpec, StopFlag, TareRequest,
};
use sesc::recording::{Header, Record, RecordingWriter};
use wii_balance_board::source::{choose_transport, kernel_driver_bound, WIIMOTE_DRIVER_DIR};
use wii_balance_board::{hidraw, TransportChoice};

use super::CliResult;

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum TransportArg {
    Auto,
    Hidraw,
    Evdev,
}

impl From<TransportArg> for TransportChoice {
    fn from(t: TransportArg) -> TransportChoice {
        match t {
            TransportArg::Auto => TransportChoice::Auto,
            TransportArg::Hidraw => TransportChoice::Hidraw,
            TransportArg::Evdev => TransportChoice::Evdev,
        }
    }
}

pub fn run_devices() -> CliResult<()> {
    let driver_dir = std::path::Path::new(WIIMOTE_DRIVER_DIR);
    let kernel = kernel_driver_bound(driver_dir);
    println!("Wii Balance Board");
    println!(
        "  kernel hid-wiimote driver: {}",
        if kernel {
            "bound to a board (evdev mode)"
        } else {
            "not bound to a board"
        }
    );
    println!(
        "  automatic transport: {}",
        choose_transport(TransportChoice::Auto, driver_dir).name()
    );
    match hidraw::list_boards() {
        Ok(boards) if boards.is_empty() => {
            println!("  hidraw: no board (pair it first: docs/devices.md)")
        }
        Ok(boards) => {
            for b in boards {
                println!(
                    "  hidraw: {} (address {})",
                    b.path,
                    b.serial.as_deref().unwrap_or("unknown")
                );
            }
        }
        Err(e) => println!("  hidraw: cannot enumerate: {e}"),
    }
    match wii_balance_board::EvdevBoard::find() {
        Ok(b) => println!("  evdev: {} (address {})", b.path().display(), b.address()),
        Err(e) => println!("  evdev: no board ({e})"),
    }
    println!("Kinect v1");
    println!(
        "  libfreenect: {}",
        match kinect_v1::backend() {
            kinect_v1::Backend::Hardware => "the USB library".to_string(),
            kinect_v1::Backend::Fakenect => format!(
                "the fake library, playing {}",
                std::env::var("FAKENECT_PATH")
                    .unwrap_or_else(|_| "nothing (FAKENECT_PATH unset)".into())
            ),
        }
    );
    let usb = kinect_v1::list_usb_cameras(std::path::Path::new("/sys/bus/usb/devices"));
    if usb.is_empty() && kinect_v1::backend() == kinect_v1::Backend::Hardware {
        println!("  usb: no camera (045e:02ae) on the bus");
    }
    for c in &usb {
        println!(
            "  usb: camera 045e:{:04x} at {} ({}{})",
            c.product,
            c.bus_path,
            c.node
                .as_ref()
                .map(|n| n.display().to_string())
                .unwrap_or_default(),
            if c.accessible {
                ", accessible"
            } else {
                ", NOT accessible: install systemd/61-sesc-kinect.rules (docs/devices.md)"
            }
        );
    }
    match kinect_v1::count_devices() {
        Ok(n) => println!("  libfreenect sees {n} camera(s)"),
        Err(e) => println!("  libfreenect: {e}"),
    }
    Ok(())
}

#[derive(clap::Args, Debug)]
#[command(
    after_help = "Example: sesc record --board --kinect --seconds 30 -o stand.jsonl, then \
sesc replay stand.jsonl --model winter -o com.jsonl. \
--emulate records from the built-in emulated board through the same driver code; \
fakenect DIR sesc record --kinect ... plays a fakenect recording through the real Kinect driver."
)]
pub struct RecordArgs {
    /// Record the Wii Balance Board.
    #[arg(long)]
    pub board: bool,
    /// Record the Kinect: skeletons from the built-in depth tracker, and the accelerometer.
    /// Under Debian's fake library (`fakenect DIR sesc record --kinect ...`) it plays DIR.
    #[arg(long)]
    pub kinect: bool,
    /// The daemon's configuration, for its [kinect] section (forest_dir, accel_axes, tracker).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The forest's directory (overrides kinect.forest_dir).
    #[arg(long, value_name = "DIR")]
    pub forest: Option<PathBuf>,
    /// How long.
    #[arg(long, default_value_t = 30.0)]
    pub seconds: f64,
    /// The recording to write (.jsonl or .jsonl.zst).
    #[arg(short, long, value_name = "REC")]
    pub output: PathBuf,
    /// How to reach the board.
    #[arg(long, value_enum, default_value = "auto")]
    pub transport: TransportArg,
    /// Record from the emulated board (constant 70 kg, evenly spread) instead of a device.
    #[arg(long)]
    pub emulate: bool,
    /// Where the board's tare is kept.
    #[arg(long, value_name = "FILE", default_value = "board-tare.json")]
    pub tare: PathBuf,
    /// Give up when no board answers for this long.
    #[arg(long, default_value_t = 10.0)]
    pub connect_timeout: f64,
    /// Subject id for the header (ASCII letters, digits, '-', '_', '.'; 1 to 64 characters).
    #[arg(long)]
    pub subject: Option<sesc::subject_id::SubjectId>,
    /// Subject height in metres for the header.
    #[arg(long)]
    pub height_m: Option<f64>,
}

pub fn run_record(args: RecordArgs) -> CliResult<()> {
    check_record_args(&args)?;
    let spec = record_spec(&args)?;
    check_kinect_before_loading(&spec)?;
    let clock = MonotonicClock::new();
    let (sink, events) = SampleSink::channel(8192);
    let stop = StopFlag::new();
    // the forest before the devices' timeout starts
    let built = sources::from_config(
        &spec,
        clock,
        &TareRequest::default(),
        sources::SlowLoad::Now,
    )?;
    let mut threads = Vec::new();
    for s in built.sources {
        threads.push(sources::spawn(s, sink.clone(), stop.clone())?);
    }
    drop(sink);

    let mut session = RecordSession::new(&args);
    let result = session.run(&args, &events);
    stop.stop();
    for t in threads {
        let _ = t.join();
    }
    let summary = session.finish()?;
    result?;
    eprintln!("{summary}");
    Ok(())
}

fn check_record_args(args: &RecordArgs) -> CliResult<()> {
    if !args.board && !args.kinect {
        return Err("choose the devices: --board, --kinect, or both".into());
    }
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        return Err("--seconds must be positive".into());
    }
    Ok(())
}

/// The quick checks before the forest's slow load: its files are there, and so is a camera.
fn check_kinect_before_loading(spec: &SourcesSpec) -> CliResult<()> {
    let SourcesSpec::Devices {
        skeleton: Some(SkeletonSpec::Kinect(settings)),
        ..
    } = spec
    else {
        return Ok(());
    };
    settings.check_forest_files()?;
    if kinect_v1::count_devices().is_ok_and(|n| n == 0) {
        return Err(
            "--kinect: libfreenect finds no Kinect v1 (plugged in, powered, and readable: \
             `sesc devices` lists the cameras on USB and whether you may open them)"
                .into(),
        );
    }
    Ok(())
}

/// The devices of the flags, as the daemon's source factory takes them.
fn record_spec(args: &RecordArgs) -> CliResult<SourcesSpec> {
    let board = args.board.then(|| BoardSpec {
        device: if args.emulate {
            BoardDevice::Emulated(EmulatedLoads::Constant([17.5; 4]))
        } else {
            BoardDevice::System(args.transport.into())
        },
        tare_path: args.tare.clone(),
    });
    let skeleton = if args.kinect {
        Some(SkeletonSpec::Kinect(super::kinect::kinect_settings(
            args.config.as_deref(),
            args.forest.as_deref(),
        )?))
    } else {
        None
    };
    Ok(SourcesSpec::Devices { board, skeleton })
}

/// A recording in the making: waiting for the devices, then writing.
struct RecordSession {
    header: Header,
    start: Instant,
    // Recording starts once every device has sent a sample (and the Kinect's scene gave the
    // camera pose, or 3 s passed): until then the connection timeout runs.
    board_seen: bool,
    kinect_seen: Option<Instant>,
    pose_known: bool,
    writer: Option<RecordingWriter>,
    recording_since: Option<Instant>,
    first_t: Option<f64>,
    last_reason: String,
    /// Board samples, skeletons, accelerometer readings written.
    counts: [u64; 3],
    ended: bool,
    output: PathBuf,
}

impl RecordSession {
    fn new(args: &RecordArgs) -> RecordSession {
        let mut header = Header::new();
        header.subject.id = args.subject.as_ref().map(|s| s.as_str().to_string());
        header.subject.height_m = args.height_m;
        RecordSession {
            header,
            start: Instant::now(),
            board_seen: !args.board,
            kinect_seen: (!args.kinect).then(Instant::now),
            pose_known: !args.kinect,
            writer: None,
            recording_since: None,
            first_t: None,
            last_reason: String::from("no answer"),
            counts: [0; 3],
            ended: false,
            output: args.output.clone(),
        }
    }

    /// Until the recording is long enough (Ok) or the devices did not come (Err).
    fn run(&mut self, args: &RecordArgs, events: &Receiver<SourceEvent>) -> CliResult<()> {
        loop {
            if let Some(done) = self.done(args) {
                return done;
            }
            match events.recv_timeout(Duration::from_millis(100)) {
                Ok(e) => self.on_event(e)?,
                Err(crossbeam_channel::RecvTimeoutError::Timeout) => {}
                Err(crossbeam_channel::RecvTimeoutError::Disconnected) => self.ended = true,
            }
        }
    }

    /// Whether to stop, and how.
    fn done(&self, args: &RecordArgs) -> Option<CliResult<()>> {
        match self.recording_since {
            Some(since) if since.elapsed().as_secs_f64() >= args.seconds || self.ended => {
                Some(Ok(()))
            }
            None if self.ended => Some(Err(format!(
                "the devices ended before recording: {}",
                self.last_reason
            )
            .into())),
            None if self.start.elapsed().as_secs_f64() > args.connect_timeout => {
                let missing: Vec<&str> = [
                    (!self.board_seen).then_some("no Balance Board"),
                    self.kinect_seen.is_none().then_some("no Kinect skeleton"),
                ]
                .into_iter()
                .flatten()
                .collect();
                Some(Err(format!(
                    "{} within {} s: {}",
                    missing.join(" and "),
                    args.connect_timeout,
                    self.last_reason
                )
                .into()))
            }
            _ => None,
        }
    }

    fn on_event(&mut self, event: SourceEvent) -> CliResult<()> {
        self.note(&event);
        let ready = self.board_seen
            && self
                .kinect_seen
                .is_some_and(|k| self.pose_known || k.elapsed() > Duration::from_secs(3));
        if self.writer.is_none() && ready {
            self.writer = Some(RecordingWriter::create(&self.output, &self.header)?);
            self.recording_since = Some(Instant::now());
        }
        self.write(event)
    }

    /// What an event says about the devices (reported on stderr).
    fn note(&mut self, event: &SourceEvent) {
        match event {
            SourceEvent::Board(_) => self.board_seen = true,
            SourceEvent::Skeleton(_) | SourceEvent::Accel(_) => {
                self.kinect_seen.get_or_insert_with(Instant::now);
            }
            SourceEvent::CameraPose(c) => {
                if self.writer.is_none() {
                    self.header.camera.pose_in_board = Some(c.pose);
                    self.pose_known = true;
                    eprintln!(
                        "camera: {:.2} m above the floor, pitch {:.1}°, roll {:.1}°, board {}",
                        c.height_above_floor_m,
                        c.pitch_degs,
                        c.roll_degs,
                        if c.board_found { "found" } else { "not found" }
                    );
                }
            }
            SourceEvent::Connected { source, detail } => eprintln!("{source} connected: {detail}"),
            SourceEvent::Tare { source, detail } | SourceEvent::Loading { source, detail } => {
                eprintln!("{source}: {detail}")
            }
            SourceEvent::Disconnected { source, reason } => {
                eprintln!("{source}: {reason}");
                self.last_reason = format!("{source}: {reason}");
            }
            SourceEvent::Ended { source } => {
                eprintln!("{source}: end of stream");
                self.ended = true;
            }
            SourceEvent::Header(_) | SourceEvent::Counters { .. } => {}
        }
    }

    /// Writes a sample once recording, its time counted from the first one written.
    fn write(&mut self, event: SourceEvent) -> CliResult<()> {
        let (Some(w), Some(t)) = (self.writer.as_mut(), event.sample_t()) else {
            return Ok(());
        };
        let t0 = *self.first_t.get_or_insert(t);
        let record = match event {
            SourceEvent::Board(mut b) => {
                b.t -= t0;
                self.counts[0] += 1;
                Record::Board(b)
            }
            SourceEvent::Skeleton(mut s) => {
                s.t -= t0;
                self.counts[1] += 1;
                Record::Skeleton(s)
            }
            SourceEvent::Accel(mut a) => {
                a.t -= t0;
                self.counts[2] += 1;
                Record::Accel(a)
            }
            _ => return Ok(()),
        };
        // a record stamped before the first one (another source's queue) starts at 0
        w.write(&clamp_t(record))?;
        Ok(())
    }

    /// Closes the recording; the summary line.
    fn finish(&mut self) -> CliResult<String> {
        if let Some(w) = self.writer.take() {
            w.finish()?;
        }
        let secs = self
            .recording_since
            .map(|s| s.elapsed().as_secs_f64())
            .unwrap_or(0.0);
        Ok(format!(
            "{} board samples, {} skeletons, {} accelerometer readings in {secs:.1} s, written to {}",
            self.counts[0],
            self.counts[1],
            self.counts[2],
            self.output.display()
        ))
    }
}

fn clamp_t(mut r: Record) -> Record {
    match &mut r {
        Record::Board(b) => b.t = b.t.max(0.0),
        Record::Skeleton(s) => s.t = s.t.max(0.0),
        Record::Accel(a) => a.t = a.t.max(0.0),
        Record::Mark(m) => m.t = m.t.max(0.0),
    }
    r
}
