//! Property tests: no byte sequence panics a decoder, the calibration parser, the evdev decoder
//! or the session's input handling; encoders and decoders agree.

use std::time::Duration;

use proptest::prelude::*;
use wii_balance_board::calibration::{Calibration, CalibrationError};
use wii_balance_board::emulator::{EmulatedBoard, EmulatorConfig, Pacing};
use wii_balance_board::evdev_board::{EvdevDecoder, RawEvent};
use wii_balance_board::protocol::{self, Buttons, InputReport, ProtocolError, WriteRequest};
use wii_balance_board::session::{BoardSession, SessionConfig, SessionError};

const IDS: [u8; 8] = [0x20, 0x21, 0x22, 0x30, 0x32, 0x34, 0x3D, 0x00];

fn report() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        proptest::collection::vec(any::<u8>(), 0..48),
        (
            proptest::sample::select(IDS.to_vec()),
            proptest::collection::vec(any::<u8>(), 0..30)
        )
            .prop_map(|(id, rest)| {
                let mut v = vec![id];
                v.extend(rest);
                v
            }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn decoders_never_panic(buf in report()) {
        let all = protocol::decode_input(&buf);
        let _ = protocol::decode_status(&buf);
        let _ = protocol::decode_read_reply(&buf);
        let _ = protocol::decode_ack(&buf);
        let _ = protocol::decode_buttons(&buf);
        let d32 = protocol::decode_data_32(&buf);
        let d34 = protocol::decode_data_34(&buf);
        match buf.first() {
            None => prop_assert_eq!(all, Err(ProtocolError::Empty)),
            Some(0x32) => prop_assert_eq!(all, d32.map(InputReport::Data)),
            Some(0x34) => prop_assert_eq!(all, d34.map(InputReport::Data)),
            _ => {}
        }
    }

    #[test]
    fn short_reports_are_errors_not_panics(id in proptest::sample::select(IDS[..6].to_vec()), len in 0usize..22) {
        let mut buf = vec![0u8; len];
        if let Some(b) = buf.first_mut() { *b = id; }
        let need = match id { 0x20 => 7, 0x21 => 22, 0x22 => 5, 0x30 => 3, 0x32 => 11, _ => 22 };
        let r = protocol::decode_input(&buf);
        if len == 0 {
            prop_assert_eq!(r, Err(ProtocolError::Empty));
        } else if len < need {
            prop_assert_eq!(r, Err(ProtocolError::Short { id, need, got: len }));
        } else {
            prop_assert!(r.is_ok());
        }
    }

    #[test]
    fn data_34_round_trips(buttons: u16, raw: [u16; 4], temp: u8, bat: u8) {
        let b = protocol::encode_data_34(Buttons(buttons), raw, temp, bat);
        match protocol::decode_data_34(&b) {
            Ok(d) => {
                prop_assert_eq!(d.raw, raw);
                prop_assert_eq!(d.temperature, Some(temp));
                prop_assert_eq!(d.battery, Some(bat));
                prop_assert_eq!(d.buttons.0, buttons);
            }
            Err(e) => prop_assert!(false, "{e}"),
        }
    }

    #[test]
    fn read_replies_round_trip(addr: u16, data in proptest::collection::vec(any::<u8>(), 1..=16)) {
        let b = protocol::encode_read_reply(Buttons(0), 0, addr, &data);
        let r = protocol::decode_read_reply(&b).unwrap();
        prop_assert_eq!(r.addr_lo, addr);
        prop_assert_eq!(r.data, data);
    }

    #[test]
    fn no_write_request_reaches_the_calibration(addr in 0xA3_FFF0u32..0xA4_0080, len in 0usize..20) {
        match WriteRequest::new(addr, &vec![0xAA; len]) {
            Ok(w) => {
                let end = w.addr() + w.data().len() as u32;
                prop_assert!(end <= 0xA4_0020 || w.addr() >= 0xA4_0070);
                let enc = w.encode();
                prop_assert_eq!(enc[0], 0x16);
                prop_assert_eq!(usize::from(enc[5]), len);
            }
            Err(ProtocolError::ProtectedAddress { .. }) => {
                prop_assert!(addr < 0xA4_0070 && addr as usize + len > 0xA4_0020);
            }
            Err(ProtocolError::InvalidLength(n)) => prop_assert!(n == 0 || n > 16),
            Err(e) => prop_assert!(false, "{e}"),
        }
    }

    #[test]
    fn calibration_parse_and_convert_never_panic(
        block in proptest::collection::vec(any::<u8>(), 0..40),
        tail in proptest::collection::vec(any::<u8>(), 0..4),
        raw: [u16; 4],
    ) {
        match Calibration::parse(&block, &tail) {
            Ok(c) => prop_assert_eq!(c.crc, c.computed_crc()),
            Err(CalibrationError::CrcMismatch { stored, computed }) => prop_assert_ne!(stored, computed),
            Err(_) => prop_assert!(block.len() != 32 || tail.len() != 2),
        }
        if let Ok(c) = Calibration::parse_unchecked(&block, &tail) {
            prop_assert!(c.to_kg(raw).iter().all(|k| k.is_finite()));
            let back = c.to_raw(c.to_kg(raw));
            if c.is_monotonic() {
                prop_assert_eq!(back, raw, "inverse of a monotonic calibration");
            }
        }
    }

    #[test]
    fn evdev_decoder_never_panics(events in proptest::collection::vec((0u16..6, 0u16..0x140, any::<i32>()), 0..64)) {
        let mut dec = EvdevDecoder::default();
        for (i, (kind, code, value)) in events.into_iter().enumerate() {
            let _ = dec.feed(RawEvent { time: Duration::from_micros(i as u64), kind, code, value });
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn session_input_handling_never_panics(reports in proptest::collection::vec(report(), 0..40)) {
        let cfg = EmulatorConfig { pacing: Pacing::Unpaced, ..EmulatorConfig::default() };
        let board = EmulatedBoard::constant(cfg, [10.0; 4]);
        let mut s = BoardSession::open(board.clone(), SessionConfig {
            max_consecutive_bad: 10,
            ..SessionConfig::default()
        }).unwrap();
        for r in &reports {
            match s.handle_input(r) {
                Ok(Some(reading)) => prop_assert!(reading.kg.iter().all(|k| k.is_finite())),
                Ok(None) => {}
                Err(SessionError::Garbage(n)) => prop_assert!(n >= 10),
                Err(e) => prop_assert!(false, "unexpected {e}"),
            }
        }
        prop_assert!(board.protected_writes().is_empty());
    }
}
