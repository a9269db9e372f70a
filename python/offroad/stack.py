"""The navigation step, shared by the simulated closed loop, bag runs and the ROS 2 node: one
perception tick turns a camera frame (RGB and its pixel-aligned point cloud in the map frame) at
the vehicle's pose into the drivable mask, the map, the global path and the local trajectory:

    frame -> segmentation -> tracker (or, when the track is lost, the reasoner) -> drivable
    mask -> points labelled -> voxelize + geometric check -> planning grid's changed cells ->
    D* Lite update, move start, replan -> Hybrid A* along the global path -> the trajectory,
    handed to the path follower (Stanley + PID).

`NavStack` holds that state. Whoever owns the vehicle sets `state` (pose and speed) and `t`
(seconds) before each `perceive_frame`, and calls `recover()` between ticks while there is no
trajectory. Faults never raise: a reasoner that raises, times out or gives no usable answer,
or a frame with no points, leaves the last good map and mask in place and is recorded
(`faults`); the speed limit drops to `fault_slowdown` of cruise, and to 0 after
`fault_stop_after` seconds. A reasoner that finds nothing drivable in view has answered: the
frame is mapped as blocked (and recorded, as "nothing drivable").
Each stage's time is recorded in `stage_seconds`. Every tunable comes from the configuration it
is built with (`offroad.config`: `NavConfig`, `PerceptionConfig`, `ControlConfig`).
"""

from __future__ import annotations

import math
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from offroad.config import ControlConfig, GridConfig, NavConfig, PerceptionConfig
from offroad.control import PathFollower, smooth_trajectory
from offroad.mapping import GeometryCheck, Inflation, Mapper
from offroad.perception.pipeline import Segmentation, segment_frame, with_coarse
from offroad.perception.segmenters import Segmenter
from offroad.perception.tracking import DrivableTracker, Propagator, default_propagator
from offroad.planner import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    DStarLite,
    HybridAStar,
    LocalStats,
    NoPathError,
    OccupancyGrid,
    Plan,
    VehicleParams,
)
from offroad.vehicle import BicycleParams, VehicleState, footprint_at, footprint_points
from offroad.vlm.ask import ask
from offroad.vlm.parse import FAILURE_NONE
from offroad.vlm.prompts import build_prompt, prompt_spec
from offroad.vlm.reasoners import Reasoner


class PerceptionFault(Exception):
    """The reasoner gave no usable answer (it raised, or its answer names a failure)."""


@dataclass(frozen=True)
class Fault:
    """Something that went wrong during a run, at time `t`."""

    t: float
    # "reasoner", "nothing drivable", "no points", "no global path", "goal moved",
    # "no local plan", "collision ahead", "recovery"
    kind: str
    message: str


# The Hybrid A* searches with a stopped vehicle's larger budget (seconds each, where a search
# along the path takes milliseconds): a recovery's, timed apart from the routine ones. A tick's
# "long search" seconds are also in its "local".
LONG_SEARCHES = frozenset({"tight", "unstuck", "forward stopped", "seen tight"})


@dataclass(frozen=True)
class Search:
    """One Hybrid A* search of the loop at time `t`: which planner ran it (`local`, `tight`,
    `unstuck`, `seen`, or a recovery's), what came of it (`found`, or the `NoPathError`'s
    reason: `budget_exhausted`, `unreachable`, `start_in_collision`, `goal_in_collision`), and
    its work."""

    t: float
    planner: str
    outcome: str
    expansions: int
    seconds: float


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
    answer: tuple[int, ...] | None = None  # the numbers the reasoner named, when asked and answered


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
        # The prompt is built on every ask: a bad one is refused here, naming its setting.
        build_prompt(prompt_spec(cfg.prompt), [1], None, cfg.task, cfg.terrain, cfg.prompt_set)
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
            shadow=cfg.hazard_shadow,
        )
        self.mapper = Mapper(
            self.grid,
            self.vehicle.width / 2,
            geometry if cfg.geometry else None,
            cfg.map_range,
            cfg.obstacle_range,
            Inflation(cfg.cost_weight, cfg.cost_decay, cfg.cost_reach),
            cfg.overhead_clearance,
        )
        self.tracker = self._new_tracker(
            propagator or default_propagator(segmenter, flow_width=cfg.track_flow_width)
        )
        self._earlier_resets = 0  # of trackers replaced since (see `_restart_tracker`)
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
        exact = VehicleParams(
            v.wheelbase, min(v.max_steer, cfg.plan_steer), v.length, v.width, v.rear_overhang
        )

        def planner(vehicle: VehicleParams, stopped: bool, **options: bool) -> HybridAStar:
            """Hybrid A* for `vehicle` with the loop's obstacle cost and budget (a stopped
            vehicle's larger one when `stopped`)."""
            return HybridAStar(
                vehicle,
                time_limit=cfg.tight_time_limit if stopped else cfg.local_time_limit,
                max_expansions=cfg.tight_expansions if stopped else cfg.local_expansions,
                obstacle_weight=cfg.obstacle_weight,
                obstacle_distance=cfg.obstacle_distance,
                **options,
            )

        self.local_planner = planner(planned, False)
        # When that finds nothing and the vehicle has stopped (a turn in a tight spot, say):
        # the footprint without the margin, and a longer search.
        self.tight_planner = planner(exact, True)
        # For plans that would back into ground never seen: never-observed cells are
        # obstacles; with the exact footprint, for when the margin touches an obstacle.
        self.seen_planner = planner(planned, False, unknown_is_obstacle=True)
        self.seen_tight_planner = planner(exact, True, unknown_is_obstacle=True)
        # Or forward only, into ground never seen as the camera sees it coming, as a car would.
        self.forward_planner = planner(planned, False, allow_reverse=False)
        self.forward_stopped_planner = planner(planned, True, allow_reverse=False)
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
        # Per perception tick, each stage's seconds in it (see `TICK_STAGES`), and the stages
        # of the tick under way.
        self.tick_seconds: list[dict[str, float]] = []
        self._tick: dict[str, float] | None = None
        self.on_snapshot = on_snapshot
        # Every local trajectory driven on (small arrays: a few kB each), for pictures.
        self.local_history: list[np.ndarray] = []
        self.perception_ticks = 0
        self.blocked_since: float | None = None
        self.frames_mapped = 0
        self._tight_at = -math.inf
        self._trajectory_t = -math.inf
        self._planned_stopped = False  # whether the trajectory was planned at a standstill
        self._local_failed_at = -math.inf
        self.reasoner_calls = 0
        self.answer: list[int] | None = None  # the numbers the reasoner last named
        # The last Hybrid A* searches (what a failure report shows), and how many of each
        # planner and outcome there were.
        self.searches: deque[Search] = deque(maxlen=12)
        self.search_counts: Counter[tuple[str, str]] = Counter()
        # How many times each recovery behaviour ran (see `recover`).
        self.recoveries: Counter[str] = Counter()
        # The driven trail, a pose a control step (the way back for `back_up`), and its length.
        self.trail: deque[tuple[float, float, float]] = deque()
        self._trail_length = 0.0
        self._backup: np.ndarray | None = None  # the trajectory `back_up` set
        self._creep: np.ndarray | None = None  # the trajectory `creep_forward` set
        # Where the last recovery ran, and which behaviour of `recover`'s cycle comes next.
        self._recovery_at: tuple[float, float] | None = None
        self._recovery_next = 0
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
            max_age=cfg.track_max_age or None,
        )

    def _restart_tracker(self) -> None:
        """A new tracker on the same propagator: the next tick asks the reasoner."""
        self._earlier_resets += self.tracker.resets
        self.tracker = self._new_tracker(self.tracker.propagator)

    @property
    def tracker_resets(self) -> int:
        """How many times the trackers' memory was cleared (every `tracker_reset` frames)."""
        return self._earlier_resets + self.tracker.resets

    def goal_distance(self) -> float:
        return math.hypot(self.state.x - self.goal[0], self.state.y - self.goal[1])

    def _timed(self, stage: str, t0: float, extend: bool = False) -> None:
        """Counts the seconds since `t0` to `stage`: a new entry, or with `extend` added to the
        stage's last one (more of the same tick's work)."""
        seconds = time.perf_counter() - t0
        if extend and self.stage_seconds[stage]:
            self.stage_seconds[stage][-1] += seconds
        else:
            self.stage_seconds[stage].append(seconds)
        if self._tick is not None:
            self._tick[stage] = self._tick.get(stage, 0.0) + seconds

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
                terrain=self.config.terrain,
                prompt_set=self.config.prompt_set,
            )
        except Exception as e:  # a backend that raises is a fault, never a crash
            raise PerceptionFault(f"{type(e).__name__}: {e}") from e
        finally:
            self._timed("reason", t0)
        if answer.failure == FAILURE_NONE:
            # Nothing in view is drivable: an answer, not a failure. The frame is mapped as
            # blocked and the planners look for another way; as a failure it stopped the
            # vehicle where it stood, facing the same view, for good.
            self._fault("nothing drivable", "the reasoner found no drivable area in view")
            self.answer = []
            return np.zeros(rgb.shape[:2], bool)
        if answer.failure is not None:
            raise PerceptionFault(answer.failure)
        self.answer = list(answer.ids)
        return answer.mask

    def perceive_frame(self, frame: Sensed) -> None:
        """One perception tick on `frame`, seen at the current `state` and `t`: mask, map,
        global and local plans; its stages' seconds go on `tick_seconds`."""
        self._tick = {}
        t0 = time.perf_counter()
        try:
            self._perceive_frame(frame)
        finally:
            tick, self._tick = self._tick, None
            tick["tick"] = time.perf_counter() - t0
            self.tick_seconds.append(tick)

    def _perceive_frame(self, frame: Sensed) -> None:
        self.perception_ticks += 1
        recording = self.record_every > 0 and (self.perception_ticks - 1) % self.record_every == 0
        seg: Segmentation | None = None

        def segmentation(coarse: bool = False) -> Segmentation:
            """The frame's segmentation, made once: the fine masks every tick (the tracker and
            the map need them), the coarse level added on the ticks that ask the reasoner."""
            nonlocal seg
            t1 = time.perf_counter()
            made = seg is None
            if seg is None:
                fine = replace(self.perception, coarse=False)
                seg = segment_frame(self.segmenter, frame.rgb, fine, draw=False)
            if coarse and seg.regions.parts is None:
                seg = with_coarse(seg, self.perception, frame.points)
                if not made:  # the tick's segmentation, timed once: its coarse level added
                    self._timed("segment", t1, extend=True)
                    return seg
            if made:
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
                self._restart_tracker()

            def ask_reasoner(image: np.ndarray) -> np.ndarray:
                nonlocal asked, t0
                asked = True
                self.reasoner_calls += 1
                t1 = time.perf_counter()
                try:
                    return self._reason(image, frame, segmentation(coarse=True))
                finally:
                    t0 += time.perf_counter() - t1  # counted as "reason" (or "segment")

            segments = None
            if self.config.unjudged_unknown:
                # The tick segments the frame anyway (the map needs to know which pixels were
                # judged): the tracker snaps to those segments rather than making its own.
                t1 = time.perf_counter()
                segments = segmentation().labels
                t0 += time.perf_counter() - t1  # counted as "segment", not "track"
            step_ = self.tracker.update(frame.rgb, ask_reasoner, segments)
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
            judged = None
            if self.config.unjudged_unknown and seg is not None:
                # Pixels in none of the numbered masks were never judged: no evidence.
                judged = np.any(seg.regions.masks, axis=0)
            self.mapper.add_frame(frame.points, self.drivable, self.state.pose[:2], judged)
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
                    tuple(self.answer) if asked and ok and self.answer is not None else None,
                ),
            )

    def idle(self) -> None:
        """One control step's share of the stack at the current `t`: the pose goes on the
        driven trail, and while there is no trajectory, `recover`. (The closed loop calls this
        at every control step.)"""
        self._remember_pose()
        self._guard()
        if self.trajectory is None:
            self.recover()

    def _guard(self) -> None:
        """The collision monitor (as Nav2's): where the vehicle's exact footprint, carried on
        along its present motion (speed and steering) for its braking distance plus
        `guard_margin`, meets an obstacle on the map, the trajectory goes and the vehicle
        brakes; the next tick plans from where it stands. A plan is collision-free as planned,
        but the vehicle drives it only as closely as the controller tracks it. While it tracks
        a searched plan within the margin that plan was made with (`plan_margin`, counting the
        footprint's swing with the heading error), the plan's own poses over that distance are
        checked instead: a vehicle whose wheels have not yet turned into a plan's curve is not
        stopped for where its present steering would take it."""
        s, b = self.state, self.bicycle
        if self.trajectory is None or abs(s.speed) < 0.05:
            return
        reach = s.speed * s.speed / (2.0 * b.max_decel) + self.config.guard_margin
        k = self._plan_index()
        if k is not None:
            tr = self.trajectory
            ahead = tr[k:][np.hypot(*(tr[k:, :2] - tr[k, :2]).T) <= reach]
            if self._hits([tuple(p[:3]) for p in ahead], self.grid):
                self.trajectory = None
                self._fault(
                    "collision ahead", f"braking: the plan meets an obstacle within {reach:.1f} m"
                )
            return
        n = max(1, math.ceil(reach / 0.1))
        ds = math.copysign(reach / n, s.speed)
        x, y, h = s.pose
        turn = math.tan(s.steer) / b.wheelbase
        # Backing up along the driven trail, only hazards count (see `_hazard_grid`).
        grid = self._hazard_grid() if self._backing_up else self.grid
        poses = []
        for _ in range(n):
            h += ds * turn
            x, y = x + ds * math.cos(h), y + ds * math.sin(h)
            poses.append((x, y, h))
        if self._hits(poses, grid):
            self.trajectory = None
            self._fault("collision ahead", f"braking: an obstacle within {reach:.1f} m")

    def _hits(self, poses: list[tuple[float, float, float]], grid: OccupancyGrid) -> bool:
        """Whether the exact footprint at any of `poses` meets an obstacle of `grid` but for
        the labels' obstacles the vehicle touches where it stands (`_unstuck_grid`: a way out
        planned on that map is not stopped for them)."""
        if not any(self.tight_planner.collides(grid, p) for p in poses):
            return False
        freed = self._unstuck_grid(grid)
        return any(self.tight_planner.collides(freed, p) for p in poses)

    def _plan_index(self) -> int | None:
        """The nearest pose of the trajectory where the vehicle follows a searched plan (not a
        recovery's) within the margin it was planned with: its rear axle's distance from that
        pose plus the swing of its farthest corner with the heading error there; else None."""
        tr = self.trajectory
        if tr is None or tr is self._backup or tr is self._creep:
            return None
        s, v = self.state, self.vehicle
        d = np.hypot(tr[:, 0] - s.x, tr[:, 1] - s.y)
        k = int(np.argmin(d))
        dh = abs((s.heading - tr[k, 2] + math.pi) % (2 * math.pi) - math.pi)
        corner = math.hypot(max(v.length - v.rear_overhang, v.rear_overhang), v.width / 2)
        return k if float(d[k]) + corner * dh <= self.config.plan_margin else None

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
        """Called while no plan is found: every `recovery_after` seconds without one, the first
        recovery behaviour that applies (`recoveries` counts each):
        - out of a dead end: where the global path leads back the way the vehicle came, back
          up along the driven trail as far as the path follows it (at least `backup_distance`);
        - forget labels: the labels' obstacles (not the geometric check's) within
          `recovery_radius` of the vehicle go, and the tracker's memory with them, so that the
          next tick asks the reasoner again and the next frames map them anew (a wrong answer,
          carried from frame to frame by the tracker, can otherwise hold the vehicle for good);
        - back up `backup_distance` along the trail, for room to turn;
        - creep forward (`creep_forward`): a view from nearer gives other masks, and with them
          other answers, where the same view gives the same (at the start there is no trail to
          back along).
        Where the vehicle stays put (within `recovery_moved` of where the last one ran), the
        behaviours after the dead end's take turns in that order, as ROS navigation's
        recoveries escalate and cycle: a vehicle that stays put gets the next behaviour, not the
        same one (the reasoner gives the same view the same answer)."""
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
        back = self._path_back_along_trail()
        if back > 0 and self.back_up(max(back, cfg.backup_distance)):
            return  # a dead end: the way on is the way back
        here = (self.state.x, self.state.y)
        if self._recovery_at is None or math.dist(here, self._recovery_at) >= cfg.recovery_moved:
            self._recovery_next = 0  # a new place: the cycle starts again
        self._recovery_at = here
        cycle = (self.forget_labels, self.back_up, self.creep_forward)
        for k in range(len(cycle)):
            i = (self._recovery_next + k) % len(cycle)
            if cycle[i]():
                self._recovery_next = i + 1
                return

    def _path_back_along_trail(self) -> float:
        """How many metres of the driven trail, from the vehicle back, the global path runs
        along (within `backup_follow` of it): more than zero when the way on is the way the
        vehicle came, as out of a dead end."""
        if self.global_path is None or len(self.global_path) < 2 or not self.trail:
            return 0.0
        path = self.grid.cells_to_world(np.ascontiguousarray(self.global_path[:200]))
        trail = np.array([self.state.pose[:2], *[p[:2] for p in reversed(self.trail)]])
        d = np.hypot(trail[:, None, 0] - path[None, :, 0], trail[:, None, 1] - path[None, :, 1])
        near = d.min(axis=1) <= self.config.backup_follow
        # The path must lead back: its point a few metres on lies along the trail, behind.
        ahead = path[min(len(path) - 1, 15)]
        hx, hy = math.cos(self.state.heading), math.sin(self.state.heading)
        if (ahead[0] - self.state.x) * hx + (ahead[1] - self.state.y) * hy >= 0:
            return 0.0
        k = int(np.argmin(near)) if not near.all() else len(near)
        return float(np.hypot(*np.diff(trail[:k], axis=0).T).sum()) if k > 1 else 0.0

    def forget_labels(self) -> bool:
        """Recovery: forgets the labels' obstacles within `recovery_radius` (see `recover`);
        whether there were any."""
        cfg = self.config
        cells = self.grid.to_array()
        h, w = cells.shape
        cx, cy = self.centre_cell()
        r = int(cfg.recovery_radius / self.grid.cell_size)
        y0, y1, x0, x1 = max(0, cy - r), min(h, cy + r + 1), max(0, cx - r), min(w, cx + r + 1)
        window = cells[y0:y1, x0:x1] == OCCUPIED
        window &= ~self.mapper.hazard[y0:y1, x0:x1]
        iy, ix = np.nonzero(window)
        if not len(iy):
            return False
        cleared = self.grid.set_cells(np.column_stack([ix + x0, iy + y0]), UNKNOWN)
        # The tracker would carry the same answer onto the next frames and map the same
        # obstacles again: its memory goes too, so that the next tick asks the reasoner afresh.
        self._restart_tracker()
        self.recoveries["forget labels"] += 1
        self._fault(
            "recovery",
            f"forgot {len(cleared)} label obstacles within {cfg.recovery_radius:g} m; asking "
            "the reasoner again",
        )
        return True

    @property
    def _backing_up(self) -> bool:
        """Whether the vehicle follows the trajectory `back_up` set (no new plan took over)."""
        return self._backup is not None and self.trajectory is self._backup

    def _remember_pose(self) -> None:
        """Adds the vehicle's pose to the driven `trail` (not while backing up along it), which
        keeps its last `trail_length` metres."""
        if self._backing_up:
            return
        pose = self.state.pose
        if self.trail:
            step_ = math.dist(pose[:2], self.trail[-1][:2])
            if step_ < 0.05:
                return
            self._trail_length += step_
        self.trail.append(pose)
        while len(self.trail) > 2 and self._trail_length > self.config.trail_length:
            first = self.trail.popleft()
            self._trail_length -= math.dist(first[:2], self.trail[0][:2])

    def back_up(self, distance: float | None = None) -> bool:
        """Recovery: a trajectory backwards along the driven trail, up to `distance` metres
        (default `backup_distance`) and as far as the vehicle's footprint stays clear on the
        map, at `backup_speed`; the way the vehicle came is the one it can surely take back,
        and a few metres back give the planners room to turn. False (nothing set) when less
        than `backup_min` of it is clear."""
        cfg = self.config
        limit = cfg.backup_distance if distance is None else distance
        # With the planning margin around the footprint where there is room (the controller
        # tracks a reversed path less closely), else the exact footprint.
        grid = self._hazard_grid()
        rows, passed, length = self._trail_back(limit, self.local_planner, grid)
        if length < cfg.backup_min:
            rows, passed, length = self._trail_back(limit, self.tight_planner, grid)
        if length < cfg.backup_min:
            self._fault("recovery", f"no clear way back along the trail ({length:.1f} m)")
            return False
        for _ in range(passed):
            self.trail.pop()  # the trail now ends where the backing up will
        self.trail.append(rows[-1])
        self._trail_length = max(0.0, self._trail_length - length)
        self._backup = self._drive_recovery(
            _retrace(rows), "back up", f"backing up {length:.1f} m along the driven trail"
        )
        return True

    def creep_forward(self, distance: float | None = None) -> bool:
        """Recovery: a trajectory straight ahead, up to `distance` metres (default
        `creep_distance`) and as far as the footprint with the planning margin stays clear of
        the map's obstacles, at `backup_speed`. False (nothing set) when less than
        `backup_min` of it is clear."""
        cfg = self.config
        limit = cfg.creep_distance if distance is None else distance
        x, y, h = self.state.pose
        c, sn = math.cos(h), math.sin(h)
        rows = [(x, y, h, 1.0)]
        for k in range(1, int(limit / 0.1) + 1):
            pose = (x + 0.1 * k * c, y + 0.1 * k * sn, h)
            if self.local_planner.collides(self.grid, pose):
                break
            rows.append((*pose, 1.0))
        length = 0.1 * (len(rows) - 1)
        if length < cfg.backup_min:
            self._fault("recovery", f"no clear way ahead ({length:.1f} m)")
            return False
        self._creep = self._drive_recovery(
            np.array(rows), "creep forward", f"creeping {length:.1f} m forward for another view"
        )
        return True

    def _drive_recovery(self, trajectory: np.ndarray, name: str, message: str) -> np.ndarray:
        """Drives recovery `name`'s `trajectory` at `backup_speed` (counted in `recoveries`,
        `message` its fault); returns it."""
        cfg = self.config
        self.trajectory, self._trajectory_t = trajectory, self.t
        self.recoveries[name] += 1
        self._fault("recovery", message)
        self.follower.max_speed = min(cfg.backup_speed, self.speed_limit() or cfg.backup_speed)
        self.follower.set_path(trajectory)
        return trajectory

    def _hazard_grid(self) -> OccupancyGrid:
        """A copy of the map whose obstacles are the geometric check's own hazards only: what
        can block the way back along the driven trail. The vehicle stood at every pose of it,
        so labels mapped there since (a crown or tall grass its nose passed under or over, a
        wrong answer) do not."""
        cells = self.grid.to_array()
        cells[(cells == OCCUPIED) & ~self.mapper.hazard_core] = FREE
        return OccupancyGrid.from_array(cells, self.grid.cell_size, self.grid.origin)

    def _trail_back(
        self, limit: float, checker: HybridAStar, grid: OccupancyGrid
    ) -> tuple[list[tuple[float, float, float]], int, float]:
        """The poses back along the driven trail from the vehicle, every 0.1 m, up to `limit`
        metres and as far as `checker`'s footprint stays clear on `grid`; how many trail poses
        that passes, and its length."""
        poses = [self.state.pose, *reversed(self.trail)]
        rows: list[tuple[float, float, float]] = [poses[0]]
        passed, length = 0, 0.0
        for k in range(1, len(poses)):
            (x0, y0, h0), (x1, y1, h1) = rows[-1], poses[k]
            d = math.hypot(x1 - x0, y1 - y0)
            if d < 1e-6:
                passed = k
                continue
            dh = (h1 - h0 + math.pi) % (2 * math.pi) - math.pi
            n = max(1, math.ceil(d / 0.1))
            for i in range(1, n + 1):
                f = i / n
                pose = (x0 + f * (x1 - x0), y0 + f * (y1 - y0), h0 + f * dh)
                if length + d / n > limit or checker.collides(grid, pose):
                    return rows, passed, length
                rows.append(pose)
                length += d / n
            passed = k
        return rows, passed, length

    def plan(self) -> None:
        """Repairs the global path (D* Lite on the planning grid) and plans the local trajectory
        along it (Hybrid A* on the map)."""
        cfg = self.config
        self._remember_pose()
        t0 = time.perf_counter()
        start = self.centre_cell()
        changed = self.mapper.refresh_planning(self._keep())
        cost_cells, costs = self.mapper.refresh_costs()
        try:
            if self.dstar is None:
                self.dstar = DStarLite(
                    self.mapper.planning,
                    start,
                    self.goal_cell,
                    unknown_cost=cfg.unknown_cost,
                    costs=self.mapper.costs,
                )
            else:
                self.dstar.update(changed)
                if len(cost_cells):
                    self.dstar.set_costs(cost_cells, costs)
                self.dstar.move_start(start)
            plan = self._global_plan()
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
                local = self._search(self.local_planner, "local")
            except NoPathError as e:
                if e.reason != "start_in_collision":
                    raise
                # The margin around the vehicle touches an obstacle: plan without it.
                local = self._search(self.tight_planner, "tight")
            self.trajectory = local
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
                        self.trajectory = self._search(
                            self.tight_planner, "unstuck", self._unstuck_grid()
                        )
                        self._trajectory_t = self.t
                    except NoPathError as e2:
                        self._fault("no local plan", f"tight: {e2}")
        if self.trajectory is not None and self._reverses_blind(self.trajectory):
            # The camera looks ahead: ground behind the vehicle may never have been seen. A
            # plan that backs into it is replaced by one that only drives forward, or one on
            # seen ground only, or none.
            self.trajectory = None
            try:
                self.trajectory = self._replan_not_blind()
                self._trajectory_t = self.t
            except NoPathError as e3:
                self._local_failed_at = self.t
                self._fault("no local plan", f"seen ground only: {e3}")
        self._timed("local", t0)
        if self.trajectory is None:
            return
        self.blocked_since = None
        self._planned_stopped = abs(self.state.speed) < cfg.stopped_speed
        self.follower.max_speed = self.speed_limit() or self.bicycle.max_speed
        self.follower.set_path(self.trajectory)

    def _global_plan(self) -> Plan:
        """D* Lite's path to the goal or, while the map holds the goal occupied or cut off (a
        misjudged mask over the ground at the end of a trail, say), to the nearest cell it can
        reach within `goal_search` of the goal (as Nav2's planners' goal tolerance does): the
        run is over within `goal_tolerance` of the goal, not on its cell. At most `goal_tries`
        cells are tried a tick, nearest the goal first (the goal's own cell among them: a
        plan goes back to it once it is clear again). NoPathError when none can be reached."""
        assert self.dstar is not None
        try:
            return self.dstar.plan()
        except NoPathError as e:
            failed = e
        tried = {self.dstar.goal}
        for cell in self._near_goal():
            if len(tried) > self.config.goal_tries:
                break
            if cell in tried:
                continue
            tried.add(cell)
            self.dstar.set_goal(cell)
            try:
                plan = self.dstar.plan()
            except NoPathError:
                continue
            if cell != self.goal_cell:
                x, y = self.grid.cells_to_world(np.array([cell], np.int64))[0]
                d = math.dist((x, y), self.goal)
                self._fault(
                    "goal moved",
                    f"{failed}: planning to ({x:.1f}, {y:.1f}), {d:.1f} m from the goal",
                )
            return plan
        raise failed

    def _near_goal(self) -> list[tuple[int, int]]:
        """The cells within `goal_search` of the goal that the planning grid does not hold
        occupied, nearest the goal first."""
        gx, gy = self.goal_cell
        r = int(self.config.goal_search / self.grid.cell_size)
        h, w = self.grid.shape
        y0, y1, x0, x1 = max(gy - r, 0), min(gy + r + 1, h), max(gx - r, 0), min(gx + r + 1, w)
        if y0 >= y1 or x0 >= x1:
            return []
        iy, ix = np.nonzero(self.mapper.planning.to_array()[y0:y1, x0:x1] != OCCUPIED)
        dx, dy = ix + x0 - gx, iy + y0 - gy
        d2 = dx * dx + dy * dy
        keep = d2 <= r * r
        order = np.argsort(d2[keep], kind="stable")
        xs, ys = ix[keep][order] + x0, iy[keep][order] + y0
        return [(int(a), int(b)) for a, b in zip(xs, ys, strict=True)]

    def _replan_not_blind(self) -> np.ndarray:
        """A trajectory that does not back up blind: forward only (with a stopped vehicle's
        larger budget when it has stopped and the usual one ran out: a turn from a standstill
        into ground not yet seen, as at a start facing away from the way on); else on seen
        ground only; else, when that margin touches an obstacle or a stopped vehicle's turn
        needs more room than the search found, with the exact footprint and the larger budget
        on the map freed around the vehicle (as for the way out of a tight spot). NoPathError
        when none."""
        cfg = self.config
        # A stopped vehicle's long searches (both of them, this once) at most every
        # `tight_retry`.
        long = abs(self.state.speed) < cfg.stopped_speed and (
            self.t - self._tight_at >= cfg.tight_retry
        )
        if long:
            self._tight_at = self.t
        try:
            return self._search(self.forward_planner, "forward")
        except NoPathError as e:
            if e.reason == "budget_exhausted" and long:
                try:
                    return self._search(self.forward_stopped_planner, "forward stopped")
                except NoPathError:
                    pass
        try:
            return self._search(self.seen_planner, "seen")
        except NoPathError as e:
            if e.reason != "start_in_collision" and not long:
                raise
        self._tight_at = self.t
        return self._search(self.seen_tight_planner, "seen tight", self._unstuck_grid())

    def _search(
        self, planner: HybridAStar, name: str, grid: OccupancyGrid | None = None
    ) -> np.ndarray:
        """`planner.plan_along` from the vehicle's pose along the global path on `grid`
        (default: the map), recorded in `searches`; the trajectory, or NoPathError."""
        assert self.global_path is not None
        try:
            plan = planner.plan_along(
                self.grid if grid is None else grid,
                self.state.pose,
                self.global_path,
                window=self.config.local_window,
            )
        except NoPathError as e:
            self._record_search(name, e.reason, planner.last_stats)
            raise
        self._record_search(name, "found", plan.stats)
        return self._smoothed(plan.trajectory, planner, self.grid if grid is None else grid)

    def _smoothed(
        self, trajectory: np.ndarray, planner: HybridAStar, grid: OccupancyGrid
    ) -> np.ndarray:
        """`trajectory` smoothed (`smooth_trajectory`, `smooth_sigma`) where the smoothed one
        is as clear as the planned one was (`planner`'s footprint on `grid`, every pose), so
        that the vehicle may drive it faster; else as planned."""
        sigma = self.config.smooth_sigma
        if sigma <= 0.0:
            return trajectory
        smooth = smooth_trajectory(trajectory, sigma)
        if any(planner.collides(grid, p[:3]) for p in smooth):
            return trajectory
        return smooth

    def _record_search(self, name: str, outcome: str, stats: LocalStats) -> None:
        search = Search(round(self.t, 3), name, outcome, stats.expansions, stats.seconds)
        self.searches.append(search)
        self.search_counts[(name, outcome)] += 1
        if self._tick is not None and name in LONG_SEARCHES:
            self._tick["long search"] = self._tick.get("long search", 0.0) + stats.seconds

    def _committed(self, cells: np.ndarray, cost: float, start: tuple[int, int]) -> np.ndarray:
        """The global path to follow: the previous one from the point nearest the vehicle on,
        while it passes within `replan_reach` cells of the vehicle, none of its cells is
        occupied and it costs (on the cost map, as D* Lite counts) at most `replan_margin` (a
        fraction) plus `replan_slack` metres more than the new plan's `cost`, and the vehicle
        found a way along it; else the new plan `cells`. Noisy frames keep changing the map,
        and a path that flips between two ways round costs more than either."""
        cfg = self.config
        old = self.global_path
        if old is None or len(old) < 2:
            return cells
        if self.trajectory is None and self._local_failed_at > self._trajectory_t:
            # No way along the old path was found since the last trajectory: it may be one the
            # vehicle cannot take (a turn it has no room for, after a wrong answer that has
            # gone since), so the new plan takes over.
            return cells
        d = np.abs(old - np.array(start)).max(axis=1)
        k = int(np.argmin(d))
        if d[k] > cfg.replan_reach:
            return cells
        rest = old[k:]
        if (self.mapper.planning.to_array()[rest[:, 1], rest[:, 0]] == OCCUPIED).any():
            return cells
        # The old path's cost as the new plan's is counted: each move's length times the
        # entered cell's multiplier (1 plus its cost-map cost).
        moves = np.hypot(*np.diff(rest, axis=0).T) * self.grid.cell_size
        length = float((moves * (1.0 + self.mapper.costs[rest[1:, 1], rest[1:, 0]])).sum())
        if length > cost * (1.0 + cfg.replan_margin) + cfg.replan_slack:
            return cells
        return rest

    def _clear_under_vehicle(self) -> None:
        """The cells under the vehicle's footprint are passable and known: it stands on them.
        Labels that called them obstacles are overruled, and so are the geometric check's
        hazards there (a noisy frame's spread, or the margin hazards are grown by: the vehicle
        on a true hazard would have hit it); cells never seen (the camera looks ahead, not
        down) become free, so that the way the vehicle came counts as seen ground for a plan
        that backs up along it. A vehicle whose own cells were obstacles could find no plan
        out (Hybrid A*'s start in collision), and stood still for good."""
        xy = footprint_at(self.state.pose, self._fine_footprint)
        cells = np.unique(self.grid.world_to_cells(xy), axis=0)
        cells = cells[self.grid.contains(cells)]
        values = self.grid.to_array()[cells[:, 1], cells[:, 0]]
        cells = cells[values != FREE]
        if len(cells):
            self.grid.set_cells(cells, FREE)

    def _unstuck_grid(self, grid: OccupancyGrid | None = None) -> OccupancyGrid:
        """A copy of `grid` (default: the map) with the cells within `unstuck_clearance` of the
        vehicle's footprint free, but for the geometric check's hazards, for the tight planner
        to find a way out from where the vehicle stands (labels, and the margin hazards are
        grown by, can overlap a vehicle that stands clear of everything)."""
        cells = (self.grid if grid is None else grid).to_array()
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
        """Whether `trajectory` backs up more than `blind_backup` metres with the vehicle's
        back over cells never observed (or off the map). A short way back is taken, as ROS
        navigation's back-up behaviour does: the camera looks ahead, and the cells beside the
        way the vehicle came, a little behind it, are often never seen."""
        rows = np.flatnonzero(trajectory[:-1, 3] < 0)
        if not len(rows):
            return False
        back = trajectory[rows]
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
        blind = ~self.grid.contains(cells)
        ok = ~blind
        blind[ok] = self.grid.to_array()[cells[ok, 1], cells[ok, 0]] == UNKNOWN
        blind_row = blind.reshape(3, -1).any(axis=0)
        step = np.hypot(*(trajectory[rows + 1, :2] - back[:, :2]).T)
        return float(step[blind_row].sum()) > self.config.blind_backup

    def _keep_trajectory(self) -> bool:
        """Whether to go on with the current local trajectory instead of planning anew: it is
        still clear, and either it ends at the goal, or it is a manoeuvre (it changes direction,
        or it backs up) with more than `manoeuvre_keep_remaining` metres to go, or it is
        younger than `local_max_age` with more than `local_keep_remaining` metres to go (or,
        planned at a standstill, `manoeuvre_keep_remaining`).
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
        manoeuvre = len(np.unique(tr[:, 3])) > 1 or self._backing_up or tr is self._creep
        if manoeuvre and remaining > cfg.manoeuvre_keep_remaining:
            return True
        # A plan to the goal itself is kept to the end, and a plan made at a standstill for
        # `local_max_age` however short: near the goal or in a tight spot every plan is short,
        # and replacing it every tick leaves a stopped vehicle turning its wheels for each new
        # one without ever moving off.
        if math.dist(tr[-1, :2], self.goal) <= cfg.goal_tolerance and remaining > 0.0:
            return True
        young = self.t - self._trajectory_t < cfg.local_max_age
        if self._planned_stopped and young and remaining > cfg.manoeuvre_keep_remaining:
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
        # The way back along the trail is checked as `back_up` checked it, and a way out
        # planned past the labels the vehicle touches (`_unstuck_grid`) is not dropped for them.
        grid = self._hazard_grid() if trajectory is self._backup else self.grid
        return len(rest) > 1 and not self._hits([tuple(p[:3]) for p in rest], grid)


def _retrace(poses: list[tuple[float, float, float]]) -> np.ndarray:
    """`poses` (x, y, heading: the driven trail, from the vehicle back) as a trajectory (K, 4)
    with each row's direction: reverse where the way back runs against the heading (a stretch
    driven forward), forward where it runs along it (one driven in reverse, as in a turn)."""
    xyh = np.array(poses, dtype=float)
    step = np.diff(xyh[:, :2], axis=0)
    along = step[:, 0] * np.cos(xyh[:-1, 2]) + step[:, 1] * np.sin(xyh[:-1, 2])
    direction = np.where(along > 0.0, 1.0, -1.0)
    direction = np.append(direction, direction[-1]) if len(direction) else np.array([-1.0])
    return np.column_stack([xyh, direction])


__all__ = [
    "Fault",
    "NavStack",
    "PerceptionFault",
    "Search",
    "SensorFrame",
    "Sensed",
    "Snapshot",
]
