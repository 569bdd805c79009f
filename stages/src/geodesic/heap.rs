//! A binary min-heap of `(distance, vertex)` with lazy deletion.
//!
//! Why not `std::collections::BinaryHeap`: it needs an `Ord` wrapper around `f64` and a
//! `Reverse`, and offers no way to keep its buffer while clearing it between sources in a way
//! that reads as clearly as this. Why lazy deletion rather than decrease-key: a vertex's
//! tentative distance improves only a few times on a triangle mesh, so the stale entries are
//! few, and skipping them when popped is cheaper than maintaining a position index.
//!
//! Ties are broken by vertex index so that the pop order, hence every result, is a function of
//! the pushed set alone.

/// Min-heap of `(key, vertex)`; keys are non-negative finite distances.
#[derive(Debug, Default, Clone)]
pub(crate) struct MinHeap {
    items: Vec<(f64, u32)>,
}

#[inline(always)]
fn less(a: (f64, u32), b: (f64, u32)) -> bool {
    a.0 < b.0 || (a.0 == b.0 && a.1 < b.1)
}

impl MinHeap {
    pub(crate) fn with_capacity(capacity: usize) -> Self {
        Self {
            items: Vec::with_capacity(capacity),
        }
    }

    /// Empties the heap, keeping its buffer for the next source.
    pub(crate) fn clear(&mut self) {
        self.items.clear();
    }

    #[inline]
    pub(crate) fn push(&mut self, key: f64, vertex: u32) {
        let items = &mut self.items;
        let mut i = items.len();
        items.push((key, vertex));
        let item = (key, vertex);
        while i > 0 {
            let parent = (i - 1) / 2;
            if less(item, items[parent]) {
                items[i] = items[parent];
                i = parent;
            } else {
                break;
            }
        }
        items[i] = item;
    }

    #[inline]
    pub(crate) fn pop(&mut self) -> Option<(f64, u32)> {
        let items = &mut self.items;
        let top = *items.first()?;
        let last = items.pop()?;
        let len = items.len();
        if len == 0 {
            return Some(top);
        }
        let mut i = 0;
        loop {
            let left = 2 * i + 1;
            if left >= len {
                break;
            }
            let right = left + 1;
            let child = if right < len && less(items[right], items[left]) {
                right
            } else {
                left
            };
            if less(items[child], last) {
                items[i] = items[child];
                i = child;
            } else {
                break;
            }
        }
        items[i] = last;
        Some(top)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pops_in_sorted_order_with_index_ties() {
        // A fixed pseudo-random sequence (LCG) checked against a sort.
        let mut state = 12345u64;
        let mut heap = MinHeap::with_capacity(4);
        let mut expected = Vec::new();
        for i in 0..1000u32 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let key = ((state >> 40) % 50) as f64 * 0.25;
            heap.push(key, i);
            expected.push((key, i));
        }
        expected.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let popped: Vec<_> = std::iter::from_fn(|| heap.pop()).collect();
        assert_eq!(popped, expected);
        heap.push(1.0, 3);
        heap.clear();
        assert_eq!(heap.pop(), None);
    }
}
