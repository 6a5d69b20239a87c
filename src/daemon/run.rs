//! `sesc daemon`: wires the parts together and handles the process's life: systemd readiness
//! and watchdog, SIGTERM/SIGINT (stop within 2 s, exit 0), SIGHUP (reload the configuration).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::daemon::bridge::BridgeSource;
use crate::daemon::clock::{Clock, MonotonicClock};
use crate::daemon::config::{BoardChoice, DaemonConfig, SkeletonChoice, SourceKind};
use crate::daemon::kinect::KinectSkeletonSource;
use crate::daemon::pipeline::{Control, DaemonPipeline};
use crate::daemon::skeleton::{RecordingSkeletonSource, SkeletonSourceTask};
use crate::daemon::source::{spawn_source, SampleSink, Source, StopFlag, TareRequest};
use crate::daemon::sources::{BoardDeviceSource, ReplaySource, SimulatedSource};
use crate::server;
use crate::store::Store;

/// Command-line overrides of the configuration file (for development and tests).
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    pub state_dir: Option<PathBuf>,
    pub socket: Option<PathBuf>,
    pub replay: Option<PathBuf>,
    pub speed: Option<f64>,
}

/// Loads the configuration (the embedded defaults without a file) with the overrides applied.
pub fn load_config(path: Option<&Path>, o: &Overrides) -> Result<DaemonConfig, String> {
    let mut c = match path {
        Some(p) => DaemonConfig::from_file(p).map_err(|e| e.to_string())?,
        None => DaemonConfig::default(),
    };
    if let Some(d) = &o.state_dir {
        c.daemon.state_dir = d.clone();
    }
    if let Some(s) = &o.socket {
        c.server.socket = s.clone();
    }
    if let Some(r) = &o.replay {
        c.source.kind = SourceKind::Replay;
        c.source.replay_path = Some(r.clone());
    }
    if let Some(s) = o.speed {
        c.source.speed = s;
    }
    c.check().map_err(|e| {
        format!(
            "{}: {e}",
            path.map_or("defaults".to_string(), |p| p.display().to_string())
        )
    })?;
    Ok(c)
}

/// The configured sources, and the clock the pipeline runs on (None: the events' own times).
type Sources = (Vec<Box<dyn Source>>, Option<Arc<dyn Clock>>);

fn sources(
    config: &DaemonConfig,
    mono: MonotonicClock,
    tare: &TareRequest,
) -> Result<Sources, String> {
    let s = &config.source;
    match s.kind {
        SourceKind::Simulated => Ok((
            vec![Box::new(SimulatedSource {
                subject_seed: s.subject_seed,
                seed: s.seed,
                sessions: s.sessions,
                speed: s.speed,
                start_delay_s: s.start_delay_s,
            })],
            None,
        )),
        SourceKind::Replay => Ok((
            vec![Box::new(ReplaySource {
                path: s.replay_path.clone().unwrap_or_default(),
                speed: s.speed,
                repeat: s.repeat,
                start_delay_s: s.start_delay_s,
            })],
            None,
        )),
        SourceKind::Devices => {
            let mut v: Vec<Box<dyn Source>> = Vec::new();
            let choice = match s.board {
                BoardChoice::Auto => Some(wii_balance_board::TransportChoice::Auto),
                BoardChoice::Hidraw => Some(wii_balance_board::TransportChoice::Hidraw),
                BoardChoice::Evdev => Some(wii_balance_board::TransportChoice::Evdev),
                BoardChoice::Emulated | BoardChoice::None => None,
            };
            if s.board == BoardChoice::Emulated {
                match emulated_board(s.seed, s.subject_seed) {
                    Ok(board) => v.push(Box::new(BoardDeviceSource {
                        connector: wii_balance_board::source::emulator_connector(
                            board,
                            wii_balance_board::SessionConfig::default(),
                        ),
                        tare_path: config.daemon.state_dir.join("board-tare.json"),
                        clock: mono,
                        config: wii_balance_board::SourceConfig {
                            tare_on_start: false,
                            ..wii_balance_board::SourceConfig::default()
                        },
                        tare: tare.clone(),
                    })),
                    Err(e) => tracing::error!("emulated board: {e}"),
                }
            }
            if let Some(choice) = choice {
                v.push(Box::new(BoardDeviceSource {
                    connector: wii_balance_board::SystemConnector::new(choice),
                    tare_path: config.daemon.state_dir.join("board-tare.json"),
                    clock: mono,
                    config: wii_balance_board::SourceConfig::default(),
                    tare: tare.clone(),
                }));
            }
            match skeleton_source(config, mono) {
                Ok(Some(src)) => v.push(src),
                Ok(None) => {}
                Err(e) => return Err(e),
            }
            if v.is_empty() {
                tracing::warn!("source.kind = \"devices\" but no device is configured");
            }
            Ok((v, Some(Arc::new(mono))))
        }
    }
}

/// The configured skeleton source (devices mode). The Kinect's forest is loaded here, before
/// any thread starts, so a missing forest stops the daemon with a message that says where to
/// get it instead of running without skeletons.
fn skeleton_source(
    config: &DaemonConfig,
    mono: MonotonicClock,
) -> Result<Option<Box<dyn Source>>, String> {
    let s = &config.source;
    Ok(match s.skeleton {
        SkeletonChoice::None => None,
        SkeletonChoice::Kinect => {
            let started = std::time::Instant::now();
            let forest = Arc::new(config.kinect.load_forest()?);
            tracing::info!(
                "kinect: forest loaded from {} in {:.1} s",
                config.kinect.forest_dir.display(),
                started.elapsed().as_secs_f64()
            );
            Some(Box::new(SkeletonSourceTask::new(
                KinectSkeletonSource::new(config.kinect.clone(), forest, mono),
            )))
        }
        SkeletonChoice::Recording => Some(Box::new(SkeletonSourceTask::new(
            RecordingSkeletonSource::new(
                s.skeleton_recording.clone().unwrap_or_default(),
                mono,
                s.repeat,
            ),
        ))),
        SkeletonChoice::Bridge => {
            let bridge =
                BridgeSource::bind(&config.bridge, mono).map_err(|e| format!("bridge: {e}"))?;
            tracing::info!(
                "bridge: listening for a body tracker on {}",
                bridge.local_addr()
            );
            Some(Box::new(SkeletonSourceTask::new(bridge)))
        }
    })
}

/// An emulated Balance Board whose loads follow a simulated session's board records (looping).
pub fn emulated_board(
    seed: u64,
    subject_seed: u64,
) -> Result<wii_balance_board::EmulatedBoard, String> {
    let mut config = crate::simulate::SimulationConfig::new(seed);
    config.subject_seed = subject_seed;
    let session = crate::simulate::simulate(&config).map_err(|e| e.to_string())?;
    let loads: Vec<(f64, [f64; 4])> = session
        .records
        .iter()
        .filter_map(|r| match r {
            crate::recording::Record::Board(b) => Some((b.t, b.kg)),
            _ => None,
        })
        .collect();
    if loads.is_empty() {
        return Err("the simulated session has no board records".to_string());
    }
    let duration = loads[loads.len() - 1].0.max(1.0);
    let mut i = 0usize;
    Ok(wii_balance_board::EmulatedBoard::new(
        wii_balance_board::EmulatorConfig::default(),
        move |_, since_start| {
            let t = since_start.as_secs_f64() % duration;
            if t < loads[i].0 {
                i = 0;
            }
            while i + 1 < loads.len() && loads[i + 1].0 <= t {
                i += 1;
            }
            loads[i].1
        },
    ))
}

fn notify(state: &[sd_notify::NotifyState]) {
    if let Err(e) = sd_notify::notify(state) {
        tracing::debug!("sd_notify: {e}");
    }
}

/// Runs the daemon until SIGTERM or SIGINT.
pub fn run(config_path: Option<&Path>, overrides: &Overrides) -> Result<(), String> {
    let config = load_config(config_path, overrides)?;
    let state_dir = &config.daemon.state_dir;
    std::fs::create_dir_all(state_dir).map_err(|e| format!("{}: {e}", state_dir.display()))?;
    let store = Store::open(&config.store_path()).map_err(|e| e.to_string())?;
    let hub = Arc::new(config.server.hub());
    let listener = server::bind(&config.server.socket, config.server.socket_mode)
        .map_err(|e| format!("{}: {e}", config.server.socket.display()))?;

    let mono = MonotonicClock::new();
    let tare = TareRequest::default();
    let (sources, clock) = sources(&config, mono, &tare)?;
    let (sink, events) = SampleSink::channel(config.source.channel_capacity);
    let (cmd_tx, cmd_rx) = crossbeam_channel::bounded(64);
    let (ctl_tx, ctl_rx) = crossbeam_channel::unbounded();
    let mut pipeline = DaemonPipeline::new(config.clone(), clock, hub.clone(), Some(store))?;
    if config.source.kind == SourceKind::Devices && config.source.board != BoardChoice::None {
        pipeline.set_tare_request(tare);
    }

    let watchdog = config.daemon.watchdog && sd_notify::watchdog_enabled().is_some();
    let pipeline_thread = std::thread::Builder::new()
        .name("pipeline".into())
        .spawn(move || {
            pipeline.run(events, cmd_rx, ctl_rx, move || {
                if watchdog {
                    notify(&[sd_notify::NotifyState::Watchdog]);
                }
            })
        })
        .map_err(|e| format!("cannot start the pipeline thread: {e}"))?;
    let stop = StopFlag::new();
    let mut source_threads = Vec::new();
    for s in sources {
        let name = s.name();
        match spawn_source(s, sink.clone(), stop.clone()) {
            Ok(t) => source_threads.push(t),
            Err(e) => tracing::error!("cannot start source {name}: {e}"),
        }
    }

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the async runtime: {e}"))?;
    let socket = config.server.socket.clone();
    let options = server::ServeOptions {
        shutdown_grace: Duration::from_millis(800),
        ..config.server.serve_options()
    };
    let served: Result<(), String> = runtime.block_on(async move {
        use tokio::signal::unix::{signal, SignalKind};
        let (shutdown_tx, shutdown_rx) = tokio::sync::watch::channel(false);
        let mut server = tokio::spawn(server::serve_with(
            listener,
            hub,
            cmd_tx,
            shutdown_rx,
            options,
        ));
        let mut term = signal(SignalKind::terminate()).map_err(|e| e.to_string())?;
        let mut int = signal(SignalKind::interrupt()).map_err(|e| e.to_string())?;
        let mut hup = signal(SignalKind::hangup()).map_err(|e| e.to_string())?;
        tracing::info!("sescd listening on {}", socket.display());
        eprintln!("sescd: listening on {}", socket.display());
        notify(&[
            sd_notify::NotifyState::Ready,
            sd_notify::NotifyState::Status("listening"),
        ]);
        let mut result = Ok(());
        loop {
            tokio::select! {
                _ = term.recv() => { tracing::info!("SIGTERM: stopping"); break }
                _ = int.recv() => { tracing::info!("SIGINT: stopping"); break }
                _ = hup.recv() => {
                    notify(&[sd_notify::NotifyState::Reloading]);
                    match config_path {
                        Some(p) => match load_config(Some(p), overrides) {
                            Ok(c) => { let _ = ctl_tx.send(Control::Reload(Box::new(c))); }
                            Err(e) => tracing::error!("SIGHUP: configuration not reloaded: {e}"),
                        },
                        None => tracing::info!("SIGHUP: no configuration file to reload"),
                    }
                    notify(&[sd_notify::NotifyState::Ready]);
                }
                r = &mut server => {
                    result = match r {
                        Ok(Ok(())) => Ok(()),
                        Ok(Err(e)) => Err(format!("server: {e}")),
                        Err(e) => Err(format!("server task: {e}")),
                    };
                    break;
                }
            }
        }
        notify(&[sd_notify::NotifyState::Stopping]);
        let _ = shutdown_tx.send(true);
        if !server.is_finished() {
            let _ = tokio::time::timeout(Duration::from_secs(1), &mut server).await;
        }
        let _ = ctl_tx.send(Control::Stop);
        result
    });
    runtime.shutdown_timeout(Duration::from_millis(200));
    stop.stop();
    let deadline = Instant::now() + Duration::from_millis(800);
    if pipeline_thread.join().is_err() {
        tracing::error!("the pipeline thread panicked");
    }
    for t in source_threads {
        while !t.is_finished() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
        }
        if t.is_finished() {
            let _ = t.join();
        }
    }
    let _ = std::fs::remove_file(&config.server.socket);
    served
}
