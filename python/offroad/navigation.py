"""The closed loop: one simulated run from a scenario's start to its goal, tick by tick.

Every control step (`NavConfig.dt`) the Stanley and PID controllers steer the kinematic bicycle
along the current local trajectory. Every `perception_every` steps, one perception tick:

    camera frame -> segmentation -> tracker (or, when the track is lost, the reasoner) ->
    drivable mask -> points labelled -> voxelize + geometric check -> planning grid's changed
    cells -> D* Lite update, move start, replan -> Hybrid A* along the global path -> the
    trajectory to the controllers.

The perception tick is `offroad.stack.NavStack`'s, which `Navigator` extends with the simulated
world and camera, the vehicle's motion, and the rules that end a run.

Faults never end a run by themselves: a reasoner that raises, times out or finds nothing, or a
frame with no points, leaves the last good map and mask in place; the vehicle slows to
`fault_slowdown` of its speed and stops if the fault lasts `fault_stop_after` seconds, and
goes on when perception recovers. No global path, or no local trajectory that is still clear,
stops the vehicle until one appears. A run
ends when the goal is reached, the vehicle touches a hazard (rock, trunk, water, ditch) or
comes within `world_margin` of the world's edge, it does not move for `stall_time` or get
nearer the goal for `detour_time`, or `max_time` passes. Each stage's time is recorded. (The
names are `offroad.config.NavConfig`'s fields.)
"""

from __future__ import annotations

import math
import resource
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from offroad.config import ControlConfig, NavConfig, PerceptionConfig
from offroad.perception.segmenters import Segmenter
from offroad.perception.tracking import Propagator
from offroad.planner import VehicleParams
from offroad.sim.camera import Camera, CameraParams
from offroad.sim.world import Scenario, World
from offroad.stack import Fault, NavStack, PerceptionFault, Search, Snapshot, fault_counts
from offroad.vehicle import footprint_at, step
from offroad.vlm.reasoners import Reasoner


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
    # Where the run ended, and what the planners last said: for the failure report.
    final_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    global_path: np.ndarray | None = None  # (K, 2) cells, the last global path
    trajectory: np.ndarray | None = None  # (K, 4), the last local trajectory
    searches: list[Search] = field(default_factory=list)  # the last Hybrid A* searches
    search_counts: dict[str, int] = field(default_factory=dict)  # "planner outcome": count
    recoveries: dict[str, int] = field(default_factory=dict)  # recovery behaviour: times run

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
        kinds = fault_counts(self.faults)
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
            "recoveries": self.recoveries,
            "searches": self.search_counts,
            "first_faults": [f.__dict__ for f in self.faults[:20]],
            "stages": stages,
            "peak_rss_mb": round(self.peak_rss_mb, 1),
        }


class Navigator(NavStack):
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
        control: ControlConfig | None = None,
        propagator: Propagator | None = None,
        seed: int = 0,
        record_every: int = 0,
        on_snapshot: Callable[[NavStack, Snapshot], None] | None = None,
    ):
        super().__init__(
            segmenter,
            reasoner,
            scenario.start,
            scenario.goal[:2],
            config=config,
            vehicle=vehicle,
            perception=perception,
            control=control,
            propagator=propagator,
            record_every=record_every,
            on_snapshot=on_snapshot,
        )
        self.world, self.scenario = world, scenario
        self.camera = camera or CameraParams()
        self._camera = Camera(self.camera)
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.distance = 0.0
        self.track: list[tuple[float, float, float, float, float]] = []
        self.best_distance = self.goal_distance()
        self.best_time = 0.0
        self._anchor, self._anchor_t = (self.state.x, self.state.y), 0.0
        self.outcome: tuple[bool, str] | None = None

    def perceive(self) -> None:
        """One perception tick: render the camera at the vehicle's pose, then the stack's."""
        t0 = time.perf_counter()
        frame = self._camera.render(self.world, self.state.pose, self.rng)
        self._timed("render", t0)
        self.perceive_frame(frame)

    def _hazard_hit(self) -> bool:
        xy = footprint_at(self.state.pose, self._footprint)
        return bool(self.world.hazard_at(xy[:, 0], xy[:, 1]).any())

    # -- the control step -----------------------------------------------------------------

    def step(self) -> bool:
        """One control step (and a perception tick when due). False once the run has ended."""
        if self.outcome is not None:
            return False
        cfg = self.config
        if self.steps % cfg.perception_every == 0:
            self.perceive()
        t0 = time.perf_counter()
        self.idle()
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
        elif not self.world.inside(self.state.x, self.state.y, cfg.world_margin):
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
            tracker_resets=self.tracker_resets,
            hazard_cells=self.mapper.hazard_cells,
            faults=self.faults,
            stage_seconds=self.stage_seconds,
            track=np.array(self.track).reshape(-1, 5),
            peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            final_distance=self.goal_distance(),
            final_pose=self.state.pose,
            global_path=None if self.global_path is None else self.global_path.copy(),
            trajectory=None if self.trajectory is None else self.trajectory.copy(),
            searches=list(self.searches),
            search_counts={f"{p} {o}": n for (p, o), n in sorted(self.search_counts.items())},
            recoveries=dict(self.recoveries),
        )


__all__ = ["Fault", "Navigator", "PerceptionFault", "RunResult", "Snapshot"]
