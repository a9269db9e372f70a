"""From frames to the map: `Mapper` voxelises labelled point clouds into the occupancy grid,
adds what the `GeometryCheck` finds (steps, walls and ditches the labels miss) and keeps the
inflated planning grid D* Lite plans on; `inflated` grows obstacles by a radius, so that a
planner for a point (D* Lite) keeps the clearance a vehicle needs. Ranges and thresholds are
arguments; the closed loop's are in `offroad.config.NavConfig` (`map_range`, `obstacle_range`,
`hazard_*`)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from offroad.planner import OCCUPIED, OccupancyGrid, VoxelizeReport, voxelize


def inflated(
    grid: OccupancyGrid, radius: float, keep: Iterable[Iterable[int]] = ()
) -> OccupancyGrid:
    """A copy of `grid` in which every cell whose centre lies within `radius` metres of an
    OCCUPIED cell's centre is OCCUPIED; every other cell keeps its value (FREE or UNKNOWN), and
    so do the cells (ix, iy) in `keep` (e.g. the start and the goal, which the vehicle already
    occupies). Plan D* Lite on it with half the vehicle's width as `radius`."""
    if not isinstance(grid, OccupancyGrid):
        raise TypeError(f"grid: expected an OccupancyGrid, got {type(grid).__name__}")
    if not (isinstance(radius, int | float) and math.isfinite(radius) and radius >= 0):
        raise ValueError(f"radius: expected a non-negative number of metres, got {radius!r}")
    cells = grid.to_array()
    k = math.floor(radius / grid.cell_size)
    if k > 0:
        yy, xx = np.mgrid[-k : k + 1, -k : k + 1]
        disc = ((xx**2 + yy**2) * grid.cell_size**2 <= radius**2 + 1e-12).astype(np.uint8)
        grown = cv2.dilate((cells == OCCUPIED).astype(np.uint8), disc, borderValue=0) > 0
        out = np.where(grown, OCCUPIED, cells).astype(np.uint8)
    else:
        out = cells.copy()
    h, w = cells.shape
    for cell in keep:
        ix, iy = (int(v) for v in cell)
        if not (0 <= ix < w and 0 <= iy < h):
            raise ValueError(f"keep: cell ({ix}, {iy}) is outside the {w} x {h} grid")
        out[iy, ix] = cells[iy, ix]
    return OccupancyGrid.from_array(out, grid.cell_size, grid.origin, update=grid.update)


@dataclass(frozen=True)
class Inflation:
    """The cost map's inflation layer, as ROS costmaps' inflation layer makes it: a cell at
    `d` metres from the nearest obstacle, beyond the `radius` already grown into obstacles,
    costs `weight * exp(-decay * (d - radius))` more per metre to cross, up to `reach` metres
    beyond `radius`, and nothing farther. D* Lite's paths then keep to the middle of open ground
    and away from gaps barely wide enough. (The closed loop's values: `NavConfig.cost_weight`,
    `cost_decay`, `cost_reach`.)"""

    weight: float  # extra cost per metre just beyond the grown obstacles (a multiplier)
    decay: float  # 1/m: how fast it falls with distance
    reach: float  # metres beyond the grown obstacles where it stops

    def __post_init__(self) -> None:
        for name in ("weight", "decay", "reach"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: expected a non-negative number, got {v!r}")

    def costs(self, grid: OccupancyGrid, radius: float) -> np.ndarray:
        """(H, W) float32 costs of `grid`'s cells for obstacles grown by `radius` metres (the
        grown cells and the obstacles themselves get the full `weight`: they are not entered
        anyway)."""
        cells = grid.to_array()
        h, w = cells.shape
        if self.weight == 0 or not (cells == OCCUPIED).any():
            return np.zeros((h, w), np.float32)
        clear = (cells != OCCUPIED).astype(np.uint8)
        d = cv2.distanceTransform(clear, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * grid.cell_size
        beyond = np.maximum(d - radius, 0.0)
        out = self.weight * np.exp(-self.decay * beyond)
        out[beyond > self.reach] = 0.0
        return out.astype(np.float32)


@dataclass(frozen=True)
class GeometryCheck:
    """Which cells the vehicle cannot take whatever the reasoner says, from the points' heights
    (the grid's per-cell lowest and highest z over every frame): a cell is a hazard when its
    points spread over more than `max_spread` metres (a wall, a rock's side, a ditch's wall), or
    when its lowest point lies more than `max_step` above or below a neighbour's (a step, a
    ditch's rim or floor); hazards are grown by `grow` cells. Cells with fewer than
    `min_points` points are not judged. (The closed loop's values: `NavConfig.hazard_step`,
    `hazard_spread`, `hazard_min_points`, `hazard_grow`.)"""

    max_step: float  # metres between 8-neighbours' lowest points
    max_spread: float  # metres between a cell's lowest and highest point
    min_points: int
    grow: int  # cells: hazards are grown by this many cells each way

    def __post_init__(self) -> None:
        for name in ("max_step", "max_spread"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a positive number of metres, got {v!r}")
        if not (isinstance(self.grow, int) and self.grow >= 0):
            raise ValueError(f"grow: expected a non-negative number of cells, got {self.grow!r}")
        if not (isinstance(self.min_points, int) and self.min_points >= 1):
            raise ValueError(f"min_points: expected a positive integer, got {self.min_points!r}")

    def hazards(self, grid: OccupancyGrid, grow: bool = True) -> np.ndarray:
        """The hazard cells of `grid`, as an (H, W) bool array indexed [iy, ix] (grown by
        `self.grow` cells unless `grow` is False)."""
        lo, hi, count = grid.height_stats()
        seen = count >= self.min_points
        spread = seen & (np.nan_to_num(hi - lo) > self.max_spread)
        ring = np.ones((3, 3), np.uint8)
        up = cv2.dilate(np.where(seen, lo, -np.inf).astype(np.float32), ring)
        down = cv2.erode(np.where(seen, lo, np.inf).astype(np.float32), ring)
        with np.errstate(invalid="ignore"):
            step = seen & ((up - lo > self.max_step) | (lo - down > self.max_step))
        hazard = spread | step
        return self.grown(hazard) if grow else hazard

    def grown(self, hazard: np.ndarray) -> np.ndarray:
        """`hazard` grown by `grow` cells each way: a step is seen from one side, and its unseen
        side (a ditch's near half) lies next to it."""
        if self.grow == 0:
            return hazard
        k = 2 * self.grow + 1
        return cv2.dilate(hazard.astype(np.uint8), np.ones((k, k), np.uint8)) > 0


@dataclass
class MapUpdate:
    """What one frame did to the map: the voxeliser's report and the hazard cells the geometric
    check added (occupied although labelled drivable)."""

    report: VoxelizeReport
    hazards_added: int


class Mapper:
    """The map of one run: the occupancy `grid` the frames are voxelised into (which Hybrid A*
    plans on, with the vehicle's exact footprint) and the `planning` grid, the same with
    obstacles grown by `inflate` metres (half the vehicle's width), which D* Lite plans on and
    which `refresh_planning` brings up to date in place, returning the cells that changed: all
    a D* Lite built on it needs. `keep` cells (around the vehicle, the goal) are never grown
    over. With an `inflation`, the planning grid has a cost layer too (`costs`, see
    `Inflation`), which `refresh_costs` brings up to date, returning the cells whose cost
    changed and their costs, for `DStarLite.set_costs`. `geometry` (or None: no geometric
    check) adds hazards; `map_range` and `obstacle_range` (default: `map_range`) bound what is
    mapped (see `add_frame`)."""

    def __init__(
        self,
        grid: OccupancyGrid,
        inflate: float,
        geometry: GeometryCheck | None,
        map_range: float,
        obstacle_range: float | None = None,
        inflation: Inflation | None = None,
    ):
        for name, v in (("map_range", map_range), ("obstacle_range", obstacle_range)):
            if v is None and name == "obstacle_range":
                continue
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a positive number of metres, got {v!r}")
        self.obstacle_range = float(map_range if obstacle_range is None else obstacle_range)
        self.grid = grid
        self.inflate = inflate
        self.geometry = geometry
        self.map_range = float(map_range)
        self.planning = inflated(grid, inflate)
        self.inflation = inflation
        self.costs = np.zeros(grid.shape, np.float32)
        # The geometric check's hazards as of the last frame (height evidence changes only
        # with frames), grown and not, (H, W) bool; and how many cells the grown ones cover.
        self.hazard = np.zeros(grid.shape, bool)
        self.hazard_core = np.zeros(grid.shape, bool)
        self.hazard_cells = 0

    def refresh_planning(self, keep: Iterable[Iterable[int]] = ()) -> np.ndarray:
        """Brings the planning grid up to date with the map (and `keep`); returns the cells
        whose value changed, (M, 2) int64 (ix, iy)."""
        want = inflated(self.grid, self.inflate, keep).to_array()
        have = self.planning.to_array()
        changed = []
        for value in np.unique(want[want != have]):
            iy, ix = np.nonzero((want != have) & (want == value))
            changed.append(self.planning.set_cells(np.column_stack([ix, iy]), int(value)))
        if not changed:
            return np.zeros((0, 2), np.int64)
        return np.concatenate(changed)

    def refresh_costs(self) -> tuple[np.ndarray, np.ndarray]:
        """Brings the cost layer up to date with the map; returns the cells whose cost changed,
        (M, 2) int64 (ix, iy), and their new costs, (M,) float32 (none without an
        `inflation`)."""
        if self.inflation is None:
            return np.zeros((0, 2), np.int64), np.zeros(0, np.float32)
        want = self.inflation.costs(self.grid, self.inflate)
        iy, ix = np.nonzero(want != self.costs)
        self.costs = want
        return np.column_stack([ix, iy]).astype(np.int64), want[iy, ix]

    def add_frame(
        self, points: np.ndarray, drivable: np.ndarray, origin: tuple[float, float]
    ) -> MapUpdate:
        """Voxelises a frame's pixel-aligned `points` ((H, W, 3) map frame, NaN where none)
        labelled by the `drivable` mask ((H, W) bool), keeping the drivable points within
        `map_range` of `origin` (the camera's x, y) and the others within `obstacle_range` (as
        ROS costmaps do: far labels are the least reliable, and a false obstacle ahead costs a
        detour, while a real one is seen again nearer); marks the geometric check's hazards
        occupied. The planning grid is left to `refresh_planning`."""
        if points.ndim != 3 or points.shape[2] != 3:
            raise ValueError(f"points: expected an (H, W, 3) array, got shape {points.shape}")
        if drivable.shape != points.shape[:2]:
            raise ValueError(
                f"drivable: expected a mask of shape {points.shape[:2]}, got {drivable.shape}"
            )
        flat = points.reshape(-1, 3).astype(np.float32, copy=True)
        labels = (~drivable.reshape(-1)).astype(np.uint8)
        r = np.hypot(flat[:, 0] - origin[0], flat[:, 1] - origin[1])
        flat[(r > self.map_range) | ((r > self.obstacle_range) & (labels == 1))] = np.nan
        report = voxelize(self.grid, flat, labels)
        added = 0
        if self.geometry is not None:
            self.hazard_core = self.geometry.hazards(self.grid, grow=False)
            hazard = self.geometry.grown(self.hazard_core)
            cells = self.grid.to_array()
            iy, ix = np.nonzero(hazard & (cells != OCCUPIED))
            added = len(self.grid.set_cells(np.column_stack([ix, iy]), OCCUPIED))
            self.hazard, self.hazard_cells = hazard, int(hazard.sum())
        return MapUpdate(report, added)
