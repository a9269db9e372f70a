"""The closed loop: one simulated run from a scenario's start to its goal, tick by tick.

Every control step (`NavConfig.dt`) the Stanley and PID controllers steer the kinematic bicycle
along the current local trajectory. Every `perception_every` steps, one perception tick:

    camera frame -> segmentation -> tracker (or, when the track is lost, the reasoner) ->
    drivable mask -> points labelled -> voxelize + geometric check -> planning grid's changed
    cells -> D* Lite update, move start, replan -> Hybrid A* along the global path -> the
    trajectory to the controllers.

Faults never end a run by themselves: a reasoner that raises, times out or finds nothing, or a
frame with no points, leaves the last good map and mask in place; the vehicle slows to
`fault_slowdown` of its speed and stops if the fault lasts `fault_stop_after` seconds, and
goes on when perception recovers. No global path, or no local trajectory that is still clear,
stops the vehicle until one appears. A run
ends when the goal is reached, the vehicle touches a hazard (rock, trunk, water, ditch), it
does not move for `stall_time` or get nearer the goal for `detour_time`, or `max_time`
passes. Each stage's time is recorded.
"""

from __future__ import annotations

import math
import resource
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from offroad.config import GridConfig, NavConfig, PerceptionConfig
from offroad.control import PathFollower
from offroad.mapping import GeometryCheck, Mapper
from offroad.perception.pipeline import Segmentation, segment_frame
from offroad.perception.segmenters import Segmenter
from offroad.perception.tracking import DrivableTracker, Propagator, make_propagator
from offroad.planner import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    DStarLite,
    HybridAStar,
    NoPathError,
    OccupancyGrid,
    VehicleParams,
)
from offroad.sim.camera import CameraParams, Frame, render
from offroad.sim.vehicle import (
    BicycleParams,
    VehicleState,
    footprint_at,
    footprint_points,
    step,
)
from offroad.sim.world import Scenario, World
from offroad.vlm.ask import ask
from offroad.vlm.reasoners import Reasoner


class PerceptionFault(Exception):
    """The reasoner gave no usable answer (it raised, or its answer names a failure)."""


@dataclass(frozen=True)
class Fault:
    """Something that went wrong during a run, at simulated time `t`."""

    t: float
    kind: str  # "reasoner", "no points", "no global path", "no local plan", "recovery"
    message: str


@dataclass
class Snapshot:
    """What one perception tick saw and decided, for pictures and animations."""

    t: float
    pose: tuple[float, float, float]
    frame: Frame
    segmentation: Segmentation | None
    drivable: np.ndarray
    asked: bool
    global_path: np.ndarray | None  # (K, 2) cells
    local: np.ndarray | None  # (K, 4) trajectory


@dataclass
class RunResult:
    """The outcome of a run and what it measured."""

    scenario: str
    reasoner: str
    seed: int
    reached: bool
    reason: str
    sim_time: float
    wall_time: float
    distance: float
    perception_ticks: int
    reasoner_calls: int
    tracker_resets: int
    hazard_cells: int
    faults: list[Fault]
    stage_seconds: dict[str, list[float]]
    track: np.ndarray  # (T, 5): t, x, y, heading, speed
    peak_rss_mb: float
    final_distance: float

    def metrics(self) -> dict[str, object]:
        """The run as JSON-ready numbers: outcome, time, distance, calls, faults, timings."""
        stages = {
            k: {
                "mean_ms": 1e3 * float(np.mean(v)) if v else 0.0,
                "max_ms": 1e3 * float(np.max(v)) if v else 0.0,
                "calls": len(v),
            }
            for k, v in self.stage_seconds.items()
        }
        kinds: dict[str, int] = {}
        for f in self.faults:
            kinds[f.kind] = kinds.get(f.kind, 0) + 1
        return {
            "scenario": self.scenario,
            "reasoner": self.reasoner,
            "seed": self.seed,
            "reached": self.reached,
            "reason": self.reason,
            "sim_time_s": round(self.sim_time, 3),
            "wall_time_s": round(self.wall_time, 3),
            "distance_m": round(self.distance, 3),
            "final_distance_to_goal_m": round(self.final_distance, 3),
            "perception_ticks": self.perception_ticks,
            "reasoner_calls": self.reasoner_calls,
            "tracker_resets": self.tracker_resets,
            "hazard_cells": self.hazard_cells,
            "faults": kinds,
            "first_faults": [f.__dict__ for f in self.faults[:20]],
            "stages": stages,
            "peak_rss_mb": round(self.peak_rss_mb, 1),
        }


class Navigator:
    """One run of the loop in `world` for `scenario`, with `segmenter` and `reasoner`.

    `step()` advances one control step; `run()` steps until the run ends. Every
    `record_every`-th perception tick (0: none) is handed to `on_snapshot` as a `Snapshot`
    (the frame is large: keep what you need of it, not the snapshot)."""

    def __init__(
        self,
        world: World,
        scenario: Scenario,
        segmenter: Segmenter,
        reasoner: Reasoner,
        *,
        config: NavConfig | None = None,
        camera: CameraParams | None = None,
        vehicle: VehicleParams | None = None,
        perception: PerceptionConfig | None = None,
        propagator: Propagator | None = None,
        seed: int = 0,
        record_every: int = 0,
        on_snapshot: Callable[[Navigator, Snapshot], None] | None = None,
    ):
        self.world, self.scenario = world, scenario
        self.segmenter, self.reasoner = segmenter, reasoner
        self.config = cfg = config or NavConfig()
        self.camera = camera or CameraParams()
        self.vehicle = vehicle or VehicleParams()
        self.perception = perception or PerceptionConfig()
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.record_every = record_every
        self.bicycle = BicycleParams.from_vehicle(
            self.vehicle, dt=cfg.dt, max_speed=cfg.cruise_speed
        )
        self.grid = GridConfig(update=cfg.map_update, p_miss=cfg.map_p_miss).new_grid()
        self.mapper = Mapper(
            self.grid,
            self.vehicle.width / 2,
            GeometryCheck() if cfg.geometry else None,
            cfg.map_range,
            cfg.obstacle_range,
        )
        self.tracker = self._new_tracker(propagator or make_propagator("classical", segmenter))
        # Hybrid A* plans with a little less steering than the vehicle has, leaving the
        # controller room to correct (see `offroad.control.PathFollower`).
        # Its footprint is grown by `plan_margin` on every side, for the cells' quantisation
        # and the controller's tracking error.
        v, m = self.vehicle, cfg.plan_margin
        planned = VehicleParams(
            v.wheelbase,
            min(v.max_steer, cfg.plan_steer),
            v.length + 2 * m,
            v.width + 2 * m,
            v.rear_overhang + m,
        )
        self.local_planner = HybridAStar(
            planned,
            time_limit=cfg.local_time_limit,
            obstacle_weight=cfg.obstacle_weight,
            obstacle_distance=1.0,
        )
        # When that finds nothing and the vehicle has stopped (a turn in a tight spot, say):
        # the footprint without the margin, and a longer search.
        exact = VehicleParams(
            v.wheelbase, min(v.max_steer, cfg.plan_steer), v.length, v.width, v.rear_overhang
        )
        self.tight_planner = HybridAStar(
            exact, time_limit=cfg.tight_time_limit, obstacle_weight=cfg.obstacle_weight
        )
        # For plans that would back into ground never seen: never-observed cells are obstacles.
        self.seen_planner = HybridAStar(
            planned,
            time_limit=cfg.local_time_limit,
            obstacle_weight=cfg.obstacle_weight,
            unknown_is_obstacle=True,
        )
        self.follower = PathFollower(self.bicycle)
        self.state = VehicleState(*scenario.start, speed=0.0, steer=0.0)
        self.goal_cell = tuple(
            int(v) for v in self.grid.world_to_cells(np.array([scenario.goal[:2]]))[0]
        )
        self.dstar: DStarLite | None = None
        self.global_path: np.ndarray | None = None
        self.trajectory: np.ndarray | None = None
        self.drivable: np.ndarray | None = None
        self.last_segmentation: Segmentation | None = None
        self.t = 0.0
        self.steps = 0
        self.distance = 0.0
        self.faults: list[Fault] = []
        self.fault_since: float | None = None
        self.stage_seconds: dict[str, list[float]] = {
            k: []
            for k in ("render", "segment", "reason", "track", "map", "global", "local", "control")
        }
        self.on_snapshot = on_snapshot
        # Every local trajectory driven on (small arrays: a few kB each), for pictures.
        self.local_history: list[np.ndarray] = []
        self.track: list[tuple[float, float, float, float, float]] = []
        self.best_distance = self.goal_distance()
        self.best_time = 0.0
        self._anchor, self._anchor_t = (self.state.x, self.state.y), 0.0
        self.outcome: tuple[bool, str] | None = None
        self.perception_ticks = 0
        self.blocked_since: float | None = None
        self.frames_mapped = 0
        self._tight_at = -math.inf
        self._trajectory_t = -math.inf
        self._local_failed_at = -math.inf
        self.reasoner_calls = 0
        self._footprint = footprint_points(self.vehicle)
        self._fine_footprint = footprint_points(self.vehicle, spacing=0.1)

    # -- helpers ---------------------------------------------------------------------------

    def _new_tracker(self, propagator: Propagator) -> DrivableTracker:
        return DrivableTracker(
            propagator,
            reset_every=self.perception.tracker_reset,
            min_agreement=self.config.track_agreement,
        )

    def goal_distance(self) -> float:
        return math.hypot(
            self.state.x - self.scenario.goal[0], self.state.y - self.scenario.goal[1]
        )

    def _timed(self, stage: str, t0: float) -> None:
        self.stage_seconds[stage].append(time.perf_counter() - t0)

    def _fault(self, kind: str, message: str) -> None:
        self.faults.append(Fault(round(self.t, 3), kind, message))
        if self.fault_since is None:
            self.fault_since = self.t

    def centre_cell(self) -> tuple[int, int]:
        """The grid cell of the vehicle's centre (the point D* Lite plans for)."""
        v, s = self.vehicle, self.state
        a = v.length / 2 - v.rear_overhang
        c = np.array([[s.x + a * math.cos(s.heading), s.y + a * math.sin(s.heading)]])
        ix, iy = self.grid.world_to_cells(c)[0]
        w, h = self.grid.shape[1], self.grid.shape[0]
        return int(np.clip(ix, 0, w - 1)), int(np.clip(iy, 0, h - 1))

    def _keep(self) -> list[tuple[int, int]]:
        """The cells inflation must not cover: a disc around the vehicle, and the goal."""
        cx, cy = self.centre_cell()
        r = int(math.ceil(self.vehicle.width / 2 / self.grid.cell_size))
        h, w = self.grid.shape
        disc = [
            (cx + dx, cy + dy)
            for dx in range(-r, r + 1)
            for dy in range(-r, r + 1)
            if dx * dx + dy * dy <= r * r and 0 <= cx + dx < w and 0 <= cy + dy < h
        ]
        return [*disc, self.goal_cell]

    def speed_limit(self) -> float:
        """The cruise speed, less while perception is failing, 0 once it has failed for
        `fault_stop_after` seconds or before any frame has been mapped."""
        cfg = self.config
        if self.frames_mapped == 0:
            return 0.0  # no frame has been mapped yet: nothing to drive on
        if self.fault_since is None:
            return cfg.cruise_speed
        if self.t - self.fault_since >= cfg.fault_stop_after:
            return 0.0
        return cfg.cruise_speed * cfg.fault_slowdown

    def _hazard_hit(self) -> bool:
        xy = footprint_at(self.state.pose, self._footprint)
        return bool(self.world.hazard_at(xy[:, 0], xy[:, 1]).any())

    # -- the perception tick ----------------------------------------------------------------

    def _reason(self, rgb: np.ndarray, frame: Frame, seg: Segmentation) -> np.ndarray:
        t0 = time.perf_counter()
        try:
            answer = ask(
                self.reasoner,
                rgb,
                seg,
                self.config.prompt,
                task=self.config.task,
                points=frame.points,
                labels=frame.drivable,
            )
        except Exception as e:  # a backend that raises is a fault, never a crash
            raise PerceptionFault(f"{type(e).__name__}: {e}") from e
        finally:
            self._timed("reason", t0)
        if answer.failure is not None:
            raise PerceptionFault(answer.failure)
        return answer.mask

    def perceive(self) -> None:
        """One perception tick: frame, mask, map, global and local plans."""
        self.perception_ticks += 1
        t0 = time.perf_counter()
        frame = render(self.world, self.state.pose, self.camera, self.rng)
        self._timed("render", t0)
        recording = self.record_every > 0 and (self.perception_ticks - 1) % self.record_every == 0
        seg: Segmentation | None = None

        def segmentation() -> Segmentation:
            nonlocal seg
            if seg is None:
                t1 = time.perf_counter()
                seg = segment_frame(self.segmenter, frame.rgb, self.perception)
                self._timed("segment", t1)
            return seg

        asked = False
        ok = True
        t0 = time.perf_counter()
        if not np.isfinite(frame.points).any():
            # Nothing seen (a blinded or failed sensor): nothing to ask about or to map.
            self._fault("no points", "the frame has no returns")
            self._timed("track", t0)
            self.plan()
            return
        try:
            if self.tracker.frames > 0 and self.drivable is None:
                # The first frames' reasoner calls all failed: start the track again.
                self.tracker = self._new_tracker(self.tracker.propagator)

            def ask_reasoner(image: np.ndarray) -> np.ndarray:
                nonlocal asked
                asked = True
                self.reasoner_calls += 1
                return self._reason(image, frame, segmentation())

            step_ = self.tracker.update(frame.rgb, ask_reasoner)
            self.drivable = step_.mask
        except PerceptionFault as e:
            ok = False
            self._fault("reasoner", str(e))
            if self.tracker.reasoner_calls == 0:
                self.drivable = None  # nothing good yet: start the track over next tick
        self._timed("track", t0)
        if asked:
            self.last_segmentation = seg
        if seg is None and (recording or self.config.unjudged_unknown):
            segmentation()

        if ok and self.drivable is not None:
            t0 = time.perf_counter()
            points = frame.points
            if self.config.unjudged_unknown and seg is not None:
                # Pixels in none of the numbered masks were never judged: no evidence.
                judged = np.any(seg.regions.masks, axis=0)
                points = np.where(judged[..., None], points, np.float32(np.nan))
            self.mapper.add_frame(points, self.drivable, self.state.pose[:2])
            self.frames_mapped += 1
            self._timed("map", t0)
        if ok:
            self.fault_since = None
        self.plan()
        if self.trajectory is not None and (
            not self.local_history or self.local_history[-1] is not self.trajectory
        ):
            self.local_history.append(self.trajectory)
        if recording and self.on_snapshot is not None:
            self.on_snapshot(
                self,
                Snapshot(
                    self.t,
                    self.state.pose,
                    frame,
                    seg,
                    self.drivable
                    if self.drivable is not None
                    else np.zeros(frame.labels.shape, bool),
                    asked,
                    None if self.global_path is None else self.global_path.copy(),
                    None if self.trajectory is None else self.trajectory.copy(),
                ),
            )

    def recover(self) -> None:
        """Called while no plan is found: after `recovery_after` seconds, forget the labels'
        obstacles (not the geometric check's) within `recovery_radius` of the vehicle, so that
        the next frames map them again; frames that called the way ahead not drivable by
        mistake can otherwise hold the vehicle for good."""
        cfg = self.config
        if self.trajectory is not None:
            self.blocked_since = None
            return
        if self.blocked_since is None:
            self.blocked_since = self.t
            return
        if self.t - self.blocked_since < cfg.recovery_after:
            return
        self.blocked_since = self.t
        cells = self.grid.to_array()
        h, w = cells.shape
        cx, cy = self.centre_cell()
        r = int(cfg.recovery_radius / self.grid.cell_size)
        y0, y1, x0, x1 = max(0, cy - r), min(h, cy + r + 1), max(0, cx - r), min(w, cx + r + 1)
        window = cells[y0:y1, x0:x1] == OCCUPIED
        window &= ~self.mapper.hazard[y0:y1, x0:x1]
        iy, ix = np.nonzero(window)
        cleared = self.grid.set_cells(np.column_stack([ix + x0, iy + y0]), UNKNOWN)
        self._fault(
            "recovery", f"forgot {len(cleared)} label obstacles within {cfg.recovery_radius:g} m"
        )

    def plan(self) -> None:
        """Repairs the global path (D* Lite on the planning grid) and plans the local trajectory
        along it (Hybrid A* on the map)."""
        t0 = time.perf_counter()
        start = self.centre_cell()
        changed = self.mapper.refresh_planning(self._keep())
        try:
            if self.dstar is None:
                self.dstar = DStarLite(self.mapper.planning, start, self.goal_cell)
            else:
                self.dstar.update(changed)
                self.dstar.move_start(start)
            plan = self.dstar.plan()
            self.global_path = self._committed(plan.cells, plan.cost, start)
        except (NoPathError, ValueError) as e:
            self.global_path = None
            self._fault("no global path", str(e))
        self._timed("global", t0)
        if self.global_path is None:
            self.trajectory = None
            return
        t0 = time.perf_counter()
        self._clear_under_vehicle()
        if self._keep_trajectory():
            self._timed("local", t0)
            return
        if self.trajectory is None and self.t - self._local_failed_at < self.config.local_retry:
            # The last search failed a moment ago on much the same map: wait, stopped.
            self._timed("local", t0)
            return
        try:
            try:
                local = self.local_planner.plan_along(
                    self.grid, self.state.pose, self.global_path, window=self.config.local_window
                )
            except NoPathError as e:
                if e.reason != "start_in_collision":
                    raise
                # The margin around the vehicle touches an obstacle: plan without it.
                local = self.tight_planner.plan_along(
                    self.grid, self.state.pose, self.global_path, window=self.config.local_window
                )
            self.trajectory = local.trajectory
            self._trajectory_t = self.t
        except NoPathError as e:
            # Keep to the last trajectory while it stays clear; when stopped, try the tight
            # planner; otherwise stop.
            self._local_failed_at = self.t
            self._fault("no local plan", str(e))
            if not self._still_clear(self.trajectory):
                self.trajectory = None
                if abs(self.state.speed) < 0.1 and self.t - self._tight_at >= 2.0:
                    self._tight_at = self.t  # at most every 2 s: it is a long search
                    try:
                        self.trajectory = self.tight_planner.plan_along(
                            self._unstuck_grid(),
                            self.state.pose,
                            self.global_path,
                            self.config.local_window,
                        ).trajectory
                        self._trajectory_t = self.t
                    except NoPathError as e2:
                        self._fault("no local plan", f"tight: {e2}")
        if self.trajectory is not None and self._reverses_blind(self.trajectory):
            # The camera looks ahead: ground behind the vehicle may never have been seen. A
            # plan that backs into it is replaced by one on seen ground only, or none.
            self.trajectory = None
            try:
                self.trajectory = self.seen_planner.plan_along(
                    self.grid, self.state.pose, self.global_path, self.config.local_window
                ).trajectory
                self._trajectory_t = self.t
            except NoPathError as e3:
                self._local_failed_at = self.t
                self._fault("no local plan", f"seen ground only: {e3}")
        self._timed("local", t0)
        if self.trajectory is None:
            return
        self.blocked_since = None
        self.follower.max_speed = self.speed_limit() or self.bicycle.max_speed
        self.follower.set_path(self.trajectory)

    def _committed(self, cells: np.ndarray, cost: float, start: tuple[int, int]) -> np.ndarray:
        """The global path to follow: the previous one from the point nearest the vehicle on,
        while none of its cells is occupied and it is at most `replan_margin` (a fraction) plus
        2 m longer than the new plan's `cost`; else the new plan `cells`. Noisy frames keep
        changing the map, and a path that flips between two ways round costs more than either."""
        old = self.global_path
        if old is None or len(old) < 2:
            return cells
        d = np.abs(old - np.array(start)).max(axis=1)
        k = int(np.argmin(d))
        if d[k] > 3:
            return cells
        rest = old[k:]
        if (self.mapper.planning.to_array()[rest[:, 1], rest[:, 0]] == OCCUPIED).any():
            return cells
        s = self.grid.cell_size
        length = float(np.hypot(*np.diff(rest, axis=0).T).sum()) * s
        if length > cost * (1.0 + self.config.replan_margin) + 2.0:
            return cells
        return rest

    def _clear_under_vehicle(self) -> None:
        """The cells under the vehicle's footprint are passable (it stands on them): labels
        that called them obstacles are overruled, and so is the margin the geometric check grows
        its hazards by; the hazards themselves are not."""
        xy = footprint_at(self.state.pose, self._fine_footprint)
        cells = np.unique(self.grid.world_to_cells(xy), axis=0)
        cells = cells[self.grid.contains(cells)]
        values = self.grid.to_array()[cells[:, 1], cells[:, 0]]
        cells = cells[values == OCCUPIED]
        if len(cells):
            cells = cells[~self.mapper.hazard_core[cells[:, 1], cells[:, 0]]]
        if len(cells):
            self.grid.set_cells(cells, FREE)

    def _unstuck_grid(self) -> OccupancyGrid:
        """A copy of the map with the cells within 0.1 m of the vehicle's footprint free, but
        for the geometric check's hazards, for the tight planner to find a way out from where
        the vehicle stands (labels, and the margin hazards are grown by, can overlap a vehicle
        that stands clear of everything)."""
        cells = self.grid.to_array()
        v = self.vehicle
        grown = VehicleParams(
            v.wheelbase, v.max_steer, v.length + 0.2, v.width + 0.2, v.rear_overhang + 0.1
        )
        xy = footprint_at(self.state.pose, footprint_points(grown, spacing=0.1))
        under = self.grid.world_to_cells(xy)
        under = under[self.grid.contains(under)]
        # The geometric check's own hazards stay: a plan out must not run through a trunk.
        under = under[~self.mapper.hazard_core[under[:, 1], under[:, 0]]]
        cells[under[:, 1], under[:, 0]] = np.where(
            cells[under[:, 1], under[:, 0]] == OCCUPIED, FREE, cells[under[:, 1], under[:, 0]]
        )
        return OccupancyGrid.from_array(cells, self.grid.cell_size, self.grid.origin)

    def _reverses_blind(self, trajectory: np.ndarray) -> bool:
        """Whether the vehicle's back, on any backward row of `trajectory`, is over a cell
        never observed."""
        back = trajectory[trajectory[:, 3] < 0]
        if not len(back):
            return False
        v = self.vehicle
        c, sn = np.cos(back[:, 2]), np.sin(back[:, 2])
        pts = []
        for side in (-v.width / 2, 0.0, v.width / 2):
            pts.append(
                np.column_stack(
                    [
                        back[:, 0] - v.rear_overhang * c - side * sn,
                        back[:, 1] - v.rear_overhang * sn + side * c,
                    ]
                )
            )
        cells = self.grid.world_to_cells(np.vstack(pts))
        inside = self.grid.contains(cells)
        if not inside.all():
            return True
        return bool((self.grid.to_array()[cells[:, 1], cells[:, 0]] == UNKNOWN).any())

    def _keep_trajectory(self) -> bool:
        """Whether to go on with the current local trajectory instead of planning anew: it is
        still clear, and either it is a manoeuvre (it changes direction) not yet done, or it
        is younger than `local_max_age` with more than `local_keep_remaining` metres to go.
        Replanning every tick makes a vehicle dither between manoeuvres that each start with a
        different nudge."""
        tr, cfg = self.trajectory, self.config
        if tr is None or self.follower.done or not self._still_clear(tr):
            return False
        d = np.hypot(tr[:, 0] - self.state.x, tr[:, 1] - self.state.y)
        k = int(np.argmin(d))
        remaining = (
            float(np.hypot(*np.diff(tr[k:, :2], axis=0).T).sum()) if k < len(tr) - 1 else 0.0
        )
        if len(np.unique(tr[:, 3])) > 1 and remaining > 0.5:
            return True
        return (
            self.t - self._trajectory_t < cfg.local_max_age and remaining > cfg.local_keep_remaining
        )

    def _still_clear(self, trajectory: np.ndarray | None) -> bool:
        """Whether the rest of `trajectory` (from the pose nearest the vehicle) is still
        collision-free on the map."""
        if trajectory is None or len(trajectory) < 2:
            return False
        d = np.hypot(trajectory[:, 0] - self.state.x, trajectory[:, 1] - self.state.y)
        rest = trajectory[int(np.argmin(d)) :: 5]
        return len(rest) > 1 and not any(
            self.tight_planner.collides(self.grid, p[:3]) for p in rest
        )

    # -- the control step -----------------------------------------------------------------

    def step(self) -> bool:
        """One control step (and a perception tick when due). False once the run has ended."""
        if self.outcome is not None:
            return False
        cfg = self.config
        if self.steps % cfg.perception_every == 0:
            self.perceive()
        t0 = time.perf_counter()
        if self.trajectory is None:
            self.recover()
        if self.trajectory is None or self.speed_limit() == 0.0:
            # No plan, or perception failing too long: brake to a standstill, wheels held.
            b = self.bicycle
            steer = self.state.steer
            accel = min(max(-self.state.speed / b.dt, -b.max_decel), b.max_decel)
        else:
            steer, accel, _info = self.follower.command(self.state)
        before = self.state
        self.state = step(self.state, steer, accel, self.bicycle)
        self._timed("control", t0)
        self.distance += math.hypot(self.state.x - before.x, self.state.y - before.y)
        self.t += cfg.dt
        self.steps += 1
        self.track.append(
            (self.t, self.state.x, self.state.y, self.state.heading, self.state.speed)
        )
        self._judge()
        return self.outcome is None

    def _judge(self) -> None:
        cfg = self.config
        d = self.goal_distance()
        if d <= cfg.goal_tolerance:
            self.outcome = (True, "reached the goal")
        elif self._hazard_hit():
            self.outcome = (False, f"hit a hazard at ({self.state.x:.1f}, {self.state.y:.1f})")
        elif not self.world.inside(self.state.x, self.state.y, 1.0):
            self.outcome = (False, "left the world")
        elif self.t >= cfg.max_time:
            self.outcome = (False, f"time limit ({cfg.max_time:g} s)")
        else:
            # Stalled: not moved `stall_progress` metres in `stall_time`, or (a detour may lead
            # away from the goal for a while) not got nearer the goal in `detour_time`.
            if d < self.best_distance - cfg.stall_progress:
                self.best_distance, self.best_time = d, self.t
            here = (self.state.x, self.state.y)
            if math.dist(here, self._anchor) >= cfg.stall_progress:
                self._anchor, self._anchor_t = here, self.t
            if self.t - self._anchor_t >= cfg.stall_time:
                self.outcome = (False, f"did not move for {cfg.stall_time:g} s")
            elif self.t - self.best_time >= cfg.detour_time:
                self.outcome = (False, f"no nearer the goal for {cfg.detour_time:g} s")

    def run(self, on_step: Callable[[Navigator], None] | None = None) -> RunResult:
        """Steps until the run ends; `on_step` is called after every control step."""
        started = time.perf_counter()
        while self.step():
            if on_step is not None:
                on_step(self)
        assert self.outcome is not None
        reached, reason = self.outcome
        return RunResult(
            scenario=self.scenario.name,
            reasoner=getattr(self.reasoner, "name", type(self.reasoner).__name__),
            seed=self.seed,
            reached=reached,
            reason=reason,
            sim_time=self.t,
            wall_time=time.perf_counter() - started,
            distance=self.distance,
            perception_ticks=self.perception_ticks,
            reasoner_calls=self.reasoner_calls,
            tracker_resets=self.tracker.resets,
            hazard_cells=self.mapper.hazard_cells,
            faults=self.faults,
            stage_seconds=self.stage_seconds,
            track=np.array(self.track).reshape(-1, 5),
            peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            final_distance=self.goal_distance(),
        )


__all__ = ["Fault", "Navigator", "PerceptionFault", "RunResult", "Snapshot"]
