//! The AVX2 kernels (with BMI2, FMA and POPCNT): points located eight at a time, and a block's
//! points split into runs of one cell eight at a time.

use std::arch::x86_64::__m256;

use super::{any_of_three, hand_vectorised, prefetch_points};
use crate::grid::{CellEvidence, FRAME_CELLS, SAW_OBSTACLE, SEEN};
use crate::voxelize::frame::add_evidence;
use crate::voxelize::geometry::{Geometry, Head};
use crate::voxelize::runs::{add_rest, max, min, Run, Runs, GROUP, RUN_FLAGS_SHIFT};
use crate::voxelize::{Block, Coord, Label, BLOCK};

/// Loads a block of contiguous (N, 3) points and finds its cells: eight at a time by
/// [`locate8`], the last few by [`Geometry::locate`].
#[target_feature(enable = "avx2,bmi2,fma,popcnt")]
pub(super) fn fill_and_locate<T: Coord, L: Label>(
    geo: &Geometry,
    b: &mut Block,
    pc: &[T],
    lc: &[L],
) {
    let len = lc.len().min(BLOCK);
    assert!(pc.len() >= 3 * len, "3 coordinates a point");
    // SAFETY: the 3 * len coordinates of `pc` are valid for reads.
    let head = unsafe { locate8::<T, 3>(geo, b, pc.as_ptr(), len) };
    geo.locate(b, pc, lc, head);
}

/// [`fill_and_locate`] for a whole number of eights of points that are the first three
/// columns of rows of four, read in place from `rows` (row 0 of the block).
///
/// # Safety
/// For every point k < `lc.len()`, `rows.add(4 * k + c)` for c < 3 must be valid for reads of
/// an initialised `T` (the fourth column is never read), and the CPU must have the features it
/// is compiled for (as `Isa::detect` checks for [`Isa::Avx2`](super::Isa::Avx2)).
#[target_feature(enable = "avx2,bmi2,fma,popcnt")]
pub(super) unsafe fn fill_and_locate_rows4<T: Coord, L: Label>(
    geo: &Geometry,
    b: &mut Block,
    rows: *const T,
    lc: &[L],
) {
    let len = lc.len().min(BLOCK);
    assert!(len.is_multiple_of(8), "whole eights");
    // SAFETY: the caller's.
    let head = unsafe { locate8::<T, 4>(geo, b, rows, len) };
    geo.locate::<T, L>(b, &[], lc, head);
}

/// [`Geometry::locate`]'s loop for f32 or f64 points, 8 at a time in AVX2 registers, over the first
/// `len` points (less a remainder of fewer than 8, left to the caller), with the same results (f64
/// points are rounded to f32 as `locate` rounds them, and tested for finiteness as f64, so that a
/// finite value beyond f32's range counts as outside, not as non-finite): the f32 operations of
/// [`fast_axis`](crate::voxelize::geometry::fast_axis), except that no clamping is needed
/// (`vcvttps2dq` is defined for every input, and a point outside gets the sentinel), that the index
/// range is tested on the floor's i32, and that a finite point near a cell edge is re-checked
/// wherever it lies, not only within a cell of the grid (a few more exact divisions, for one test
/// less). Near-edge points are re-checked here.
///
/// Point k is the first three values of row k at `rows`, rows being S values apart: S = 3 for
/// contiguous (N, 3) points, S = 4 for an (N, 4) array's first three columns, whose fourth is
/// skipped by masked loads (never read) and transposed four rows at a time.
///
/// # Safety
/// For every point k < `len`, `rows.add(S * k + c)` for c < S (c < 3 when S = 4) must be valid
/// for reads of an initialised `T`.
#[target_feature(enable = "avx2,bmi2,fma,popcnt")]
pub(super) unsafe fn locate8<T: Coord, const S: usize>(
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

/// [`runs::add_runs`](crate::voxelize::runs::add_runs), with eight points at a time checked against
/// the run's cell in an AVX2 register first: when all eight are in it, their z go into the run's
/// eight-lane bounds, reduced only when the run meets another cell. (For scattered blocks, whose
/// points are runs of one.)
#[target_feature(enable = "avx2")]
pub(super) fn add_groups(b: &Block, len: usize, mut commit: impl FnMut(u32, f32, f32, u32, u8)) {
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

/// [`avx512::add_runs`](super::avx512::add_runs) on AVX2, eight points at a time: eight points all
/// in the current run's cell go into its eight-lane bounds; any other eight are split into their
/// runs in registers, each lane's run start read from [`RUN_FIRST`] (AVX2 has no per-lane `lzcnt`),
/// the bounds from a three-step segmented scan (each step a lane permutation whose index stays put
/// where the run began less than `d` lanes before), and the last lane of each run compressed into
/// `b.runs` by the permutation [`RUN_ENDS`] gives (AVX2 has no `vpcompressd`).
#[target_feature(enable = "avx2,bmi2,fma,popcnt")]
pub(super) fn add_runs(b: &mut Block, len: usize, mut commit: impl FnMut(u32, f32, f32, u32, u8)) {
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
    // Commits the run carried so far, its lanes' height bounds reduced to one.
    macro_rules! commit_carried {
        () => {
            commit(
                cell,
                reduce_min8(lo),
                reduce_max8(hi),
                count,
                (obstacle != 0) as u8,
            )
        };
    }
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
            commit_carried!();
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
        commit_carried!();
    }
    b.runs.len = runs;
    for k in k..len {
        commit(b.cell[k], b.z[k], b.z[k], 1, b.obstacle[k]);
    }
}

/// Adds the runs [`add_runs`] or [`avx512::add_runs`](super::avx512::add_runs) found to their
/// cells, as [`add_to_cell`](crate::voxelize::frame::add_to_cell) does. The split has already
/// worked out, in registers, each run's count and its frame flags' bits in their byte, so a run
/// costs one evidence update and one OR here (compiled for AVX2's instruction set, for VEX
/// encodings beside the vector code).
#[target_feature(enable = "avx2,bmi2,fma,popcnt")]
pub(super) fn commit_runs(r: &Runs, evidence: &mut [CellEvidence], flags: &mut [u8]) {
    let n = r.len;
    let runs = r.cell[..n].iter().zip(&r.meta[..n]);
    for ((&i, &meta), (&neg_lo, &hi)) in runs.zip(r.neg_lo[..n].iter().zip(&r.hi[..n])) {
        let (i, count) = (i as usize, meta & ((1 << RUN_FLAGS_SHIFT) - 1));
        add_evidence(&mut evidence[i], count, neg_lo, hi);
        flags[i / FRAME_CELLS] |= (meta >> RUN_FLAGS_SHIFT) as u8;
    }
}

/// The lowest of eight lanes.
#[target_feature(enable = "avx2")]
fn reduce_min8(v: __m256) -> f32 {
    use std::arch::x86_64::*;
    let v = _mm_min_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
    let v = _mm_min_ps(v, _mm_movehl_ps(v, v));
    _mm_cvtss_f32(_mm_min_ss(v, _mm_shuffle_ps::<1>(v, v)))
}

/// The highest of eight lanes.
#[target_feature(enable = "avx2")]
fn reduce_max8(v: __m256) -> f32 {
    use std::arch::x86_64::*;
    let v = _mm_max_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
    let v = _mm_max_ps(v, _mm_movehl_ps(v, v));
    _mm_cvtss_f32(_mm_max_ss(v, _mm_shuffle_ps::<1>(v, v)))
}

/// For the run starts of eight lanes (bit j + 1 of the index: lane j + 1 starts a run; lane 0
/// always does), each lane's run start: the highest start at or below it.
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
