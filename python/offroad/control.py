"""Path tracking: the Stanley steering law, a PID speed controller, a speed profile over a
trajectory, and ``PathFollower``, which drives a local trajectory (Hybrid A*'s) with them.

Trajectories are (K, 4) float64 rows ``(x, y, heading, direction)`` of the rear axle's pose in
the map frame (metres, radians) and the direction (+1 forward, -1 reverse) of the motion from
each row to the next, as ``LocalPlan.trajectory`` has them; the last row's direction is not
used (Hybrid A* repeats the last run's). A cusp (a change of direction) is the row where the
direction changes: it ends one run and starts the next. ``split_at_cusps`` cuts a trajectory
into its same-direction runs, each sharing its cusp row with the next.

Cross-track errors are signed: positive when the guide point is to the right of the path,
looking along the direction of travel (so a positive error steers toward the left when driving
forward).

Gains and limits are arguments: ``offroad.config.ControlConfig`` holds the path follower's
(Stanley's gain, the speed PID's gains, the profile's limits), and the vehicle's geometry and
limits come from its ``BicycleParams``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np
import numpy.typing as npt

from offroad.config import ControlConfig
from offroad.planner import VehicleParams
from offroad.vehicle import BicycleParams, VehicleState, wrap_angle

FloatArray = npt.NDArray[np.float64]


def _number(name: str, v: object, *, low: float = -math.inf, strict: bool = False) -> float:
    """`v` as a finite float at least `low` (above it if `strict`), or a ValueError naming it."""
    x = float(v) if isinstance(v, Real) and not isinstance(v, bool) else math.nan
    if not (math.isfinite(x) and (x > low if strict else x >= low)):
        bound = "" if low == -math.inf else (f" > {low:g}" if strict else f" >= {low:g}")
        raise ValueError(f"{name}: expected a finite number{bound}, got {v!r}")
    return x


def _count(name: str, v: object, low: int) -> int:
    if isinstance(v, bool) or not isinstance(v, Integral) or v < low:
        raise ValueError(f"{name}: expected an integer >= {low}, got {v!r}")
    return int(v)


def _path(path: object, name: str, columns: tuple[int, ...]) -> FloatArray:
    """`path` as a (K, C) float64 array, C in `columns`, K >= 2, finite, with directions +-1."""
    want = " or ".join(f"(K, {c})" for c in columns)
    try:
        a = np.asarray(path, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a {want} array of numbers, got {path!r}") from None
    if a.ndim != 2 or a.shape[1] not in columns or a.shape[0] < 2:
        raise ValueError(f"{name}: expected a {want} array with K >= 2, got shape {a.shape}")
    if not np.isfinite(a).all():
        row = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
        raise ValueError(f"{name}: expected finite values, got {a[row].tolist()} in row {row}")
    if a.shape[1] == 4 and not np.isin(a[:, 3], (1.0, -1.0)).all():
        row = int(np.flatnonzero(~np.isin(a[:, 3], (1.0, -1.0)))[0])
        raise ValueError(f"{name}: expected directions +1 or -1, got {a[row, 3]!r} in row {row}")
    return a


def split_at_cusps(trajectory: npt.ArrayLike) -> list[FloatArray]:
    """The same-direction runs of a (K, 4) `trajectory`, in order; each run's last row is the
    next run's first (the cusp), and every row of a run carries the run's direction."""
    t = _path(trajectory, "trajectory", (4,))
    d = t[:-1, 3]
    cusps = (np.flatnonzero(d[1:] != d[:-1]) + 1).tolist()
    bounds = [0, *cusps, len(t) - 1]
    runs = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        run = t[a : b + 1].copy()
        run[:, 3] = d[a]
        runs.append(run)
    return runs


def smooth_trajectory(trajectory: npt.ArrayLike, sigma: float) -> FloatArray:
    """`trajectory` (K, 4) with each same-direction run's positions smoothed by a Gaussian of
    `sigma` metres along it and the headings taken anew from the smoothed positions (as Nav2's
    smoother server smooths a planner's path before it is followed). Each run keeps its first
    and last pose: the smoothing fades in and out over 3 sigma from either end. Hybrid A*'s
    primitives change steering in steps (lock to lock within a metre), which a steering of
    finite rate follows only slowly; smoothed, the curvature changes gradually. The caller
    checks the result for collisions (the positions move by up to about kappa * sigma^2 / 2
    on a curve of curvature kappa)."""
    t = _path(trajectory, "trajectory", (4,))
    sigma = _number("sigma", sigma, low=0.0, strict=True)
    out = []
    for r, run in enumerate(split_at_cusps(t)):  # copies of t's rows
        s = _arc_length(run[:, :2])
        n = len(run)
        if n >= 5 and s[-1] > 2.0 * sigma:
            # Gaussian weights by arc length over the run extended by its point reflections
            # through either end (which keep a straight stretch straight and evenly spaced).
            xy0 = run[:, :2]
            pts = np.vstack([2.0 * xy0[0] - xy0[:0:-1], xy0, 2.0 * xy0[-1] - xy0[-2::-1]])
            at = np.concatenate([-s[:0:-1], s, 2.0 * s[-1] - s[-2::-1]])
            w = np.exp(-0.5 * ((s[:, None] - at[None, :]) / sigma) ** 2)
            w /= w.sum(axis=1, keepdims=True)
            smooth = w @ pts
            fade = np.clip(np.minimum(s, s[-1] - s) / (3.0 * sigma), 0.0, 1.0)[:, None]
            fade = fade * fade * (3.0 - 2.0 * fade)  # smoothstep: no kink where it starts
            xy = xy0 + fade * (smooth - xy0)
            step = np.gradient(xy, axis=0)
            heading = np.arctan2(step[:, 1], step[:, 0])
            if run[0, 3] < 0:
                heading = heading + math.pi  # reversing: the vehicle faces against its motion
            dh = (heading - run[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
            f = fade[:, 0]
            run[:, :2] = xy
            run[:, 2] = run[:, 2] + f * dh
        out.append(run if r == 0 else run[1:])
    smoothed = np.vstack(out)
    smoothed[:, 3] = t[:, 3]  # a cusp row carries the next run's direction, as it came
    return smoothed


def _arc_length(xy: FloatArray) -> FloatArray:
    """Cumulative distance along the polyline `xy`, from 0 at its first point."""
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])


@dataclass(frozen=True)
class _Match:
    segment: int  # the polyline segment (vertex segment -> segment + 1) of the foot point
    t: float  # where along it, 0..1 (beyond on the first and last segments' extensions)
    along: float  # distance along the polyline to the foot point (negative before its start)
    left: float  # signed distance of the point from the polyline, positive on its left
    searched: int  # segments examined


class _Matcher:
    """The nearest point of a polyline to a point that moves along it, found among the
    segments from `behind` before the last match to `window` after it. Only while the nearest
    one is the window's last (the point has run ahead of the window) does the window move on,
    from there. Beyond the polyline's ends the first and last segments are extended straight,
    so a point past the end gets an along-distance past it and a true lateral offset."""

    def __init__(self, xy: FloatArray, window: int, behind: int) -> None:
        self.xy = xy
        self.seg = np.diff(xy, axis=0)
        self.len2 = np.einsum("ij,ij->i", self.seg, self.seg)
        self.s = _arc_length(xy)
        self.window, self.behind = window, behind
        self.segment = 0

    def match(self, px: float, py: float) -> _Match:
        n = len(self.seg)
        lo = max(0, self.segment - self.behind)
        hi = min(n, self.segment + self.window + 1)
        searched = 0
        while True:
            a, d, l2 = self.xy[lo:hi], self.seg[lo:hi], self.len2[lo:hi]
            rx, ry = px - a[:, 0], py - a[:, 1]
            with np.errstate(invalid="ignore", divide="ignore"):
                t = np.where(l2 > 0, (rx * d[:, 0] + ry * d[:, 1]) / l2, 0.0)
            t = np.clip(t, 0.0, 1.0)
            dist2 = (rx - t * d[:, 0]) ** 2 + (ry - t * d[:, 1]) ** 2
            best = int(np.argmin(dist2))
            searched += hi - lo
            j = lo + best
            if j == hi - 1 and hi < n and t[best] >= 1.0:
                lo, hi = j, min(n, j + self.window + 1)
                continue
            break
        self.segment = j
        ax, ay = self.xy[j]
        dx, dy = self.seg[j]
        l2j = self.len2[j]
        if l2j > 0:
            tj = ((px - ax) * dx + (py - ay) * dy) / l2j
            if not ((j == 0 and tj < 0.0) or (j == n - 1 and tj > 1.0)):
                tj = min(max(tj, 0.0), 1.0)
            fx, fy = ax + tj * dx, ay + tj * dy
            cross = dx * (py - fy) - dy * (px - fx)
            left = math.copysign(math.hypot(px - fx, py - fy), cross)
            along = self.s[j] + tj * math.sqrt(l2j)
        else:
            tj, left, along = 0.0, math.hypot(px - ax, py - ay), float(self.s[j])
        return _Match(j, float(tj), float(along), float(left), searched)


@dataclass(frozen=True)
class StanleyOutput:
    """One Stanley step: the steering angle and what it came from."""

    steer: float  # radians, positive left, within the steering limit
    cross_track_error: float  # guide point's signed distance (m), positive right of the path
    heading_error: float  # path's direction of travel minus the vehicle's, radians
    index: int  # path row at (or just behind) the guide point's nearest point
    searched: int  # path segments examined to find it


class Stanley:
    """The Stanley steering law (Hoffmann, Tomlin, Montemerlo and Thrun 2007):
    ``steer = heading_error + arctan(k * e / (softening + |v|))``, clipped to ``max_steer``,
    where e is the signed cross-track error of the front axle (the rear axle's pose plus
    `wheelbase` along the heading) and v the speed. The softening speed in the denominator is
    our addition (the paper divides by v alone), so the law stays sane near standstill.

    The path is a rear-axle trajectory, so driving forward the front axle follows its image:
    each row's pose moved `wheelbase` along its heading, with that curve's own tangent as the
    path heading. (Steering the front axle onto the rear axle's path instead would cut every
    curve of radius R by R - sqrt(R^2 - wheelbase^2): 0.28 m at 8 m.) In reverse (direction -1)
    we use the usual reverse variant: the rear axle is the guide point, headings are flipped to
    the direction of travel, the law is applied as if driving forward that way, and the result
    is negated (in reverse, steering left turns the direction of travel to the right). Because
    the rear axle's path is the trajectory itself, whose tangent already is the heading, a
    curvature feed-forward ``arctan(wheelbase * kappa)`` is added in reverse (also ours);
    without it a reverse curve is tracked with a constant offset.

    The nearest path point is searched only among the segments from a few (`behind`) before
    the last match to `window` after it, so a path that comes back close to itself (or over
    itself) is tracked in order and each call costs the same however long the path is; start
    the vehicle near the path's first row (as a fresh Hybrid A* trajectory has it), or give
    ``set_path`` the row to start from. ``from_config`` takes the gains and the search's
    extent from a ``ControlConfig`` and the geometry from the vehicle.
    """

    def __init__(
        self,
        *,
        k: float,
        softening: float,
        max_steer: float,
        wheelbase: float,
        window: int,
        behind: int,
    ) -> None:
        self.k = _number("k", k, low=0.0, strict=True)
        self.softening = _number("softening", softening, low=0.0, strict=True)
        self.max_steer = _number("max_steer", max_steer, low=0.0, strict=True)
        if self.max_steer >= math.pi / 2:
            raise ValueError(f"max_steer: expected an angle in (0, pi/2), got {max_steer!r}")
        self.wheelbase = _number("wheelbase", wheelbase, low=0.0, strict=True)
        self.window = _count("window", window, 1)
        self.behind = _count("behind", behind, 0)
        self._path: FloatArray | None = None
        self._direction = 1.0
        self._matcher: _Matcher | None = None
        self._tangent: FloatArray | None = None
        self._feedforward: FloatArray | None = None

    @classmethod
    def from_config(cls, params: BicycleParams, config: ControlConfig) -> Stanley:
        """Stanley for the vehicle `params` (its steering limit and wheelbase) with the gain,
        the softening speed and the search's window of `config`."""
        return cls(
            k=config.stanley_k,
            softening=config.stanley_softening,
            max_steer=params.max_steer,
            wheelbase=params.wheelbase,
            window=config.window,
            behind=config.behind,
        )

    @property
    def path(self) -> FloatArray | None:
        """The rows being tracked ((K, 4), direction filled in), or None before ``set_path``."""
        return self._path

    @property
    def direction(self) -> float:
        """+1.0 (forward) or -1.0 (reverse): the path's direction of travel."""
        return self._direction

    @property
    def index(self) -> int:
        """The row of the last match (0 before the first call after ``set_path``/``reset``)."""
        return 0 if self._matcher is None else self._matcher.segment

    def set_path(self, path: npt.ArrayLike, direction: float | None = None, start: int = 0) -> None:
        """Track `path`: (K, 3) rows (x, y, heading) driven in `direction` (default +1), or
        (K, 4) rows of one direction (split a trajectory with cusps by ``split_at_cusps``),
        from row `start` on."""
        p = _path(path, "path", (3, 4))
        if p.shape[1] == 4:
            d = p[:-1, 3]
            if (d != d[0]).any():
                row = int(np.flatnonzero(d != d[0])[0])
                raise ValueError(
                    f"path: expected one direction of travel, got a cusp at row {row}; "
                    "split it with split_at_cusps"
                )
            if direction is not None and direction != d[0]:
                raise ValueError(f"direction: {direction!r} contradicts the path's {d[0]!r}")
            direction = float(d[0])
        elif direction is None:
            direction = 1.0
        if direction not in (1.0, -1.0):
            raise ValueError(f"direction: expected +1 or -1, got {direction!r}")
        start = _count("start", start, 0)
        if start > len(p) - 2:
            raise ValueError(f"start: expected a row in [0, {len(p) - 2}], got {start}")
        rows = np.empty((len(p), 4))
        rows[:, :3] = p[:, :3]
        rows[:, 3] = direction
        x, y, h = rows[:, 0], rows[:, 1], rows[:, 2]
        if direction > 0:
            guide = np.stack([x + self.wheelbase * np.cos(h), y + self.wheelbase * np.sin(h)], 1)
            self._tangent = _vertex_tangents(guide, h)
            self._feedforward = np.zeros(len(rows))
        else:
            guide = rows[:, :2].copy()
            self._tangent = np.array([wrap_angle(a + math.pi) for a in h])
            self._feedforward = np.arctan(self.wheelbase * _vertex_curvature(guide, h))
        self._path, self._direction = rows, float(direction)
        self._matcher = _Matcher(guide, self.window, self.behind)
        self._matcher.segment = start

    def reset(self, start: int = 0) -> None:
        """Forget the progress along the path: the next match starts from row `start`."""
        if self._matcher is None:
            return
        start = _count("start", start, 0)
        if start > len(self._matcher.seg) - 1:
            raise ValueError(f"start: expected a row in [0, {len(self._matcher.seg) - 1}]")
        self._matcher.segment = start

    def steer(self, state: VehicleState) -> StanleyOutput:
        """The steering command for `state`."""
        if not isinstance(state, VehicleState):
            raise TypeError(f"state: expected a VehicleState, got {type(state).__name__}")
        if self._matcher is None or self._tangent is None or self._feedforward is None:
            raise RuntimeError("Stanley.steer: no path; call set_path first")
        forward = self._direction > 0
        if forward:
            gx, gy = state.front_axle(self.wheelbase)
            travel = state.heading
        else:
            gx, gy = state.x, state.y
            travel = state.heading + math.pi
        m = self._matcher.match(gx, gy)
        j, t = m.segment, min(max(m.t, 0.0), 1.0)
        a, b = self._tangent[j], self._tangent[j + 1]
        path_heading = a + t * wrap_angle(b - a)
        ff = (1 - t) * self._feedforward[j] + t * self._feedforward[j + 1]
        e = -m.left
        heading_error = wrap_angle(path_heading - travel)
        virtual = ff + heading_error + math.atan2(self.k * e, self.softening + abs(state.speed))
        steer = virtual if forward else -virtual
        steer = min(max(steer, -self.max_steer), self.max_steer)
        return StanleyOutput(steer, e, heading_error, j, m.searched)


def _vertex_tangents(xy: FloatArray, fallback: FloatArray) -> FloatArray:
    """Direction of the polyline `xy` at each vertex (central differences, one-sided at the
    ends); `fallback` where the neighbours coincide."""
    d = np.empty_like(xy)
    d[1:-1] = xy[2:] - xy[:-2]
    d[0] = xy[1] - xy[0]
    d[-1] = xy[-1] - xy[-2]
    out = np.arctan2(d[:, 1], d[:, 0])
    degenerate = np.hypot(d[:, 0], d[:, 1]) < 1e-12
    out[degenerate] = fallback[degenerate]
    return out


def _vertex_derivative(values: FloatArray, s: FloatArray, angles: bool = False) -> FloatArray:
    """d(values)/ds at each vertex of a path with arc lengths `s`, by central differences
    (one-sided at the ends); differences of `angles` are wrapped; 0 where ds vanishes."""
    k = len(values)
    i0 = np.concatenate([[0], np.arange(k - 2), [k - 2]])
    i1 = np.concatenate([[1], np.arange(2, k), [k - 1]])
    dv = values[i1] - values[i0]
    if angles:
        dv = (dv + math.pi) % (2.0 * math.pi) - math.pi
    ds = s[i1] - s[i0]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(ds > 1e-12, dv / ds, 0.0)


def _vertex_curvature(xy: FloatArray, heading: FloatArray) -> FloatArray:
    """Signed curvature at each vertex of a path with these headings: the change of heading
    per metre along it."""
    return _vertex_derivative(heading, _arc_length(xy), angles=True)


def _swing_behind(values: FloatArray, s: FloatArray, window: float) -> FloatArray:
    """For each vertex i, max - min of `values` over the vertices within `window` metres
    before it (by arc length `s`), i included."""
    first = np.searchsorted(s, s - window - 1e-9, side="left")
    return np.array([np.ptp(values[a : i + 1]) for i, a in enumerate(first)])


class PID:
    """A PID controller with derivative on measurement (a setpoint step gives no derivative
    kick) and anti-windup by conditional integration: the integral does not grow while the
    output is saturated in the direction the error pushes it (it may still shrink), and its
    term ``ki * integral`` is clamped to ``[-i_limit, i_limit]`` (output units)."""

    def __init__(
        self,
        kp: float,
        ki: float = 0.0,
        kd: float = 0.0,
        out_min: float = -math.inf,
        out_max: float = math.inf,
        i_limit: float = math.inf,
    ) -> None:
        self.kp = _number("kp", kp, low=0.0)
        self.ki = _number("ki", ki, low=0.0)
        self.kd = _number("kd", kd, low=0.0)
        for name, v in (("out_min", out_min), ("out_max", out_max), ("i_limit", i_limit)):
            if isinstance(v, bool) or not isinstance(v, Real) or math.isnan(v):
                raise ValueError(f"{name}: expected a number (infinite allowed), got {v!r}")
        if not out_min < out_max:
            raise ValueError(f"out_min: expected less than out_max = {out_max!r}, got {out_min!r}")
        if not i_limit > 0:
            raise ValueError(f"i_limit: expected a positive number, got {i_limit!r}")
        self.out_min, self.out_max, self.i_limit = float(out_min), float(out_max), float(i_limit)
        self._i_term = 0.0
        self._last: float | None = None

    @property
    def i_term(self) -> float:
        """The integral's contribution to the output, ``ki * integral``."""
        return self._i_term

    def reset(self) -> None:
        """Clear the integral and the remembered measurement."""
        self._i_term = 0.0
        self._last = None

    def update(
        self, setpoint: float, measurement: float, dt: float, feedforward: float = 0.0
    ) -> float:
        """The output for this period of `dt` seconds, within [out_min, out_max]. A
        `feedforward` term (output units) is added before the limits, so the anti-windup sees
        the saturation it causes."""
        setpoint = _number("setpoint", setpoint)
        measurement = _number("measurement", measurement)
        dt = _number("dt", dt, low=0.0, strict=True)
        feedforward = _number("feedforward", feedforward)
        error = setpoint - measurement
        p = self.kp * error + feedforward
        d = 0.0 if self._last is None else -self.kd * (measurement - self._last) / dt
        self._last = measurement
        i = min(max(self._i_term + self.ki * error * dt, -self.i_limit), self.i_limit)
        trial = p + i + d
        if not ((trial > self.out_max and error > 0) or (trial < self.out_min and error < 0)):
            self._i_term = i
        return min(max(p + self._i_term + d, self.out_min), self.out_max)


def speed_profile(
    path_xy_heading: npt.ArrayLike,
    max_speed: float,
    max_lateral_accel: float,
    goal_decel: float,
    end_speed: float = 0.0,
    max_reverse_speed: float | None = None,
    max_steer_rate: float | None = None,
    wheelbase: float | None = None,
    steer_window: float | None = None,
    accel: float | None = None,
) -> FloatArray:
    """Target speed (m/s, signed: negative where the path reverses) at each row of a (K, 3)
    forward path or a (K, 4) trajectory.

    Each row's speed is at most the limit of its direction (`max_speed`, or
    `max_reverse_speed`, default `max_speed`, backward), at most ``sqrt(max_lateral_accel /
    |kappa|)`` for the path's curvature kappa there, 0 at cusps and `end_speed` (a magnitude)
    at the last row. Given `max_steer_rate` (rad/s), it is also at most ``max_steer_rate *
    steer_window / swing``, where swing is how far the bicycle's steering angle for the path,
    ``arctan(wheelbase * kappa)`` (`wheelbase` by default the planner's vehicle's,
    ``VehicleParams().wheelbase``), ranges over the `steer_window` metres up to the row: slow
    enough that a steering which starts to turn where the curvature changes catches up within
    `steer_window` (Hybrid A* switches between full lock either way within a metre; where the
    curvature changes smoothly this is ``max_steer_rate / |d(steer)/ds|``). Given `accel`, a
    forward pass keeps every acceleration within it (``v[i] <= sqrt(v[i-1]^2 + 2 * accel *
    ds)``: the speed rises gradually after each slow stretch and cusp, from the first row's
    limit). A backward pass then keeps every deceleration within `goal_decel` (``v[i] <=
    sqrt(v[i+1]^2 + 2 * goal_decel * ds)``), so the speed ramps down to each cusp and to the
    end as ``sqrt(end^2 + 2 * goal_decel * distance)``."""
    p = _path(path_xy_heading, "path_xy_heading", (3, 4))
    max_speed = _number("max_speed", max_speed, low=0.0, strict=True)
    max_lateral_accel = _number("max_lateral_accel", max_lateral_accel, low=0.0, strict=True)
    goal_decel = _number("goal_decel", goal_decel, low=0.0, strict=True)
    end_speed = _number("end_speed", end_speed, low=0.0)
    if max_reverse_speed is None:
        max_reverse_speed = max_speed
    max_reverse_speed = _number("max_reverse_speed", max_reverse_speed, low=0.0, strict=True)
    if max_steer_rate is not None:
        max_steer_rate = _number("max_steer_rate", max_steer_rate, low=0.0, strict=True)
    if steer_window is not None:
        steer_window = _number("steer_window", steer_window, low=0.0, strict=True)
    elif max_steer_rate is not None:
        raise ValueError("steer_window: expected a number of metres with max_steer_rate")
    if accel is not None:
        accel = _number("accel", accel, low=0.0, strict=True)
    if wheelbase is None:
        wheelbase = VehicleParams().wheelbase
    wheelbase = _number("wheelbase", wheelbase, low=0.0, strict=True)
    if p.shape[1] == 3:
        runs = [np.column_stack([p, np.ones(len(p))])]
    else:
        runs = split_at_cusps(p)
    k = len(p)
    v = np.empty(k)
    sign = np.empty(k)
    at = 0  # the run's first row in p
    for r, run in enumerate(runs):
        n = len(run)
        s = _arc_length(run[:, :2])
        kappa = _vertex_derivative(run[:, 2], s, angles=True)
        with np.errstate(divide="ignore"):
            vr = np.minimum(
                max_speed if run[0, 3] > 0 else max_reverse_speed,
                np.sqrt(max_lateral_accel / np.abs(kappa)),
            )
            if max_steer_rate is not None:
                assert steer_window is not None
                swing = _swing_behind(np.arctan(wheelbase * kappa), s, steer_window)
                vr = np.minimum(vr, max_steer_rate * steer_window / swing)
        vr[-1] = 0.0 if r < len(runs) - 1 else min(vr[-1], end_speed)
        first = 0 if r == 0 else 1  # a cusp row ends the run before: it keeps that run's 0
        v[at + first : at + n] = vr[first:]
        sign[at + first : at + n] = run[0, 3]
        at += n - 1
    ds = np.hypot(*np.diff(p[:, :2], axis=0).T)
    if accel is not None:
        for i in range(1, k):
            v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + 2.0 * accel * ds[i - 1]))
    for i in range(k - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2.0 * goal_decel * ds[i]))
    return sign * v


@dataclass(frozen=True)
class FollowInfo:
    """What ``PathFollower.command`` saw and decided."""

    cross_track_error: float  # Stanley's guide point (m, positive right of the path)
    rear_error: float  # the rear axle's signed distance from the trajectory (m, same sign)
    target_speed: float  # m/s, signed (negative reversing)
    index: int  # trajectory row at (or just behind) the rear axle
    segment: int  # the same-direction run being driven (0, 1, ...)
    remaining: float  # metres along the run from the rear axle to its end (negative: past it)
    distance_to_end: float  # straight-line distance from the rear axle to the last row, m
    done: bool  # the last run's end reached (within goal_tolerance) and the vehicle stopped


class PathFollower:
    """Drives a (K, 4) trajectory: Stanley for the steering, and for the acceleration a PID on
    the speed along the direction of travel, with the profile's own acceleration over the next
    `feedforward_lead` metres as feed-forward, toward ``speed_profile``'s targets at the rear
    axle.

    `params` is the vehicle (its geometry and limits), `config` the gains and the profile's
    limits (the fields named below are ``ControlConfig``'s); `stanley` and `speed_pid`, when
    given, replace the controllers built from them. The profile of each run keeps to
    `max_speed` / `max_reverse_speed` (default: the vehicle's), `max_lateral_accel`,
    `goal_accel` and `goal_decel`, and (with `slow_for_steering`) slows where the path's
    steering angle swings faster than the vehicle's ``max_steer_rate`` can follow within
    `steer_window` metres. That matters on Hybrid A* paths, which use full lock and switch lock
    to lock within a metre: plan them with a little less steering than the vehicle has (say
    0.45 of 0.5 rad), or any lag leaves the vehicle no steering to recover with.

    Each same-direction run is driven in turn: the follower slows to a stop at the run's end
    (its rear axle within `goal_tolerance` of it along the path), and only when stopped
    (``|speed| <= stop_speed``) does it start the next run, in the other direction. Starting a
    run at standstill (`align_at_start`), it first turns the wheels to within
    `steer_tolerance` of Stanley's command. Below `goal_tolerance` from a run's end it brakes
    to standstill (at up to ``max_decel``); before that it never asks for less than
    `creep_speed`, so a lagging speed loop cannot stall short of the end. Call ``command`` once
    per ``params.dt``; `window` is the nearest-point search's (Stanley's, when it makes one,
    and the rear axle's own progress along the run).
    """

    def __init__(
        self,
        params: BicycleParams,
        config: ControlConfig,
        *,
        stanley: Stanley | None = None,
        speed_pid: PID | None = None,
        max_speed: float | None = None,
        max_reverse_speed: float | None = None,
    ) -> None:
        if not isinstance(params, BicycleParams):
            raise TypeError(f"params: expected a BicycleParams, got {type(params).__name__}")
        if not isinstance(config, ControlConfig):
            raise TypeError(f"config: expected a ControlConfig, got {type(config).__name__}")
        self.params, self.config = params, config
        if stanley is None:
            stanley = Stanley.from_config(params, config)
        if not isinstance(stanley, Stanley):
            raise TypeError(f"stanley: expected a Stanley, got {type(stanley).__name__}")
        self.stanley = stanley
        if speed_pid is None:
            speed_pid = PID(
                config.speed_kp,
                config.speed_ki,
                config.speed_kd,
                -params.max_decel,
                params.max_accel,
                i_limit=config.speed_i_limit,
            )
        if not isinstance(speed_pid, PID):
            raise TypeError(f"speed_pid: expected a PID, got {type(speed_pid).__name__}")
        self.speed_pid = speed_pid
        # Cruise limits: the vehicle's, or lower ones.
        self.max_speed, self.max_reverse_speed = params.max_speed, params.max_reverse_speed
        if max_speed is not None:
            self.max_speed = min(
                _number("max_speed", max_speed, low=0.0, strict=True), params.max_speed
            )
        if max_reverse_speed is not None:
            v = _number("max_reverse_speed", max_reverse_speed, low=0.0, strict=True)
            self.max_reverse_speed = min(v, params.max_reverse_speed)
        c = config
        self.max_lateral_accel = _number(
            "max_lateral_accel", c.max_lateral_accel, low=0.0, strict=True
        )
        self.goal_decel = _number("goal_decel", c.goal_decel, low=0.0, strict=True)
        self.goal_accel = _number("goal_accel", c.goal_accel, low=0.0, strict=True)
        self.steer_window = _number("steer_window", c.steer_window, low=0.0, strict=True)
        self.goal_tolerance = _number("goal_tolerance", c.goal_tolerance, low=0.0, strict=True)
        self.stop_speed = _number("stop_speed", c.stop_speed, low=0.0, strict=True)
        self.creep_speed = _number("creep_speed", c.creep_speed, low=0.0, strict=True)
        self.slow_for_steering = bool(c.slow_for_steering)
        self.align_at_start = bool(c.align_at_start)
        self.steer_tolerance = _number("steer_tolerance", c.steer_tolerance, low=0.0, strict=True)
        self.feedforward_lead = _number(
            "feedforward_lead", c.feedforward_lead, low=0.0, strict=True
        )
        self.window = _count("window", c.window, 1)
        self._runs: list[FloatArray] = []
        self._offsets: list[int] = []
        self._profiles: list[FloatArray] = []
        self._run = 0
        self._rear: _Matcher | None = None
        self._done = False
        self._aligning = False

    @property
    def runs(self) -> list[FloatArray]:
        """The trajectory's same-direction runs (``split_at_cusps``)."""
        return list(self._runs)

    @property
    def done(self) -> bool:
        return self._done

    def set_path(self, trajectory: npt.ArrayLike) -> None:
        """Follow `trajectory` ((K, 4), starting near the vehicle) from its first row."""
        runs = split_at_cusps(trajectory)
        self._runs = runs
        self._offsets = np.cumsum([0] + [len(r) - 1 for r in runs[:-1]]).tolist()
        self._profiles = []
        for run in runs:
            prof = speed_profile(
                run,
                self.max_speed,
                self.max_lateral_accel,
                self.goal_decel,
                0.0,
                self.max_reverse_speed,
                self.params.max_steer_rate if self.slow_for_steering else None,
                self.params.wheelbase,
                self.steer_window,
                self.goal_accel,
            )
            self._profiles.append(np.abs(prof))
        self._start_run(0)

    def reset(self) -> None:
        """Start the current trajectory again from its first run."""
        if not self._runs:
            return
        self._start_run(0)

    def _start_run(self, r: int) -> None:
        self._run = r
        self._done = False
        self._aligning = self.align_at_start
        run = self._runs[r]
        self.stanley.set_path(run)
        self._rear = _Matcher(run[:, :2].copy(), self.window, self.stanley.behind)
        self.speed_pid.reset()

    def _target(self, along: float) -> float:
        """The target speed's magnitude `along` metres into the current run (before its end's
        tolerance): the profile, the ramp down to the run's end, and at least `creep_speed`."""
        assert self._rear is not None
        s = self._rear.s
        remaining = max(float(s[-1]) - along, 0.0)
        profile = float(np.interp(along, s, self._profiles[self._run]))
        ramp = math.sqrt(2.0 * self.goal_decel * remaining)
        return max(min(profile, ramp), self.creep_speed)

    def command(self, state: VehicleState) -> tuple[float, float, FollowInfo]:
        """(steering angle, acceleration, info) for `state`, for the next ``params.dt``."""
        if not isinstance(state, VehicleState):
            raise TypeError(f"state: expected a VehicleState, got {type(state).__name__}")
        if self._rear is None:
            raise RuntimeError("PathFollower.command: no path; call set_path first")
        run = self._runs[self._run]
        direction = float(run[0, 3])
        last = self._run == len(self._runs) - 1
        rear = self._rear.match(state.x, state.y)
        remaining = float(self._rear.s[-1]) - rear.along
        reached = remaining <= self.goal_tolerance
        stopped = abs(state.speed) <= self.stop_speed
        if reached and stopped and not last:
            self._start_run(self._run + 1)
            return self.command(state)
        if reached and stopped:
            self._done = True
        out = self.stanley.steer(state)
        p = self.params
        if self._aligning and (not stopped or abs(out.steer - state.steer) <= self.steer_tolerance):
            self._aligning = False  # under way (or told to be), or the wheels point right
        if reached or self._done or self._aligning:
            target = 0.0
            accel = min(max(-state.speed / p.dt, -p.max_decel), p.max_decel)
            self.speed_pid.reset()
        else:
            # The target where the rear axle is, and as feed-forward the acceleration that
            # keeps to the profile over the next `feedforward_lead`: v dv/ds = d(v^2 / 2)/ds.
            target = self._target(rear.along)
            lead = min(self.feedforward_lead, remaining - self.goal_tolerance)
            ff = 0.0
            if lead > 1e-3:
                ff = (self._target(rear.along + lead) ** 2 - target**2) / (2.0 * lead)
            out_v = self.speed_pid.update(target, direction * state.speed, p.dt, feedforward=ff)
            accel = direction * out_v
            target *= direction
        ex, ey, _ = self._runs[-1][-1, :3]
        info = FollowInfo(
            cross_track_error=out.cross_track_error,
            rear_error=-rear.left,
            target_speed=target,
            index=self._offsets[self._run] + rear.segment,
            segment=self._run,
            remaining=remaining,
            distance_to_end=math.hypot(ex - state.x, ey - state.y),
            done=self._done,
        )
        return out.steer, accel, info
