//! Second-order Butterworth low-pass and scipy-compatible zero-phase filtering.
//!
//! The design is scipy's `butter(2, cutoff / (rate / 2))`: analogue prototype poles
//! `−exp(±iπ/4)`, pre-warped cut-off `W = 4·tan(π·cutoff/rate)` (scipy's `fs = 2` convention) and
//! the bilinear transform `s = 4·(z − 1)/(z + 1)`. Written with `K = tan(π·cutoff/rate)` this is
//! the closed form used below; it agrees with scipy's zpk route to rounding (~1e-16).
//!
//! [`Butterworth2::filtfilt`] reproduces `scipy.signal.filtfilt(b, a, x)` with its defaults: odd
//! extension of `padlen = 3·max(len(a), len(b)) = 9` samples at each end, a forward pass of
//! `lfilter` (direct form II transposed) started from `lfilter_zi(b, a)·ext[0]`, a backward pass
//! started from `lfilter_zi(b, a)·y[-1]`, and the padding removed.

use super::SignalError;

/// scipy's default `padlen` for a filter with 3 coefficients in `b` and `a`.
pub const DEFAULT_PADLEN: usize = 9;

/// A second-order IIR filter in transfer-function form, `a[0] = 1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Butterworth2 {
    pub b: [f64; 3],
    pub a: [f64; 3],
}

impl Butterworth2 {
    /// Designs the low-pass `scipy.signal.butter(2, cutoff_hz / (sample_rate_hz / 2))`.
    ///
    /// Errors unless `sample_rate_hz` is finite and positive and `cutoff_hz` is finite and in
    /// `(0, sample_rate_hz / 2)` (scipy's `0 < Wn < 1`).
    pub fn lowpass(cutoff_hz: f64, sample_rate_hz: f64) -> Result<Self, SignalError> {
        if !(sample_rate_hz.is_finite() && sample_rate_hz > 0.0) {
            return Err(SignalError::InvalidRate {
                rate_hz: sample_rate_hz,
            });
        }
        let wn = cutoff_hz / (sample_rate_hz / 2.0);
        if !(cutoff_hz.is_finite() && wn > 0.0 && wn < 1.0) {
            return Err(SignalError::InvalidCutoff {
                cutoff_hz,
                sample_rate_hz,
            });
        }
        let k = (std::f64::consts::PI * wn / 2.0).tan();
        let k2 = k * k;
        let sqrt2k = std::f64::consts::SQRT_2 * k;
        let d = 1.0 + sqrt2k + k2;
        let b0 = k2 / d;
        Ok(Self {
            b: [b0, 2.0 * b0, b0],
            a: [1.0, 2.0 * (k2 - 1.0) / d, (1.0 - sqrt2k + k2) / d],
        })
    }

    /// The steady state of the filter's two delays for a unit step, `scipy.signal.lfilter_zi`.
    pub fn lfilter_zi(&self) -> [f64; 2] {
        let [b0, b1, b2] = self.b;
        let [_, a1, a2] = self.a;
        // DC gain g; in steady state y = g for x = 1: z1 = b2 − a2·g, z0 = b1 − a1·g + z1.
        let g = (b0 + b1 + b2) / (1.0 + a1 + a2);
        let z1 = b2 - a2 * g;
        [b1 - a1 * g + z1, z1]
    }

    /// `scipy.signal.lfilter(b, a, x, zi=zi)` (direct form II transposed), in place.
    fn lfilter_in_place(&self, x: &mut [f64], zi: [f64; 2]) {
        let [b0, b1, b2] = self.b;
        let [_, a1, a2] = self.a;
        let [mut z0, mut z1] = zi;
        for v in x.iter_mut() {
            let xn = *v;
            let yn = b0 * xn + z0;
            z0 = b1 * xn - a1 * yn + z1;
            z1 = b2 * xn - a2 * yn;
            *v = yn;
        }
    }

    /// Zero-phase filtering equal to `scipy.signal.filtfilt(b, a, x)` with its defaults
    /// (`padtype='odd'`, `padlen = 9`) for `x.len() > 9`.
    ///
    /// scipy refuses `len(x) <= padlen`; this does not: for `2 ≤ n ≤ 9` it uses
    /// `padlen = n − 1` (equal to `filtfilt(b, a, x, padlen=n-1)`), and `n ≤ 1` returns `x`
    /// unchanged.
    pub fn filtfilt(&self, x: &[f64]) -> Vec<f64> {
        let padlen = DEFAULT_PADLEN.min(x.len().saturating_sub(1));
        self.filtfilt_padlen(x, padlen)
    }

    /// `scipy.signal.filtfilt(b, a, x, padlen=padlen)` (odd extension). A `padlen` of
    /// `x.len()` or more is reduced to `x.len() − 1` (scipy raises instead); `n ≤ 1` returns `x`.
    pub fn filtfilt_padlen(&self, x: &[f64], padlen: usize) -> Vec<f64> {
        let mut out = Vec::new();
        self.filtfilt_padlen_into(x, padlen, &mut out);
        out
    }

    /// [`Butterworth2::filtfilt`] into `out` (replaced), reusing its allocation: the live path
    /// refilters its window at every tick of every channel.
    pub fn filtfilt_into(&self, x: &[f64], out: &mut Vec<f64>) {
        let padlen = DEFAULT_PADLEN.min(x.len().saturating_sub(1));
        self.filtfilt_padlen_into(x, padlen, out)
    }

    /// [`Butterworth2::filtfilt_padlen`] into `ext` (replaced), the same arithmetic.
    pub fn filtfilt_padlen_into(&self, x: &[f64], padlen: usize, ext: &mut Vec<f64>) {
        ext.clear();
        let n = x.len();
        if n <= 1 {
            ext.extend_from_slice(x);
            return;
        }
        let p = padlen.min(n - 1);
        let first = x[0];
        let last = x[n - 1];
        ext.reserve(n + 2 * p);
        ext.extend(x[1..=p].iter().rev().map(|v| 2.0 * first - v));
        ext.extend_from_slice(x);
        ext.extend(x[n - 1 - p..n - 1].iter().rev().map(|v| 2.0 * last - v));

        let zi = self.lfilter_zi();
        let x0 = ext[0];
        self.lfilter_in_place(ext, [zi[0] * x0, zi[1] * x0]);
        ext.reverse();
        let y0 = ext[0];
        self.lfilter_in_place(ext, [zi[0] * y0, zi[1] * y0]);
        ext.reverse();
        ext.drain(..p);
        ext.truncate(n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn design_matches_scipy_for_5_hz_at_15_hz() {
        // scipy.signal.butter(2, 5 / 7.5), scipy 1.17.1.
        let f = Butterworth2::lowpass(5.0, 15.0).unwrap();
        let b = [0.46515307716504667, 0.9303061543300933, 0.46515307716504667];
        let a = [1.0, 0.6202041028867283, 0.24040820577345734];
        for i in 0..3 {
            assert!((f.b[i] - b[i]).abs() < 1e-12, "b[{i}]");
            assert!((f.a[i] - a[i]).abs() < 1e-12, "a[{i}]");
        }
    }

    #[test]
    fn invalid_designs_are_refused() {
        for (fc, fs) in [
            (0.0, 15.0),
            (-1.0, 15.0),
            (7.5, 15.0),
            (8.0, 15.0),
            (f64::NAN, 15.0),
            (f64::INFINITY, 15.0),
            (5.0, 0.0),
            (5.0, -15.0),
            (5.0, f64::NAN),
            (5.0, f64::INFINITY),
        ] {
            assert!(Butterworth2::lowpass(fc, fs).is_err(), "{fc} Hz at {fs} Hz");
        }
    }

    #[test]
    fn unit_dc_gain_and_constant_passes_through() {
        let f = Butterworth2::lowpass(5.0, 15.0).unwrap();
        let x = vec![3.5; 25];
        for y in f.filtfilt(&x) {
            assert!((y - 3.5).abs() < 1e-12);
        }
        for n in 2..40 {
            let x: Vec<f64> = (0..n).map(|i| 1.0 + 0.5 * i as f64).collect();
            // A straight line is nearly kept: odd extension continues it, and only the start-up
            // of each pass (state set for a constant, not a ramp) is left, < 15 % of the slope
            // (scipy: 0.14 for a unit slope at n = 2, 0.041 at n = 3, 0.00028 for n ≥ 20).
            let tol = if n >= 20 { 0.5 * 3e-4 } else { 0.5 * 0.15 };
            for (y, x) in f.filtfilt(&x).iter().zip(&x) {
                assert!((y - x).abs() < tol, "n = {n}");
            }
        }
    }

    #[test]
    fn tiny_inputs() {
        let f = Butterworth2::lowpass(5.0, 15.0).unwrap();
        assert_eq!(f.filtfilt(&[]), Vec::<f64>::new());
        assert_eq!(f.filtfilt(&[4.0]), vec![4.0]);
        assert_eq!(f.filtfilt(&[f64::NAN]).len(), 1);
        assert_eq!(f.filtfilt_padlen(&[1.0, 2.0], 100).len(), 2);
    }
}
