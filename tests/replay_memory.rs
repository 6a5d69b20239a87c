//! `sesc replay` holds no tick: its peak memory does not grow with the recording's length.
//!
//! The real binary replays a 2-minute and a 20-minute simulated session; its peak RSS (`VmHWM`
//! in /proc, read while it runs) may grow by the skeletons' values the literature model's
//! medians need (23 numbers a tick, ~3 MB for the 16,000 extra ticks, up to twice that with the vectors'
//! growth) and no more. A replay that held its ticks (~2.5 kB each, as before issue 12) would
//! grow by about 40 MB. No timing is asserted.

mod server_support;

use std::path::Path;
use std::process::{Command, Stdio};

use server_support::daemon::StderrDrain;

use sesc::recording::RecordingWriter;
use sesc::simulate::{simulate, SimulationConfig};

/// The `VmHWM` (peak resident memory) line of a live process, kB.
fn peak_rss_kb(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Runs `sesc args` to its end; returns the largest `VmHWM` seen while it ran, kB. (The peak
/// is a high-water mark, so the last reading before the exit is the largest; memory held
/// for the ticks would grow through the whole first pass, long before the exit.)
fn sesc_peak_kb(args: &[&str]) -> u64 {
    let mut child = Command::new(env!("CARGO_BIN_EXE_sesc"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run sesc");
    // read all along: a chatty child must not block on a full pipe while it is measured
    let stderr = StderrDrain::start(&mut child).expect("stderr is piped");
    let mut peak = 0;
    let status = loop {
        if let Some(kb) = peak_rss_kb(child.id()) {
            peak = peak.max(kb);
        }
        if let Some(status) = child.try_wait().expect("wait for sesc") {
            break status;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    };
    let err = stderr.finish();
    assert!(status.success(), "sesc {args:?}: {err}");
    peak
}

/// A simulated session written to `dir/name.jsonl.zst`, in this process (the simulator holds
/// the session in memory: it must not be one of the children measured).
fn recording(dir: &Path, name: &str, postures: usize) -> String {
    let mut config = SimulationConfig::new(5);
    config.postures = postures;
    let session = simulate(&config).expect("simulation");
    let path = dir.join(format!("{name}.jsonl.zst"));
    let mut w = RecordingWriter::create(&path, &session.header).unwrap();
    for r in &session.records {
        w.write(r).unwrap();
    }
    w.finish().unwrap();
    path.to_str().unwrap().to_string()
}

/// Replays `rec`; returns its peak RSS, kB.
fn replay_peak_kb(rec: &str, postures: usize) -> u64 {
    let out = format!("{rec}.com.jsonl");
    let peak = sesc_peak_kb(&["replay", rec, "--model", "winter", "-o", &out]);
    let lines = std::fs::read_to_string(&out).unwrap().lines().count();
    assert!(lines > postures * 40, "{rec}: {lines} lines");
    peak
}

#[test]
fn replay_memory_does_not_grow_with_the_recording() {
    let dir = tempfile::tempdir().unwrap();
    let short_rec = recording(dir.path(), "short", 22);
    let long_rec = recording(dir.path(), "long", 220);
    let short = replay_peak_kb(&short_rec, 22);
    let long = replay_peak_kb(&long_rec, 220);
    eprintln!("replay's peak RSS: {short} kB for 22 postures, {long} kB for 220");
    assert!(
        long < short + 16 * 1024,
        "peak grew by {} kB",
        long.saturating_sub(short)
    );
}
