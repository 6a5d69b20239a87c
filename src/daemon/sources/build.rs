//! The one place sources are built: a validated configuration in, the running sources out.
//! The daemon (`[source]`, `[kinect]`, `[bridge]`: `DaemonConfig::sources`) and `sesc record`
//! (its flags) both describe what they want as a [`SourcesSpec`] and call [`from_config`].

use std::path::PathBuf;
use std::sync::Arc;

use wii_balance_board::{SourceConfig, TransportChoice};

use super::bridge::{BridgeError, BridgeSettings, BridgeSource};
use super::deferred::DeferredSource;
use super::kinect::{KinectConfigError, KinectSettings, KinectSkeletonSource};
use super::{
    BoardDeviceSource, Delivery, GuidedSource, RecordingSkeletonSource, ReplaySource,
    SimulatedSource, Source, SubjectCue, TareRequest,
};
use crate::daemon::clock::{Clock, MonotonicClock};

/// The loads of an emulated Balance Board.
#[derive(Debug, Clone, PartialEq)]
pub enum EmulatedLoads {
    /// The same kilograms on the four sensors, always.
    Constant([f64; 4]),
    /// The board records of a simulated session, looping.
    Simulated { seed: u64, subject_seed: u64 },
}

/// Which Balance Board, and where its tare is kept.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardSpec {
    pub device: BoardDevice,
    pub tare_path: PathBuf,
}

#[derive(Debug, Clone, PartialEq)]
pub enum BoardDevice {
    /// The system's board, over this transport.
    System(TransportChoice),
    /// The driver's emulator behind the same driver code.
    Emulated(EmulatedLoads),
}

/// Which skeleton source runs beside the board.
#[derive(Debug, Clone, PartialEq)]
pub enum SkeletonSpec {
    Kinect(KinectSettings),
    Bridge(BridgeSettings),
    /// A recording's skeletons in real time.
    Recording {
        path: PathBuf,
        repeat: bool,
    },
}

/// What sources to run.
#[derive(Debug, Clone, PartialEq)]
pub enum SourcesSpec {
    Simulated {
        subject_seed: u64,
        seed: u64,
        sessions: u64,
        speed: f64,
        start_delay_s: f64,
    },
    Replay {
        path: PathBuf,
        speed: f64,
        repeat: bool,
        start_delay_s: f64,
    },
    /// The simulated subject on the board, following the assessments' prompts.
    Guided {
        subject_seed: u64,
        seed: u64,
        speed: f64,
        start_delay_s: f64,
        /// Stop the subject's time while the daemon waits for a command.
        pause_while_waiting: bool,
    },
    Devices {
        board: Option<BoardSpec>,
        skeleton: Option<SkeletonSpec>,
    },
}

/// Why the sources could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The Kinect's forest (the message says where to get it).
    #[error(transparent)]
    Kinect(#[from] KinectConfigError),
    #[error("bridge: {0}")]
    Bridge(#[from] BridgeError),
}

/// The built sources, and the clock the pipeline runs on (None: the events' own times).
pub struct Built {
    pub sources: Vec<Box<dyn Source>>,
    pub clock: Option<Arc<dyn Clock>>,
    /// The tare request reaches a board (the `tare` command has somewhere to go).
    pub board: bool,
    /// A simulated subject listens to the assessments' prompts here.
    pub cue: Option<SubjectCue>,
}

/// When the slow part of building a source happens: the Kinect's forest (seconds from bzip2
/// without its cache), the emulated board's simulated session (seconds of simulation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SlowLoad {
    /// In [`from_config`], before it returns (`sesc record`: its device timeout starts after).
    Now,
    /// On the source's thread, the source `loading` meanwhile (the daemon: it listens and
    /// greets clients first). Missing forest files still stop [`from_config`].
    OnSourceThread,
}

/// Builds the sources of `spec`. Device samples are stamped with `mono`; the board watches
/// `tare`. The Kinect's forest files are checked here, before any thread starts, so a missing
/// forest stops the caller with a message that says where to get it; `slow` says when the
/// forest is loaded and the emulated board's session simulated.
pub fn from_config(
    spec: &SourcesSpec,
    mono: MonotonicClock,
    tare: &TareRequest,
    slow: SlowLoad,
) -> Result<Built, SourceError> {
    match spec {
        SourcesSpec::Simulated {
            subject_seed,
            seed,
            sessions,
            speed,
            start_delay_s,
        } => Ok(Built {
            sources: vec![Box::new(SimulatedSource::new(
                *subject_seed,
                *seed,
                *sessions,
                *speed,
                *start_delay_s,
            ))],
            clock: None,
            board: false,
            cue: None,
        }),
        SourcesSpec::Replay {
            path,
            speed,
            repeat,
            start_delay_s,
        } => Ok(Built {
            sources: vec![Box::new(ReplaySource::new(
                path.clone(),
                *speed,
                *repeat,
                *start_delay_s,
            ))],
            clock: None,
            board: false,
            cue: None,
        }),
        SourcesSpec::Guided {
            subject_seed,
            seed,
            speed,
            start_delay_s,
            pause_while_waiting,
        } => {
            let cue = SubjectCue::default();
            Ok(Built {
                sources: vec![Box::new(GuidedSource::new(
                    *subject_seed,
                    *seed,
                    *speed,
                    *start_delay_s,
                    *pause_while_waiting,
                    cue.clone(),
                ))],
                clock: None,
                board: false,
                cue: Some(cue),
            })
        }
        SourcesSpec::Devices { board, skeleton } => {
            let mut sources: Vec<Box<dyn Source>> = Vec::new();
            if let Some(b) = board {
                sources.extend(board_source(b, mono, tare, slow));
            }
            if let Some(s) = skeleton {
                sources.push(skeleton_source(s, mono, slow)?);
            }
            if sources.is_empty() {
                tracing::warn!("source.kind = \"devices\" but no device is configured");
            }
            Ok(Built {
                sources,
                clock: Some(Arc::new(mono)),
                board: board.is_some(),
                cue: None,
            })
        }
    }
}

/// The board source (None: an emulated board that cannot be built now, logged).
fn board_source(
    spec: &BoardSpec,
    mono: MonotonicClock,
    tare: &TareRequest,
    slow: SlowLoad,
) -> Option<Box<dyn Source>> {
    let tare_path = spec.tare_path.clone();
    let tare = tare.clone();
    if let (
        BoardDevice::Emulated(EmulatedLoads::Simulated { seed, subject_seed }),
        SlowLoad::OnSourceThread,
    ) = (&spec.device, slow)
    {
        let detail = format!(
            "simulating the emulated board's session (seed {seed}, subject seed {subject_seed})"
        );
        let spec = spec.clone();
        return Some(Box::new(DeferredSource::new(
            "board",
            detail,
            Delivery::DropOldest,
            Box::new(move || {
                board_source(&spec, mono, &tare, SlowLoad::Now)
                    .ok_or_else(|| "the emulated board could not be built (see the log)".into())
            }),
        )));
    }
    Some(match &spec.device {
        BoardDevice::System(choice) => Box::new(BoardDeviceSource::new(
            wii_balance_board::SystemConnector::new(*choice),
            tare_path,
            mono,
            SourceConfig::default(),
            tare,
        )),
        BoardDevice::Emulated(loads) => {
            let board = match loads {
                EmulatedLoads::Constant(kg) => wii_balance_board::EmulatedBoard::constant(
                    wii_balance_board::EmulatorConfig::default(),
                    *kg,
                ),
                EmulatedLoads::Simulated { seed, subject_seed } => {
                    match emulated_board(*seed, *subject_seed) {
                        Ok(b) => b,
                        Err(e) => {
                            tracing::error!("emulated board: {e}");
                            return None;
                        }
                    }
                }
            };
            Box::new(BoardDeviceSource::new(
                wii_balance_board::source::emulator_connector(
                    board,
                    wii_balance_board::SessionConfig::default(),
                ),
                tare_path,
                mono,
                SourceConfig {
                    tare_on_start: false,
                    ..SourceConfig::default()
                },
                tare,
            ))
        }
    })
}

fn skeleton_source(
    spec: &SkeletonSpec,
    mono: MonotonicClock,
    slow: SlowLoad,
) -> Result<Box<dyn Source>, SourceError> {
    Ok(match spec {
        SkeletonSpec::Kinect(settings) if slow == SlowLoad::OnSourceThread => {
            settings.check_forest_files()?;
            Box::new(KinectSkeletonSource::loading(settings.clone(), mono))
        }
        SkeletonSpec::Kinect(settings) => {
            Box::new(KinectSkeletonSource::load(settings.clone(), mono)?)
        }
        SkeletonSpec::Recording { path, repeat } => {
            Box::new(RecordingSkeletonSource::new(path.clone(), mono, *repeat))
        }
        SkeletonSpec::Bridge(settings) => {
            let bridge = BridgeSource::bind(settings, mono)?;
            tracing::info!(
                "bridge: listening for a body tracker on {}",
                bridge.local_addr()
            );
            Box::new(bridge)
        }
    })
}

/// An emulated Balance Board whose loads follow a simulated session's board records (looping).
fn emulated_board(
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
