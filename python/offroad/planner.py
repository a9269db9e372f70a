"""The planning core, as Python sees it: the occupancy grid, voxelisation and the D* Lite global
planner (Rust, via pyo3).

Cell values are ``FREE`` (0), ``OCCUPIED`` (1) and ``UNKNOWN`` (255, never observed). A cell of
map point (x, y) is ``ix = floor((x - origin_x) / cell_size)``, ``iy = floor((y - origin_y) /
cell_size)``; arrays from ``OccupancyGrid.to_array()`` are indexed ``[iy, ix]``.

``DStarLite(grid, start, goal, *, unknown_cost=1.0, allow_corner_cutting=False)`` plans from
``start`` to ``goal`` (cells ``(ix, iy)``) over a copy of ``grid``'s cells; ``plan()`` returns a
``Plan`` (``cells``: (K, 2) int64 from start to goal, ``cost`` in metres, ``stats``), and after
``update(changed_cells)`` (which re-reads those cells from the grid) or ``move_start(cell)`` it
repairs the previous search instead of starting again. ``set_goal(cell)`` starts a new search.
No path is ``NoPathError`` (a ``PlannerError``) with a ``reason``: ``"unreachable"``,
``"start_occupied"`` or ``"goal_occupied"``. A start or goal outside the grid or occupied is a
``ValueError``, a malformed one a ``TypeError``.
"""

from offroad._planner import (
    FREE,
    MAX_CELLS,
    OCCUPIED,
    UNKNOWN,
    DStarLite,
    NoPathError,
    OccupancyGrid,
    Plan,
    PlannerError,
    SearchStats,
    VoxelizeReport,
    voxelize,
)

__all__ = [
    "FREE",
    "MAX_CELLS",
    "OCCUPIED",
    "UNKNOWN",
    "DStarLite",
    "NoPathError",
    "OccupancyGrid",
    "Plan",
    "PlannerError",
    "SearchStats",
    "VoxelizeReport",
    "voxelize",
]
