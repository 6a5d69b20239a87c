//! `sesc devices` (what is connected) and `sesc record` (a live session from the devices,
//! written in the recording format, through the same source the daemon uses).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use sesc::daemon::clock::MonotonicClock;
use sesc::daemon::kinect::KinectSkeletonSource;
use sesc::daemon::skeleton::SkeletonSourceTask;
use sesc::daemon::source::{spawn_source, SampleSink, SourceEvent, StopFlag};
use sesc::daemon::sources::BoardDeviceSource;
use sesc::recording::{Header, Record, RecordingWriter};
use wii_balance_board::source::{
    choose_transport, emulator_connector, kernel_driver_bound, WIIMOTE_DRIVER_DIR,
};
use wii_balance_board::{
    hidraw, EmulatedBoard, EmulatorConfig, SessionConfig, SourceConfig, SystemConnector,
    TransportChoice,
};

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
        "  automatic transport: {:?}",
        choose_transport(TransportChoice::Auto, driver_dir)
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
    /// Subject id for the header.
    #[arg(long)]
    pub subject: Option<String>,
    /// Subject height in metres for the header.
    #[arg(long)]
    pub height_m: Option<f64>,
}

pub fn run_record(args: RecordArgs) -> CliResult<()> {
    if !args.board && !args.kinect {
        return Err("choose the devices: --board, --kinect, or both".into());
    }
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        return Err("--seconds must be positive".into());
    }
    let clock = MonotonicClock::new();
    let (sink, events) = SampleSink::channel(8192);
    let stop = StopFlag::new();
    let mut sources: Vec<Box<dyn sesc::daemon::source::Source>> = Vec::new();
    if args.board {
        let config = SourceConfig::default();
        sources.push(if args.emulate {
            let board = EmulatedBoard::constant(EmulatorConfig::default(), [17.5; 4]);
            Box::new(BoardDeviceSource {
                connector: emulator_connector(board, SessionConfig::default()),
                tare_path: args.tare.clone(),
                clock,
                config: SourceConfig {
                    tare_on_start: false,
                    ..config
                },
                tare: Default::default(),
            })
        } else {
            Box::new(BoardDeviceSource {
                connector: SystemConnector::new(args.transport.into()),
                tare_path: args.tare.clone(),
                clock,
                config,
                tare: Default::default(),
            })
        });
    }
    if args.kinect {
        let settings =
            super::kinect::kinect_settings(args.config.as_deref(), args.forest.as_deref())?;
        let forest = std::sync::Arc::new(settings.load_forest()?);
        sources.push(Box::new(SkeletonSourceTask::new(
            KinectSkeletonSource::new(settings, forest, clock),
        )));
    }
    let mut threads = Vec::new();
    for s in sources {
        threads.push(spawn_source(s, sink.clone(), stop.clone())?);
    }
    drop(sink);

    let mut header = Header::new();
    header.subject.id = args.subject.clone();
    header.subject.height_m = args.height_m;
    let start = Instant::now();
    // Recording starts once every device has sent a sample (and the Kinect's scene gave the
    // camera pose, or 3 s passed): until then the connection timeout runs.
    let mut board_seen = !args.board;
    let mut kinect_seen: Option<Instant> = (!args.kinect).then(Instant::now);
    let mut pose_known = !args.kinect;
    let mut writer: Option<RecordingWriter> = None;
    let mut recording_since: Option<Instant> = None;
    let mut first_t: Option<f64> = None;
    let mut last_reason = String::from("no answer");
    let mut counts = [0u64; 3];
    let mut ended = false;
    let result: CliResult<()> = loop {
        match recording_since {
            Some(since) if since.elapsed().as_secs_f64() >= args.seconds || ended => break Ok(()),
            None if ended => {
                break Err(format!("the devices ended before recording: {last_reason}").into())
            }
            None if start.elapsed().as_secs_f64() > args.connect_timeout => {
                let missing: Vec<&str> = [
                    (!board_seen).then_some("no Balance Board"),
                    kinect_seen.is_none().then_some("no Kinect skeleton"),
                ]
                .into_iter()
                .flatten()
                .collect();
                break Err(format!(
                    "{} within {} s: {last_reason}",
                    missing.join(" and "),
                    args.connect_timeout
                )
                .into());
            }
            _ => {}
        }
        let event = match events.recv_timeout(Duration::from_millis(100)) {
            Ok(e) => e,
            Err(crossbeam_channel::RecvTimeoutError::Timeout) => continue,
            Err(crossbeam_channel::RecvTimeoutError::Disconnected) => {
                ended = true;
                continue;
            }
        };
        match &event {
            SourceEvent::Board(_) => board_seen = true,
            SourceEvent::Skeleton(_) | SourceEvent::Accel(_) => {
                kinect_seen.get_or_insert_with(Instant::now);
            }
            SourceEvent::CameraPose(c) => {
                if writer.is_none() {
                    header.camera.pose_in_board = Some(c.pose);
                    pose_known = true;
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
            SourceEvent::Disconnected { source, reason } => {
                eprintln!("{source}: {reason}");
                last_reason = format!("{source}: {reason}");
            }
            SourceEvent::Ended { source } => {
                eprintln!("{source}: end of stream");
                ended = true;
            }
            SourceEvent::Header(_) => {}
        }
        let ready = board_seen
            && kinect_seen.is_some_and(|k| pose_known || k.elapsed() > Duration::from_secs(3));
        if writer.is_none() && ready {
            writer = Some(RecordingWriter::create(&args.output, &header)?);
            recording_since = Some(Instant::now());
        }
        let (Some(w), Some(t)) = (writer.as_mut(), event.sample_t()) else {
            continue;
        };
        let t0 = *first_t.get_or_insert(t);
        let record = match event {
            SourceEvent::Board(mut b) => {
                b.t -= t0;
                counts[0] += 1;
                Record::Board(b)
            }
            SourceEvent::Skeleton(mut s) => {
                s.t -= t0;
                counts[1] += 1;
                Record::Skeleton(s)
            }
            SourceEvent::Accel(mut a) => {
                a.t -= t0;
                counts[2] += 1;
                Record::Accel(a)
            }
            _ => continue,
        };
        // a record stamped before the first one (another source's queue) starts at 0
        w.write(&clamp_t(record))?;
    };
    stop.stop();
    for t in threads {
        let _ = t.join();
    }
    if let Some(w) = writer {
        w.finish()?;
    }
    result?;
    let secs = recording_since
        .map(|s| s.elapsed().as_secs_f64())
        .unwrap_or(0.0);
    eprintln!(
        "{} board samples, {} skeletons, {} accelerometer readings in {secs:.1} s, written to {}",
        counts[0],
        counts[1],
        counts[2],
        args.output.display()
    );
    Ok(())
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
