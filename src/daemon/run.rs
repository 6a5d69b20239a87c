//! `sesc daemon`: wires the parts together and handles the process's life: systemd readiness
//! and watchdog, SIGTERM/SIGINT (stop within 2 s, exit 0), SIGHUP (reload the configuration).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::daemon::clock::MonotonicClock;
use crate::daemon::config::{ConfigError, DaemonConfig, SourceKind};
use crate::daemon::lock::{lock_state_dir, LockError};
use crate::daemon::pipeline_thread::{Control, DaemonPipeline};
use crate::daemon::sources::{self, SampleSink, SourceError, StopFlag, TareRequest};
use crate::server;
use crate::settings::SettingsError;
use crate::store::{Store, StoreError};

/// Why the daemon could not start, or stopped on an error.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// The file could not be read or parsed (the message names the file and the key).
    #[error(transparent)]
    Settings(#[from] SettingsError),
    /// A value the daemon cannot run with, from the file named or the defaults.
    #[error("{origin}: {source}")]
    Config {
        origin: String,
        #[source]
        source: ConfigError,
    },
    #[error(transparent)]
    Sources(#[from] SourceError),
    #[error(transparent)]
    Store(#[from] StoreError),
    /// Another daemon holds the state directory (or it cannot be locked).
    #[error(transparent)]
    Lock(#[from] LockError),
    /// The signal path refused the configuration.
    #[error("signal path: {0}")]
    Pipeline(#[from] crate::signal::SignalError),
    /// Something the daemon needs from the system: the state directory, the socket, a thread,
    /// the runtime, the signals.
    #[error("{what}: {source}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
    #[error("server task: {0}")]
    ServerTask(#[from] tokio::task::JoinError),
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> DaemonError {
    let what = what.into();
    move |source| DaemonError::Io { what, source }
}

/// Command-line overrides of the configuration file (for development and tests).
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    pub state_dir: Option<PathBuf>,
    pub socket: Option<PathBuf>,
    pub replay: Option<PathBuf>,
    pub speed: Option<f64>,
}

/// Loads the configuration (the embedded defaults without a file) with the overrides applied.
pub fn load_config(path: Option<&Path>, o: &Overrides) -> Result<DaemonConfig, DaemonError> {
    let mut c = match path {
        Some(p) => DaemonConfig::from_file(p)?,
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
    c.check().map_err(|source| DaemonError::Config {
        origin: path.map_or("defaults".to_string(), |p| p.display().to_string()),
        source,
    })?;
    Ok(c)
}

fn notify(state: &[sd_notify::NotifyState]) {
    if let Err(e) = sd_notify::notify(state) {
        tracing::debug!("sd_notify: {e}");
    }
}

/// Runs the daemon until SIGTERM or SIGINT.
pub fn run(config_path: Option<&Path>, overrides: &Overrides) -> Result<(), DaemonError> {
    run_with_report(config_path, overrides, None)
}

/// [`run`], the dashboard serving session reports made by `report` (`sesc daemon` hands in
/// `sesc report`'s code, which lives in the binary).
pub fn run_with_report(
    config_path: Option<&Path>,
    overrides: &Overrides,
    report: Option<crate::web::routes::ReportFn>,
) -> Result<(), DaemonError> {
    let config = load_config(config_path, overrides)?;
    // Reads the control token: a bad token file stops the start before anything is touched.
    let serve_options = config
        .server
        .serve_options()
        .map_err(|e| DaemonError::Config {
            origin: config_path.map_or("defaults".into(), |p| p.display().to_string()),
            source: e.into(),
        })?;
    // The dashboard's address and token (its file read now, like the socket's).
    let web = config.web.prepare().map_err(|e| DaemonError::Config {
        origin: config_path.map_or("defaults".into(), |p| p.display().to_string()),
        source: e.into(),
    })?;
    // Before anything in the state directory or the socket is touched: a second daemon started
    // by mistake must change nothing (issue 12).
    let _lock = lock_state_dir(&config.daemon.state_dir)?;
    let store = Store::open(&config.store_path())?;
    let hub = Arc::new(config.server.hub());
    let listener = server::bind(&config.server.socket, config.server.socket_mode)
        .map_err(io(config.server.socket.display().to_string()))?;

    // The dashboard is a view of the daemon, not its job: when its port is taken the daemon
    // runs on without it, and says so (the socket, the store and the recordings still work).
    let web_listener = web.and_then(|w| match std::net::TcpListener::bind(w.listen) {
        Ok(l) => Some((l, w)),
        Err(e) => {
            tracing::error!("web.listen {}: {e}: the dashboard is not served", w.listen);
            eprintln!(
                "sescd: the dashboard is NOT served: web.listen {}: {e}",
                w.listen
            );
            None
        }
    });

    let mono = MonotonicClock::new();
    let tare = TareRequest::default();
    // the forest loads on the Kinect's thread, the emulated board's session is simulated on
    // the board's: clients get their hello meanwhile
    let built = sources::from_config(
        &config.sources(),
        mono,
        &tare,
        sources::SlowLoad::OnSourceThread,
    )?;
    let (sink, events) = SampleSink::channel(config.source.channel_capacity);
    let (cmd_tx, cmd_rx) = crossbeam_channel::bounded(64);
    let (ctl_tx, ctl_rx) = crossbeam_channel::unbounded();
    let mut pipeline = DaemonPipeline::new(config.clone(), built.clock, hub.clone(), Some(store))?;
    if built.board {
        pipeline.set_tare_request(tare);
    }
    if let Some(cue) = built.cue.clone() {
        pipeline.set_subject_cue(cue);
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
        .map_err(io("cannot start the pipeline thread"))?;
    let stop = StopFlag::new();
    let mut source_threads = Vec::new();
    for s in built.sources {
        let name = s.name();
        match sources::spawn(s, sink.clone(), stop.clone()) {
            Ok(t) => source_threads.push(t),
            Err(e) => tracing::error!("cannot start source {name}: {e}"),
        }
    }

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(io("cannot start the async runtime"))?;
    let socket = config.server.socket.clone();
    let options = server::ServeOptions {
        shutdown_grace: Duration::from_millis(800),
        ..serve_options
    };
    let store_path = config.store_path();
    let signal_settings = config.signal;
    let served: Result<(), DaemonError> = runtime.block_on(async move {
        use tokio::signal::unix::{signal, SignalKind};
        let (shutdown_tx, shutdown_rx) = tokio::sync::watch::channel(false);
        let mut web_task = web_listener.map(|(listener, w)| {
            let url = match listener.local_addr() {
                Ok(a) => format!("http://{a}/"),
                Err(_) => format!("http://{}/", w.listen),
            };
            let state = crate::web::WebState {
                hub: Arc::clone(&hub),
                commands: cmd_tx.clone(),
                options: Arc::new(server::ServeOptions {
                    access: server::Access::for_this_process(
                        server::ControlPeers::None,
                        w.token.clone(),
                        None,
                    ),
                    ..options.clone()
                }),
                token: w.token.clone(),
                hosts: w.hosts.clone(),
                store_path,
                shutdown: shutdown_rx.clone(),
                streams_open: Default::default(),
                signal: signal_settings,
                report,
                tickets: Default::default(),
            };
            let access = if w.token.is_some() {
                "token required"
            } else {
                "read-only: no token"
            };
            tracing::info!("dashboard on {url} ({access})");
            eprintln!("sescd: dashboard on {url} ({access})");
            tokio::spawn(crate::web::serve(listener, state))
        });
        let mut server = tokio::spawn(server::serve_with(
            listener,
            hub,
            cmd_tx,
            shutdown_rx,
            options,
        ));
        let mut term = signal(SignalKind::terminate()).map_err(io("SIGTERM"))?;
        let mut int = signal(SignalKind::interrupt()).map_err(io("SIGINT"))?;
        let mut hup = signal(SignalKind::hangup()).map_err(io("SIGHUP"))?;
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
                        Ok(Err(e)) => Err(io("server")(e)),
                        Err(e) => Err(DaemonError::ServerTask(e)),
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
        if let Some(web) = web_task.as_mut() {
            match tokio::time::timeout(Duration::from_millis(500), web).await {
                Ok(Ok(Err(e))) => tracing::error!("dashboard: {e}"),
                Err(_) => tracing::debug!("dashboard: connections still open at shutdown"),
                _ => {}
            }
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
