"""The reasoners that need no model: `OracleReasoner` (ground truth, with a seeded error model),
`BestUnionReasoner` (the upper bound: the union of masks with the best IoU against the ground
truth) and `HeuristicReasoner` (a baseline from cues a person would use)."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import cv2
import numpy as np

from offroad.vlm.parse import judge
from offroad.vlm.types import Answer, Query


def _answer(query: Query, ids: list[int], model: str, started: float, raw: str) -> Answer:
    if query.single:
        ids = ids[:1]
    failure = judge(ids, query.ids, query.single, query.regions.parts)
    latency = time.perf_counter() - started
    return Answer(
        ids, query.regions.union(ids), raw=raw, model=model, latency=latency, failure=failure
    )


class OracleReasoner:
    """Answers from the query's ground-truth `labels`: a mask is drivable when more than
    `majority` of it is. `error` > 0 stands in for a fallible VLM: each chosen mask is dropped,
    and each other mask added, with that probability (seeded by `seed`; the same queries in the
    same order give the same answers). SNP keeps the drivable mask with the most drivable pixels
    (the one that gives the planner the most room, as a person asked for one mask would),
    choosing among both levels of masks; MNP chooses among the fine masks (a coarse one would
    add nothing to their union), so the coarse level leaves its answers, and the random
    draws behind them, as they were without it."""

    def __init__(self, error: float = 0.0, seed: int = 0, majority: float = 0.5):
        for arg, v in (("error", error), ("majority", majority)):
            if not (np.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"{arg}: expected a fraction in [0, 1], got {v!r}")
        self.error, self.majority = error, majority
        self.rng = np.random.default_rng(seed)
        self.name = "oracle" if error == 0 else f"oracle:{error:g}:{seed}"

    def choose(self, query: Query) -> Answer:
        started = time.perf_counter()
        if query.labels is None:
            raise ValueError("query: the oracle needs the ground-truth labels (query.labels)")
        r = query.regions if query.single else query.regions.fine
        inside = [int((m & query.labels).sum()) for m in r.masks]
        share = [
            (inside[k] / max(1, int(m.sum())), int(i))
            for k, (i, m) in enumerate(zip(r.ids, r.masks, strict=True))
        ]
        chosen = [i for s, i in share if s > self.majority]
        if self.error > 0:
            flips = self.rng.random(len(share)) < self.error
            chosen = [i for (s, i), f in zip(share, flips, strict=True) if (i in chosen) != bool(f)]
        if query.single:
            room = dict(zip((int(i) for i in r.ids), inside, strict=True))
            chosen.sort(key=lambda i: -room[i])
        raw = ", ".join(str(i) for i in chosen)
        return _answer(query, chosen, self.name, started, raw)


@dataclass(frozen=True)
class Overlaps:
    """Masks (K, H, W) against a drivable truth (H, W): each mask's drivable pixels (`inside`)
    and pixels (`area`), the truth's drivable pixels (`truth`), and whether no two masks share
    a pixel (then the IoU of a union follows from these sums alone)."""

    inside: np.ndarray
    area: np.ndarray
    truth: float
    disjoint: bool

    @classmethod
    def of(cls, masks: np.ndarray, drivable: np.ndarray) -> Overlaps:
        flat = masks.reshape(len(masks), -1)
        area = flat.sum(1).astype(np.float64)
        return cls(
            (flat & drivable.ravel()).sum(1).astype(np.float64),
            area,
            float(drivable.sum()),
            bool(area.sum() == flat.any(axis=0).sum()),
        )

    def ratio(self, inside: float, area: float) -> float:
        """The IoU of masks holding `inside` drivable pixels in `area` pixels, no two sharing
        one."""
        union = area + self.truth - inside
        return float(inside / union) if union > 0 else 1.0


@dataclass(frozen=True)
class Atoms:
    """Masks (K, H, W) against a drivable truth (H, W), by atom: the pixels that lie in the
    same masks (the same membership code) form one atom. `table` (U, K) bool says which masks
    hold atom u, `area` (U,) and `inside` (U,) its pixels and drivable pixels, `truth` the
    truth's drivable pixels. The IoU of any union of masks follows from these sums alone, for
    masks that overlap too (a coarse mask and its parts)."""

    table: np.ndarray
    area: np.ndarray
    inside: np.ndarray
    truth: float

    @classmethod
    def of(cls, masks: np.ndarray, drivable: np.ndarray) -> Atoms:
        k = len(masks)
        flat = masks.reshape(k, -1)
        words = -(-k // 64) if k else 1
        codes = np.zeros((words, flat.shape[1]), np.uint64)
        for j in range(k):
            codes[j // 64] |= flat[j].astype(np.uint64) << np.uint64(j % 64)
        if words == 1:  # one integer a pixel: the fast 1-D unique
            uniq1, inverse = np.unique(codes[0], return_inverse=True)
            uniq = uniq1[:, None]
        else:
            uniq, inverse = np.unique(codes.T, axis=0, return_inverse=True)
        inverse = inverse.ravel()
        u = len(uniq)
        bits = (uniq[:, np.arange(k) // 64] >> (np.arange(k) % 64).astype(np.uint64)) & 1
        return cls(
            bits.astype(bool).reshape(u, k),
            np.bincount(inverse, minlength=u).astype(np.float64),
            np.bincount(inverse, drivable.ravel(), u).astype(np.float64),
            float(drivable.sum()),
        )

    def iou(self, rows: list[int]) -> float:
        """The IoU of the union of the masks `rows` with the truth."""
        hit = self.table[:, rows].any(1) if rows else np.zeros(len(self.area), bool)
        inside, area = float(self.inside[hit].sum()), float(self.area[hit].sum())
        union = area + self.truth - inside
        return inside / union if union > 0 else 1.0


def best_single(masks: np.ndarray, drivable: np.ndarray) -> tuple[int, float]:
    """The row of `masks` (K >= 1, H, W) bool with the best IoU with `drivable`, and that IoU
    (the first such row on a tie)."""
    o = Overlaps.of(masks, drivable)
    ious = [o.ratio(i, a) for i, a in zip(o.inside, o.area, strict=True)]
    row = int(np.argmax(ious))
    return row, ious[row]


def best_union(
    masks: np.ndarray, drivable: np.ndarray, disjoint: list[int] | None = None
) -> tuple[list[int], float]:
    """The rows of `masks` (K, H, W) bool whose union has the best IoU with `drivable` (H, W),
    and that IoU. Exact for masks that do not overlap (the classical segmenter's): the best
    union is a prefix of the masks sorted by overlap / outside-area, the optimum of a ratio of
    sums. For overlapping masks (SAM2's, or a coarse level over its parts) it is greedy, and at
    least the best single mask and the exact optimum of the rows `disjoint` (a subset of masks
    known not to overlap: the fine level), when given."""
    k = len(masks)
    if k == 0:
        return [], 0.0 if drivable.any() else 1.0
    o = Overlaps.of(masks, drivable)
    single, single_iou = best_single(masks, drivable)
    best = ([single], single_iou)
    if disjoint is not None and not o.disjoint and 0 < len(disjoint) < k:
        rows, exact = best_union(masks[disjoint], drivable)
        if exact > best[1]:
            best = (sorted(disjoint[j] for j in rows), exact)
    if o.disjoint:
        order = np.argsort(-(o.inside / np.maximum(o.area - o.inside, 1e-9)), kind="stable")
        ci, ca = np.cumsum(o.inside[order]), np.cumsum(o.area[order])
        n = max(range(k), key=lambda j: o.ratio(float(ci[j]), float(ca[j])))
        union_iou = o.ratio(float(ci[n]), float(ca[n]))
        if union_iou > best[1]:
            best = (sorted(int(j) for j in order[: n + 1]), union_iou)
        return best
    atoms = Atoms.of(masks, drivable)
    picked: list[int] = []
    score, left = 0.0, set(range(k))
    while left:
        s, j = max((atoms.iou(picked + [j]), j) for j in left)
        if s <= score:
            break
        score = s
        picked.append(j)
        left.remove(j)
    return (sorted(picked), score) if score > best[1] else best


class BestUnionReasoner:
    """The upper bound of any reasoner on a segmentation: answers with the union of masks whose
    IoU with the query's ground-truth `labels` is best (`best_union`). SNP: the best single
    mask. For evaluations on labelled data; it needs `query.labels`."""

    name = "best-union"

    def choose(self, query: Query) -> Answer:
        started = time.perf_counter()
        if query.labels is None:
            raise ValueError("query: best-union needs the ground-truth labels (query.labels)")
        r = query.regions
        if query.single and len(r):
            rows = [best_single(r.masks, query.labels)[0]]
        else:
            fine = None if r.parts is None else np.flatnonzero(~r.coarse).tolist()
            rows, _ = best_union(r.masks, query.labels, fine)
        chosen = [int(r.ids[j]) for j in rows]
        return _answer(query, chosen, self.name, started, ", ".join(map(str, chosen)))


class HeuristicReasoner:
    """A model-free baseline, named as one: scores each mask by cues a person would use and
    takes those scoring above `threshold` (SNP: the best, among both levels of masks; MNP:
    among the fine masks, as the oracle does, since a coarse one adds nothing to their union).

    - Position: drivable ground touches the lower part of the image and lies below the
      horizon band (the mask's mean row in the lower 60 %; masks touching the bottom edge score
      more).
    - Colour: vegetation (green hue, saturated) and sky (bright, bluish or grey, in the upper
      half) score less; earth tones (brown, grey, tan) more.
    - Texture: smooth masks (low mean gradient magnitude) score more than busy ones (foliage).
    - Geometry, when the query carries the point cloud: a mask whose points are flat (small
      spread of height about a fitted plane) scores more, a rough or tall one less.
    """

    name = "heuristic"

    def __init__(self, threshold: float = 0.5):
        if not (np.isfinite(threshold) and 0.0 <= threshold <= 1.0):
            raise ValueError(f"threshold: expected a score in [0, 1], got {threshold!r}")
        self.threshold = threshold

    def scores(self, query: Query) -> dict[int, float]:
        image = query.image
        h, w = image.shape[:2]
        hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV).astype(np.float64)
        grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float64)
        grad = np.hypot(
            cv2.Sobel(grey, cv2.CV_64F, 1, 0, ksize=3), cv2.Sobel(grey, cv2.CV_64F, 0, 1, ksize=3)
        )
        texture_ref = np.median(grad) + 1e-9
        rows = np.arange(h, dtype=np.float64)[:, None]
        out = {}
        for i, m in zip(query.regions.ids, query.regions.masks, strict=True):
            area = m.sum()
            if area == 0:
                out[int(i)] = 0.0
                continue
            mean_row = float((rows * m).sum() / area) / h
            bottom = float(m[-max(1, h // 20) :].mean())
            position = np.clip((mean_row - 0.4) / 0.4, 0, 1) * 0.7 + min(1.0, 4 * bottom) * 0.3
            hue, sat, val = (float(np.median(hsv[..., c][m])) for c in range(3))
            green = 1.0 if 30 <= hue <= 90 and sat > 60 else 0.0  # OpenCV hue is 0..180
            sky = 1.0 if mean_row < 0.5 and val > 150 and (sat < 60 or 90 <= hue <= 130) else 0.0
            colour = 1.0 - 0.7 * green - 0.9 * sky
            texture = float(np.clip(1.5 - np.mean(grad[m]) / texture_ref / 2.0, 0, 1))
            score = 0.5 * position + 0.3 * colour + 0.2 * texture
            if query.points is not None:
                score = 0.7 * score + 0.3 * self._flatness(query.points, m)
            out[int(i)] = float(np.clip(score, 0, 1))
        return out

    @staticmethod
    def _flatness(points: np.ndarray, mask: np.ndarray) -> float:
        p = points[mask]
        p = p[np.isfinite(p).all(axis=1)]
        if len(p) < 10:
            return 0.5
        a = np.column_stack([p[:, 0], p[:, 1], np.ones(len(p))])
        coef, *_ = np.linalg.lstsq(a, p[:, 2], rcond=None)
        spread = float(np.std(p[:, 2] - a @ coef))
        tilt = float(np.hypot(coef[0], coef[1]))  # slope of the fitted plane
        return float(np.clip(1.0 - spread / 0.3, 0, 1) * np.clip(1.0 - tilt / 0.6, 0, 1))

    def choose(self, query: Query) -> Answer:
        started = time.perf_counter()
        scores = self.scores(query if query.single else replace(query, regions=query.regions.fine))
        ranked = sorted(scores, key=lambda i: -scores[i])
        chosen = [i for i in ranked if scores[i] > self.threshold]
        if query.single and not chosen and ranked:
            chosen = ranked[:1]
        raw = ", ".join(f"{i}:{scores[i]:.2f}" for i in ranked)
        return _answer(query, chosen, self.name, started, raw)
