//! Properties of the grid resampler on random, monotonic sample streams.

use proptest::prelude::*;
use sesc::signal::{tick_time, GridResampler};

const RATE: f64 = 15.0;
const MAX_GAP: f64 = 0.25;

/// Sample times: a start and positive increments (some repeated = 0, some longer than max_gap).
fn stream() -> impl Strategy<Value = (f64, Vec<(f64, f64, f64)>)> {
    (
        -100.0f64..100.0,
        prop::collection::vec(
            (
                prop_oneof![
                    4 => 0.001f64..0.1,
                    1 => Just(0.0),
                    1 => 0.2f64..1.5,
                ],
                -500.0f64..500.0,
                -500.0f64..500.0,
            ),
            1..300,
        ),
    )
}

proptest! {
    #[test]
    fn ticks_are_in_order_within_range_and_between_neighbours((start, steps) in stream()) {
        let mut r = GridResampler::<2>::new(RATE, MAX_GAP).unwrap();
        let mut out = Vec::new();
        let mut t = start;
        let mut samples: Vec<(f64, [f64; 2])> = Vec::new();
        for (dt, a, b) in steps {
            t += dt;
            let before = out.len();
            r.push(t, [a, b], &mut out);
            if samples.last().is_none_or(|(tp, _)| t > *tp) {
                samples.push((t, [a, b]));
            } else {
                prop_assert_eq!(out.len(), before, "a duplicate emits nothing");
            }
            for (k, _) in &out[before..] {
                prop_assert!(tick_time(*k, RATE) <= t);
            }
        }
        let (t_first, t_last) = (samples[0].0, samples.last().unwrap().0);
        for w in out.windows(2) {
            prop_assert_eq!(w[1].0, w[0].0 + 1, "consecutive ticks, each once");
        }
        for (k, v) in &out {
            let tk = tick_time(*k, RATE);
            prop_assert!(tk >= t_first && tk <= t_last, "tick {} at {} outside [{}, {}]", k, tk, t_first, t_last);
            // The samples around the tick decide its validity and bound its value.
            let i = samples.partition_point(|(ts, _)| *ts < tk);
            let (t1, v1) = samples[i];
            if t1 == tk {
                prop_assert_eq!(*v, Some(v1));
                continue;
            }
            let (t0, v0) = samples[i - 1];
            match v {
                None => prop_assert!(t1 - t0 > MAX_GAP),
                Some(v) => {
                    prop_assert!(t1 - t0 <= MAX_GAP);
                    for c in 0..2 {
                        let (lo, hi) = (v0[c].min(v1[c]), v0[c].max(v1[c]));
                        prop_assert!(v[c] >= lo - 1e-9 && v[c] <= hi + 1e-9);
                    }
                }
            }
        }
        // Every tick in (t_first, t_last] was emitted.
        if let (Some(first), Some(last)) = (out.first(), out.last()) {
            prop_assert!(tick_time(first.0 - 1, RATE) <= t_first);
            prop_assert!(tick_time(last.0 + 1, RATE) > t_last);
        }
    }

    #[test]
    fn expire_never_breaks_order_or_invents_values(
        (start, steps) in stream(),
        expire_at in prop::collection::vec(0.0f64..2.0, 300),
    ) {
        let mut r = GridResampler::<1>::new(RATE, MAX_GAP).unwrap();
        let mut out = Vec::new();
        let mut t = start;
        for ((dt, a, _), lateness) in steps.into_iter().zip(expire_at) {
            // The live clock runs ahead of the last sample by `lateness`.
            let now = t + lateness;
            let before = out.len();
            r.expire(now, &mut out);
            for (k, v) in &out[before..] {
                prop_assert!(v.is_none());
                prop_assert!(tick_time(*k, RATE) < now);
            }
            t = now.max(t + dt);
            r.push(t, [a], &mut out);
        }
        for w in out.windows(2) {
            prop_assert_eq!(w[1].0, w[0].0 + 1);
        }
    }
}
