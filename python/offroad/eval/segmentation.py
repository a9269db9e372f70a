"""Upper bounds on what a perfect reasoner could get from a segmentation: for each frame, the
drivable-area IoU of the best single mask (what a single-number answer can reach), of the best
union of at most 3 masks, and of the best union of any masks, with the number of masks.

For masks that do not overlap (the classical segmenter's fine level), the bounds are exact: the
union's IoU follows from each mask's area and overlap with the ground truth, and the best union
of any size is the best prefix of the masks sorted by overlap / outside-area (the optimum of a
ratio of sums). For overlapping masks (SAM2's, or the coarse level over its parts), unions of
up to 3 are counted exactly by atom, and the any-size bound is greedy (a lower bound on the
true optimum), never below the fine level's exact one. `best_union` (the `best-union`
reasoner's rule) gives it. With two levels, each frame's bounds come for both: all the masks,
and the fine ones alone.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from offroad.config import PerceptionConfig
from offroad.eval.datasets import LABELLED, Frame, open_dataset
from offroad.perception.masks import Regions
from offroad.perception.pipeline import segment_frame
from offroad.perception.segmenters import Segmenter
from offroad.vlm.model_free import Atoms, Overlaps, best_single, best_union


@dataclass(frozen=True)
class Bounds:
    """One frame's bounds over all its numbered masks; `fine`, where the masks come at two
    levels (`Regions.parts`), the same bounds over the fine level alone."""

    single: float
    best3: float
    any_union: float
    masks: int
    fine: Bounds | None = None


def _bounds(masks: np.ndarray, drivable: np.ndarray) -> Bounds:
    k = len(masks)
    if k == 0:
        return Bounds(0.0, 0.0, 0.0, 0)
    o = Overlaps.of(masks, drivable)
    _, single = best_single(masks, drivable)
    best3 = single
    atoms = None if o.disjoint else Atoms.of(masks, drivable)
    for r in (2, 3):
        for combination in itertools.combinations(range(k), r):
            c = list(combination)
            if atoms is None:
                best3 = max(best3, o.ratio(o.inside[c].sum(), o.area[c].sum()))
            else:
                best3 = max(best3, atoms.iou(c))
    _, any_union = best_union(masks, drivable)
    return Bounds(single, best3, max(any_union, best3), k)


def bounds(regions: Regions, drivable: np.ndarray) -> Bounds:
    """The three bounds of one frame's `regions` against its ground truth `drivable`; with a
    coarse level, over all the masks, and (`fine`) over the fine masks alone. Unions of
    overlapping masks are counted by atom (`Atoms`: pixels in the same masks), exactly; the
    any-size bound is then the better of a greedy union of all masks and the exact optimum of
    the fine ones (which do not overlap)."""
    if regions.parts is None:
        return _bounds(regions.masks, drivable)
    level = _bounds(regions.fine.masks, drivable)
    full = _bounds(regions.masks, drivable)
    any_union = max(full.any_union, level.any_union)  # the fine level's is exact
    return Bounds(full.single, full.best3, any_union, full.masks, level)


def evaluate(
    segmenter: Segmenter, frames: Iterable[Frame], config: PerceptionConfig | None = None
) -> list[Bounds]:
    """The bounds of every frame, segmented by `segmenter` with the prompt grid of `config`."""
    return [bounds(segment_frame(segmenter, f.image, config).regions, f.drivable) for f in frames]


def evaluate_datasets(segmenter: Segmenter, root: Path) -> dict[str, list[Bounds]]:
    """`evaluate` on each labelled dataset (ORFD, RUGD, RELLIS-3D, O2DTD) found under `root`
    (as `root/orfd`, `root/rugd`, `root/rellis3d`, `root/o2dtd`), by name."""
    return {
        name: evaluate(segmenter, open_dataset(name, root / name).frames())
        for name in LABELLED
        if (root / name).is_dir()
    }


def mean(rows: list[Bounds]) -> Bounds:
    """The mean of each bound (and of the masks, rounded) over `rows`; `fine`, the mean of
    the fine level's where every row has one."""
    n = max(1, len(rows))
    fine = [r.fine for r in rows if r.fine is not None]
    return Bounds(
        sum(r.single for r in rows) / n,
        sum(r.best3 for r in rows) / n,
        sum(r.any_union for r in rows) / n,
        round(sum(r.masks for r in rows) / n),
        mean(fine) if rows and len(fine) == len(rows) else None,
    )
