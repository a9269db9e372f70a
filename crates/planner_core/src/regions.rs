//! Region merging, the classical segmenter's second step (`split_and_merge` in
//! `offroad.perception.classical`): pieces of an image, each with its pixel count and the sums
//! and sums of squares of its feature values, merged with their neighbours most similar first.
//! A loop over a priority queue, one pair at a time, that numpy cannot vectorise; in Python it
//! took about 15 ms a frame, here well under one.
//!
//! Similarity is the Fisher distance of two pieces' means, summed over the features:
//! `(m_i - m_j)^2 / (v_i + v_j)`, each variance at least `var_floor`. Phase one merges every
//! "bad" piece (fewer than `min_area` pixels, or not `seeded`) into its nearest neighbour,
//! nearest pairs first; phase two merges pairs closer than `split`, and then the nearest pairs
//! while more than `max_segments` pieces are left. The queue holds (distance, i, j, version of
//! i, version of j) and pops the least in that order, an entry being stale once either piece
//! changed: the Python loop's rule exactly, so both give the same merges.

use std::cmp::{Ordering, Reverse};
use std::collections::BinaryHeap;

use crate::error::{Error, Result};

/// The pieces to merge: `counts[i]` pixels, feature sums `sums[i * dims + k]` and sums of
/// squares `squares[i * dims + k]`, whether a prompt lies on each (`seeded`), and the
/// neighbouring pairs (each pair once, either order).
pub struct Pieces<'a> {
    pub counts: &'a [f64],
    pub sums: &'a [f64],
    pub squares: &'a [f64],
    pub dims: usize,
    pub seeded: &'a [bool],
    pub pairs: &'a [(u32, u32)],
}

/// How pieces merge (see the module's text).
#[derive(Clone, Copy, Debug)]
pub struct MergeRule {
    pub min_area: f64,
    pub split: f64,
    pub max_segments: usize,
    pub var_floor: f64,
}

#[derive(Clone, Copy, PartialEq)]
struct Entry {
    distance: f64,
    i: u32,
    j: u32,
    vi: u32,
    vj: u32,
}

impl Eq for Entry {}

impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        self.distance
            .total_cmp(&other.distance)
            .then(self.i.cmp(&other.i))
            .then(self.j.cmp(&other.j))
            .then(self.vi.cmp(&other.vi))
            .then(self.vj.cmp(&other.vj))
    }
}

impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Each piece's root after merging: pieces with the same root form one segment.
pub fn merge_regions(pieces: &Pieces<'_>, rule: MergeRule) -> Result<Vec<u32>> {
    let n = pieces.counts.len();
    let d = pieces.dims;
    if n >= u32::MAX as usize {
        return Err(Error::invalid("counts", "fewer than 2^32 - 1 pieces", n));
    }
    if d == 0 || pieces.sums.len() != n * d || pieces.squares.len() != n * d {
        return Err(Error::invalid(
            "sums",
            format!("{n} pieces of {d} >= 1 features, as counts has and squares too"),
            format!("{} and {} values", pieces.sums.len(), pieces.squares.len()),
        ));
    }
    if pieces.seeded.len() != n {
        return Err(Error::invalid(
            "seeded",
            format!("{n} flags"),
            pieces.seeded.len(),
        ));
    }
    if let Some(k) = pieces
        .counts
        .iter()
        .position(|c| !(c.is_finite() && *c > 0.0))
    {
        return Err(Error::invalid(
            "counts",
            "finite counts > 0",
            pieces.counts[k],
        ));
    }
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !finite(pieces.sums) || !finite(pieces.squares) {
        return Err(Error::invalid("sums", "finite values", "a NaN or infinity"));
    }
    if let Some(&(a, b)) = pieces
        .pairs
        .iter()
        .find(|(a, b)| *a as usize >= n || *b as usize >= n)
    {
        return Err(Error::invalid(
            "pairs",
            format!("pieces 0..{n}"),
            format!("({a}, {b})"),
        ));
    }
    for (arg, v) in [("min_area", rule.min_area), ("split", rule.split)] {
        if v.is_nan() {
            return Err(Error::invalid(arg, "a number", v));
        }
    }
    if !(rule.var_floor.is_finite() && rule.var_floor > 0.0) {
        return Err(Error::invalid(
            "var_floor",
            "a finite number > 0",
            rule.var_floor,
        ));
    }

    let mut state = State {
        d,
        rule,
        cn: pieces.counts.to_vec(),
        sm: pieces.sums.to_vec(),
        sq: pieces.squares.to_vec(),
        seeded: pieces.seeded.to_vec(),
        nbr: vec![Vec::new(); n],
        version: vec![0; n],
        parent: (0..n as u32).collect(),
        heap: BinaryHeap::new(),
        alive: n,
    };
    for &(a, b) in pieces.pairs {
        if a != b {
            add(&mut state.nbr[a as usize], b);
            add(&mut state.nbr[b as usize], a);
        }
    }
    for i in 0..n {
        for k in 0..state.nbr[i].len() {
            let j = state.nbr[i][k];
            if (i as u32) < j {
                let distance = state.distance(i, j as usize);
                state.heap.push(Reverse(Entry {
                    distance,
                    i: i as u32,
                    j,
                    vi: 0,
                    vj: 0,
                }));
            }
        }
    }
    let mut n_bad = (0..n).filter(|&i| state.bad(i)).count() as i64;

    // Phase one: the pieces that cannot stay, each into its nearest neighbour.
    let mut deferred = Vec::new();
    while n_bad > 0 {
        let Some(Reverse(e)) = state.heap.pop() else {
            break;
        };
        if state.stale(&e) {
            continue;
        }
        let (i, j) = (e.i as usize, e.j as usize);
        let (bi, bj) = (state.bad(i), state.bad(j));
        if !(bi || bj) {
            deferred.push(e);
            continue;
        }
        let r = state.merge(i, j);
        n_bad += i64::from(state.bad(r)) - i64::from(bi) - i64::from(bj);
    }
    for e in deferred {
        state.heap.push(Reverse(e));
    }
    // Phase two: the similar pairs, and enough others to leave at most `max_segments`.
    while let Some(Reverse(top)) = state.heap.peek() {
        if !(top.distance < rule.split || state.alive > rule.max_segments) {
            break;
        }
        let Some(Reverse(e)) = state.heap.pop() else {
            break;
        };
        if state.stale(&e) {
            continue;
        }
        state.merge(e.i as usize, e.j as usize);
    }
    // Every piece's root.
    let mut root = state.parent;
    loop {
        let up: Vec<u32> = root.iter().map(|&r| root[r as usize]).collect();
        if up == root {
            return Ok(root);
        }
        root = up;
    }
}

fn add(list: &mut Vec<u32>, k: u32) {
    if !list.contains(&k) {
        list.push(k);
    }
}

/// The merging's state: each piece's count, sums, squares, seed flag, neighbours, version and
/// parent, the queue, and how many pieces are left.
struct State {
    d: usize,
    rule: MergeRule,
    cn: Vec<f64>,
    sm: Vec<f64>,
    sq: Vec<f64>,
    seeded: Vec<bool>,
    nbr: Vec<Vec<u32>>,
    version: Vec<u32>,
    parent: Vec<u32>,
    heap: BinaryHeap<Reverse<Entry>>,
    alive: usize,
}

impl State {
    /// The Fisher distance of pieces `i` and `j` (the Python loop's arithmetic, in its order).
    fn distance(&self, i: usize, j: usize) -> f64 {
        let (d, ni, nj) = (self.d, self.cn[i], self.cn[j]);
        let mut total = 0.0;
        for k in 0..d {
            let (mi, mj) = (self.sm[i * d + k] / ni, self.sm[j * d + k] / nj);
            let vi = max(self.sq[i * d + k] / ni - mi * mi, self.rule.var_floor);
            let vj = max(self.sq[j * d + k] / nj - mj * mj, self.rule.var_floor);
            total += (mi - mj) * (mi - mj) / (vi + vj);
        }
        total
    }

    fn bad(&self, i: usize) -> bool {
        self.cn[i] < self.rule.min_area || !self.seeded[i]
    }

    fn stale(&self, e: &Entry) -> bool {
        let (i, j) = (e.i as usize, e.j as usize);
        self.version[i] != e.vi
            || self.version[j] != e.vj
            || self.parent[i] != e.i
            || self.parent[j] != e.j
    }

    /// Merges pieces `i` and `j` into the larger one (the first on a tie), which it returns.
    fn merge(&mut self, i: usize, j: usize) -> usize {
        let (i, j) = if self.cn[j] > self.cn[i] {
            (j, i)
        } else {
            (i, j)
        };
        let d = self.d;
        self.cn[i] += self.cn[j];
        for k in 0..d {
            self.sm[i * d + k] += self.sm[j * d + k];
            self.sq[i * d + k] += self.sq[j * d + k];
        }
        self.seeded[i] = self.seeded[i] || self.seeded[j];
        self.parent[j] = i as u32;
        self.alive -= 1;
        for k in std::mem::take(&mut self.nbr[j]) {
            let k = k as usize;
            if k != i {
                self.nbr[k].retain(|&x| x as usize != j);
                add(&mut self.nbr[k], i as u32);
                add(&mut self.nbr[i], k as u32);
            }
        }
        self.nbr[i].retain(|&x| x as usize != j);
        self.version[i] += 1;
        for idx in 0..self.nbr[i].len() {
            let k = self.nbr[i][idx];
            let distance = self.distance(i, k as usize);
            self.heap.push(Reverse(Entry {
                distance,
                i: i as u32,
                j: k,
                vi: self.version[i],
                vj: self.version[k as usize],
            }));
        }
        i
    }
}

/// Python's `max(a, b)`: `a` unless `b` is greater.
fn max(a: f64, b: f64) -> f64 {
    if b > a {
        b
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counts, sums, squares and pairs, borrowed.
    type Borrowed<'a> = (&'a [f64], &'a [f64], &'a [f64], &'a [(u32, u32)]);

    fn merged(
        (counts, sums, squares, pairs): Borrowed<'_>,
        seeded: &[bool],
        rule: MergeRule,
    ) -> Result<Vec<u32>> {
        let pieces = Pieces {
            counts,
            sums,
            squares,
            dims: 1,
            seeded,
            pairs,
        };
        merge_regions(&pieces, rule)
    }

    fn rule(min_area: f64, split: f64, max_segments: usize) -> MergeRule {
        MergeRule {
            min_area,
            split,
            max_segments,
            var_floor: 4.0,
        }
    }

    /// Counts, sums, squares and neighbouring pairs.
    type Row = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<(u32, u32)>);

    /// Four pieces in a row, 0-1-2-3, one feature: means 0, 1, 10, 11, 10 pixels each.
    fn row() -> Row {
        let counts = vec![10.0; 4];
        let means = [0.0, 1.0, 10.0, 11.0];
        let sums = means.iter().map(|m| 10.0 * m).collect();
        let squares = means.iter().map(|m| 10.0 * (m * m + 1.0)).collect();
        (counts, sums, squares, vec![(0, 1), (1, 2), (2, 3)])
    }

    #[test]
    fn merges_the_similar_neighbours_and_keeps_the_different_apart() {
        let (c, s, q, p) = row();
        let seeded = vec![true; 4];
        let root = merged((&c, &s, &q, &p), &seeded, rule(0.0, 1.0, 100)).unwrap();
        assert_eq!(root[0], root[1]);
        assert_eq!(root[2], root[3]);
        assert_ne!(root[0], root[2]);
        // max_segments = 1 merges everything
        let all = merged((&c, &s, &q, &p), &seeded, rule(0.0, 0.0, 1)).unwrap();
        assert!(all.iter().all(|&r| r == all[0]));
    }

    #[test]
    fn small_and_unseeded_pieces_always_merge() {
        let (mut c, s, q, p) = row();
        c[3] = 10.0;
        let mut seeded = vec![true; 4];
        seeded[2] = false;
        let root = merged((&c, &s, &q, &p), &seeded, rule(0.0, 0.0, 100)).unwrap();
        assert_eq!(root[2], root[3]); // the unseeded piece joins its nearest neighbour
        assert_ne!(root[0], root[1]); // split = 0: nothing else merges
        let small = merged((&c, &s, &q, &p), &seeded, rule(25.0, 0.0, 100)).unwrap();
        // every piece (10 pixels) and every pair (20) is under min_area: one segment is left
        assert!(small.iter().all(|&r| r == small[0]));
    }

    #[test]
    fn bad_input_is_an_error_naming_the_argument() {
        let (c, s, q, _) = row();
        let seeded = vec![true; 4];
        let error = |counts: &[f64], seeded: &[bool], pairs: &[(u32, u32)]| {
            merged((counts, &s, &q, pairs), seeded, rule(0.0, 1.0, 10))
                .unwrap_err()
                .to_string()
        };
        let err = error(&c, &seeded, &[(0, 9)]);
        assert!(err.contains("pairs"), "{err}");
        assert!(error(&c, &[true; 3], &[]).contains("seeded"));
        assert!(error(&[0.0; 4], &seeded, &[]).contains("counts"));
    }
}
