"""A Gymnasium environment over the simulator, so that others can put their own policies in the
loop: observation = the camera frame and the vehicle state, action = steering and acceleration.

`OffroadEnv(scenario="short", camera=CameraParams(...))`: each `step(action)` applies the
steering command (rad, clipped to the steering limit; the steering rate limit applies) and the
acceleration (m/s^2, clipped to the limits) for `control_steps` bicycle steps, then renders the
camera. Reward: metres of progress toward the goal this step, -10 on touching a hazard, +10 on
reaching the goal. Terminated on the goal or a hazard; truncated after `max_steps`.
Observation: {"image": (H, W, 3) uint8 RGB, "state": [x, y, heading, speed, steer, goal_dx,
goal_dy] float32}. `info` carries the ground-truth labels; `env.frame` is the whole last
camera `Frame` (its point cloud too).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from offroad.planner import VehicleParams
from offroad.sim.camera import Camera, CameraParams, Frame
from offroad.sim.world import SCENARIOS, build
from offroad.vehicle import BicycleParams, VehicleState, footprint_at, footprint_points, step


class OffroadEnv(gym.Env[dict[str, Any], np.ndarray]):
    """The simulated world as a Gymnasium environment (see the module's docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        scenario: str = "short",
        camera: CameraParams | None = None,
        vehicle: VehicleParams | None = None,
        control_steps: int = 2,
        max_steps: int = 1000,
        goal_tolerance: float = 2.0,
        render_mode: str | None = None,
    ):
        if scenario not in SCENARIOS:
            raise ValueError(f"scenario: expected one of {', '.join(SCENARIOS)}, got {scenario!r}")
        if not (isinstance(control_steps, int) and control_steps >= 1):
            raise ValueError(f"control_steps: expected a positive integer, got {control_steps!r}")
        if not (isinstance(max_steps, int) and max_steps >= 1):
            raise ValueError(f"max_steps: expected a positive integer, got {max_steps!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: expected None or 'rgb_array', got {render_mode!r}")
        self.scenario_name = scenario
        self.camera = camera or CameraParams()
        self._camera = Camera(self.camera)
        self.vehicle = vehicle or VehicleParams()
        self.bicycle = BicycleParams.from_vehicle(self.vehicle)
        self.control_steps, self.max_steps = control_steps, max_steps
        self.goal_tolerance = goal_tolerance
        self.render_mode = render_mode
        h, w = self.camera.height, self.camera.width
        b = self.bicycle
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0, 255, (h, w, 3), np.uint8),
                "state": spaces.Box(-np.inf, np.inf, (7,), np.float32),
            }
        )
        self.action_space = self._actions = spaces.Box(
            np.array([-b.max_steer, -b.max_decel], np.float32),
            np.array([b.max_steer, b.max_accel], np.float32),
        )
        self._footprint = footprint_points(self.vehicle)
        self._world_seed: int | None = None
        self._frame: Frame | None = None

    def _obs(self) -> dict[str, np.ndarray]:
        s, g = self.state, self.scen.goal
        state = np.array(
            [s.x, s.y, s.heading, s.speed, s.steer, g[0] - s.x, g[1] - s.y], np.float32
        )
        assert self._frame is not None
        return {"image": self._frame.rgb, "state": state}

    def _info(self) -> dict[str, Any]:
        assert self._frame is not None
        return {"labels": self._frame.labels, "distance_to_goal": self._distance()}

    @property
    def frame(self) -> Frame | None:
        """The last rendered camera frame (RGB, point cloud, labels)."""
        return self._frame

    def _distance(self) -> float:
        return math.hypot(self.state.x - self.scen.goal[0], self.state.y - self.scen.goal[1])

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        world_seed = 0 if seed is None else int(seed)
        if self._world_seed != world_seed:
            self.world, self.scen = build(self.scenario_name, world_seed)
            self._world_seed = world_seed
        self.state = VehicleState(*self.scen.start, speed=0.0, steer=0.0)
        self.steps = 0
        self._frame = self._camera.render(self.world, self.state.pose, self.np_random)
        return self._obs(), self._info()

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,) or not np.isfinite(a).all():
            raise ValueError(f"action: expected 2 finite numbers (steer, accel), got {action!r}")
        a = np.clip(a, self._actions.low, self._actions.high)
        before = self._distance()
        hit = False
        for _ in range(self.control_steps):
            self.state = step(self.state, float(a[0]), float(a[1]), self.bicycle)
            xy = footprint_at(self.state.pose, self._footprint)
            if self.world.hazard_at(xy[:, 0], xy[:, 1]).any() or not self.world.inside(
                self.state.x, self.state.y, 1.0
            ):
                hit = True
                break
        self.steps += 1
        self._frame = self._camera.render(self.world, self.state.pose, self.np_random)
        after = self._distance()
        reached = after <= self.goal_tolerance
        reward = float(before - after) + (10.0 if reached else 0.0) - (10.0 if hit else 0.0)
        terminated = reached or hit
        truncated = not terminated and self.steps >= self.max_steps
        info = self._info()
        info["hazard"] = hit
        info["reached"] = reached
        return self._obs(), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array" and self._frame is not None:
            return self._frame.rgb
        return None
