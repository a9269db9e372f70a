"""The navigation step, shared by the simulated closed loop, bag runs and the ROS 2 node: one
perception tick turns a camera frame (RGB and its pixel-aligned point cloud in the map frame) at
the vehicle's pose into the drivable mask, the map, the global path and the local trajectory:

    frame -> segmentation -> tracker (or, when the track is lost, the reasoner) -> drivable
    mask -> points labelled -> voxelize + geometric check -> planning grid's changed cells ->
    D* Lite update, move start, replan -> Hybrid A* along the global path -> the trajectory,
    handed to the path follower (Stanley + PID).

`NavStack` holds that state. Whoever owns the vehicle sets `state` (pose and speed) and `t`
(seconds) before each `perceive_frame`, and calls `recover()` between ticks while there is no
trajectory. Faults never raise: a reasoner that raises, times out or finds nothing, or a frame
with no points, leaves the last good map and mask in place and is recorded (`faults`); the
speed limit drops to `fault_slowdown` of cruise, and to 0 after `fault_stop_after` seconds.
Each stage's time is recorded in `stage_seconds`. Every tunable comes from the configuration it
is built with (`offroad.config`: `NavConfig`, `PerceptionConfig`, `ControlConfig`).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from offroad.config import ControlConfig, GridConfig, NavConfig, PerceptionConfig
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
from offroad.vehicle import BicycleParams, VehicleState, footprint_at, footprint_points
from offroad.vlm.ask import ask
from offroad.vlm.reasoners import Reasoner


class PerceptionFault(Exception):
    """The reasoner gave no usable answer (it raised, or its answer names a failure)."""


@dataclass(frozen=True)
class Fault:
    """Something that went wrong during a run, at time `t`."""

    t: float
    kind: str  # "reasoner", "no points", "no global path", "no local plan", "recovery"
    message: str


def fault_counts(faults: Iterable[Fault]) -> dict[str, int]:
    """How many of `faults` there are of each kind, in the order the kinds first occur."""
    return dict(Counter(f.kind for f in faults))


class Sensed(Protocol):
    """A camera frame as the stack reads it: `rgb` (H, W, 3) uint8, `points` (H, W, 3)
    float32 in the map frame (NaN: no return), and `drivable` (H, W) bool ground truth where
    there is one (the simulator's; the oracle reasons from it), else None."""

    @property
    def rgb(self) -> np.ndarray: ...

    @property
    def points(self) -> np.ndarray: ...

    @property
    def drivable(self) -> np.ndarray | None: ...


@dataclass(frozen=True)
class SensorFrame:
    """A frame from a real sensor (a bag, a live camera): no ground truth."""

    rgb: np.ndarray
    points: np.ndarray
    drivable: np.ndarray | None = None


@dataclass
class Snapshot:
    """What one perception tick saw and decided, for pictures, animations and bags."""

    t: float
    pose: tuple[float, float, float]
    frame: Sensed
    segmentation: Segmentation | None
    drivable: np.ndarray
    asked: bool
    global_path: np.ndarray | None  # (K, 2) cells
    local: np.ndarray | None  # (K, 4) trajectory


class NavStack:
    """Perception, mapping and planning for a vehicle at `start` (x, y, heading: rear axle,
    map frame) bound for `goal` (x, y), with `segmenter` and `reasoner` (see the module's
    text), on a grid whose corner is `grid_origin`. `config`, `perception` and `control` (the
    path follower's) default to `offroad.config`'s defaults; `vehicle` to `VehicleParams()`.
    Every `record_every`-th perception tick (0: none) is handed to `on_snapshot`."""

    def __init__(
        self,
        segmenter: Segmenter,
        reasoner: Reasoner,
        start: tuple[float, float, float],
        goal: tuple[float, float],
        *,
        config: NavConfig | None = None,
        vehicle: VehicleParams | None = None,
        perception: PerceptionConfig | None = None,
        control: ControlConfig | None = None,
        propagator: Propagator | None = None,
        record_every: int = 0,
        on_snapshot: Callable[[NavStack, Snapshot], None] | None = None,
        grid_origin: tuple[float, float] = (0.0, 0.0),
    ):
        self.segmenter, self.reasoner = segmenter, reasoner
        self.config = cfg = config or NavConfig()
        self.vehicle = vehicle or VehicleParams()
        self.perception = perception or PerceptionConfig()
        self.control = control or ControlConfig()
        self.record_every = record_every
        self.goal = (float(goal[0]), float(goal[1]))
        self.bicycle = BicycleParams.from_vehicle(
            self.vehicle, dt=cfg.dt, max_speed=cfg.cruise_speed
        )
        self.grid = GridConfig(update=cfg.map_update, p_miss=cfg.map_p_miss).new_grid(grid_origin)
        geometry = GeometryCheck(
            max_step=cfg.hazard_step,
            max_spread=cfg.hazard_spread,
            min_points=cfg.hazard_min_points,
            grow=cfg.hazard_grow,
        )
        self.mapper = Mapper(
            self.grid,
            self.vehicle.width / 2,
            geometry if cfg.geometry else None,
            cfg.map_range,
            cfg.obstacle_range,
        )
        self.tracker = self._new_tracker(
            propagator or make_propagator("classical", segmenter, flow_width=cfg.track_flow_width)
        )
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
            obstacle_distance=cfg.obstacle_distance,
        )
        # When that finds nothing and the vehicle has stopped (a turn in a tight spot, say):
        # the footprint without the margin, and a longer search.
        exact = VehicleParams(
            v.wheelbase, min(v.max_steer, cfg.plan_steer), v.length, v.width, v.rear_overhang
        )
        self.tight_planner = HybridAStar(
            exact,
            time_limit=cfg.tight_time_limit,
            obstacle_weight=cfg.obstacle_weight,
            obstacle_distance=cfg.obstacle_distance,
        )
        # For plans that would back into ground never seen: never-observed cells are obstacles.
        self.seen_planner = HybridAStar(
            planned,
            time_limit=cfg.local_time_limit,
            obstacle_weight=cfg.obstacle_weight,
            obstacle_distance=cfg.obstacle_distance,
            unknown_is_obstacle=True,
        )
        self.follower = PathFollower(self.bicycle, self.control)
        self.state = VehicleState(*start, speed=0.0, steer=0.0)
        gx, gy = self.grid.world_to_cells(np.array([self.goal]))[0]
        self.goal_cell = (int(gx), int(gy))
        self.dstar: DStarLite | None = None
        self.global_path: np.ndarray | None = None
        self.trajectory: np.ndarray | None = None
        self.drivable: np.ndarray | None = None
        self.last_segmentation: Segmentation | None = None
        self.t = 0.0
        self.steps = 0
        self.faults: list[Fault] = []
        self.fault_since: float | None = None
        self.stage_seconds: dict[str, list[float]] = {
            k: []
            for k in ("render", "segment", "reason", "track", "map", "global", "local", "control")
        }
        self.on_snapshot = on_snapshot
        # Every local trajectory driven on (small arrays: a few kB each), for pictures.
        self.local_history: list[np.ndarray] = []
        self.perception_ticks = 0
        self.blocked_since: float | None = None
        self.frames_mapped = 0
        self._tight_at = -math.inf
        self._trajectory_t = -math.inf
        self._local_failed_at = -math.inf
        self.reasoner_calls = 0
        self._footprint = footprint_points(self.vehicle)
        self._fine_footprint = footprint_points(self.vehicle, spacing=cfg.footprint_spacing)

    def _new_tracker(self, propagator: Propagator) -> DrivableTracker:
        cfg = self.config
        return DrivableTracker(
            propagator,
            reset_every=self.perception.tracker_reset,
            min_area=cfg.track_min_area,
            min_fraction=cfg.track_min_fraction,
            min_agreement=cfg.track_agreement,
        )

    def goal_distance(self) -> float:
        return math.hypot(self.state.x - self.goal[0], self.state.y - self.goal[1])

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

    # -- the perception tick ----------------------------------------------------------------

    def _reason(self, rgb: np.ndarray, frame: Sensed, seg: Segmentation) -> np.ndarray:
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

    def perceive_frame(self, frame: Sensed) -> None:
        """One perception tick on `frame`, seen at the current `state` and `t`: mask, map,
        global and local plans."""
        self.perception_ticks += 1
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
                    else np.zeros(frame.rgb.shape[:2], bool),
                    asked,
                    None if self.global_path is None else self.global_path.copy(),
                    None if self.trajectory is None else self.trajectory.copy(),
                ),
            )

    def idle(self) -> None:
        """One control step's share of the stack at the current `t`: while there is no
        trajectory, `recover`. (The closed loop calls this at every control step.)"""
        if self.trajectory is None:
            self.recover()

    def idle_until(self, t: float) -> None:
        """The control steps of `dt` from the current `t` to the one nearest `t` (where the
        next tick is), each but that last one `idle`: what the closed loop does between two
        perception ticks, for a driver (a bag, a live node) that only sees the ticks. The
        clock advances by adding `dt`, as the closed loop's does, so that both see the same
        times."""
        dt = self.config.dt
        while self.t + dt < t + dt / 2:
            self.t += dt
            if self.t + dt < t + dt / 2:
                self.idle()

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
        cfg = self.config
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
        if self.trajectory is None and self.t - self._local_failed_at < cfg.local_retry:
            # The last search failed a moment ago on much the same map: wait, stopped.
            self._timed("local", t0)
            return
        try:
            try:
                local = self.local_planner.plan_along(
                    self.grid, self.state.pose, self.global_path, window=cfg.local_window
                )
            except NoPathError as e:
                if e.reason != "start_in_collision":
                    raise
                # The margin around the vehicle touches an obstacle: plan without it.
                local = self.tight_planner.plan_along(
                    self.grid, self.state.pose, self.global_path, window=cfg.local_window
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
                if (
                    abs(self.state.speed) < cfg.stopped_speed
                    and self.t - self._tight_at >= cfg.tight_retry
                ):
                    self._tight_at = self.t  # at most every `tight_retry`: a long search
                    try:
                        self.trajectory = self.tight_planner.plan_along(
                            self._unstuck_grid(),
                            self.state.pose,
                            self.global_path,
                            cfg.local_window,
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
                    self.grid, self.state.pose, self.global_path, cfg.local_window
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
        while it passes within `replan_reach` cells of the vehicle, none of its cells is
        occupied and it is at most `replan_margin` (a fraction) plus `replan_slack` metres
        longer than the new plan's `cost`; else the new plan `cells`. Noisy frames keep changing
        the map, and a path that flips between two ways round costs more than either."""
        cfg = self.config
        old = self.global_path
        if old is None or len(old) < 2:
            return cells
        d = np.abs(old - np.array(start)).max(axis=1)
        k = int(np.argmin(d))
        if d[k] > cfg.replan_reach:
            return cells
        rest = old[k:]
        if (self.mapper.planning.to_array()[rest[:, 1], rest[:, 0]] == OCCUPIED).any():
            return cells
        s = self.grid.cell_size
        length = float(np.hypot(*np.diff(rest, axis=0).T).sum()) * s
        if length > cost * (1.0 + cfg.replan_margin) + cfg.replan_slack:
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
        """A copy of the map with the cells within `unstuck_clearance` of the vehicle's
        footprint free, but for the geometric check's hazards, for the tight planner to find a
        way out from where the vehicle stands (labels, and the margin hazards are grown by, can
        overlap a vehicle that stands clear of everything)."""
        cells = self.grid.to_array()
        v, c = self.vehicle, self.config.unstuck_clearance
        grown = VehicleParams(
            v.wheelbase, v.max_steer, v.length + 2 * c, v.width + 2 * c, v.rear_overhang + c
        )
        spacing = self.config.footprint_spacing
        xy = footprint_at(self.state.pose, footprint_points(grown, spacing=spacing))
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
        still clear, and either it is a manoeuvre (it changes direction) with more than
        `manoeuvre_keep_remaining` metres to go, or it is younger than `local_max_age` with
        more than `local_keep_remaining` metres to go.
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
        if len(np.unique(tr[:, 3])) > 1 and remaining > cfg.manoeuvre_keep_remaining:
            return True
        return (
            self.t - self._trajectory_t < cfg.local_max_age and remaining > cfg.local_keep_remaining
        )

    def _still_clear(self, trajectory: np.ndarray | None) -> bool:
        """Whether the rest of `trajectory` (from the pose nearest the vehicle) is still
        collision-free on the map, checked at every `clear_check_stride`-th pose."""
        if trajectory is None or len(trajectory) < 2:
            return False
        d = np.hypot(trajectory[:, 0] - self.state.x, trajectory[:, 1] - self.state.y)
        rest = trajectory[int(np.argmin(d)) :: self.config.clear_check_stride]
        return len(rest) > 1 and not any(
            self.tight_planner.collides(self.grid, p[:3]) for p in rest
        )


__all__ = ["Fault", "NavStack", "PerceptionFault", "SensorFrame", "Sensed", "Snapshot"]
