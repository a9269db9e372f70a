"""Type stubs for the pyo3 extension `offroad._planner` (kept by hand, checked by mypy.stubtest)."""

from typing import Any, Final, final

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
]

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
