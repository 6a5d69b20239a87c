//! `cargo bench --bench daemon`: the live daemon's latency from a sample's arrival to its CoM
//! line on the socket, with 1, 10 and 100 clients subscribed to `com`.
//!
//! Everything is the real daemon's except the device: a `DaemonPipeline` on a `MonotonicClock`
//! (its own thread, its own `run` loop) publishes through a real `Hub`; `serve_with` serves a real
//! Unix socket in a temporary directory on a 2-worker tokio runtime (as `sesc daemon` does);
//! the clients are threads reading lines from the socket. A feeder thread replays a simulated
//! subject (board ~100 Hz, skeleton ~24 Hz, accelerometer 10 Hz) at real time and stamps every
//! sample with `clock.now_s()` just before sending it, as a device source does.
//!
//! Which arrival completes tick k. The live path feeds tick j to its filters once every channel
//! (load, CoP, each of the 21 joints) has a sample at or after t_j = j/15 (or has expired), and
//! the filters emit tick k when tick k + lag (lag = `signal.live_lag_ticks`, 5) is fed. So the
//! arrival that completes tick k is, over the channels, the latest of each channel's first
//! sample stamped at or after t_{k+lag}. The feeder mirrors the resamplers to know that instant.
//! Ticks whose window k..=k+lag is not clean (a channel's gap longer than `signal.max_gap_s`, so
//! a run of the filter ends, or a channel not started) are counted apart: their emission instant
//! follows other rules (expiry on the pipeline's 20 ms timer, early flush of a run).
//!
//! Reported: processing + delivery = client read instant − that arrival, and its two halves
//! (arrival → the pipeline thread hands the com message to the hub: the pipeline's work;
//! hand-over → line read by the client: serialisation, queue, writer task, socket, client
//! thread). Separately, the inherent signal-path delay: arrival − t_k (the lag plus the wait for
//! the next sample on the slowest channel), which no amount of speed removes.
//!
//! Environment: `SESC_BENCH_CLIENTS` (default "1,10,100"), `SESC_BENCH_POSTURES` (default 15:
//! a session of about 85 s), `SESC_BENCH_SEED` (default 7).

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde_json::Value;

use sesc::daemon::clock::{Clock, MonotonicClock};
use sesc::daemon::config::DaemonConfig;
use sesc::daemon::pipeline_thread::{Control, DaemonPipeline};
use sesc::daemon::sources::{SampleSink, SourceEvent};
use sesc::protocol::{ServerMessage, Stream};
use sesc::recording::{Record, JOINT_COUNT};
use sesc::server::Publisher;
use sesc::server::{bind, serve_with, Hub, ServeOptions};
use sesc::signal::{centre_of_pressure, tick_time, SignalSettings};
use sesc::simulate::{simulate, SimulatedSession, SimulationConfig};
use sesc::store::Store;

/// The real hub, with the instant each com message was handed to it (on the pipeline thread).
struct TimedHub {
    hub: Arc<Hub>,
    clock: MonotonicClock,
    rate_hz: f64,
    published: Mutex<Vec<(i64, f64)>>,
}

impl Publisher for TimedHub {
    /// Stamped when the pipeline hands the message over, before the hub serialises and queues
    /// it: a client's writer can be woken and read the line before `Hub::publish` returns.
    fn publish(&self, msg: &ServerMessage) {
        if let ServerMessage::Com { t, .. } = msg {
            let now = self.clock.now_s();
            let k = (t * self.rate_hz).round() as i64;
            self.published.lock().unwrap().push((k, now));
        }
        self.hub.publish(msg);
    }

    fn wants(&self, stream: Stream) -> bool {
        self.hub.wants(stream)
    }
}

/// A mirror of one channel's `GridResampler`: for every tick, the instant it became known and
/// whether it got a value from a sample (true) or was left invalid by a gap (false). Ticks
/// before the channel's first sample have no entry.
#[derive(Default)]
struct ChannelTimes {
    last: Option<f64>,
    next: i64,
    known: Vec<Option<(f64, bool)>>,
}

impl ChannelTimes {
    fn set(&mut self, k: i64, at: f64, valid: bool) {
        if k < 0 {
            return;
        }
        let i = k as usize;
        if self.known.len() <= i {
            self.known.resize(i + 1, None);
        }
        self.known[i] = Some((at, valid));
    }

    fn get(&self, k: i64) -> Option<(f64, bool)> {
        usize::try_from(k)
            .ok()
            .and_then(|i| self.known.get(i).copied().flatten())
    }

    fn push(&mut self, t: f64, s: &SignalSettings) {
        let tick = |k: i64| tick_time(k, s.rate_hz);
        match self.last {
            None => {
                let mut k = (t * s.rate_hz).floor() as i64;
                while tick(k) < t {
                    k += 1;
                }
                if tick(k) == t {
                    self.set(k, t, true);
                    k += 1;
                }
                self.next = k;
            }
            Some(prev) => {
                if t <= prev {
                    return;
                }
                let bridged = t - prev <= s.max_gap_s;
                let mut k = self.next;
                while tick(k) <= t {
                    if bridged || tick(k) == t {
                        self.set(k, t, true);
                    } else {
                        // expired by the pipeline's clock, not by this sample
                        self.set(k, (prev + s.max_gap_s).max(tick(k)).min(t), false);
                    }
                    k += 1;
                }
                self.next = k;
            }
        }
        self.last = Some(t);
    }
}

/// Every channel of the live path: load, CoP, then the joints.
struct Arrivals {
    signal: SignalSettings,
    spacing_mm: [f64; 2],
    channels: Vec<ChannelTimes>,
}

impl Arrivals {
    fn new(signal: SignalSettings, spacing_mm: [f64; 2]) -> Arrivals {
        Arrivals {
            signal,
            spacing_mm,
            channels: (0..2 + JOINT_COUNT)
                .map(|_| ChannelTimes::default())
                .collect(),
        }
    }

    fn board(&mut self, t: f64, kg: [f64; 4]) {
        let s = self.signal;
        self.channels[0].push(t, &s);
        if centre_of_pressure(kg, self.spacing_mm, s.min_load_kg).is_some() {
            self.channels[1].push(t, &s);
        }
    }

    fn skeleton(&mut self, t: f64, joints: &[Option<[f64; 3]>; JOINT_COUNT]) {
        let s = self.signal;
        for (j, p) in joints.iter().enumerate() {
            if p.is_some() {
                self.channels[2 + j].push(t, &s);
            }
        }
    }

    /// The arrival that completed tick k, if its whole window k..=k+lag is clean.
    fn completion(&self, k: i64) -> Option<f64> {
        let lag = self.signal.live_lag_ticks as i64;
        let mut at = f64::NEG_INFINITY;
        // channels that never had a sample (joints the tracker does not give) constrain nothing
        for c in self.channels.iter().filter(|c| c.last.is_some()) {
            for j in k..=k + lag {
                match c.get(j) {
                    Some((a, true)) => {
                        if j == k + lag {
                            at = at.max(a);
                        }
                    }
                    _ => return None,
                }
            }
        }
        Some(at)
    }
}

/// What one client saw: (tick, read instant) of every com line, and the dropped notices.
struct ClientLog {
    coms: Vec<(i64, f64)>,
    dropped: u64,
}

fn client(
    socket: &Path,
    clock: MonotonicClock,
    rate_hz: f64,
    ready: crossbeam_channel::Sender<()>,
) -> ClientLog {
    let stream = UnixStream::connect(socket).expect("connect");
    stream
        .set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    let mut writer = stream.try_clone().unwrap();
    let mut reader = BufReader::new(stream);
    let mut line = String::new();
    reader.read_line(&mut line).expect("hello");
    assert!(line.contains("\"hello\""), "{line}");
    writer
        .write_all(b"{\"id\":1,\"cmd\":\"subscribe\",\"streams\":[\"com\"]}\n")
        .unwrap();
    loop {
        line.clear();
        reader.read_line(&mut line).expect("subscribe reply");
        if line.contains("\"reply\"") {
            assert!(line.contains("\"ok\":true"), "{line}");
            break;
        }
    }
    ready.send(()).unwrap();
    let mut log = ClientLog {
        coms: Vec::with_capacity(2048),
        dropped: 0,
    };
    loop {
        line.clear();
        match reader.read_line(&mut line) {
            Ok(0) | Err(_) => break,
            Ok(_) => {}
        }
        let now = clock.now_s();
        let v: Value = match serde_json::from_str(&line) {
            Ok(v) => v,
            Err(_) => continue,
        };
        match v["type"].as_str() {
            Some("com") => {
                let t = v["t"].as_f64().unwrap_or(f64::NAN);
                log.coms.push(((t * rate_hz).round() as i64, now));
            }
            Some("dropped") => log.dropped += v["count"].as_u64().unwrap_or(0),
            Some("bye") => break,
            _ => {}
        }
    }
    log
}

/// Replays the session at real time, stamping each sample on the monotonic clock.
fn feed(
    session: &SimulatedSession,
    sink: &SampleSink,
    clock: MonotonicClock,
    signal: SignalSettings,
) -> (Arrivals, f64) {
    let mut arrivals = Arrivals::new(signal, session.header.board.sensor_spacing_mm);
    sink.send(SourceEvent::Header(Box::new(session.header.clone())));
    sink.send(SourceEvent::Connected {
        source: "bench".into(),
        detail: "simulated, real time".into(),
    });
    let wall0 = Instant::now();
    let t0 = session.records.first().map_or(0.0, |r| r.t());
    let mut worst_late = 0.0f64;
    for r in &session.records {
        let due = wall0 + Duration::from_secs_f64((r.t() - t0).max(0.0));
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        } else {
            worst_late = worst_late.max((now - due).as_secs_f64());
        }
        let stamp = clock.now_s();
        let event = match r {
            Record::Board(b) => {
                let mut b = b.clone();
                b.t = stamp;
                arrivals.board(stamp, b.kg);
                SourceEvent::Board(b)
            }
            Record::Skeleton(s) => {
                let mut s = s.clone();
                s.t = stamp;
                arrivals.skeleton(stamp, &s.joints);
                SourceEvent::Skeleton(s)
            }
            Record::Accel(a) => {
                let mut a = a.clone();
                a.t = stamp;
                SourceEvent::Accel(a)
            }
            Record::Mark(_) => continue,
        };
        sink.send(event);
    }
    sink.send(SourceEvent::Ended {
        source: "bench".into(),
    });
    (arrivals, worst_late)
}

/// Nearest-rank percentile of sorted values.
fn pct(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((p / 100.0 * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i]
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

struct RunResult {
    clients: usize,
    lines: usize,
    ticks_clean: usize,
    ticks_other: usize,
    dropped: u64,
    feeder_worst_late_ms: f64,
    /// ms, over every (clean tick, client)
    total: Vec<f64>,
    /// ms, over clean ticks
    processing: Vec<f64>,
    /// ms, over every (clean tick, client)
    delivery: Vec<f64>,
    /// ms, over clean ticks: arrival − t_k
    signal_delay: Vec<f64>,
    /// ms, over every (clean tick, client): read − t_k
    end_to_end: Vec<f64>,
    /// the worst (total ms, tick, processing ms, delivery ms)
    worst: Vec<(f64, i64, f64, f64)>,
    /// ms: read − arrival for ticks outside the clean set (approximate arrival)
    other: Vec<f64>,
}

fn run(clients: usize, session: &SimulatedSession) -> RunResult {
    let dir = tempfile::tempdir().unwrap();
    let mut config = DaemonConfig::default();
    config.daemon.state_dir = dir.path().join("state");
    config.daemon.watchdog = false;
    config.server.socket = dir.path().join("sescd.sock");
    config.server.max_clients = clients + 8;
    config.server.max_clients_per_uid = clients + 8;
    // no profile and no calibration: the literature model streams com as soon as the subject
    // has stood on the board for 2 s
    config.calibration.auto_start = false;
    let signal = config.signal;
    let rate_hz = signal.rate_hz;

    std::fs::create_dir_all(&config.daemon.state_dir).unwrap();
    let store = Store::open(&config.store_path()).unwrap();
    let clock = MonotonicClock::new();
    let hub = Arc::new(config.server.hub());
    let timed = Arc::new(TimedHub {
        hub: hub.clone(),
        clock,
        rate_hz,
        published: Mutex::new(Vec::new()),
    });
    let listener = bind(&config.server.socket, config.server.socket_mode).unwrap();
    let (sink, events) = SampleSink::channel(config.source.channel_capacity);
    let (cmd_tx, cmd_rx) = crossbeam_channel::bounded(64);
    let (ctl_tx, ctl_rx) = crossbeam_channel::unbounded();
    let pipeline = DaemonPipeline::new(
        config.clone(),
        Some(Arc::new(clock) as Arc<dyn Clock>),
        timed.clone(),
        Some(store),
    )
    .unwrap();
    let pipeline_thread = std::thread::Builder::new()
        .name("pipeline".into())
        .spawn(move || pipeline.run(events, cmd_rx, ctl_rx, || {}))
        .unwrap();

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let (shutdown_tx, shutdown_rx) = tokio::sync::watch::channel(false);
    let options = ServeOptions {
        shutdown_grace: Duration::from_millis(800),
        ..config.server.serve_options().unwrap()
    };
    let server = runtime.spawn(serve_with(
        listener,
        hub.clone(),
        cmd_tx,
        shutdown_rx,
        options,
    ));

    let (ready_tx, ready_rx) = crossbeam_channel::unbounded();
    let client_threads: Vec<_> = (0..clients)
        .map(|i| {
            let socket = config.server.socket.clone();
            let ready = ready_tx.clone();
            std::thread::Builder::new()
                .name(format!("client-{i}"))
                .spawn(move || client(&socket, clock, rate_hz, ready))
                .unwrap()
        })
        .collect();
    for _ in 0..clients {
        ready_rx
            .recv_timeout(Duration::from_secs(20))
            .expect("a client did not subscribe");
    }

    let (arrivals, worst_late) = feed(session, &sink, clock, signal);
    // let the last ticks through, then stop as the daemon does on SIGTERM
    std::thread::sleep(Duration::from_millis(1000));
    let _ = shutdown_tx.send(true);
    let _ = runtime.block_on(async { tokio::time::timeout(Duration::from_secs(5), server).await });
    let logs: Vec<ClientLog> = client_threads
        .into_iter()
        .map(|t| t.join().unwrap())
        .collect();
    let _ = ctl_tx.send(Control::Stop);
    pipeline_thread.join().unwrap();
    runtime.shutdown_timeout(Duration::from_millis(200));

    let published: std::collections::HashMap<i64, f64> =
        timed.published.lock().unwrap().iter().copied().collect();
    let mut r = RunResult {
        clients,
        lines: logs.iter().map(|l| l.coms.len()).sum(),
        ticks_clean: 0,
        ticks_other: 0,
        dropped: logs.iter().map(|l| l.dropped).sum(),
        feeder_worst_late_ms: worst_late * 1e3,
        total: Vec::new(),
        processing: Vec::new(),
        delivery: Vec::new(),
        signal_delay: Vec::new(),
        end_to_end: Vec::new(),
        worst: Vec::new(),
        other: Vec::new(),
    };
    for (&k, &pub_at) in &published {
        let tk = tick_time(k, rate_hz);
        match arrivals.completion(k) {
            Some(at) => {
                r.ticks_clean += 1;
                r.processing.push((pub_at - at) * 1e3);
                r.signal_delay.push((at - tk) * 1e3);
            }
            None => r.ticks_other += 1,
        }
    }
    for log in &logs {
        for &(k, read_at) in &log.coms {
            let pub_at = published.get(&k).copied().unwrap_or(f64::NAN);
            let tk = tick_time(k, rate_hz);
            match arrivals.completion(k) {
                Some(at) => {
                    let total = (read_at - at) * 1e3;
                    r.total.push(total);
                    r.delivery.push((read_at - pub_at) * 1e3);
                    r.end_to_end.push((read_at - tk) * 1e3);
                    r.worst
                        .push((total, k, (pub_at - at) * 1e3, (read_at - pub_at) * 1e3));
                }
                None => {
                    // approximate: the latest first-sample-after over the channels
                    let lag = signal.live_lag_ticks as i64;
                    let at = arrivals
                        .channels
                        .iter()
                        .filter_map(|c| c.get(k + lag).map(|a| a.0))
                        .fold(f64::NEG_INFINITY, f64::max);
                    r.other.push((read_at - at) * 1e3);
                }
            }
        }
    }
    r.worst.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut seen = std::collections::HashSet::new();
    r.worst.retain(|w| seen.insert(w.1));
    r.worst.truncate(5);
    r
}

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument is not supported (one table).
    let clients: Vec<usize> = std::env::var("SESC_BENCH_CLIENTS")
        .unwrap_or_else(|_| "1,10,100".into())
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    let mut sim = SimulationConfig::new(env_or("SESC_BENCH_SEED", 7));
    sim.postures = env_or("SESC_BENCH_POSTURES", 15);
    let session = simulate(&sim).expect("simulation");
    let duration = session.records.last().map_or(0.0, |r| r.t());
    let signal = SignalSettings::default();
    eprintln!(
        "daemon bench: simulated session seed {}, {} postures, {:.1} s, {} records; \
         clients {:?}; each run replays it at real time",
        sim.seed,
        sim.postures,
        duration,
        session.records.len(),
        clients
    );

    let results: Vec<RunResult> = clients
        .iter()
        .map(|&n| {
            let r = run(n, &session);
            eprintln!(
                "  {n} clients: {} com lines, {} ticks clean, {} other",
                r.lines, r.ticks_clean, r.ticks_other
            );
            r
        })
        .collect();

    println!();
    println!(
        "Processing + delivery: sample arrival (stamp of the sample that completed the tick) -> \
         com line read by a client, ms"
    );
    println!(
        "| clients | com lines read | ticks | min | p50 | p99 | max | arrival->publish p50 / p99 | publish->read p50 / p99 | dropped |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for r in &results {
        let t = sorted(r.total.clone());
        let p = sorted(r.processing.clone());
        let d = sorted(r.delivery.clone());
        println!(
            "| {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.3} / {:.3} | {:.2} / {:.2} | {} |",
            r.clients,
            r.lines,
            r.ticks_clean,
            t.first().copied().unwrap_or(f64::NAN),
            pct(&t, 50.0),
            pct(&t, 99.0),
            t.last().copied().unwrap_or(f64::NAN),
            pct(&p, 50.0),
            pct(&p, 99.0),
            pct(&d, 50.0),
            pct(&d, 99.0),
            r.dropped
        );
    }
    println!();
    println!(
        "Inherent signal-path delay (not processing): tick time t_k -> the arrival that completes it \
         (lag {} ticks = {:.3} s + the wait for the slowest channel's next sample), ms",
        signal.live_lag_ticks,
        signal.live_lag_ticks as f64 / signal.rate_hz
    );
    println!(
        "| clients | arrival - t_k p50 | p99 | max | read - t_k (end to end) p50 | p99 | max |"
    );
    println!("|---|---|---|---|---|---|---|");
    for r in &results {
        let s = sorted(r.signal_delay.clone());
        let e = sorted(r.end_to_end.clone());
        println!(
            "| {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
            r.clients,
            pct(&s, 50.0),
            pct(&s, 99.0),
            s.last().copied().unwrap_or(f64::NAN),
            pct(&e, 50.0),
            pct(&e, 99.0),
            e.last().copied().unwrap_or(f64::NAN)
        );
    }
    println!();
    for r in &results {
        let o = sorted(r.other.clone());
        println!(
            "{} clients: {} ticks outside the clean set (a gap > max_gap in their window), \
             read - approx. arrival p50 {:.1} ms, max {:.1} ms; feeder late by at most {:.2} ms",
            r.clients,
            r.ticks_other,
            pct(&o, 50.0),
            o.last().copied().unwrap_or(f64::NAN),
            r.feeder_worst_late_ms
        );
        for (total, k, p, d) in &r.worst {
            println!(
                "    worst tick {k} (t = {:.3} s): {total:.2} ms = arrival->publish {p:.3} + publish->read {d:.2}",
                tick_time(*k, signal.rate_hz)
            );
        }
    }
}
