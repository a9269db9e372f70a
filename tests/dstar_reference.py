"""An independent reference for D* Lite: plain Dijkstra (heapq) on a grid's values with the same
move rules, and a checker of paths, written from the rules and not from the Rust code."""

from __future__ import annotations

import heapq
import math

import numpy as np

from offroad.planner import OCCUPIED, UNKNOWN


def step_cost(
    values: np.ndarray,
    a: tuple[int, int],
    b: tuple[int, int],
    cell_size: float,
    unknown_cost: float,
    allow_corner_cutting: bool,
    costs: np.ndarray | None = None,
) -> float:
    """The cost of the move a -> b (cells (ix, iy), one king move apart), inf if not allowed.
    `values` (and the cost layer `costs`, float32, if given) are indexed [iy, ix]."""
    (x0, y0), (x1, y1) = a, b
    h, w = values.shape
    dx, dy = x1 - x0, y1 - y0
    assert max(abs(dx), abs(dy)) == 1, (a, b)
    if not (0 <= x1 < w and 0 <= y1 < h) or values[y1, x1] == OCCUPIED:
        return math.inf
    if values[y0, x0] == OCCUPIED:
        return math.inf
    diagonal = dx != 0 and dy != 0
    if (
        diagonal
        and not allow_corner_cutting
        and (values[y0, x0 + dx] == OCCUPIED or values[y0 + dy, x0] == OCCUPIED)
    ):
        return math.inf
    length = math.sqrt(2.0) if diagonal else 1.0
    extra = 0.0 if costs is None else float(costs[y1, x1])
    return length * cell_size * ((unknown_cost if values[y1, x1] == UNKNOWN else 1.0) + extra)


def shortest_cost(
    values: np.ndarray,
    start: tuple[int, int],
    goal: tuple[int, int],
    cell_size: float = 1.0,
    unknown_cost: float = 1.0,
    allow_corner_cutting: bool = False,
    costs: np.ndarray | None = None,
) -> float | None:
    """The least cost from `start` to `goal`, or None when no path exists."""
    h, w = values.shape
    if values[start[1], start[0]] == OCCUPIED or values[goal[1], goal[0]] == OCCUPIED:
        return None
    dist = {start: 0.0}
    heap = [(0.0, start)]
    while heap:
        d, cell = heapq.heappop(heap)
        if d > dist[cell]:
            continue
        if cell == goal:
            return d
        x, y = cell
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                nxt = (x + dx, y + dy)
                if (dx, dy) == (0, 0) or not (0 <= nxt[0] < w and 0 <= nxt[1] < h):
                    continue
                c = step_cost(
                    values, cell, nxt, cell_size, unknown_cost, allow_corner_cutting, costs
                )
                if d + c < dist.get(nxt, math.inf):
                    dist[nxt] = d + c
                    heapq.heappush(heap, (d + c, nxt))
    return None


def path_cost(
    values: np.ndarray,
    cells: np.ndarray,
    cell_size: float = 1.0,
    unknown_cost: float = 1.0,
    allow_corner_cutting: bool = False,
    costs: np.ndarray | None = None,
) -> float:
    """The cost of a path of cells (K, 2); AssertionError unless every step is one legal move
    (onto the grid, not into an occupied cell, no corner cut unless allowed)."""
    assert cells.ndim == 2 and cells.shape[1] == 2 and len(cells) >= 1
    total = 0.0
    for a, b in zip(cells[:-1].tolist(), cells[1:].tolist(), strict=True):
        assert max(abs(b[0] - a[0]), abs(b[1] - a[1])) == 1, f"{a} -> {b} is not one move"
        c = step_cost(
            values, tuple(a), tuple(b), cell_size, unknown_cost, allow_corner_cutting, costs
        )
        assert math.isfinite(c), f"{a} -> {b} enters an occupied cell or cuts a corner"
        total += c
    return total
