//! BoardSource end to end against the emulator: events, tare, drop-outs, the full channel.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use wii_balance_board::emulator::{EmulatedBoard, EmulatorConfig, Fault, HostCommand, Pacing};
use wii_balance_board::source::emulator_connector;
use wii_balance_board::tare::{MemoryTareStore, Tare, TareConfig, TareStore};
use wii_balance_board::{
    BoardEvent, BoardSource, Connection, Connector, SessionConfig, SessionError, SourceConfig,
    TransportKind,
};

const LOAD: [f64; 4] = [21.03, 18.77, 19.40, 17.02];
const ADDRESS: &str = "00:1F:C5:00:00:01";

fn session() -> SessionConfig {
    SessionConfig {
        reply_timeout: Duration::from_millis(200),
        ..SessionConfig::default()
    }
}

fn config() -> SourceConfig {
    SourceConfig {
        backoff_initial: Duration::from_millis(20),
        backoff_max: Duration::from_millis(200),
        rate_interval: Duration::from_millis(500),
        poll_timeout: Duration::from_millis(20),
        tare_on_start: false,
        ..SourceConfig::default()
    }
}

/// Collects events for `d`, or until `done` says so.
fn collect(
    src: &BoardSource,
    d: Duration,
    mut done: impl FnMut(&[BoardEvent]) -> bool,
) -> Vec<BoardEvent> {
    let end = Instant::now() + d;
    let mut out = Vec::new();
    while Instant::now() < end && !done(&out) {
        if let Ok(ev) = src.events().recv_timeout(Duration::from_millis(20)) {
            out.push(ev);
        }
    }
    out
}

fn samples(evs: &[BoardEvent]) -> Vec<wii_balance_board::Sample> {
    evs.iter()
        .filter_map(|e| match e {
            BoardEvent::Sample(s) => Some(*s),
            _ => None,
        })
        .collect()
}

fn close(a: [f64; 4], b: [f64; 4], tol: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

#[test]
fn streams_kg_with_arrival_stamps_and_rate() {
    let board = EmulatedBoard::constant(EmulatorConfig::default(), LOAD);
    let src = BoardSource::spawn(
        emulator_connector(board.clone(), session()),
        MemoryTareStore::new(),
        config(),
    )
    .unwrap();
    let evs = collect(&src, Duration::from_secs(3), |e| {
        e.iter()
            .filter(|e| matches!(e, BoardEvent::Rate { .. }))
            .count()
            >= 2
    });
    src.stop();
    assert_eq!(
        evs[0],
        BoardEvent::Connected {
            address: ADDRESS.into(),
            transport: TransportKind::Emulator
        }
    );
    let ss = samples(&evs);
    assert!(ss.len() >= 60, "{} samples", ss.len());
    for s in &ss {
        assert!(close(s.kg, LOAD, 0.0051), "{:?}", s.kg);
        assert_eq!(
            s.raw,
            Some(wii_balance_board::Calibration::tv1().to_raw(LOAD))
        );
        assert_eq!(
            (s.temp, s.battery, s.button),
            (Some(0x19), Some(0x98), false)
        );
        assert_eq!(s.device_t, None);
    }
    assert!(
        ss.windows(2).all(|w| w[0].at <= w[1].at),
        "arrival stamps never go back"
    );
    let rates: Vec<f64> = evs
        .iter()
        .filter_map(|e| match e {
            BoardEvent::Rate { hz } => Some(*hz),
            _ => None,
        })
        .collect();
    // The second window is entirely in steady streaming.
    assert!((70.0..=130.0).contains(&rates[1]), "{rates:?}");
}

#[test]
fn tare_at_start_zeroes_the_empty_board_and_is_stored() {
    const EMPTY: [f64; 4] = [0.3, -0.2, 0.5, 0.1];
    const PERSON: [f64; 4] = [20.0, 18.0, 21.0, 19.0];
    let t_person = Duration::from_millis(800);
    let board = EmulatedBoard::new(EmulatorConfig::default(), move |_, t| {
        if t < t_person {
            EMPTY
        } else {
            PERSON
        }
    });
    let store = MemoryTareStore::new();
    let cfg = SourceConfig {
        tare_on_start: true,
        tare: TareConfig {
            duration: Duration::from_millis(300),
            ..TareConfig::default()
        },
        ..config()
    };
    let src = BoardSource::spawn(
        emulator_connector(board.clone(), session()),
        store.clone(),
        cfg,
    )
    .unwrap();
    let evs = collect(&src, Duration::from_secs(3), |e| {
        samples(e).last().is_some_and(|s| s.kg[0] > 15.0)
    });
    let offsets = evs
        .iter()
        .find_map(|e| match e {
            BoardEvent::Tared {
                address,
                offsets_kg,
            } => {
                assert_eq!(address, ADDRESS);
                Some(*offsets_kg)
            }
            _ => None,
        })
        .expect("a Tared event");
    assert!(close(offsets, EMPTY, 0.0051), "{offsets:?}");
    let stored = store.clone().load(ADDRESS).unwrap().expect("stored");
    assert_eq!(stored.offsets_kg, offsets);
    assert!(stored.samples >= 20);
    // Before the tare completed samples were untared; after it, the empty board reads ~0.
    let tared_at = evs
        .iter()
        .position(|e| matches!(e, BoardEvent::Tared { .. }))
        .unwrap();
    let after = samples(&evs[tared_at..]);
    let empty_after: Vec<_> = after.iter().filter(|s| s.kg[0] < 5.0).collect();
    assert!(!empty_after.is_empty());
    for s in empty_after {
        assert!(close(s.kg, [0.0; 4], 0.011), "{:?}", s.kg);
    }
    let want = std::array::from_fn(|i| PERSON[i] - EMPTY[i]);
    assert!(close(after.last().unwrap().kg, want, 0.011));

    // A tare asked for while someone stands on the board is rejected; offsets stay.
    src.request_tare();
    let evs = collect(&src, Duration::from_secs(2), |e| {
        e.iter()
            .any(|e| matches!(e, BoardEvent::TareRejected { .. }))
    });
    assert!(evs
        .iter()
        .any(|e| matches!(e, BoardEvent::TareRejected { reason } if reason.contains("not empty"))));
    assert_eq!(
        store.clone().load(ADDRESS).unwrap().unwrap().offsets_kg,
        offsets
    );
    assert!(close(samples(&evs).last().unwrap().kg, want, 0.011));
    src.stop();
}

#[test]
fn a_drop_out_gives_disconnected_then_connected_and_samples_again() {
    let board = EmulatedBoard::constant(EmulatorConfig::default(), LOAD);
    let mut store = MemoryTareStore::new();
    let stored = Tare {
        offsets_kg: [1.0, 1.0, 1.0, 1.0],
        samples: 200,
        taken_unix_s: 1,
    };
    store.save(ADDRESS, &stored).unwrap();
    board.inject_after(30, Fault::Disconnect(Duration::from_millis(300)));
    let src = BoardSource::spawn(
        emulator_connector(board.clone(), session()),
        store,
        config(),
    )
    .unwrap();
    let evs = collect(&src, Duration::from_secs(4), |e| {
        let connected = e
            .iter()
            .filter(|e| matches!(e, BoardEvent::Connected { .. }))
            .count();
        connected >= 2 && samples(e).len() >= 50
    });
    src.stop();
    let kinds: Vec<&str> = evs
        .iter()
        .filter_map(|e| match e {
            BoardEvent::Connected { .. } => Some("C"),
            BoardEvent::Disconnected { .. } => Some("D"),
            _ => None,
        })
        .collect();
    assert_eq!(kinds, vec!["C", "D", "C"], "one Disconnected per outage");
    let d = evs
        .iter()
        .position(|e| matches!(e, BoardEvent::Disconnected { .. }))
        .unwrap();
    let c2 = evs
        .iter()
        .rposition(|e| matches!(e, BoardEvent::Connected { .. }))
        .unwrap();
    assert_eq!(samples(&evs[..d]).len(), 30);
    assert!(samples(&evs[c2..]).len() >= 20, "streams again");
    // The stored tare applies to both connections.
    let want = LOAD.map(|k| k - 1.0);
    assert!(samples(&evs).iter().all(|s| close(s.kg, want, 0.0051)));
    assert_eq!(board.outages(), 1);
    let inits = board
        .log()
        .iter()
        .filter(|c| **c == HostCommand::StatusRequest)
        .count();
    assert_eq!(inits, 2, "initialised again after reconnection");
    assert!(board.protected_writes().is_empty());
}

#[test]
fn status_reports_while_streaming_do_not_stop_the_stream() {
    let board = EmulatedBoard::constant(EmulatorConfig::default(), LOAD);
    for k in 1..=3 {
        board.inject_after(20 * k, Fault::Status);
    }
    let src = BoardSource::spawn(
        emulator_connector(board.clone(), session()),
        MemoryTareStore::new(),
        config(),
    )
    .unwrap();
    let evs = collect(&src, Duration::from_secs(3), |e| samples(e).len() >= 100);
    src.stop();
    assert!(samples(&evs).len() >= 100);
    assert!(!evs
        .iter()
        .any(|e| matches!(e, BoardEvent::Disconnected { .. })));
    let drms = board
        .log()
        .iter()
        .filter(|c| {
            matches!(
                c,
                HostCommand::Drm {
                    continuous: true,
                    mode: 0x34
                }
            )
        })
        .count();
    assert!(drms >= 4, "initial DRM + one per status report, got {drms}");
}

#[test]
fn garbage_during_streaming_is_survived() {
    let board = EmulatedBoard::constant(EmulatorConfig::default(), LOAD);
    board.inject_after(10, Fault::Short);
    board.inject_after(11, Fault::Garbage(vec![0x34]));
    board.inject_after(12, Fault::Garbage(vec![0x99, 1, 2, 3]));
    board.inject_after(13, Fault::AllFf);
    let src = BoardSource::spawn(
        emulator_connector(board.clone(), session()),
        MemoryTareStore::new(),
        config(),
    )
    .unwrap();
    let evs = collect(&src, Duration::from_secs(3), |e| samples(e).len() >= 40);
    src.stop();
    assert!(samples(&evs).len() >= 40);
    assert!(samples(&evs).iter().all(|s| close(s.kg, LOAD, 0.0051)));
    assert!(!evs
        .iter()
        .any(|e| matches!(e, BoardEvent::Disconnected { .. })));
}

#[test]
fn a_full_channel_drops_the_oldest_and_counts() {
    let cfg = EmulatorConfig {
        pacing: Pacing::RealTime { hz: 1000.0 },
        ..EmulatorConfig::default()
    };
    // TR carries the report index (0.05 kg per report) so the survivors can be identified.
    let board = EmulatedBoard::new(cfg, |n, _| [n as f64 * 0.05, 1.0, 1.0, 1.0]);
    let src = BoardSource::spawn(
        emulator_connector(board.clone(), session()),
        MemoryTareStore::new(),
        SourceConfig {
            capacity: 8,
            ..config()
        },
    )
    .unwrap();
    std::thread::sleep(Duration::from_millis(600));
    let control = src.control();
    control.stop();
    std::thread::sleep(Duration::from_millis(100));
    let sent = board.data_reports_sent();
    let left: Vec<BoardEvent> = src.events().try_iter().collect();
    assert!(sent > 100, "{sent}");
    assert!(left.len() <= 8);
    let dropped = src.dropped();
    // Everything that was produced is either still queued or counted as dropped.
    let produced = sent + 1; // + Connected
    let rates = 1; // one Rate event in 600 ms at 500 ms intervals
    assert!(
        dropped + left.len() as u64 >= produced - 2
            && dropped + left.len() as u64 <= produced + rates,
        "dropped {dropped}, left {}, produced {produced}",
        left.len()
    );
    let idx: Vec<u64> = samples(&left)
        .iter()
        .map(|s| (s.kg[0] / 0.05).round() as u64)
        .collect();
    assert!(!idx.is_empty());
    assert!(idx.windows(2).all(|w| w[0] < w[1]), "{idx:?}");
    assert!(
        *idx.last().unwrap() + 5 >= sent,
        "the newest are kept: {idx:?} of {sent}"
    );
    assert!(idx[0] > 50, "the oldest were dropped: {idx:?}");
    drop(src);
}

#[test]
fn an_absent_board_is_reported_once_and_retried_with_backoff() {
    let board = EmulatedBoard::constant(EmulatorConfig::default(), LOAD);
    board.inject(Fault::DisconnectForever);
    // Make the outage start now (faults apply on the next recv).
    let mut probe = board.clone();
    let mut buf = [0u8; 32];
    let _ = wii_balance_board::Transport::recv(&mut probe, &mut buf, Duration::from_millis(1));
    struct Counting<C>(C, Arc<AtomicUsize>);
    impl<C: Connector> Connector for Counting<C> {
        fn connect(&mut self) -> Result<Connection, SessionError> {
            self.1.fetch_add(1, Ordering::SeqCst);
            self.0.connect()
        }
    }
    let attempts = Arc::new(AtomicUsize::new(0));
    let src = BoardSource::spawn(
        Counting(
            emulator_connector(board.clone(), session()),
            attempts.clone(),
        ),
        MemoryTareStore::new(),
        config(),
    )
    .unwrap();
    let evs = collect(&src, Duration::from_millis(800), |_| false);
    let t = Instant::now();
    src.stop();
    assert!(t.elapsed() < Duration::from_millis(300), "stop is prompt");
    assert_eq!(evs.len(), 1, "{evs:?}");
    assert!(matches!(&evs[0], BoardEvent::Disconnected { reason } if reason.contains("gone")));
    // Backoff 20 → 40 → 80 → 160 → 200 → 200 ms: a handful of attempts in 0.8 s, not hundreds.
    let n = attempts.load(Ordering::SeqCst);
    assert!((4..=9).contains(&n), "{n} attempts");
    assert!(board.log().is_empty(), "nothing reaches a vanished board");
}
