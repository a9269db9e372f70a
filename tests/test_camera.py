"""The simulated roof camera (offroad.sim.camera): the frame's arrays and their agreement (no
return exactly where the label is SKY), points on their pixels' rays and on the terrain, the
ground against a brute-force ray march, a rock and a tree placed in front of the camera, the
ditch seen from 10 m and from close, trail labels, the range noise and its seeding, a held
Camera across worlds, bad input, and the bench command (untimed)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from helpers import names
from offroad.cli import app
from offroad.sim.camera import Camera, CameraParams, CameraPose, Frame, camera_pose, render
from offroad.sim.world import (
    DITCH_DEPTH,
    DRIVABLE,
    Obstacles,
    Terrain,
    World,
    make_world,
    scenario,
)

QUIET = CameraParams(noise_a=0.0, noise_b=0.0)  # no range noise: exact geometry
TRAIL = (Terrain.DIRT, Terrain.GRAVEL, Terrain.SAND)


@pytest.fixture(scope="module")
def world() -> World:
    return make_world(0)


@pytest.fixture(scope="module")
def ditch_worlds() -> tuple[World, World]:
    """The seed-0 world with the ditch, and without (otherwise the same)."""
    return make_world(0, ditch=True), make_world(0, ditch=False)


def poses(world: World) -> list[tuple[float, float, float]]:
    """A few poses along and across trail A."""
    x, y, h = scenario("trail-north", world).start
    return [(x, y, h), (x + 2.0, y + 15.0, h + 0.6), (x - 1.0, y + 30.0, h - 0.9)]


def ground_at(world: World, x: float, y: float) -> float:
    return float(world.height_at(np.array([x], np.float32), np.array([y], np.float32))[0])


def bare(world: World, **objects: np.ndarray) -> World:
    """`world` with only the given obstacles (none by default)."""
    none3, none1 = np.zeros((0, 3)), np.zeros(0)
    fields = dict(
        rock_centre=none3,
        rock_half=none3,
        rock_yaw=none1,
        tree_base=none3,
        tree_radius=none1,
        tree_height=none1,
        crown_radius=none1,
    )
    fields.update(objects)
    return dataclasses.replace(world, obstacles=Obstacles(**fields))


def pixel_rays(frame: Frame, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Unit map-frame rays through pixel centres, from the intrinsics and the camera's
    orientation, rebuilt here from the heading and the pitch."""
    p, (_, _, heading) = frame.params, frame.pose.vehicle
    k = p.intrinsics
    cam = np.stack(
        [(cols + 0.5 - k[0, 2]) / k[0, 0], (rows + 0.5 - k[1, 2]) / k[1, 1], np.ones(len(rows))],
        -1,
    )
    pitch = math.radians(p.pitch_deg)
    ch, sh, cp, sp = math.cos(heading), math.sin(heading), math.cos(pitch), math.sin(pitch)
    right = np.array([sh, -ch, 0.0])
    down = np.array([-sp * ch, -sp * sh, -cp])
    forward = np.array([cp * ch, cp * sh, -sp])
    d = cam @ np.stack([right, down, forward])
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def march(world: World, origin: np.ndarray, d: np.ndarray, far: float) -> np.ndarray:
    """Brute force: the first range where each ray is below the ground (1 cm steps, then
    bisection), inf if none within `far`."""
    out = np.full(len(d), np.inf)
    alive = np.arange(len(d))
    steps = np.arange(0.2, far, 0.01)
    for chunk in np.array_split(steps, max(1, len(steps) // 200)):
        if not len(alive):
            break
        p = origin + chunk[None, :, None] * d[alive, None, :]
        below = p[..., 2] < world.height_at(p[..., 0], p[..., 1])
        hit = below.any(axis=1)
        first = np.argmax(below, axis=1)[hit]
        lo, hi = chunk[first] - 0.01, chunk[first]
        rays = d[alive[hit]]
        for _ in range(12):
            mid = 0.5 * (lo + hi)
            q = origin + mid[:, None] * rays
            under = q[:, 2] < world.height_at(q[:, 0], q[:, 1])
            hi, lo = np.where(under, mid, hi), np.where(under, lo, mid)
        out[alive[hit]] = hi
        alive = alive[~hit]
    return out


# --- the frame ---------------------------------------------------------------------------------


def test_frame_shapes_and_dtypes(world: World) -> None:
    f = render(world, poses(world)[0])
    assert f.rgb.shape == (360, 640, 3) and f.rgb.dtype == np.uint8
    assert f.points.shape == (360, 640, 3) and f.points.dtype == np.float32
    assert f.labels.shape == (360, 640) and f.labels.dtype == np.uint8
    assert f.depth.shape == (360, 640) and f.depth.dtype == np.float32
    assert isinstance(f.pose, CameraPose) and f.params == CameraParams()
    assert f.drivable.shape == (360, 640) and f.drivable.dtype == np.bool_
    np.testing.assert_array_equal(f.drivable, np.isin(f.labels, list(DRIVABLE)))
    small = render(world, poses(world)[0], CameraParams(width=100, height=60))
    assert small.rgb.shape == (60, 100, 3) and small.points.shape == (60, 100, 3)
    for w, h in ((1, 1), (3, 2), (12, 8)):  # tiny frames (the voxelize bench's small clouds)
        tiny = render(world, poses(world)[0], CameraParams(width=w, height=h))
        assert tiny.points.shape == (h, w, 3) and (tiny.labels[-1] != Terrain.SKY).all()
    # a frame of open country: ground at the bottom, sky at the top, all classes valid
    assert set(np.unique(f.labels)) <= set(Terrain)
    assert (f.labels[-1] != Terrain.SKY).all()
    assert (f.labels[0] == Terrain.SKY).mean() > 0.3


def test_no_return_exactly_where_the_label_is_sky(world: World) -> None:
    for pose in poses(world):
        f = render(world, pose)
        sky = f.labels == Terrain.SKY
        assert sky.any() and not sky.all()
        nan = np.isnan(f.points)
        np.testing.assert_array_equal(nan.any(-1), sky)
        np.testing.assert_array_equal(nan.all(-1), sky)
        np.testing.assert_array_equal(~np.isfinite(f.depth), sky)
        assert (f.depth[~sky] > 0).all()
    # returns are cut at max_range on the true range (the noisy one may stray past it)
    f = render(world, poses(world)[0], QUIET)
    assert f.depth[np.isfinite(f.depth)].max() <= QUIET.max_range
    assert f.depth[np.isfinite(f.depth)].max() > QUIET.max_range - 1.0


def test_camera_pose_is_the_mount(world: World) -> None:
    x, y, h = poses(world)[1]
    c = camera_pose(world, (x, y, h), CameraParams(forward_offset=1.0, mount_height=1.8))
    ground = ground_at(world, x, y)
    np.testing.assert_allclose(c.position, (x + math.cos(h), y + math.sin(h), ground + 1.8))
    np.testing.assert_allclose(c.rotation.T @ c.rotation, np.eye(3), atol=1e-12)
    p = math.radians(12.0)
    forward = (math.cos(p) * math.cos(h), math.cos(p) * math.sin(h), -math.sin(p))
    np.testing.assert_allclose(c.rotation[:, 2], forward, atol=1e-12)
    assert c.vehicle == (x, y, h)


# --- geometry ------------------------------------------------------------------------------


@pytest.mark.parametrize("params", [CameraParams(), QUIET], ids=["noise", "quiet"])
def test_points_lie_on_their_pixel_rays(world: World, params: CameraParams) -> None:
    for pose in poses(world):
        f = render(world, pose, params)
        rows, cols = np.nonzero(f.labels != Terrain.SKY)
        pts = f.points[rows, cols].astype(np.float64)
        cam = f.pose.to_camera(pts)
        assert (cam[:, 2] > 0).all()
        k = params.intrinsics
        u = k[0, 0] * cam[:, 0] / cam[:, 2] + k[0, 2]
        v = k[1, 1] * cam[:, 1] / cam[:, 2] + k[1, 2]
        err = np.hypot(u - (cols + 0.5), v - (rows + 0.5))
        assert err.max() < 0.5, err.max()
        assert np.median(err) < 0.01
        # and `depth` is the range to them, along the same rays
        rng = np.linalg.norm(pts - np.array(f.pose.position), axis=1)
        np.testing.assert_allclose(f.depth[rows, cols], rng, rtol=1e-4, atol=1e-4)
        d = pixel_rays(f, rows, cols)
        np.testing.assert_allclose(
            pts, np.array(f.pose.position) + rng[:, None] * d, rtol=0, atol=2e-3
        )


@pytest.mark.parametrize("ditch", [False, True])
def test_ground_points_lie_on_the_terrain(ditch: bool) -> None:
    w = make_world(0, ditch=ditch)
    for pose in [*poses(w), scenario("bypass-north", w).start]:
        f = render(w, pose, QUIET)
        ground = f.labels < Terrain.ROCK
        pts = f.points[ground]
        res = np.abs(pts[:, 2] - w.height_at(pts[:, 0], pts[:, 1]))
        assert res.max() < 2e-3, res.max()  # NEWTON_TOL, 1 mm, and float32 rounding
        assert np.median(res) < 5e-4
        # and their labels are the terrain's there
        same = f.labels[ground] == w.terrain_at(pts[:, 0], pts[:, 1])
        assert same.mean() > 0.999


def test_ground_matches_a_brute_force_ray_march(ditch_worlds: tuple[World, World]) -> None:
    """Every 9th pixel's first ground crossing (no objects) by 1 cm steps: occlusion by hills
    and the ditch's walls as the renderer's y-buffer has it."""
    w = bare(ditch_worlds[0])
    x, y, h = scenario("ditch", w).start
    for pose in [(x, y, h), (x + 3.0, y + 20.0, h + 0.7), (x, y + 14.0, h)]:
        f = render(w, pose, QUIET)
        rows, cols = np.mgrid[4:360:9, 4:640:9]
        rows, cols = rows.ravel(), cols.ravel()
        ref = march(w, np.array(f.pose.position), pixel_rays(f, rows, cols), 41.0)
        ref[ref > f.params.max_range] = np.inf
        got = f.depth[rows, cols]
        assert (np.isfinite(ref) == np.isfinite(got)).mean() > 0.995
        both = np.isfinite(ref) & np.isfinite(got)
        close = np.abs(got[both] - ref[both]) < np.maximum(0.03, 0.005 * ref[both])
        assert close.mean() > 0.99, close.mean()


def test_a_rock_ahead_is_seen_at_its_range(world: World) -> None:
    x, y, h = poses(world)[0]
    c, s = math.cos(h), math.sin(h)
    ahead = 9.0  # metres from the rear axle to the rock's centre
    bx, by = x + ahead * c, y + ahead * s
    half = np.array([0.5, 0.7, 0.4])
    bz = ground_at(world, bx, by) + 0.3
    w = bare(
        world, rock_centre=np.array([[bx, by, bz]]), rock_half=half[None], rock_yaw=np.array([h])
    )
    f = render(w, (x, y, h), QUIET)
    rock = f.labels == Terrain.ROCK
    assert rock.sum() > 500
    # every rock point is on the box's surface
    rel = f.points[rock].astype(np.float64) - (bx, by, bz)
    local = np.stack([rel[:, 0] * c + rel[:, 1] * s, rel[:, 1] * c - rel[:, 0] * s, rel[:, 2]], 1)
    assert np.abs(np.abs(local / half).max(axis=1) - 1.0).max() < 1e-3
    # the centre of its near face: the range to the face's plane along that pixel's ray
    face = np.array([bx - half[0] * c, by - half[0] * s, bz])
    cam = f.pose.to_camera(face[None])[0]
    k = f.params.intrinsics
    col = int(k[0, 0] * cam[0] / cam[2] + k[0, 2])
    row = int(k[1, 1] * cam[1] / cam[2] + k[1, 2])
    assert f.labels[row, col] == Terrain.ROCK
    d = pixel_rays(f, np.array([row]), np.array([col]))[0]
    normal = np.array([c, s, 0.0])
    expect = (face - np.array(f.pose.position)) @ normal / (d @ normal)
    assert abs(f.depth[row, col] - expect) < 1e-3
    # the ground around it is still ground, and without the rock that pixel sees farther
    assert not rock[-1].any() and (f.labels[-1] != Terrain.SKY).all()
    assert render(bare(world), (x, y, h), QUIET).depth[row, col] > expect + 0.5


def test_a_tree_ahead_is_seen_on_its_trunk_and_crown(world: World) -> None:
    x, y, h = poses(world)[0]
    c, s = math.cos(h), math.sin(h)
    tx, ty = x + 8.0 * c - 2.0 * s, y + 8.0 * s + 2.0 * c  # 8 m ahead, 2 m to the left
    tz = ground_at(world, tx, ty) - 0.2
    w = bare(
        world,
        tree_base=np.array([[tx, ty, tz]]),
        tree_radius=np.array([0.3]),
        tree_height=np.array([4.0]),
        crown_radius=np.array([1.5]),
    )
    f = render(w, (x, y, h), QUIET)
    tree = f.labels == Terrain.TREE
    assert tree.sum() > 2000
    p = f.points[tree].astype(np.float64)
    radial = np.hypot(p[:, 0] - tx, p[:, 1] - ty)
    on_trunk = (np.abs(radial - 0.3) < 1e-3) & (p[:, 2] >= tz - 1e-3) & (p[:, 2] <= tz + 4.0)
    on_crown = np.abs(np.linalg.norm(p - (tx, ty, tz + 4.0), axis=1) - 1.5) < 1e-3
    assert (on_trunk | on_crown).all()
    assert on_trunk.sum() > 200 and on_crown.sum() > 1000
    # the near side: the outward normal at every hit faces the camera
    view = p - np.array(f.pose.position)
    crown_normal = p - (tx, ty, tz + 4.0)
    trunk_normal = np.column_stack([p[:, 0] - tx, p[:, 1] - ty, np.zeros(len(p))])
    normal = np.where(on_crown[:, None], crown_normal, trunk_normal)
    assert ((normal * view).sum(axis=1) < 0).all()


def test_the_ditch_is_seen_as_deep_as_the_geometry_allows(
    ditch_worlds: tuple[World, World],
) -> None:
    """Approaching the ditch on trail A: from 10 m its far wall shows (points well below the
    undisturbed ground, as deep as a brute-force ray cast sees them: a 1.8 m camera over a
    1.4 m wide ditch sees about 1.4 * 1.8 / 10 m of the far wall); from 2.5 m, its floor
    (0.8 m down)."""
    w, w0 = ditch_worlds
    cut = w0.height - w.height > 0.01  # the ditch's samples
    i, j = np.nonzero(cut)
    centre = np.array([j.mean(), i.mean()]) * w.resolution + np.array(w.origin)
    a = w.trails["A"]
    for gap, least in ((10.0, 0.12), (2.5, 0.7)):
        # the camera (1 m ahead of the rear axle) `gap` metres before the ditch's centre
        south = a[a[:, 1] < centre[1]]
        x, y = south[np.argmin(np.abs(np.linalg.norm(south - centre, axis=1) - (gap + 1.0)))]
        heading = math.atan2(centre[1] - y, centre[0] - x)
        f = render(w, (float(x), float(y), heading), QUIET)
        pts = f.points[f.labels != Terrain.SKY].astype(np.float64)
        ii, jj = w.index(pts[:, 0], pts[:, 1])
        inside = cut[ii, jj]
        drop = w0.height_at(pts[:, 0], pts[:, 1]) - pts[:, 2]
        assert inside.sum() > 30
        deepest = drop[inside].max()
        assert deepest > least, (gap, deepest)
        # the ray cast agrees on how deep one can see into it (on a sample of those pixels)
        rows, cols = np.nonzero(f.labels != Terrain.SKY)
        sel = np.flatnonzero(inside)[:: max(1, inside.sum() // 1500)]
        d = pixel_rays(f, rows[sel], cols[sel])
        o = np.array(f.pose.position)
        ref = o + march(bare(w), o, d, 41.0)[:, None] * d
        ref_drop = w0.height_at(ref[:, 0], ref[:, 1]) - ref[:, 2]
        assert abs(drop[sel].max() - ref_drop.max()) < 0.03
        assert drop[sel].max() > least - 0.05
    assert DITCH_DEPTH == 0.8


def test_trail_pixels_are_trail_classes(world: World) -> None:
    for name in ("trail-north", "ditch"):
        f = render(world, scenario(name, world).start)
        patch = f.labels[320:, 300:340]  # just ahead of the bonnet, on the trail
        assert np.isin(patch, TRAIL).all(), np.unique(patch)
        assert f.drivable[320:, 300:340].all()
        assert not np.isin(f.labels[f.labels < Terrain.SKY], TRAIL).all()  # grass beside it


def test_colours_separate_trail_grass_and_sky(world: World) -> None:
    f = render(world, scenario("trail-north", world).start)
    rgb = f.rgb.reshape(-1, 3).astype(float)
    lab = f.labels.reshape(-1)
    trail = rgb[np.isin(lab, TRAIL)].mean(0)
    grass = rgb[np.isin(lab, [Terrain.PATCHY_GRASS, Terrain.TALL_GRASS])].mean(0)
    sky = rgb[lab == Terrain.SKY].mean(0)
    assert grass[1] > grass[0] and grass[1] > grass[2]  # green
    assert trail[0] > trail[2]  # brown-grey, no blue cast
    assert sky[2] > sky[0] and sky[2] > 150  # blue and bright
    assert np.linalg.norm(trail - grass) > 30 and np.linalg.norm(sky - grass) > 80


# --- noise and seeds -----------------------------------------------------------------------


def test_same_seed_same_frame(world: World) -> None:
    pose = poses(world)[1]
    a, b = render(world, pose), render(world, pose)
    for name in ("rgb", "points", "labels", "depth"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    c, d = render(world, pose, rng=7), render(world, pose, rng=7)
    np.testing.assert_array_equal(c.depth, d.depth)
    assert not np.array_equal(a.depth, c.depth)  # another seed, other noise
    np.testing.assert_array_equal(a.labels, c.labels)  # on the same surfaces
    np.testing.assert_array_equal(a.rgb, c.rgb)
    other = render(world, pose, CameraParams(seed=3))
    assert not np.array_equal(a.depth, other.depth)
    g = np.random.default_rng(11)
    e, e2 = render(world, pose, rng=g), render(world, pose, rng=g)
    assert not np.array_equal(e.depth, e2.depth)  # the generator moved on
    np.testing.assert_array_equal(e.depth, render(world, pose, rng=np.random.default_rng(11)).depth)


def test_range_noise_is_stereo_like(world: World) -> None:
    pose = poses(world)[0]
    true = render(world, pose, QUIET).depth
    p = CameraParams(noise_a=0.01, noise_b=0.002)
    noisy = render(world, pose, p).depth
    ok = np.isfinite(true)
    np.testing.assert_array_equal(ok, np.isfinite(noisy))
    z = (noisy[ok] - true[ok]) / (p.noise_a + p.noise_b * true[ok] ** 2)
    assert abs(z.mean()) < 0.02 and 0.97 < z.std() < 1.03


def test_a_held_camera_renders_each_world_as_a_new_one_does(
    world: World, ditch_worlds: tuple[World, World]
) -> None:
    """A Camera keeps the last world's height field and objects: going from world to world and
    back, each frame is the one a new Camera (`render`) gives of that world."""
    ditched, _ = ditch_worlds
    pose = scenario("ditch", world).start  # the ditch is 25 m ahead
    params = CameraParams(width=320, height=180)
    camera = Camera(params)
    frames = {}
    for w in (world, ditched, world, make_world(1), ditched):
        got, want = camera.render(w, pose, rng=5), render(w, pose, params, rng=5)
        for name in ("rgb", "points", "labels", "depth"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
        frames[id(w)] = got
    assert len(frames) == 3
    assert not np.array_equal(frames[id(world)].depth, frames[id(ditched)].depth)


# --- bad input -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "pose",
    [
        (float("nan"), 10.0, 0.0),
        (60.0, 10.0, float("inf")),
        (60.0, 10.0),
        "abc",
        None,
        (500.0, 10.0, 0.0),
    ],  # fmt: skip
)
def test_bad_pose_is_an_error(world: World, pose: object) -> None:
    with pytest.raises(ValueError) as e:
        render(world, pose)  # type: ignore[arg-type]
    assert names(e.value, "pose")


@pytest.mark.parametrize(
    ("arg", "value"),
    [
        ("width", 0),
        ("width", 64.5),
        ("height", True),
        ("hfov_deg", float("nan")),
        ("hfov_deg", 179.0),
        ("mount_height", 0.0),
        ("forward_offset", float("inf")),
        ("pitch_deg", 70.0),
        ("pitch_deg", 50.0),  # with half the vertical view (34 deg), rays would point back
        ("max_range", 0.0),
        ("noise_a", -0.01),
        ("noise_b", "0.1"),
        ("seed", -1),
    ],
)
def test_bad_params_are_an_error(arg: str, value: object) -> None:
    with pytest.raises(ValueError) as e:
        CameraParams(**{arg: value})  # type: ignore[arg-type]
    assert names(e.value, arg)


def test_bad_world_params_or_rng_are_an_error(world: World) -> None:
    pose = poses(world)[0]
    for kwargs, arg in (
        ({"world": "world"}, "world"),
        ({"params": {"width": 640}}, "params"),
        ({"rng": "seed"}, "rng"),
        ({"rng": -3}, "rng"),
    ):
        call = {"world": world, "pose": pose, **kwargs}
        with pytest.raises(ValueError) as e:
            render(**call)  # type: ignore[arg-type]
        assert names(e.value, arg)
    with pytest.raises(ValueError) as e:
        Camera({"width": 640})  # type: ignore[arg-type]
    assert names(e.value, "params")


# --- the bench command ---------------------------------------------------------------------


def test_cli_bench_camera() -> None:
    result = CliRunner().invoke(app, ["bench", "camera", "--repeats", "1"])
    assert result.exit_code == 0, result.output
    assert "640 x 360" in result.output and "1280 x 720" in result.output
    assert result.output.count("met: ") + result.output.count("MISSED: ") == 1
