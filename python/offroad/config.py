"""Every parameter the paper names, with its default and unit, in one place."""

from __future__ import annotations

from dataclasses import dataclass

from offroad.planner import OccupancyGrid


@dataclass(frozen=True)
class GridConfig:
    """The occupancy grid (the paper's 600 x 600 map)."""

    width: int = 600  # cells
    height: int = 600  # cells
    cell_size: float = 0.2  # metres per cell: 600 cells cover 120 m
    update: str = "latest"  # fusion rule: "latest" (the frame wins) or "log_odds"

    def new_grid(self) -> OccupancyGrid:
        """An empty (all UNKNOWN) grid of this shape, origin (0, 0)."""
        return OccupancyGrid(self.width, self.height, self.cell_size, update=self.update)
