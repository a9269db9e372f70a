//! The AVX-512 kernels (F, BW, VL, CD and DQ, beside AVX2's set): points located sixteen at a
//! time, and a block's points split into runs of one cell sixteen at a time.

use super::{any_of_three, hand_vectorised, prefetch_points};
use crate::grid::{FRAME_CELLS, SAW_OBSTACLE, SEEN};
use crate::voxelize::geometry::{Geometry, Head};
use crate::voxelize::runs::RUN_FLAGS_SHIFT;
use crate::voxelize::{Block, Coord, Label, BLOCK};

/// Loads a block of contiguous (N, 3) points and finds its cells: sixteen at a time by
/// [`locate16`], the last few by [`Geometry::locate`].
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512cd,avx512dq,avx2,bmi2,fma,popcnt")]
pub(super) fn fill_and_locate<T: Coord, L: Label>(
    geo: &Geometry,
    b: &mut Block,
    pc: &[T],
    lc: &[L],
) {
    let len = lc.len().min(BLOCK);
    assert!(pc.len() >= 3 * len, "3 coordinates a point");
    // SAFETY: the 3 * len coordinates of `pc` are valid for reads.
    let head = unsafe { locate16::<T, 3>(geo, b, pc.as_ptr(), len) };
    geo.locate(b, pc, lc, head);
}

/// [`fill_and_locate`] for a whole number of sixteens of points that are the first
/// three columns of rows of four, read in place from `rows` (row 0 of the block).
///
/// # Safety
/// For every point k < `lc.len()`, `rows.add(4 * k + c)` for c < 3 must be valid for reads of
/// an initialised `T` (the fourth column is never read), and the CPU must have the features it
/// is compiled for (as `Isa::detect` checks for [`Isa::Avx512`](super::Isa::Avx512)).
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512cd,avx512dq,avx2,bmi2,fma,popcnt")]
pub(super) unsafe fn fill_and_locate_rows4<T: Coord, L: Label>(
    geo: &Geometry,
    b: &mut Block,
    rows: *const T,
    lc: &[L],
) {
    let len = lc.len().min(BLOCK);
    assert!(len.is_multiple_of(16), "whole sixteens");
    // SAFETY: the caller's.
    let head = unsafe { locate16::<T, 4>(geo, b, rows, len) };
    geo.locate::<T, L>(b, &[], lc, head);
}

/// Where point `j`'s coordinate `c` (0 x, 1 y, 2 z) of 16 interleaved points lies: the lane of
/// the first two vectors' concatenation to pick first, then the lane of (that pick, the third
/// vector) to pick.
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

/// [`avx2::locate8`](super::avx2::locate8) 16 points at a time in AVX-512 registers, with lane
/// masks, and the same results. Two steps are cheaper: the floor comes from the conversion to i32
/// rounding down (one instruction instead of a rounding and a truncation; the fraction is q less
/// that integer, and a point too far out for an i32, whose fraction is then meaningless, is outside
/// anyway, at worst re-checked), and only z is tested for finiteness unless some point of the 16 is
/// dropped (a non-finite x or y converts to i32::MIN, which is outside), when all three are tested
/// for the report's count. (f64 points: finiteness from the f64 values, as there.)
///
/// Point k is the first three values of row k at `rows`, rows being S values apart: S = 3 for
/// contiguous (N, 3) points, S = 4 for an (N, 4) array's first three columns, whose fourth is
/// skipped by masked loads (never read) and one more shuffle a coordinate.
///
/// # Safety
/// For every point k < `len`, `rows.add(S * k + c)` for c < S (c < 3 when S = 4) must be valid
/// for reads of an initialised `T`.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512cd,avx512dq,avx2,bmi2,fma,popcnt")]
unsafe fn locate16<T: Coord, const S: usize>(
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
    // three finite coordinates (as in `avx2::locate8`).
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

/// [`runs::add_runs`](crate::voxelize::runs::add_runs) on AVX-512, 16 points at a time, with no
/// branch on how the points fall except one: sixteen points all in the current run's cell go into
/// its sixteen-lane bounds (reduced when the run meets another cell), as in
/// [`avx2::add_groups`](super::avx2::add_groups). Any other sixteen are split into their runs of
/// equal cells in registers: each lane finds its run's first lane (the highest run start at or
/// below it, by `lzcnt`), the runs' lowest and highest z come from a segmented scan (four
/// shift-and-combine steps), their obstacle bits from the label mask shifted to the run's start.
/// The last lane of each run (every run ends at the sixteenth lane at the latest) is compressed
/// into `b.runs`, which is committed at the end of the block.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512cd,avx2,fma,popcnt")]
pub(super) fn add_runs(b: &mut Block, len: usize, mut commit: impl FnMut(u32, f32, f32, u32, u8)) {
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
    // Commits the run carried so far, its lanes' height bounds reduced to one.
    macro_rules! commit_carried {
        () => {
            commit(
                cell,
                _mm512_reduce_min_ps(lo),
                _mm512_reduce_max_ps(hi),
                count,
                (obstacle != 0) as u8,
            )
        };
    }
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
            commit_carried!();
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
        commit_carried!();
    }
    b.runs.len = runs;
    for k in k..len {
        commit(b.cell[k], b.z[k], b.z[k], 1, b.obstacle[k]);
    }
}
