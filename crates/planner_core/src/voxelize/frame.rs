//! One call's pass over the grid: each point's height evidence and the frame's flags per cell
//! (seen, saw an obstacle), the bucketed queue that scattered clouds go through, and, at the
//! end, the frame's verdicts fused into the cells' values.

use super::geometry::Geometry;
use super::runs::max;
use super::simd::{self, Isa};
use super::{Block, Bucketing, VoxelizeReport};
use crate::grid::{
    CellEvidence, OccupancyGrid, UpdateRule, FRAME_CELLS, FREE, OCCUPIED, SAW_OBSTACLE, SEEN,
};

/// One call's pass: the grid, its geometry, and the counters.
pub(super) struct Frame<'g> {
    grid: &'g mut OccupancyGrid,
    pub(super) geo: Geometry,
    report: VoxelizeReport,
    /// Whether scattered blocks are queued and added bucket by bucket.
    sorting: bool,
    /// Whether every block is (when `sorting`).
    always: bool,
}

/// Points queued for bucketed adding at most, over all buckets (6 bytes each).
const SORT_CAP: usize = 1 << 20;
/// Points a bucket must have room for, or the grid has too many buckets to bucket at all.
const BUCKET_MIN_CAP: usize = 4096;
/// Cells per bucket: 2^BUCKET_SHIFT.
const BUCKET_SHIFT: u32 = 14;
/// A queued point's obstacle bit, above its cell's offset in the bucket.
const QUEUED_OBSTACLE: u16 = 1 << BUCKET_SHIFT;
const _: () = assert!(BUCKET_SHIFT < 16);
/// Cells apart beyond which two neighbouring points are far.
const FAR: u32 = 4096;
/// One pair of neighbours in this many is sampled.
const SAMPLE_STEP: usize = 16;
/// A block is scattered when more than NUM/DEN of its sampled neighbouring pairs are far apart.
const SCATTERED_NUM: usize = 1;
const SCATTERED_DEN: usize = 2;

/// Scratch for bucketed adding, kept with the grid so that calls reuse it: a queue of `cap`
/// points per bucket of cells, each point's cell offset in the bucket and obstacle bit in `q`,
/// its z in `z`.
#[derive(Default)]
pub(crate) struct Scratch {
    q: Vec<u16>,
    z: Vec<f32>,
    fill: Vec<u32>,
    cap: usize,
}

impl Clone for Scratch {
    fn clone(&self) -> Self {
        Scratch::default()
    }
}

impl Scratch {
    /// Sizes the scratch for a grid of `cells` cells (plus the sentinel); false when buckets would
    /// be too many or the memory cannot be had (the caller then adds every block directly).
    fn ready(&mut self, cells: usize) -> bool {
        let buckets = (cells >> BUCKET_SHIFT) + 1;
        let cap = SORT_CAP / buckets;
        if cap < BUCKET_MIN_CAP {
            return false;
        }
        if self.fill.len() != buckets {
            *self = Scratch::default();
            if self.q.try_reserve_exact(cap * buckets).is_err()
                || self.z.try_reserve_exact(cap * buckets).is_err()
                || self.fill.try_reserve_exact(buckets).is_err()
            {
                return false;
            }
            self.q.resize(cap * buckets, 0);
            self.z.resize(cap * buckets, 0.0);
            self.fill.resize(buckets, 0);
            self.cap = cap;
        }
        true
    }
}

impl<'g> Frame<'g> {
    pub(super) fn begin(grid: &'g mut OccupancyGrid, points: usize, bucketing: Bucketing) -> Self {
        let geo = Geometry::of(grid);
        let n = grid.values.len();
        // Bucketing pays when the cloud has enough points per cache line of cells to reuse them.
        let wanted = match bucketing {
            Bucketing::Auto => points >= n,
            #[cfg(test)]
            Bucketing::Always => true,
        };
        let sorting = wanted && grid.scratch.ready(n);
        Frame {
            geo,
            report: VoxelizeReport::default(),
            grid,
            sorting,
            always: bucketing != Bucketing::Auto,
        }
    }

    /// Adds the first `len` located points of `b` to their cells' evidence and frame flags
    /// (compiled for `isa`).
    pub(super) fn apply(&mut self, isa: Isa, b: &mut Block, len: usize) {
        self.report.dropped_nonfinite += b.nonfinite;
        self.report.points_used += b.used;
        self.report.dropped_outside += len - b.nonfinite - b.used;
        // Whether the block is scattered, where that decides something.
        let spread = len > 1 && (self.sorting || isa.splits_runs()) && scattered(b, len);
        if self.sorting && (spread || (self.always && len > 1)) {
            self.push_sorted(b, len);
            return;
        }
        let evidence = &mut self.grid.evidence[..];
        let flags = &mut self.grid.frame_flags[..];
        simd::add_block(isa, spread, b, len, evidence, flags);
    }

    /// Queues the first `len` located points of `b` by bucket of cells, first adding any bucket
    /// that might not have room for them all.
    #[inline(always)]
    fn push_sorted(&mut self, b: &Block, len: usize) {
        let cap = self.grid.scratch.cap;
        for bk in 0..self.grid.scratch.fill.len() {
            if self.grid.scratch.fill[bk] as usize + len > cap {
                self.flush_bucket(bk);
            }
        }
        let sentinel = self.geo.sentinel;
        let sc = &mut self.grid.scratch;
        let (q, zq, fill) = (&mut sc.q[..], &mut sc.z[..], &mut sc.fill[..]);
        for k in 0..len {
            let c = b.cell[k];
            let bk = (c >> BUCKET_SHIFT) as usize;
            let at = fill[bk] as usize;
            q[bk * cap + at] =
                (c as u16 & (QUEUED_OBSTACLE - 1)) | (b.obstacle[k] as u16 * QUEUED_OBSTACLE);
            zq[bk * cap + at] = b.z[k];
            // A dropped point's entry is overwritten by the next one (no branch).
            fill[bk] = at as u32 + (c != sentinel) as u32;
        }
    }

    /// Adds every queued point.
    fn flush_sorted(&mut self) {
        for bk in 0..self.grid.scratch.fill.len() {
            self.flush_bucket(bk);
        }
    }

    /// Adds the points queued in bucket `bk` to their cells (which stay in cache meanwhile).
    #[inline(never)]
    fn flush_bucket(&mut self, bk: usize) {
        let sc = &mut self.grid.scratch;
        let m = sc.fill[bk] as usize;
        sc.fill[bk] = 0;
        let evidence = &mut self.grid.evidence[..];
        let flags = &mut self.grid.frame_flags[..];
        if m > 1 << (BUCKET_SHIFT - 2) {
            // Read the bucket's cells in order first: the hardware prefetcher streams them in,
            // rather than waiting for each at random.
            let lo = bk << BUCKET_SHIFT;
            let hi = (lo + (1 << BUCKET_SHIFT)).min(evidence.len());
            let touch = evidence[lo..hi]
                .iter()
                .step_by(4)
                .fold(0u32, |a, e| a ^ e.count);
            std::hint::black_box(touch);
        }
        let at = bk * sc.cap..bk * sc.cap + m;
        for (&e, &z) in sc.q[at.clone()].iter().zip(&sc.z[at]) {
            let i = bk << BUCKET_SHIFT | (e & (QUEUED_OBSTACLE - 1)) as usize;
            add_to_cell(evidence, flags, i, 1, -z, z, (e >> BUCKET_SHIFT) as u8);
        }
    }

    /// Fuses each flagged cell's verdict into its value, collecting the changes, and clears the
    /// scratch for the next call.
    #[inline(never)]
    pub(super) fn finish(mut self) -> VoxelizeReport {
        self.flush_sorted();
        let Frame {
            grid, mut report, ..
        } = self;
        let n = grid.values.len();
        let width = grid.width();
        let rule = grid.rule();
        let latest = matches!(rule, UpdateRule::Latest);
        const WORD: usize = 8 * FRAME_CELLS;
        for w in 0..grid.frame_flags.len() / 8 {
            let bytes: &mut [u8; 8] = (&mut grid.frame_flags[8 * w..8 * w + 8])
                .try_into()
                .expect("8 flags");
            let word = u64::from_le_bytes(*bytes);
            if word == 0 {
                continue;
            }
            *bytes = [0; 8];
            let lo = w * WORD;
            // The last words may hold the sentinel's flags: only the grid's cells count.
            let len = n.saturating_sub(lo).min(WORD);
            let mask = ((1u64 << len) - 1) as u32;
            let (seen, obstacle) = (nibbles(word) & mask, nibbles(word >> FRAME_CELLS) & mask);
            report.cells_observed += seen.count_ones() as usize;
            let mut changed = 0u32;
            if latest && len == WORD {
                // Eight cells at a time in a u64: the frame's verdict (`OCCUPIED` or `FREE`, the
                // obstacle bit) replaces the value of each seen cell.
                let values = &mut grid.values[lo..lo + WORD];
                for (q, chunk) in values.chunks_exact_mut(8).enumerate() {
                    let chunk: &mut [u8; 8] = chunk.try_into().expect("8 values");
                    let old = u64::from_le_bytes(*chunk);
                    let keep = !(BYTES_OF_BITS[(seen >> (8 * q)) as u8 as usize] * 0xff);
                    let new = (old & keep) | BYTES_OF_BITS[(obstacle >> (8 * q)) as u8 as usize];
                    *chunk = new.to_le_bytes();
                    let mut diff = new ^ old;
                    while diff != 0 {
                        let j = diff.trailing_zeros() / 8;
                        diff &= !(0xff << (8 * j));
                        changed |= 1 << (8 * q as u32 + j);
                    }
                }
            } else {
                let mut left = seen;
                while left != 0 {
                    let j = left.trailing_zeros() as usize;
                    left &= left - 1;
                    let saw = (obstacle >> j) & 1 != 0;
                    let new = rule.fuse(&mut grid.evidence[lo + j].log_odds, saw);
                    changed |= ((grid.values[lo + j] != new) as u32) << j;
                    grid.values[lo + j] = new;
                }
            }
            while changed != 0 {
                let i = lo + changed.trailing_zeros() as usize;
                changed &= changed - 1;
                report
                    .changed
                    .push([(i % width) as i64, (i / width) as i64]);
            }
        }
        report
    }
}

// `finish` writes a seen cell's obstacle bit as its value.
const _: () = assert!(FREE == 0 && OCCUPIED == 1);

/// The low nibbles of a u64's eight bytes, in order: bit `k` of the result is bit `k % 4` of
/// byte `k / 4` (the frame flags of 32 cells, one flag each).
#[inline(always)]
fn nibbles(word: u64) -> u32 {
    let x = word & 0x0f0f_0f0f_0f0f_0f0f;
    let x = (x | (x >> 4)) & 0x00ff_00ff_00ff_00ff;
    let x = (x | (x >> 8)) & 0x0000_ffff_0000_ffff;
    (x | (x >> 16)) as u32
}
const _: () = assert!(SEEN == 1 && SAW_OBSTACLE == 1 << 4 && FRAME_CELLS == 4);

/// Byte `k` of entry `b` is bit `k` of `b`: eight flag bits spread over the eight bytes of a u64.
const BYTES_OF_BITS: [u64; 256] = {
    let mut table = [0u64; 256];
    let mut b = 0;
    while b < 256 {
        let mut k = 0;
        while k < 8 {
            table[b] |= (((b >> k) & 1) as u64) << (8 * k);
            k += 1;
        }
        b += 1;
    }
    table
};

/// Whether a block is scattered: more than SCATTERED_NUM/SCATTERED_DEN of a sample of its
/// neighbouring pairs of points are far apart.
fn scattered(b: &Block, len: usize) -> bool {
    let pairs = (1..len).step_by(SAMPLE_STEP);
    let far = pairs
        .clone()
        .filter(|&k| b.cell[k].abs_diff(b.cell[k - 1]) > FAR)
        .count();
    far * SCATTERED_DEN > pairs.len() * SCATTERED_NUM
}

/// Adds `count` points with z in [-`neg_lo`, `hi`] to cell `i`'s height evidence, and marks the
/// cell seen in this frame, and as having seen an obstacle when `obstacle` is 1.
#[inline(always)]
pub(super) fn add_to_cell(
    evidence: &mut [CellEvidence],
    flags: &mut [u8],
    i: usize,
    count: u32,
    neg_lo: f32,
    hi: f32,
    obstacle: u8,
) {
    add_evidence(&mut evidence[i], count, neg_lo, hi);
    flags[i / FRAME_CELLS] |= (SEEN | (obstacle * SAW_OBSTACLE)) << (i % FRAME_CELLS);
}

/// Adds `count` points whose lowest z is -`neg_lo` and highest `hi` to a cell's evidence.
#[inline(always)]
pub(super) fn add_evidence(e: &mut CellEvidence, count: u32, neg_lo: f32, hi: f32) {
    e.count = e.count.saturating_add(count);
    (e.neg_z_min, e.z_max) = (max(e.neg_z_min, neg_lo), max(e.z_max, hi));
}
