"""The vehicle model (offroad.vehicle): the kinematic bicycle lands exactly on its
circle (and on a straight line when the wheels are straight), honours its steering-rate,
acceleration and speed limits, and rejects bad parameters and commands by name."""

from __future__ import annotations

import math

import pytest

from helpers import names
from offroad.planner import VehicleParams
from offroad.vehicle import BicycleParams, VehicleState, step, wrap_angle

P = BicycleParams()


def drive(state: VehicleState, steer: float, accel: float, n: int, p: BicycleParams = P):
    """The states after each of `n` steps under constant commands."""
    out = []
    for _ in range(n):
        state = step(state, steer, accel, p)
        out.append(state)
    return out


@pytest.mark.parametrize(
    ("steer", "speed"), [(0.3, 3.0), (-0.45, 4.5), (0.5, -1.5), (-0.1, -2.0), (1e-3, 5.0)]
)
def test_constant_steer_and_speed_stays_on_the_circle(steer: float, speed: float) -> None:
    x0, y0, h0 = 1.5, -2.0, 0.7
    start = VehicleState(x0, y0, h0, speed=speed, steer=steer)
    states = drive(start, steer, 0.0, 600)
    k = math.tan(steer) / P.wheelbase
    r = 1.0 / k
    cx, cy = x0 - r * math.sin(h0), y0 + r * math.cos(h0)  # the centre, left of the heading
    for n, s in enumerate(states, 1):
        arc = k * speed * P.dt * n  # heading turned after n steps
        assert s.speed == speed and s.steer == steer
        assert abs(wrap_angle(s.heading - (h0 + arc))) < 1e-9
        # The analytic point of the circle at that heading, and the distance to the centre.
        px, py = cx + r * math.sin(h0 + arc), cy - r * math.cos(h0 + arc)
        assert math.hypot(s.x - px, s.y - py) < 1e-9
        assert abs(math.hypot(s.x - cx, s.y - cy) - abs(r)) < 1e-9
    if abs(steer) >= 0.3:  # these go round their circle more than once
        assert abs(k * speed * P.dt * len(states)) > 2 * math.pi


@pytest.mark.parametrize("steer", [1e-12, 1e-9, 1e-6, 1e-4, 1.6e-3, -1.7e-3, 1.8e-3, 0.01])
def test_nearly_straight_steps_are_stable(steer: float) -> None:
    """Near k = 0 the series form of the arc agrees with the circle formula (and with the
    straight line as k -> 0)."""
    s0 = VehicleState(0.0, 0.0, 0.4, speed=5.0, steer=steer)
    s = step(s0, steer, 0.0, P)
    k, ds = math.tan(steer) / P.wheelbase, 5.0 * P.dt
    r = 1.0 / k
    x = r * (math.sin(0.4 + k * ds) - math.sin(0.4))
    y = -r * (math.cos(0.4 + k * ds) - math.cos(0.4))
    # The circle formula itself loses digits as r grows: compare to its own precision.
    tol = 1e-12 + 1e-15 * abs(r)
    assert abs(s.x - x) < tol and abs(s.y - y) < tol
    assert abs(s.heading - (0.4 + k * ds)) < 1e-15


def test_straight_wheels_drive_a_straight_line() -> None:
    h = -2.5
    states = drive(VehicleState(3.0, 4.0, h, speed=2.0), 0.0, 0.0, 200)
    for n, s in enumerate(states, 1):
        d = 2.0 * P.dt * n
        assert abs(s.x - (3.0 + d * math.cos(h))) < 1e-12
        assert abs(s.y - (4.0 + d * math.sin(h))) < 1e-12
        assert s.heading == wrap_angle(h)


def test_the_heading_stays_wrapped() -> None:
    states = drive(VehicleState(0.0, 0.0, 3.1, speed=5.0, steer=0.5), 0.5, 0.0, 400)
    assert all(-math.pi <= s.heading < math.pi for s in states)


def test_steering_slews_at_most_the_rate_and_stops_at_the_limit() -> None:
    states = drive(VehicleState(0.0, 0.0, 0.0, speed=1.0), 2.0, 0.0, 20)  # asks beyond the limit
    slew = P.max_steer_rate * P.dt
    steers = [0.0] + [s.steer for s in states]
    for n, (a, b) in enumerate(zip(steers[:-1], steers[1:], strict=True), 1):
        assert b - a <= slew + 1e-12
        assert b == pytest.approx(min(n * slew, P.max_steer), abs=1e-12)
    assert steers[-1] == P.max_steer
    back = drive(states[-1], -0.1, 0.0, 30)
    assert back[0].steer == pytest.approx(P.max_steer - slew)
    assert back[-1].steer == pytest.approx(-0.1)


def test_acceleration_and_speed_limits_forward_and_in_reverse() -> None:
    dt = P.dt
    # Speeding up forward: max_accel, up to max_speed.
    up = drive(VehicleState(0.0, 0.0, 0.0), 0.0, 100.0, 60)
    assert up[0].speed == pytest.approx(P.max_accel * dt)
    assert up[0].x == pytest.approx(0.5 * P.max_accel * dt**2)  # trapezoid from rest
    assert max(s.speed for s in up) == P.max_speed
    # Braking forward: max_decel.
    down = step(VehicleState(0.0, 0.0, 0.0, speed=4.0), 0.0, -100.0, P)
    assert down.speed == pytest.approx(4.0 - P.max_decel * dt)
    assert down.x == pytest.approx((4.0 + down.speed) / 2 * dt)
    # Speeding up backward: max_accel, down to -max_reverse_speed.
    rev = drive(VehicleState(0.0, 0.0, 0.0, speed=-1.0), 0.0, -100.0, 40)
    assert rev[0].speed == pytest.approx(-1.0 - P.max_accel * dt)
    assert min(s.speed for s in rev) == -P.max_reverse_speed
    assert rev[-1].x < 0
    # Braking backward (a positive command): max_decel.
    brake = step(VehicleState(0.0, 0.0, 0.0, speed=-2.0), 0.0, 100.0, P)
    assert brake.speed == pytest.approx(-2.0 + P.max_decel * dt)
    # A gentle command is applied as given.
    gentle = step(VehicleState(0.0, 0.0, 0.0, speed=1.0), 0.0, 0.5, P)
    assert gentle.speed == pytest.approx(1.0 + 0.5 * dt)


def test_braking_through_standstill_reverses_at_the_acceleration_limit() -> None:
    # 0.1 m/s forward, braking hard: stopped after 0.025 s at max_decel, then 0.025 s of
    # reversing at max_accel.
    s = step(VehicleState(0.0, 0.0, 0.0, speed=0.1), 0.0, -10.0, P)
    t_stop = 0.1 / P.max_decel
    rest = P.dt - t_stop
    assert s.speed == pytest.approx(-P.max_accel * rest)
    assert s.x == pytest.approx(0.5 * 0.1 * t_stop - 0.5 * P.max_accel * rest**2)


def test_from_vehicle_takes_the_geometry() -> None:
    v = VehicleParams(wheelbase=2.5, max_steer=0.4)
    p = BicycleParams.from_vehicle(v, max_speed=3.0)
    assert (p.wheelbase, p.max_steer, p.max_speed) == (2.5, 0.4, 3.0)
    assert p.min_turning_radius == pytest.approx(v.min_turning_radius)
    assert BicycleParams.from_vehicle(VehicleParams()) == BicycleParams()
    with pytest.raises(ValueError) as e:
        BicycleParams.from_vehicle(v, wheelbase=3.0)
    assert names(e.value, "wheelbase")
    with pytest.raises(TypeError):
        BicycleParams.from_vehicle(P)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "field",
    [
        "wheelbase",
        "max_steer",
        "max_steer_rate",
        "max_accel",
        "max_decel",
        "max_speed",
        "max_reverse_speed",
        "dt",
    ],
)
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, True, "1"])
def test_bad_params_name_the_field(field: str, bad: object) -> None:
    with pytest.raises(ValueError) as e:
        BicycleParams(**{field: bad})  # type: ignore[arg-type]
    assert names(e.value, field)


def test_steering_limit_below_a_right_angle() -> None:
    with pytest.raises(ValueError) as e:
        BicycleParams(max_steer=math.pi / 2)
    assert names(e.value, "max_steer")


@pytest.mark.parametrize("field", ["x", "y", "heading", "speed", "steer"])
def test_non_finite_states_name_the_field(field: str) -> None:
    with pytest.raises(ValueError) as e:
        VehicleState(**{"x": 0.0, "y": 0.0, "heading": 0.0, field: math.nan})
    assert names(e.value, field)


@pytest.mark.parametrize("arg", ["steer_cmd", "accel_cmd"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, None])
def test_bad_commands_name_the_argument(arg: str, bad: object) -> None:
    cmd = {"steer_cmd": 0.0, "accel_cmd": 0.0, arg: bad}
    with pytest.raises(ValueError) as e:
        step(VehicleState(0.0, 0.0, 0.0), params=P, **cmd)  # type: ignore[arg-type]
    assert names(e.value, arg)


def test_pose_and_front_axle() -> None:
    s = VehicleState(1.0, 2.0, math.pi / 2, speed=1.0)
    assert s.pose == (1.0, 2.0, math.pi / 2)
    fx, fy = s.front_axle(2.1)
    assert fx == pytest.approx(1.0) and fy == pytest.approx(4.1)
