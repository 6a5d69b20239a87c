//! Ordering records by `t` across sources.
//!
//! A file holds records in arrival order, which across sources is only good to a few
//! milliseconds. [`MergedRecords`] holds records keyed by `(t, arrival number)` and emits the
//! smallest once the largest `t` seen is more than the reorder window past it, then drains at the
//! end. Equal `t` keep arrival order, so each source's own order is kept (its `t` never
//! decreases). Memory is bounded by the records inside one window.
//!
//! Each source's records already come in order (the reader refuses a `t` that goes back within
//! a source), so they wait in one queue per source, each sorted by key, and the smallest is the
//! least of four queue heads: no heap to sift on every record. A record that would break its
//! queue's order (any iterator may be merged, and marks need not be in order) waits in a heap
//! instead. The smallest key of all is the least of the queue heads and the heap's top, so the
//! order out is the one a single heap gives.

use super::error::RecordingError;
use sesc_types::Record;
use std::cmp::Ordering;
use std::collections::{BinaryHeap, VecDeque};

/// Default reorder window, seconds.
pub const DEFAULT_REORDER_WINDOW_S: f64 = 1.0;

/// A record waiting to be emitted.
struct Waiting {
    /// `(t, seq)` as one integer in the same order (`t` by `total_cmp`): one compare a step.
    key: u128,
    t: f64,
    record: Record,
}

impl PartialEq for Waiting {
    fn eq(&self, other: &Self) -> bool {
        self.key == other.key
    }
}
impl Eq for Waiting {}
impl PartialOrd for Waiting {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Waiting {
    /// Reversed, so that `BinaryHeap` (a max-heap) pops the smallest `(t, seq)`.
    fn cmp(&self, other: &Self) -> Ordering {
        other.key.cmp(&self.key)
    }
}

// One queue per `Source`, indexed by `Source as usize`.
const _: () = assert!(sesc_types::Source::Mark as usize == 3);

/// Where the smallest waiting record is.
#[derive(Clone, Copy)]
enum Place {
    Queue(usize),
    Heap,
}

/// Records of `inner` in `t` order (see the module docs). Errors pass through in position:
/// every record read before an error is emitted before it.
pub struct MergedRecords<I: Iterator<Item = Result<Record, RecordingError>>> {
    inner: I,
    window: f64,
    /// Per source (`Source as usize`), in key order.
    queues: [VecDeque<Waiting>; 4],
    /// The records that came out of their source's order.
    heap: BinaryHeap<Waiting>,
    seq: u64,
    max_t: f64,
    last_emitted: Option<f64>,
    late: u64,
    pending_error: Option<RecordingError>,
    inner_done: bool,
}

impl<I: Iterator<Item = Result<Record, RecordingError>>> MergedRecords<I> {
    /// Merges with the default window ([`DEFAULT_REORDER_WINDOW_S`]).
    pub fn new(inner: I) -> Self {
        Self::with_window(inner, DEFAULT_REORDER_WINDOW_S)
    }

    /// Merges with a reorder window of `window_s` seconds (negative or NaN is taken as 0).
    pub fn with_window(inner: I, window_s: f64) -> Self {
        MergedRecords {
            inner,
            window: sanitize(window_s),
            queues: Default::default(),
            heap: BinaryHeap::new(),
            seq: 0,
            max_t: f64::NEG_INFINITY,
            last_emitted: None,
            late: 0,
            pending_error: None,
            inner_done: false,
        }
    }

    /// Changes the reorder window (seconds); takes effect from the next record.
    pub fn set_window(&mut self, window_s: f64) {
        self.window = sanitize(window_s);
    }

    /// The reorder window, seconds.
    pub fn window(&self) -> f64 {
        self.window
    }

    /// Records emitted although older than one already emitted (disorder beyond the window).
    pub fn late(&self) -> u64 {
        self.late
    }

    /// Records held, waiting for the window to pass.
    pub fn buffered(&self) -> usize {
        self.heap.len() + self.queues.iter().map(VecDeque::len).sum::<usize>()
    }

    /// The wrapped iterator (for a reader: its header and stats).
    pub fn inner(&self) -> &I {
        &self.inner
    }

    /// The smallest waiting record's place and `t`.
    #[inline]
    fn first(&self) -> Option<(Place, f64)> {
        let mut best = self.heap.peek().map(|w| (Place::Heap, w.key, w.t));
        for (i, queue) in self.queues.iter().enumerate() {
            if let Some(w) = queue.front() {
                if best.is_none_or(|(_, key, _)| w.key < key) {
                    best = Some((Place::Queue(i), w.key, w.t));
                }
            }
        }
        best.map(|(place, _, t)| (place, t))
    }

    fn take(&mut self, place: Place) -> Option<Record> {
        let w = match place {
            Place::Queue(i) => self.queues[i].pop_front(),
            Place::Heap => self.heap.pop(),
        }?;
        match self.last_emitted {
            Some(last) if w.t < last => self.late += 1,
            _ => self.last_emitted = Some(w.t),
        }
        Some(w.record)
    }

    fn pop(&mut self) -> Option<Record> {
        let (place, _) = self.first()?;
        self.take(place)
    }

    fn push(&mut self, record: Record) {
        let t = record.t();
        self.max_t = self.max_t.max(t);
        let key = order_key(t, self.seq);
        self.seq += 1;
        let queue = &mut self.queues[record.source() as usize];
        let w = Waiting { key, t, record };
        if queue.back().is_none_or(|last| last.key < key) {
            queue.push_back(w);
        } else {
            self.heap.push(w);
        }
    }
}

/// `(t, seq)` as a u128 ordered as `t.total_cmp`, then `seq`: the bits of `t` with the
/// transformation `total_cmp` applies (negative values' magnitude bits flipped), the sign bit
/// flipped so that unsigned order is signed order.
fn order_key(t: f64, seq: u64) -> u128 {
    let mut bits = t.to_bits() as i64;
    bits ^= (((bits >> 63) as u64) >> 1) as i64;
    let ordered = (bits as u64) ^ (1 << 63);
    (u128::from(ordered) << 64) | u128::from(seq)
}

fn sanitize(w: f64) -> f64 {
    if w > 0.0 {
        w
    } else {
        0.0
    }
}

impl<I: Iterator<Item = Result<Record, RecordingError>>> Iterator for MergedRecords<I> {
    type Item = Result<Record, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if self.pending_error.is_some() || self.inner_done {
                if let Some(r) = self.pop() {
                    return Some(Ok(r));
                }
                if let Some(e) = self.pending_error.take() {
                    return Some(Err(e));
                }
                if self.inner_done {
                    return None;
                }
            }
            if let Some((place, t)) = self.first() {
                if self.max_t - t > self.window {
                    return self.take(place).map(Ok);
                }
            }
            match self.inner.next() {
                Some(Ok(record)) => self.push(record),
                Some(Err(e)) => self.pending_error = Some(e),
                None => self.inner_done = true,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sesc_types::{AccelSample, BoardSample, Mark, SkeletonFrame};

    /// The order one heap of every waiting record gives (the merge before its per-source
    /// queues): the indices of `input` as emitted.
    fn one_heap_order(input: &[Record], window: f64) -> Vec<usize> {
        let mut waiting: Vec<(u128, f64, usize)> = Vec::new();
        let mut out = Vec::new();
        let mut max_t = f64::NEG_INFINITY;
        let mut records = input.iter().enumerate();
        loop {
            let first = (0..waiting.len()).min_by_key(|&i| waiting[i].0);
            if let Some(i) = first.filter(|&i| max_t - waiting[i].1 > window) {
                out.push(waiting.remove(i).2);
                continue;
            }
            let Some((n, r)) = records.next() else { break };
            max_t = max_t.max(r.t());
            waiting.push((order_key(r.t(), n as u64), r.t(), n));
        }
        waiting.sort_by_key(|w| w.0);
        out.extend(waiting.iter().map(|w| w.2));
        out
    }

    /// The per-source queues (with the heap for records out of their source's order) emit
    /// exactly the one-heap order and count the same late records: random sources and times,
    /// each source mostly in order but sometimes going back, equal times, several windows.
    #[test]
    fn queues_emit_the_one_heap_order() {
        let mut state = 0x3e67_u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut total_late = 0;
        for case in 0..300 {
            let mut last_t = [0.0f64; 4];
            let input: Vec<Record> = (0..200)
                .map(|n| {
                    let source = (next() % 4) as usize;
                    let step = match next() % 10 {
                        0 => -((next() % 1000) as f64) / 500.0, // back in its own source
                        1 => 0.0,                               // equal t
                        _ => (next() % 1000) as f64 / 10_000.0,
                    };
                    let t = last_t[source] + step;
                    last_t[source] = t;
                    let tag = n as f64;
                    match source {
                        0 => Record::Board(BoardSample::new(t, [tag, 0.0, 0.0, 0.0])),
                        1 => {
                            let mut s = SkeletonFrame::empty(t);
                            s.device_t = Some(tag);
                            Record::Skeleton(Box::new(s))
                        }
                        2 => Record::Accel(AccelSample {
                            t,
                            mps2: [tag, 0.0, 0.0],
                            device_t: None,
                        }),
                        _ => Record::Mark(Mark {
                            t,
                            label: format!("{n}"),
                        }),
                    }
                })
                .collect();
            let tag = |r: &Record| match r {
                Record::Board(b) => b.kg[0] as usize,
                Record::Skeleton(s) => s.device_t.unwrap() as usize,
                Record::Accel(a) => a.mps2[0] as usize,
                Record::Mark(m) => m.label.parse().unwrap(),
            };
            let window = [0.0, 0.05, 0.5, 1.0, 100.0][case % 5];
            let mut merged = MergedRecords::with_window(input.clone().into_iter().map(Ok), window);
            let got: Vec<usize> = merged.by_ref().map(|r| tag(&r.unwrap())).collect();
            let want = one_heap_order(&input, window);
            assert_eq!(got, want, "case {case}, window {window}");
            let late = (1..want.len())
                .filter(|&i| {
                    let t = input[want[i]].t();
                    want[..i].iter().any(|&j| input[j].t() > t)
                })
                .count() as u64;
            assert_eq!(merged.late(), late, "case {case}");
            total_late += late;
        }
        assert!(total_late > 0, "no case left disorder beyond its window");
    }

    /// The heap's one-integer key orders as `t.total_cmp` then `seq`, the order it replaces,
    /// across signs, zeros, infinities, subnormals and NaN.
    #[test]
    fn the_order_key_orders_as_total_cmp_then_seq() {
        let ts = [
            f64::NEG_INFINITY,
            -1e300,
            -2.5,
            -f64::MIN_POSITIVE,
            -1e-310,
            -0.0,
            0.0,
            1e-310,
            f64::MIN_POSITIVE,
            0.1,
            1.0,
            604.0,
            1e300,
            f64::INFINITY,
            f64::NAN,
            -f64::NAN,
        ];
        for &a in &ts {
            for &b in &ts {
                for (sa, sb) in [(0, 0), (0, 1), (7, 3), (u64::MAX, 0)] {
                    let want = a.total_cmp(&b).then(sa.cmp(&sb));
                    assert_eq!(
                        order_key(a, sa).cmp(&order_key(b, sb)),
                        want,
                        "{a:?}#{sa} against {b:?}#{sb}"
                    );
                }
            }
        }
    }
}
