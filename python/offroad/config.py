"""Every parameter the paper names, with its default and unit, in one place."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class GridConfig:
    """The occupancy grid (the paper's 600 x 600 map)."""

    width: int = 600  # cells
    height: int = 600  # cells
    cell_size: float = 0.2  # metres per cell: 600 cells cover 120 m
    update: str = "latest"  # fusion rule: "latest" (the frame wins) or "log_odds"
