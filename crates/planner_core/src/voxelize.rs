//! Voxelisation: a labelled point cloud (map frame) into occupancy-grid updates.
//!
//! Each point lands in cell `floor((p - origin) / cell_size)` (computed in f64 exactly as that
//! formula reads, so points on a cell edge go to the cell above the edge). A cell that receives a
//! not-drivable point (label 1) in this call saw an obstacle; a cell that receives only drivable
//! points (label 0) saw free ground; the grid's [`UpdateRule`] fuses that verdict with the cell's
//! past. Every point also updates the cell's height evidence (lowest and highest z, count). Points
//! with a non-finite coordinate, or outside the grid, are dropped and counted. The call validates
//! everything before writing anything: on error the grid is as before.
//!
//! How it is fast: points go through in blocks of `BLOCK` (256). For each block, `locate` finds
//! every point's cell in f32, vectorised (compiled for AVX-512, AVX2 or plain, picked once per call
//! by `Isa`; `locate16_avx512` and `locate8_avx2` do the same operations by hand, 16 or 8 points at
//! a time, prefetching the points ahead, on f32 points or on f64 points converted to f32 in
//! registers, their finiteness told from the f64 values), and re-checks by exact f64 division the
//! few points within a proven error margin of a cell edge (`edge_margin`); dropped points go to a
//! sentinel cell instead of a branch. (On AVX2 and AVX-512, the first three columns of an (N, 4)
//! array are read in place too, by masked loads; other strided views are gathered a block at a
//! time.) Then `apply` adds the block to the cells by runs of consecutive points in one cell (an
//! organised camera cloud is mostly such runs). On AVX-512, `add_runs_avx512` splits 16 points at a
//! time into their runs in registers (a segmented scan, no branch per point) and compresses one
//! entry per run into `Runs`, and `commit_runs` then adds those to their cells in one tight loop;
//! `add_runs_avx2` does the same eight points at a time, with small tables where AVX2 lacks a
//! per-lane `lzcnt` and a compress. A scattered block (`scattered`), whose points are runs of one,
//! skips the split (`add_groups_avx2`), and so does the plain path (`add_runs`): groups of `GROUP`
//! (4) points in the current run's cell are merged in registers, other points go straight to their
//! cells.
//!
//! When the cloud has at least one point per cell, a block whose sampled neighbouring points are
//! mostly far apart (a scattered cloud, each of whose points would miss the cache) is instead
//! queued by bucket of `2^BUCKET_SHIFT` cells, dropped points left out (`Scratch`, kept with the
//! grid, 6 MB at most: a point's cell offset in its bucket and obstacle bit in a u16, its z in an
//! f32). A bucket's queue is added in one go (`flush_bucket`), its cells first read in order so
//! that the prefetcher streams them in, when it might overflow and at the end of the call: its
//! cells stay in cache while its points are added.
//!
//! The frame's flags are four cells a byte (seen in the low nibble, saw an obstacle in the high),
//! so that updates of neighbouring cells rarely wait on one another; `finish` skips 32 unseen
//! cells at a time and, under the latest-frame rule, updates eight cell values at a time in a
//! u64.

use ndarray::{ArrayView1, ArrayView2};

use crate::error::{Error, Result};
use crate::grid::{
    CellEvidence, OccupancyGrid, UpdateRule, FRAME_CELLS, FREE, OCCUPIED, SAW_OBSTACLE, SEEN,
};

/// What one call did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct VoxelizeReport {
    /// Points that landed in the grid.
    pub points_used: usize,
    /// Finite points outside the grid.
    pub dropped_outside: usize,
    /// Points with a NaN or infinite coordinate.
    pub dropped_nonfinite: usize,
    /// Distinct cells that received at least one point.
    pub cells_observed: usize,
    /// Cells whose value changed, as (ix, iy), in row-major order (by iy, then ix).
    pub changed: Vec<[i64; 2]>,
}

/// A point coordinate type (f32 or f64).
pub trait Coord: Copy + Send + Sync {
    fn to_f64(self) -> f64;
    fn to_f32(self) -> f32;
    fn finite(self) -> bool;
    /// The slice as f32 values, when it is one (for the hand-vectorised paths).
    #[doc(hidden)]
    fn as_f32(_s: &[Self]) -> Option<&[f32]> {
        None
    }
    /// The slice as f64 values, when it is one (for the hand-vectorised paths).
    #[doc(hidden)]
    fn as_f64(_s: &[Self]) -> Option<&[f64]> {
        None
    }
}
impl Coord for f64 {
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn to_f32(self) -> f32 {
        self as f32
    }
    #[inline(always)]
    fn finite(self) -> bool {
        self.is_finite()
    }
    fn as_f64(s: &[f64]) -> Option<&[f64]> {
        Some(s)
    }
}
impl Coord for f32 {
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn to_f32(self) -> f32 {
        self
    }
    #[inline(always)]
    fn finite(self) -> bool {
        self.is_finite()
    }
    fn as_f32(s: &[f32]) -> Option<&[f32]> {
        Some(s)
    }
}

/// Whether `T` is f32 or f64, the types the hand-vectorised kernels read (points of any other
/// `Coord` take the plain path).
#[cfg(target_arch = "x86_64")]
fn hand_vectorised<T: Coord>() -> bool {
    T::as_f32(&[]).is_some() || T::as_f64(&[]).is_some()
}

/// A label type: 0 drivable, 1 not drivable; any other value is refused.
pub trait Label: Copy + Send + Sync {
    /// `Some(true)` for not drivable, `Some(false)` for drivable, `None` for anything else.
    fn obstacle(self) -> Option<bool>;
    /// 1 for not drivable, 0 otherwise (meaningful once `obstacle` accepted the value).
    fn bit(self) -> u8;
    fn describe(self) -> String;
}
impl Label for bool {
    #[inline(always)]
    fn obstacle(self) -> Option<bool> {
        Some(self)
    }
    #[inline(always)]
    fn bit(self) -> u8 {
        self as u8
    }
    fn describe(self) -> String {
        self.to_string()
    }
}
macro_rules! int_label {
    ($($t:ty),*) => {$(
        impl Label for $t {
            #[inline(always)]
            fn obstacle(self) -> Option<bool> {
                match self { 0 => Some(false), 1 => Some(true), _ => None }
            }
            #[inline(always)]
            fn bit(self) -> u8 { (self != 0) as u8 }
            fn describe(self) -> String { self.to_string() }
        }
    )*};
}
int_label!(u8, i8, u16, i16, u32, i32, u64, i64);

/// Voxelises `points` (N x 3, map frame, metres) with `labels` (N) into `grid`.
pub fn voxelize<T: Coord, L: Label>(
    grid: &mut OccupancyGrid,
    points: ArrayView2<'_, T>,
    labels: ArrayView1<'_, L>,
) -> Result<VoxelizeReport> {
    voxelize_on(Isa::detect(), Bucketing::Auto, grid, points, labels)
}

/// Whether blocks of points are queued by bucket of cells before they are added.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Bucketing {
    /// Scattered blocks, when the cloud has at least one point per cell.
    Auto,
    /// Every block (for tests: the results are the same either way).
    #[cfg(test)]
    Always,
}

/// The instruction sets the hot loops are compiled for; the best the CPU has is used.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Isa {
    Generic,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Isa {
    /// Whether `apply` splits runs in registers ([`add_runs_avx2`], [`add_runs_avx512`]) on this
    /// instruction set.
    fn splits_runs(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::Avx512 => true,
            Isa::Generic => false,
        }
    }

    fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            if has!("avx512f")
                && has!("avx512bw")
                && has!("avx512vl")
                && has!("avx512cd")
                && has!("avx512dq")
                && has!("avx2")
                && has!("bmi2")
                && has!("fma")
                && has!("popcnt")
            {
                return Isa::Avx512;
            }
            if has!("avx2") && has!("bmi2") && has!("fma") && has!("popcnt") {
                return Isa::Avx2;
            }
        }
        Isa::Generic
    }
}

/// [`voxelize`] with the hot loops compiled for `isa`, which the CPU must have.
pub(crate) fn voxelize_on<T: Coord, L: Label>(
    isa: Isa,
    bucketing: Bucketing,
    grid: &mut OccupancyGrid,
    points: ArrayView2<'_, T>,
    labels: ArrayView1<'_, L>,
) -> Result<VoxelizeReport> {
    if points.ncols() != 3 {
        return Err(Error::invalid(
            "points",
            "an array of shape (N, 3)",
            format!("shape ({}, {})", points.nrows(), points.ncols()),
        ));
    }
    if labels.len() != points.nrows() {
        return Err(Error::invalid(
            "labels",
            format!("one label per point ({})", points.nrows()),
            labels.len(),
        ));
    }
    if let Some((k, bad)) = first_invalid_label(labels) {
        return Err(Error::invalid(
            "labels",
            "0 (drivable) or 1 (not drivable)",
            format!("{} at index {k}", bad.describe()),
        ));
    }

    let mut frame = Frame::begin(grid, points.nrows(), bucketing);
    let geo = frame.geo;
    let mut block = Block::new();
    // Contiguous arrays are read in place, and so, on AVX2 and AVX-512, are the first three
    // columns of rows of four (an (N, 4) XYZI array's `[:, :3]`), but for a last short block;
    // other strided views (Fortran order, a step slice) are gathered a block at a time into a
    // small buffer.
    let (p, l) = (points.as_slice(), labels.as_slice());
    #[cfg(target_arch = "x86_64")]
    let rows4 = matches!(isa, Isa::Avx512 | Isa::Avx2)
        && hand_vectorised::<T>()
        && p.is_none()
        && points.strides() == [4, 1];
    let (mut pbuf, mut lbuf) = (Vec::new(), Vec::new());
    let n = labels.len();
    for start in (0..n).step_by(BLOCK) {
        let end = (start + BLOCK).min(n);
        let lc = match l {
            Some(l) => &l[start..end],
            None => {
                lbuf.clear();
                lbuf.extend(labels.slice(ndarray::s![start..end]).iter().copied());
                &lbuf[..]
            }
        };
        #[cfg(target_arch = "x86_64")]
        if rows4 && end - start == BLOCK {
            // SAFETY: rows start..end of a view with strides (4, 1): point k's column c < 3 is
            // the view's element [start + k, c], 4 * k + c past this pointer, valid for reads
            // while the view lives; the CPU has the instruction set (`Isa::detect`).
            unsafe {
                let rows = points.as_ptr().add(4 * start);
                if isa == Isa::Avx512 {
                    fill_and_locate_rows4_avx512(&geo, &mut block, rows, lc);
                } else {
                    fill_and_locate_rows4_avx2(&geo, &mut block, rows, lc);
                }
            }
            frame.apply(isa, &mut block, end - start);
            continue;
        }
        let pc = match p {
            Some(p) => &p[3 * start..3 * end],
            None => {
                gather_rows(points, start..end, &mut pbuf);
                &pbuf[..]
            }
        };
        fill_and_locate(isa, &geo, &mut block, pc, lc);
        frame.apply(isa, &mut block, end - start);
    }
    Ok(frame.finish())
}

/// Copies rows `rows` of an (N, 3) view with any strides into `out`, x y z after x y z. (By raw
/// strided reads: ndarray's own iterator over the slice measured twice as slow on a whole call,
/// 5.27 against 2.55 ms for a 1M-point `xyzi[:, :3]` camera cloud, when such views were still
/// gathered on AVX-512 too; they now are only on CPUs without AVX2, and in a last short block.)
fn gather_rows<T: Copy>(points: ArrayView2<'_, T>, rows: std::ops::Range<usize>, out: &mut Vec<T>) {
    assert!(rows.end <= points.nrows() && points.ncols() == 3);
    let (row, col) = (points.strides()[0], points.strides()[1]);
    out.clear();
    out.reserve(3 * rows.len());
    let (src, dst) = (points.as_ptr(), out.as_mut_ptr());
    for (i, r) in rows.clone().enumerate() {
        // SAFETY: r < nrows and the columns 0, 1, 2 < ncols (asserted above), so the three
        // elements are inside the view (strides are in elements, possibly negative); `out` has
        // room for 3 * rows.len() elements, of which these are 3i..3i + 3.
        unsafe {
            let p = src.offset(r as isize * row);
            dst.add(3 * i).write(*p);
            dst.add(3 * i + 1).write(*p.offset(col));
            dst.add(3 * i + 2).write(*p.offset(2 * col));
        }
    }
    // SAFETY: every element below 3 * rows.len() was written above.
    unsafe { out.set_len(3 * rows.len()) };
}

/// The first label that is neither 0 nor 1, checked a chunk at a time without early exit so that
/// the check vectorises (it reads every label of every call).
fn first_invalid_label<L: Label>(labels: ArrayView1<'_, L>) -> Option<(usize, L)> {
    let find = |offset: usize, chunk: &[L]| {
        let bad = chunk
            .iter()
            .fold(false, |bad, l| bad | l.obstacle().is_none());
        bad.then(|| {
            let k = chunk
                .iter()
                .position(|l| l.obstacle().is_none())
                .expect("a bad label");
            (offset + k, chunk[k])
        })
    };
    match labels.as_slice() {
        Some(l) => l
            .chunks(4096)
            .enumerate()
            .find_map(|(c, chunk)| find(c * 4096, chunk)),
        None => labels
            .iter()
            .enumerate()
            .find(|(_, l)| l.obstacle().is_none())
            .map(|(k, l)| (k, *l)),
    }
}

/// Points go through in blocks: first every point's cell is computed (branch-free, so the
/// compiler vectorises it), then the block's cells are updated. Dropped points are sent to the
/// grid's sentinel cell instead of branching. 256 points keep the block's buffers (about 6 KB)
/// and its points (3 or 6 KB) in L1 beside the cells being updated: 1M points took 2-4 % less
/// time than in blocks of 1024 (camera and uniform clouds, f32 and f64; blocks of 512 were in
/// between), and blocks of 128 no less (the uniform cloud 1.5 % more).
const BLOCK: usize = 256;
// Whole blocks are whole sixteens (`fill_and_locate_rows4_avx512`, and eights for `_avx2`).
const _: () = assert!(BLOCK.is_multiple_of(16));
/// Points merged at once when they share their run's cell.
const GROUP: usize = 4;

/// Loads a block from contiguous (N, 3) points and finds its cells, compiled for `isa`.
#[inline(always)]
fn fill_and_locate<T: Coord, L: Label>(
    isa: Isa,
    geo: &Geometry,
    b: &mut Block,
    pc: &[T],
    lc: &[L],
) {
    match isa {
        Isa::Generic => fill_and_locate_generic(geo, b, pc, lc),
        // SAFETY: `Isa::detect` found these features on this CPU.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { fill_and_locate_avx2(geo, b, pc, lc) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { fill_and_locate_avx512(geo, b, pc, lc) },
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi2,fma,popcnt")]
fn fill_and_locate_avx2<T: Coord, L: Label>(geo: &Geometry, b: &mut Block, pc: &[T], lc: &[L]) {
    let len = lc.len().min(BLOCK);
    assert!(pc.len() >= 3 * len, "3 coordinates a point");
    // SAFETY: the 3 * len coordinates of `pc` are valid for reads.
    let head = unsafe { locate8_avx2::<T, 3>(geo, b, pc.as_ptr(), len) };
    geo.locate(b, pc, lc, head);
}

/// [`fill_and_locate_avx2`] for a whole number of eights of points that are the first three
/// columns of rows of four, read in place from `rows` (row 0 of the block).
///
/// # Safety
/// For every point k < `lc.len()`, `rows.add(4 * k + c)` for c < 3 must be valid for reads of
/// an initialised `T` (the fourth column is never read), and the CPU must have the features it
/// is compiled for (as `Isa::detect` checks for [`Isa::Avx2`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi2,fma,popcnt")]
unsafe fn fill_and_locate_rows4_avx2<T: Coord, L: Label>(
    geo: &Geometry,
    b: &mut Block,
    rows: *const T,
    lc: &[L],
) {
    let len = lc.len().min(BLOCK);
    assert!(len.is_multiple_of(8), "whole eights");
    // SAFETY: the caller's.
    let head = unsafe { locate8_avx2::<T, 4>(geo, b, rows, len) };
    geo.locate::<T, L>(b, &[], lc, head);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512cd,avx512dq,avx2,bmi2,fma,popcnt")]
fn fill_and_locate_avx512<T: Coord, L: Label>(geo: &Geometry, b: &mut Block, pc: &[T], lc: &[L]) {
    let len = lc.len().min(BLOCK);
    assert!(pc.len() >= 3 * len, "3 coordinates a point");
    // SAFETY: the 3 * len coordinates of `pc` are valid for reads.
    let head = unsafe { locate16_avx512::<T, 3>(geo, b, pc.as_ptr(), len) };
    geo.locate(b, pc, lc, head);
}

/// [`fill_and_locate_avx512`] for a whole number of sixteens of points that are the first
/// three columns of rows of four, read in place from `rows` (row 0 of the block).
///
/// # Safety
/// For every point k < `lc.len()`, `rows.add(4 * k + c)` for c < 3 must be valid for reads of
/// an initialised `T` (the fourth column is never read), and the CPU must have the features it
/// is compiled for (as `Isa::detect` checks for [`Isa::Avx512`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512cd,avx512dq,avx2,bmi2,fma,popcnt")]
unsafe fn fill_and_locate_rows4_avx512<T: Coord, L: Label>(
    geo: &Geometry,
    b: &mut Block,
    rows: *const T,
    lc: &[L],
) {
    let len = lc.len().min(BLOCK);
    assert!(len.is_multiple_of(16), "whole sixteens");
    // SAFETY: the caller's.
    let head = unsafe { locate16_avx512::<T, 4>(geo, b, rows, len) };
    geo.locate::<T, L>(b, &[], lc, head);
}

#[inline(always)]
fn fill_and_locate_generic<T: Coord, L: Label>(geo: &Geometry, b: &mut Block, pc: &[T], lc: &[L]) {
    geo.locate(b, pc, lc, Head::default());
}

/// How many bytes ahead of the points being located `locate8_avx2` and `locate16_avx512` prefetch
/// them. Measured on the 1M camera cloud: 6 or 12 KB ahead made f64 points 5-8 % slower (the
/// lines wait in L1 through a block's adds and are evicted, one thinks), and f32 points are the
/// same at 3 and 6 KB.
#[cfg(target_arch = "x86_64")]
const PREFETCH_AHEAD: usize = 3072;

/// How many bytes ahead `prefetch_points` also asks for f64 points, into L2 only, so that the
/// prefetch into L1 finds them there (f64 points are twice the stream of f32 ones). Measured
/// from Python on the 1M camera cloud (AVX-512, numpy's arrays on huge pages): contiguous f64
/// 2.20-2.27 -> 2.05-2.15 ms, `xyzi[:, :3]` f64 2.72-3.10 -> 2.39-2.48 ms; in a Rust harness on
/// 4 KB pages, contiguous f64 was 2.5-6 % faster at 8, 16, 32 or 64 KB ahead. f32 points gained
/// nothing from it (1-1.6 % slower in the harness), so they go without.
#[cfg(target_arch = "x86_64")]
const PREFETCH_L2_AHEAD: usize = 16384;

/// Prefetches the points `bytes` from `p` on, [`PREFETCH_AHEAD`] bytes ahead into L1 and, for
/// f64 points, [`PREFETCH_L2_AHEAD`] bytes ahead into L2 (prefetching never faults, whatever
/// the address).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse")]
#[inline]
fn prefetch_points<T>(p: *const T, bytes: usize) {
    use std::arch::x86_64::*;
    let near = p.cast::<i8>().wrapping_add(PREFETCH_AHEAD);
    let far = p.cast::<i8>().wrapping_add(PREFETCH_L2_AHEAD);
    for line in 0..bytes.div_ceil(64) {
        _mm_prefetch::<_MM_HINT_T0>(near.wrapping_add(64 * line));
        if size_of::<T>() == 8 {
            _mm_prefetch::<_MM_HINT_T2>(far.wrapping_add(64 * line));
        }
    }
}

/// What a hand-vectorised pass did for the first `done` points of a block (near-edge points
/// re-checked, non-finite ones counted).
#[derive(Default)]
struct Head {
    done: usize,
    nonfinite: usize,
}

/// [`Geometry::locate`]'s loop for f32 or f64 points, 8 at a time in AVX2 registers, over the
/// first `len` points (less a remainder of fewer than 8, left to the caller), with the same
/// results (f64 points are rounded to f32 as `locate` rounds them, and tested for finiteness as
/// f64, so that a finite value beyond f32's range counts as outside, not as non-finite):
/// the f32 operations of [`fast_axis`], except that no clamping is needed (`vcvttps2dq` is
/// defined for every input, and a point outside gets the sentinel), that the index range is
/// tested on the floor's i32, and that a finite point near a cell edge is re-checked wherever it
/// lies, not only within a cell of the grid (a few more exact divisions, for one test less).
/// Near-edge points are re-checked here.
///
/// Point k is the first three values of row k at `rows`, rows being S values apart: S = 3 for
/// contiguous (N, 3) points, S = 4 for an (N, 4) array's first three columns, whose fourth is
/// skipped by masked loads (never read) and transposed four rows at a time.
///
/// # Safety
/// For every point k < `len`, `rows.add(S * k + c)` for c < S (c < 3 when S = 4) must be valid
/// for reads of an initialised `T`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi2,fma,popcnt")]
unsafe fn locate8_avx2<T: Coord, const S: usize>(
    geo: &Geometry,
    b: &mut Block,
    rows: *const T,
    len: usize,
) -> Head {
    use std::arch::x86_64::*;
    const { assert!(S == 3 || S == 4) };
    // f32 or f64 (a Coord of neither is left to `Geometry::locate`).
    if !hand_vectorised::<T>() {
        return Head::default();
    }
    let f32s = T::as_f32(&[]).is_some();
    let order = |a: [i32; 8]| _mm256_setr_epi32(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]);
    // Rows of four, four f32 lanes a row: the lanes of x, y and z of points 0, 2, 4, 6, 1, 3, 5,
    // 7 after the transposition below; this puts them back in order.
    let rows4_order = order([0, 4, 1, 5, 2, 6, 3, 7]);
    // Rows of three, after blending (below): x, y and z of the points in some order; these put
    // them in order.
    let (px, py, pz) = (
        order([0, 3, 6, 1, 4, 7, 2, 5]),
        order([1, 4, 7, 2, 5, 0, 3, 6]),
        order([2, 5, 0, 3, 6, 1, 4, 7]),
    );
    // Lanes 0-2 of each row of four, for masked loads.
    let three = _mm256_setr_epi32(-1, -1, -1, 0, -1, -1, -1, 0);
    let three_pd = _mm256_setr_epi64x(-1, -1, -1, 0);
    // Eight points' x, y and z as f32 registers, and, for f64 input, which of the points have
    // three finite coordinates (a finite f64 beyond f32's range converts to an infinity, so the
    // f32 values cannot tell).
    // SAFETY (of each call): `p` is row k of the block, for an eight k..k + 8 of points all
    // valid for reads (the caller's).
    let load = |p: *const T| -> (__m256, __m256, __m256, Option<i32>) {
        // The 8 * S coordinates as S f32 registers (rows of four as two rows a register, their
        // fourth column zero, by masked loads, which do not read it), and for f64, which points
        // are not finite.
        let (v, finite): ([__m256; 4], Option<i32>) = if f32s {
            let p = p.cast::<f32>();
            // SAFETY: as above; read unaligned.
            let v = std::array::from_fn(|i| unsafe {
                match (S, i) {
                    (3, 3) => _mm256_setzero_ps(),
                    (3, _) => _mm256_loadu_ps(p.add(8 * i)),
                    _ => _mm256_maskload_ps(p.add(8 * i), three),
                }
            });
            (v, None)
        } else {
            let p = p.cast::<f64>();
            // SAFETY: as above; read unaligned.
            let d: [__m256d; 8] = std::array::from_fn(|i| unsafe {
                match (S, i) {
                    (3, 6..) => _mm256_setzero_pd(),
                    (3, _) => _mm256_loadu_pd(p.add(4 * i)),
                    _ => _mm256_maskload_pd(p.add(4 * i), three_pd),
                }
            });
            let exponent = _mm256_set1_epi64x(0x7ff0_0000_0000_0000);
            // Bit c: coordinate c (S j + axis) is not finite.
            let bad = d[..2 * S].iter().enumerate().fold(0u64, |bad, (i, v)| {
                let e = _mm256_and_si256(_mm256_castpd_si256(*v), exponent);
                let m = _mm256_movemask_pd(_mm256_castsi256_pd(_mm256_cmpeq_epi64(e, exponent)));
                bad | (m as u64) << (4 * i)
            });
            let point_bad = any_of_three::<S>(bad, 8);
            let half = |a: __m256d, b: __m256d| {
                _mm256_insertf128_ps::<1>(
                    _mm256_castps128_ps256(_mm256_cvtpd_ps(a)),
                    _mm256_cvtpd_ps(b),
                )
            };
            (
                [
                    half(d[0], d[1]),
                    half(d[2], d[3]),
                    half(d[4], d[5]),
                    half(d[6], d[7]),
                ],
                Some(!point_bad as i32 & 0xff),
            )
        };
        let (x, y, z) = if S == 3 {
            // Blending picks each coordinate's lanes (x of point j is at 3j, so in register
            // j*3/8 at lane j*3%8), a permutation puts them in order.
            let x = _mm256_blend_ps::<0x24>(_mm256_blend_ps::<0x92>(v[0], v[1]), v[2]);
            let y = _mm256_blend_ps::<0x49>(_mm256_blend_ps::<0x24>(v[0], v[1]), v[2]);
            let z = _mm256_blend_ps::<0x92>(_mm256_blend_ps::<0x49>(v[0], v[1]), v[2]);
            (
                _mm256_permutevar8x32_ps(x, px),
                _mm256_permutevar8x32_ps(y, py),
                _mm256_permutevar8x32_ps(z, pz),
            )
        } else {
            // Register i holds rows 2i and 2i + 1, one a 128-bit lane: a 4 x 4 transposition
            // within lanes gives x (then y, z) of points 0, 2, 4, 6 | 1, 3, 5, 7.
            let (t0, t1) = (
                _mm256_unpacklo_ps(v[0], v[1]),
                _mm256_unpackhi_ps(v[0], v[1]),
            );
            let (t2, t3) = (
                _mm256_unpacklo_ps(v[2], v[3]),
                _mm256_unpackhi_ps(v[2], v[3]),
            );
            (
                _mm256_permutevar8x32_ps(_mm256_shuffle_ps::<0x44>(t0, t2), rows4_order),
                _mm256_permutevar8x32_ps(_mm256_shuffle_ps::<0xee>(t0, t2), rows4_order),
                _mm256_permutevar8x32_ps(_mm256_shuffle_ps::<0x44>(t1, t3), rows4_order),
            )
        };
        (x, y, z, finite)
    };
    const FLOOR: i32 = _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC;
    let axis = |o: f32, n: u32, m: f32| {
        (
            _mm256_set1_ps(o),
            _mm256_set1_epi32(n as i32 - 1),
            _mm256_set1_ps(m),
            _mm256_set1_ps(1.0 - m),
        )
    };
    let (ox, wx, mx, mx1) = axis(geo.ox32, geo.width, geo.margin_x);
    let (oy, hy, my, my1) = axis(geo.oy32, geo.height, geo.margin_y);
    let inv = _mm256_set1_ps(geo.inv32);
    let exponent = _mm256_set1_epi32(0x7f80_0000);
    let width = _mm256_set1_epi32(geo.width as i32);
    let sentinel = _mm256_set1_epi32(geo.sentinel as i32);
    let lane_bit = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
    // The f32 operations of `fast_axis` on 8 lanes: (floor as i32, inside, near an edge) with
    // all-ones lanes for true.
    let fast = |v: __m256, o: __m256, n: __m256i, m: __m256, m1: __m256| {
        let q = _mm256_mul_ps(_mm256_sub_ps(v, o), inv);
        let f = _mm256_round_ps::<FLOOR>(q);
        let frac = _mm256_sub_ps(q, f);
        let edge = _mm256_or_ps(
            _mm256_cmp_ps::<_CMP_LT_OQ>(frac, m),
            _mm256_cmp_ps::<_CMP_GT_OQ>(frac, m1),
        );
        // floor(q) in [0, n) exactly when its i32 (i32::MIN for NaN or out of range), read as
        // unsigned, is at most n - 1.
        let i = _mm256_cvttps_epi32(f);
        let inside = _mm256_cmpeq_epi32(_mm256_min_epu32(i, n), i);
        (i, inside, edge)
    };
    let mut nonfinite = 0usize;
    let done = len / 8 * 8;
    let mut p = rows;
    for k in (0..done).step_by(8) {
        let (x, y, z, finite) = load(p);
        // The points a few iterations ahead, in case the hardware prefetcher has not got them.
        prefetch_points(p, 8 * S * size_of::<T>());
        let (ix, in_x, near_x) = fast(x, ox, wx, mx, mx1);
        let (iy, in_y, near_y) = fast(y, oy, hy, my, my1);
        let bad = match finite {
            None => {
                let e = |v: __m256| _mm256_and_si256(_mm256_castps_si256(v), exponent);
                let top = _mm256_max_epu32(_mm256_max_epu32(e(x), e(y)), e(z));
                _mm256_castsi256_ps(_mm256_cmpeq_epi32(top, exponent))
            }
            // All-ones in the lanes of the points that are not finite as given.
            Some(fin) => _mm256_castsi256_ps(_mm256_cmpeq_epi32(
                _mm256_and_si256(_mm256_set1_epi32(fin), lane_bit),
                _mm256_setzero_si256(),
            )),
        };
        let ok = _mm256_andnot_ps(bad, _mm256_castsi256_ps(_mm256_and_si256(in_x, in_y)));
        let cell = _mm256_add_epi32(_mm256_mullo_epi32(iy, width), ix);
        let cell = _mm256_blendv_epi8(sentinel, cell, _mm256_castps_si256(ok));
        let mut near = _mm256_movemask_ps(_mm256_andnot_ps(bad, _mm256_or_ps(near_x, near_y)));
        nonfinite += _mm256_movemask_ps(bad).count_ones() as usize;
        let (cells, zs) = (&mut b.cell[k..k + 8], &mut b.z[k..k + 8]);
        // SAFETY: each slice holds 8 elements of the stored type (bounds-checked above), written
        // unaligned.
        unsafe {
            _mm256_storeu_si256(cells.as_mut_ptr().cast(), cell);
            _mm256_storeu_ps(zs.as_mut_ptr(), z);
        }
        // Near a cell edge (a few points in a thousand): the exact division decides.
        while near != 0 {
            let j = near.trailing_zeros() as usize;
            near &= near - 1;
            // SAFETY: point k + j's x and y are valid for reads (the caller's).
            let (x, y) = unsafe { (*p.add(S * j), *p.add(S * j + 1)) };
            cells[j] = geo.exact_cell(x.to_f64(), y.to_f64());
        }
        p = p.wrapping_add(8 * S);
    }
    Head { done, nonfinite }
}

/// Of `S * points` bits, one a coordinate of points S values apart (bit Sj + axis; with S = 4
/// the fourth column's bit is clear), the `points` bits of the points with any of their three
/// coordinates' bits set: the three are ORed into bit Sj, then bits 0, S, 2S, ... are gathered.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "bmi2")]
#[inline]
fn any_of_three<const S: usize>(bits: u64, points: u32) -> u64 {
    const { assert!(S == 3 || S == 4) };
    debug_assert!((1..=64 / S as u32).contains(&points));
    let every = if S == 3 {
        0x9249_2492_4924_9249u64
    } else {
        0x1111_1111_1111_1111u64
    };
    let mask = every & (u64::MAX >> (64 - S as u32 * points));
    std::arch::x86_64::_pext_u64(bits | bits >> 1 | bits >> 2, mask)
}

/// Where point `j`'s coordinate `c` (0 x, 1 y, 2 z) of 16 interleaved points lies: the lane of
/// the first two vectors' concatenation to pick first, then the lane of (that pick, the third
/// vector) to pick.
#[cfg(target_arch = "x86_64")]
const fn deinterleave(c: usize) -> ([i32; 16], [i32; 16]) {
    let (mut first, mut second) = ([0i32; 16], [0i32; 16]);
    let mut j = 0;
    while j < 16 {
        let g = 3 * j + c;
        if g < 32 {
            first[j] = g as i32;
            second[j] = j as i32;
        } else {
            second[j] = (16 + g - 32) as i32;
        }
        j += 1;
    }
    (first, second)
}

/// [`locate8_avx2`] 16 points at a time in AVX-512 registers, with lane masks, and the same
/// results. Two steps are cheaper: the floor comes from the conversion to i32 rounding down
/// (one instruction instead of a rounding and a truncation; the fraction is q less that
/// integer, and a point too far out for an i32, whose fraction is then meaningless, is outside
/// anyway, at worst re-checked), and only z is tested for finiteness unless some point of the 16
/// is dropped (a non-finite x or y converts to i32::MIN, which is outside), when all three are
/// tested for the report's count. (f64 points: finiteness from the f64 values, as there.)
///
/// Point k is the first three values of row k at `rows`, rows being S values apart: S = 3 for
/// contiguous (N, 3) points, S = 4 for an (N, 4) array's first three columns, whose fourth is
/// skipped by masked loads (never read) and one more shuffle a coordinate.
///
/// # Safety
/// For every point k < `len`, `rows.add(S * k + c)` for c < S (c < 3 when S = 4) must be valid
/// for reads of an initialised `T`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512cd,avx512dq,avx2,bmi2,fma,popcnt")]
unsafe fn locate16_avx512<T: Coord, const S: usize>(
    geo: &Geometry,
    b: &mut Block,
    rows: *const T,
    len: usize,
) -> Head {
    use std::arch::x86_64::*;
    const { assert!(S == 3 || S == 4) };
    // f32 or f64 (a Coord of neither is left to `Geometry::locate`).
    if !hand_vectorised::<T>() {
        return Head::default();
    }
    let f32s = T::as_f32(&[]).is_some();
    // SAFETY: [i32; 16] and __m512i are both 64 plain bytes; every bit pattern is valid.
    let idx = |a: [i32; 16]| unsafe { std::mem::transmute::<[i32; 16], __m512i>(a) };
    // Rows of three: the lanes of coordinate c of 16 points in the first two registers'
    // concatenation, then in (that pick, the third register).
    const X: ([i32; 16], [i32; 16]) = deinterleave(0);
    const Y: ([i32; 16], [i32; 16]) = deinterleave(1);
    const Z: ([i32; 16], [i32; 16]) = deinterleave(2);
    let (x1, x2, y1, y2, z1, z2) = (idx(X.0), idx(X.1), idx(Y.0), idx(Y.1), idx(Z.0), idx(Z.1));
    // Rows of four: x of 8 points then y of 8 points from two registers (4 points each), and z
    // of 8 points (then anything).
    let xy4 = idx(std::array::from_fn(|l| {
        (4 * (l % 8) + l / 8) as i32 % 16 + 16 * ((l % 8) / 4) as i32
    }));
    let z4 = idx(std::array::from_fn(|l| {
        (4 * (l % 8) + 2) as i32 % 16 + 16 * ((l % 8) / 4) as i32
    }));
    // Sixteen points' x, y and z as f32 registers, and, for f64 input, which of the points have
    // three finite coordinates (as in `locate8_avx2`).
    // SAFETY (of each call): `p` is row k of the block, for a sixteen k..k + 16 of points all
    // valid for reads (the caller's).
    let load = |p: *const T| -> (__m512, __m512, __m512, Option<u16>) {
        // The 16 * S coordinates as S f32 registers (rows of four without their fourth column,
        // by masked loads, which do not read it), and for f64, which are not finite.
        let (v, bad): ([__m512; 4], Option<u64>) = if f32s {
            let p = p.cast::<f32>();
            // SAFETY: as above; read unaligned.
            let v = std::array::from_fn(|i| unsafe {
                match (S, i) {
                    (3, 3) => _mm512_setzero_ps(),
                    (3, _) => _mm512_loadu_ps(p.add(16 * i)),
                    _ => _mm512_maskz_loadu_ps(0x7777, p.add(16 * i)),
                }
            });
            (v, None)
        } else {
            let p = p.cast::<f64>();
            // SAFETY: as above; read unaligned.
            let d: [__m512d; 8] = std::array::from_fn(|i| unsafe {
                match (S, i) {
                    (3, 6..) => _mm512_setzero_pd(),
                    (3, _) => _mm512_loadu_pd(p.add(8 * i)),
                    _ => _mm512_maskz_loadu_pd(0x77, p.add(8 * i)),
                }
            });
            // `vfpclasspd` categories: NaN (quiet or signalling) and either infinity.
            const NONFINITE: i32 = 0x01 | 0x08 | 0x10 | 0x80;
            // Bit c: coordinate c (S j + axis) is not finite.
            let bad = d[..2 * S].iter().enumerate().fold(0u64, |bad, (i, v)| {
                bad | (_mm512_fpclass_pd_mask::<NONFINITE>(*v) as u64) << (8 * i)
            });
            let half = |a: __m512d, b: __m512d| {
                _mm512_insertf32x8::<1>(
                    _mm512_castps256_ps512(_mm512_cvtpd_ps(a)),
                    _mm512_cvtpd_ps(b),
                )
            };
            let v = [
                half(d[0], d[1]),
                half(d[2], d[3]),
                half(d[4], d[5]),
                half(d[6], d[7]),
            ];
            (v, Some(bad))
        };
        let (x, y, z) = if S == 3 {
            let pick =
                |i1, i2| _mm512_permutex2var_ps(_mm512_permutex2var_ps(v[0], i1, v[1]), i2, v[2]);
            (pick(x1, x2), pick(y1, y2), pick(z1, z2))
        } else {
            let (lo, hi) = (
                _mm512_permutex2var_ps(v[0], xy4, v[1]),
                _mm512_permutex2var_ps(v[2], xy4, v[3]),
            );
            let (zlo, zhi) = (
                _mm512_permutex2var_ps(v[0], z4, v[1]),
                _mm512_permutex2var_ps(v[2], z4, v[3]),
            );
            (
                _mm512_shuffle_f32x4::<0x44>(lo, hi),
                _mm512_shuffle_f32x4::<0xee>(lo, hi),
                _mm512_shuffle_f32x4::<0x44>(zlo, zhi),
            )
        };
        let fin = bad.map(|bad| !(any_of_three::<S>(bad, 16) as u16));
        (x, y, z, fin)
    };
    const FLOOR: i32 = _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC;
    let axis = |o: f32, n: u32, m: f32| {
        (
            _mm512_set1_ps(o),
            _mm512_set1_epi32(n as i32 - 1),
            _mm512_set1_ps(m),
            _mm512_set1_ps(1.0 - m),
        )
    };
    let (ox, wx, mx, mx1) = axis(geo.ox32, geo.width, geo.margin_x);
    let (oy, hy, my, my1) = axis(geo.oy32, geo.height, geo.margin_y);
    let inv = _mm512_set1_ps(geo.inv32);
    let exponent = _mm512_set1_epi32(0x7f80_0000);
    let width = _mm512_set1_epi32(geo.width as i32);
    let sentinel = _mm512_set1_epi32(geo.sentinel as i32);
    // The f32 operations of `fast_axis` on 16 lanes: (floor as i32, inside, near an edge).
    let fast = |v: __m512, o: __m512, n: __m512i, m: __m512, m1: __m512| {
        let q = _mm512_mul_ps(_mm512_sub_ps(v, o), inv);
        let i = _mm512_cvt_roundps_epi32::<FLOOR>(q);
        let frac = _mm512_sub_ps(q, _mm512_cvtepi32_ps(i));
        let edge =
            _mm512_cmp_ps_mask::<_CMP_LT_OQ>(frac, m) | _mm512_cmp_ps_mask::<_CMP_GT_OQ>(frac, m1);
        (i, _mm512_cmple_epu32_mask(i, n), edge)
    };
    let mut nonfinite = 0usize;
    let done = len / 16 * 16;
    let mut p = rows;
    for k in (0..done).step_by(16) {
        let (x, y, z, finite) = load(p);
        prefetch_points(p, 16 * S * size_of::<T>());
        let (ix, in_x, near_x) = fast(x, ox, wx, mx, mx1);
        let (iy, in_y, near_y) = fast(y, oy, hy, my, my1);
        let e = |v: __m512| _mm512_and_si512(_mm512_castps_si512(v), exponent);
        let (ok, fin) = match finite {
            // A non-finite x or y is outside already (its i32 is i32::MIN); z is checked here.
            None => match in_x & in_y & _mm512_cmpneq_epi32_mask(e(z), exponent) {
                0xffff => (0xffff, 0xffff),
                // Some point is dropped: which are not finite, for the report.
                ok => {
                    let top = _mm512_max_epu32(_mm512_max_epu32(e(x), e(y)), e(z));
                    (ok, _mm512_cmpneq_epi32_mask(top, exponent))
                }
            },
            Some(fin) => (in_x & in_y & fin, fin),
        };
        let cell = _mm512_add_epi32(_mm512_mullo_epi32(iy, width), ix);
        let cell = _mm512_mask_blend_epi32(ok, sentinel, cell);
        let mut near = fin & (near_x | near_y);
        nonfinite += (!fin).count_ones() as usize;
        let (cells, zs) = (&mut b.cell[k..k + 16], &mut b.z[k..k + 16]);
        // SAFETY: each slice holds 16 elements of the stored type (bounds-checked above), written
        // unaligned.
        unsafe {
            _mm512_storeu_si512(cells.as_mut_ptr().cast(), cell);
            _mm512_storeu_ps(zs.as_mut_ptr(), z);
        }
        // Near a cell edge (a few points in a thousand): the exact division decides.
        while near != 0 {
            let j = near.trailing_zeros() as usize;
            near &= near - 1;
            // SAFETY: point k + j's x and y are valid for reads (the caller's).
            let (x, y) = unsafe { (*p.add(S * j), *p.add(S * j + 1)) };
            cells[j] = geo.exact_cell(x.to_f64(), y.to_f64());
        }
        p = p.wrapping_add(16 * S);
    }
    Head { done, nonfinite }
}

/// One block of points: the coordinates rounded to f32, then their cells.
struct Block {
    z: [f32; BLOCK],
    obstacle: [u8; BLOCK],
    cell: [u32; BLOCK],
    /// 1 where the point is near a cell edge (see [`fast_axis`]), else 0.
    near_edge: [u8; BLOCK],
    nonfinite: usize,
    used: usize,
    /// Runs found by [`add_runs_avx2`] or [`add_runs_avx512`], to be added to their cells.
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    runs: Runs,
}

/// Runs of points in one cell, found 8 or 16 points at a time and added afterwards: at most one a
/// point, with a vector's worth of room past the block. (Filled on x86_64 only.)
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
struct Runs {
    /// The cell.
    cell: [u32; BLOCK + 16],
    /// The count (at most 16) below bit [`RUN_FLAGS_SHIFT`], and from it the cell's frame flags
    /// as [`add_to_cell`] sets them (shifted to the cell's place in its byte).
    meta: [u32; BLOCK + 16],
    /// -lowest z and highest z, as [`CellEvidence`](crate::grid::CellEvidence) keeps them.
    neg_lo: [f32; BLOCK + 16],
    hi: [f32; BLOCK + 16],
    len: usize,
}

/// Where a run's frame flags begin in its `meta` word, above its count.
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
const RUN_FLAGS_SHIFT: u32 = 8;

impl Block {
    fn new() -> Box<Self> {
        Box::new(Block {
            z: [0.0; BLOCK],
            obstacle: [0; BLOCK],
            cell: [0; BLOCK],
            near_edge: [0; BLOCK],
            nonfinite: 0,
            used: 0,
            runs: Runs {
                cell: [0; BLOCK + 16],
                meta: [0; BLOCK + 16],
                neg_lo: [0.0; BLOCK + 16],
                hi: [0.0; BLOCK + 16],
                len: 0,
            },
        })
    }
}

/// The grid's geometry, as the hot loop needs it.
#[derive(Clone, Copy)]
struct Geometry {
    ox: f64,
    oy: f64,
    s: f64,
    ox32: f32,
    oy32: f32,
    inv32: f32,
    margin_x: f32,
    margin_y: f32,
    w: f32,
    h: f32,
    width: u32,
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    height: u32,
    sentinel: u32,
}

/// The cell along one axis by the fast f32 path: (index clamped into the grid, whether the
/// point is inside, whether it is so close to a cell edge, or the grid's edge, that only the
/// exact f64 division can tell).
///
/// `margin` is [`edge_margin`]: only points whose fast index lands in [-1, n] can be inside,
/// and for those the f32 error is far below it.
#[inline(always)]
fn fast_axis(x: f32, o: f32, inv: f32, n: f32, margin: f32) -> (u32, bool, bool) {
    let q = (x - o) * inv;
    let f = q.floor();
    let frac = q - f;
    let near = ((frac < margin) | (frac > 1.0 - margin)) & (f >= -1.0) & (f <= n);
    let inside = (f >= 0.0) & (f < n);
    let clamped = f.max(0.0).min(n - 1.0);
    // SAFETY: `clamped` is finite and in [0, n - 1] (max/min drop a NaN), n <= 65536, so it is
    // representable as i32. (A plain `as` cast would not vectorise.)
    let i = unsafe { clamped.to_int_unchecked::<i32>() } as u32;
    (i, inside, near)
}

/// How close to a cell edge, in cells, the fast f32 index must be re-checked exactly along an
/// axis of `n` cells from origin `o`. The f32 quotient differs from the exact one by at most
/// about 2^-22 (|x| + |o|) / s cells (rounding x, o, their difference and the product), and a
/// point whose fast index is in [-1, n] has |x| <= |o| + (n + 2) s; the margin is 2 times the
/// error there, plus 1e-6.
fn edge_margin(o: f64, s: f64, n: usize) -> f32 {
    ((2.0 * o.abs() + (n as f64 + 2.0) * s) / s / 2_097_152.0 + 1e-6) as f32
}

/// `floor(d / s)` by exact f64 division, when it lies in `[0, n)`.
#[inline]
fn exact_axis(d: f64, s: f64, n: f32) -> Option<u32> {
    let q = (d / s).floor();
    (q >= 0.0 && q < n as f64).then_some(q as u32)
}

impl Geometry {
    /// The flat cell of point (x, y) by exact f64 division, or the sentinel outside the grid.
    #[inline]
    fn exact_cell(&self, x: f64, y: f64) -> u32 {
        let cx = exact_axis(x - self.ox, self.s, self.w);
        let cy = exact_axis(y - self.oy, self.s, self.h);
        match (cx, cy) {
            (Some(ix), Some(iy)) => iy * self.width + ix,
            _ => self.sentinel,
        }
    }

    /// Fills `b.cell` for the first `len` points: the flat cell index, or the sentinel for a
    /// dropped point; counts the block's used and non-finite points. `original(k)` gives point
    /// k's (x, y) as given, for the exact check near cell edges. `pc` is not read for the
    /// `head.done` points a hand-vectorised pass located.
    #[inline(always)]
    fn locate<T: Coord, L: Label>(&self, b: &mut Block, pc: &[T], lc: &[L], head: Head) {
        let len = lc.len().min(BLOCK);
        // (Points the hand-vectorised pass located are not read again: `pc` may then be empty.)
        let pc = &pc[..if head.done < len { 3 * len } else { 0 }];
        let original = |k: usize| (pc[3 * k].to_f64(), pc[3 * k + 1].to_f64());
        let Head {
            done,
            mut nonfinite,
        } = head;
        let mut any_near = false;
        let done = done.min(len);
        for (o, l) in b.obstacle[..done].iter_mut().zip(lc) {
            *o = l.bit();
        }
        for k in done..len {
            let (x, y, z) = (pc[3 * k], pc[3 * k + 1], pc[3 * k + 2]);
            let (ix, in_x, near_x) =
                fast_axis(x.to_f32(), self.ox32, self.inv32, self.w, self.margin_x);
            let (iy, in_y, near_y) =
                fast_axis(y.to_f32(), self.oy32, self.inv32, self.h, self.margin_y);
            let fin = x.finite() & y.finite() & z.finite();
            b.cell[k] = if fin & in_x & in_y {
                iy * self.width + ix
            } else {
                self.sentinel
            };
            b.z[k] = z.to_f32();
            b.obstacle[k] = lc[k].bit();
            let near = fin & (near_x | near_y);
            b.near_edge[k] = near as u8;
            any_near |= near;
            nonfinite += !fin as usize;
        }
        if any_near {
            // Eight flags (bytes) a word at a time: near-edge points are a few per thousand.
            // (The hand-vectorised pass re-checked its own `done` points.)
            for (w, chunk) in b.near_edge[done..len].chunks(8).enumerate() {
                let mut bytes = [0u8; 8];
                bytes[..chunk.len()].copy_from_slice(chunk);
                let mut word = u64::from_le_bytes(bytes);
                while word != 0 {
                    let j = word.trailing_zeros() as usize / 8;
                    word &= !(0xff << (8 * j));
                    let k = done + 8 * w + j;
                    let (x, y) = original(k);
                    b.cell[k] = self.exact_cell(x, y);
                }
            }
        }
        let used = b.cell[..len]
            .iter()
            .filter(|&&c| c != self.sentinel)
            .count();
        b.nonfinite = nonfinite;
        b.used = used;
    }
}

/// One call's pass: the grid, its geometry, and the counters.
struct Frame<'g> {
    grid: &'g mut OccupancyGrid,
    geo: Geometry,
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
    fn begin(grid: &'g mut OccupancyGrid, points: usize, bucketing: Bucketing) -> Self {
        let (o, s) = (grid.origin(), grid.cell_size());
        let geo = Geometry {
            ox: o.x,
            oy: o.y,
            s,
            ox32: o.x as f32,
            oy32: o.y as f32,
            inv32: (1.0 / s) as f32,
            margin_x: edge_margin(o.x, s, grid.width()),
            margin_y: edge_margin(o.y, s, grid.height()),
            w: grid.width() as f32,
            h: grid.height() as f32,
            width: grid.width() as u32,
            height: grid.height() as u32,
            sentinel: grid.values().len() as u32,
        };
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
    fn apply(&mut self, isa: Isa, b: &mut Block, len: usize) {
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
        let commit = |i: u32, z_min: f32, z_max: f32, count: u32, obstacle: u8| {
            add_to_cell(evidence, flags, i as usize, count, -z_min, z_max, obstacle);
        };
        match isa {
            Isa::Generic => add_runs(b, len, commit),
            // Scattered points make runs of one, which splitting in registers would not pay for.
            // SAFETY: `Isa::detect` found AVX2 on this CPU (AVX-512 CPUs have it too).
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::Avx512 if spread => unsafe { add_groups_avx2(b, len, commit) },
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => {
                // SAFETY: `Isa::detect` found every feature these two are compiled for (AVX2,
                // BMI2, FMA, POPCNT) on this CPU.
                unsafe {
                    add_runs_avx2(b, len, commit);
                    commit_runs(&b.runs, evidence, flags);
                }
            }
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => {
                // SAFETY: `Isa::detect` found every feature these two are compiled for (AVX-512
                // F, BW, VL, CD and DQ, and AVX2's set) on this CPU.
                unsafe {
                    add_runs_avx512(b, len, commit);
                    commit_runs(&b.runs, evidence, flags);
                }
            }
        }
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
    fn finish(mut self) -> VoxelizeReport {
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

/// Consecutive points in one cell, merged so far.
struct Run {
    cell: u32,
    z_min: f32,
    z_max: f32,
    count: u32,
    obstacle: u8,
}

impl Run {
    #[inline(always)]
    fn new(cell: u32) -> Run {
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
    fn add_group(&mut self, b: &Block, k: usize, commit: &mut impl FnMut(u32, f32, f32, u32, u8)) {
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

/// Adds the first `len` points of `b` through `commit` (cell, lowest z, highest z, points, saw an
/// obstacle). Points go GROUP at a time. A group wholly in the current run's cell (the common
/// case in an organised camera cloud, where neighbouring pixels share a cell) is merged into the
/// run in registers; the run is committed once, when it ends. Any other group's points are
/// committed one by one, with no branch per point (noisy far-field points, whose cells
/// alternate, would mispredict it half the time).
#[inline(always)]
fn add_runs(b: &Block, len: usize, commit: impl FnMut(u32, f32, f32, u32, u8)) {
    add_rest(Run::new(b.cell[0]), b, 0, len, commit);
}

/// Adds points `k..len` of `b` GROUP at a time after `run`, then the last few one by one.
#[inline(always)]
fn add_rest(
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

/// [`add_runs`], with eight points at a time checked against the run's cell in an AVX2 register
/// first: when all eight are in it, their z go into the run's eight-lane bounds, reduced only
/// when the run meets another cell. (For scattered blocks, whose points are runs of one.)
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn add_groups_avx2(b: &Block, len: usize, mut commit: impl FnMut(u32, f32, f32, u32, u8)) {
    use std::arch::x86_64::*;
    let fresh = || {
        (
            _mm256_set1_ps(f32::INFINITY),
            _mm256_set1_ps(f32::NEG_INFINITY),
            0u64,
            0u32,
        )
    };
    // Folds the lanes into the run: lowest and highest z, whether any label byte was set, count.
    let fold = |run: &mut Run, (lo, hi, ob, n): (__m256, __m256, u64, u32)| {
        run.z_min = min(run.z_min, reduce_min8(lo));
        run.z_max = max(run.z_max, reduce_max8(hi));
        run.obstacle |= (ob != 0) as u8;
        run.count += n;
    };
    let mut run = Run::new(b.cell[0]);
    let mut lanes = fresh();
    let mut cell = _mm256_set1_epi32(run.cell as i32);
    let mut k = 0;
    while k + 2 * GROUP <= len {
        // SAFETY: k + 8 <= len <= BLOCK elements of each array, read unaligned.
        let (c, z, ob) = unsafe {
            (
                _mm256_loadu_si256(b.cell.as_ptr().add(k).cast()),
                _mm256_loadu_ps(b.z.as_ptr().add(k)),
                b.obstacle.as_ptr().add(k).cast::<u64>().read_unaligned(),
            )
        };
        if _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(c, cell))) == 0xff {
            lanes = (
                _mm256_min_ps(lanes.0, z),
                _mm256_max_ps(lanes.1, z),
                lanes.2 | ob,
                lanes.3 + 8,
            );
        } else {
            if lanes.3 > 0 {
                fold(&mut run, lanes);
                lanes = fresh();
            }
            run.add_group(b, k, &mut commit);
            run.add_group(b, k + GROUP, &mut commit);
            cell = _mm256_set1_epi32(run.cell as i32);
        }
        k += 2 * GROUP;
    }
    fold(&mut run, lanes);
    add_rest(run, b, k, len, commit);
}

/// [`add_runs_avx512`] on AVX2, eight points at a time: eight points all in the current run's
/// cell go into its eight-lane bounds; any other eight are split into their runs in registers,
/// each lane's run start read from [`RUN_FIRST`] (AVX2 has no per-lane `lzcnt`), the bounds
/// from a three-step segmented scan (each step a lane permutation whose index stays put where
/// the run began less than `d` lanes before), and the last lane of each run compressed into
/// `b.runs` by the permutation [`RUN_ENDS`] gives (AVX2 has no `vpcompressd`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi2,fma,popcnt")]
fn add_runs_avx2(b: &mut Block, len: usize, mut commit: impl FnMut(u32, f32, f32, u32, u8)) {
    use std::arch::x86_64::*;
    // SAFETY: [i32; 8] and __m256i are both 32 plain bytes; every bit pattern is valid.
    let ints = |a: [i32; 8]| unsafe { std::mem::transmute::<[i32; 8], __m256i>(a) };
    let lane = ints(std::array::from_fn(|j| j as i32));
    // Lane j: the bits of lanes 0..=j.
    let upto = ints(std::array::from_fn(|j| ((2u32 << j) - 1) as i32));
    // Lane j: lane j - 1's index (lane 0 its own).
    let back = ints(std::array::from_fn(|j| j.saturating_sub(1) as i32));
    let (seen, saw_obstacle) = (
        _mm256_set1_epi32(SEEN as i32),
        _mm256_set1_epi32(SAW_OBSTACLE as i32),
    );
    let sign = _mm256_set1_epi32(i32::MIN);
    let cell_in_byte = _mm256_set1_epi32(FRAME_CELLS as i32 - 1);
    let (inf, neg_inf) = (
        _mm256_set1_ps(f32::INFINITY),
        _mm256_set1_ps(f32::NEG_INFINITY),
    );
    // Lane j's byte label (0 or 1) as bit j.
    let label_bits = |labels: u64| {
        _mm_movemask_epi8(_mm_slli_epi64::<7>(_mm_cvtsi64_si128(labels as i64))) as u32 & 0xff
    };
    // The run carried from one eight to the next: its cell, its lanes' bounds, count, labels.
    let mut cell = b.cell[0];
    let mut cells = _mm256_set1_epi32(cell as i32);
    let (mut lo, mut hi, mut count, mut obstacle) = (inf, neg_inf, 0u32, 0u64);
    let mut runs = 0usize;
    let mut k = 0;
    while k + 8 <= len {
        // SAFETY: k + 8 <= len <= BLOCK elements of each array, read unaligned.
        let (c, z, labels) = unsafe {
            (
                _mm256_loadu_si256(b.cell.as_ptr().add(k).cast()),
                _mm256_loadu_ps(b.z.as_ptr().add(k)),
                b.obstacle.as_ptr().add(k).cast::<u64>().read_unaligned(),
            )
        };
        let same = _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(c, cells)));
        if same == 0xff {
            lo = _mm256_min_ps(lo, z);
            hi = _mm256_max_ps(hi, z);
            count += 8;
            obstacle |= labels;
            k += 8;
            continue;
        }
        if count > 0 {
            commit(
                cell,
                reduce_min8(lo),
                reduce_max8(hi),
                count,
                (obstacle != 0) as u8,
            );
            (lo, hi, count, obstacle) = (inf, neg_inf, 0, 0);
        }
        // Lane j starts a run when its cell is not lane j - 1's (lane 0 always does).
        let repeats = _mm256_cmpeq_epi32(c, _mm256_permutevar8x32_epi32(c, back));
        let starts = !(_mm256_movemask_ps(_mm256_castsi256_ps(repeats)) as u32) | 1;
        let row = (starts >> 1) as usize & 0x7f;
        // SAFETY: 8 bytes of a [u8; 8] entry, read unaligned.
        let first =
            unsafe { _mm256_cvtepu8_epi32(_mm_loadl_epi64(RUN_FIRST[row].as_ptr().cast())) };
        let before = _mm256_sub_epi32(lane, first);
        let (mut zl, mut zh) = (z, z);
        macro_rules! step {
            ($d:literal) => {
                // Lane j combines with lane j - d where its run began d or more lanes before,
                // else with itself.
                let far = _mm256_cmpgt_epi32(before, _mm256_set1_epi32($d - 1));
                let from = _mm256_sub_epi32(lane, _mm256_and_si256(far, _mm256_set1_epi32($d)));
                zl = _mm256_min_ps(zl, _mm256_permutevar8x32_ps(zl, from));
                zh = _mm256_max_ps(zh, _mm256_permutevar8x32_ps(zh, from));
            };
        }
        step!(1);
        step!(2);
        step!(4);
        // A run's labels: lanes first..=j of the label mask.
        let ob = _mm256_srlv_epi32(
            _mm256_and_si256(_mm256_set1_epi32(label_bits(labels) as i32), upto),
            first,
        );
        // The run's frame flags, shifted to its cell's place in the byte, above its count.
        let flags = _mm256_or_si256(
            seen,
            _mm256_andnot_si256(_mm256_cmpeq_epi32(ob, _mm256_setzero_si256()), saw_obstacle),
        );
        let flags = _mm256_sllv_epi32(flags, _mm256_and_si256(c, cell_in_byte));
        let meta = _mm256_add_epi32(
            _mm256_or_si256(
                before,
                _mm256_slli_epi32::<{ RUN_FLAGS_SHIFT as i32 }>(flags),
            ),
            _mm256_set1_epi32(1),
        );
        let neg_lo = _mm256_castsi256_ps(_mm256_xor_si256(_mm256_castps_si256(zl), sign));
        // Lane j ends a run when lane j + 1 starts one (lane 7 always ends).
        let ends = (starts >> 1) & 0x7f;
        // SAFETY: as above.
        let keep = unsafe {
            _mm256_cvtepu8_epi32(_mm_loadl_epi64(RUN_ENDS[ends as usize].as_ptr().cast()))
        };
        let r = &mut b.runs;
        // SAFETY: runs <= k < BLOCK, and the arrays hold BLOCK + 16 elements: 8 are written
        // from `runs` on.
        unsafe {
            _mm256_storeu_si256(
                r.cell.as_mut_ptr().add(runs).cast(),
                _mm256_permutevar8x32_epi32(c, keep),
            );
            _mm256_storeu_si256(
                r.meta.as_mut_ptr().add(runs).cast(),
                _mm256_permutevar8x32_epi32(meta, keep),
            );
            _mm256_storeu_ps(
                r.neg_lo.as_mut_ptr().add(runs),
                _mm256_permutevar8x32_ps(neg_lo, keep),
            );
            _mm256_storeu_ps(
                r.hi.as_mut_ptr().add(runs),
                _mm256_permutevar8x32_ps(zh, keep),
            );
        }
        runs += ends.count_ones() as usize + 1;
        cell = b.cell[k + 7];
        cells = _mm256_set1_epi32(cell as i32);
        k += 8;
    }
    if count > 0 {
        commit(
            cell,
            reduce_min8(lo),
            reduce_max8(hi),
            count,
            (obstacle != 0) as u8,
        );
    }
    b.runs.len = runs;
    for k in k..len {
        commit(b.cell[k], b.z[k], b.z[k], 1, b.obstacle[k]);
    }
}

/// The lowest of eight lanes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn reduce_min8(v: std::arch::x86_64::__m256) -> f32 {
    use std::arch::x86_64::*;
    let v = _mm_min_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
    let v = _mm_min_ps(v, _mm_movehl_ps(v, v));
    _mm_cvtss_f32(_mm_min_ss(v, _mm_shuffle_ps::<1>(v, v)))
}

/// The highest of eight lanes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn reduce_max8(v: std::arch::x86_64::__m256) -> f32 {
    use std::arch::x86_64::*;
    let v = _mm_max_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
    let v = _mm_max_ps(v, _mm_movehl_ps(v, v));
    _mm_cvtss_f32(_mm_max_ss(v, _mm_shuffle_ps::<1>(v, v)))
}

/// For the run starts of eight lanes (bit j + 1 of the index: lane j + 1 starts a run; lane 0
/// always does), each lane's run start: the highest start at or below it.
#[cfg(target_arch = "x86_64")]
static RUN_FIRST: [[u8; 8]; 128] = {
    let mut table = [[0u8; 8]; 128];
    let mut row = 0;
    while row < 128 {
        let starts = (row << 1) | 1;
        let (mut j, mut first) = (0, 0);
        while j < 8 {
            if starts >> j & 1 == 1 {
                first = j as u8;
            }
            table[row][j] = first;
            j += 1;
        }
        row += 1;
    }
    table
};

/// For the run ends of eight lanes (bit j of the index: lane j ends a run; lane 7 always does),
/// the lanes that end one, in order (then zeros): the permutation that packs them to the front.
#[cfg(target_arch = "x86_64")]
static RUN_ENDS: [[u8; 8]; 128] = {
    let mut table = [[0u8; 8]; 128];
    let mut row = 0;
    while row < 128 {
        let ends = row | 0x80;
        let (mut j, mut at) = (0, 0);
        while j < 8 {
            if ends >> j & 1 == 1 {
                table[row][at] = j as u8;
                at += 1;
            }
            j += 1;
        }
        row += 1;
    }
    table
};

/// [`add_runs`] on AVX-512, 16 points at a time, with no branch on how the points fall except
/// one: sixteen points all in the current run's cell go into its sixteen-lane bounds (reduced
/// when the run meets another cell), as in [`add_groups_avx2`]. Any other sixteen are split into
/// their runs of equal cells in registers: each lane finds its run's first lane (the highest
/// run start at or below it, by `lzcnt`), the runs' lowest and highest z come from a segmented
/// scan (four shift-and-combine steps), their obstacle bits from the label mask shifted to the
/// run's start. The last lane of each run (every run ends at the sixteenth lane at the latest)
/// is compressed into `b.runs`, which is committed at the end of the block.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512cd,avx2,fma,popcnt")]
fn add_runs_avx512(b: &mut Block, len: usize, mut commit: impl FnMut(u32, f32, f32, u32, u8)) {
    use std::arch::x86_64::*;
    // SAFETY: [i32; 16] and __m512i are both 64 plain bytes; every bit pattern is valid.
    let ints = |a: [i32; 16]| unsafe { std::mem::transmute::<[i32; 16], __m512i>(a) };
    let lane = ints(std::array::from_fn(|j| j as i32));
    // Lane j: the bits of lanes 0..=j.
    let upto = ints(std::array::from_fn(|j| ((2u32 << j) - 1) as i32));
    let (all_ones, thirty_one) = (_mm512_set1_epi32(-1), _mm512_set1_epi32(31));
    let (seen, saw_obstacle) = (
        _mm512_set1_epi32(SEEN as i32),
        _mm512_set1_epi32(SAW_OBSTACLE as i32),
    );
    let sign = _mm512_set1_epi32(i32::MIN);
    let cell_in_byte = _mm512_set1_epi32(FRAME_CELLS as i32 - 1);
    let (inf, neg_inf) = (
        _mm512_set1_ps(f32::INFINITY),
        _mm512_set1_ps(f32::NEG_INFINITY),
    );
    // The run carried from one sixteen to the next: its cell, its lanes' bounds, count, labels.
    let mut cell = b.cell[0];
    let mut cells = _mm512_set1_epi32(cell as i32);
    let (mut lo, mut hi, mut count, mut obstacle) = (inf, neg_inf, 0u32, 0u16);
    let mut runs = 0usize;
    let mut k = 0;
    while k + 16 <= len {
        // SAFETY: k + 16 <= len <= BLOCK elements of each array, read unaligned.
        let (c, z, labels) = unsafe {
            (
                _mm512_loadu_si512(b.cell.as_ptr().add(k).cast()),
                _mm512_loadu_ps(b.z.as_ptr().add(k)),
                _mm_loadu_si128(b.obstacle.as_ptr().add(k).cast()),
            )
        };
        let ob = _mm_test_epi8_mask(labels, labels);
        if _mm512_cmpeq_epi32_mask(c, cells) == 0xffff {
            lo = _mm512_min_ps(lo, z);
            hi = _mm512_max_ps(hi, z);
            count += 16;
            obstacle |= ob;
            k += 16;
            continue;
        }
        if count > 0 {
            commit(
                cell,
                _mm512_reduce_min_ps(lo),
                _mm512_reduce_max_ps(hi),
                count,
                (obstacle != 0) as u8,
            );
            (lo, hi, count, obstacle) = (inf, neg_inf, 0, 0);
        }
        // Lane j starts a run when its cell is not lane j - 1's (lane 0 always does).
        let starts = _mm512_cmpneq_epi32_mask(c, _mm512_alignr_epi32::<15>(c, all_ones));
        let first = _mm512_sub_epi32(
            thirty_one,
            _mm512_lzcnt_epi32(_mm512_and_si512(_mm512_set1_epi32(starts as i32), upto)),
        );
        let before = _mm512_sub_epi32(lane, first);
        let (mut zl, mut zh) = (z, z);
        macro_rules! step {
            ($d:literal) => {
                let m = _mm512_cmpge_epi32_mask(before, _mm512_set1_epi32($d));
                let (sl, sh) = (
                    _mm512_castsi512_ps(_mm512_alignr_epi32::<{ 16 - $d }>(
                        _mm512_castps_si512(zl),
                        _mm512_castps_si512(zl),
                    )),
                    _mm512_castsi512_ps(_mm512_alignr_epi32::<{ 16 - $d }>(
                        _mm512_castps_si512(zh),
                        _mm512_castps_si512(zh),
                    )),
                );
                zl = _mm512_mask_min_ps(zl, m, zl, sl);
                zh = _mm512_mask_max_ps(zh, m, zh, sh);
            };
        }
        step!(1);
        step!(2);
        step!(4);
        step!(8);
        // A run's labels: lanes first..=j of the label mask.
        let labels = _mm512_srlv_epi32(_mm512_and_si512(_mm512_set1_epi32(ob as i32), upto), first);
        // The run's frame flags, shifted to its cell's place in the byte, above its count.
        let flags = _mm512_mask_or_epi32(
            seen,
            _mm512_test_epi32_mask(labels, labels),
            seen,
            saw_obstacle,
        );
        let flags = _mm512_sllv_epi32(flags, _mm512_and_si512(c, cell_in_byte));
        let meta = _mm512_add_epi32(
            _mm512_or_si512(before, _mm512_slli_epi32::<RUN_FLAGS_SHIFT>(flags)),
            _mm512_set1_epi32(1),
        );
        let neg_lo = _mm512_castsi512_ps(_mm512_xor_si512(_mm512_castps_si512(zl), sign));
        let ends = (starts >> 1) | 0x8000;
        let r = &mut b.runs;
        // SAFETY: runs <= k < BLOCK, and the arrays hold BLOCK + 16 elements: 16 are written
        // from `runs` on.
        unsafe {
            _mm512_storeu_si512(
                r.cell.as_mut_ptr().add(runs).cast(),
                _mm512_maskz_compress_epi32(ends, c),
            );
            _mm512_storeu_si512(
                r.meta.as_mut_ptr().add(runs).cast(),
                _mm512_maskz_compress_epi32(ends, meta),
            );
            _mm512_storeu_ps(
                r.neg_lo.as_mut_ptr().add(runs),
                _mm512_maskz_compress_ps(ends, neg_lo),
            );
            _mm512_storeu_ps(
                r.hi.as_mut_ptr().add(runs),
                _mm512_maskz_compress_ps(ends, zh),
            );
        }
        runs += ends.count_ones() as usize;
        cell = b.cell[k + 15];
        cells = _mm512_set1_epi32(cell as i32);
        k += 16;
    }
    if count > 0 {
        commit(
            cell,
            _mm512_reduce_min_ps(lo),
            _mm512_reduce_max_ps(hi),
            count,
            (obstacle != 0) as u8,
        );
    }
    b.runs.len = runs;
    for k in k..len {
        commit(b.cell[k], b.z[k], b.z[k], 1, b.obstacle[k]);
    }
}

/// Adds `count` points with z in [-`neg_lo`, `hi`] to cell `i`'s height evidence, and marks the
/// cell seen in this frame, and as having seen an obstacle when `obstacle` is 1.
#[inline(always)]
fn add_to_cell(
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
fn add_evidence(e: &mut CellEvidence, count: u32, neg_lo: f32, hi: f32) {
    e.count = e.count.saturating_add(count);
    (e.neg_z_min, e.z_max) = (max(e.neg_z_min, neg_lo), max(e.z_max, hi));
}

/// Adds the runs [`add_runs_avx2`] or [`add_runs_avx512`] found to their cells, as
/// [`add_to_cell`] does. The split has already worked out, in registers, each run's count and
/// its frame flags' bits in their byte, so a run costs one evidence update and one OR here
/// (compiled for AVX2's instruction set, for VEX encodings beside the vector code).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi2,fma,popcnt")]
fn commit_runs(r: &Runs, evidence: &mut [CellEvidence], flags: &mut [u8]) {
    let n = r.len;
    let runs = r.cell[..n].iter().zip(&r.meta[..n]);
    for ((&i, &meta), (&neg_lo, &hi)) in runs.zip(r.neg_lo[..n].iter().zip(&r.hi[..n])) {
        let (i, count) = (i as usize, meta & ((1 << RUN_FLAGS_SHIFT) - 1));
        add_evidence(&mut evidence[i], count, neg_lo, hi);
        flags[i / FRAME_CELLS] |= (meta >> RUN_FLAGS_SHIFT) as u8;
    }
}

/// The smaller of two z values; maps to one SIMD instruction (unlike `f32::min`, whose NaN rule
/// costs a blend). z is finite for every point that reaches a real cell: only the sentinel ever
/// sees a NaN, and its evidence is never read.
#[inline(always)]
fn min(a: f32, b: f32) -> f32 {
    if a < b {
        a
    } else {
        b
    }
}

/// The larger of two z values (see [`min`]).
#[inline(always)]
fn max(a: f32, b: f32) -> f32 {
    if a > b {
        a
    } else {
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{UpdateRule, FREE, OCCUPIED, UNKNOWN};
    use ndarray::{Array1, Array2};
    use proptest::prelude::*;

    /// The rule written the plain way: exact division, a map of cell -> saw obstacle.
    fn reference(
        grid: &OccupancyGrid,
        points: &[[f64; 3]],
        labels: &[u8],
    ) -> (Vec<u8>, usize, usize, usize) {
        let mut values = grid.values().to_vec();
        let mut seen = std::collections::BTreeMap::new();
        let (mut used, mut outside, mut nonfinite) = (0, 0, 0);
        for (p, &l) in points.iter().zip(labels) {
            if !p.iter().all(|c| c.is_finite()) {
                nonfinite += 1;
                continue;
            }
            let fx = ((p[0] - grid.origin().x) / grid.cell_size()).floor();
            let fy = ((p[1] - grid.origin().y) / grid.cell_size()).floor();
            if fx < 0.0 || fy < 0.0 || fx >= grid.width() as f64 || fy >= grid.height() as f64 {
                outside += 1;
                continue;
            }
            used += 1;
            let i = fy as usize * grid.width() + fx as usize;
            *seen.entry(i).or_insert(false) |= l == 1;
        }
        for (i, obstacle) in seen {
            values[i] = if obstacle { OCCUPIED } else { FREE };
        }
        (values, used, outside, nonfinite)
    }

    fn run(grid: &mut OccupancyGrid, points: &[[f64; 3]], labels: &[u8]) -> VoxelizeReport {
        let flat: Vec<f64> = points.iter().flatten().copied().collect();
        let p = Array2::from_shape_vec((points.len(), 3), flat).unwrap();
        let l = Array1::from_vec(labels.to_vec());
        voxelize(grid, p.view(), l.view()).unwrap()
    }

    fn coord() -> impl Strategy<Value = f64> {
        prop_oneof![
            8 => -3.0f64..15.0,
            // exactly on cell edges (multiples of the cell size)
            3 => (-15i32..75).prop_map(|k| k as f64 * 0.2),
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(-1e300),
            1 => Just(1e300),
        ]
    }

    /// Every instruction-set path this CPU can run.
    fn isas() -> Vec<Isa> {
        #[cfg_attr(not(target_arch = "x86_64"), allow(unused_mut))]
        let mut all = vec![Isa::Generic];
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            if has!("avx2") && has!("bmi2") && has!("fma") && has!("popcnt") {
                all.push(Isa::Avx2);
            }
            if Isa::detect() == Isa::Avx512 {
                all.push(Isa::Avx512);
            }
        }
        all
    }

    /// Heights as the grid keeps them: (z_min, z_max, count) per cell, from the reference rule.
    fn reference_heights(
        grid: &OccupancyGrid,
        points: &[[f64; 3]],
    ) -> Vec<Option<(f32, f32, u32)>> {
        let mut out: Vec<Option<(f32, f32, u32)>> = vec![None; grid.values().len()];
        for p in points.iter().filter(|p| p.iter().all(|c| c.is_finite())) {
            let fx = ((p[0] - grid.origin().x) / grid.cell_size()).floor();
            let fy = ((p[1] - grid.origin().y) / grid.cell_size()).floor();
            if fx < 0.0 || fy < 0.0 || fx >= grid.width() as f64 || fy >= grid.height() as f64 {
                continue;
            }
            let z = p[2] as f32;
            let e = &mut out[fy as usize * grid.width() + fx as usize];
            *e = Some(match *e {
                None => (z, z, 1),
                Some((lo, hi, n)) => (lo.min(z), hi.max(z), n + 1),
            });
        }
        out
    }

    proptest! {
        #[test]
        fn equals_reference(
            frames in prop::collection::vec(
                prop::collection::vec(((coord(), coord(), coord()), 0u8..2), 0..700), 1..4),
            ox in prop_oneof![Just(0.0f64), Just(-1.0), -2.0f64..2.0],
            single in any::<bool>(),
        ) {
            for (isa, bucketing) in isas().into_iter().flat_map(|i| [(i, Bucketing::Auto), (i, Bucketing::Always)]) {
                let mut grid = OccupancyGrid::new(50, 40, 0.2, [ox, -1.0], UpdateRule::Latest).unwrap();
                let mut all_points = Vec::new();
                for frame in &frames {
                    let mut pts: Vec<[f64; 3]> = frame.iter().map(|((x, y, z), _)| [*x, *y, *z]).collect();
                    if single {
                        // f32 input: the rule applies to the f32 values as given.
                        for p in &mut pts {
                            *p = p.map(|c| c as f32 as f64);
                        }
                    }
                    let labels: Vec<u8> = frame.iter().map(|(_, l)| *l).collect();
                    let before = grid.values().to_vec();
                    let (want, used, outside, nonfinite) = reference(&grid, &pts, &labels);
                    let report = if single {
                        let flat: Vec<f32> = pts.iter().flatten().map(|&c| c as f32).collect();
                        let p = Array2::from_shape_vec((pts.len(), 3), flat).unwrap();
                        voxelize_on(isa, bucketing, &mut grid, p.view(), Array1::from_vec(labels.clone()).view()).unwrap()
                    } else {
                        let flat: Vec<f64> = pts.iter().flatten().copied().collect();
                        let p = Array2::from_shape_vec((pts.len(), 3), flat).unwrap();
                        voxelize_on(isa, bucketing, &mut grid, p.view(), Array1::from_vec(labels.clone()).view()).unwrap()
                    };
                    prop_assert_eq!(grid.values(), &want[..], "{:?} {:?}", isa, bucketing);
                    prop_assert_eq!(report.points_used, used);
                    prop_assert_eq!(report.dropped_outside, outside);
                    prop_assert_eq!(report.dropped_nonfinite, nonfinite);
                    let changed: Vec<[i64; 2]> = (0..want.len())
                        .filter(|&i| before[i] != want[i])
                        .map(|i| [(i % 50) as i64, (i / 50) as i64])
                        .collect();
                    prop_assert_eq!(report.changed, changed, "row-major changed cells");
                    all_points.extend(pts);
                }
                let want = reference_heights(&grid, &all_points);
                let got: Vec<_> = (0..want.len()).map(|i| grid.height_evidence(i)).collect();
                prop_assert_eq!(got, want);
            }
        }

        #[test]
        fn runs_equal_reference(
            runs in prop::collection::vec(
                ((0u32..12, 0u32..10), 1usize..24, 0u8..2, prop::collection::vec(-2.0f32..2.0, 24)),
                1..250),
        ) {
            // Runs of points in one cell, as a camera cloud has them, over several blocks: the
            // run-merging paths (eight at a time, four at a time, point by point) all get used.
            let mut pts = Vec::new();
            let mut labels = Vec::new();
            for ((cx, cy), len, label, zs) in &runs {
                for z in &zs[..*len] {
                    pts.push([(*cx as f32 * 0.5 + 0.25) as f64, (*cy as f32 * 0.5 + 0.25) as f64, *z as f64]);
                    labels.push(*label);
                }
            }
            for isa in isas() {
                let mut grid = OccupancyGrid::new(12, 10, 0.5, [0.0, 0.0], UpdateRule::Latest).unwrap();
                let (want, used, _, _) = reference(&grid, &pts, &labels);
                let flat: Vec<f32> = pts.iter().flatten().map(|&c| c as f32).collect();
                let p = Array2::from_shape_vec((pts.len(), 3), flat).unwrap();
                let report = voxelize_on(isa, Bucketing::Auto, &mut grid, p.view(), Array1::from_vec(labels.clone()).view()).unwrap();
                prop_assert_eq!(grid.values(), &want[..], "{:?}", isa);
                prop_assert_eq!(report.points_used, used);
                let heights = reference_heights(&grid, &pts);
                let got: Vec<_> = (0..heights.len()).map(|i| grid.height_evidence(i)).collect();
                prop_assert_eq!(got, heights, "{:?}", isa);
            }
        }

        #[test]
        fn log_odds_equals_reference(
            frames in prop::collection::vec(
                prop::collection::vec(((0.0f64..4.0, 0.0f64..4.0), 0u8..2), 0..200), 1..8),
        ) {
            let rule = UpdateRule::log_odds(0.7, 0.4).unwrap();
            let mut grid = OccupancyGrid::new(4, 4, 1.0, [0.0, 0.0], rule).unwrap();
            let (hit, miss) = ((0.7f32 / 0.3).ln(), (0.4f32 / 0.6).ln());
            let (lo, hi) = ((0.12f32 / 0.88).ln(), (0.97f32 / 0.03).ln());
            let mut l = [0f32; 16];
            let mut want = [UNKNOWN; 16];
            for frame in &frames {
                let mut seen = [None::<bool>; 16];
                for ((x, y), lab) in frame {
                    let i = y.floor() as usize * 4 + x.floor() as usize;
                    seen[i] = Some(seen[i].unwrap_or(false) | (*lab == 1));
                }
                for i in 0..16 {
                    if let Some(obstacle) = seen[i] {
                        l[i] = (l[i] + if obstacle { hit } else { miss }).clamp(lo, hi);
                        want[i] = if l[i] > 0.0 { OCCUPIED } else { FREE };
                    }
                }
                let pts: Vec<[f64; 3]> = frame.iter().map(|((x, y), _)| [*x, *y, 0.0]).collect();
                let labels: Vec<u8> = frame.iter().map(|(_, l)| *l).collect();
                run(&mut grid, &pts, &labels);
                prop_assert_eq!(grid.values(), &want[..]);
            }
        }

        #[test]
        fn strided_equals_contiguous(
            pts in prop::collection::vec((coord(), coord(), coord()), 0..2600),
        ) {
            // Over several blocks: every other column of a wider array (f32), the same points
            // in Fortran order (f64, rows a stride of one apart), rows in reverse (a negative
            // stride), and labels every other element of a longer array.
            let n = pts.len();
            let mut wide = Array2::<f32>::zeros((n, 6));
            let mut columns = Array2::<f64>::zeros((3, n));
            for (k, (x, y, z)) in pts.iter().enumerate() {
                wide[[k, 0]] = *x as f32; wide[[k, 2]] = *y as f32; wide[[k, 4]] = *z as f32;
                columns[[0, k]] = *x; columns[[1, k]] = *y; columns[[2, k]] = *z;
            }
            let labels = Array1::from_iter((0..n).map(|k| (k % 3 == 0) as u8));
            let spread = Array1::from_iter((0..2 * n).map(|k| (k % 6 == 0) as u8));
            let grid = OccupancyGrid::new(50, 40, 0.2, [0.0, 0.0], UpdateRule::Latest).unwrap();
            let strided = wide.slice(ndarray::s![.., ..;2]);
            let fortran = columns.t();
            let reversed = wide.slice(ndarray::s![..;-1, ..;2]);
            let reversed_labels = labels.slice(ndarray::s![..;-1]);
            let (mut a, mut b) = (grid.clone(), grid.clone());
            let ra = voxelize(&mut a, strided, spread.slice(ndarray::s![..;2])).unwrap();
            let rb = voxelize(&mut b, strided.as_standard_layout().view(), labels.view()).unwrap();
            prop_assert_eq!(&ra, &rb);
            prop_assert_eq!(a.values(), b.values());
            let (mut a, mut b) = (grid.clone(), grid.clone());
            let standard = fortran.as_standard_layout().into_owned();
            prop_assert!((n < 2 || fortran.as_slice().is_none()) && standard.as_slice().is_some());
            let ra = voxelize(&mut a, fortran, labels.view()).unwrap();
            let rb = voxelize(&mut b, standard.view(), labels.view()).unwrap();
            prop_assert_eq!(&ra, &rb);
            prop_assert_eq!(a.values(), b.values());
            let (mut a, mut b) = (grid.clone(), grid.clone());
            let ra = voxelize(&mut a, reversed, reversed_labels).unwrap();
            let (rows, rev) = (reversed.as_standard_layout(), reversed_labels.as_standard_layout());
            prop_assert!(rows.as_slice().is_some() && rev.as_slice().is_some());
            let rb = voxelize(&mut b, rows.view(), rev.view()).unwrap();
            prop_assert_eq!(&ra, &rb);
            prop_assert_eq!(a.values(), b.values());
            for i in 0..a.values().len() {
                prop_assert_eq!(a.height_evidence(i), b.height_evidence(i));
            }
            // The first three columns of rows of four (read in place on AVX2 and AVX-512, but
            // for a last short block), f32 and f64, on every instruction set: the fourth column,
            // NaN, must never be read.
            let mut four = Array2::<f64>::from_elem((n, 4), f64::NAN);
            four.slice_mut(ndarray::s![.., ..3]).assign(&columns.t());
            let four32 = four.mapv(|v| v as f32);
            for isa in isas() {
                let (mut a, mut b) = (grid.clone(), grid.clone());
                let view = four.slice(ndarray::s![.., ..3]);
                prop_assert!(n < 2 || view.strides() == [4, 1]);
                let ra = voxelize_on(isa, Bucketing::Auto, &mut a, view, labels.view()).unwrap();
                let rb = voxelize_on(isa, Bucketing::Auto, &mut b, standard.view(), labels.view()).unwrap();
                prop_assert_eq!(&ra, &rb);
                prop_assert_eq!(a.values(), b.values());
                let (mut c, mut d) = (grid.clone(), grid.clone());
                let view = four32.slice(ndarray::s![.., ..3]);
                let contiguous = view.as_standard_layout();
                let rc = voxelize_on(isa, Bucketing::Auto, &mut c, view, labels.view()).unwrap();
                let rd = voxelize_on(isa, Bucketing::Auto, &mut d, contiguous.view(), labels.view()).unwrap();
                prop_assert_eq!(&rc, &rd);
                prop_assert_eq!(c.values(), d.values());
                for i in 0..a.values().len() {
                    prop_assert_eq!(a.height_evidence(i), b.height_evidence(i));
                    prop_assert_eq!(c.height_evidence(i), d.height_evidence(i));
                }
            }
        }
    }

    /// A grid of several buckets; frames of scattered points (which `Auto` queues), of points
    /// crowded into one bucket (more than its queue holds: it is added mid-call), with dropped
    /// points and a run of neighbours among them: values and heights are the rule's.
    #[test]
    fn bucketed_equals_reference_on_large_clouds() {
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let (w, h, s, o) = (600, 600, 0.2, [-3.0, 2.0]);
        let modes = [Bucketing::Auto, Bucketing::Always];
        for (isa, bucketing) in isas().into_iter().flat_map(|i| modes.map(|m| (i, m))) {
            let mut grid = OccupancyGrid::new(w, h, s, o, UpdateRule::Latest).unwrap();
            let mut all_points = Vec::new();
            for (n, rows, y0) in [
                (400_000, 650.0, -4.0),
                (120_000, 20.0, 0.0),
                (370_000, 650.0, -4.0),
            ] {
                let mut pts: Vec<[f64; 3]> = (0..n)
                    .map(|_| {
                        let (x, y) = (next() * 130.0 - 8.0, next() * rows * s + y0);
                        [x + o[0], y + o[1], next() * 4.0 - 1.0].map(|c| c as f32 as f64)
                    })
                    .collect();
                for (k, p) in pts.iter_mut().enumerate().skip(5_000).take(4_000) {
                    *p = [10.0 + k as f64 * 1e-4, 20.0, k as f64 * 1e-3].map(|c| c as f32 as f64);
                }
                pts[77] = [f64::NAN, 1.0, 1.0];
                let labels: Vec<u8> = (0..n).map(|_| (next() < 0.2) as u8).collect();
                let (want, used, outside, nonfinite) = reference(&grid, &pts, &labels);
                let flat: Vec<f32> = pts.iter().flatten().map(|&c| c as f32).collect();
                let p = Array2::from_shape_vec((n, 3), flat).unwrap();
                let l = Array1::from_vec(labels);
                let r = voxelize_on(isa, bucketing, &mut grid, p.view(), l.view()).unwrap();
                assert!(grid.values() == &want[..], "{isa:?} {bucketing:?}");
                assert_eq!((r.points_used, r.dropped_outside), (used, outside));
                assert_eq!(r.dropped_nonfinite, nonfinite);
                all_points.extend(pts);
            }
            let want = reference_heights(&grid, &all_points);
            let got: Vec<_> = (0..want.len()).map(|i| grid.height_evidence(i)).collect();
            assert!(got == want, "{isa:?} {bucketing:?}");
        }
    }

    #[test]
    fn bad_input_leaves_grid_untouched() {
        let mut g = OccupancyGrid::new(10, 10, 1.0, [0.0, 0.0], UpdateRule::Latest).unwrap();
        let p = Array2::<f64>::from_elem((3, 3), 0.5);
        let e = voxelize(&mut g, p.view(), Array1::from_vec(vec![0u8, 1, 2]).view()).unwrap_err();
        assert!(e.to_string().contains("2 at index 2"), "{e}");
        let e = voxelize(&mut g, p.view(), Array1::from_vec(vec![0u8, 1]).view()).unwrap_err();
        assert!(e.to_string().starts_with("labels"), "{e}");
        let p2 = Array2::<f64>::zeros((3, 2));
        assert!(voxelize(&mut g, p2.view(), Array1::from_vec(vec![0u8; 3]).view()).is_err());
        assert!(g.values().iter().all(|&v| v == UNKNOWN));
        assert!(g.height_evidence(0).is_none());
    }

    #[test]
    fn height_evidence_accumulates() {
        let mut g = OccupancyGrid::new(10, 10, 1.0, [0.0, 0.0], UpdateRule::Latest).unwrap();
        run(&mut g, &[[0.5, 0.5, 1.0], [0.5, 0.5, -2.0]], &[0, 0]);
        run(&mut g, &[[0.5, 0.5, 3.0]], &[0]);
        assert_eq!(g.height_evidence(0), Some((-2.0, 3.0, 3)));
    }

    #[test]
    fn latest_frame_wins() {
        let mut g = OccupancyGrid::new(10, 10, 1.0, [0.0, 0.0], UpdateRule::Latest).unwrap();
        let r = run(&mut g, &[[0.5, 0.5, 0.0], [0.5, 0.5, 0.0]], &[0, 1]);
        assert_eq!(g.get(0, 0), Some(OCCUPIED));
        assert_eq!(r.changed, vec![[0, 0]]);
        let r = run(&mut g, &[[0.5, 0.5, 0.0]], &[0]);
        assert_eq!(g.get(0, 0), Some(FREE));
        assert_eq!(r.changed, vec![[0, 0]]);
        let r = run(&mut g, &[[0.5, 0.5, 0.0]], &[0]);
        assert!(r.changed.is_empty());
    }

    #[test]
    fn log_odds_needs_repeated_evidence_to_flip() {
        let rule = UpdateRule::log_odds(0.7, 0.4).unwrap();
        let mut g = OccupancyGrid::new(10, 10, 1.0, [0.0, 0.0], rule).unwrap();
        run(&mut g, &[[0.5, 0.5, 0.0]], &[1]);
        assert_eq!(g.get(0, 0), Some(OCCUPIED)); // +0.85
        run(&mut g, &[[0.5, 0.5, 0.0]], &[0]);
        assert_eq!(g.get(0, 0), Some(OCCUPIED)); // +0.44
        run(&mut g, &[[0.5, 0.5, 0.0]], &[0]);
        assert_eq!(g.get(0, 0), Some(OCCUPIED)); // +0.04
        run(&mut g, &[[0.5, 0.5, 0.0]], &[0]);
        assert_eq!(g.get(0, 0), Some(FREE)); // -0.37
    }

    /// A coordinate type of the caller's own, neither f32 nor f64.
    #[derive(Clone, Copy)]
    struct Metres(f32);
    impl Coord for Metres {
        fn to_f64(self) -> f64 {
            self.0 as f64
        }
        fn to_f32(self) -> f32 {
            self.0
        }
        fn finite(self) -> bool {
            self.0.is_finite()
        }
    }

    /// Points of another `Coord` type take the plain path on every instruction set, contiguous or
    /// as the first three columns of rows of four (which the hand-vectorised kernels read for f32
    /// and f64 only), with the results of f32 points.
    #[test]
    fn other_coordinate_types_equal_f32() {
        let n = 3 * BLOCK + 5;
        let mut four = Array2::<f32>::from_elem((n, 4), f32::NAN);
        for k in 0..n {
            let t = k as f32 * 0.37;
            four[[k, 0]] = 2.0 + (t * 0.9).sin() * 1.5;
            four[[k, 1]] = 2.0 + (t * 0.4).cos() * 1.5;
            four[[k, 2]] = (t * 0.2).sin();
        }
        let labels = Array1::from_iter((0..n).map(|k| (k % 5 == 0) as u8));
        let grid = OccupancyGrid::new(30, 20, 0.2, [0.0, 0.0], UpdateRule::Latest).unwrap();
        let view = four.slice(ndarray::s![.., ..3]);
        let ours = view.mapv(Metres);
        for isa in isas() {
            let (mut a, mut b, mut c) = (grid.clone(), grid.clone(), grid.clone());
            let want = voxelize_on(isa, Bucketing::Auto, &mut a, view, labels.view()).unwrap();
            let got = voxelize_on(isa, Bucketing::Auto, &mut b, ours.view(), labels.view());
            assert_eq!(got.unwrap(), want, "{isa:?}");
            let mut rows = Array2::<Metres>::from_elem((n, 4), Metres(f32::NAN));
            rows.slice_mut(ndarray::s![.., ..3]).assign(&ours);
            let rows = rows.slice(ndarray::s![.., ..3]);
            assert_eq!(rows.strides(), [4, 1]);
            let got = voxelize_on(isa, Bucketing::Auto, &mut c, rows, labels.view());
            assert_eq!(got.unwrap(), want, "{isa:?}, rows of four");
            assert_eq!(b.values(), a.values());
            assert_eq!(c.values(), a.values());
            for i in 0..a.values().len() {
                assert_eq!(b.height_evidence(i), a.height_evidence(i));
                assert_eq!(c.height_evidence(i), a.height_evidence(i));
            }
        }
    }

    #[test]
    fn edge_points_match_division() {
        // 0.1 * 3 / 0.1 is 3.0000000000000004 in f64; x / s must be floored as written.
        let mut g = OccupancyGrid::new(100, 1, 0.1, [0.0, 0.0], UpdateRule::Latest).unwrap();
        let xs: Vec<f64> = (0..100).map(|k| k as f64 * 0.1).collect();
        let pts: Vec<[f64; 3]> = xs.iter().map(|&x| [x, 0.0, 0.0]).collect();
        let labels = vec![1u8; pts.len()];
        let (want, ..) = reference(&g, &pts, &labels);
        run(&mut g, &pts, &labels);
        assert_eq!(g.values(), &want[..]);
    }
}
