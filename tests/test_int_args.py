"""Every integer argument of the planner binding: a value outside the range of the Rust type
behind it (negative where unsigned, beyond 64 bits) is a ValueError naming the argument, never
pyo3's bare OverflowError."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from helpers import names
from offroad.planner import (
    OCCUPIED,
    DStarLite,
    HybridAStar,
    OccupancyGrid,
    cluttered_window,
)


def grid() -> OccupancyGrid:
    return OccupancyGrid(8, 8)


def dstar() -> DStarLite:
    return DStarLite(grid(), (0, 0), (7, 7))


# grid[ix, iy]: -1 fits in 64 bits, so it is the documented IndexError (outside the grid).
INDEXING_ARGS: list[tuple[str, Callable[[Any], object]]] = [
    ("cell", lambda v: grid()[v, 0]),
    ("cell", lambda v: grid()[0, v]),
]
INDEXING = [call for _, call in INDEXING_ARGS]

# (argument, call with the value): each call must raise ValueError naming the argument.
SCALARS: list[tuple[str, Callable[[Any], object]]] = [
    ("width", lambda v: OccupancyGrid(width=v)),
    ("height", lambda v: OccupancyGrid(height=v)),
    ("value", lambda v: grid().set_cells(np.array([[1, 1]]), v)),
    *INDEXING_ARGS,
    ("start", lambda v: DStarLite(grid(), (v, 0), (7, 7))),
    ("goal", lambda v: DStarLite(grid(), (0, 0), (0, v))),
    ("cell", lambda v: dstar().move_start((v, 0))),
    ("cell", lambda v: dstar().set_goal((0, v))),
    ("heading_bins", lambda v: HybridAStar(heading_bins=v)),
    ("steering_samples", lambda v: HybridAStar(steering_samples=v)),
    ("analytic_interval", lambda v: HybridAStar(analytic_interval=v)),
    ("max_expansions", lambda v: HybridAStar(max_expansions=v)),
    ("seed", lambda v: cluttered_window(v)),
]


@pytest.mark.parametrize("value", [-1, 2**63, 2**64, 2**70, -(2**70)])
@pytest.mark.parametrize(
    ("arg", "call"), SCALARS, ids=[f"{a}-{i}" for i, (a, _) in enumerate(SCALARS)]
)
def test_out_of_range_integer_is_value_error(
    arg: str, call: Callable[[Any], object], value: int
) -> None:
    if arg == "seed" and value == 2**63:
        pytest.skip("a valid seed: seeds are unsigned 64-bit")
    expected: type[Exception] = ValueError
    if value == -1 and call in INDEXING:
        expected = IndexError  # a 64-bit index outside the grid: the documented IndexError
    with pytest.raises(expected) as info:
        call(value)
    assert names(info.value, arg), info.value


@pytest.mark.parametrize("value", [2**63, 2**64 - 1])
@pytest.mark.parametrize(
    ("arg", "call"),
    [
        ("cells", lambda a: grid().set_cells(a, OCCUPIED)),
        ("cells", lambda a: grid().contains(a)),
        ("cells", lambda a: grid().cells_to_world(a)),
        ("cells", lambda a: dstar().update(a)),
        ("path", lambda a: HybridAStar().plan_along(grid(), (0.5, 0.5, 0.0), a)),
    ],
)
def test_cells_beyond_64_bit_index_are_value_error(
    arg: str, call: Callable[[Any], object], value: int
) -> None:
    with pytest.raises(ValueError) as info:
        call(np.array([[value, 0]], np.uint64))
    assert names(info.value, arg), info.value


@pytest.mark.parametrize(
    ("arg", "call"),
    [
        ("width", lambda: OccupancyGrid(width=1.5)),  # type: ignore[arg-type]
        ("value", lambda: grid().set_cells(np.array([[1, 1]]), 1.0)),  # type: ignore[arg-type]
        ("heading_bins", lambda: HybridAStar(heading_bins=72.0)),  # type: ignore[arg-type]
        ("seed", lambda: cluttered_window("1")),  # type: ignore[arg-type]
    ],
)
def test_non_integer_is_type_error(arg: str, call: Callable[[], object]) -> None:
    with pytest.raises(TypeError) as info:
        call()
    assert names(info.value, arg), info.value


def test_numpy_and_index_integers_are_accepted() -> None:
    g = OccupancyGrid(np.int64(5), np.uint16(6))
    assert g.shape == (6, 5)
    g.set_cells(np.array([[1, 1]]), np.uint8(OCCUPIED))
    assert g[np.int32(1), 1] == OCCUPIED
    assert HybridAStar(heading_bins=np.uint64(72)).options["heading_bins"] == 72
