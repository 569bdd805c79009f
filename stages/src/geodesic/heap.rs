//! Priority queues for the marches: a radix heap (fast marching and Dijkstra both pop
//! non-decreasing keys) over the bit patterns of non-negative `f64` distances.
//!
//! Why a radix heap: a march pushes only keys at least as large as the key just popped (every
//! update adds a non-negative increment to an accepted distance, and fast marching clamps its
//! two-point value to that), so the queue is *monotone*. A radix heap exploits that: a push is
//! an append to one of 65 buckets chosen by the highest bit where the key differs from the last
//! popped key, and a pop redistributes one bucket downwards only when the lowest one is empty
//! (each entry moves down a few times at most, instead of a binary heap's log n sift on every
//! push and pop). It is exact (no bucket width, unlike the "untidy" queues of Yatziv et al.)
//! and allocation-free once its buckets have grown.
//!
//! Non-negative IEEE-754 doubles order like their bit patterns as unsigned integers, so the
//! keys are `f64::to_bits`. Stale entries (a vertex pushed again with a smaller key) are
//! skipped by the caller (lazy deletion). Equal keys pop in last-in first-out order: a pure
//! function of the push sequence, so results do not depend on threads.

/// Monotone min-queue of `(distance, vertex)`; pushed keys must be ≥ the last popped key.
#[derive(Debug, Clone)]
pub(crate) struct RadixHeap {
    last: u64,
    len: usize,
    buckets: Vec<Vec<(u64, u32)>>,
}

impl Default for RadixHeap {
    fn default() -> Self {
        Self {
            last: 0,
            len: 0,
            buckets: vec![Vec::new(); 65],
        }
    }
}

#[inline(always)]
fn bucket(key: u64, last: u64) -> usize {
    (64 - (key ^ last).leading_zeros()) as usize
}

impl RadixHeap {
    /// Empties the queue, keeping the buckets' buffers for the next source.
    pub(crate) fn clear(&mut self) {
        for b in &mut self.buckets {
            b.clear();
        }
        self.last = 0;
        self.len = 0;
    }

    /// Pushes `key ≥ 0`, which must not be below the last popped key (checked in debug builds;
    /// in release a smaller key is treated as equal to the last popped one).
    #[inline]
    pub(crate) fn push(&mut self, key: f64, vertex: u32) {
        let k = key.to_bits();
        debug_assert!(key >= 0.0 && k >= self.last, "non-monotone push {key}");
        let k = k.max(self.last);
        self.buckets[bucket(k, self.last)].push((k, vertex));
        self.len += 1;
    }

    #[inline]
    pub(crate) fn pop(&mut self) -> Option<(f64, u32)> {
        if self.buckets[0].is_empty() {
            if self.len == 0 {
                return None;
            }
            let i = (1..65).find(|&i| !self.buckets[i].is_empty())?;
            let mut moving = std::mem::take(&mut self.buckets[i]);
            let min = moving.iter().map(|e| e.0).min()?;
            self.last = min;
            for &(k, v) in &moving {
                self.buckets[bucket(k, min)].push((k, v));
            }
            moving.clear();
            self.buckets[i] = moving;
        }
        let (k, v) = self.buckets[0].pop()?;
        self.len -= 1;
        Some((f64::from_bits(k), v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pops_a_monotone_sequence_in_sorted_order() {
        // Interleaved pushes and pops, every push ≥ the last pop, checked against a sort.
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            state >> 40
        };
        let mut heap = RadixHeap::default();
        let mut reference: Vec<(f64, u32)> = Vec::new();
        let mut last = 0.0;
        for i in 0..3000u32 {
            let key = last + (next() % 50) as f64 * 0.125;
            heap.push(key, i);
            reference.push((key, i));
            if next() % 3 == 0 {
                reference.sort_by(|a, b| b.0.total_cmp(&a.0));
                let expected = reference.pop().unwrap();
                let got = heap.pop().unwrap();
                assert_eq!(got.0, expected.0);
                last = got.0;
            }
        }
        reference.sort_by(|a, b| a.0.total_cmp(&b.0));
        let rest: Vec<f64> = std::iter::from_fn(|| heap.pop()).map(|e| e.0).collect();
        assert_eq!(rest, reference.iter().map(|e| e.0).collect::<Vec<_>>());
        heap.push(1.0, 3);
        heap.clear();
        assert_eq!(heap.pop(), None);
        heap.push(0.5, 1);
        assert_eq!(heap.pop(), Some((0.5, 1)));
    }
}
