"""Path tracking (offroad.control) on the simulated bicycle: Stanley on straight lines,
circles, an S-curve and in reverse; PathFollower through cusps and on Hybrid A* plans to a
stop; the windowed nearest-point search on paths that come back close to (or over) themselves;
PID anti-windup; the speed profile; and bad input, by name.

The errors printed (run with -s) are what the bounds were chosen from."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from helpers import names
from offroad.config import ControlConfig
from offroad.control import (
    PID,
    FollowInfo,
    PathFollower,
    Stanley,
    smooth_trajectory,
    speed_profile,
    split_at_cusps,
)
from offroad.planner import HybridAStar, VehicleParams, cluttered_window
from offroad.vehicle import BicycleParams, VehicleState, step, wrap_angle

P = BicycleParams()
CONTROL = ControlConfig()  # the path follower as the closed loop runs it
SPACING = 0.1


def stanley(**changes: float) -> Stanley:
    """Stanley for the vehicle `P` with the follower's settings, but for `changes`."""
    return Stanley.from_config(P, replace(CONTROL, **changes))


def advance(pose: tuple[float, float, float], k: float, s: float) -> tuple[float, float, float]:
    """`pose` moved `s` metres (signed) along the arc of curvature `k` (the planner's rule)."""
    x, y, h = pose
    if abs(k * s) < 1e-12:
        return (x + s * math.cos(h), y + s * math.sin(h), h)
    r = 1.0 / k
    return (
        x + r * (math.sin(h + k * s) - math.sin(h)),
        y - r * (math.cos(h + k * s) - math.cos(h)),
        h + k * s,
    )


def arcs(start: tuple[float, float, float], pieces: list[tuple[float, float]]) -> np.ndarray:
    """A (K, 4) rear-axle trajectory along `pieces` (curvature, signed length), every 0.1 m,
    rows on the exact arcs, the direction of each row's motion to the next (the last row's:
    the last piece's)."""
    rows, pose = [], start
    for k, length in pieces:
        d = 1.0 if length >= 0 else -1.0
        n = max(1, round(abs(length) / SPACING))
        for m in range(n):
            q = advance(pose, k, length * m / n)
            rows.append((q[0], q[1], wrap_angle(q[2]), d))
        pose = advance(pose, k, length)
    rows.append((pose[0], pose[1], wrap_angle(pose[2]), rows[-1][3]))
    return np.array(rows)


def distance_to(path: np.ndarray, x: float, y: float) -> float:
    """Distance from (x, y) to the polyline through `path`'s rows (all of it, brute force)."""
    a, d = path[:-1, :2], np.diff(path[:, :2], axis=0)
    l2 = np.maximum((d**2).sum(1), 1e-18)
    t = np.clip(((x - a[:, 0]) * d[:, 0] + (y - a[:, 1]) * d[:, 1]) / l2, 0.0, 1.0)
    return float(np.sqrt((x - a[:, 0] - t * d[:, 0]) ** 2 + (y - a[:, 1] - t * d[:, 1]) ** 2).min())


def stanley_drive(path, state: VehicleState, speed: float, steps: int, stanley=None):
    """Drive `steps` steps at constant `speed` steered by Stanley; returns the front (guide)
    errors Stanley reported, the rear axle's distance from `path` after each step, and the
    last state."""
    st = stanley or Stanley.from_config(P, CONTROL)
    st.set_path(path)
    errors, rear = [], []
    for _ in range(steps):
        out = st.steer(state)
        state = step(state, out.steer, (speed - state.speed) / P.dt, P)
        errors.append(out.cross_track_error)
        rear.append(distance_to(path, state.x, state.y))
    return np.array(errors), np.array(rear), state


def follow(traj, state: VehicleState | None = None, max_steps: int = 4000, **options):
    """Drive `traj` with a PathFollower until it is done (or `max_steps`); returns the
    follower, the states (the first one included) and the infos."""
    f = PathFollower(P, replace(CONTROL, **options))
    f.set_path(traj)
    state = state or VehicleState(*traj[0, :3])
    states, infos = [state], []
    for _ in range(max_steps):
        steer, accel, info = f.command(state)
        infos.append(info)
        if info.done:
            break
        state = step(state, steer, accel, P)
        states.append(state)
    return f, states, infos


# --- Stanley -------------------------------------------------------------------------------


@pytest.mark.parametrize("offset", [1.0, -1.0])
def test_stanley_converges_onto_a_straight_line(offset: float) -> None:
    line = arcs((0.0, 0.0, 0.0), [(0.0, 80.0)])
    e, rear, _ = stanley_drive(line, VehicleState(0.0, offset, 0.0, speed=3.0), 3.0, 400)
    settled = int(np.flatnonzero(np.abs(e) >= 0.05)[-1]) + 1  # below 0.05 m from here on
    print(
        f"line from {offset:+} m: |e| < 0.05 m after {settled * P.dt:.2f} s, "
        f"then max |e| {np.abs(e[settled:]).max():.4f} m, rear {rear[settled:].max():.4f} m"
    )
    assert 0 < settled * P.dt < 6.0  # measured 4.1 s
    assert np.abs(e[settled:]).max() < 0.05
    assert np.abs(e[-100:]).max() < 0.002 and rear[-100:].max() < 0.005
    assert e[0] * offset < 0  # y > 0 is left of the path: a negative error


@pytest.mark.parametrize("speed", [2.0, 3.4])
def test_stanley_holds_a_circle_without_offset(speed: float) -> None:
    """The front axle follows the image of the rear-axle path, so the rear axle itself ends up
    on the 8 m circle (steering the front axle onto the rear's path would leave the rear axle
    8 - sqrt(64 - 2.1^2) = 0.28 m inside it)."""
    circle = arcs((0.0, 0.0, 0.0), [(1 / 8, 2 * math.pi * 8 * 2)])
    steps = int(2 * math.pi * 8 * 2 / speed / P.dt) - 40
    e, rear, _ = stanley_drive(circle, VehicleState(0.0, 0.0, 0.0, speed=speed), speed, steps)
    after = int(10.0 / P.dt)
    print(
        f"circle R 8 m at {speed} m/s: max |e| {np.abs(e).max():.4f} m, after 10 s "
        f"{np.abs(e[after:]).max():.5f} m, rear {rear[after:].max():.5f} m"
    )
    assert np.abs(e).max() < 0.15  # the start, steering from straight: measured 0.06-0.12
    assert np.abs(e[after:]).max() < 5e-4  # measured 1.1e-4 (the start's transient decaying)
    assert rear[after:].max() < 5e-4  # measured 2.1e-4


def test_stanley_on_an_s_curve() -> None:
    """Curvature jumps (straight, 8 m left, 8 m right, straight) that a rate-limited steering
    cannot follow exactly: the error stays bounded and dies out on the last straight."""
    s_curve = arcs(
        (0.0, 0.0, 0.0), [(0.0, 5.0), (1 / 8, 4 * math.pi), (-1 / 8, 4 * math.pi), (0.0, 15.0)]
    )
    length = 20.0 + 8 * math.pi
    e, rear, _ = stanley_drive(
        s_curve, VehicleState(0.0, 0.0, 0.0, speed=2.0), 2.0, int((length - 3) / 2.0 / P.dt)
    )
    print(
        f"S-curve at 2 m/s: max |e| {np.abs(e).max():.3f} m, rear {rear.max():.3f} m, "
        f"last 2 s {np.abs(e[-40:]).max():.4f} m"
    )
    assert np.abs(e).max() < 0.35  # measured 0.28 (the 0.51 rad steering swing at 1 rad/s)
    assert rear.max() < 0.2  # measured 0.16
    assert np.abs(e[-40:]).max() < 0.02


def test_stanley_in_reverse() -> None:
    """Backing along a straight line from 0.5 m off, and along a reverse S (8 m, then 6 m the
    other way): the rear axle is the guide point."""
    line = arcs((0.0, 0.0, 0.0), [(0.0, -40.0)])
    st = stanley()
    e, rear, s = stanley_drive(line, VehicleState(0.0, 0.5, 0.0, speed=-1.5), -1.5, 500, st)
    assert st.direction == -1.0
    settled = int(np.flatnonzero(np.abs(e) >= 0.05)[-1]) + 1
    print(
        f"reverse line from 0.5 m: |e| < 0.05 m after {settled * P.dt:.2f} s, "
        f"last 5 s max {np.abs(e[-100:]).max():.4f} m"
    )
    assert 0 < settled * P.dt < 8.0  # measured 7.0 s (it overshoots a little)
    assert np.abs(e[settled:]).max() < 0.05 and np.abs(e[-100:]).max() < 0.002
    assert s.x < -30

    curve = arcs((0.0, 0.0, 0.0), [(0.0, -3.0), (1 / 8, -20.0), (-1 / 6, -15.0)])
    e, rear, _ = stanley_drive(curve, VehicleState(0.0, 0.0, 0.0, speed=-1.5), -1.5, 480)
    print(f"reverse S at 1.5 m/s: max |e| {np.abs(e).max():.3f} m, rear {rear.max():.3f} m")
    assert np.abs(e).max() < 0.2  # measured 0.15, at the curvature jumps
    # Settled on the 8 m arc, the feed-forward leaves no offset.
    assert np.abs(e[150:240]).max() < 0.01


# --- the windowed nearest-point search -------------------------------------------------------


def hairpin() -> tuple[np.ndarray, int]:
    """20 m along +x, a keyhole turn of radius 5 m, and 20 m back along y = 1: the legs are
    1 m apart. Also returns the number of rows of the first leg."""
    alpha = 0.9884320889261533  # right alpha, left pi + 2 alpha, right alpha: back at y = 1
    path = arcs(
        (0.0, 0.0, 0.0),
        [
            (0.0, 20.0),
            (-1 / 5, 5 * alpha),
            (1 / 5, 5 * (math.pi + 2 * alpha)),
            (-1 / 5, 5 * alpha),
            (0.0, 20.0),
        ],
    )
    assert abs(path[-1, 1] - 1.0) < 1e-9 and abs(path[-1, 0]) < 1e-9
    return path, 200


def test_stanley_does_not_jump_to_the_other_leg() -> None:
    path, leg = hairpin()
    st = stanley()
    st.set_path(path)
    state = VehicleState(10.0, 0.6, 0.0)  # nearer the return leg than its own
    front = state.front_axle(st.wheelbase)
    guide = path[:, :2] + st.wheelbase * np.stack([np.cos(path[:, 2]), np.sin(path[:, 2])], 1)
    nearest = int(np.argmin(np.hypot(*(guide - front).T)))
    assert nearest > len(path) - leg  # what scanning the whole path would pick
    out = st.steer(state)
    assert abs(out.index - 100) <= 1  # the front axle at x = 12.1: row 100's image
    assert out.cross_track_error == pytest.approx(-0.6, abs=1e-9)  # left of the first leg
    assert out.steer < 0


def test_follower_drives_the_hairpin_from_nearer_its_end() -> None:
    """Starting 0.7 m off the start toward the return leg, 0.3 m from the path's end: a
    search of the whole path would think it has arrived."""
    path, _ = hairpin()
    f, states, infos = follow(path, VehicleState(0.0, 0.7, 0.0), max_steps=3000)
    index = np.array([i.index for i in infos])
    travelled = sum(
        math.hypot(b.x - a.x, b.y - a.y) for a, b in zip(states[:-1], states[1:], strict=True)
    )
    rear = max(distance_to(path, s.x, s.y) for s in states[100:])
    print(
        f"hairpin: {len(infos) * P.dt:.1f} s, travelled {travelled:.1f} m of "
        f"{np.hypot(*np.diff(path[:, :2], axis=0).T).sum():.1f}, rear after 5 s {rear:.3f} m, "
        f"end {infos[-1].distance_to_end:.3f} m"
    )
    assert infos[-1].done and index[-1] == len(path) - 2
    assert (np.diff(index) >= 0).all() and np.diff(index).max() <= 5  # never jumps
    assert travelled > 70
    assert infos[-1].distance_to_end < 0.1  # measured 0.059
    assert rear < 0.1  # measured 0.072 (the lock-to-lock swings into and out of the loop)


def test_search_is_windowed_and_follows_progress_over_repeated_laps() -> None:
    """Ten laps of one circle: every lap's rows lie on the others', so only progress tells
    them apart; each call examines at most window + behind + 1 segments of the 5000."""
    laps = arcs((0.0, 0.0, 0.0), [(1 / 8, 10 * 2 * math.pi * 8)])
    st = stanley(window=40, behind=5)
    st.set_path(laps)
    state, speed, searched, driven = VehicleState(0.0, 0.0, 0.0, speed=3.0), 3.0, [], 0.0
    for _ in range(int(3.5 * 2 * math.pi * 8 / speed / P.dt)):
        out = st.steer(state)
        searched.append(out.searched)
        nxt = step(state, out.steer, 0.0, P)
        driven += math.hypot(nxt.x - state.x, nxt.y - state.y)
        state = nxt
    out = st.steer(state)
    print(f"laps: {len(laps)} rows, at most {max(searched)} segments searched per call")
    assert max(searched) <= 40 + 5 + 1
    # Rows are matched by their front-axle image: the row where the rear axle is, 3.5 laps
    # in (not in the first lap, where a scan of the whole path would find it).
    assert abs(out.index * SPACING - driven) < 0.3


def test_window_moves_on_when_the_vehicle_is_ahead_of_it() -> None:
    line = arcs((0.0, 0.0, 0.0), [(0.0, 100.0)])
    st = stanley(window=10)
    st.set_path(line)
    out = st.steer(VehicleState(30.0, 0.2, 0.0))
    assert abs(out.index - 300) <= 1 and out.searched > 10  # it went on past several windows
    assert st.steer(VehicleState(30.0, 0.2, 0.0)).searched <= 10 + 5 + 1
    st.set_path(line, start=600)
    assert abs(st.steer(VehicleState(60.0, 0.0, 0.0)).index - 600) <= 1
    st.reset()
    assert st.index == 0


# --- PathFollower --------------------------------------------------------------------------


def speeds_change_sign_only_at_rest(states: list[VehicleState]) -> bool:
    v = [s.speed for s in states]
    return all(
        a * b >= 0 or (abs(a) < 0.2 and abs(b) < 0.2) for a, b in zip(v[:-1], v[1:], strict=True)
    )


def test_follower_makes_a_three_point_turn_and_stops() -> None:
    traj = arcs(
        (0.0, 0.0, 0.0),
        [(0.0, 5.0), (1 / 5, 5.0), (0.0, -2.0), (-1 / 5, -6.0), (0.0, 4.0), (1 / 6, 6.0)],
    )
    assert len(split_at_cusps(traj)) == 3
    f, states, infos = follow(traj)
    rear = max(distance_to(traj, s.x, s.y) for s in states)
    switches = [k for k in range(1, len(infos)) if infos[k].segment != infos[k - 1].segment]
    print(
        f"three-point turn: {len(infos) * P.dt:.1f} s, rear max {rear:.3f} m, Stanley max "
        f"{max(abs(i.cross_track_error) for i in infos):.3f} m, end "
        f"{infos[-1].distance_to_end:.3f} m, switches at {switches}"
    )
    assert infos[-1].done and f.done
    assert [infos[k].segment for k in switches] == [1, 2]
    for k in switches:
        assert abs(states[k].speed) <= 0.05  # stopped at each cusp
        assert infos[k - 1].remaining < 0.1 + 1e-9
    assert speeds_change_sign_only_at_rest(states)
    assert min(s.speed for s in states) < -1.0  # it did reverse
    assert abs(states[-1].speed) <= 0.05
    assert rear < 0.06  # measured 0.027
    assert infos[-1].distance_to_end < 0.08  # measured 0.053


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_follower_drives_hybrid_astar_plans(seed: int) -> None:
    """Plans of the benchmark scenario, made with 0.45 rad of the vehicle's 0.5 rad of
    steering: Hybrid A* uses full lock and switches lock to lock within a metre, which a
    steering of 1 rad/s cannot follow exactly; the profile slows for it."""
    grid, start, goal = cluttered_window(seed)
    plan = HybridAStar(VehicleParams(max_steer=0.45)).plan(grid, start, goal)
    t = plan.trajectory
    f, states, infos = follow(t, max_steps=2000)
    rear = max(distance_to(t, s.x, s.y) for s in states)
    print(
        f"hybrid seed {seed}: {len(f.runs)} runs, {plan.length:.1f} m in "
        f"{len(infos) * P.dt:.1f} s, rear max {rear:.3f} m, end {infos[-1].distance_to_end:.3f} m"
    )
    assert infos[-1].done
    assert speeds_change_sign_only_at_rest(states)
    assert rear < 0.1  # measured 0.027 to 0.056 (seeds 0-19: up to 0.15, median 0.04)
    assert infos[-1].distance_to_end < 0.12  # measured 0.066 to 0.084


@pytest.mark.parametrize("seed", [0, 1, 2, 5])
def test_smoothed_hybrid_astar_plans_are_driven_faster_as_closely(seed: int) -> None:
    """Smoothed, a Hybrid A* plan's steering changes gradually instead of in steps, so the
    profile need not crawl through each step: the same plan is driven in much less time,
    tracked as closely, and its poses stay near the planned ones (seed 5 backs up: its
    cusps and directions stay where they were)."""
    grid, start, goal = cluttered_window(seed)
    raw = HybridAStar(VehicleParams(max_steer=0.45)).plan(grid, start, goal).trajectory
    smooth = smooth_trajectory(raw, 0.5)
    assert smooth.shape == raw.shape and (smooth[:, 3] == raw[:, 3]).all()
    cusps = np.flatnonzero(raw[1:-1, 3] != raw[:-2, 3]) + 1
    for i in [0, len(raw) - 1, *cusps]:
        assert np.allclose(smooth[i, :3], raw[i, :3])  # ends and cusps kept
    shift = max(distance_to(raw, x, y) for x, y in smooth[:, :2])
    assert shift < 0.06  # measured 0.028 to 0.029
    assert not any(HybridAStar(VehicleParams()).collides(grid, p[:3]) for p in smooth)
    times, rears = [], []
    for traj in (raw, smooth):
        _, states, infos = follow(traj, max_steps=3000)
        assert infos[-1].done
        times.append(len(infos) * P.dt)
        rears.append(max(distance_to(traj, s.x, s.y) for s in states))
    print(
        f"seed {seed}: raw {times[0]:.1f} s, rear {rears[0]:.3f} m; smoothed {times[1]:.1f} s, "
        f"rear {rears[1]:.3f} m"
    )
    assert times[1] < 0.8 * times[0]  # measured 0.62 to 0.64 of it
    assert rears[1] < 0.12  # measured 0.018 to 0.098 (raw plans: up to 0.15 on seeds 0-19)


def test_smoothing_keeps_a_straight_line_and_refuses_bad_input() -> None:
    line = arcs((0.0, 0.0, 0.3), [(0.0, 5.0)])
    assert np.allclose(smooth_trajectory(line, 0.5), line, atol=1e-9)
    short = line[:3]
    assert np.array_equal(smooth_trajectory(short, 0.5), short)  # too short to smooth
    with pytest.raises(ValueError, match="sigma"):
        smooth_trajectory(line, 0.0)
    with pytest.raises(ValueError, match="trajectory"):
        smooth_trajectory(line[:, :3], 0.5)


def test_follower_info_and_done_latches() -> None:
    traj = arcs((0.0, 0.0, 0.0), [(0.0, 6.0)])
    f, states, infos = follow(traj)
    assert all(isinstance(i, FollowInfo) for i in infos)
    assert infos[-1].done and not any(i.done for i in infos[:-1])
    assert max(i.target_speed for i in infos) <= P.max_speed
    steer, accel, info = f.command(states[-1])
    assert info.done and info.target_speed == 0.0
    f.reset()
    assert not f.done


def test_follower_waits_for_the_wheels_before_moving_off() -> None:
    traj = arcs((0.0, 0.0, 0.0), [(1 / 5, 8.0)])
    f = PathFollower(P, CONTROL)
    f.set_path(traj)
    state = VehicleState(0.0, 0.0, 0.0)  # wheels straight, the path at nearly full lock
    steer, accel, info = f.command(state)
    assert steer > 0.3 and accel == 0.0 and info.target_speed == 0.0


# --- PID -----------------------------------------------------------------------------------


def test_pid_anti_windup() -> None:
    pid = PID(kp=1.0, ki=2.0, kd=0.0, out_min=-1.0, out_max=1.0, i_limit=50.0)
    outputs = [pid.update(5.0, 0.0, 0.01) for _ in range(2000)]  # 20 s saturated high
    assert all(u == 1.0 for u in outputs)
    assert abs(pid.i_term) <= 1.0  # without anti-windup: 50 (the i_limit)
    # The error flips: the output leaves saturation at the next update.
    u = pid.update(-0.5, 0.0, 0.01)
    assert u < 1.0
    assert pid.update(-0.5, 0.0, 0.01) < 0.0


def test_pid_integral_still_unwinds_while_saturated() -> None:
    pid = PID(0.0, 1.0, 0.0, -1.0, 1.0)
    for _ in range(80):
        pid.update(1.0, 0.0, 0.01)  # unsaturated: the integral grows to 0.8
    assert pid.i_term == pytest.approx(0.8, rel=1e-9)
    # A feed-forward saturates the output high: an error pushing further does not integrate,
    # one pulling back does.
    assert pid.update(1.0, 0.0, 0.01, feedforward=5.0) == 1.0
    assert pid.i_term == pytest.approx(0.8, rel=1e-9)
    assert pid.update(-1.0, 0.0, 0.01, feedforward=5.0) == 1.0
    assert pid.i_term == pytest.approx(0.79, rel=1e-9)
    # Saturated low, a negative error does not integrate either.
    assert pid.update(-1.0, 0.0, 0.01, feedforward=-5.0) == -1.0
    assert pid.i_term == pytest.approx(0.79, rel=1e-9)


def test_pid_derivative_on_measurement_and_reset() -> None:
    pid = PID(0.0, 0.0, 1.0)
    assert pid.update(0.0, 0.0, 0.1) == 0.0
    assert pid.update(10.0, 0.0, 0.1) == 0.0  # a setpoint step: no kick
    assert pid.update(10.0, 1.0, 0.1) == pytest.approx(-10.0)
    pid.reset()
    assert pid.update(10.0, 5.0, 0.1) == 0.0  # no remembered measurement after reset
    pi = PID(1.0, 1.0, 0.0, i_limit=0.3)
    for _ in range(100):
        pi.update(1.0, 0.0, 0.1)
    assert pi.i_term == pytest.approx(0.3)
    pi.reset()
    assert pi.i_term == 0.0


def test_pid_tracks_a_speed_with_a_saturated_actuator() -> None:
    """The bicycle under PI speed control, 0 to 4 m/s with the acceleration saturated for the
    first 2 s: hardly any overshoot, where a PI that integrates through the saturation
    overshoots by metres per second."""

    def naive(kp: float, ki: float):
        integral = [0.0]

        def update(setpoint: float, measurement: float, dt: float) -> float:
            e = setpoint - measurement
            integral[0] += e * dt
            return min(max(kp * e + ki * integral[0], -P.max_decel), P.max_accel)

        return update

    def overshoot(update) -> float:
        s, top = VehicleState(0.0, 0.0, 0.0), 0.0
        for _ in range(300):
            s = step(s, 0.0, update(4.0, s.speed, P.dt), P)
            top = max(top, s.speed)
        assert abs(s.speed - 4.0) < 0.05
        return top - 4.0

    ours = overshoot(PID(2.0, 0.5, 0.0, -P.max_decel, P.max_accel).update)
    theirs = overshoot(naive(2.0, 0.5))
    print(f"PI speed step 0 -> 4 m/s: overshoot {ours:.3f} m/s, without anti-windup {theirs:.3f}")
    assert ours < 0.1 and theirs > 0.5


# --- speed profile -------------------------------------------------------------------------


def test_speed_profile_limits() -> None:
    path = arcs((0.0, 0.0, 0.0), [(0.0, 20.0), (1 / 8, 10.0), (0.0, 20.0)])
    v = speed_profile(path, 5.0, max_lateral_accel=1.5, goal_decel=1.0)
    ds = np.hypot(*np.diff(path[:, :2], axis=0).T)
    to_end = np.concatenate([np.cumsum(ds[::-1])[::-1], [0.0]])
    assert v[0] == 5.0 and v[-1] == 0.0 and (v >= 0).all()
    assert (v <= np.sqrt(2 * 1.0 * to_end) + 1e-9).all()
    assert (v[220:290] <= math.sqrt(1.5 * 8) + 1e-6).all()  # on the arc
    assert v[250] == pytest.approx(math.sqrt(1.5 * 8), rel=1e-5)  # chords: a little less
    assert (v[:-1] ** 2 - v[1:] ** 2 <= 2 * 1.0 * ds + 1e-9).all()  # feasible braking
    assert speed_profile(path, 5.0, 1.5, 1.0, end_speed=1.0)[-1] == 1.0


def test_speed_profile_in_reverse_and_at_cusps() -> None:
    traj = arcs((0.0, 0.0, 0.0), [(0.0, 10.0), (0.0, -10.0), (0.0, 10.0)])
    v = speed_profile(traj, 4.0, 1.5, 1.0, max_reverse_speed=1.5)
    assert v[100] == 0.0 and v[200] == 0.0 and v[-1] == 0.0
    assert (v[1:100] > 0).all() and (v[101:200] < 0).all() and (v[201:-1] > 0).all()
    assert v[101:200].min() == -1.5 and v.max() == 4.0
    assert (v[:100] <= np.sqrt(2 * 1.0 * (10 - np.arange(100) * 0.1)) + 1e-9).all()


def test_speed_profile_slows_for_steering_changes() -> None:
    path = arcs((0.0, 0.0, 0.0), [(0.0, 10.0), (1 / 4.2, 3.0), (-1 / 4.2, 3.0), (0.0, 10.0)])
    fast = speed_profile(path, 5.0, max_lateral_accel=10.0, goal_decel=1.0)
    slow = speed_profile(
        path, 5.0, max_lateral_accel=10.0, goal_decel=1.0, max_steer_rate=1.0, steer_window=0.3
    )
    assert (slow <= fast + 1e-12).all()
    assert slow[130] < 0.5 * fast[130]  # at the lock-to-lock swing
    # The steering angle is the planner's vehicle's unless the wheelbase is given.
    steering = {"max_steer_rate": 1.0, "steer_window": 0.3}
    same = speed_profile(path, 5.0, 10.0, 1.0, wheelbase=VehicleParams().wheelbase, **steering)
    longer = speed_profile(path, 5.0, 10.0, 1.0, wheelbase=3.0, **steering)
    assert np.array_equal(slow, same) and not np.array_equal(slow, longer)


def test_split_at_cusps() -> None:
    traj = arcs((0.0, 0.0, 0.0), [(0.0, 1.0), (0.0, -0.5), (0.2, 1.0)])
    runs = split_at_cusps(traj)
    assert [len(r) for r in runs] == [11, 6, 11]
    assert [r[0, 3] for r in runs] == [1.0, -1.0, 1.0]
    assert (runs[0][-1, :3] == runs[1][0, :3]).all()
    assert all((r[:, 3] == r[0, 3]).all() for r in runs)
    assert len(split_at_cusps(arcs((0.0, 0.0, 0.0), [(0.0, 1.0)]))) == 1


# --- bad input -----------------------------------------------------------------------------


BAD_PATHS = [
    np.zeros((1, 4)),  # one row
    np.zeros((5, 2)),  # no heading
    np.zeros((5, 4, 1)),
    np.array([[0.0, 0.0, 0.0, 1.0], [1.0, math.nan, 0.0, 1.0]]),
    np.array([[0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.5]]),  # direction not +-1
    "path",
]


@pytest.mark.parametrize("bad", BAD_PATHS)
def test_bad_paths_name_the_argument(bad) -> None:
    with pytest.raises(ValueError) as e:
        stanley().set_path(bad)
    assert names(e.value, "path")
    with pytest.raises(ValueError) as e:
        PathFollower(P, CONTROL).set_path(bad)
    assert names(e.value, "trajectory")
    with pytest.raises(ValueError) as e:
        speed_profile(bad, 3.0, 1.5, 1.0)
    assert names(e.value, "path_xy_heading")


def test_stanley_needs_one_direction() -> None:
    traj = arcs((0.0, 0.0, 0.0), [(0.0, 1.0), (0.0, -1.0)])
    with pytest.raises(ValueError) as e:
        stanley().set_path(traj)
    assert names(e.value, "path") and "split_at_cusps" in str(e.value)
    with pytest.raises(ValueError) as e:
        stanley().set_path(traj[:10], direction=-1.0)
    assert names(e.value, "direction")
    with pytest.raises(ValueError) as e:
        stanley().set_path(traj[:10, :3], direction=0.0)
    assert names(e.value, "direction")
    with pytest.raises(ValueError) as e:
        stanley().set_path(traj[:10], start=9)
    assert names(e.value, "start")
    with pytest.raises(RuntimeError):
        stanley().steer(VehicleState(0.0, 0.0, 0.0))
    with pytest.raises(RuntimeError):
        PathFollower(P, CONTROL).command(VehicleState(0.0, 0.0, 0.0))


@pytest.mark.parametrize(
    ("kwargs", "arg"),
    [
        ({"k": 0.0}, "k"),
        ({"k": math.nan}, "k"),
        ({"softening": -1.0}, "softening"),
        ({"max_steer": 2.0}, "max_steer"),
        ({"wheelbase": math.inf}, "wheelbase"),
        ({"window": 0}, "window"),
        ({"window": 2.5}, "window"),
        ({"behind": -1}, "behind"),
    ],
)
def test_bad_stanley_options_name_the_argument(kwargs, arg: str) -> None:
    good = {"k": 1.0, "softening": 1.0, "max_steer": 0.5, "wheelbase": 2.1, "window": 40}
    with pytest.raises(ValueError) as e:
        Stanley(**(good | {"behind": 5} | kwargs))
    assert names(e.value, arg)


@pytest.mark.parametrize(
    ("args", "arg"),
    [
        ((-1.0,), "kp"),
        ((1.0, math.nan), "ki"),
        ((1.0, 0.0, -0.1), "kd"),
        ((1.0, 0.0, 0.0, 1.0, 1.0), "out_min"),
        ((1.0, 0.0, 0.0, 0.0, math.nan), "out_max"),
        ((1.0, 0.0, 0.0, -1.0, 1.0, 0.0), "i_limit"),
    ],
)
def test_bad_pid_options_name_the_argument(args, arg: str) -> None:
    with pytest.raises(ValueError) as e:
        PID(*args)
    assert names(e.value, arg)


@pytest.mark.parametrize(
    ("call", "arg"),
    [
        (lambda p: p.update(math.nan, 0.0, 0.1), "setpoint"),
        (lambda p: p.update(0.0, math.inf, 0.1), "measurement"),
        (lambda p: p.update(0.0, 0.0, 0.0), "dt"),
        (lambda p: p.update(0.0, 0.0, 0.1, feedforward=math.nan), "feedforward"),
    ],
)
def test_bad_pid_updates_name_the_argument(call, arg: str) -> None:
    with pytest.raises(ValueError) as e:
        call(PID(1.0))
    assert names(e.value, arg)


@pytest.mark.parametrize(
    ("kwargs", "arg"),
    [
        ({"max_speed": 0.0}, "max_speed"),
        ({"max_lateral_accel": -1.0}, "max_lateral_accel"),
        ({"goal_decel": math.nan}, "goal_decel"),
        ({"end_speed": -0.5}, "end_speed"),
        ({"max_reverse_speed": 0.0}, "max_reverse_speed"),
        ({"max_steer_rate": 0.0}, "max_steer_rate"),
        ({"max_steer_rate": 1.0}, "steer_window"),  # needed with a steering rate
        ({"steer_window": 0.0}, "steer_window"),
        ({"wheelbase": -2.0}, "wheelbase"),
    ],
)
def test_bad_profile_options_name_the_argument(kwargs, arg: str) -> None:
    path = arcs((0.0, 0.0, 0.0), [(0.0, 2.0)])
    good = {"max_speed": 3.0, "max_lateral_accel": 1.5, "goal_decel": 1.0}
    with pytest.raises(ValueError) as e:
        speed_profile(path, **(good | kwargs))
    assert names(e.value, arg)


@pytest.mark.parametrize(
    ("kwargs", "arg"),
    [
        ({"max_speed": -1.0}, "max_speed"),
        ({"goal_tolerance": 0.0}, "goal_tolerance"),
        ({"stop_speed": math.nan}, "stop_speed"),
        ({"creep_speed": 0.0}, "creep_speed"),
        ({"steer_tolerance": -0.1}, "steer_tolerance"),
        ({"feedforward_lead": 0.0}, "feedforward_lead"),
        ({"window": 0}, "window"),
    ],
)
def test_bad_follower_options_name_the_argument(kwargs, arg: str) -> None:
    limits = {k: kwargs.pop(k) for k in ("max_speed",) if k in kwargs}
    with pytest.raises(ValueError) as e:
        PathFollower(P, replace(CONTROL, **kwargs), **limits)
    assert names(e.value, arg)


def test_the_follower_takes_its_gains_from_the_config() -> None:
    changed = replace(CONTROL, stanley_k=0.5, speed_kp=2.0, speed_ki=0.4, speed_i_limit=0.8)
    f = PathFollower(P, changed)
    assert (f.stanley.k, f.stanley.softening) == (0.5, CONTROL.stanley_softening)
    assert (f.stanley.wheelbase, f.stanley.max_steer) == (P.wheelbase, P.max_steer)
    assert (f.speed_pid.kp, f.speed_pid.ki, f.speed_pid.kd) == (2.0, 0.4, CONTROL.speed_kd)
    assert f.speed_pid.i_limit == 0.8
    assert (f.speed_pid.out_min, f.speed_pid.out_max) == (-P.max_decel, P.max_accel)
    assert (f.window, f.stanley.window, f.stanley.behind) == (40, 40, 5)
    # The closed loop's gains (the demo's run depends on them).
    assert (CONTROL.stanley_k, CONTROL.stanley_softening) == (1.0, 1.0)
    assert (CONTROL.speed_kp, CONTROL.speed_ki, CONTROL.speed_kd) == (3.0, 0.6, 0.0)
    with pytest.raises(TypeError, match="^config"):
        PathFollower(P, None)  # type: ignore[arg-type]
