"""Type stubs for the pyo3 extension `offroad._planner` (kept by hand, checked by mypy.stubtest)."""

from collections.abc import Iterator, Sequence
from typing import Any, Final, TypeAlias, final

import numpy as np
import numpy.typing as npt

__all__ = [
    "__version__",
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "MAX_CELLS",
    "OccupancyGrid",
    "VoxelizeReport",
    "voxelize",
    "DStarLite",
    "Plan",
    "SearchStats",
    "PlannerError",
    "NoPathError",
]

# A cell (ix, iy): a tuple, a list, or a numpy row such as `plan.cells[10]`.
_Cell: TypeAlias = tuple[int, int] | Sequence[int] | npt.NDArray[np.integer[Any]]

__version__: Final[str]
FREE: Final[int]
OCCUPIED: Final[int]
UNKNOWN: Final[int]
MAX_CELLS: Final[int]

@final
class OccupancyGrid:
    """A 2-D occupancy grid over the map: cell values, per-cell height evidence, the rule that
    fuses new observations ('latest' or 'log_odds'), and conversions between metres and cells."""

    def __new__(
        cls,
        width: int = 600,
        height: int = 600,
        cell_size: float = 0.2,
        origin: tuple[float, float] | None = None,
        *,
        update: str = "latest",
        p_hit: float = 0.7,
        p_miss: float = 0.4,
    ) -> OccupancyGrid: ...
    @staticmethod
    def from_array(
        cells: npt.NDArray[np.uint8],
        cell_size: float = 0.2,
        origin: tuple[float, float] | None = None,
        *,
        update: str = "latest",
        p_hit: float = 0.7,
        p_miss: float = 0.4,
    ) -> OccupancyGrid: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def shape(self) -> tuple[int, int]: ...
    @property
    def cell_size(self) -> float: ...
    @property
    def origin(self) -> tuple[float, float]: ...
    @property
    def update(self) -> str: ...
    def to_array(self) -> npt.NDArray[np.uint8]: ...
    def __getitem__(self, cell: tuple[int, int], /) -> int: ...
    def set_cells(
        self, cells: npt.NDArray[np.integer[Any]], value: int
    ) -> npt.NDArray[np.int64]: ...
    def world_to_cells(self, points: npt.NDArray[np.floating[Any]]) -> npt.NDArray[np.int64]: ...
    def cells_to_world(self, cells: npt.NDArray[np.integer[Any]]) -> npt.NDArray[np.float64]: ...
    def contains(self, cells: npt.NDArray[np.integer[Any]]) -> npt.NDArray[np.bool_]: ...
    def height_stats(
        self,
    ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.uint32]]: ...
    def clear_height_stats(self) -> None: ...

@final
class VoxelizeReport:
    """What one `voxelize` call did."""

    @property
    def points_used(self) -> int: ...
    @property
    def dropped_outside(self) -> int: ...
    @property
    def dropped_nonfinite(self) -> int: ...
    @property
    def cells_observed(self) -> int: ...
    @property
    def changed_cells(self) -> npt.NDArray[np.int64]:
        """Cells whose value changed, (M, 2) int64 (ix, iy), in row-major order (by iy, then ix)."""

def voxelize(
    grid: OccupancyGrid,
    points: npt.NDArray[np.floating[Any]],
    labels: npt.NDArray[np.bool_] | npt.NDArray[np.integer[Any]],
) -> VoxelizeReport: ...

class PlannerError(Exception):
    """Base class of the outcomes a planner reports as exceptions (bad arguments are ValueError
    or TypeError instead)."""

class NoPathError(PlannerError):
    """The planner found no path: a normal outcome, not a bug."""

    reason: str  # 'unreachable', 'start_occupied' or 'goal_occupied'
    start: tuple[int, int]
    goal: tuple[int, int]

@final
class SearchStats:
    """Work done by D* Lite searches: vertices expanded and queue operations (insertions,
    removals of the top or of another entry, keys changed in place)."""

    @property
    def expanded(self) -> int: ...
    @property
    def queue_pushes(self) -> int: ...
    @property
    def queue_pops(self) -> int: ...
    @property
    def queue_updates(self) -> int: ...

@final
class Plan:
    """A planned path; unpacks as `cells, cost = plan`."""

    @property
    def cells(self) -> npt.NDArray[np.int64]:
        """(K, 2) int64 cells (ix, iy) from the start to the goal, each one move from the last."""
    @property
    def cost(self) -> float:
        """The path's cost in metres."""
    @property
    def stats(self) -> SearchStats: ...
    @property
    def expanded(self) -> int: ...
    def __iter__(self) -> Iterator[Any]: ...

@final
class DStarLite:
    """Incremental D* Lite from `start` to `goal` (cells (ix, iy)) over `grid`'s cells."""

    def __new__(
        cls,
        grid: OccupancyGrid,
        start: _Cell,
        goal: _Cell,
        *,
        unknown_cost: float = 1.0,
        allow_corner_cutting: bool = False,
    ) -> DStarLite: ...
    def plan(self) -> Plan: ...
    def update(self, cells: npt.NDArray[np.integer[Any]]) -> int: ...
    def move_start(self, cell: _Cell) -> None: ...
    def set_goal(self, cell: _Cell) -> None: ...
    @property
    def start(self) -> tuple[int, int]: ...
    @property
    def goal(self) -> tuple[int, int]: ...
    @property
    def grid(self) -> OccupancyGrid: ...
    @property
    def unknown_cost(self) -> float: ...
    @property
    def allow_corner_cutting(self) -> bool: ...
    @property
    def stats(self) -> SearchStats: ...
    @property
    def total_stats(self) -> SearchStats: ...
