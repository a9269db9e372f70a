//! The kernels written with intrinsics, per instruction set (`avx2`, `avx512`), beside the plain
//! code in `geometry` and `runs` that they speed up; their dispatch by [`Isa`]; and the raw
//! pointer reads of the input (strided rows gathered, rows of four read in place). The
//! voxeliser's `unsafe` code lives here, each block with the reason it is sound (but for the
//! plain cell rule's f32-to-integer conversion in `geometry::fast_axis`).

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;

use ndarray::ArrayView2;

use super::frame::add_to_cell;
use super::geometry::{Geometry, Head};
use super::runs;
use super::{Block, Coord, Label};
use crate::grid::CellEvidence;

/// Whether `T` is f32 or f64, the types the hand-vectorised kernels read (points of any other
/// `Coord` take the plain path).
#[cfg(target_arch = "x86_64")]
fn hand_vectorised<T: Coord>() -> bool {
    T::as_f32(&[]).is_some() || T::as_f64(&[]).is_some()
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
    /// Whether `apply` splits runs in registers ([`avx2::add_runs`], [`avx512::add_runs`]) on this
    /// instruction set.
    pub(super) fn splits_runs(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::Avx512 => true,
            Isa::Generic => false,
        }
    }

    pub(crate) fn detect() -> Isa {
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

/// Copies rows `rows` of an (N, 3) view with any strides into `out`, x y z after x y z. (By raw
/// strided reads, because ndarray's own iterator over the slice is far slower here. On AVX2 and
/// AVX-512 the first three columns of rows of four are read in place instead, so they are
/// gathered only on other CPUs, and in a last short block.)
pub(super) fn gather_rows<T: Copy>(
    points: ArrayView2<'_, T>,
    rows: std::ops::Range<usize>,
    out: &mut Vec<T>,
) {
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

/// Loads a block from contiguous (N, 3) points and finds its cells, compiled for `isa`.
#[inline(always)]
pub(super) fn fill_and_locate<T: Coord, L: Label>(
    isa: Isa,
    geo: &Geometry,
    b: &mut Block,
    pc: &[T],
    lc: &[L],
) {
    match isa {
        Isa::Generic => geo.locate(b, pc, lc, Head::default()),
        // SAFETY: `Isa::detect` found these features on this CPU.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { avx2::fill_and_locate(geo, b, pc, lc) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { avx512::fill_and_locate(geo, b, pc, lc) },
    }
}

/// Whether `isa` can read `points` in place as the first three columns of rows of four (an
/// (N, 4) XYZI array's `[:, :3]`), a whole block at a time (for views that are not contiguous).
#[cfg(target_arch = "x86_64")]
pub(super) fn reads_rows_of_four<T: Coord>(isa: Isa, points: ArrayView2<'_, T>) -> bool {
    matches!(isa, Isa::Avx512 | Isa::Avx2) && hand_vectorised::<T>() && points.strides() == [4, 1]
}

/// Loads block `start..start + lc.len()` of `points` and finds its cells, compiled for `isa`:
/// points that [`reads_rows_of_four`] accepted, read in place, a whole block of them.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(super) fn fill_and_locate_rows4<T: Coord, L: Label>(
    isa: Isa,
    geo: &Geometry,
    b: &mut Block,
    points: ArrayView2<'_, T>,
    start: usize,
    lc: &[L],
) {
    assert!(points.strides() == [4, 1] && start + lc.len() <= points.nrows());
    // SAFETY: rows start..start + lc.len() of a view with strides (4, 1) (asserted): point k's
    // column c < 3 is the view's element [start + k, c], 4 * k + c past this pointer, valid for
    // reads while the view lives; the CPU has the instruction set (`Isa::detect`).
    unsafe {
        let rows = points.as_ptr().add(4 * start);
        match isa {
            Isa::Avx512 => avx512::fill_and_locate_rows4(geo, b, rows, lc),
            Isa::Avx2 => avx2::fill_and_locate_rows4(geo, b, rows, lc),
            Isa::Generic => unreachable!("rows of four are read in place on AVX2 and AVX-512 only"),
        }
    }
}

/// Adds the first `len` located points of `b` to their cells' evidence and frame flags, by runs
/// of points in one cell, compiled for `isa`; `spread`: the block is scattered, its points runs
/// of one.
#[inline(always)]
#[cfg_attr(not(target_arch = "x86_64"), allow(unused_variables))]
pub(super) fn add_block(
    isa: Isa,
    spread: bool,
    b: &mut Block,
    len: usize,
    evidence: &mut [CellEvidence],
    flags: &mut [u8],
) {
    let commit = |i: u32, z_min: f32, z_max: f32, count: u32, obstacle: u8| {
        add_to_cell(evidence, flags, i as usize, count, -z_min, z_max, obstacle);
    };
    match isa {
        Isa::Generic => runs::add_runs(b, len, commit),
        // Scattered points make runs of one, which splitting in registers would not pay for.
        // SAFETY: `Isa::detect` found AVX2 on this CPU (AVX-512 CPUs have it too).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 | Isa::Avx512 if spread => unsafe { avx2::add_groups(b, len, commit) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => {
            // SAFETY: `Isa::detect` found every feature these two are compiled for (AVX2,
            // BMI2, FMA, POPCNT) on this CPU.
            unsafe {
                avx2::add_runs(b, len, commit);
                avx2::commit_runs(&b.runs, evidence, flags);
            }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            // SAFETY: `Isa::detect` found every feature these two are compiled for (AVX-512
            // F, BW, VL, CD and DQ, and AVX2's set) on this CPU.
            unsafe {
                avx512::add_runs(b, len, commit);
                avx2::commit_runs(&b.runs, evidence, flags);
            }
        }
    }
}

/// How many bytes ahead of the points being located `avx2::locate8` and `avx512::locate16`
/// prefetch them, and no further: lines fetched further ahead wait in L1 through a block's adds
/// and may be evicted before they are read.
#[cfg(target_arch = "x86_64")]
const PREFETCH_AHEAD: usize = 3072;

/// How many bytes ahead `prefetch_points` also asks for f64 points, into L2 only, so that the
/// prefetch into L1 finds them there (f64 points are twice the stream of f32 ones). f32 points
/// gain nothing from it, so they go without.
#[cfg(target_arch = "x86_64")]
const PREFETCH_L2_AHEAD: usize = 16384;

/// Prefetches the points `bytes` from `p` on, [`PREFETCH_AHEAD`] bytes ahead into L1 and, for
/// f64 points, [`PREFETCH_L2_AHEAD`] bytes ahead into L2 (prefetching never faults, whatever
/// the address).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse")]
#[inline]
pub(super) fn prefetch_points<T>(p: *const T, bytes: usize) {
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

/// Of `S * points` bits, one a coordinate of points S values apart (bit Sj + axis; with S = 4
/// the fourth column's bit is clear), the `points` bits of the points with any of their three
/// coordinates' bits set: the three are ORed into bit Sj, then bits 0, S, 2S, ... are gathered.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "bmi2")]
#[inline]
pub(super) fn any_of_three<const S: usize>(bits: u64, points: u32) -> u64 {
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
