//! Runs of consecutive points in one cell (an organised camera cloud is mostly such runs): merged
//! so that a run costs one update of its cell, and committed, a run at a time, through the
//! caller's `commit`. The plain path, and the buffer that the AVX2 and AVX-512 splits fill.

use super::{Block, BLOCK};

/// Points merged at once when they share their run's cell.
pub(super) const GROUP: usize = 4;

/// Runs of points in one cell, found 8 or 16 points at a time and added afterwards: at most one a
/// point, with a vector's worth of room past the block. (Filled on x86_64 only.)
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(super) struct Runs {
    /// The cell.
    pub(super) cell: [u32; BLOCK + 16],
    /// The count (at most 16) below bit [`RUN_FLAGS_SHIFT`], and from it the cell's frame flags
    /// as [`add_to_cell`](super::frame::add_to_cell) sets them (shifted to the cell's place in
    /// its byte).
    pub(super) meta: [u32; BLOCK + 16],
    /// -lowest z and highest z, as [`CellEvidence`](crate::grid::CellEvidence) keeps them.
    pub(super) neg_lo: [f32; BLOCK + 16],
    pub(super) hi: [f32; BLOCK + 16],
    pub(super) len: usize,
}

/// Where a run's frame flags begin in its `meta` word, above its count.
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(super) const RUN_FLAGS_SHIFT: u32 = 8;

/// Consecutive points in one cell, merged so far.
pub(super) struct Run {
    pub(super) cell: u32,
    pub(super) z_min: f32,
    pub(super) z_max: f32,
    pub(super) count: u32,
    pub(super) obstacle: u8,
}

impl Run {
    #[inline(always)]
    pub(super) fn new(cell: u32) -> Run {
        Run {
            cell,
            z_min: f32::INFINITY,
            z_max: f32::NEG_INFINITY,
            count: 0,
            obstacle: 0,
        }
    }

    #[inline(always)]
    fn commit(&self, commit: &mut impl FnMut(u32, f32, f32, u32, u8)) {
        if self.count > 0 {
            commit(self.cell, self.z_min, self.z_max, self.count, self.obstacle);
        }
    }

    /// Adds points `k..k + GROUP` of `b`: merged into the run when all are in its cell, else
    /// the run is committed, each point is committed, and a new run starts at the last one's cell.
    #[inline(always)]
    pub(super) fn add_group(
        &mut self,
        b: &Block,
        k: usize,
        commit: &mut impl FnMut(u32, f32, f32, u32, u8),
    ) {
        let cells: &[u32; GROUP] = b.cell[k..k + GROUP].try_into().expect("GROUP cells");
        let z: &[f32; GROUP] = b.z[k..k + GROUP].try_into().expect("GROUP z");
        let ob: &[u8; GROUP] = b.obstacle[k..k + GROUP].try_into().expect("GROUP labels");
        let same = (0..GROUP).fold(0u32, |m, j| m | (((cells[j] == self.cell) as u32) << j));
        if same == (1 << GROUP) - 1 {
            // Reduced apart from the run, so the run carries one dependency per group.
            let lo = z.iter().fold(f32::INFINITY, |m, &v| min(m, v));
            let hi = z.iter().fold(f32::NEG_INFINITY, |m, &v| max(m, v));
            self.z_min = min(self.z_min, lo);
            self.z_max = max(self.z_max, hi);
            self.obstacle |= ob.iter().fold(0, |m, &o| m | o);
            self.count += GROUP as u32;
        } else {
            self.commit(commit);
            for j in 0..GROUP {
                commit(cells[j], z[j], z[j], 1, ob[j]);
            }
            *self = Run::new(cells[GROUP - 1]);
        }
    }
}

/// Adds the first `len` points of `b` through `commit` (cell, lowest z, highest z, points, saw an
/// obstacle). Points go GROUP at a time. A group wholly in the current run's cell (the common
/// case in an organised camera cloud, where neighbouring pixels share a cell) is merged into the
/// run in registers; the run is committed once, when it ends. Any other group's points are
/// committed one by one, with no branch per point (noisy far-field points, whose cells
/// alternate, would mispredict it half the time).
#[inline(always)]
pub(super) fn add_runs(b: &Block, len: usize, commit: impl FnMut(u32, f32, f32, u32, u8)) {
    add_rest(Run::new(b.cell[0]), b, 0, len, commit);
}

/// Adds points `k..len` of `b` GROUP at a time after `run`, then the last few one by one.
#[inline(always)]
pub(super) fn add_rest(
    mut run: Run,
    b: &Block,
    mut k: usize,
    len: usize,
    mut commit: impl FnMut(u32, f32, f32, u32, u8),
) {
    while k + GROUP <= len {
        run.add_group(b, k, &mut commit);
        k += GROUP;
    }
    run.commit(&mut commit);
    for k in k..len {
        commit(b.cell[k], b.z[k], b.z[k], 1, b.obstacle[k]);
    }
}

/// The smaller of two z values; maps to one SIMD instruction (unlike `f32::min`, whose NaN rule
/// costs a blend). z is finite for every point that reaches a real cell: only the sentinel ever
/// sees a NaN, and its evidence is never read.
#[inline(always)]
pub(super) fn min(a: f32, b: f32) -> f32 {
    if a < b {
        a
    } else {
        b
    }
}

/// The larger of two z values (see [`min`]).
#[inline(always)]
pub(super) fn max(a: f32, b: f32) -> f32 {
    if a > b {
        a
    } else {
        b
    }
}
