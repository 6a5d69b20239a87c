//! The Wii Balance Board through its driver crate (any [`Connector`]: the system's devices, or
//! the emulated board in tests), samples stamped on arrival with the monotonic clock.

use std::path::PathBuf;
use std::time::Duration;

use wii_balance_board::{BoardEvent, BoardSource, Connector, JsonTareStore, SourceConfig};

use super::{Source, SourceEvent, TareRequest};
use crate::daemon::clock::MonotonicClock;
use crate::recording::BoardSample;

const NAME: &str = "board";

/// Events taken from the driver per poll beyond the first (no waiting for them).
const MAX_BATCH: usize = 256;

/// The board: the driver thread is started on the first poll.
pub struct BoardDeviceSource<C: Connector + 'static> {
    connector: Option<C>,
    tare_path: PathBuf,
    clock: MonotonicClock,
    config: SourceConfig,
    /// Set by the pipeline's `tare` command.
    tare: TareRequest,
    board: Option<BoardSource>,
}

impl<C: Connector + 'static> BoardDeviceSource<C> {
    pub fn new(
        connector: C,
        tare_path: PathBuf,
        clock: MonotonicClock,
        config: SourceConfig,
        tare: TareRequest,
    ) -> BoardDeviceSource<C> {
        BoardDeviceSource {
            connector: Some(connector),
            tare_path,
            clock,
            config,
            tare,
            board: None,
        }
    }

    fn event(&self, event: BoardEvent) -> Option<SourceEvent> {
        Some(match event {
            BoardEvent::Sample(s) => {
                let mut b = BoardSample::new(self.clock.seconds_at(s.at), s.kg);
                b.raw = s.raw;
                b.temp = s.temp.map(f64::from);
                b.battery = s.battery.map(f64::from);
                b.device_t = s.device_t.map(|d| d.as_secs_f64());
                SourceEvent::Board(b)
            }
            BoardEvent::Connected { address, transport } => {
                SourceEvent::connected(NAME, format!("{address} over {}", transport.name()))
            }
            BoardEvent::Disconnected { reason } => SourceEvent::disconnected(NAME, reason),
            BoardEvent::Rate { hz } => {
                tracing::debug!("board: {hz:.1} samples/s");
                return None;
            }
            BoardEvent::Tared {
                address,
                offsets_kg,
            } => {
                tracing::info!("board {address}: tare {offsets_kg:?} kg");
                SourceEvent::Tare {
                    source: NAME.into(),
                    detail: format!("{address}: tared, offsets {offsets_kg:.3?} kg"),
                }
            }
            BoardEvent::TareRejected { reason } => {
                tracing::warn!("board: tare refused: {reason}");
                SourceEvent::Tare {
                    source: NAME.into(),
                    detail: format!("tare refused: {reason}"),
                }
            }
        })
    }
}

impl<C: Connector + 'static> Source for BoardDeviceSource<C> {
    fn name(&self) -> String {
        NAME.to_string()
    }

    fn poll(&mut self, timeout: Duration, out: &mut Vec<SourceEvent>) -> bool {
        if self.board.is_none() {
            let Some(connector) = self.connector.take() else {
                return false;
            };
            let store = JsonTareStore::new(self.tare_path.clone());
            match BoardSource::spawn(connector, store, self.config.clone()) {
                Ok(b) => self.board = Some(b),
                Err(e) => {
                    tracing::error!("board: cannot start the driver thread: {e}");
                    return false;
                }
            }
        }
        let Some(board) = self.board.as_ref() else {
            return false;
        };
        if self.tare.take() {
            board.request_tare();
        }
        let Ok(first) = board.events().recv_timeout(timeout) else {
            return true;
        };
        let mut events = vec![first];
        events.extend(board.events().try_iter().take(MAX_BATCH));
        out.extend(events.into_iter().filter_map(|e| self.event(e)));
        true
    }

    fn close(&mut self) {
        if let Some(b) = self.board.take() {
            b.stop();
        }
    }
}
