//! The live sliding zero-phase filter against the offline `filtfilt_runs` on a realistic
//! centre-of-pressure trace, and its handling of gaps.

use sesc::signal::{filtfilt_runs, Butterworth2, SlidingZeroPhase};

/// SplitMix64 with Box–Muller: a small deterministic generator so the test needs no extra crate.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

const RATE: f64 = 15.0;

/// A CoP-like trace in mm at 15 Hz: quiet sway (0.1–1 Hz, a few mm), steps between postures of
/// 30–80 mm every 10–25 s with 1–2 s smooth transitions, and ~1 mm white noise.
fn cop_like(ticks: usize, seed: u64) -> Vec<f64> {
    let mut rng = Rng(seed);
    let sway: Vec<(f64, f64, f64)> = (0..4)
        .map(|_| {
            (
                rng.range(0.1, 1.0),
                rng.range(0.5, 3.0),
                rng.range(0.0, std::f64::consts::TAU),
            )
        })
        .collect();
    let duration = ticks as f64 / RATE;
    let mut steps = Vec::new();
    let mut t0 = 0.0;
    loop {
        t0 += rng.range(10.0, 25.0);
        if t0 >= duration {
            break;
        }
        let sign = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
        steps.push((t0, rng.range(1.0, 2.0), sign * rng.range(30.0, 80.0)));
    }
    (0..ticks)
        .map(|k| {
            let t = k as f64 / RATE;
            let mut x: f64 = sway
                .iter()
                .map(|(f, a, p)| a * (std::f64::consts::TAU * f * t + p).sin())
                .sum();
            for (start, dur, size) in &steps {
                let s = ((t - start) / dur).clamp(0.0, 1.0);
                x += size * s * s * (3.0 - 2.0 * s);
            }
            x + rng.normal()
        })
        .collect()
}

fn filter() -> Butterworth2 {
    Butterworth2::lowpass(5.0, RATE).unwrap()
}

/// Runs the live filter over `x` (then flushes) and checks the output is every tick, in order.
fn run_live(x: &[Option<[f64; 2]>], window: usize, lag: usize) -> Vec<Option<[f64; 2]>> {
    let mut live = SlidingZeroPhase::<2>::new(filter(), window, lag).unwrap();
    let mut out = Vec::new();
    for (k, v) in x.iter().enumerate() {
        live.push(k as i64, *v, &mut out);
        // Never more than `lag` ticks behind; a gap flushes at once.
        assert!(out.len() <= k + 1);
        assert!(out.len() + lag > k, "tick {k}: {} out", out.len());
        if v.is_none() {
            assert_eq!(
                out.len(),
                k + 1,
                "an invalid tick flushes everything before it"
            );
        }
    }
    live.flush(&mut out);
    assert_eq!(out.len(), x.len());
    for (i, (k, v)) in out.iter().enumerate() {
        assert_eq!(*k, i as i64);
        assert_eq!(v.is_some(), x[i].is_some(), "tick {k}: validity kept");
    }
    out.into_iter().map(|(_, v)| v).collect()
}

/// Max and rms of |live − offline| over the valid ticks of both channels.
fn compare(x: &[Option<[f64; 2]>], live: &[Option<[f64; 2]>]) -> (f64, f64) {
    let f = filter();
    let mut max = 0.0f64;
    let mut sum2 = 0.0;
    let mut n = 0usize;
    for c in 0..2 {
        let xc: Vec<Option<f64>> = x.iter().map(|v| v.map(|v| v[c])).collect();
        let off = filtfilt_runs(&f, &xc);
        for (o, l) in off.iter().zip(live) {
            match (o, l) {
                (Some(o), Some(l)) => {
                    let d = (o - l[c]).abs();
                    max = max.max(d);
                    sum2 += d * d;
                    n += 1;
                }
                (None, None) => {}
                _ => panic!("validity differs"),
            }
        }
    }
    (max, (sum2 / n as f64).sqrt())
}

fn trace(ticks: usize) -> Vec<Option<[f64; 2]>> {
    let xs = cop_like(ticks, 1);
    let ys = cop_like(ticks, 2);
    xs.into_iter().zip(ys).map(|(x, y)| Some([x, y])).collect()
}

// Measured (seeds 1, 2; 5 min at 15 Hz, both channels): max 0.036 mm, rms 0.0099 mm (see
// docs/signal.md). Why the bound: the live value differs from the offline one only through the
// backward pass's start at the window's end, `lag` = 5 ticks later (the start 24 ticks earlier
// has decayed by 0.49²⁴ ≈ 4e-8). That start-up error is the end samples' deviation from the odd
// (straight-line) extension — for this signal mostly the noise, σ = 1 mm, rarely above 4σ — times
// the decay over 5 ticks of poles of radius √a₂ ≈ 0.49, 0.49⁵ ≈ 0.028: so max ≲ 4 · 0.028 ≈ 0.11 mm
// and rms ≲ 0.028 mm. The asserts allow about twice the max and the rms estimate.
#[test]
fn live_output_stays_close_to_offline_filtfilt() {
    let x = trace(5 * 60 * 15);
    let live = run_live(&x, 30, 5);
    let (max, rms) = compare(&x, &live);
    eprintln!("live (30 ticks, lag 5) vs offline filtfilt: max {max:.4} mm, rms {rms:.4} mm");
    assert!(max < 0.2, "max {max} mm");
    assert!(rms < 0.03, "rms {rms} mm");
}

#[test]
fn more_lag_means_less_error() {
    let x = trace(2 * 60 * 15);
    let mut last = f64::INFINITY;
    for lag in [2, 5, 8, 12] {
        let (max, rms) = compare(&x, &run_live(&x, 30, lag));
        eprintln!("lag {lag}: max {max:.5} mm, rms {rms:.5} mm");
        assert!(rms < last, "lag {lag}");
        last = rms;
    }
}

#[test]
fn gaps_are_never_filtered_across() {
    let mut x = trace(3 * 60 * 15);
    // Gaps of 1, 2, 7 and 40 ticks, a lone valid tick, and a run of 3 valid ticks (shorter than
    // the lag) between gaps.
    let none = |x: &mut Vec<Option<[f64; 2]>>, r: std::ops::Range<usize>| {
        for v in &mut x[r] {
            *v = None;
        }
    };
    none(&mut x, 100..101);
    none(&mut x, 300..302);
    none(&mut x, 500..507);
    none(&mut x, 508..520); // tick 507 alone
    none(&mut x, 523..530); // ticks 520..523: a run of 3
    none(&mut x, 1000..1040);
    let live = run_live(&x, 30, 5);
    let (max, rms) = compare(&x, &live);
    eprintln!("with gaps: max {max:.4} mm, rms {rms:.4} mm");
    assert!(max < 0.2 && rms < 0.03);
    // Short runs are flushed whole, exactly as filtfilt of the run alone.
    assert_eq!(live[507], x[507]);
    let f = filter();
    for c in 0..2 {
        let run: Vec<f64> = (520..523).map(|k| x[k].unwrap()[c]).collect();
        let y = f.filtfilt(&run);
        for (i, k) in (520..523).enumerate() {
            assert_eq!(live[k].unwrap()[c], y[i]);
        }
    }
    // A huge jump across a gap does not leak into the other side: the values right after the
    // gap depend only on the new run.
    let mut y = x.clone();
    for v in y.iter_mut().take(1000).flatten() {
        v[0] += 1.0e6;
    }
    let live_y = run_live(&y, 30, 5);
    assert_eq!(&live_y[1040..], &live[1040..]);
}

#[test]
fn skipped_ticks_count_as_gaps() {
    let x = cop_like(200, 7);
    let mut live = SlidingZeroPhase::<1>::new(filter(), 30, 5).unwrap();
    let mut out = Vec::new();
    for k in 0..60 {
        live.push(k, Some([x[k as usize]]), &mut out);
    }
    assert_eq!(out.len(), 55);
    // Ticks 60..=62 never arrive; tick 63 does.
    live.push(63, Some([x[63]]), &mut out);
    assert_eq!(out.len(), 63);
    for (i, (k, v)) in out.iter().enumerate() {
        assert_eq!(*k, i as i64);
        assert_eq!(v.is_some(), i < 60);
    }
    // The old run was flushed as filtfilt of its last 30 ticks.
    let y = filter().filtfilt(&x[30..60]);
    for k in 55..60 {
        assert_eq!(out[k].1.unwrap()[0], y[k - 30]);
    }
    // Repeated and out-of-order ticks are ignored.
    let n = out.len();
    live.push(63, Some([0.0]), &mut out);
    live.push(10, Some([0.0]), &mut out);
    assert_eq!(out.len(), n);
    live.flush(&mut out);
    assert_eq!(out.last().unwrap().0, 63);
    assert_eq!(out.last().unwrap().1, Some([x[63]]));
    // Flushing twice adds nothing.
    let n = out.len();
    live.flush(&mut out);
    assert_eq!(out.len(), n);
}
