"""The planning core, as Python sees it: the occupancy grid and voxelisation (Rust, via pyo3).

Cell values are ``FREE`` (0), ``OCCUPIED`` (1) and ``UNKNOWN`` (255, never observed). A cell of
map point (x, y) is ``ix = floor((x - origin_x) / cell_size)``, ``iy = floor((y - origin_y) /
cell_size)``; arrays from ``OccupancyGrid.to_array()`` are indexed ``[iy, ix]``.
"""

from offroad._planner import (
    FREE,
    MAX_CELLS,
    OCCUPIED,
    UNKNOWN,
    OccupancyGrid,
    VoxelizeReport,
    voxelize,
)

__all__ = [
    "FREE",
    "MAX_CELLS",
    "OCCUPIED",
    "UNKNOWN",
    "OccupancyGrid",
    "VoxelizeReport",
    "voxelize",
]
