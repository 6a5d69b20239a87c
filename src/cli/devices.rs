//! `sesc devices` (what is connected) and `sesc record` (a live session from the devices,
//! written in the recording format, through the same source the daemon uses).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use sesc::daemon::clock::MonotonicClock;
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
    after_help = "Example: sesc record --board --seconds 30 -o stand.jsonl, then \
sesc replay stand.jsonl --model winter -o com.jsonl (a skeleton source is needed for the CoM). \
--emulate records from the built-in emulated board through the same driver code."
)]
pub struct RecordArgs {
    /// Record the Wii Balance Board.
    #[arg(long)]
    pub board: bool,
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
    if !args.board {
        return Err("choose a device: --board (the Kinect needs its driver first)".into());
    }
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        return Err("--seconds must be positive".into());
    }
    let clock = MonotonicClock::new();
    let (sink, events) = SampleSink::channel(8192);
    let stop = StopFlag::new();
    let config = SourceConfig::default();
    let source: Box<dyn sesc::daemon::source::Source> = if args.emulate {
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
    };
    let thread = spawn_source(source, sink, stop.clone())?;

    let mut header = Header::new();
    header.subject.id = args.subject.clone();
    header.subject.height_m = args.height_m;
    let mut writer = RecordingWriter::create(&args.output, &header)?;
    let start = Instant::now();
    // recording starts at the first sample; until then the connection timeout runs
    let mut recording_since: Option<Instant> = None;
    let mut first_t: Option<f64> = None;
    let mut last_reason = String::from("no answer");
    let mut samples = 0u64;
    let result: CliResult<()> = loop {
        match recording_since {
            Some(since) if since.elapsed().as_secs_f64() >= args.seconds => break Ok(()),
            None if start.elapsed().as_secs_f64() > args.connect_timeout => {
                break Err(format!(
                    "no Balance Board within {} s: {last_reason}",
                    args.connect_timeout
                )
                .into())
            }
            _ => {}
        }
        match events.recv_timeout(Duration::from_millis(100)) {
            Ok(SourceEvent::Board(mut b)) => {
                recording_since.get_or_insert_with(Instant::now);
                let t0 = *first_t.get_or_insert(b.t);
                b.t -= t0;
                writer.write(&Record::Board(b))?;
                samples += 1;
            }
            Ok(SourceEvent::Connected { detail, .. }) => eprintln!("board connected: {detail}"),
            Ok(SourceEvent::Disconnected { reason, .. }) => {
                eprintln!("board: {reason}");
                last_reason = reason;
            }
            _ => {}
        }
    };
    stop.stop();
    let _ = thread.join();
    writer.finish()?;
    if samples == 0 {
        // nothing was recorded: leave no empty file behind
        let _ = std::fs::remove_file(&args.output);
    }
    result?;
    eprintln!(
        "{samples} board samples ({:.1} per second) written to {}",
        samples as f64 / args.seconds,
        args.output.display()
    );
    Ok(())
}
