"""The Rust core's ground march of the simulated camera (`offroad._planner.ground_march`, called
by `offroad.sim.camera._ground`) against the numpy code it replaced, kept here as the
reference: the same ground pixels and ranges on flat ground, slopes, the ditch from far and
near, a trail's edge and rays grazing a crest, and its arguments checked by name."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pytest

import offroad.sim.camera as camera
from offroad._planner import ground_march
from offroad.sim.camera import (
    BRACKET,
    FALLBACK_SLACK,
    FALLBACK_STEPS,
    MARCH,
    NEWTON_STEPS,
    NEWTON_TOL,
    STEP_FAR,
    STEP_MAX,
    STEP_MIN,
    STEP_REL,
    STEP_REL_FAR,
    Camera,
    CameraParams,
    CameraPose,
    camera_pose,
)
from offroad.sim.world import World, build, make_world, scenario

_BIG = 256.0  # key offset between strip columns (more than twice the largest |depression|)
_ZETA_MAX = 100.0  # depressions (tan) are clipped to +-this
_CHUNK = 6  # strip columns searched at a time


class _Heights:
    """A world's height field as `World.height_at` samples it (bilinear between sample
    centres, clamped at the border), with its exact gradient (the bilinear patch's): numpy."""

    def __init__(self, world: World) -> None:
        self.z = np.ascontiguousarray(world.height, np.float32)
        self.inv = np.float32(1.0 / world.resolution)
        self.off = (
            np.float32(-world.origin[0] / world.resolution - 0.5),
            np.float32(-world.origin[1] / world.resolution - 0.5),
        )
        self.shape = self.z.shape

    def sample(
        self, x: np.ndarray, y: np.ndarray, grad: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        n, m = self.shape
        u = x * self.inv + self.off[0]
        v = y * self.inv + self.off[1]
        np.clip(u, 0, m - 1.001, out=u)
        np.clip(v, 0, n - 1.001, out=v)
        ju, iv = np.floor(u), np.floor(v)
        fu, fv = u - ju, v - iv
        k = iv.astype(np.intp) * m + ju.astype(np.intp)
        z = self.z.reshape(-1)
        a, b, c, d = z[k], z[k + 1], z[k + m], z[k + m + 1]
        top = a + (b - a) * fu
        h = top + ((c + (d - c) * fu) - top) * fv
        if not grad:
            return h, None, None
        return (
            h,
            ((b - a) + (d - c - b + a) * fv) * self.inv,
            ((c - a) + (d - c - b + a) * fu) * self.inv,
        )


def _march_distances(near: float, far: float) -> np.ndarray:
    out = [near]
    r = near
    while r < far:
        step = min(max(STEP_REL * r, STEP_MIN), STEP_MAX) if r < STEP_FAR else STEP_REL_FAR * r
        r += step
        out.append(r)
    return np.array(out, np.float32)


@dataclass
class _Reference:
    """The reference's ground: the pixels (flat indices, in the strip's order), their ranges
    and rays (map frame); and how many rays needed Newton steps and the fallback search."""

    idx: np.ndarray
    t: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    dz: np.ndarray
    newton: int
    fallback: int


def reference_ground(
    field: _Heights, strip: camera._Strip, params: CameraParams, cam: CameraPose
) -> _Reference:
    """The ground every pixel sees first, if any within range (and a little beyond): the
    strip's columns sampled as one (K, Wv) array, a searchsorted of every pixel's key into the
    running minima's, the crossing on the segment, masked Newton steps and the fallback."""
    f32 = np.float32
    o = cam.position
    ch, sh = math.cos(cam.vehicle[2]), math.sin(cam.vehicle[2])
    inv = 1.0 / np.sqrt(1.0 + strip.tau**2)
    cx = ((ch + strip.tau * sh) * inv).astype(f32)
    cy = ((sh - strip.tau * ch) * inv).astype(f32)
    zeta_max = float(strip.zeta.max())
    near = max(0.25, 0.6 * params.mount_height / zeta_max) if zeta_max > 0 else 0.25
    rho = _march_distances(near, params.max_range * 1.02 + 0.5)
    kn, wv = len(rho), len(strip.tau)
    r = rho[:, None]
    sz, _, _ = field.sample(r * cx + f32(o[0]), r * cy + f32(o[1]), grad=False)  # (K, Wv)
    zeta = (f32(o[2]) - sz) * (f32(1.0) / r)
    np.clip(zeta, -_ZETA_MAX, _ZETA_MAX, out=zeta)
    m = np.minimum.accumulate(zeta, axis=0)
    # per strip column, the running minimum's keys ascend: column * _BIG - m
    keys = np.arange(wv, dtype=np.float64)[:, None] * _BIG - m.T
    pixel_keys = strip.col * _BIG - strip.zeta.astype(np.float64)
    bounds = np.arange(0, wv + _CHUNK, _CHUNK).clip(max=wv)
    starts = np.searchsorted(strip.col, bounds)
    flat_keys = keys.reshape(-1)
    pos = np.empty(len(pixel_keys), np.int64)
    for c0, c1, q0, q1 in zip(bounds[:-1], bounds[1:], starts[:-1], starts[1:], strict=True):
        k0 = c0 * kn
        pos[q0:q1] = np.searchsorted(flat_keys[k0 : c1 * kn], pixel_keys[q0:q1])
        pos[q0:q1] += k0
    k = pos - strip.col * kn
    hit = np.flatnonzero(k < kn)
    k = k[hit]
    # the segment between the sample the ray first passes below (a) and the one before (b)
    oz = f32(o[2])
    zt = np.empty((wv, kn + 1), f32)
    zt[:, 0] = oz - f32(params.mount_height)
    zt[:, 1:] = sz.T
    rho_p = np.concatenate([np.zeros(1, f32), rho])
    ia = pos[hit] + strip.col[hit] + 1
    zflat = zt.reshape(-1)
    za, zb = zflat[ia], zflat[ia - 1]
    rho_a, rho_b = rho_p[k + 1], rho_p[k]
    zp = strip.zeta[hit]
    fb = oz - zb - zp * rho_b
    fa = oz - za - zp * rho_a
    den = fb - fa
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha = fb / den
    alpha[~(den > 1e-9)] = 1.0
    np.clip(alpha, 0, 1, out=alpha)
    ih = f32(1.0) / strip.hxy[hit]
    t = (rho_b + alpha * (rho_a - rho_b)) * ih
    t_lo = np.maximum(rho_b * ih - f32(BRACKET), f32(0.0))
    t_hi = rho_a * ih + f32(BRACKET)

    ga, gb = strip.a[hit], strip.b[hit]
    gdx, gdy = f32(sh) * ga + f32(ch) * gb, f32(sh) * gb - f32(ch) * ga
    gdz = strip.dz[hit]
    ox, oy = f32(o[0]), f32(o[1])

    def residual(t: np.ndarray, i: slice | np.ndarray) -> np.ndarray:
        zh, _, _ = field.sample(ox + t * gdx[i], oy + t * gdy[i], grad=False)
        return oz + t * gdz[i] - zh

    def newton(t: np.ndarray, i: np.ndarray) -> np.ndarray:
        dx, dy, dz = gdx[i], gdy[i], gdz[i]
        zh, hx, hy = field.sample(ox + t * dx, oy + t * dy)
        assert hx is not None and hy is not None
        fp = dz - (hx * dx + hy * dy)
        np.minimum(fp, f32(-1e-3), out=fp)
        t_new = t - (oz + t * dz - zh) / fp
        np.clip(t_new, t_lo[i], t_hi[i], out=t_new)
        return t_new

    act = np.flatnonzero(np.abs(residual(t, slice(None))) > NEWTON_TOL)
    n_newton = len(act)
    for _ in range(NEWTON_STEPS):
        if not len(act):
            break
        ta = newton(t[act], act)
        t[act] = ta
        act = act[np.abs(residual(ta, act)) > NEWTON_TOL]
    n_fallback = len(act)
    if len(act):
        origin = (ox, oy, oz)
        slack = f32(0.1) + f32(FALLBACK_SLACK) * t_hi[act]
        lo = np.maximum(t_lo[act] - slack, f32(0.05))
        hi = t_hi[act] + slack
        ta = _first_crossing(field, origin, gdx[act], gdy[act], gdz[act], lo, hi)
        miss = np.flatnonzero(~np.isfinite(ta))
        if len(miss):
            far = np.full(len(miss), f32(params.max_range * 1.02 + 0.5))
            am = act[miss]
            ta[miss] = _first_crossing(field, origin, gdx[am], gdy[am], gdz[am], hi[miss], far)
        t[act] = ta
        keep = np.flatnonzero(np.isfinite(t))
        hit, t, gdx, gdy, gdz = hit[keep], t[keep], gdx[keep], gdy[keep], gdz[keep]
    return _Reference(strip.order[hit], t, gdx, gdy, gdz, n_newton, n_fallback)


def _first_crossing(
    field: _Heights,
    o: tuple[np.float32, np.float32, np.float32],
    dx: np.ndarray,
    dy: np.ndarray,
    dz: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
) -> np.ndarray:
    """The first range in [lo, hi] where the ray passes below the ground, by FALLBACK_STEPS
    steps and bisection; inf where there is none, or where it is below the ground at lo."""
    f32 = np.float32
    frac = np.linspace(0.0, 1.0, FALLBACK_STEPS, dtype=f32)
    ts = lo[:, None] + (hi - lo)[:, None] * frac[None, :]

    def above(t: np.ndarray, i: np.ndarray | tuple[slice, None]) -> np.ndarray:
        zh, _, _ = field.sample(o[0] + t * dx[i], o[1] + t * dy[i], grad=False)
        return o[2] + t * dz[i] - zh > 0

    up = above(ts, (slice(None), None))
    below = ~up
    below[:, 0] = False
    first = np.argmax(below, axis=1)
    ok = below[np.arange(len(ts)), first] & up[:, 0]
    rows = np.flatnonzero(ok)
    a = ts[rows, first[rows] - 1]
    b = ts[rows, first[rows]]
    for _ in range(16):
        mid = f32(0.5) * (a + b)
        up_mid = above(mid, rows)
        a = np.where(up_mid, mid, a)
        b = np.where(up_mid, b, mid)
    out = np.full(len(ts), np.inf, f32)
    out[rows] = f32(0.5) * (a + b)
    return out


@pytest.fixture(scope="module")
def cam() -> Camera:
    return Camera(CameraParams())


def _with_height(world: World, height: np.ndarray) -> World:
    return dataclasses.replace(world, height=np.ascontiguousarray(height, np.float32))


def _centres(world: World) -> tuple[np.ndarray, np.ndarray]:
    c = world.origin[0] + (np.arange(world.size) + 0.5) * world.resolution
    return np.meshgrid(c, world.origin[1] + (np.arange(world.size) + 0.5) * world.resolution)


def _ditch_pose(gap: float) -> tuple[World, tuple[float, float, float]]:
    """The ditch world, and a pose on trail A with the camera `gap` metres before the ditch's
    centre, facing it."""
    w, w0 = make_world(0, ditch=True), make_world(0, ditch=False)
    i, j = np.nonzero(w0.height - w.height > 0.01)
    centre = np.array([j.mean(), i.mean()]) * w.resolution + np.array(w.origin)
    a = w.trails["A"]
    south = a[a[:, 1] < centre[1]]
    x, y = south[np.argmin(np.abs(np.linalg.norm(south - centre, axis=1) - (gap + 1.0)))]
    return w, (float(x), float(y), math.atan2(centre[1] - y, centre[0] - x))


def _cases() -> list[tuple[str, World, tuple[float, float, float]]]:
    base = make_world(0)
    start = scenario("trail-north", base).start
    x0, y0, h0 = start
    gx, gy = _centres(base)
    flat = _with_height(base, np.zeros_like(base.height))
    tilted = _with_height(base, 0.12 * (gx - x0) - 0.07 * (gy - y0))
    # a ridge 10 m ahead across the heading, 0.25 m high and 0.6 m wide, on a gentle slope:
    # the rays just over its top graze it and meet the ground behind it
    along = (gx - x0) * math.cos(h0) + (gy - y0) * math.sin(h0)
    ridge = np.maximum(0.25 - np.abs(along - 11.0) * (0.25 / 0.3), 0.0) + 0.02 * along
    crest = _with_height(base, ridge)
    ditch_far, pose_far = _ditch_pose(10.0)
    ditch_near, pose_near = _ditch_pose(2.5)
    trail_world, trail_scen = build("trail-east", 1)
    tx, ty, th = trail_scen.start
    return [
        ("flat", flat, (x0, y0, h0 + 0.3)),
        ("tilted", tilted, start),
        ("tilted, across", tilted, (x0, y0, h0 + 1.7)),
        ("hills", base, (x0 + 2.0, y0 + 15.0, h0 + 0.6)),
        ("crest", crest, start),
        ("ditch from 10 m", ditch_far, pose_far),
        ("ditch from 2.5 m", ditch_near, pose_near),
        # off the trail's centre line, so that its 5 cm edge runs through the view
        ("trail edge", trail_world, (tx + 1.5, ty + 3.0, th + 0.35)),
        ("trail edge, seed 1", trail_world, (tx - 1.2, ty + 20.0, th - 0.4)),
    ]


CASES = _cases()
# Measured on these cases: the same ground pixels and the same ranges to the bit (the same f32
# arithmetic in the same order). The bounds leave room for a platform that rounds a step
# differently (a fused multiply-add): a few ulps of range, and a pixel in 10^4 at a silhouette.
RANGE_ABS, RANGE_REL = 1e-6, 1e-6
SILHOUETTE = 1e-4  # fraction of the ground pixels that may be in one set only


@pytest.mark.parametrize("name,world,pose", CASES, ids=[c[0] for c in CASES])
def test_the_rust_ground_march_matches_the_numpy_one(
    cam: Camera, name: str, world: World, pose: tuple[float, float, float]
) -> None:
    params = cam.params
    c = camera_pose(world, pose, params)
    have = camera._ground(camera._Field(world), cam._strip, params, c)
    want = reference_ground(_Heights(world), cam._strip, params, c)
    assert len(want.idx) > 10_000, name
    # Both are in the strip's order. The reference compares keys column * 256 - depression in
    # f64 where the core compares the depressions: a ray within ~1e-11 of a sample's running
    # minimum (a silhouette: the ray grazes that sample) may take the next sample in one and
    # not in the other, and so meet the ground in one only. None did on these cases.
    only = len(np.setxor1d(have.idx, want.idx))
    assert only <= SILHOUETTE * len(want.idx), (name, only)
    common, ih, iw = np.intersect1d(have.idx, want.idx, assume_unique=True, return_indices=True)
    assert len(common) >= (1 - SILHOUETTE) * len(want.idx)
    dt = np.abs(have.t[ih] - want.t[iw])
    assert (dt <= RANGE_ABS + RANGE_REL * want.t[iw]).all(), (name, float(dt.max()))
    np.testing.assert_array_equal(have.dx[ih], want.dx[iw])
    np.testing.assert_array_equal(have.dy[ih], want.dy[iw])
    np.testing.assert_array_equal(have.dz[ih], want.dz[iw])


def test_the_cases_reach_the_newton_steps_and_the_fallback(cam: Camera) -> None:
    """The comparison above covers every branch: on all but flat ground some rays take Newton
    steps, and on the crest and the ditch some go on to the fallback search."""
    counts = {}
    for name, world, pose in CASES:
        c = camera_pose(world, pose, cam.params)
        r = reference_ground(_Heights(world), cam._strip, cam.params, c)
        counts[name] = (r.newton, r.fallback)
    assert counts["flat"] == (0, 0), counts  # the segment's crossing is exact there
    assert all(n > 0 for name, (n, _) in counts.items() if name != "flat"), counts
    assert counts["crest"][1] > 0 and counts["ditch from 10 m"][1] > 0, counts
    assert sum(f for _, f in counts.values()) > 20, counts


def _args() -> tuple[list[np.ndarray], dict]:
    """Valid arguments: a 4 x 4 flat field, two pixels in one strip column."""
    zeta = np.array([0.5, 0.2], np.float32)
    hxy = (1.0 / np.sqrt(1.0 + zeta * zeta)).astype(np.float32)
    pos = [
        np.zeros((4, 4), np.float32),
        np.zeros(1, np.float64),
        np.zeros(2, np.int64),
        zeta,
        hxy,
        np.zeros(2, np.float32),
        hxy,
        (-zeta * hxy).astype(np.float32),
    ]
    kw = dict(
        inv=5.0,
        off=(1.5, 1.5),
        origin=(0.0, 0.0, 1.8),
        heading=0.0,
        mount_height=1.8,
        max_range=40.0,
        **MARCH,
    )
    return pos, kw


def test_ground_march_on_flat_ground_meets_it_at_h_over_zeta() -> None:
    pos, kw = _args()
    big = np.zeros((200, 200), np.float32)
    p, t, dx, dy = ground_march(big, *pos[1:], **{**kw, "off": (99.5, 99.5)})
    assert p.tolist() == [0, 1]
    zeta = pos[3].astype(np.float64)
    np.testing.assert_allclose(t, 1.8 / zeta * np.sqrt(1 + zeta**2), rtol=1e-5)
    np.testing.assert_array_equal(dx, pos[4])
    np.testing.assert_array_equal(dy, np.zeros(2, np.float32))


def test_ground_march_names_its_bad_arguments() -> None:
    pos, kw = _args()
    p, t, _, _ = ground_march(*pos, **kw)
    assert len(p) == len(t) == 2
    for k, bad, name in [
        (0, np.zeros((1, 4), np.float32), "height"),
        (0, np.zeros((4, 4), np.float64), "height"),
        (0, np.zeros(16, np.float32), "height"),
        (1, np.zeros(1, np.float32), "tau"),
        (2, np.array([0, 1], np.int64), "col"),
        (2, np.zeros(2, np.int32), "col"),
        (3, np.zeros(3, np.float32), "strip"),
        (5, np.zeros(2, np.float64), "a"),
        (7, np.zeros((2, 1), np.float32), "dz"),
        (6, np.zeros(4, np.float32)[::2], "b"),
    ]:
        wrong = list(pos)
        wrong[k] = bad
        with pytest.raises((ValueError, TypeError), match=name):
            ground_march(*wrong, **kw)
    for key, bad in [
        ("inv", float("nan")),
        ("max_range", 0.0),
        ("step_min", 0.0),
        ("fallback_steps", 1),
        ("origin", (0.0, float("inf"), 1.8)),
    ]:
        with pytest.raises(ValueError, match=key.split("_")[0]):
            ground_march(*pos, **{**kw, key: bad})
