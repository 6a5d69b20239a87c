//! The `sesc` binary's clinical safety checks, run as a user runs them: postures counted as the
//! subject held them, the wrong subject's profile refused, weak identifications said in words.

use std::path::Path;
use std::process::{Command, Output};

fn sesc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sesc"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(args: &[&str]) -> String {
    let out = sesc(args);
    assert!(
        out.status.success(),
        "sesc {args:?} failed: {}\n{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn p(dir: &Path, name: &str) -> String {
    dir.join(name).display().to_string()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Seed 23 was not looked at while the detector was fixed (docs/simulator.md, "Postures
/// found"): every posture the subject held is found once, and nothing else but the standing at
/// the end, which is a still posture too.
#[test]
fn identify_finds_each_held_posture_once_on_a_held_out_seed() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&[
        "simulate",
        "--seed",
        "23",
        "-o",
        &p(d, "calib.jsonl"),
        "--truth",
        &p(d, "truth.json"),
    ]);
    ok(&["identify", &p(d, "calib.jsonl"), "-o", &p(d, "profile.json")]);
    let truth = json(&d.join("truth.json"));
    let held: Vec<(f64, f64)> = truth["postures"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| (h["t_start"].as_f64().unwrap(), h["t_end"].as_f64().unwrap()))
        .collect();
    let last_hold_end = held.last().unwrap().1;
    let subject_off_s = truth["subject_off_s"].as_f64().unwrap();
    let found: Vec<(f64, f64)> = json(&d.join("profile.json"))["report"]["postures"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p["t_start"].as_f64().unwrap(), p["t_end"].as_f64().unwrap()))
        .collect();
    // Detected postures reach up to a window's filter smear beyond the hold.
    let overlaps = |f: &(f64, f64), h: &(f64, f64)| f.1 > h.0 - 0.5 && f.0 < h.1 + 0.5;
    for h in &held {
        let n = found.iter().filter(|f| overlaps(f, h)).count();
        assert_eq!(n, 1, "hold {h:?} found {n} times in {found:?}");
    }
    let extra: Vec<&(f64, f64)> = found
        .iter()
        .filter(|f| !held.iter().any(|h| overlaps(f, h)))
        .collect();
    assert!(
        extra
            .iter()
            .all(|f| f.0 > last_hold_end && f.1 <= subject_off_s),
        "postures outside every hold: {extra:?}"
    );
    assert!(extra.len() <= 1, "{extra:?}");
}
