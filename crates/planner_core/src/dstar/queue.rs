//! D* Lite's priority queue: a 4-ary min-heap of cells by key that knows each cell's position,
//! so a key can be lowered or raised, and any cell removed, in place.
//!
//! Keys are `(k1, k2)` pairs of non-negative f64, ordered lexicographically and exactly, stored
//! packed into one u128 (see [`pack`]) so that a comparison is one integer comparison, apart
//! from the cells (struct of arrays: finding the smallest of 4 children reads one cache line).
//! Taking the top moves the hole to a leaf along the smaller children and puts the last entry
//! there (one comparison a level fewer than sifting the last entry down from the root).

pub(super) type Key = (f64, f64);

/// `a < b`, lexicographically.
#[inline(always)]
pub(super) fn less(a: Key, b: Key) -> bool {
    pack(a) < pack(b)
}

/// A key as one integer with the same order: the bits of a non-negative f64 (+0 to +inf) order
/// as the numbers do, and `k1` takes the high half. Keys are sums and minima of non-negative
/// costs, so they are never negative, -0 or NaN.
#[inline(always)]
fn pack(k: Key) -> u128 {
    debug_assert!(k.0 >= 0.0 && k.1 >= 0.0 && k.0.is_sign_positive() && k.1.is_sign_positive());
    ((k.0.to_bits() as u128) << 64) | k.1.to_bits() as u128
}

#[inline(always)]
fn unpack(k: u128) -> Key {
    (f64::from_bits((k >> 64) as u64), f64::from_bits(k as u64))
}

#[derive(Clone, Copy, Debug)]
pub(super) struct Entry {
    pub key: Key,
    pub cell: u32,
}

const ARITY: usize = 4;
const NOT_QUEUED: u32 = u32::MAX;

#[derive(Clone, Debug)]
pub(super) struct Queue {
    /// Heap order: packed keys, and the cell of each.
    keys: Vec<u128>,
    cells: Vec<u32>,
    /// Per cell: its index in the heap, or `NOT_QUEUED`.
    pos: Vec<u32>,
    pub pushes: u64,
    /// Removals, of the top or of any other entry.
    pub pops: u64,
    pub updates: u64,
}

impl Queue {
    /// An empty queue for cells `0..cells`.
    pub fn new(cells: usize) -> Self {
        Queue {
            keys: Vec::new(),
            cells: Vec::new(),
            pos: vec![NOT_QUEUED; cells],
            pushes: 0,
            pops: 0,
            updates: 0,
        }
    }

    #[inline(always)]
    pub fn top(&self) -> Option<Entry> {
        Some(Entry {
            key: unpack(*self.keys.first()?),
            cell: self.cells[0],
        })
    }

    #[inline(always)]
    pub fn queued(&self, cell: usize) -> bool {
        self.pos[cell] != NOT_QUEUED
    }

    #[cfg(test)]
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    /// Empties the queue (in time proportional to its length).
    pub fn clear(&mut self) {
        for &c in &self.cells {
            self.pos[c as usize] = NOT_QUEUED;
        }
        self.keys.clear();
        self.cells.clear();
    }

    /// Inserts a cell that is not queued.
    #[inline]
    pub fn push(&mut self, cell: usize, key: Key) {
        self.pushes += 1;
        let i = self.keys.len();
        self.keys.push(0);
        self.cells.push(0);
        self.sift_up(i, pack(key), cell as u32);
    }

    /// Sets the key of a queued cell.
    #[inline]
    pub fn update(&mut self, cell: usize, key: Key) {
        self.updates += 1;
        let i = self.pos[cell] as usize;
        self.reposition(i, pack(key), cell as u32);
    }

    /// Removes queued cell `old` and inserts cell `cell`, not queued, with `key`: one sift from
    /// where `old` was. Counts as a removal and an insertion.
    #[inline]
    pub fn replace(&mut self, old: usize, cell: usize, key: Key) {
        self.pops += 1;
        self.pushes += 1;
        let i = self.pos[old] as usize;
        self.pos[old] = NOT_QUEUED;
        self.reposition(i, pack(key), cell as u32);
    }

    /// Removes the top entry (the queue must not be empty).
    #[inline]
    pub fn pop(&mut self) {
        self.pops += 1;
        self.pos[self.cells[0] as usize] = NOT_QUEUED;
        let (Some(k), Some(c)) = (self.keys.pop(), self.cells.pop()) else {
            return;
        };
        let n = self.keys.len();
        if n == 0 {
            return;
        }
        let mut i = 0;
        loop {
            let first = ARITY * i + 1;
            if first >= n {
                break;
            }
            let m = self.min_child(first, n);
            self.place(i, self.keys[m], self.cells[m]);
            i = m;
        }
        self.sift_up(i, k, c);
    }

    /// Removes a queued cell.
    #[inline]
    pub fn remove(&mut self, cell: usize) {
        let i = self.pos[cell] as usize;
        if i == 0 {
            return self.pop();
        }
        self.pops += 1;
        self.pos[cell] = NOT_QUEUED;
        let (Some(k), Some(c)) = (self.keys.pop(), self.cells.pop()) else {
            return;
        };
        if i < self.keys.len() {
            // The last entry is no smaller than the parent of i when it is no smaller than the
            // entry it replaces, and no larger than i's children when it is smaller: one sift.
            self.reposition(i, k, c);
        }
    }

    #[inline(always)]
    fn place(&mut self, i: usize, k: u128, c: u32) {
        self.keys[i] = k;
        self.cells[i] = c;
        self.pos[c as usize] = i as u32;
    }

    /// The index of the smallest of the children `first..first + ARITY` (those below `n`).
    #[inline(always)]
    fn min_child(&self, first: usize, n: usize) -> usize {
        let k = &self.keys;
        if first + ARITY <= n {
            // values selected alongside indices, so the last comparison waits on no reload
            let k = &k[first..first + ARITY];
            let (a, ka) = if k[1] < k[0] { (1, k[1]) } else { (0, k[0]) };
            let (b, kb) = if k[3] < k[2] { (3, k[3]) } else { (2, k[2]) };
            first + if kb < ka { b } else { a }
        } else {
            let mut m = first;
            for c in first + 1..n {
                if k[c] < k[m] {
                    m = c;
                }
            }
            m
        }
    }

    /// Puts cell `c` with packed key `k` at slot `i` (whose old entry is gone), sifting up or
    /// down to wherever the heap order wants it.
    #[inline(always)]
    fn reposition(&mut self, i: usize, k: u128, c: u32) {
        if k < self.keys[i] {
            self.sift_up(i, k, c);
        } else {
            self.sift_down(i, k, c);
        }
    }

    /// Moves entry (k, c) up from the hole at `i` to its place.
    #[inline(always)]
    fn sift_up(&mut self, mut i: usize, k: u128, c: u32) {
        while i > 0 {
            let parent = (i - 1) / ARITY;
            if k >= self.keys[parent] {
                break;
            }
            self.place(i, self.keys[parent], self.cells[parent]);
            i = parent;
        }
        self.place(i, k, c);
    }

    /// Moves entry (k, c) down from the hole at `i` to its place.
    #[inline(always)]
    fn sift_down(&mut self, mut i: usize, k: u128, c: u32) {
        let n = self.keys.len();
        loop {
            let first = ARITY * i + 1;
            if first >= n {
                break;
            }
            let m = self.min_child(first, n);
            if self.keys[m] >= k {
                break;
            }
            self.place(i, self.keys[m], self.cells[m]);
            i = m;
        }
        self.place(i, k, c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::collections::BTreeMap;

    #[derive(Clone, Debug)]
    enum Op {
        /// Push, or update when queued, cell with key.
        Set(usize, (u8, u8)),
        Remove(usize),
        Pop,
    }

    proptest! {
        /// The queue against a map of cell -> key: the same top (smallest key, any cell of it)
        /// after every operation, and positions that stay right.
        #[test]
        fn behaves_as_a_sorted_map(ops in prop::collection::vec(prop_oneof![
            4 => (0usize..40, (0u8..12, 0u8..4)).prop_map(|(c, k)| Op::Set(c, k)),
            1 => (0usize..40).prop_map(Op::Remove),
            2 => Just(Op::Pop),
        ], 0..300)) {
            let mut q = Queue::new(40);
            let mut want: BTreeMap<usize, Key> = BTreeMap::new();
            for op in ops {
                match op {
                    Op::Set(c, (a, b)) => {
                        let key = (a as f64 * 0.5, b as f64);
                        if q.queued(c) { q.update(c, key) } else { q.push(c, key) }
                        want.insert(c, key);
                    }
                    Op::Remove(c) => {
                        if q.queued(c) {
                            q.remove(c);
                            want.remove(&c);
                        }
                    }
                    Op::Pop => {
                        if let Some(top) = q.top() {
                            q.pop();
                            prop_assert_eq!(want.remove(&(top.cell as usize)), Some(top.key));
                        }
                    }
                }
                prop_assert_eq!(q.len(), want.len());
                for c in 0..40 {
                    prop_assert_eq!(q.queued(c), want.contains_key(&c));
                    if q.queued(c) {
                        prop_assert_eq!(q.cells[q.pos[c] as usize] as usize, c);
                    }
                }
                let min = want.values().copied().reduce(|a, b| if less(b, a) { b } else { a });
                prop_assert_eq!(q.top().map(|e| e.key), min);
                for i in 1..q.len() {
                    prop_assert!(q.keys[i] >= q.keys[(i - 1) / ARITY]);
                }
            }
        }
    }
}
