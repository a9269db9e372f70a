"""Objects of the planner binding shared between threads: calls on one object wait for each
other (with the GIL released) instead of failing with pyo3's 'Already borrowed'."""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np

from offroad.planner import (
    FREE,
    OCCUPIED,
    DStarLite,
    HybridAStar,
    OccupancyGrid,
    cluttered_window,
    voxelize,
)

TIMEOUT = 60.0


def together(*calls: Callable[[], object], repeat: int = 20) -> list[object]:
    """Runs each call `repeat` times in its own thread, all started at once; returns the last
    result of each, and re-raises the first error. Fails if any thread is still running after
    TIMEOUT seconds (a deadlock)."""
    barrier = threading.Barrier(len(calls))
    results: list[object] = [None] * len(calls)
    errors: list[BaseException] = []

    def run(k: int, call: Callable[[], object]) -> None:
        try:
            barrier.wait()
            for _ in range(repeat):
                results[k] = call()
        except BaseException as e:  # noqa: BLE001 - handed to the main thread
            errors.append(e)

    threads = [threading.Thread(target=run, args=(k, c), daemon=True) for k, c in enumerate(calls)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(TIMEOUT)
    assert not any(t.is_alive() for t in threads), "threads still running: deadlock?"
    if errors:
        raise errors[0]
    return results


def cloud(n: int = 400_000) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    points = np.column_stack([rng.uniform(0, 120, n), rng.uniform(0, 120, n), np.zeros(n)])
    return points, rng.random(n) < 0.1


def test_grid_reads_and_writes_wait_for_voxelize() -> None:
    grid = OccupancyGrid()
    points, labels = cloud()
    cells = np.array([[5, 5], [6, 6]])
    _, _, values = together(
        lambda: voxelize(grid, points, labels),
        lambda: grid.set_cells(cells, OCCUPIED),
        lambda: grid.to_array(),
        repeat=100,
    )
    assert isinstance(values, np.ndarray) and values.shape == (600, 600)


def test_voxelize_from_two_threads_into_one_grid() -> None:
    grid = OccupancyGrid()
    points, labels = cloud()
    together(lambda: voxelize(grid, points, labels), lambda: voxelize(grid, points, labels))
    assert (grid.to_array() != 255).any()


def test_dstar_plan_from_two_threads() -> None:
    values = np.full((200, 200), FREE, np.uint8)
    values[50:150, 100] = OCCUPIED
    grid = OccupancyGrid.from_array(values)
    planner = DStarLite(grid, (0, 0), (199, 199))
    want = DStarLite(grid, (0, 0), (199, 199)).plan().cost
    changed = np.array([[100, 150], [100, 151]])

    def replan() -> float:
        planner.update(changed)
        return planner.plan().cost

    costs = together(lambda: planner.plan().cost, replan, lambda: planner.stats)
    assert costs[0] == costs[1] == want


def test_hybrid_plan_from_two_threads() -> None:
    grid, start, goal = cluttered_window(0)
    planner = HybridAStar()
    want = HybridAStar().plan(grid, start, goal).cost
    costs = together(
        lambda: planner.plan(grid, start, goal).cost,
        lambda: planner.plan(grid, start, goal).cost,
        lambda: grid.set_cells(np.zeros((0, 2), np.int64), FREE),
        repeat=3,
    )
    assert costs[0] == costs[1] == want
