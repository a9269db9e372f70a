"""Mask post-processing as in the paper: merge masks while their IoU is at least `tau_iou`,
drop masks smaller than `tau_area`, and number the survivors at their centres.

The thresholds and the first number are arguments (`offroad.config.PerceptionConfig` holds the
pipeline's: the paper's IoU 0.5 and 10000 px). `tau_area` is given for a reference frame of
`REFERENCE_AREA` pixels (1280 x 720, ORFD's size) and scaled with the image's area
(`scaled_area_threshold`), so that the same fraction of the view (1.09 %) is kept on any image.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from offroad.config import PerceptionConfig

REFERENCE_AREA = 1280 * 720  # pixels of the frame the paper's area threshold is given for
_MAX_KEYS = 1 << 24  # the largest (label, column) table postprocess_partition counts into


@functools.lru_cache(maxsize=4)
def _pixel_indices(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Every pixel's column and row as integers, row-major (cached: the same frame size comes
    again and again)."""
    cols = np.tile(np.arange(w, dtype=np.int64), h)
    rows = np.repeat(np.arange(h, dtype=np.int64), w)
    cols.flags.writeable = rows.flags.writeable = False
    return cols, rows


def scaled_area_threshold(
    height: int, width: int, tau_area: float = PerceptionConfig.tau_area
) -> float:
    """The area threshold `tau_area` (pixels of a 1280 x 720 frame; by default the pipeline's,
    the paper's 10000) scaled to a `height` x `width` frame."""
    return tau_area * (height * width) / REFERENCE_AREA


@dataclass(frozen=True)
class Regions:
    """Numbered masks of one image: `masks` (K, H, W) bool, `ids` (K,) the number drawn on
    each (consecutive from the first id), `anchors` (K, 2) int pixel (x, y) where it is drawn
    (the centre of mass, or the mask pixel nearest to it when the centre is outside).

    `parts`, where the masks come at two levels (`offroad.perception.coarse`), gives for each
    mask the ids of the fine masks it is the union of: `(id,)` for a fine mask, two or more
    ids for a coarse one (which then overlaps its parts). None: every mask is fine."""

    masks: np.ndarray
    ids: np.ndarray
    anchors: np.ndarray
    parts: tuple[tuple[int, ...], ...] | None = None

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def coarse(self) -> np.ndarray:
        """(K,) bool: which masks are coarse (unions of two or more fine masks)."""
        if self.parts is None:
            return np.zeros(len(self.ids), bool)
        return np.array([len(p) > 1 for p in self.parts], bool)

    @property
    def fine(self) -> Regions:
        """The fine level alone: these regions without their coarse masks."""
        if self.parts is None:
            return self
        keep = ~self.coarse
        return Regions(self.masks[keep], self.ids[keep], self.anchors[keep])

    def union(self, ids: object) -> np.ndarray:
        """(H, W) bool: the union of the masks numbered `ids`; a ValueError for an id that is
        not drawn."""
        wanted = [int(i) for i in np.asarray(ids, dtype=np.int64).ravel()]
        index = {int(i): k for k, i in enumerate(self.ids)}
        missing = [i for i in wanted if i not in index]
        if missing:
            raise ValueError(f"ids: {missing} not among the drawn ids {sorted(index)}")
        out = np.zeros(self.masks.shape[1:], bool)
        for i in wanted:
            out |= self.masks[index[i]]
        return out


def _check_masks(masks: object, arg: str = "masks") -> np.ndarray:
    if not isinstance(masks, np.ndarray) or masks.dtype != np.bool_:
        raise TypeError(
            f"{arg}: expected a (K, H, W) bool numpy array, got {type(masks).__name__}"
            + (f" of {masks.dtype}" if isinstance(masks, np.ndarray) else "")
        )
    if masks.ndim != 3 or masks.shape[1] < 1 or masks.shape[2] < 1:
        raise ValueError(f"{arg}: expected shape (K, H, W), got {masks.shape}")
    return masks


def merge_by_iou(masks: np.ndarray, tau_iou: float) -> np.ndarray:
    """Merges masks with OR, again and again, while some pair has IoU >= `tau_iou` (the pair
    with the highest IoU first); returns the (K', H, W) result in first-seen order (identical
    masks merge first; empty masks are left out).

    Exact and fast: every pixel's membership (which masks hold it) is a code; the distinct codes
    and their pixel counts give every intersection, and merging ORs columns of the small
    (codes x masks) table instead of images."""
    masks = _check_masks(masks)
    if not (np.isfinite(tau_iou) and 0.0 < tau_iou <= 1.0):
        raise ValueError(f"tau_iou: expected an IoU threshold in (0, 1], got {tau_iou!r}")
    k, h, w = masks.shape
    if k == 0:
        return masks.copy()
    packed = np.packbits(masks.reshape(k, -1), axis=0)  # (ceil(k / 8), P)
    nbytes = -(-packed.shape[0] // 8) * 8
    rows = np.zeros((packed.shape[1], nbytes), np.uint8)
    rows[:, : packed.shape[0]] = packed.T
    # One integer (or a few, for more than 64 masks) per pixel, sorted by np.unique.
    keys = rows.view(np.uint64)
    if keys.shape[1] == 1:
        uniq, inverse, counts = np.unique(keys[:, 0], return_inverse=True, return_counts=True)
        codes = uniq[:, None].view(np.uint8)
    else:
        codes_u, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        codes = np.ascontiguousarray(codes_u).view(np.uint8)
    table = np.unpackbits(codes, axis=1, count=k).astype(bool)  # (U, k): code u lies in mask j
    member = [table[:, j] for j in range(k)]
    # Identical masks, and empty ones.
    seen: dict[bytes, int] = {}
    alive = []
    for j in range(k):
        key = np.packbits(member[j]).tobytes()
        if not member[j].any():
            continue
        if key not in seen:
            seen[key] = j
            alive.append(j)
    # Intersections through BLAS, in float32 while every sum of pixel counts is exact in it.
    exact = np.float32 if h * w < 1 << 24 else np.float64
    weights = counts.astype(exact)
    m = np.array(member, exact)  # (k, U): row j is mask j's membership (dead rows stay)
    inter = (m * weights) @ m.T
    live = np.zeros(k, bool)
    live[alive] = True
    while live.sum() > 1:
        area = np.diag(inter).astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):  # empty rows: set to -1 below
            iou = inter / (area[:, None] + area[None, :] - inter)
        iou[~live] = iou[:, ~live] = -1.0
        np.fill_diagonal(iou, -1.0)
        a, b = np.unravel_index(int(np.argmax(iou)), iou.shape)
        if iou[a, b] < tau_iou:
            break
        a, b = min(a, b), max(a, b)
        member[a] = member[a] | member[b]
        live[b] = False
        # Only the merged mask's row and column change.
        m[a] = member[a]
        inter[a] = inter[:, a] = m @ (m[a] * weights)
    alive = [j for j in alive if live[j]]
    out = np.zeros((len(alive), h * w), bool)
    for n, j in enumerate(alive):
        out[n] = member[j][inverse.ravel()]
    return out.reshape(len(alive), h, w)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """The intersection over union of two (H, W) bool masks (1 when both are empty)."""
    union = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b) / union) if union else 1.0


def anchor(mask: np.ndarray) -> tuple[int, int]:
    """Where to draw a mask's number: its centre of mass (x, y), rounded, or the mask pixel
    nearest to it when the centre is not on the mask."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        raise ValueError("mask: expected a mask with at least one pixel")
    cx, cy = int(round(xs.mean())), int(round(ys.mean()))
    if mask[cy, cx]:
        return cx, cy
    k = int(np.argmin((xs - xs.mean()) ** 2 + (ys - ys.mean()) ** 2))
    return int(xs[k]), int(ys[k])


def postprocess(masks: np.ndarray, tau_iou: float, tau_area: float, first_id: int) -> Regions:
    """The paper's post-processing: merge by IoU (`tau_iou`), drop masks below `tau_area`
    pixels (of this image: see `scaled_area_threshold`), number the rest from `first_id`,
    ordered top to bottom and left to right by anchor (rows of a tenth of the image height)."""
    masks = _check_masks(masks)
    h, w = masks.shape[1:]
    if not (np.isfinite(tau_area) and tau_area >= 0):
        raise ValueError(f"tau_area: expected a non-negative number of pixels, got {tau_area!r}")
    if not isinstance(first_id, int | np.integer) or isinstance(first_id, bool):
        raise TypeError(f"first_id: expected an integer, got {first_id!r}")
    merged = merge_by_iou(masks, tau_iou)
    big = [m for m in merged if m.sum() >= tau_area]
    anchors = [anchor(m) for m in big]
    band = max(1, h // 10)
    order = sorted(range(len(big)), key=lambda k: (anchors[k][1] // band, anchors[k][0]))
    kept = np.array([big[k] for k in order], bool).reshape(len(order), h, w)
    return Regions(
        masks=kept,
        ids=np.arange(first_id, first_id + len(order), dtype=np.int64),
        anchors=np.array([anchors[k] for k in order], np.int64).reshape(len(order), 2),
    )


def postprocess_partition(
    labels: np.ndarray, under: np.ndarray, tau_area: float, first_id: int
) -> Regions:
    """`postprocess` for masks that are segments of one partition: prompt i's mask is
    `labels == under[i]`. Distinct segments never overlap (IoU 0), so merging only joins
    prompts in the same segment (whatever `tau_iou`), and everything is computed from the label
    image: the same `Regions` as `postprocess(labels[None] == under[:, None, None], tau_iou,
    tau_area, first_id)`, much faster."""
    if not isinstance(labels, np.ndarray) or labels.ndim != 2 or labels.dtype.kind not in "iu":
        raise TypeError("labels: expected an (H, W) integer numpy array")
    h, w = labels.shape
    if not (np.isfinite(tau_area) and tau_area >= 0):
        raise ValueError(f"tau_area: expected a non-negative number of pixels, got {tau_area!r}")
    flat = labels.ravel()
    if flat.min() < 0:
        raise ValueError("labels: expected non-negative segment labels")
    n = int(flat.max()) + 1
    # Each segment's pixel count per column and per row (unweighted counts of (label, column)
    # and (label, row) keys), hence its area and the sums of its pixels' x and y, exactly.
    # Labels numbered sparsely (a user's label image) would make those tables too big: then
    # the sums come from weighted counts instead.
    cols, rows = _pixel_indices(h, w)
    area: np.ndarray
    sx: np.ndarray
    sy: np.ndarray
    if n * max(h, w) <= _MAX_KEYS:
        per_col = np.bincount(flat * w + cols, minlength=n * w).reshape(n, w)
        per_row = np.bincount(flat * h + rows, minlength=n * h).reshape(n, h)
        area = per_col.sum(1)
        sx = (per_col @ np.arange(w, dtype=np.int64)).astype(np.float64)
        sy = (per_row @ np.arange(h, dtype=np.int64)).astype(np.float64)
    else:
        area = np.bincount(flat, minlength=n)
        sx = np.bincount(flat, cols.astype(np.float64), n)
        sy = np.bincount(flat, rows.astype(np.float64), n)
    segs = [
        int(s)
        for s in dict.fromkeys(np.asarray(under, np.int64).tolist())
        if area[s] >= max(tau_area, 1)
    ]
    anchors = []
    for s in segs:
        mx, my = sx[s] / area[s], sy[s] / area[s]
        cx, cy = int(round(mx)), int(round(my))
        if labels[cy, cx] == s:
            anchors.append((cx, cy))
        else:
            py, px = np.nonzero(labels == s)
            k = int(np.argmin((px - mx) ** 2 + (py - my) ** 2))
            anchors.append((int(px[k]), int(py[k])))
    band = max(1, h // 10)
    order = sorted(range(len(segs)), key=lambda k: (anchors[k][1] // band, anchors[k][0]))
    masks = np.zeros((len(order), h, w), bool)
    for n_, k in enumerate(order):
        masks[n_] = labels == segs[k]
    return Regions(
        masks=masks,
        ids=np.arange(first_id, first_id + len(order), dtype=np.int64),
        anchors=np.array([anchors[k] for k in order], np.int64).reshape(len(order), 2),
    )
