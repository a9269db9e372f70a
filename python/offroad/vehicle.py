"""The vehicle model, below both control and the simulator: a kinematic bicycle about the rear
axle, with steering-rate, acceleration and speed limits, integrated exactly on arcs; its state,
parameters and footprint, and `wrap_angle`.

A state is the rear axle's pose ``(x, y, heading)`` in the map frame (metres, radians, heading
counter-clockwise from +x, kept in [-pi, pi)), the signed speed along the heading (negative:
reversing) and the front wheels' steering angle (positive: left). ``step`` advances it by one
period ``dt``: the steering slews toward its command at most ``max_steer_rate * dt`` and stays
within ``max_steer``; the acceleration is limited to ``max_accel`` while the speed's magnitude
grows and to ``max_decel`` while it shrinks (braking, forward or in reverse), and the speed to
``[-max_reverse_speed, max_speed]``; then the rear axle moves the step's distance along the
exact circular arc of curvature ``tan(steer) / wheelbase`` (a straight line when that is 0).
With constant steering and speed every step therefore lands exactly on the circle of radius
``wheelbase / tan(steer)``, as the planner's motion primitives do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from numbers import Real

import numpy as np

from offroad.planner import VehicleParams


def wrap_angle(a: float) -> float:
    """`a` wrapped to [-pi, pi), as the planner wraps headings."""
    w = (a + math.pi) % (2.0 * math.pi) - math.pi
    return w - 2.0 * math.pi if w >= math.pi else w


def _sinc(u: float) -> float:
    """sin(u) / u, with its series near 0 (exact to double precision for |u| < 1e-4)."""
    if abs(u) < 1e-4:
        return 1.0 - u * u / 6.0
    return math.sin(u) / u


def _finite(name: str, v: object) -> float:
    """`v` as a float, or a ValueError naming `name` if it is not a finite real number."""
    if isinstance(v, bool) or not isinstance(v, Real) or not math.isfinite(v):
        raise ValueError(f"{name}: expected a finite number, got {v!r}")
    return float(v)


# The planner's default vehicle, whose wheelbase and steering limit the bicycle's defaults are.
_DEFAULT_VEHICLE = VehicleParams()


@dataclass(frozen=True)
class BicycleParams:
    """The simulated vehicle's geometry and limits (metres, radians, seconds). The wheelbase and
    steering limit default to those of the planner's default `VehicleParams()`."""

    wheelbase: float = _DEFAULT_VEHICLE.wheelbase  # rear axle to front axle
    max_steer: float = _DEFAULT_VEHICLE.max_steer  # steering limit each way, in (0, pi/2)
    max_steer_rate: float = 1.0  # rad/s
    max_accel: float = 2.0  # m/s^2 while the speed's magnitude grows
    max_decel: float = 4.0  # m/s^2 while it shrinks (braking), either direction of travel
    max_speed: float = 5.0  # m/s forward
    max_reverse_speed: float = 2.0  # m/s backward (a magnitude)
    dt: float = 0.05  # seconds per step

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, Real) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{f.name}: expected a finite positive number, got {v!r}")
        if self.max_steer >= math.pi / 2:
            raise ValueError(f"max_steer: expected an angle in (0, pi/2), got {self.max_steer!r}")

    @classmethod
    def from_vehicle(cls, vehicle: VehicleParams, **limits: float) -> BicycleParams:
        """The bicycle of `vehicle` (its wheelbase and steering limit); `limits` sets the other
        fields (max_steer_rate, max_accel, ...) where the defaults do not fit."""
        if not isinstance(vehicle, VehicleParams):
            raise TypeError(f"vehicle: expected a VehicleParams, got {type(vehicle).__name__}")
        for name in ("wheelbase", "max_steer"):
            if name in limits:
                raise ValueError(f"{name}: taken from vehicle, not given separately")
        return cls(wheelbase=vehicle.wheelbase, max_steer=vehicle.max_steer, **limits)

    @property
    def min_turning_radius(self) -> float:
        """Radius of the rear axle's tightest circle, metres."""
        return self.wheelbase / math.tan(self.max_steer)


@dataclass(frozen=True)
class VehicleState:
    """The rear axle's pose, the signed speed (m/s, negative reversing) and the steering angle."""

    x: float
    y: float
    heading: float
    speed: float = 0.0
    steer: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            _finite(f.name, getattr(self, f.name))

    @property
    def pose(self) -> tuple[float, float, float]:
        """(x, y, heading) of the rear axle."""
        return (self.x, self.y, self.heading)

    def front_axle(self, wheelbase: float) -> tuple[float, float]:
        """The front axle's centre, `wheelbase` ahead of the rear axle along the heading."""
        return (
            self.x + wheelbase * math.cos(self.heading),
            self.y + wheelbase * math.sin(self.heading),
        )


def _speed_step(v0: float, accel: float, p: BicycleParams, dt: float) -> tuple[float, float]:
    """(speed after `dt`, signed distance driven) from speed `v0` under the command `accel`,
    with the acceleration and speed limits of `p`. The speed is piecewise linear in time (a
    braking phase may end at standstill and go on, speeding up, the other way), and the
    distance is its exact integral: the trapezoid where nothing saturates."""
    if v0 != 0.0 and accel != 0.0 and (accel > 0.0) != (v0 > 0.0):
        # Braking: at most max_decel until standstill, then speeding up the other way.
        a = math.copysign(min(abs(accel), p.max_decel), accel)
        t_stop = abs(v0 / a)
        if t_stop >= dt:
            v1 = v0 + a * dt
            return v1, 0.5 * (v0 + v1) * dt
        v1, ds = _speed_step(0.0, accel, p, dt - t_stop)
        return v1, 0.5 * v0 * t_stop + ds
    # Speeding up (or holding): at most max_accel, up to the speed limit of this direction.
    direction = 1.0 if (v0 > 0.0 or (v0 == 0.0 and accel >= 0.0)) else -1.0
    limit = p.max_speed if direction > 0 else p.max_reverse_speed
    u0 = abs(v0)
    a = min(abs(accel), p.max_accel)
    if a > 0.0 and u0 + a * dt > limit:
        t_hit = (limit - u0) / a
        u1, dist = limit, 0.5 * (u0 + limit) * t_hit + limit * (dt - t_hit)
    else:
        u1 = u0 + a * dt
        dist = 0.5 * (u0 + u1) * dt
    return direction * u1, direction * dist


def step(
    state: VehicleState, steer_cmd: float, accel_cmd: float, params: BicycleParams
) -> VehicleState:
    """`state` one period `params.dt` later under the commands `steer_cmd` (radians, positive
    left) and `accel_cmd` (m/s^2 along the heading: positive speeds up forward or brakes a
    reversing vehicle).

    The steering angle reached after the slew is held for the whole step. A speed beyond the
    limits (a state built by hand) is first brought within them."""
    if not isinstance(state, VehicleState):
        raise TypeError(f"state: expected a VehicleState, got {type(state).__name__}")
    if not isinstance(params, BicycleParams):
        raise TypeError(f"params: expected a BicycleParams, got {type(params).__name__}")
    steer_cmd = _finite("steer_cmd", steer_cmd)
    accel_cmd = _finite("accel_cmd", accel_cmd)
    p, dt = params, params.dt

    target = min(max(steer_cmd, -p.max_steer), p.max_steer)
    slew = p.max_steer_rate * dt
    steer = state.steer + min(max(target - state.steer, -slew), slew)
    steer = min(max(steer, -p.max_steer), p.max_steer)

    v0 = min(max(state.speed, -p.max_reverse_speed), p.max_speed)
    v1, ds = _speed_step(v0, accel_cmd, p, dt)
    v1 = min(max(v1, -p.max_reverse_speed), p.max_speed)

    # The exact arc: the chord of length ds * sinc(dh / 2) at the mean heading h + dh / 2.
    dh = ds * math.tan(steer) / p.wheelbase
    chord = ds * _sinc(0.5 * dh)
    mid = state.heading + 0.5 * dh
    return VehicleState(
        x=state.x + chord * math.cos(mid),
        y=state.y + chord * math.sin(mid),
        heading=wrap_angle(state.heading + dh),
        speed=v1,
        steer=steer,
    )


def footprint_points(vehicle: VehicleParams, spacing: float = 0.2) -> np.ndarray:
    """Points covering the vehicle's rectangle in its rear-axle frame, (P, 2)."""
    xs = np.linspace(
        -vehicle.rear_overhang,
        vehicle.length - vehicle.rear_overhang,
        max(2, math.ceil(vehicle.length / spacing) + 1),
    )
    ys = np.linspace(
        -vehicle.width / 2, vehicle.width / 2, max(2, math.ceil(vehicle.width / spacing) + 1)
    )
    return np.array([(x, y) for x in xs for y in ys])


def footprint_at(pose: tuple[float, float, float], offsets: np.ndarray) -> np.ndarray:
    """`offsets` ((P, 2), rear-axle frame, e.g. `footprint_points`) placed at rear-axle `pose`
    (x, y, heading): (P, 2) map-frame points."""
    x, y, h = pose
    c, sn = math.cos(h), math.sin(h)
    return np.column_stack(
        [x + c * offsets[:, 0] - sn * offsets[:, 1], y + sn * offsets[:, 0] + c * offsets[:, 1]]
    )
