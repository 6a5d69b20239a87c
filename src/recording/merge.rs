//! Ordering records by `t` across sources.
//!
//! A file holds records in arrival order, which across sources is only good to a few
//! milliseconds. [`MergedRecords`] holds records in a min-heap keyed by `(t, arrival number)` and
//! emits the smallest once the largest `t` seen is more than the reorder window past it, then
//! drains at the end. Equal `t` keep arrival order, so each source's own order is kept (its `t`
//! never decreases). Memory is bounded by the records inside one window. The heap orders small
//! keys; the records (a skeleton is ~1 kB) wait in a slab and are moved once in and once out.

use super::error::RecordingError;
use sesc_types::Record;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Default reorder window, seconds.
pub const DEFAULT_REORDER_WINDOW_S: f64 = 1.0;

struct Pending {
    t: f64,
    /// `(t, seq)` as one integer in the same order (`t` by `total_cmp`): one compare a step.
    key: u128,
    /// Where the record waits in `MergedRecords::slab`.
    slot: usize,
}

impl PartialEq for Pending {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Pending {
    /// Reversed, so that `BinaryHeap` (a max-heap) pops the smallest `(t, seq)`.
    fn cmp(&self, other: &Self) -> Ordering {
        other.key.cmp(&self.key)
    }
}

/// Records of `inner` in `t` order (see the module docs). Errors pass through in position:
/// every record read before an error is emitted before it.
pub struct MergedRecords<I: Iterator<Item = Result<Record, RecordingError>>> {
    inner: I,
    window: f64,
    heap: BinaryHeap<Pending>,
    /// The records in the heap, by slot; `free` lists the empty slots.
    slab: Vec<Option<Record>>,
    free: Vec<usize>,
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
            heap: BinaryHeap::new(),
            slab: Vec::new(),
            free: Vec::new(),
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
        self.heap.len()
    }

    /// The wrapped iterator (for a reader: its header and stats).
    pub fn inner(&self) -> &I {
        &self.inner
    }

    fn pop(&mut self) -> Option<Record> {
        let p = self.heap.pop()?;
        match self.last_emitted {
            Some(last) if p.t < last => self.late += 1,
            _ => self.last_emitted = Some(p.t),
        }
        self.free.push(p.slot);
        self.slab[p.slot].take()
    }

    fn push(&mut self, record: Record) {
        let t = record.t();
        self.max_t = self.max_t.max(t);
        let slot = match self.free.pop() {
            Some(slot) => {
                self.slab[slot] = Some(record);
                slot
            }
            None => {
                self.slab.push(Some(record));
                self.slab.len() - 1
            }
        };
        self.heap.push(Pending {
            t,
            key: order_key(t, self.seq),
            slot,
        });
        self.seq += 1;
    }

    fn ripe(&self) -> bool {
        self.heap
            .peek()
            .is_some_and(|p| self.max_t - p.t > self.window)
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
            if self.ripe() {
                return self.pop().map(Ok);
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
