//! Streaming linear interpolation onto the grid `t_k = k / rate`.
//!
//! One [`GridResampler`] per channel group (e.g. CoP x, y and total load; or one joint's x, y, z)
//! so that the values of a group share their sample times. Ticks are emitted in order, each
//! exactly once, as soon as they are known: when the first sample after the tick arrives, or, for
//! a source that went silent, when [`GridResampler::expire`] finds that the tick can no longer be
//! interpolated. A tick whose neighbouring samples are more than `max_gap_s` apart is invalid
//! (`None`): a gap is never bridged and no value is ever invented.

use super::SignalError;

/// The time of grid tick `k` at `rate_hz`: `k / rate_hz`. Every tick comparison in this module
/// uses this exact expression, so a sample stamped `k as f64 / rate_hz` lies exactly on tick `k`.
pub fn tick_time(k: i64, rate_hz: f64) -> f64 {
    k as f64 / rate_hz
}

/// A streaming linear interpolator of `N` channels onto the grid `t_k = k / rate_hz`.
#[derive(Debug, Clone)]
pub struct GridResampler<const N: usize> {
    rate_hz: f64,
    max_gap_s: f64,
    /// The last accepted sample.
    last: Option<(f64, [f64; N])>,
    /// The first tick not emitted yet (meaningful once `last` is set).
    next_tick: i64,
}

impl<const N: usize> GridResampler<N> {
    /// A resampler onto `t_k = k / rate_hz` (15 Hz in the paper) that interpolates across at most
    /// `max_gap_s` (default 0.25 s) between two samples.
    pub fn new(rate_hz: f64, max_gap_s: f64) -> Result<Self, SignalError> {
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(SignalError::InvalidRate { rate_hz });
        }
        if !(max_gap_s.is_finite() && max_gap_s >= 0.0) {
            return Err(SignalError::InvalidMaxGap { max_gap_s });
        }
        Ok(Self {
            rate_hz,
            max_gap_s,
            last: None,
            next_tick: 0,
        })
    }

    /// The grid rate.
    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    /// The longest gap between two samples that is interpolated across.
    pub fn max_gap_s(&self) -> f64 {
        self.max_gap_s
    }

    /// The first tick that has not been emitted yet, once a sample has been seen.
    pub fn next_tick(&self) -> Option<i64> {
        self.last.map(|_| self.next_tick)
    }

    #[inline]
    fn tick(&self, k: i64) -> f64 {
        tick_time(k, self.rate_hz)
    }

    /// The first tick `k` with `tick(k) > t` (`strictly = true`) or `tick(k) >= t`.
    fn first_tick_after(&self, t: f64, strictly: bool) -> i64 {
        let after = |k: i64| {
            if strictly {
                self.tick(k) > t
            } else {
                self.tick(k) >= t
            }
        };
        // `as` saturates, so absurd times cannot overflow here.
        let mut k = (t * self.rate_hz).floor() as i64;
        while !after(k) {
            k += 1;
        }
        while after(k - 1) {
            k -= 1;
        }
        k
    }

    /// Adds the sample `value` taken at `t` seconds and appends to `out` every tick `k` with
    /// `t_prev < t_k ≤ t` (in order, not already emitted): interpolated when
    /// `t − t_prev ≤ max_gap_s`, `None` otherwise. A tick exactly at `t` always takes `value`.
    /// The first sample emits only its own tick, if it lies exactly on one.
    ///
    /// Ignored: samples with `t ≤ t_prev` (duplicates, or time going backwards) and samples
    /// whose time or any value is not finite (a broken sample is treated as a missing one).
    #[inline]
    pub fn push(&mut self, t: f64, value: [f64; N], out: &mut Vec<(i64, Option<[f64; N]>)>) {
        if !t.is_finite() || value.iter().any(|v| !v.is_finite()) {
            return;
        }
        let Some((t_prev, v_prev)) = self.last else {
            let k = self.first_tick_after(t, false);
            if self.tick(k) == t {
                out.push((k, Some(value)));
                self.next_tick = k + 1;
            } else {
                self.next_tick = k;
            }
            self.last = Some((t, value));
            return;
        };
        if t <= t_prev {
            return;
        }
        let dt = t - t_prev;
        let bridged = dt <= self.max_gap_s;
        let mut k = self.next_tick;
        loop {
            let tk = self.tick(k);
            if tk > t {
                break;
            }
            let v = if tk == t {
                Some(value)
            } else if bridged {
                let w = (tk - t_prev) / dt;
                Some(std::array::from_fn(|i| {
                    v_prev[i] + w * (value[i] - v_prev[i])
                }))
            } else {
                None
            };
            out.push((k, v));
            k += 1;
        }
        self.next_tick = k;
        self.last = Some((t, value));
    }

    /// Declares invalid, now, the ticks that can no longer be interpolated because the source has
    /// been silent for more than `max_gap_s`: when `now_s − t_last > max_gap_s`, every tick not yet
    /// emitted with `t_last < t_k < now_s` is appended to `out` as `None`. (Any later sample is
    /// stamped at or after `now_s`, so it would be too far from `t_last`; a tick exactly at
    /// `now_s` is left for a sample that may land on it.) Later samples continue after these
    /// ticks, which are not emitted again. Does nothing before the first sample.
    pub fn expire(&mut self, now_s: f64, out: &mut Vec<(i64, Option<[f64; N]>)>) {
        let Some((t_last, _)) = self.last else {
            return;
        };
        let silent_s = now_s - t_last;
        if silent_s.is_nan() || silent_s <= self.max_gap_s {
            return;
        }
        let end = self.first_tick_after(now_s, false); // first tick with t_k >= now
        for k in self.next_tick..end {
            out.push((k, None));
        }
        self.next_tick = self.next_tick.max(end);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type Out<const N: usize> = Vec<(i64, Option<[f64; N]>)>;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn refuses_bad_parameters() {
        assert!(GridResampler::<1>::new(0.0, 0.25).is_err());
        assert!(GridResampler::<1>::new(f64::NAN, 0.25).is_err());
        assert!(GridResampler::<1>::new(15.0, -0.1).is_err());
        assert!(GridResampler::<1>::new(15.0, f64::INFINITY).is_err());
        assert!(GridResampler::<1>::new(15.0, 0.0).is_ok());
    }

    #[test]
    fn interpolates_linearly_between_samples() {
        // 10 Hz grid: ticks at 0.0, 0.1, 0.2, ...
        let mut r = GridResampler::<2>::new(10.0, 0.25).unwrap();
        let mut out: Out<2> = Vec::new();
        r.push(0.05, [0.0, 10.0], &mut out);
        assert!(out.is_empty(), "no tick before or at the first sample");
        r.push(0.25, [2.0, 30.0], &mut out);
        // Ticks 1 (0.1) and 2 (0.2): weights 0.25 and 0.75.
        assert_eq!(out.len(), 2);
        assert_eq!(out[0].0, 1);
        assert_eq!(out[1].0, 2);
        let a = out[0].1.unwrap();
        let b = out[1].1.unwrap();
        assert!(close(a[0], 0.5) && close(a[1], 15.0), "{a:?}");
        assert!(close(b[0], 1.5) && close(b[1], 25.0), "{b:?}");
        out.clear();
        // No tick in (0.25, 0.28].
        r.push(0.28, [5.0, 5.0], &mut out);
        assert!(out.is_empty());
        r.push(0.31, [6.0, 5.0], &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].0, 3);
        let c = out[0].1.unwrap();
        assert!(close(c[0], 5.0 + (0.3 - 0.28) / (0.31 - 0.28)), "{c:?}");
        assert!(close(c[1], 5.0));
    }

    #[test]
    fn tick_placement_at_15_hz() {
        let mut r = GridResampler::<1>::new(15.0, 0.25).unwrap();
        let mut out: Out<1> = Vec::new();
        // Board at 100 Hz, a ramp v = t; 2 s of samples.
        for i in 0..=200 {
            let t = 0.003 + i as f64 * 0.01;
            r.push(t, [t], &mut out);
        }
        // Ticks 1..=30 lie in (0.003, 2.003].
        let ks: Vec<i64> = out.iter().map(|(k, _)| *k).collect();
        assert_eq!(ks, (1..=30).collect::<Vec<_>>());
        for (k, v) in &out {
            assert!((v.unwrap()[0] - *k as f64 / 15.0).abs() < 1e-12);
        }
    }

    #[test]
    fn samples_exactly_on_ticks() {
        let mut r = GridResampler::<1>::new(15.0, 0.25).unwrap();
        let mut out: Out<1> = Vec::new();
        // First sample exactly on tick 3 (0.2 s): emitted at once with its value.
        r.push(tick_time(3, 15.0), [7.0], &mut out);
        assert_eq!(out, vec![(3, Some([7.0]))]);
        out.clear();
        // Next sample exactly on tick 5: tick 4 interpolated, tick 5 takes the value exactly.
        r.push(tick_time(5, 15.0), [9.1], &mut out);
        assert_eq!(out.len(), 2);
        assert_eq!(out[0].0, 4);
        assert!(close(out[0].1.unwrap()[0], 8.05));
        assert_eq!(out[1], (5, Some([9.1])));
        out.clear();
        // Negative ticks work too.
        let mut r = GridResampler::<1>::new(15.0, 0.25).unwrap();
        r.push(-0.1, [0.0], &mut out);
        r.push(0.0, [1.5], &mut out);
        assert_eq!(out.len(), 2);
        assert_eq!(out[0].0, -1);
        assert!(close(out[0].1.unwrap()[0], 1.5 * (0.1 - 1.0 / 15.0) / 0.1));
        assert_eq!(out[1], (0, Some([1.5])));
    }

    #[test]
    fn gaps_longer_than_max_gap_are_invalid() {
        let mut r = GridResampler::<1>::new(10.0, 0.25).unwrap();
        let mut out: Out<1> = Vec::new();
        r.push(0.05, [0.0], &mut out);
        r.push(0.30, [1.0], &mut out); // gap 0.25: bridged
        assert_eq!(out.len(), 3);
        assert!(out.iter().all(|(_, v)| v.is_some()));
        out.clear();
        r.push(0.56, [2.0], &mut out); // gap 0.26: ticks 4, 5 invalid
        assert_eq!(out, vec![(4, None), (5, None)]);
        out.clear();
        r.push(0.62, [3.0], &mut out); // back to normal
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].0, 6);
        assert!(close(out[0].1.unwrap()[0], 2.0 + 4.0 / 6.0));
        out.clear();
        // A long gap ending exactly on a tick: that tick has a real sample, it is kept.
        r.push(1.0, [4.0], &mut out);
        assert_eq!(out.len(), 4);
        assert!(out[..3].iter().all(|(_, v)| v.is_none()));
        assert_eq!(out[3], (10, Some([4.0])));
    }

    #[test]
    fn duplicates_and_broken_samples_are_ignored() {
        let mut r = GridResampler::<1>::new(10.0, 0.25).unwrap();
        let mut out: Out<1> = Vec::new();
        r.push(0.05, [0.0], &mut out);
        r.push(0.05, [100.0], &mut out);
        r.push(0.01, [100.0], &mut out);
        r.push(0.1, [f64::NAN], &mut out);
        r.push(f64::NAN, [1.0], &mut out);
        assert!(out.is_empty());
        r.push(0.15, [1.0], &mut out);
        assert_eq!(out.len(), 1);
        assert!(close(out[0].1.unwrap()[0], 0.5));
    }

    #[test]
    fn expire_declares_silent_ticks_invalid_once() {
        let mut r = GridResampler::<1>::new(10.0, 0.25).unwrap();
        let mut out: Out<1> = Vec::new();
        r.expire(100.0, &mut out);
        assert!(out.is_empty(), "nothing before the first sample");
        r.push(0.05, [0.0], &mut out);
        r.push(0.12, [1.0], &mut out);
        out.clear();
        // Not silent long enough yet: 0.36 − 0.12 = 0.24 ≤ 0.25.
        r.expire(0.36, &mut out);
        assert!(out.is_empty());
        // 0.52 − 0.12 = 0.40 > 0.25: ticks 2, 3, 4, 5 (0.2 .. 0.5) can no longer be interpolated.
        r.expire(0.52, &mut out);
        assert_eq!(out, vec![(2, None), (3, None), (4, None), (5, None)]);
        out.clear();
        // Expiring again adds only new ticks; a tick exactly at `now` is left alone.
        r.expire(0.6, &mut out);
        assert!(out.is_empty(), "{out:?}");
        r.expire(0.7, &mut out);
        assert_eq!(out, vec![(6, None)]);
        out.clear();
        // A sample exactly at tick 7 after the silence: its own tick is valid.
        r.push(0.7, [5.0], &mut out);
        assert_eq!(out, vec![(7, Some([5.0]))]);
        out.clear();
        r.push(0.85, [6.0], &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].0, 8);
        assert!(close(out[0].1.unwrap()[0], 5.0 + 1.0 / 1.5));
    }

    #[test]
    fn late_sample_after_expire_does_not_re_emit() {
        let mut r = GridResampler::<1>::new(10.0, 0.25).unwrap();
        let mut out: Out<1> = Vec::new();
        r.push(0.05, [0.0], &mut out);
        r.expire(0.55, &mut out); // ticks 1..=5 invalid
        assert_eq!(out.len(), 5);
        out.clear();
        // A sample stamped before `now` (a late arrival) cannot take back emitted ticks.
        r.push(0.25, [1.0], &mut out);
        assert!(out.is_empty());
        r.push(0.62, [2.0], &mut out);
        // Gap 0.37 > 0.25: tick 6 invalid.
        assert_eq!(out, vec![(6, None)]);
    }
}
