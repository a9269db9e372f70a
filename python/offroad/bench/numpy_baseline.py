"""The "latest" occupancy rule in plain numpy, written three ways, as a baseline for `voxelize`.

Each variant takes the flat (H*W,) uint8 cell values and one frame, and returns the new values,
the changed cells (M, 2) int64 (ix, iy) in row-major order, and the report's counts: the same
results as `offroad.planner.voxelize` on a "latest" grid. All arithmetic is float64, exactly as
the rule is defined (float32 would move points that lie near cell edges). Unlike `voxelize`,
none of them checks the labels (0/1) or keeps per-cell height statistics; `truncate`
reads uint8 labels as bool.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Geometry:
    """The grid's shape and placement."""

    width: int
    height: int
    cell_size: float
    ox: float
    oy: float


@dataclass(frozen=True)
class Result:
    """One frame's outcome, as `VoxelizeReport` and the grid would hold it."""

    values: np.ndarray
    changed: np.ndarray
    points_used: int
    dropped_outside: int
    dropped_nonfinite: int
    cells_observed: int


def _finish(
    values: np.ndarray,
    seen: np.ndarray,
    obstacle: np.ndarray,
    geo: Geometry,
    used: int,
    n_points: int,
    nonfinite: int,
) -> Result:
    new = np.where(seen > 0, (obstacle > 0).view(np.uint8), values)
    flat = np.flatnonzero(new != values)
    changed = np.empty((len(flat), 2), np.int64)
    changed[:, 1], changed[:, 0] = np.divmod(flat, geo.width)
    return Result(
        new, changed, used, n_points - used - nonfinite, nonfinite, int(np.count_nonzero(seen))
    )


def stacked(values: np.ndarray, points: np.ndarray, labels: np.ndarray, geo: Geometry) -> Result:
    """(N, 2) float64 cell coordinates at once, boolean-compacted flat indices, two bincounts."""
    n = geo.width * geo.height
    with np.errstate(invalid="ignore", over="ignore"):
        finite = np.isfinite(points).all(axis=1)
        f = np.floor((points[:, :2].astype(np.float64) - (geo.ox, geo.oy)) / geo.cell_size)
    inside = finite & (f[:, 0] >= 0) & (f[:, 0] < geo.width) & (f[:, 1] >= 0)
    inside &= f[:, 1] < geo.height
    fi = f[inside]
    flat = (fi[:, 1] * geo.width + fi[:, 0]).astype(np.intp)
    seen = np.bincount(flat, minlength=n)
    obstacle = np.bincount(flat[labels[inside] != 0], minlength=n)
    nonfinite = len(points) - int(np.count_nonzero(finite))
    return _finish(values, seen, obstacle, geo, len(flat), len(points), nonfinite)


def _finite(points: np.ndarray) -> np.ndarray:
    """Rows with three finite coordinates (column by column: `.all(axis=1)` is slower)."""
    return np.isfinite(points[:, 0]) & np.isfinite(points[:, 1]) & np.isfinite(points[:, 2])


def columns(values: np.ndarray, points: np.ndarray, labels: np.ndarray, geo: Geometry) -> Result:
    """Separate contiguous x and y arrays floored in place, then compacted like `stacked`."""
    n = geo.width * geo.height
    finite = _finite(points)
    x = points[:, 0].astype(np.float64)
    y = points[:, 1].astype(np.float64)
    with np.errstate(invalid="ignore", over="ignore"):
        x -= geo.ox
        x /= geo.cell_size
        np.floor(x, out=x)
        y -= geo.oy
        y /= geo.cell_size
        np.floor(y, out=y)
    inside = finite & (x >= 0) & (x < geo.width) & (y >= 0) & (y < geo.height)
    y = y[inside]
    y *= geo.width
    y += x[inside]
    flat = y.astype(np.intp)
    seen = np.bincount(flat, minlength=n)
    obstacle = np.bincount(flat[labels[inside] != 0], minlength=n)
    nonfinite = len(points) - int(np.count_nonzero(finite))
    return _finish(values, seen, obstacle, geo, len(flat), len(points), nonfinite)


def truncate(values: np.ndarray, points: np.ndarray, labels: np.ndarray, geo: Geometry) -> Result:
    """The fastest found: the float64 cast fused into the subtraction, the range test on the
    quotient q itself (floor(q) >= 0 iff q >= 0, floor(q) < W iff q < W), so that the floor
    is a plain integer cast (truncation equals floor for q >= 0); dropped points go to a
    sentinel cell instead of being compacted, and cells are marked by boolean scatter
    instead of bincount."""
    n = geo.width * geo.height
    finite = _finite(points)
    qx = np.subtract(points[:, 0], geo.ox, dtype=np.float64)
    qx /= geo.cell_size
    qy = np.subtract(points[:, 1], geo.oy, dtype=np.float64)
    qy /= geo.cell_size
    with np.errstate(invalid="ignore"):
        inside = finite & (qx >= 0) & (qx < geo.width) & (qy >= 0) & (qy < geo.height)
        flat = qy.astype(np.intp)
        flat *= geo.width
        flat += qx.astype(np.intp)
    flat[~inside] = n
    obstacle_points = labels.view(bool) if labels.dtype == np.uint8 else labels != 0
    seen = np.zeros(n + 1, bool)
    seen[flat] = True
    obstacle = np.zeros(n + 1, bool)
    obstacle[flat[obstacle_points]] = True
    nonfinite = len(points) - int(np.count_nonzero(finite))
    used = int(np.count_nonzero(inside))
    return _finish(values, seen[:n], obstacle[:n], geo, used, len(points), nonfinite)


Variant = Callable[[np.ndarray, np.ndarray, np.ndarray, Geometry], Result]
VARIANTS: dict[str, Variant] = {"stacked": stacked, "columns": columns, "truncate": truncate}
