//! The Butterworth design and filtfilt against scipy (fixtures from
//! scripts/make_filtfilt_fixture.py; see docs/signal.md to regenerate them).

use std::path::PathBuf;

use serde::Deserialize;
use sesc::signal::{filtfilt_runs, Butterworth2};

#[derive(Deserialize)]
struct Fixture {
    scipy_version: String,
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Case {
    name: String,
    cutoff_hz: f64,
    sample_rate_hz: f64,
    b: Vec<f64>,
    a: Vec<f64>,
    padlen: Option<usize>,
    x: Vec<f64>,
    y: Vec<f64>,
}

fn load(file: &str) -> Fixture {
    let path: PathBuf = [
        env!("CARGO_MANIFEST_DIR"),
        "tests",
        "fixtures",
        "filtfilt",
        file,
    ]
    .iter()
    .collect();
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let f: Fixture =
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(!f.cases.is_empty());
    assert!(!f.scipy_version.is_empty());
    f
}

fn design(c: &Case) -> Butterworth2 {
    let f = Butterworth2::lowpass(c.cutoff_hz, c.sample_rate_hz).unwrap();
    assert_eq!(c.b.len(), 3);
    assert_eq!(c.a.len(), 3);
    for i in 0..3 {
        assert!(
            (f.b[i] - c.b[i]).abs() <= 1e-12,
            "{}: b[{i}] {} vs scipy {}",
            c.name,
            f.b[i],
            c.b[i]
        );
        assert!(
            (f.a[i] - c.a[i]).abs() <= 1e-12,
            "{}: a[{i}] {} vs scipy {}",
            c.name,
            f.a[i],
            c.a[i]
        );
    }
    f
}

/// |y − y_ref| ≤ 1e-9 · max(1, |y_ref|) everywhere; returns the largest relative error.
fn assert_close(name: &str, y: &[f64], y_ref: &[f64]) -> f64 {
    assert_eq!(y.len(), y_ref.len(), "{name}: length");
    let mut worst = 0.0f64;
    for (i, (y, r)) in y.iter().zip(y_ref).enumerate() {
        let err = (y - r).abs() / r.abs().max(1.0);
        assert!(
            err <= 1e-9,
            "{name}[{i}]: {y} vs scipy {r} (relative error {err:e})"
        );
        worst = worst.max(err);
    }
    worst
}

fn check_file(file: &str) {
    let fx = load(file);
    for c in &fx.cases {
        let f = design(c);
        let y = match c.padlen {
            None => f.filtfilt(&c.x),
            Some(p) => f.filtfilt_padlen(&c.x, p),
        };
        let worst = assert_close(&c.name, &y, &c.y);
        eprintln!(
            "{file} {} (n = {}): worst relative error {worst:.2e}",
            c.name,
            c.x.len()
        );
    }
}

#[test]
fn default_padding_matches_scipy() {
    check_file("default.json");
}

#[test]
fn long_trace_matches_scipy() {
    check_file("long.json");
}

#[test]
fn other_cutoffs_match_scipy() {
    check_file("other_cutoffs.json");
}

#[test]
fn short_inputs_match_scipy_with_padlen_n_minus_1() {
    check_file("short.json");
    // And `filtfilt` itself picks padlen = n − 1 for n ≤ 9 and scipy's 9 above.
    let fx = load("short.json");
    let mut seen = 0;
    for c in &fx.cases {
        let n = c.x.len();
        let default_here = match c.padlen {
            Some(p) => n <= 10 && p == n - 1,
            None => true,
        };
        if default_here {
            let f = design(c);
            assert_close(&c.name, &f.filtfilt(&c.x), &c.y);
            seen += 1;
        }
    }
    assert_eq!(
        seen,
        9 + 3,
        "n = 2..=10 with padlen n − 1, n = 10..=12 default"
    );
}

#[test]
fn runs_match_scipy_per_run() {
    // Two fixture inputs joined by a gap: each run must come out as scipy filtered it alone.
    let fx = load("default.json");
    let a = &fx.cases[0];
    let b = &fx.cases[3];
    let f = design(a);
    let mut x: Vec<Option<f64>> = a.x.iter().copied().map(Some).collect();
    x.push(None);
    x.extend(b.x.iter().copied().map(Some));
    let y = filtfilt_runs(&f, &x);
    assert_eq!(y[a.x.len()], None);
    let ya: Vec<f64> = y[..a.x.len()].iter().map(|v| v.unwrap()).collect();
    let yb: Vec<f64> = y[a.x.len() + 1..].iter().map(|v| v.unwrap()).collect();
    assert_close(&a.name, &ya, &a.y);
    assert_close(&b.name, &yb, &b.y);
}
