//! The session against the emulator: initialisation order, calibration, streaming, faults.

#![allow(clippy::needless_range_loop)] // sensor loops index several arrays

use std::time::Duration;

use wii_balance_board::calibration::Calibration;
use wii_balance_board::emulator::{EmulatedBoard, EmulatorConfig, Fault, HostCommand, Pacing};
use wii_balance_board::protocol::{self, ProtocolError};
use wii_balance_board::session::{BoardSession, SessionConfig, SessionError};
use wii_balance_board::transport::Transport;
use wii_balance_board::CalibrationError;

const LOAD: [f64; 4] = [21.03, 18.77, 19.40, 17.02];

fn unpaced() -> EmulatorConfig {
    EmulatorConfig {
        pacing: Pacing::Unpaced,
        ..EmulatorConfig::default()
    }
}

fn quick() -> SessionConfig {
    SessionConfig {
        reply_timeout: Duration::from_millis(200),
        ..SessionConfig::default()
    }
}

#[test]
fn initialisation_follows_the_doc_exactly() {
    let board = EmulatedBoard::constant(unpaced(), LOAD);
    let session = BoardSession::open(board.clone(), quick()).expect("init");
    assert_eq!(
        board.log(),
        vec![
            HostCommand::StatusRequest,
            HostCommand::Write {
                addr: 0xA4_00F0,
                data: vec![0x55]
            },
            HostCommand::Write {
                addr: 0xA4_00FB,
                data: vec![0x00]
            },
            HostCommand::Read {
                addr: 0xA4_00FA,
                len: 6
            },
            HostCommand::Read {
                addr: 0xA4_0020,
                len: 32
            },
            HostCommand::Read {
                addr: 0xA4_0060,
                len: 2
            },
            HostCommand::Drm {
                continuous: true,
                mode: 0x34
            },
            HostCommand::Leds(0x01),
        ]
    );
    assert!(board.protected_writes().is_empty());
    assert_eq!(session.extension_id(), [0x00, 0x00, 0xA4, 0x20, 0x04, 0x02]);
    assert_eq!(session.calibration(), &Calibration::tv1());
    let st = session.status().expect("status read at init");
    assert!(st.extension);
    assert_eq!(st.battery, 0xD5);
    assert_eq!(board.mode(), (0x34, true));
}

#[test]
fn readings_match_the_loads_within_a_count() {
    let board = EmulatedBoard::constant(unpaced(), LOAD);
    let mut session = BoardSession::open(board.clone(), quick()).unwrap();
    let cal = Calibration::tv1();
    for _ in 0..20 {
        let r = session
            .next_reading(Duration::from_millis(200))
            .unwrap()
            .expect("a reading");
        assert_eq!(r.raw, cal.to_raw(LOAD));
        for s in 0..4 {
            // TV1: 1676–1815 counts per 17 kg, so half a count is at most ~5 g.
            assert!(
                (r.kg[s] - LOAD[s]).abs() <= 0.0051,
                "sensor {s}: {} vs {}",
                r.kg[s],
                LOAD[s]
            );
        }
        assert_eq!(r.temperature, Some(0x19));
        assert_eq!(r.battery, Some(0x98));
        assert!(!r.buttons.front());
    }
    board.set_button(true);
    let r = session
        .next_reading(Duration::from_millis(200))
        .unwrap()
        .unwrap();
    assert!(r.buttons.front());
}

#[test]
fn drm_is_resent_after_a_status_report() {
    let board = EmulatedBoard::constant(unpaced(), LOAD);
    let mut session = BoardSession::open(board.clone(), quick()).unwrap();
    for _ in 0..5 {
        session
            .next_reading(Duration::from_millis(200))
            .unwrap()
            .unwrap();
    }
    board.clear_log();
    board.inject(Fault::Status);
    // The next report is the status: the emulator falls back to 0x30 and the session answers
    // with the DRM at once, so the stream goes on.
    assert!(session.poll(Duration::from_millis(200)).unwrap().is_none());
    assert_eq!(
        board.log(),
        vec![HostCommand::Drm {
            continuous: true,
            mode: 0x34
        }]
    );
    assert_eq!(board.mode(), (0x34, true));
    let before = session.stats().data_reports;
    for _ in 0..10 {
        session
            .next_reading(Duration::from_millis(200))
            .unwrap()
            .expect("stream continues");
    }
    assert_eq!(session.stats().data_reports, before + 10);
    assert_eq!(session.stats().status_reports, 2);
    assert_eq!(session.stats().drm_sent, 2);
}

#[test]
fn without_the_drm_resend_the_emulator_stops_streaming() {
    // The emulator's fallback is real: a raw transport user who ignores the status gets nothing.
    let mut board = EmulatedBoard::constant(unpaced(), LOAD);
    board
        .send(&protocol::encode_drm(protocol::ReportMode::Ext19, true))
        .unwrap();
    let mut buf = [0u8; 32];
    assert_eq!(board.recv(&mut buf, Duration::from_millis(50)).unwrap(), 22);
    board.send(&protocol::encode_status_request()).unwrap();
    assert_eq!(board.recv(&mut buf, Duration::from_millis(50)).unwrap(), 7);
    assert_eq!(buf[0], 0x20);
    assert_eq!(board.mode(), (0x30, false));
    assert!(
        board.recv(&mut buf, Duration::from_millis(50)).is_err(),
        "no data in 0x30"
    );
}

#[test]
fn garbage_short_and_all_ff_reports_are_survived() {
    let board = EmulatedBoard::constant(unpaced(), LOAD);
    let mut session = BoardSession::open(board.clone(), quick()).unwrap();
    board.inject_after(3, Fault::Garbage(vec![0x34, 0x01]));
    board.inject_after(4, Fault::Short);
    board.inject_after(5, Fault::AllFf);
    board.inject_after(6, Fault::Garbage(vec![]));
    board.inject_after(7, Fault::Garbage(vec![0xFF; 40]));
    board.inject_after(8, Fault::Garbage(vec![0x21, 0xF0]));
    let mut n = 0;
    while n < 20 {
        if session
            .next_reading(Duration::from_millis(200))
            .unwrap()
            .is_some()
        {
            n += 1;
        }
    }
    let st = session.stats();
    assert_eq!(st.not_ready, 1);
    assert_eq!(st.bad_reports, 4, "{st:?}"); // 2-byte 0x34, short 0x34, empty, short 0x21
    assert_eq!(st.ignored, 1, "0xFF is an unknown id, ignored");
}

#[test]
fn persistent_garbage_is_a_fault() {
    let board = EmulatedBoard::constant(unpaced(), LOAD);
    let cfg = SessionConfig {
        max_consecutive_bad: 5,
        ..quick()
    };
    let mut session = BoardSession::open(board.clone(), cfg).unwrap();
    for _ in 0..5 {
        board.inject(Fault::Short);
    }
    let err = loop {
        match session.poll(Duration::from_millis(100)) {
            Ok(_) => continue,
            Err(e) => break e,
        }
    };
    assert_eq!(err, SessionError::Garbage(5));
}

#[test]
fn a_drop_out_is_a_transport_error() {
    let board = EmulatedBoard::constant(unpaced(), LOAD);
    let mut session = BoardSession::open(board.clone(), quick()).unwrap();
    board.inject_after(2, Fault::DisconnectForever);
    let err = loop {
        match session.next_reading(Duration::from_millis(100)) {
            Ok(_) => continue,
            Err(e) => break e,
        }
    };
    assert!(matches!(err, SessionError::Transport(_)), "{err}");
    assert!(BoardSession::open(board, quick()).is_err());
}

#[test]
fn a_stall_resends_the_drm_then_fails() {
    let board = EmulatedBoard::constant(unpaced(), LOAD);
    let cfg = SessionConfig {
        resend_drm_after: Duration::from_millis(50),
        stall_timeout: Duration::from_millis(150),
        ..quick()
    };
    let mut session = BoardSession::open(board.clone(), cfg).unwrap();
    session
        .next_reading(Duration::from_millis(100))
        .unwrap()
        .unwrap();
    // Someone else (e.g. hid-wiimote) switched the board to core buttons, non-continuous.
    let mut other = board.clone();
    other
        .send(&protocol::encode_drm(protocol::ReportMode::Buttons, false))
        .unwrap();
    board.clear_log();
    // The session notices the gap and asks for 0x34 again: the stream resumes.
    let r = session.next_reading(Duration::from_millis(140)).unwrap();
    assert!(r.is_some(), "resumed after the DRM re-send");
    assert_eq!(
        board.log(),
        vec![HostCommand::Drm {
            continuous: true,
            mode: 0x34
        }]
    );
    // A board that stays connected but sends no data: one re-send, then Stalled.
    board.set_silent(true);
    board.clear_log();
    let err = session
        .next_reading(Duration::from_millis(400))
        .unwrap_err();
    assert!(
        matches!(err, SessionError::Stalled(d) if d >= Duration::from_millis(150)),
        "{err}"
    );
    assert_eq!(
        board.log(),
        vec![HostCommand::Drm {
            continuous: true,
            mode: 0x34
        }]
    );
}

#[test]
fn writes_into_the_calibration_are_impossible() {
    let board = EmulatedBoard::constant(unpaced(), LOAD);
    let mut session = BoardSession::open(board.clone(), quick()).unwrap();
    board.clear_log();
    for addr in [
        0xA4_0020, 0xA4_0024, 0xA4_003C, 0xA4_0060, 0xA4_006F, 0xA4_0015,
    ] {
        let err = session.write_register(addr, &[0; 12]).unwrap_err();
        assert!(
            matches!(
                err,
                SessionError::Protocol(ProtocolError::ProtectedAddress { .. })
            ),
            "{addr:X}: {err}"
        );
    }
    assert!(board.log().is_empty(), "nothing was sent");
    assert!(board.protected_writes().is_empty());
    // Outside the range it works and is acknowledged.
    session.write_register(0xA4_0070, &[1, 2]).unwrap();
    assert_eq!(
        board.log(),
        vec![HostCommand::Write {
            addr: 0xA4_0070,
            data: vec![1, 2]
        }]
    );
}

#[test]
fn the_emulator_refuses_and_flags_raw_calibration_writes() {
    let mut board = EmulatedBoard::constant(unpaced(), LOAD);
    let before = board.register_page();
    let mut raw = [0u8; 22];
    raw[..7].copy_from_slice(&[0x16, 0x04, 0xA4, 0x00, 0x24, 0x02, 0xAB]);
    board.send(&raw).unwrap();
    let mut buf = [0u8; 32];
    let n = board.recv(&mut buf, Duration::from_millis(50)).unwrap();
    let ack = protocol::decode_ack(&buf[..n]).unwrap();
    assert_eq!(ack.report, 0x16);
    assert_ne!(ack.error, 0);
    assert_eq!(
        board.protected_writes(),
        vec![(0xA4_0024, vec![0xAB, 0x00])]
    );
    assert_eq!(board.register_page(), before, "calibration unchanged");
}

#[test]
fn wrong_extension_id_is_refused() {
    let cfg = EmulatorConfig {
        extension_id: [0x00, 0x00, 0xA4, 0x20, 0x00, 0x00], // a Nunchuk
        ..unpaced()
    };
    let board = EmulatedBoard::constant(cfg, LOAD);
    match BoardSession::open(board.clone(), quick()) {
        Err(SessionError::NotABalanceBoard(id)) => assert_eq!(id[4..], [0, 0]),
        other => panic!("{:?}", other.err()),
    }
    assert!(!board.log().contains(&HostCommand::Read {
        addr: 0xA4_0020,
        len: 32
    }));
}

#[test]
fn bad_crc_is_refused_after_retries() {
    let mut cal = Calibration::tv1();
    cal.points[0][0] += 1; // keeps the stored CRC: now a mismatch
    let cfg = EmulatorConfig {
        calibration: cal,
        ..unpaced()
    };
    let board = EmulatedBoard::constant(cfg, LOAD);
    let err = BoardSession::open(board.clone(), quick())
        .err()
        .expect("must fail");
    assert!(
        matches!(
            err,
            SessionError::Calibration(CalibrationError::CrcMismatch { .. })
        ),
        "{err}"
    );
    let reads = board
        .log()
        .iter()
        .filter(|c| {
            **c == HostCommand::Read {
                addr: 0xA4_0020,
                len: 32,
            }
        })
        .count();
    assert_eq!(reads, 3, "read again before giving up");
    assert!(!board
        .log()
        .iter()
        .any(|c| matches!(c, HostCommand::Drm { .. })));
}

#[test]
fn other_calibrations_convert_through_the_same_path() {
    let cal = Calibration::from_points([0x01, 0x69], [[10000; 4], [11700; 4], [13400; 4]], 0x19);
    let cfg = EmulatorConfig {
        calibration: cal,
        ..unpaced()
    };
    let load = [40.0, 0.5, -0.3, 33.9];
    let board = EmulatedBoard::constant(cfg, load);
    let mut session = BoardSession::open(board, quick()).unwrap();
    let r = session
        .next_reading(Duration::from_millis(200))
        .unwrap()
        .unwrap();
    for s in 0..4 {
        assert!((r.kg[s] - load[s]).abs() <= 0.0051, "{s}: {}", r.kg[s]);
    }
    assert!(r.kg[2] < 0.0, "not clamped at 0");
    assert!(r.kg[0] > 34.0, "not clamped at 34");
}

#[test]
fn temperature_compensation_is_off_by_default_and_switchable() {
    let board = EmulatedBoard::constant(unpaced(), LOAD);
    let cfg = SessionConfig {
        conversion: wii_balance_board::Conversion {
            temperature_compensation: true,
        },
        ..quick()
    };
    let mut session = BoardSession::open(board, cfg).unwrap();
    let r = session
        .next_reading(Duration::from_millis(200))
        .unwrap()
        .unwrap();
    // Emulator temperature 0x19, TV1 reference 0x1A: factor 0.999 · (1 + 0.0007).
    let f = 0.999 * (1.0 + 0.0007);
    let plain = Calibration::tv1().to_kg(r.raw);
    for s in 0..4 {
        assert!((r.kg[s] - plain[s] * f).abs() < 1e-12);
    }
}

#[test]
fn realtime_pacing_is_about_100_hz() {
    let board = EmulatedBoard::constant(EmulatorConfig::default(), LOAD);
    let mut session = BoardSession::open(board, quick()).unwrap();
    let t0 = std::time::Instant::now();
    let mut n = 0;
    while t0.elapsed() < Duration::from_millis(500) {
        if session
            .next_reading(Duration::from_millis(50))
            .unwrap()
            .is_some()
        {
            n += 1;
        }
    }
    assert!((35..=65).contains(&n), "{n} readings in 0.5 s");
}
