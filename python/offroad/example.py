"""A worked example: a simulated camera's labelled point cloud, voxelised into the map, a D* Lite
global path and a Hybrid A* local trajectory along it, drawn as a PNG.

The scene is gently rolling ground (a smooth height field) with a trail through grass, both
drivable, and rocks (boxes) and trees (trunk cylinders with spherical crowns) that are not. A
pinhole camera (OpenCV axes) on the map ray-casts every pixel against all of it; pixels that see
nothing within ``max_range`` (sky, or too far) give NaN points, as a stereo camera would.
Everything is vectorised numpy and seeded: the same seed gives the same cloud. The vehicle
stands where the camera is; its goal is the trail's centre `GOAL_AHEAD` metres north.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from offroad.config import GridConfig
from offroad.mapping import inflated
from offroad.planner import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    DStarLite,
    HybridAStar,
    LocalPlan,
    NoPathError,
    OccupancyGrid,
    Plan,
    VehicleParams,
    VoxelizeReport,
    voxelize,
)
from offroad.sim.world import Obstacles, obstacles

# Where the camera stands by default: (x, y) in map metres and heading (rad, CCW from +x east).
DEFAULT_POSE = (56.0, 40.0, math.radians(85.0))
DRIVABLE, NOT_DRIVABLE = 0, 1
# The goal: the trail's centre this many metres north of the camera.
GOAL_AHEAD = 30.0
# Bounds of `ground_height` (metres): hills within +-0.7, the trail 5 cm lower.
GROUND_MIN, GROUND_MAX = -0.75, 0.7


def ground_height(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The terrain: rolling hills a few decimetres high, with a trail 5 cm lower along it."""
    hills = 0.45 * np.sin(x / 9.0) * np.cos(y / 7.0) + 0.25 * np.sin((x + 2.0 * y) / 15.0)
    return hills - 0.05 * (np.abs(x - trail_x(y)) < 1.25)


def trail_x(y: np.ndarray) -> np.ndarray:
    """The trail's centre line: it meanders north through the map centre."""
    return 60.0 + 4.0 * np.sin(y / 8.0)


# Obstacles: rocks as yawed boxes on the ground, trees as a trunk and a crown (the simulator's).
Scene = Obstacles


def make_scene(rng: np.random.Generator, pose: tuple[float, float, float]) -> Scene:
    """Scatters rocks and trees in front of the camera, off the trail."""

    def scatter(n: int, clearance: float) -> np.ndarray:
        x0, y0, yaw = pose
        r = rng.uniform(5.0, 42.0, 4 * n)
        a = yaw + rng.uniform(-0.9, 0.9, 4 * n)
        x, y = x0 + r * np.cos(a), y0 + r * np.sin(a)
        keep = np.abs(x - trail_x(y)) > clearance
        x, y = x[keep][:n], y[keep][:n]
        return np.column_stack([x, y, ground_height(x, y)])

    rocks = scatter(18, 2.5)
    half = np.column_stack(
        [rng.uniform(0.2, 0.8, len(rocks)), rng.uniform(0.2, 0.6, len(rocks)), np.zeros(len(rocks))]
    )
    half[:, 2] = rng.uniform(0.15, 0.5, len(rocks))
    return obstacles(rng, rocks, half, scatter(22, 3.5))


def camera_rays(
    width: int, height: int, hfov_deg: float, pitch_deg: float, yaw: float
) -> np.ndarray:
    """Unit ray directions in the map frame, (height * width, 3), row by row (v, then u)."""
    f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    xc, yc = ((u - width / 2.0) / f).ravel(), ((v - height / 2.0) / f).ravel()
    p = math.radians(pitch_deg)
    forward = np.array([math.cos(p) * math.cos(yaw), math.cos(p) * math.sin(yaw), -math.sin(p)])
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])  # camera x
    down = np.array([-math.sin(p) * math.cos(yaw), -math.sin(p) * math.sin(yaw), -math.cos(p)])
    d = xc[:, None] * right + yc[:, None] * down + forward
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def hit_ground(o: np.ndarray, d: np.ndarray, max_range: float) -> np.ndarray:
    """Range to the first ground crossing along each ray (inf if none within max_range).

    A ray can only meet the ground between the heights GROUND_MAX and GROUND_MIN; it is
    marched there in 1 m steps (only the rays still searching), then the first bracket is
    bisected and the crossing interpolated."""
    t_hit = np.full(len(d), np.inf)
    idx = np.flatnonzero(d[:, 2] < -1e-6)
    dd = d[idx]
    t0 = np.maximum((o[2] - GROUND_MAX) / -dd[:, 2], 0.0)
    t1 = np.minimum((o[2] - GROUND_MIN) / -dd[:, 2], max_range + 1.0)
    lo, hi = t0.copy(), np.full(len(idx), np.inf)
    active = np.flatnonzero(t0 < t1)
    while active.size:
        t = np.minimum(lo[active] + 1.0, t1[active])
        p = o + t[:, None] * dd[active]
        below = p[:, 2] < ground_height(p[:, 0], p[:, 1])
        hi[active[below]] = t[below]
        lo[active[~below]] = t[~below]
        active = active[~below & (t < t1[active])]
    found = np.isfinite(hi)
    lo, hi, dd, idx = lo[found], hi[found], dd[found], idx[found]

    def height_above(t: np.ndarray) -> np.ndarray:
        p = o + t[:, None] * dd
        return p[:, 2] - ground_height(p[:, 0], p[:, 1])

    for _ in range(6):
        mid = 0.5 * (lo + hi)
        below = height_above(mid) < 0
        hi, lo = np.where(below, mid, hi), np.where(below, lo, mid)
    f_lo, f_hi = height_above(lo), height_above(hi)
    t_hit[idx] = lo + (hi - lo) * f_lo / np.maximum(f_lo - f_hi, 1e-12)
    return t_hit


def candidates(o: np.ndarray, d: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """Indices of the rays that pass within `radius` of `centre` (a cheap cone test)."""
    v = centre - o
    dist = float(np.linalg.norm(v))
    if dist <= radius:
        return np.arange(len(d))
    return np.flatnonzero(d @ (v / dist) > math.sqrt(1.0 - (radius / dist) ** 2))


def hit_boxes(o: np.ndarray, d: np.ndarray, scene: Scene) -> np.ndarray:
    """Range to the nearest rock (slab test in each box's own frame)."""
    best = np.full(len(d), np.inf)
    for c, h, yaw in zip(scene.rock_centre, scene.rock_half, scene.rock_yaw, strict=True):
        idx = candidates(o, d, c, float(np.linalg.norm(h)))
        cs, sn = math.cos(yaw), math.sin(yaw)
        rot = np.array([[cs, sn, 0.0], [-sn, cs, 0.0], [0.0, 0.0, 1.0]])  # map -> box
        ob, db = rot @ (o - c), d[idx] @ rot.T
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (-h - ob) / db, (h - ob) / db
        near = np.nanmax(np.minimum(t1, t2), axis=1)
        far = np.nanmin(np.maximum(t1, t2), axis=1)
        t = np.where((near <= far) & (near > 0), near, np.inf)
        best[idx] = np.minimum(best[idx], t)
    return best


def hit_trees(o: np.ndarray, d: np.ndarray, scene: Scene) -> np.ndarray:
    """Range to the nearest trunk (vertical cylinder) or crown (sphere)."""
    best = np.full(len(d), np.inf)
    for base, r, top, cr in zip(
        scene.tree_base, scene.tree_radius, scene.tree_height, scene.crown_radius, strict=True
    ):
        half = 0.5 * (top + cr)
        idx = candidates(o, d, base + np.array([0.0, 0.0, half]), math.hypot(half, cr))
        di = d[idx]
        q = o - base
        a = di[:, 0] ** 2 + di[:, 1] ** 2
        b = q[0] * di[:, 0] + q[1] * di[:, 1]
        disc = b * b - a * (q[0] ** 2 + q[1] ** 2 - r * r)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (-b - np.sqrt(disc)) / a
        z = q[2] + t * di[:, 2]
        t = np.where((disc >= 0) & (t > 0) & (z >= 0) & (z <= top), t, np.inf)
        qc = q - np.array([0.0, 0.0, top])
        bc = di @ qc
        disc = bc * bc - (qc @ qc - cr * cr)
        with np.errstate(invalid="ignore"):
            tc = -bc - np.sqrt(disc)
        t = np.minimum(t, np.where((disc >= 0) & (tc > 0), tc, np.inf))
        best[idx] = np.minimum(best[idx], t)
    return best


def camera_cloud(
    seed: int = 0,
    width: int = 640,
    height: int = 360,
    *,
    hfov_deg: float = 90.0,
    camera_height: float = 1.6,
    pitch_deg: float = 12.0,
    pose: tuple[float, float, float] = DEFAULT_POSE,
    max_range: float = 40.0,
) -> tuple[np.ndarray, np.ndarray]:
    """An organised, labelled camera cloud: points (width*height, 3) float32 in the map frame,
    row by row, NaN where the pixel saw nothing within `max_range`; labels (N,) uint8,
    0 drivable (ground: trail and grass), 1 not drivable (rocks and trees)."""
    rng = np.random.default_rng(seed)
    scene = make_scene(rng, pose)
    x0, y0, yaw = pose
    o = np.array([x0, y0, float(ground_height(np.array(x0), np.array(y0))) + camera_height])
    d = camera_rays(width, height, hfov_deg, pitch_deg, yaw)
    t_ground = hit_ground(o, d, max_range)
    t_object = np.minimum(hit_boxes(o, d, scene), hit_trees(o, d, scene))
    t = np.minimum(t_ground, t_object)
    seen = t <= max_range
    # range noise of a stereo camera: grows with the square of the range
    t = np.where(seen, t, 0.0)
    t = np.where(seen, t + rng.normal(0.0, 1.0, len(t)) * (0.005 + 0.0005 * t**2), 0.0)
    points = o + t[:, None] * d
    points[~seen] = np.nan
    labels = np.where(t_object < t_ground, NOT_DRIVABLE, DRIVABLE).astype(np.uint8)
    labels[~seen] = DRIVABLE
    return points.astype(np.float32), labels


def grid_image(
    grid: OccupancyGrid,
    pose: tuple[float, float, float] | None = None,
    path: np.ndarray | None = None,
    trajectory: np.ndarray | None = None,
) -> np.ndarray:
    """The grid as a BGR image, north up: unknown grey, free light, occupied dark; the camera
    (if given) as a red dot with a heading tick; a global path of cells (if given) in blue and a
    local trajectory of (x, y, ...) rows (if given) in green."""
    values = grid.to_array()
    grey = np.full(values.shape, 128, np.uint8)
    grey[values == FREE] = 235
    grey[values == OCCUPIED] = 25
    grey[(values != FREE) & (values != OCCUPIED) & (values != UNKNOWN)] = 200  # never expected
    image = cv2.cvtColor(np.ascontiguousarray(grey[::-1]), cv2.COLOR_GRAY2BGR)
    flip = grid.height - 1
    if path is not None and len(path):
        image[flip - path[:, 1], path[:, 0]] = (200, 90, 0)
    if trajectory is not None and len(trajectory):
        cells = grid.world_to_cells(np.ascontiguousarray(trajectory[:, :2]))
        pts = np.column_stack([cells[:, 0], flip - cells[:, 1]]).astype(np.int32)
        cv2.polylines(image, [pts.reshape(-1, 1, 2)], False, (0, 160, 0), 1, cv2.LINE_AA)
    if pose is not None:
        (ix, iy) = grid.world_to_cells(np.array([pose[:2]]))[0]
        centre = (int(ix), flip - int(iy))
        tip = (
            int(round(centre[0] + 12 * math.cos(pose[2]))),
            int(round(centre[1] - 12 * math.sin(pose[2]))),
        )
        cv2.line(image, centre, tip, (0, 0, 255), 2, cv2.LINE_AA)
        cv2.circle(image, centre, 4, (0, 0, 255), -1, cv2.LINE_AA)
    return image


@dataclass(frozen=True)
class ExampleResult:
    """What `run_example` made. `path` and `local` are None, and `no_path` says why, when a
    planner found no way to the goal."""

    grid: OccupancyGrid
    report: VoxelizeReport
    png: Path
    n_points: int
    goal: tuple[float, float]
    path: Plan | None
    local: LocalPlan | None
    no_path: str | None


def run_example(out_dir: Path | str = "out/example", seed: int = 0) -> ExampleResult:
    """Simulates one camera frame, voxelises it into a default 600 x 600 grid, plans a D* Lite
    path from the vehicle to the trail `GOAL_AHEAD` metres north (on the grid with obstacles
    grown by half the vehicle's width) and a Hybrid A* trajectory along it (40 m window), and
    writes `grid.png` into `out_dir`."""
    points, labels = camera_cloud(seed)
    grid = GridConfig().new_grid()
    report = voxelize(grid, points, labels)
    x0, y0, _ = DEFAULT_POSE
    gy = y0 + GOAL_AHEAD
    goal = (float(trail_x(np.array(gy))), gy)
    path = local = None
    no_path = None
    try:
        start_cell, goal_cell = grid.world_to_cells(np.array([DEFAULT_POSE[:2], goal]))
        # D* Lite plans for a point: give it the obstacles grown by half the vehicle's width.
        clear = inflated(grid, VehicleParams().width / 2, keep=[start_cell, goal_cell])
        path = DStarLite(clear, start_cell, goal_cell).plan()
        local = HybridAStar().plan_along(grid, DEFAULT_POSE, path.cells, window=40.0)
    except NoPathError as e:
        no_path = f"{e.reason}: {e}"
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    png = out / "grid.png"
    image = grid_image(
        grid,
        DEFAULT_POSE,
        None if path is None else path.cells,
        None if local is None else local.trajectory,
    )
    if not cv2.imwrite(str(png), image):
        raise OSError(f"out_dir: could not write {png}")
    return ExampleResult(grid, report, png, len(points), goal, path, local, no_path)
