"""The classical point-prompt segmenter (the default; no weights): graph-based segmentation
(Felzenszwalb and Huttenlocher 2004, scikit-image's rule, run by the Rust core:
`offroad._planner.felzenszwalb`) of a small copy of the image in CIE Lab, refined in three
steps, and for each prompt the segment under it, brought back to the image's size.

1. Two levels of the same graph segmentation on the same smoothed copy `work_width` pixels wide
   (160 by default): coarse segments (`scale`) that follow large structures (trail, grass, sky,
   tree lines) rather than texture, and finer ones (`fine_scale`).
2. The coarse segments are split along the fine ones, and the pieces merged back, within each
   coarse segment only, by region merging (most similar neighbours first, similarity the Fisher
   distance of their Lab means, sum over the axes of (mean difference)^2 / (sum of variances)):
   pieces below `min_area` of the image (or, in `partition`, with no prompt on them) always
   merge; other pieces while their distance is under `split`, or while there are more than
   `max_segments`. What stays apart are parts of a coarse segment that differ clearly: a
   trail and the bank it leaked into through one weak edge. The result is a refinement of the
   coarse segmentation, so a union of its segments can reach whatever the coarse one can.
3. The boundaries, drawn on the small copy's pixel grid, are refined on a copy `refine_width`
   pixels wide (320 by default): each pixel of a boundary cell (a small pixel with another
   segment among its 8 neighbours) goes to whichever segment of that neighbourhood explains its
   (smoothed) Lab colour best under a Gaussian model (mean and variance per axis).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import scipy.ndimage as ndi

from offroad._planner import felzenszwalb, merge_regions
from offroad.perception.segmenters import check_image, check_points

_VAR_FLOOR = 4.0  # smallest variance (Lab units^2) a segment's colour model may have
_REFINE_SMOOTH = 1.5  # Gaussian sigma (pixels of the refinement copy) before refining


class ClassicalSegmenter:
    """`segment(image, points)`: the graph-based segment under each prompt. `scale` is the
    Felzenszwalb-Huttenlocher threshold of the coarse segments (larger: bigger segments),
    `sigma` the Gaussian smoothing before, `min_size` the smallest coarse segment (pixels of
    the small copy: 300 is 2.1 % of a 160 x 90 copy), `lightness` the weight of Lab's L against
    its colour axes (below 1, shadows split trails less). `fine_scale` and `fine_min_size` make
    the finer segments the coarse ones are split along (`fine_scale=None`: no splitting),
    `split` the Fisher distance under which pieces merge back, `min_area` the smallest piece
    (a fraction of the image, just above the paper's area filter of 1.09 %), `max_segments` a
    cap on how many segments splitting may leave, and `refine_width` the width the boundaries
    are refined at (`None`, or not above `work_width`: no refinement).

    The defaults were chosen on the ORFD and RUGD frames of `../shared/data` by the upper
    bounds of `offroad.eval.segmentation`; `scale`, `sigma`, `min_size` and `lightness` are the
    single-level segmenter's. Splitting and refining raise the any-union bound from ORFD 0.856,
    RUGD 0.904, RELLIS-3D 0.52 to 0.888, 0.926, 0.66 (best 3: 0.856, 0.706, 0.50 to 0.888,
    0.706, 0.56; masks a frame 9.7, 14.3, 13 to 11.0, 15.2, 18, at most 23), no frame losing
    more than 0.01. `fine_scale` sits in the middle of a plateau: 1500 to 3500 with `split` 3
    to 6 all give ORFD 0.88-0.89 and RUGD 0.93 (1000 and 4000: ORFD 0.86)."""

    name = "classical"

    def __init__(
        self,
        work_width: int = 160,
        scale: float = 8000.0,
        sigma: float = 1.2,
        min_size: int = 300,
        lightness: float = 0.7,
        fine_scale: float | None = 2500.0,
        fine_min_size: int = 50,
        split: float = 4.0,
        min_area: float = 0.0115,
        max_segments: int = 24,
        refine_width: int | None = 320,
    ):
        if not isinstance(work_width, int) or work_width < 16:
            raise ValueError(f"work_width: expected at least 16 pixels, got {work_width!r}")
        for arg, v in (("scale", scale), ("sigma", sigma), ("split", split)):
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{arg}: expected a non-negative number, got {v!r}")
        if fine_scale is not None and not (np.isfinite(fine_scale) and fine_scale >= 0):
            raise ValueError(
                f"fine_scale: expected a non-negative number or None, got {fine_scale!r}"
            )
        for arg, n in (("min_size", min_size), ("fine_min_size", fine_min_size)):
            if not isinstance(n, int) or n < 1:
                raise ValueError(f"{arg}: expected a positive number of pixels, got {n!r}")
        if not (np.isfinite(lightness) and lightness >= 0):
            raise ValueError(f"lightness: expected a non-negative weight, got {lightness!r}")
        if not (np.isfinite(min_area) and 0 <= min_area < 1):
            raise ValueError(
                f"min_area: expected a fraction of the image in [0, 1), got {min_area!r}"
            )
        if not isinstance(max_segments, int) or max_segments < 1:
            raise ValueError(f"max_segments: expected a positive number, got {max_segments!r}")
        if refine_width is not None and (not isinstance(refine_width, int) or refine_width < 1):
            raise ValueError(
                f"refine_width: expected a positive width or None, got {refine_width!r}"
            )
        self.work_width, self.scale, self.sigma, self.min_size = work_width, scale, sigma, min_size
        self.lightness = lightness
        self.fine_scale, self.fine_min_size, self.split = fine_scale, fine_min_size, split
        self.min_area, self.max_segments, self.refine_width = min_area, max_segments, refine_width
        self.encoder_passes = 0

    def labels(self, image: np.ndarray) -> np.ndarray:
        """(H, W) int32 segment labels of the whole image (at its own size)."""
        return self._labels(check_image(image), None)[0]

    def partition(self, image: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The segment labels (H, W) and the label under each prompt (N,): prompt i's mask is
        `labels == under[i]` (what `segment` returns, without making N full-size masks). Pieces
        of a split segment with no prompt on them merge into a neighbour that has one, so no
        part of a prompted segment is lost to the prompts missing it."""
        labels, under, _ = self.partition_small(image, points)
        return labels, under

    def partition_small(
        self, image: np.ndarray, points: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`partition`, and the small RGB copy it segmented ((h, w, 3) uint8, the image shrunk
        with INTER_AREA to `work_width` pixels wide), which the coarse level measures on too
        (`offroad.perception.coarse.add_coarse`) instead of shrinking the image again."""
        image = check_image(image)
        p = check_points(points, image)
        px, py = np.round(p[:, 0]).astype(int), np.round(p[:, 1]).astype(int)
        labels, small = self._labels(image, (px, py))
        return labels, labels[py, px], small

    def segment(self, image: np.ndarray, points: np.ndarray) -> np.ndarray:
        labels, under = self.partition(image, points)
        return labels[None, :, :] == under[:, None, None]

    # --- the steps ----------------------------------------------------------------------

    def _small(self, image: np.ndarray, width: int) -> np.ndarray:
        """`image` shrunk (INTER_AREA) to at most `width` pixels wide, its aspect kept."""
        h, w = image.shape[:2]
        ww = min(w, width)
        wh = max(1, round(h * ww / w))
        return cv2.resize(image, (ww, wh), interpolation=cv2.INTER_AREA)

    def _lab(self, small: np.ndarray) -> np.ndarray:
        """The RGB copy `small` in CIE Lab, float64, L weighted by `lightness`."""
        lab = cv2.cvtColor(small, cv2.COLOR_RGB2LAB).astype(np.float64)
        lab[..., 0] *= self.lightness
        return lab

    def _labels(
        self, image: np.ndarray, prompts: tuple[np.ndarray, np.ndarray] | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The full-size labels, and the small RGB copy they were segmented on."""
        h, w = image.shape[:2]
        small = self._small(image, self.work_width)
        lab = self._lab(small)
        wh, ww = lab.shape[:2]
        # The same smoothing felzenszwalb(sigma=...) applies, done once for both levels.
        smooth = ndi.gaussian_filter(lab, sigma=[self.sigma, self.sigma, 0])
        seg = felzenszwalb(smooth, self.scale, self.min_size)
        self.encoder_passes += 1
        if self.fine_scale is not None:
            fine = felzenszwalb(smooth, self.fine_scale, self.fine_min_size)
            seeds = None
            if prompts is not None:
                # The small pixel each prompt's full-size pixel is upsampled from.
                sx = np.minimum(prompts[0] * ww // w, ww - 1)
                sy = np.minimum(prompts[1] * wh // h, wh - 1)
                seeds = (sy, sx)
            seg = split_and_merge(
                seg, fine, lab, self.min_area * ww * wh, self.split, self.max_segments, seeds
            )
        seg = seg.astype(np.int32)
        if self.refine_width is not None and self.refine_width > ww and w > ww:
            seg = refine_boundaries(seg, lab, self._lab(self._small(image, self.refine_width)))
        return cv2.resize(seg, (w, h), interpolation=cv2.INTER_NEAREST), small


def _pairs(seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 8-connected neighbour pairs (a, b) of a label image, every pixel pair once."""
    a = [seg[:, :-1], seg[:-1, :], seg[:-1, :-1], seg[:-1, 1:]]
    b = [seg[:, 1:], seg[1:, :], seg[1:, 1:], seg[1:, :-1]]
    return np.concatenate([x.ravel() for x in a]), np.concatenate([x.ravel() for x in b])


@dataclass(frozen=True)
class Pieces:
    """The coarse segments split along the fine ones: each pixel's `piece` (H, W), and per
    piece its pixel count, feature sums and sums of squares ((N,), (N, D), (N, D) float64),
    whether it may stay unmerged for its seeds (`seeded`, (N,) bool), and the neighbouring
    pairs within one coarse segment ((M, 2) int64, each once, lower first)."""

    piece: np.ndarray
    counts: np.ndarray
    sums: np.ndarray
    squares: np.ndarray
    seeded: np.ndarray
    pairs: np.ndarray


def pieces(
    coarse: np.ndarray,
    fine: np.ndarray,
    feat: np.ndarray,
    seeds: tuple[np.ndarray, np.ndarray] | None = None,
) -> Pieces:
    """The `Pieces` of `coarse` split along `fine`, with the `feat` statistics; with `seeds`
    (rows, columns), a piece no seed falls on, in a coarse segment some seed falls on, is not
    `seeded`."""
    h, w = coarse.shape
    nf = int(fine.max()) + 1
    _, piece = np.unique(coarse.astype(np.int64) * nf + fine, return_inverse=True)
    piece = piece.reshape(h, w)
    n = int(piece.max()) + 1
    flat = piece.ravel()
    group = np.zeros(n, np.int64)
    group[flat] = coarse.ravel()
    cnt = np.bincount(flat, minlength=n).astype(np.float64)
    d = feat.shape[2]
    sums = np.stack([np.bincount(flat, feat[..., k].ravel(), n) for k in range(d)], 1)
    sqs = np.stack([np.bincount(flat, feat[..., k].ravel() ** 2, n) for k in range(d)], 1)
    a, b = _pairs(piece)
    keep = (a != b) & (group[a] == group[b])
    lo, hi = np.minimum(a[keep], b[keep]), np.maximum(a[keep], b[keep])
    keys = np.unique(lo * n + hi)
    pairs = np.column_stack([keys // n, keys % n]).astype(np.int64)
    seeded = np.ones(n, bool)
    if seeds is not None:
        hit = np.zeros(n, bool)
        hit[piece[seeds]] = True
        live = np.zeros(int(group.max()) + 1, bool)
        live[group[hit]] = True
        # Pieces of coarse segments no seed falls on are dropped anyway: leave them be.
        seeded = hit | ~live[group]
    f64 = np.float64
    return Pieces(piece, cnt, sums.astype(f64), sqs.astype(f64), seeded, pairs)


def split_and_merge(
    coarse: np.ndarray,
    fine: np.ndarray,
    feat: np.ndarray,
    min_area: float,
    split: float,
    max_segments: int,
    seeds: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Splits the `coarse` segments along the `fine` ones and merges the pieces back, within
    each coarse segment, most similar neighbours first (Fisher distance of their `feat` means):
    pieces under `min_area` pixels always (and, with `seeds` (rows, columns), pieces no seed
    falls on, in coarse segments some seed falls on), others while their distance is under
    `split` or while more than `max_segments` pieces are left. Returns consecutive labels
    (0..K-1) of the same shape."""
    p = pieces(coarse, fine, feat, seeds)
    # The merging loop (a priority queue, one pair at a time) runs in the Rust core.
    root = merge_regions(
        p.counts, p.sums, p.squares, p.seeded, p.pairs, min_area, split, max_segments, _VAR_FLOOR
    )
    _, out = np.unique(root, return_inverse=True)
    return out.reshape(-1)[p.piece]


def refine_boundaries(seg: np.ndarray, lab: np.ndarray, big: np.ndarray) -> np.ndarray:
    """`seg` (labels of the small copy `lab`) brought to the size of the larger copy `big`
    (same image, Lab, `(H', W', 3)`), each pixel of a boundary cell given to the segment of the
    cell's 3 x 3 neighbourhood whose Gaussian colour model (from `lab`) fits its smoothed
    colour best; the other pixels keep their cell's label (nearest upsampling)."""
    wh, ww = seg.shape
    rh, rw = big.shape[:2]
    n = int(seg.max()) + 1
    d = lab.shape[2]
    flat = seg.ravel()
    values = lab.reshape(-1, d)
    cnt = np.maximum(np.bincount(flat, minlength=n), 1).astype(np.float64)[:, None]
    mean = np.stack([np.bincount(flat, values[:, k], n) for k in range(d)], 1) / cnt
    sq = np.stack([np.bincount(flat, values[:, k] ** 2, n) for k in range(d)], 1) / cnt
    var = np.maximum(sq - mean**2, _VAR_FLOOR)
    out = cv2.resize(seg, (rw, rh), interpolation=cv2.INTER_NEAREST).ravel()
    pad = np.pad(seg, 1, mode="edge")
    cands = np.stack(
        [pad[dy : dy + wh, dx : dx + ww].ravel() for dy in range(3) for dx in range(3)]
    )
    border = (cands != flat[None]).any(0)
    nb = int(border.sum())
    if nb == 0:
        return out.reshape(rh, rw)
    # Each pixel of the larger copy: the boundary cell it is upsampled from (nearest), or -1.
    cell = np.full(wh * ww, -1, np.int32)
    cell[border] = np.arange(nb, dtype=np.int32)
    cell = cv2.resize(cell.reshape(wh, ww), (rw, rh), interpolation=cv2.INTER_NEAREST).ravel()
    idx = np.flatnonzero(cell >= 0)
    c = cands[:, border][:, cell[idx]]  # (9, M): the candidate labels of each pixel
    x = cv2.GaussianBlur(big.astype(np.float32), (0, 0), _REFINE_SMOOTH).reshape(-1, d)[idx]
    # Every label's cost (sum of squared z-scores plus log-variances) at every pixel, from the
    # expanded square: two small matrix products instead of 9 gathers.
    mu, iv = mean.astype(np.float32), (1.0 / var).astype(np.float32)
    const = (mu**2 * iv).sum(1) + np.log(var).sum(1).astype(np.float32)
    cost = (x * x) @ iv.T - 2.0 * (x @ (mu * iv).T) + const[None]  # (M, n)
    m = np.arange(len(idx))
    out[idx] = c[np.argmin(cost[m[None], c], 0), m]
    return out.reshape(rh, rw)
