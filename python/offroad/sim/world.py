"""The simulated off-road world: a seeded, procedural height field with trails, terrain classes,
rocks, trees, water and ditches, and the scenarios (start and goal poses) that run in it.

How it relates to the map: the world is `WORLD_SIZE` (140 m) a side, sampled every
`resolution` (0.2 m, the grid's cell size) from `origin` (-10, -10). The occupancy grid covers
its central 120 m x 120 m from (0, 0), cell for cell: world sample (i, j) is grid cell
(i - 50, j - 50). The 10 m border is world the camera sees but the map does not hold; starts and
goals lie inside the grid.

The layout is fixed, its details seeded: trail A runs south to north through the middle; trail B
leaves it eastward and ends in the north-east; trail C leaves A westward and rejoins it further
north, a bypass. The ditch scenario cuts A between C's junctions with a ditch 0.8 m deep, which
looks like the trail's dirt (its surface class is dirt, as the paper's ditch looked drivable to
the VLM): only its geometry tells. Rocks and trees stand off the trails, a pond lies away from
them, and patchy grass (drivable) borders the trails inside tall grass and bush (not drivable).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

import cv2
import numpy as np

WORLD_SIZE = 140.0  # metres a side
WORLD_ORIGIN = (-10.0, -10.0)  # map-frame corner of the world's first sample
TRAIL_WIDTH = 4.0  # metres
DITCH_DEPTH, DITCH_WIDTH, DITCH_HALF_LENGTH = 0.8, 1.4, 11.0  # metres


class Terrain(IntEnum):
    """Surface classes, as the ground-truth label image holds them."""

    DIRT = 0
    GRAVEL = 1
    SAND = 2
    PATCHY_GRASS = 3
    TALL_GRASS = 4
    BUSH = 5
    WATER = 6
    ROCK = 7
    TREE = 8
    SKY = 9  # no return (label image only)


# Which classes a vehicle may drive on (the paper's drivable list, as the simulator has them).
DRIVABLE = frozenset({Terrain.DIRT, Terrain.GRAVEL, Terrain.SAND, Terrain.PATCHY_GRASS})


@dataclass(frozen=True)
class Obstacles:
    """Rocks as yawed boxes standing on the ground, trees as a trunk cylinder with a spherical
    crown; the arrays are what the camera ray-casts."""

    rock_centre: np.ndarray  # (R, 3) box centres
    rock_half: np.ndarray  # (R, 3) half extents along the box's own axes
    rock_yaw: np.ndarray  # (R,)
    tree_base: np.ndarray  # (T, 3) trunk foot
    tree_radius: np.ndarray  # (T,)
    tree_height: np.ndarray  # (T,) trunk height, the crown's centre
    crown_radius: np.ndarray  # (T,)


@dataclass(frozen=True)
class Scenario:
    """A start and a goal (rear-axle poses, map frame) in a world, with a name."""

    name: str
    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    ditch: bool = False  # whether the world has the ditch across trail A


@dataclass(frozen=True)
class World:
    """A generated world: per-sample ground `height` (metres, ditches included), surface
    `terrain` (Terrain ids) and `hazard` (where a vehicle fails: rocks, trunks, water,
    ditches), sampled every `resolution` from `origin`; the `obstacles` the camera sees; the
    trail centre lines; and the seed."""

    height: np.ndarray  # (N, N) float32
    terrain: np.ndarray  # (N, N) uint8
    hazard: np.ndarray  # (N, N) bool
    obstacles: Obstacles
    trails: dict[str, np.ndarray]  # name -> (P, 2) centre line
    seed: int
    resolution: float = 0.2
    origin: tuple[float, float] = WORLD_ORIGIN
    slope_limit: float = field(default=0.0)  # max |grad height| of the hills (not the ditch)

    @property
    def size(self) -> int:
        return self.height.shape[0]

    def index(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The sample (row i for y, column j for x) holding each point, clipped to the world."""
        n = self.size - 1
        j = np.clip(np.floor((np.asarray(x) - self.origin[0]) / self.resolution), 0, n)
        i = np.clip(np.floor((np.asarray(y) - self.origin[1]) / self.resolution), 0, n)
        return i.astype(np.intp), j.astype(np.intp)

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground height, bilinear between sample centres."""
        return bilinear(self.height, self.origin, self.resolution, x, y)

    def terrain_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        i, j = self.index(x, y)
        return self.terrain[i, j]

    def hazard_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        i, j = self.index(x, y)
        return self.hazard[i, j]

    def inside(self, x: float, y: float, margin: float = 0.0) -> bool:
        lo = np.array(self.origin) + margin
        hi = lo + self.size * self.resolution - 2 * margin
        return bool(lo[0] <= x < hi[0] and lo[1] <= y < hi[1])


def bilinear(
    field_: np.ndarray, origin: tuple[float, float], res: float, x: np.ndarray, y: np.ndarray
) -> np.ndarray:
    """`field_` (N, M, sampled at cell centres) interpolated at (x, y), clamped at the border."""
    n, m = field_.shape
    u = np.clip((np.asarray(x, dtype=np.float32) - origin[0]) / res - 0.5, 0, m - 1.001)
    v = np.clip((np.asarray(y, dtype=np.float32) - origin[1]) / res - 0.5, 0, n - 1.001)
    j, i = u.astype(np.intp), v.astype(np.intp)
    fu, fv = u - j, v - i
    a, b = field_[i, j], field_[i, j + 1]
    c, d = field_[i + 1, j], field_[i + 1, j + 1]
    return (a + (b - a) * fu) + ((c + (d - c) * fu) - (a + (b - a) * fu)) * fv


def _spline(points: np.ndarray, step: float = 0.5) -> np.ndarray:
    """A Catmull-Rom curve through `points` (P, 2), sampled about every `step` metres."""
    p = np.vstack([2 * points[0] - points[1], points, 2 * points[-1] - points[-2]])
    out = []
    for k in range(1, len(p) - 2):
        p0, p1, p2, p3 = p[k - 1], p[k], p[k + 1], p[k + 2]
        n = max(2, int(np.linalg.norm(p2 - p1) / step))
        t = np.linspace(0.0, 1.0, n, endpoint=False)[:, None]
        out.append(
            0.5
            * (
                2 * p1
                + (-p0 + p2) * t
                + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t**2
                + (-p0 + 3 * p1 - 3 * p2 + p3) * t**3
            )
        )
    out.append(points[-1:])
    return np.vstack(out)


def _trails(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The three trails' centre lines, their bends seeded."""
    wiggle = lambda n, a: rng.uniform(-a, a, n)  # noqa: E731
    ya = np.array([-12.0, 10.0, 30.0, 50.0, 62.0, 75.0, 90.0, 105.0, 132.0])
    a = _spline(np.column_stack([60.0 + wiggle(len(ya), 3.0), ya]))
    a_at = lambda y: a[np.argmin(np.abs(a[:, 1] - y))]  # noqa: E731
    j_b = a_at(30.0)
    b = _spline(
        np.array(
            [
                j_b,
                [75.0, 36.0 + wiggle(1, 2)[0]],
                [92.0, 50.0],
                [104.0, 64.0 + wiggle(1, 3)[0]],
                [108.0, 82.0],
            ]
        )
    )
    j_c0, j_c1 = a_at(58.0), a_at(92.0)
    c = _spline(np.array([j_c0, [47.0, 64.0], [42.0 + wiggle(1, 2)[0], 75.0], [46.0, 86.0], j_c1]))
    return {"A": a, "B": b, "C": c}


def _distance_to(lines: list[np.ndarray], xs: np.ndarray, res: float, origin: tuple) -> np.ndarray:
    """Distance (metres) from every sample centre to the nearest of the polylines."""
    n = len(xs)
    canvas = np.full((n, n), 255, np.uint8)
    for line in lines:
        px = np.round(((line - np.array(origin)) / res - 0.5) * 16).astype(np.int32)
        cv2.polylines(canvas, [px.reshape(-1, 1, 2)], False, 0, 1, cv2.LINE_8, shift=4)
    return cv2.distanceTransform(canvas, cv2.DIST_L2, 5) * res


def _hills(rng: np.random.Generator, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    """Rolling hills: a sum of seeded sinusoids, wavelengths 25-70 m; and their steepest slope
    (an upper bound: the sum of each wave's amplitude times its wavenumber)."""
    h = np.zeros_like(x)
    bound = 0.0
    for _ in range(6):
        lam = rng.uniform(25.0, 70.0)
        amp = rng.uniform(0.2, 0.55)
        a = rng.uniform(0, math.pi)
        k = 2 * math.pi / lam
        h += amp * np.sin(k * (np.cos(a) * x + np.sin(a) * y) + rng.uniform(0, 2 * math.pi))
        bound += amp * k
    return h.astype(np.float32), bound


def _ditch_line(trail_a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ditch: a straight cut across trail A at y = 75 m (centre, unit direction)."""
    k = np.argmin(np.abs(trail_a[:, 1] - 75.0))
    centre = trail_a[k]
    tangent = trail_a[min(k + 4, len(trail_a) - 1)] - trail_a[max(k - 4, 0)]
    tangent /= np.linalg.norm(tangent)
    return centre, np.array([-tangent[1], tangent[0]])


def make_world(seed: int = 0, ditch: bool = False, resolution: float = 0.2) -> World:
    """The world for `seed`, with or without the ditch across trail A (everything else is the
    same for the same seed)."""
    if not (isinstance(seed, int) and seed >= 0):
        raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
    if not (isinstance(resolution, int | float) and 0.05 <= resolution <= 1.0):
        raise ValueError(f"resolution: expected metres in [0.05, 1], got {resolution!r}")
    rng = np.random.default_rng(seed)
    n = int(round(WORLD_SIZE / resolution))
    c = WORLD_ORIGIN[0] + (np.arange(n) + 0.5) * resolution
    x, y = np.meshgrid(c, c)  # x[i, j] = column j's centre; rows run north
    trails = _trails(rng)
    height, slope = _hills(rng, x, y)
    d_trail = _distance_to(list(trails.values()), c, resolution, WORLD_ORIGIN)

    # Surfaces: tall grass and bush in large patches, patchy grass near the trails and in
    # clearings, the trails dirt with gravel and sand stretches.
    noise = cv2.GaussianBlur(rng.standard_normal((n, n)).astype(np.float32), (0, 0), 12.0)
    noise = noise / (noise.std() + 1e-9)
    terrain = np.where(noise > 0.3, Terrain.BUSH, Terrain.TALL_GRASS).astype(np.uint8)
    terrain[(noise < -0.8) | (d_trail < TRAIL_WIDTH / 2 + 2.5)] = Terrain.PATCHY_GRASS
    on_trail = d_trail < TRAIL_WIDTH / 2
    stretch = cv2.GaussianBlur(rng.standard_normal((n, n)).astype(np.float32), (0, 0), 8.0)
    stretch = stretch / (stretch.std() + 1e-9)
    surface = np.where(
        stretch > 0.9, Terrain.GRAVEL, np.where(stretch < -1.1, Terrain.SAND, Terrain.DIRT)
    )
    terrain[on_trail] = surface[on_trail]
    height -= 0.05 * on_trail  # the trail is worn a little lower

    # A pond away from the trails.
    pond = np.array([rng.uniform(18.0, 28.0), rng.uniform(20.0, 40.0)])
    in_pond = ((x - pond[0]) / 7.0) ** 2 + ((y - pond[1]) / 4.5) ** 2 < 1.0
    in_pond &= d_trail > TRAIL_WIDTH
    terrain[in_pond] = Terrain.WATER
    height[in_pond] = np.minimum(height[in_pond], float(np.median(height[in_pond])) - 0.2)

    hazard = in_pond.copy()
    if ditch:
        centre, across = _ditch_line(trails["A"])
        along = np.array([across[1], -across[0]])
        rel = np.stack([x - centre[0], y - centre[1]], -1)
        u, v = rel @ across, rel @ along  # u across the trail, v along it
        inside = (np.abs(u) < DITCH_HALF_LENGTH) & (np.abs(v) < DITCH_WIDTH / 2)
        # walls one sample wide, the floor flat
        depth = DITCH_DEPTH * np.clip((DITCH_WIDTH / 2 - np.abs(v)) / resolution, 0, 1)
        height[inside] -= depth[inside].astype(np.float32)
        hazard |= inside
        keep_trail_class = inside & on_trail
        terrain[keep_trail_class] = Terrain.DIRT

    obstacles = _scatter(rng, x, y, d_trail, height, terrain, resolution)
    hazard |= _obstacle_cells(obstacles, n, resolution)
    return World(height, terrain, hazard, obstacles, trails, seed, resolution, WORLD_ORIGIN, slope)


def _scatter(
    rng: np.random.Generator,
    x: np.ndarray,
    y: np.ndarray,
    d_trail: np.ndarray,
    height: np.ndarray,
    terrain: np.ndarray,
    res: float,
) -> Obstacles:
    """Rocks and trees, off the trails (rocks at least 1.5 m from a trail's edge, trees 3 m) and
    out of the water, at seeded samples. Rocks are boxes sunk 10 cm into the ground with seeded
    half extents and yaws; trees have a seeded trunk radius (0.15-0.35 m) and height (3-6 m) and
    crown radius (1.2-2.2 m)."""
    n = len(x)

    def place(count: int, clearance: float) -> np.ndarray:
        i = rng.integers(0, n, 6 * count)
        j = rng.integers(0, n, 6 * count)
        ok = (d_trail[i, j] > TRAIL_WIDTH / 2 + clearance) & (terrain[i, j] != Terrain.WATER)
        i, j = i[ok][:count], j[ok][:count]
        return np.column_stack([x[i, j], y[i, j], height[i, j]])

    rocks = place(260, 1.5)
    half = np.column_stack(
        [
            rng.uniform(0.25, 0.9, len(rocks)),
            rng.uniform(0.25, 0.7, len(rocks)),
            rng.uniform(0.2, 0.6, len(rocks)),
        ]
    )
    trees = place(420, 3.0)
    centre = rocks.copy()
    centre[:, 2] += half[:, 2] - 0.1  # sunk 10 cm into the ground
    return Obstacles(
        rock_centre=centre,
        rock_half=half,
        rock_yaw=rng.uniform(0.0, math.pi, len(rocks)),
        tree_base=trees - np.array([0.0, 0.0, 0.2]),
        tree_radius=rng.uniform(0.15, 0.35, len(trees)),
        tree_height=rng.uniform(3.0, 6.0, len(trees)),
        crown_radius=rng.uniform(1.2, 2.2, len(trees)),
    )


def _obstacle_cells(ob: Obstacles, n: int, res: float) -> np.ndarray:
    """The samples that rocks' footprints and trunks cover."""
    out = np.zeros((n, n), np.uint8)
    to_px = lambda p: (np.asarray(p) - np.array(WORLD_ORIGIN)) / res - 0.5  # noqa: E731
    for c, h, yaw in zip(ob.rock_centre, ob.rock_half, ob.rock_yaw, strict=True):
        box = cv2.boxPoints(((*to_px(c[:2]),), (2 * h[0] / res, 2 * h[1] / res), math.degrees(yaw)))
        cv2.fillConvexPoly(out, np.round(box * 16).astype(np.int32), 1, cv2.LINE_8, shift=4)
    for b, r in zip(ob.tree_base, ob.tree_radius, strict=True):
        px = np.round(to_px(b[:2]) * 16).astype(int)
        cv2.circle(
            out,
            (int(px[0]), int(px[1])),
            max(1, int(round(r / res * 16))),
            1,
            -1,
            cv2.LINE_8,
            shift=4,
        )
    return out.astype(bool)


def _on(line: np.ndarray, y: float) -> np.ndarray:
    """The point of a north-running polyline nearest to latitude `y`, and its heading."""
    k = int(np.argmin(np.abs(line[:, 1] - y)))
    d = line[min(k + 3, len(line) - 1)] - line[max(k - 3, 0)]
    return np.array([line[k, 0], line[k, 1], math.atan2(d[1], d[0])])


def _end(line: np.ndarray, back: float) -> np.ndarray:
    """The pose `back` metres before a polyline's end, heading along it."""
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    k = int(np.searchsorted(s, s[-1] - back))
    d = line[min(k + 3, len(line) - 1)] - line[max(k - 3, 0)]
    return np.array([line[k, 0], line[k, 1], math.atan2(d[1], d[0])])


SCENARIOS = ("trail-north", "trail-east", "ditch", "bypass-north", "short", "ditch-near")
DITCH_SCENARIOS = frozenset({"ditch", "ditch-near"})  # the scenarios whose world has the ditch


def scenario(name: str, world: World) -> Scenario:
    """A named start and goal in `world`:
    - `trail-north`: along trail A from the south to its far north (the paper's first goal);
    - `trail-east`: from the same start, along A then B to B's end (the paper's second);
    - `ditch`: from an alternative start on A, to a goal on A behind the ditch (the paper's third;
      the world must have the ditch); trail C goes round it;
    - `bypass-north`: the ditch scenario's start and goal with no ditch (a control);
    - `short`: 30 m along trail A (quick tests);
    - `ditch-near`: the ditch scenario started 11 m before the ditch (quick tests)."""
    a, b = world.trails["A"], world.trails["B"]
    pose = lambda p: (float(p[0]), float(p[1]), float(p[2]))  # noqa: E731
    if name == "trail-north":
        return Scenario(name, pose(_on(a, 8.0)), pose(_on(a, 108.0)))
    if name == "trail-east":
        return Scenario(name, pose(_on(a, 8.0)), pose(_end(b, 4.0)))
    if name == "ditch":
        return Scenario(name, pose(_on(a, 50.0)), pose(_on(a, 100.0)), ditch=True)
    if name == "bypass-north":
        return Scenario(name, pose(_on(a, 50.0)), pose(_on(a, 100.0)))
    if name == "ditch-near":
        return Scenario(name, pose(_on(a, 64.0)), pose(_on(a, 100.0)), ditch=True)
    if name == "short":
        return Scenario(name, pose(_on(a, 8.0)), pose(_on(a, 38.0)))
    raise ValueError(f"scenario: expected one of {', '.join(SCENARIOS)}, got {name!r}")


def build(name: str, seed: int = 0) -> tuple[World, Scenario]:
    """The world of `seed` for scenario `name` (with the ditch where the scenario needs it) and
    the scenario."""
    if name not in SCENARIOS:
        raise ValueError(f"scenario: expected one of {', '.join(SCENARIOS)}, got {name!r}")
    world = make_world(seed, ditch=name in DITCH_SCENARIOS)
    return world, scenario(name, world)
