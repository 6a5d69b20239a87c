//! The bridge against its wire format, its conventions and real sockets.

use std::io::Write;
use std::os::unix::net::UnixStream;

use proptest::prelude::*;

use super::*;
use crate::daemon::clock::MonotonicClock;
use crate::daemon::sources::{spawn, SampleSink, StopFlag};

fn close(a: [f64; 3], b: [f64; 3]) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9)
}

fn unix_settings(dir: &Path) -> BridgeSettings {
    BridgeSettings {
        listen: format!("unix:{}", dir.join("run/sesc/tracker.sock").display()),
        ..BridgeSettings::default()
    }
}

fn socket_path(src: &BridgeSource) -> PathBuf {
    match src.local_addr() {
        Listen::Unix(p) => p.clone(),
        Listen::Udp(_) => unreachable!(),
    }
}

/// Polls until `done` holds for what came out, or `limit` passes (the counts for status left
/// out: `the_counts_reach_status` is about them).
fn collect(
    src: &mut BridgeSource,
    limit: Duration,
    done: impl Fn(&[SourceEvent]) -> bool,
) -> Vec<SourceEvent> {
    let end = Instant::now() + limit;
    let mut got = Vec::new();
    while !done(&got) && Instant::now() < end {
        assert!(src.poll(Duration::from_millis(50), &mut got));
        got.retain(|e| !matches!(e, SourceEvent::Counters { .. }));
    }
    got
}

fn frames(events: &[SourceEvent]) -> Vec<&SkeletonFrame> {
    events
        .iter()
        .filter_map(|e| match e {
            SourceEvent::Skeleton(f) => Some(&**f),
            _ => None,
        })
        .collect()
}

fn count_frames(events: &[SourceEvent]) -> usize {
    frames(events).len()
}

const NITE_FRAME: &str = r#"{"type":"skeleton","t":12.5,"joints":{"HEAD":[10,620,2500],"NECK":[0,420,2500],"TORSO":[0,150,2500],"LEFT_SHOULDER":[-190,400,2500],"LEFT_ELBOW":[-220,120,2500],"LEFT_HAND":[-230,-180,2480],"RIGHT_SHOULDER":[190,400,2500],"RIGHT_ELBOW":[220,120,2500],"RIGHT_HAND":[230,-180,2480],"LEFT_HIP":[-100,-80,2500],"LEFT_KNEE":[-100,-520,2480],"LEFT_FOOT":[-100,-970,2450],"RIGHT_HIP":[100,-80,2500],"RIGHT_KNEE":[100,-520,2480],"RIGHT_FOOT":[100,-970,2450]},"confidence":{"HEAD":0.9,"LEFT_HAND":0.5}}"#;

// --- settings and addresses

#[test]
fn listen_addresses_parse_and_non_loopback_udp_is_refused() {
    assert_eq!(
        Listen::parse("unix:/run/sescd/tracker.sock").unwrap(),
        Listen::Unix("/run/sescd/tracker.sock".into())
    );
    assert_eq!(
        Listen::parse("udp:127.0.0.1:7789").unwrap(),
        Listen::Udp("127.0.0.1:7789".parse().unwrap())
    );
    assert!(Listen::parse("udp:[::1]:7789").is_ok());
    for bad in ["udp:0.0.0.0:7789", "udp:192.168.1.20:7789", "udp:[::]:7789"] {
        let e = Listen::parse(bad).unwrap_err().to_string();
        assert!(e.contains("not a loopback address"), "{bad}: {e}");
    }
    for bad in [
        "udp:localhost:7789",
        "tcp:127.0.0.1:1",
        "unix:",
        "",
        "udp:127.0.0.1",
    ] {
        assert!(Listen::parse(bad).is_err(), "{bad}");
    }
}

#[test]
fn settings_from_toml_default_and_refuse_unknown_keys() {
    let s: BridgeSettings = toml::from_str("").unwrap();
    assert_eq!(s, BridgeSettings::default());
    assert_eq!(s.listen, "unix:/run/sescd/tracker.sock");
    let s: BridgeSettings = toml::from_str(
        "listen = \"udp:127.0.0.1:7789\"\nmapping = \"azure_kinect\"\nunits = \"mm\"\n\
         axes = \"x_right_y_down\"\nmax_line_bytes = 4096\nsilence_timeout_s = 0.5\n",
    )
    .unwrap();
    assert_eq!(s.mapping, Mapping::AzureKinect);
    assert_eq!(s.axes, Axes::XRightYDown);
    // UDP is every account of the machine: a secret, or an explicit insecure_udp
    let e = s.validate().unwrap_err();
    assert_eq!(e.key(), Some("bridge.secret_file"), "{e}");
    assert!(e.to_string().contains("every account"), "{e}");
    let s = BridgeSettings {
        insecure_udp: true,
        ..s
    };
    assert!(s.validate().is_ok());
    assert!(toml::from_str::<BridgeSettings>("listne = \"x\"").is_err());
    assert!(toml::from_str::<BridgeSettings>("mapping = \"openpose\"").is_err());
    let bad = BridgeSettings {
        silence_timeout_s: 0.0,
        ..BridgeSettings::default()
    };
    assert!(bad
        .validate()
        .unwrap_err()
        .to_string()
        .contains("silence_timeout_s"));
}

#[test]
fn a_non_loopback_address_is_refused_at_bind() {
    let settings = BridgeSettings {
        listen: "udp:0.0.0.0:0".into(),
        ..BridgeSettings::default()
    };
    let e = BridgeSource::bind(&settings, MonotonicClock::new())
        .err()
        .expect("refused");
    assert!(matches!(e, BridgeError::Listen(_)));
    assert!(e
        .to_string()
        .contains("must not take skeletons from the network"));
}

// --- the line parser and the conversions

fn core() -> BridgeCore {
    BridgeCore::new(
        BridgeSettings::default(),
        &Listen::Unix("/test.sock".into()),
    )
}

fn feed(core: &mut BridgeCore, lines: &str) -> Vec<SourceEvent> {
    let mut out = Vec::new();
    core.opened(SenderKey::Unix(1), None, 0.0);
    core.data(SenderKey::Unix(1), lines.as_bytes(), 1.0, &mut out);
    out
}

#[test]
fn nite2_millimetres_become_canonical_metres() {
    let mut c = core();
    let out = feed(
        &mut c,
        &format!("{{\"type\":\"hello\",\"version\":1,\"tracker\":\"NiTE 2.2\",\"mapping\":\"nite2\"}}\n{NITE_FRAME}\n"),
    );
    assert_eq!(
        out[0],
        SourceEvent::connected(NAME, "NiTE 2.2 over unix:/test.sock (client 1)")
    );
    let f = frames(&out)[0];
    assert_eq!(f.t, 1.0);
    assert_eq!(f.device_t, Some(12.5));
    assert!(close(f.joint(Joint::Head).unwrap(), [0.01, 0.62, 2.5]));
    assert!(close(
        f.joint(Joint::LeftShoulder).unwrap(),
        [-0.19, 0.40, 2.5]
    ));
    assert_eq!(f.confidence[Joint::Head.index()], Some(0.9));
    assert_eq!(f.confidence[Joint::LeftHand.index()], Some(0.5));
    // NiTE has no wrists or ankles: none are invented
    assert_eq!(f.joint(Joint::LeftWrist), None);
    assert_eq!(f.joint(Joint::Pelvis), None);
    assert_eq!(faces_away(f), Some(false));
    assert_eq!(c.stats().frames, 1);
    assert!(c.stats().bad_lines.is_empty() && c.stats().dropped.is_empty());
}

#[test]
fn azure_axes_and_derived_torso() {
    let mut c = core();
    let out = feed(
        &mut c,
        "{\"type\":\"skeleton\",\"mapping\":\"azure_kinect\",\"joints\":{\
         \"SHOULDER_LEFT\":[200,-400,2500],\"SHOULDER_RIGHT\":[-200,-400,2500],\
         \"HIP_LEFT\":[100,80,2500],\"HIP_RIGHT\":[-100,80,2500],\"PELVIS\":[0,60,2500],\
         \"K4ABT_JOINT_WRIST_LEFT\":[250,100,2400],\"EYE_LEFT\":[30,-600,2400]}}\n",
    );
    let f = frames(&out)[0];
    // x right, y down (mm) → ours: −x, −y, metres
    assert!(close(
        f.joint(Joint::LeftShoulder).unwrap(),
        [-0.2, 0.4, 2.5]
    ));
    assert!(close(f.joint(Joint::Pelvis).unwrap(), [0.0, -0.06, 2.5]));
    assert!(close(
        f.joint(Joint::LeftWrist).unwrap(),
        [-0.25, -0.1, 2.4]
    ));
    // derived: neck from the shoulders, torso from shoulders and hips, hand from the wrist
    assert!(close(f.joint(Joint::Neck).unwrap(), [0.0, 0.4, 2.5]));
    assert!(close(f.joint(Joint::Torso).unwrap(), [0.0, 0.16, 2.5]));
    assert!(close(f.joint(Joint::LeftHand).unwrap(), [-0.25, -0.1, 2.4]));
    assert_eq!(faces_away(f), Some(false));
    assert!(c.stats().dropped.is_empty(), "{:?}", c.stats());
}

#[test]
fn kinect_v2_and_mediapipe_mappings() {
    let mut c = core();
    let out = feed(
        &mut c,
        "{\"type\":\"skeleton\",\"mapping\":\"kinect_v2\",\"joints\":{\"SpineShoulder\":[0,0.4,2],\
         \"Neck\":[0,0.5,2],\"SpineBase\":[0,-0.1,2],\"AnkleLeft\":[-0.1,-0.9,2],\"HandTipLeft\":[0,0,1]}}\n\
         {\"type\":\"skeleton\",\"mapping\":\"mediapipe\",\"units\":\"m\",\"joints\":{\"7\":[0.08,-0.6,2],\
         \"right_ear\":[-0.08,-0.6,2],\"0\":[0,-0.58,1.9],\"11\":[0.19,-0.4,2],\"12\":[-0.19,-0.4,2],\
         \"left_wrist\":[0.23,0.12,2],\"27\":[0.1,0.92,2],\"31\":[0.1,0.97,1.9],\"33\":[0,0,0]}}\n",
    );
    let f = frames(&out);
    assert!(close(f[0].joint(Joint::Neck).unwrap(), [0.0, 0.4, 2.0]));
    assert!(close(f[0].joint(Joint::Pelvis).unwrap(), [0.0, -0.1, 2.0]));
    assert!(close(
        f[0].joint(Joint::LeftFoot).unwrap(),
        [-0.1, -0.9, 2.0]
    ));
    // mediapipe: image axes; head = mid-ears; hand ← wrist; foot ← ankle
    let m = f[1];
    assert!(close(m.joint(Joint::Head).unwrap(), [0.0, 0.6, 2.0]));
    assert!(close(
        m.joint(Joint::LeftShoulder).unwrap(),
        [-0.19, 0.4, 2.0]
    ));
    assert!(close(m.joint(Joint::Neck).unwrap(), [0.0, 0.4, 2.0]));
    assert!(close(
        m.joint(Joint::LeftHand).unwrap(),
        [-0.23, -0.12, 2.0]
    ));
    assert!(close(
        m.joint(Joint::LeftAnkle).unwrap(),
        [-0.1, -0.92, 2.0]
    ));
    assert!(close(m.joint(Joint::LeftFoot).unwrap(), [-0.1, -0.92, 2.0]));
    // "33" is no MediaPipe landmark: counted, the rest kept
    assert_eq!(c.stats().dropped.get("unknown_joint"), Some(&1));
}

#[test]
fn swapped_sides_and_mirrored_axes() {
    let mut c = core();
    let out = feed(
        &mut c,
        "{\"type\":\"skeleton\",\"swap_left_right\":true,\"axes\":\"x_right_y_up\",\"joints\":\
         {\"left_shoulder\":[0.2,0.4,2],\"left_hand\":[0.3,-0.2,2],\"head\":[0.01,0.6,2]}}\n",
    );
    let f = frames(&out)[0];
    assert!(close(
        f.joint(Joint::RightShoulder).unwrap(),
        [-0.2, 0.4, 2.0]
    ));
    assert!(close(f.joint(Joint::RightHand).unwrap(), [-0.3, -0.2, 2.0]));
    assert!(close(f.joint(Joint::Head).unwrap(), [-0.01, 0.6, 2.0]));
    assert_eq!(f.joint(Joint::LeftShoulder), None);
}

#[test]
fn bad_parts_of_a_line_cost_only_those_parts() {
    let mut c = core();
    let out = feed(
        &mut c,
        "{\"type\":\"skeleton\",\"t\":\"soon\",\"joints\":{\"head\":[0,0.6,2],\"left_hand\":[NaN,0,2],\
         \"right_hand\":[1,2],\"tail\":[0,0,2],\"neck\":null,\"left_knee\":[1e308,0,-Infinity]},\
         \"confidence\":{\"head\":7}}\n",
    );
    let f = frames(&out)[0];
    assert!(close(f.joint(Joint::Head).unwrap(), [0.0, 0.6, 2.0]));
    assert_eq!(f.joint(Joint::LeftHand), None);
    assert_eq!(f.joint(Joint::RightHand), None);
    assert_eq!(f.joint(Joint::LeftKnee), None);
    assert_eq!(f.confidence[Joint::Head.index()], None);
    assert_eq!(f.device_t, None);
    let d = &c.stats().dropped;
    assert_eq!(d.get("bad_coordinate"), Some(&3), "{d:?}");
    assert_eq!(d.get("unknown_joint"), Some(&1));
    assert_eq!(d.get("bad_confidence"), Some(&1));
    assert_eq!(d.get("bad_time"), Some(&1));
    assert!(c.stats().bad_lines.is_empty());
}

#[test]
fn whole_bad_lines_are_counted_by_reason() {
    let cases: [(&[u8], BadReason); 10] = [
        (b"not json", BadReason::NotJson),
        (b"[1,2,3]", BadReason::NotObject),
        (b"{\"joints\":{}}", BadReason::MissingType),
        (b"{\"type\":\"pose\"}", BadReason::UnknownType),
        (
            b"{\"type\":\"hello\",\"version\":2}",
            BadReason::UnsupportedVersion,
        ),
        (
            b"{\"type\":\"skeleton\",\"mapping\":\"openpose\",\"joints\":{}}",
            BadReason::UnknownMapping,
        ),
        (
            b"{\"type\":\"skeleton\",\"units\":\"in\",\"joints\":{}}",
            BadReason::UnknownUnits,
        ),
        (
            b"{\"type\":\"skeleton\",\"axes\":\"up\",\"joints\":{}}",
            BadReason::UnknownAxes,
        ),
        (
            b"{\"type\":\"skeleton\",\"joints\":[]}",
            BadReason::BadField,
        ),
        (b"{\"type\":\"skeleton\",\xff}", BadReason::NotUtf8),
    ];
    for (line, reason) in cases {
        assert_eq!(parse_line(line).unwrap_err().reason, reason, "{line:?}");
    }
    // NaN inside strings is left alone
    assert!(matches!(
        parse_line(br#"{"type":"hello","tracker":"NaN Infinity"}"#),
        Ok(Message::Hello { tracker: Some(t), .. }) if t == "NaN Infinity"
    ));
}

#[test]
fn the_framer_refuses_long_lines_and_carries_on() {
    let mut f = LineFramer::new(10);
    let mut out = Vec::new();
    f.push(b"short\r\n0123456789ab", &mut out);
    f.push(b"cdef\nok\n", &mut out);
    f.push(b"tail", &mut out);
    f.finish(&mut out);
    assert_eq!(
        out,
        [
            Framed::Line(b"short".to_vec()),
            Framed::TooLong(12),
            Framed::Line(b"ok".to_vec()),
            Framed::Line(b"tail".to_vec()),
        ]
    );
}

#[test]
fn a_mirrored_skeleton_is_noticed() {
    let mut c = core();
    let mut lines = String::new();
    for _ in 0..20 {
        // right and left exchanged: the subject seems to face away
        lines.push_str("{\"type\":\"skeleton\",\"joints\":{\"left_shoulder\":[0.2,0.4,2],\
            \"right_shoulder\":[-0.2,0.4,2],\"left_hip\":[0.1,-0.1,2],\"right_hip\":[-0.1,-0.1,2]}}\n");
    }
    feed(&mut c, &lines);
    assert_eq!(c.stats().facing_away_frames, 20);
}

proptest! {
    #[test]
    fn arbitrary_bytes_never_panic(chunks in proptest::collection::vec(
        proptest::collection::vec(any::<u8>(), 0..200), 0..8)) {
        let mut c = BridgeCore::new(
            BridgeSettings { max_line_bytes: 256, ..BridgeSettings::default() },
            &Listen::Unix("/p.sock".into()),
        );
        let mut out = Vec::new();
        c.opened(SenderKey::Unix(1), None, 0.0);
        for (i, ch) in chunks.iter().enumerate() {
            let _ = parse_line(ch);
            c.data(SenderKey::Unix(1), ch, i as f64, &mut out);
            c.datagram("127.0.0.1:9".parse().unwrap(), ch, i as f64, &mut out);
            c.tick(i as f64 * 0.7, &mut out);
        }
        c.closed(SenderKey::Unix(1), None, 100.0, &mut out);
    }

    #[test]
    fn arbitrary_json_like_lines_never_panic(
        line in "\\{(\"(type|joints|t|mapping|units|axes|confidence|version|tracker|swap_left_right)\":(\"(hello|skeleton|nite2|mediapipe|mm|x_right_y_down|[a-zA-Z_0-9]{0,8})\"|-?[0-9]{1,4}(\\.[0-9]+)?(e[0-9]{1,3})?|NaN|-?Infinity|null|true|\\[[-0-9.,eNaI ]{0,20}\\]|\\{(\"[a-zA-Z_0-9]{1,14}\":\\[[-0-9.,eNaI ]{0,20}\\],?){0,4}\\}),?){0,6}\\}"
    ) {
        let _ = parse_line(line.as_bytes());
        let mut c = core();
        let _ = feed(&mut c, &format!("{line}\n"));
    }
}

// --- real sockets

#[test]
fn unix_client_nite_frames_come_out_in_metres() {
    let dir = tempfile::tempdir().unwrap();
    let mut src = BridgeSource::bind(&unix_settings(dir.path()), MonotonicClock::new()).unwrap();
    let path = socket_path(&src);
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o660);
    }
    let mut client = UnixStream::connect(&path).unwrap();
    writeln!(
        client,
        r#"{{"type":"hello","version":1,"tracker":"NiTE2","mapping":"nite2","units":"mm"}}"#
    )
    .unwrap();
    for _ in 0..3 {
        writeln!(client, "{NITE_FRAME}").unwrap();
    }
    let got = collect(&mut src, Duration::from_secs(5), |e| count_frames(e) == 3);
    assert!(
        matches!(&got[0], SourceEvent::Connected { detail: d, .. } if d.starts_with("NiTE2 over unix:"))
    );
    let f = frames(&got);
    assert_eq!(f.len(), 3);
    for w in f.windows(2) {
        assert!(w[1].t >= w[0].t);
    }
    assert_eq!(f[0].device_t, Some(12.5));
    assert!(close(
        f[0].joint(Joint::RightFoot).unwrap(),
        [0.1, -0.97, 2.45]
    ));
    assert_eq!(src.stats().frames, 3);
    src.close();
    assert!(!path.exists(), "the socket file is removed on close");
}

#[test]
fn udp_on_loopback_with_azure_axes() {
    let settings = BridgeSettings {
        listen: "udp:127.0.0.1:0".into(),
        insecure_udp: true,
        mapping: Mapping::AzureKinect,
        ..BridgeSettings::default()
    };
    let mut src = BridgeSource::bind(&settings, MonotonicClock::new()).unwrap();
    let Listen::Udp(addr) = *src.local_addr() else {
        unreachable!()
    };
    assert_ne!(addr.port(), 0);
    let client = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    // two lines in one datagram, then one more
    client
        .send_to(
            b"{\"type\":\"hello\",\"tracker\":\"k4abt\"}\n{\"type\":\"skeleton\",\"t\":0.033,\"joints\":{\"HEAD\":[100,-600,2000]}}\n",
            addr,
        )
        .unwrap();
    client
        .send_to(
            b"{\"type\":\"skeleton\",\"t\":0.066,\"joints\":{\"HEAD\":[110,-600,2000]}}",
            addr,
        )
        .unwrap();
    let got = collect(&mut src, Duration::from_secs(5), |e| count_frames(e) == 2);
    assert!(
        matches!(&got[0], SourceEvent::Connected { detail: d, .. } if d.contains("k4abt over udp:127.0.0.1:"))
    );
    let f = frames(&got);
    assert!(close(f[0].joint(Joint::Head).unwrap(), [-0.1, 0.6, 2.0]));
    assert!(close(f[1].joint(Joint::Head).unwrap(), [-0.11, 0.6, 2.0]));
    assert_eq!(f[1].device_t, Some(0.066));
}

#[test]
fn bad_and_oversized_lines_beside_good_ones() {
    let dir = tempfile::tempdir().unwrap();
    let settings = BridgeSettings {
        max_line_bytes: 1024,
        ..unix_settings(dir.path())
    };
    let mut src = BridgeSource::bind(&settings, MonotonicClock::new()).unwrap();
    let mut client = UnixStream::connect(socket_path(&src)).unwrap();
    let good = |i: usize| {
        format!("{{\"type\":\"skeleton\",\"t\":{i},\"joints\":{{\"head\":[0,0.6,2]}}}}\n")
    };
    let mut stream = String::new();
    for i in 0..10 {
        stream.push_str(&good(i));
        match i % 5 {
            0 => stream.push_str("garbage\n"),
            1 => stream.push_str(&format!(
                "{{\"type\":\"skeleton\",\"joints\":{{\"head\":[0,0,{}]}}}}\n",
                "9".repeat(2000)
            )),
            2 => stream.push_str("{\"type\":\"launch\"}\n"),
            3 => stream.push_str("{\"type\":\"skeleton\",\"mapping\":\"xyz\",\"joints\":{}}\n"),
            _ => stream.push_str("\n\n"),
        }
    }
    client.write_all(stream.as_bytes()).unwrap();
    let got = collect(&mut src, Duration::from_secs(5), |e| count_frames(e) == 10);
    let f = frames(&got);
    let times: Vec<f64> = f.iter().map(|f| f.device_t.unwrap()).collect();
    assert_eq!(times, (0..10).map(|i| i as f64).collect::<Vec<_>>());
    let stats = src.stats();
    assert_eq!(stats.bad_lines.get("not_json"), Some(&2));
    assert_eq!(stats.bad_lines.get("too_long"), Some(&2));
    assert_eq!(stats.bad_lines.get("unknown_type"), Some(&2));
    assert_eq!(stats.bad_lines.get("unknown_mapping"), Some(&2));
    assert_eq!(stats.lines, 18);
    // the connection still works
    client.write_all(good(99).as_bytes()).unwrap();
    let more = collect(&mut src, Duration::from_secs(5), |e| count_frames(e) == 1);
    assert_eq!(frames(&more)[0].device_t, Some(99.0));
}

#[test]
fn disconnect_reconnect_and_silence() {
    let dir = tempfile::tempdir().unwrap();
    let settings = BridgeSettings {
        silence_timeout_s: 0.3,
        ..unix_settings(dir.path())
    };
    let mut src = BridgeSource::bind(&settings, MonotonicClock::new()).unwrap();
    let path = socket_path(&src);
    let frame = "{\"type\":\"skeleton\",\"joints\":{\"head\":[0,0.6,2]}}\n";
    let is_disc = |e: &SourceEvent| matches!(e, SourceEvent::Disconnected { .. });

    let mut a = UnixStream::connect(&path).unwrap();
    a.write_all(frame.as_bytes()).unwrap();
    let got = collect(&mut src, Duration::from_secs(5), |e| count_frames(e) == 1);
    assert!(matches!(got[0], SourceEvent::Connected { .. }));
    drop(a);
    let got = collect(&mut src, Duration::from_secs(5), |e| e.iter().any(is_disc));
    assert!(
        matches!(got.last(), Some(SourceEvent::Disconnected { reason: r, .. }) if r.contains("closed the connection")),
        "{got:?}"
    );

    // reconnect: Connected again, then silence gives Disconnected
    let mut b = UnixStream::connect(&path).unwrap();
    writeln!(b, "{{\"type\":\"hello\",\"tracker\":\"again\"}}").unwrap();
    b.write_all(frame.as_bytes()).unwrap();
    let got = collect(&mut src, Duration::from_secs(5), |e| count_frames(e) == 1);
    assert!(
        matches!(&got[0], SourceEvent::Connected { detail: d, .. } if d.starts_with("again over"))
    );
    let start = Instant::now();
    let got = collect(&mut src, Duration::from_secs(5), |e| e.iter().any(is_disc));
    assert!(
        matches!(got.last(), Some(SourceEvent::Disconnected { reason: r, .. }) if r.contains("no frames from again")),
        "{got:?}"
    );
    assert!(start.elapsed() >= Duration::from_millis(200));
    // frames again after the silence: Connected again
    b.write_all(frame.as_bytes()).unwrap();
    let got = collect(&mut src, Duration::from_secs(5), |e| count_frames(e) == 1);
    assert!(matches!(got[0], SourceEvent::Connected { .. }));
}

#[test]
fn a_stale_socket_is_replaced_and_poll_keeps_its_timeout() {
    let dir = tempfile::tempdir().unwrap();
    let settings = unix_settings(dir.path());
    let path = dir.path().join("run/sesc/tracker.sock");
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    // a socket file nobody listens on, as a crashed daemon leaves it
    drop(std::os::unix::net::UnixListener::bind(&path).unwrap());
    assert!(path.exists());
    let mut src = BridgeSource::bind(&settings, MonotonicClock::new()).unwrap();
    // a live one is not taken over
    let e = BridgeSource::bind(&settings, MonotonicClock::new())
        .err()
        .unwrap();
    assert!(e.to_string().contains("another daemon is listening"), "{e}");
    let start = Instant::now();
    let mut out = Vec::new();
    assert!(src.poll(Duration::from_millis(150), &mut out));
    let waited = start.elapsed();
    assert!(out.is_empty());
    assert!(
        waited >= Duration::from_millis(140) && waited < Duration::from_secs(1),
        "{waited:?}"
    );
}

#[test]
fn runs_as_a_source_task() {
    let dir = tempfile::tempdir().unwrap();
    let src = BridgeSource::bind(&unix_settings(dir.path()), MonotonicClock::new()).unwrap();
    let path = socket_path(&src);
    let stats = src.stats_handle();
    let (sink, rx) = SampleSink::channel(64);
    let stop = StopFlag::new();
    let handle = spawn(Box::new(src), sink, stop.clone()).unwrap();
    let mut client = UnixStream::connect(&path).unwrap();
    for i in 0..5 {
        writeln!(
            client,
            "{{\"type\":\"skeleton\",\"t\":{i},\"joints\":{{\"head\":[0,0.6,2]}}}}"
        )
        .unwrap();
    }
    let mut got = Vec::new();
    let end = Instant::now() + Duration::from_secs(5);
    while got
        .iter()
        .filter(|e| matches!(e, SourceEvent::Skeleton(_)))
        .count()
        < 5
        && Instant::now() < end
    {
        if let Ok(e) = rx.recv_timeout(Duration::from_millis(100)) {
            got.push(e);
        }
    }
    stop.stop();
    handle.join().unwrap();
    assert!(matches!(&got[0], SourceEvent::Connected { source, .. } if source == "bridge"));
    assert_eq!(
        got.iter()
            .filter(|e| matches!(e, SourceEvent::Skeleton(_)))
            .count(),
        5
    );
    assert_eq!(stats.snapshot().frames, 5);
    assert!(!path.exists(), "closed by the task");
}

/// Whether python3 runs; on CI (`CI=true`) its absence fails the test instead.
fn python3() -> bool {
    if std::process::Command::new("python3")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
    {
        return true;
    }
    assert!(
        std::env::var("CI").as_deref() != Ok("true"),
        "python3 is missing on CI: the bridge client test cannot run"
    );
    eprintln!("note: python3 not found, skipping the bridge_client.py test");
    false
}

#[test]
fn the_python_client_against_the_real_socket() {
    if !python3() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut src = BridgeSource::bind(&unix_settings(dir.path()), MonotonicClock::new()).unwrap();
    let path = socket_path(&src);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/bridge_client.py");
    let mut child = std::process::Command::new("python3")
        .arg(&script)
        .arg("--connect")
        .arg(format!("unix:{}", path.display()))
        .args([
            "--demo",
            "--mapping",
            "nite2",
            "--tracker",
            "demo",
            "--rate",
            "200",
            "--count",
            "20",
        ])
        .spawn()
        .unwrap();
    let got = collect(&mut src, Duration::from_secs(20), |e| count_frames(e) == 20);
    let status = child.wait().unwrap();
    assert!(status.success());
    assert!(
        matches!(&got[0], SourceEvent::Connected { detail: d, .. } if d.starts_with("demo over"))
    );
    let f = frames(&got);
    assert_eq!(f.len(), 20);
    // the demo stands 2.5 m away, head 0.62 m above the camera; NiTE mm became metres
    let head = f[0].joint(Joint::Head).unwrap();
    assert!(
        (head[1] - 0.62).abs() < 1e-6 && (head[2] - 2.5).abs() < 1e-6,
        "{head:?}"
    );
    assert!(f.iter().all(|f| faces_away(f) == Some(false)));
    assert_eq!(src.stats().dropped, BTreeMap::new());
    assert_eq!(src.stats().bad_lines, BTreeMap::new());
}

#[test]
fn the_python_client_over_udp_as_an_azure_kinect() {
    if !python3() {
        return;
    }
    let settings = BridgeSettings {
        listen: "udp:127.0.0.1:0".into(),
        insecure_udp: true,
        ..BridgeSettings::default()
    };
    let mut src = BridgeSource::bind(&settings, MonotonicClock::new()).unwrap();
    let addr = src.local_addr().to_string();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/bridge_client.py");
    let status = std::process::Command::new("python3")
        .arg(&script)
        .args(["--connect", &addr, "--demo", "--mapping", "azure_kinect"])
        .args(["--rate", "500", "--count", "10"])
        .status()
        .unwrap();
    assert!(status.success());
    let got = collect(&mut src, Duration::from_secs(10), |e| count_frames(e) == 10);
    let f = frames(&got);
    assert_eq!(f.len(), 10);
    // mm in x right / y down came back as the demo's metres in our frame
    let ls = f[0].joint(Joint::LeftShoulder).unwrap();
    assert!(close(ls, [-0.19, 0.40, 2.5]), "{ls:?}");
    assert!(f.iter().all(|f| faces_away(f) == Some(false)));
    assert_eq!(src.stats().dropped, BTreeMap::new());
}

#[test]
fn clients_beyond_max_clients_are_closed() {
    use std::io::Read;
    let dir = tempfile::tempdir().unwrap();
    let settings = BridgeSettings {
        max_clients: 1,
        ..unix_settings(dir.path())
    };
    let mut src = BridgeSource::bind(&settings, MonotonicClock::new()).unwrap();
    let path = socket_path(&src);
    let mut a = UnixStream::connect(&path).unwrap();
    a.write_all(b"{\"type\":\"skeleton\",\"joints\":{}}\n")
        .unwrap();
    collect(&mut src, Duration::from_secs(5), |e| count_frames(e) == 1);
    let mut b = UnixStream::connect(&path).unwrap();
    b.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut out = Vec::new();
    let end = Instant::now() + Duration::from_secs(5);
    while src.stats().refused_clients == 0 && Instant::now() < end {
        src.poll(Duration::from_millis(50), &mut out);
    }
    assert_eq!(src.stats().refused_clients, 1);
    let mut buf = [0u8; 8];
    assert_eq!(b.read(&mut buf).unwrap(), 0, "closed by the bridge");
    // the first client is unaffected (and a huge timeout returns with its frame)
    a.write_all(b"{\"type\":\"skeleton\",\"joints\":{}}\n")
        .unwrap();
    let mut got = Vec::new();
    assert!(src.poll(Duration::MAX, &mut got));
    assert_eq!(count_frames(&got), 1);
    a.write_all(b"{\"type\":\"skeleton\",\"joints\":{}}\n")
        .unwrap();
    let got = collect(&mut src, Duration::from_secs(5), |e| count_frames(e) == 1);
    assert_eq!(count_frames(&got), 1);
}

// --- physical limits, UDP tags

/// The NiTE frame with every coordinate multiplied by `k` (and `HEAD` at `head` when given).
fn nite_scaled(k: f64, head: Option<[f64; 3]>) -> String {
    let mut v: Value = serde_json::from_str(NITE_FRAME).unwrap();
    for (name, p) in v["joints"].as_object_mut().unwrap() {
        let q: Vec<f64> = p
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_f64().unwrap() * k)
            .collect();
        *p = serde_json::json!(match (name.as_str(), head) {
            ("HEAD", Some(h)) => h.to_vec(),
            _ => q,
        });
    }
    v.to_string()
}

#[test]
fn frames_outside_physical_limits_are_refused_and_counted() {
    let mut c = core();
    let hello = "{\"type\":\"hello\",\"mapping\":\"nite2\"}\n";
    let mut out = Vec::new();
    c.opened(SenderKey::Unix(1), Some(1000), 0.0);
    let send = |c: &mut BridgeCore, line: String, t: f64, out: &mut Vec<SourceEvent>| {
        c.data(SenderKey::Unix(1), format!("{line}\n").as_bytes(), t, out);
    };
    send(&mut c, hello.trim().to_string(), 0.0, &mut out);
    send(&mut c, NITE_FRAME.to_string(), 0.0, &mut out);
    // every joint ×10⁶, one joint at 10³⁰⁰, a skeleton scaled ×3 (bones 3× too long), one
    // shrunk onto the camera, and the whole body 5 m away 33 ms later
    send(&mut c, nite_scaled(1e6, None), 0.033, &mut out);
    send(
        &mut c,
        nite_scaled(1.0, Some([0.0, 0.0, 1e300])),
        0.066,
        &mut out,
    );
    send(&mut c, nite_scaled(3.0, None), 0.1, &mut out);
    send(&mut c, nite_scaled(1e-6, None), 0.133, &mut out);
    let mut far = nite_scaled(1.0, None);
    far = far
        .replace("2500", "7500")
        .replace("2480", "7480")
        .replace("2450", "7450");
    send(&mut c, far.clone(), 0.166, &mut out);
    // the good stream carries on at once
    send(&mut c, NITE_FRAME.to_string(), 0.2, &mut out);
    let f = frames(&out);
    assert_eq!(
        f.len(),
        3,
        "the good frames, and the shrunk one without its joints"
    );
    assert!(f[1].joints.iter().all(Option::is_none), "{:?}", f[1]);
    for f in [f[0], f[2]] {
        assert!(close(f.joint(Joint::Head).unwrap(), [0.01, 0.62, 2.5]));
    }
    let refused = &c.stats().refused_frames;
    assert_eq!(refused.get("too_far"), Some(&2), "{refused:?}");
    assert_eq!(refused.get("bone_too_long"), Some(&1), "{refused:?}");
    assert_eq!(refused.get("too_fast"), Some(&1), "{refused:?}");
    // joints at the camera are dropped one by one (a lost joint sent as zeros)
    assert_eq!(c.stats().dropped.get("too_near"), Some(&15));
    assert_eq!(c.stats().frames, 3);
    // a second later the far-away subject is believed: a refused burst never holds the
    // stream back for longer than that
    send(&mut c, far, 1.5, &mut out);
    assert_eq!(frames(&out).len(), 4);
}

#[test]
fn udp_tags_are_checked_and_replays_refused() {
    let secret = b"0123456789abcdef0123".to_vec();
    let sender = UdpAuth::new(secret.clone());
    let mut daemon = UdpAuth::new(secret);
    let now_s = 1_700_000_000.0;
    let seq = (now_s * 1e6) as u64;
    let payload = b"{\"type\":\"skeleton\",\"joints\":{}}\n";
    let datagram = [sender.tag(seq, payload).as_bytes(), payload].concat();
    assert_eq!(daemon.verify(&datagram, now_s), Ok(&payload[..]));
    assert_eq!(daemon.verify(&datagram, now_s), Err(AuthRefusal::Replayed));
    assert_eq!(
        daemon.verify(payload, now_s),
        Err(AuthRefusal::Unauthenticated)
    );
    // a changed payload, another secret, an old capture
    let mut changed = [sender.tag(seq + 1, payload).as_bytes(), payload].concat();
    let n = changed.len();
    changed[n - 3] = b'[';
    assert_eq!(daemon.verify(&changed, now_s), Err(AuthRefusal::BadTag));
    let other = UdpAuth::new(b"another secret of 16+ bytes".to_vec());
    let forged = [other.tag(seq + 2, payload).as_bytes(), payload].concat();
    assert_eq!(daemon.verify(&forged, now_s), Err(AuthRefusal::BadTag));
    let old = [sender.tag(seq + 3, payload).as_bytes(), payload].concat();
    assert_eq!(daemon.verify(&old, now_s + 60.0), Err(AuthRefusal::Stale));
    let next = [sender.tag(seq + 4, payload).as_bytes(), payload].concat();
    assert!(daemon.verify(&next, now_s).is_ok());
}

#[test]
fn secret_files_must_be_private_and_long_enough() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bridge.key");
    std::fs::write(&path, "short\n").unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o640)).unwrap();
    let e = UdpAuth::from_file(&path).unwrap_err();
    assert_eq!(e.key(), Some("bridge.secret_file"));
    assert!(e.to_string().contains("at least 16"), "{e}");
    std::fs::write(&path, "a secret of more than sixteen bytes\n").unwrap();
    assert!(UdpAuth::from_file(&path).is_ok());
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
    let e = UdpAuth::from_file(&path).unwrap_err().to_string();
    assert!(
        e.contains("bridge.secret_file") && e.contains("every user"),
        "{e}"
    );
}

#[test]
fn users_outside_allowed_uids_are_refused() {
    use std::io::Read;
    use std::os::unix::fs::MetadataExt;
    let dir = tempfile::tempdir().unwrap();
    let me = std::fs::metadata(dir.path()).unwrap().uid();
    let settings = BridgeSettings {
        allowed_uids: vec![me.wrapping_add(1)],
        ..unix_settings(dir.path())
    };
    let mut src = BridgeSource::bind(&settings, MonotonicClock::new()).unwrap();
    let mut c = UnixStream::connect(socket_path(&src)).unwrap();
    c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut out = Vec::new();
    let end = Instant::now() + Duration::from_secs(10);
    while src.stats().refused_clients == 0 && Instant::now() < end {
        src.poll(Duration::from_millis(50), &mut out);
    }
    assert_eq!(src.stats().refused_clients, 1);
    let mut buf = [0u8; 8];
    assert_eq!(c.read(&mut buf).unwrap(), 0, "closed by the bridge");
    // and our own uid allowed: taken
    let settings = BridgeSettings {
        allowed_uids: vec![me],
        ..unix_settings(&dir.path().join("b"))
    };
    let mut src = BridgeSource::bind(&settings, MonotonicClock::new()).unwrap();
    let mut c = UnixStream::connect(socket_path(&src)).unwrap();
    c.write_all(b"{\"type\":\"skeleton\",\"joints\":{}}\n")
        .unwrap();
    let got = collect(&mut src, Duration::from_secs(10), |e| count_frames(e) == 1);
    assert_eq!(count_frames(&got), 1);
    assert_eq!(src.stats().refused_clients, 0);
}

#[test]
fn log_allowances_belong_to_the_peer_not_the_connection() {
    let mut b = LogBudget::new(0.0);
    assert!((0..5).all(|_| b.take(0.0)), "a burst of 5");
    assert!(!b.take(0.1));
    assert!(!b.take(9.0));
    assert!(b.take(10.2), "one more every 10 s");
    assert!(!b.take(10.3));
    // a client that reconnects is the same peer: no fresh allowance
    let mut c = core();
    for id in 1..=20 {
        c.opened(SenderKey::Unix(id), Some(1000), 1.0);
        c.data(SenderKey::Unix(id), b"not json\n", 1.0, &mut Vec::new());
        c.closed(SenderKey::Unix(id), None, 1.0, &mut Vec::new());
    }
    assert_eq!(c.stats().bad_lines.get("not_json"), Some(&20));
    assert!(
        !c.log_allowed(Peer::Uid(1000), 1.0),
        "the 20 lines used it up"
    );
    assert!(
        c.log_allowed(Peer::Uid(1001), 1.0),
        "another user has their own"
    );
}

/// The log lines written while `f` runs (warnings and above), as text.
fn warnings_during(f: impl FnOnce()) -> String {
    #[derive(Clone, Default)]
    struct Capture(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);
    impl Write for Capture {
        fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(bytes);
            Ok(bytes.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let capture = Capture::default();
    let writer = capture.clone();
    let subscriber = tracing_subscriber::fmt()
        .with_max_level(tracing::Level::WARN)
        .with_ansi(false)
        .with_writer(move || writer.clone())
        .finish();
    tracing::subscriber::with_default(subscriber, f);
    let bytes = capture.0.lock().unwrap().clone();
    String::from_utf8(bytes).unwrap()
}

#[test]
fn a_tracker_that_goes_silent_beside_another_is_warned_about_once_by_its_escaped_name() {
    let mut c = core();
    let mut out = Vec::new();
    let frame = b"{\"type\":\"skeleton\",\"joints\":{}}\n";
    let hello = "{\"type\":\"hello\",\"tracker\":\"cam\\u202e\\nWARN forged\"}\n";
    c.opened(SenderKey::Unix(1), None, 0.0);
    c.opened(SenderKey::Unix(2), None, 0.0);
    c.data(SenderKey::Unix(1), frame, 0.1, &mut out);
    c.data(SenderKey::Unix(2), hello.as_bytes(), 0.1, &mut out);
    c.data(SenderKey::Unix(2), frame, 0.1, &mut out);
    let timeout = BridgeSettings::default().silence_timeout_s;
    let log = warnings_during(|| {
        // sender 1 goes on, sender 2 stops: past the silence timeout, then once more
        for t in [0.5, timeout + 0.2, timeout + 0.4] {
            c.data(SenderKey::Unix(1), frame, t, &mut out);
            c.tick(t, &mut out);
        }
    });
    let lines: Vec<&str> = log.lines().filter(|l| l.contains("no frames")).collect();
    assert_eq!(lines.len(), 1, "{log}");
    assert!(lines[0].contains("WARN"), "{log}");
    // the name is the sender's: escaped, it cannot forge a log line of its own
    assert!(lines[0].contains("cam\\u{202e}"), "{log}");
    assert!(!log.lines().any(|l| l.starts_with("WARN forged")), "{log}");
    assert!(
        !out.iter()
            .any(|e| matches!(e, SourceEvent::Disconnected { .. })),
        "sender 1 still streams: {out:?}"
    );
}
