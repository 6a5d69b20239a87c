//! Offline zero-phase filtering in constant memory: [`super::filtfilt_runs`] on a stream.
//!
//! The whole-run filter ([`Butterworth2::filtfilt`] on each run of valid ticks) needs the run's
//! end before its backward pass can start. This one runs the forward pass as the ticks come
//! (the same arithmetic, so the same values) and keeps its outputs for the ticks not emitted
//! yet. Once `2·settle` are held, it runs the backward pass from the newest, started in the
//! steady state of that value, and emits the oldest `settle`: each of those is at least `settle`
//! ticks from the approximate start, whose effect has decayed by the filter's pole radius to the
//! power `settle` (see [`settle_ticks`]: below 1e-17, under the rounding of an f64). When the
//! run ends it finishes exactly as `filtfilt` does (the odd extension at the end, the backward
//! pass from the true end), so the last ticks of every run, and every run shorter than
//! `2·settle + 10` ticks, are the whole-run values to the bit. Memory: at most `2·settle + 10`
//! ticks per channel, whatever the run's length.

use std::collections::VecDeque;

use super::butterworth::DEFAULT_PADLEN;
use super::Butterworth2;

/// What the start of the backward pass may still contribute to an emitted tick: below an f64's
/// rounding of the value itself.
const SETTLED: f64 = 1e-17;
/// Margin for the polynomial factor of a double pole (`n·rⁿ`) and for rounding.
const SETTLE_MARGIN_TICKS: usize = 16;
/// Filters whose poles lie within 1e-6 of the unit circle (a cut-off at 0 or at Nyquist, which the
/// design refuses anyway) are held to this many ticks: memory stays bounded.
const MAX_SETTLE_TICKS: usize = 1 << 16;

/// How far behind the newest tick the backward pass must start for a transient of the filter
/// to have decayed below [`SETTLED`]: `ln(SETTLED) / ln(r)` ticks for pole radius `r`, plus a
/// margin. 71 ticks (4.7 s at 15 Hz) for the default 5 Hz cut-off at 15 Hz (r = 0.49).
pub fn settle_ticks(filter: &Butterworth2) -> usize {
    let r = pole_radius(filter);
    if r.is_nan() || r >= 1.0 - 1e-6 {
        return MAX_SETTLE_TICKS;
    }
    if r <= 0.0 {
        return SETTLE_MARGIN_TICKS;
    }
    let n = (SETTLED.ln() / r.ln()).ceil() as usize + SETTLE_MARGIN_TICKS;
    n.min(MAX_SETTLE_TICKS)
}

/// The largest magnitude of the roots of `z² + a1·z + a2`.
fn pole_radius(filter: &Butterworth2) -> f64 {
    let [_, a1, a2] = filter.a;
    let disc = a1 * a1 - 4.0 * a2;
    if disc < 0.0 {
        a2.sqrt() // complex pair: |z|² = a2
    } else {
        let s = disc.sqrt();
        ((-a1 + s) / 2.0).abs().max(((-a1 - s) / 2.0).abs())
    }
}

/// One direct-form-II-transposed step of `lfilter`, the same arithmetic as `Butterworth2`'s.
fn step(f: &Butterworth2, z: &mut [f64; 2], x: f64) -> f64 {
    let [b0, b1, b2] = f.b;
    let [_, a1, a2] = f.a;
    let y = b0 * x + z[0];
    z[0] = b1 * x - a1 * y + z[1];
    z[1] = b2 * x - a2 * y;
    y
}

/// The steady state for a constant `x` (`lfilter_zi · x`).
fn steady(zi: [f64; 2], x: f64) -> [f64; 2] {
    [zi[0] * x, zi[1] * x]
}

/// Where a [`StreamingZeroPhase`] puts the ticks it made final, in order: a `Vec`, or the
/// `VecDeque` the offline path takes them from (no copy through a buffer).
pub trait TickSink<const N: usize> {
    fn put(&mut self, k: i64, v: Option<[f64; N]>);
}

impl<const N: usize> TickSink<N> for Vec<(i64, Option<[f64; N]>)> {
    fn put(&mut self, k: i64, v: Option<[f64; N]>) {
        self.push((k, v));
    }
}

impl<const N: usize> TickSink<N> for VecDeque<(i64, Option<[f64; N]>)> {
    fn put(&mut self, k: i64, v: Option<[f64; N]>) {
        self.push_back((k, v));
    }
}

/// A streaming [`super::filtfilt_runs`] for `N` channels on the tick grid.
#[derive(Debug, Clone)]
pub struct StreamingZeroPhase<const N: usize> {
    filter: Butterworth2,
    zi: [f64; 2],
    settle: usize,
    /// The first values of the current run, before the forward pass can start (it needs
    /// `DEFAULT_PADLEN + 1` for the odd extension; shorter runs are filtered whole).
    head: Vec<[f64; N]>,
    /// The tick of the first value in `head` / `held`.
    first_k: i64,
    /// The forward pass's state per channel, once started.
    forward: [[f64; 2]; N],
    /// (input, forward output) of the run's ticks not emitted yet, oldest first, from `first_k`.
    /// Once the forward pass started it holds at least `DEFAULT_PADLEN + 1` (the start's, then
    /// `settle`), so its inputs are also the run's newest for the end's odd extension.
    held: VecDeque<([f64; N], [f64; N])>,
    /// The next tick expected (meaningful once a tick was pushed).
    next_k: Option<i64>,
    /// Backward-pass scratch, reused.
    scratch: Vec<[f64; N]>,
}

impl<const N: usize> StreamingZeroPhase<N> {
    pub fn new(filter: Butterworth2) -> Self {
        let settle = settle_ticks(&filter);
        // `held` keeps at least `settle` ticks after an emission: the end's extension needs
        // `DEFAULT_PADLEN + 1` of them.
        debug_assert!(settle > DEFAULT_PADLEN);
        StreamingZeroPhase {
            filter,
            zi: filter.lfilter_zi(),
            settle,
            head: Vec::with_capacity(DEFAULT_PADLEN + 1),
            first_k: 0,
            forward: [[0.0; 2]; N],
            held: VecDeque::with_capacity(2 * settle + 1),
            next_k: None,
            scratch: Vec::new(),
        }
    }

    /// Ticks a value waits at most before it is emitted (within a run).
    pub fn max_delay_ticks(&self) -> usize {
        2 * self.settle + DEFAULT_PADLEN
    }

    /// The first tick not emitted yet, once a tick was pushed: everything before it is out.
    pub fn frontier(&self) -> Option<i64> {
        self.next_k.map(|next| {
            if self.head.is_empty() && self.held.is_empty() {
                next
            } else {
                self.first_k
            }
        })
    }

    /// Adds tick `k` (`None` = invalid; a non-finite value counts as invalid) and appends to
    /// `out` every tick now final, in order. Ticks must come in order without gaps (as the
    /// resampler gives them); a skipped tick ends the run like a `None`. Ticks not after the
    /// previous one are ignored.
    pub fn push(&mut self, k: i64, x: Option<[f64; N]>, out: &mut impl TickSink<N>) {
        if let Some(next) = self.next_k {
            if k < next {
                return;
            }
            if k > next {
                self.end_run(out);
                for j in next..k {
                    out.put(j, None);
                }
            }
        }
        self.next_k = Some(k + 1);
        let Some(x) = x.filter(|x| x.iter().all(|v| v.is_finite())) else {
            self.end_run(out);
            out.put(k, None);
            return;
        };
        if self.head.is_empty() && self.held.is_empty() {
            self.first_k = k;
        }
        if self.held.is_empty() && self.head.len() < DEFAULT_PADLEN + 1 {
            self.head.push(x);
            if self.head.len() == DEFAULT_PADLEN + 1 {
                self.start_forward();
            }
            return;
        }
        let y = self.forward_step(x);
        self.held.push_back((x, y));
        if self.held.len() >= 2 * self.settle {
            self.emit_settled(out);
        }
    }

    /// Ends the stream: the current run's ticks are emitted, as at the end of a run.
    pub fn flush(&mut self, out: &mut impl TickSink<N>) {
        self.end_run(out);
    }

    fn forward_step(&mut self, x: [f64; N]) -> [f64; N] {
        std::array::from_fn(|c| step(&self.filter, &mut self.forward[c], x[c]))
    }

    /// The run has `DEFAULT_PADLEN + 1` values: the odd extension before its start, the forward
    /// pass through it and through them.
    fn start_forward(&mut self) {
        let p = DEFAULT_PADLEN;
        let head = std::mem::take(&mut self.head);
        let first = head[0];
        let pre = |i: usize| -> [f64; N] { std::array::from_fn(|c| 2.0 * first[c] - head[i][c]) };
        let ext0 = pre(p);
        self.forward = std::array::from_fn(|c| steady(self.zi, ext0[c]));
        for i in (1..=p).rev() {
            self.forward_step(pre(i));
        }
        for x in &head {
            let y = self.forward_step(*x);
            self.held.push_back((*x, y));
        }
        // Keep the allocation for the next run.
        self.head = head;
        self.head.clear();
    }

    /// The backward pass from the newest held tick, started in its steady state; emits the
    /// oldest `held.len() − settle`.
    fn emit_settled(&mut self, out: &mut impl TickSink<N>) {
        let newest = self.held.back().map(|(_, y)| *y).unwrap_or([0.0; N]);
        let mut z: [[f64; 2]; N] = std::array::from_fn(|c| steady(self.zi, newest[c]));
        self.scratch.clear();
        for (_, y) in self.held.iter().rev() {
            let v: [f64; N] = std::array::from_fn(|c| step(&self.filter, &mut z[c], y[c]));
            self.scratch.push(v);
        }
        let emit = self.held.len() - self.settle;
        // `scratch` is newest first: the oldest `emit` are its last.
        for (i, v) in self.scratch.iter().rev().take(emit).enumerate() {
            out.put(self.first_k + i as i64, Some(*v));
        }
        self.held.drain(..emit);
        self.first_k += emit as i64;
    }

    /// Emits the current run's held ticks exactly as `filtfilt` would end it, and ends the run.
    fn end_run(&mut self, out: &mut impl TickSink<N>) {
        if !self.head.is_empty() {
            // A run too short to have started: filtered whole, as `filtfilt` does.
            let mut filtered: Vec<[f64; N]> = vec![[0.0; N]; self.head.len()];
            let mut column = Vec::with_capacity(self.head.len());
            let mut result = Vec::new();
            for c in 0..N {
                column.clear();
                column.extend(self.head.iter().map(|v| v[c]));
                self.filter.filtfilt_into(&column, &mut result);
                for (f, r) in filtered.iter_mut().zip(&result) {
                    f[c] = *r;
                }
            }
            for (i, v) in filtered.into_iter().enumerate() {
                out.put(self.first_k + i as i64, Some(v));
            }
            self.head.clear();
        } else if !self.held.is_empty() {
            self.finish_held(out);
        }
    }

    /// The odd extension after the run's last value, the forward pass through it, then the
    /// backward pass from its end through every held tick: `filtfilt`'s own ending.
    fn finish_held(&mut self, out: &mut impl TickSink<N>) {
        let p = DEFAULT_PADLEN;
        let n = self.held.len(); // at least p + 1 (see `held`)
        let last = self.held[n - 1].0;
        let mut post_y: Vec<[f64; N]> = Vec::with_capacity(p);
        for i in (n - 1 - p..n - 1).rev() {
            let v: [f64; N] = std::array::from_fn(|c| 2.0 * last[c] - self.held[i].0[c]);
            post_y.push(self.forward_step(v));
        }
        let end = *post_y.last().unwrap_or(&last);
        let mut z: [[f64; 2]; N] = std::array::from_fn(|c| steady(self.zi, end[c]));
        for y in post_y.iter().rev() {
            for c in 0..N {
                step(&self.filter, &mut z[c], y[c]);
            }
        }
        self.scratch.clear();
        for (_, y) in self.held.iter().rev() {
            let v: [f64; N] = std::array::from_fn(|c| step(&self.filter, &mut z[c], y[c]));
            self.scratch.push(v);
        }
        for (i, v) in self.scratch.iter().rev().enumerate() {
            out.put(self.first_k + i as i64, Some(*v));
        }
        self.held.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signal::filtfilt_runs;

    fn filter() -> Butterworth2 {
        Butterworth2::lowpass(5.0, 15.0).unwrap()
    }

    /// The stream's output for `x` (ticks 0..), as one dense series.
    fn stream(f: Butterworth2, x: &[Option<f64>]) -> Vec<Option<f64>> {
        let mut s = StreamingZeroPhase::<1>::new(f);
        let mut out = Vec::new();
        for (k, v) in x.iter().enumerate() {
            s.push(k as i64, v.map(|v| [v]), &mut out);
        }
        s.flush(&mut out);
        let ks: Vec<i64> = out.iter().map(|(k, _)| *k).collect();
        assert_eq!(ks, (0..x.len() as i64).collect::<Vec<_>>());
        out.into_iter().map(|(_, v)| v.map(|v| v[0])).collect()
    }

    fn series(n: usize, gaps: &[usize]) -> Vec<Option<f64>> {
        (0..n)
            .map(|i| {
                let t = i as f64 / 15.0;
                (!gaps.contains(&i)).then(|| 300.0 * (1.3 * t).sin() + 20.0 * (7.0 * t).cos() + t)
            })
            .collect()
    }

    #[test]
    fn settle_for_the_default_filter() {
        assert_eq!(settle_ticks(&filter()), 71);
        let slow = Butterworth2::lowpass(0.5, 15.0).unwrap();
        assert!(settle_ticks(&slow) > 71 && settle_ticks(&slow) < MAX_SETTLE_TICKS);
    }

    #[test]
    fn equals_the_whole_run_filter() {
        for f in [filter(), Butterworth2::lowpass(1.0, 15.0).unwrap()] {
            for (n, gaps) in [
                (0, vec![]),
                (1, vec![]),
                (7, vec![]),
                (10, vec![]),
                (11, vec![]),
                (140, vec![]),
                (2000, vec![]),
                (2000, vec![0, 5, 6, 300, 301, 302, 1999]),
                (900, vec![12, 500]),
            ] {
                let x = series(n, &gaps);
                let whole = filtfilt_runs(&f, &x);
                let got = stream(f, &x);
                assert_eq!(got.len(), whole.len());
                for (i, (a, b)) in got.iter().zip(&whole).enumerate() {
                    match (a, b) {
                        (Some(a), Some(b)) => {
                            assert!((a - b).abs() <= 1e-9, "n {n} tick {i}: {a} vs {b}")
                        }
                        (None, None) => {}
                        _ => panic!("n {n} tick {i}: {a:?} vs {b:?}"),
                    }
                }
            }
        }
    }

    #[test]
    fn holds_a_bounded_number_of_ticks() {
        let mut s = StreamingZeroPhase::<2>::new(filter());
        let mut out = Vec::new();
        for k in 0..10_000i64 {
            s.push(k, Some([k as f64, 1.0]), &mut out);
            let emitted = out.len() as i64;
            assert!(k + 1 - emitted <= s.max_delay_ticks() as i64);
            assert_eq!(s.frontier(), Some(emitted));
        }
    }
}
