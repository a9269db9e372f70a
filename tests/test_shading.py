"""The Rust core's colour step of the simulated camera (`offroad._planner.shade`) against the
numpy code it replaced, kept here as the reference: the same image on frames of a seeded world,
and its arguments checked by name."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import offroad.sim.camera as camera
from offroad._planner import shade
from offroad.sim.camera import (
    _BASE,
    _COARSE,
    _COARSE_AMP,
    _FINE,
    _FINE_AMP,
    AMBIENT,
    DIFFUSE,
    HAZE,
    HAZE_RANGE,
    SUN,
    Camera,
    CameraParams,
)
from offroad.sim.world import Terrain, build

_BARE, _BARK = camera._BARE, camera._BARK


def _tex_at(
    texture: np.ndarray, x: np.ndarray, y: np.ndarray, metres_per_texel: float
) -> np.ndarray:
    """`texture` (`_texture`'s; zero mean, unit deviation), nearest texel, at map points
    (x, y) (1-D float32) at the given scale."""
    s = np.float32(1.0 / metres_per_texel)
    n = len(x)
    out = cv2.remap(
        texture, _rows(x * s), _rows(y * s), cv2.INTER_NEAREST, borderMode=cv2.BORDER_WRAP
    )
    noise = np.multiply(out.reshape(-1)[:n], np.float32(1.0 / 32.0), dtype=np.float32)
    noise -= np.float32(4.0)
    return noise


def _rows(a: np.ndarray) -> np.ndarray:
    return camera._rows(a)


def reference_colour(
    params: CameraParams,
    sky_planes: list[np.ndarray],
    texture: np.ndarray,
    lab: np.ndarray,
    trunk: np.ndarray,
    ret: np.ndarray,
    t: np.ndarray,
    px: np.ndarray,
    py: np.ndarray,
    pz: np.ndarray,
    nx: np.ndarray,
    ny: np.ndarray,
    nz: np.ndarray,
) -> np.ndarray:
    """The RGB image: the returns (flat pixel indices `ret`, their classes, ranges, points and
    normals) textured, shaded and hazy, over the sky."""
    f32 = np.float32
    # texture at the hit point; vertical surfaces (trunks, rock sides) get it by x + z, y - z
    tx, ty = px + f32(0.6) * pz, py - f32(0.6) * pz
    fine = _tex_at(texture, tx, ty, _FINE)
    coarse = _tex_at(texture, ty + f32(37.0), tx - f32(11.0), _COARSE)
    look = lab.copy()
    # patchy grass: dirt shows through where the coarse noise is low
    look[(lab == Terrain.PATCHY_GRASS) & (coarse + f32(0.35) * fine < f32(-0.35))] = _BARE
    look[trunk] = _BARK
    fade = np.clip(f32(1.0) - t * f32(1.0 / 25.0), 0.15, 1.0)
    tex = f32(1.0) + np.take(_FINE_AMP, look) * fine * fade + np.take(_COARSE_AMP, look) * coarse
    lambert = np.maximum(nx * SUN[0] + ny * SUN[1] + nz * SUN[2], f32(0.0))
    shade = (AMBIENT + DIFFUSE * lambert) * f32(1.0 / (AMBIENT + DIFFUSE * SUN[2]))
    # haze with range, reaching the horizon's at max_range
    haze = t / (t + f32(HAZE_RANGE))
    edge = np.clip((t * f32(1.0 / params.max_range) - f32(0.75)) * f32(4.0), 0, 1)
    np.maximum(haze, edge, out=haze)
    gain = tex * shade * (f32(1.0) - haze)
    planes = []
    for ch, sky in enumerate(sky_planes):
        plane = sky.copy()
        col = np.take(_BASE[ch], look) * gain
        col += HAZE[ch] * haze
        np.clip(col, 0, 255, out=col)
        plane.reshape(-1)[ret] = col
        planes.append(plane)
    return cv2.merge(planes)


def _inputs(seed: int, k: int) -> dict:
    """The colour step's arguments on frame `k` along trail-north of world `seed`."""
    world, scen = build("trail-north", seed)
    got: dict = {}
    real = camera._colour

    def spy(*args):
        got["args"] = args
        return real(*args)

    cam = Camera(CameraParams(width=320, height=180))
    x, y, h = scen.start
    camera._colour = spy
    try:
        frame = cam.render(world, (x, y + 4.0 * k, h))
    finally:
        camera._colour = real
    got["frame"] = frame
    return got


@pytest.mark.parametrize("seed,k", [(0, 0), (1, 3), (2, 6)])
def test_the_rust_shading_matches_the_numpy_one(seed: int, k: int) -> None:
    got = _inputs(seed, k)
    params, sky, texture, *rest = got["args"]
    planes = [np.ascontiguousarray(sky[..., ch]) for ch in range(3)]
    want = reference_colour(params, planes, texture, *rest)
    have = got["frame"].rgb
    assert have.shape == want.shape and have.dtype == want.dtype
    diff = np.abs(have.astype(int) - want.astype(int))
    # the same arithmetic in f32: equal, but for a level on the odd pixel where a constant
    # rounds differently
    assert diff.max() <= 1 and (diff > 0).mean() < 1e-3


def test_shade_names_its_bad_arguments() -> None:
    sky = np.zeros((2, 3, 3), np.uint8)
    tex = np.full((4, 4), 128, np.uint8)
    one = np.zeros(1, np.float32)
    kw = dict(
        fine_scale=1.0 / _FINE,
        coarse_scale=1.0 / _COARSE,
        sun=tuple(float(v) for v in SUN),
        ambient=float(AMBIENT),
        diffuse=float(DIFFUSE),
        haze=tuple(float(v) for v in HAZE),
        haze_range=HAZE_RANGE,
        max_range=60.0,
        bare=_BARE,
        bark=_BARK,
        patchy=int(Terrain.PATCHY_GRASS),
    )
    args = [sky, tex, np.array([5], np.int64), np.array([2], np.uint8), np.zeros(1, bool)]
    args += [one] * 7 + [_BASE, _FINE_AMP, _COARSE_AMP]
    assert shade(*args, **kw).shape == (2, 3, 3)
    for k, bad, name in [
        (2, np.array([6], np.int64), "index"),
        (3, np.array([12], np.uint8), "class"),
        (5, np.zeros(2, np.float32), "returns"),
        (1, np.zeros((4, 3), np.uint8), "texture"),
        (0, np.zeros((2, 3), np.uint8), "sky"),
        (12, np.zeros((2, 12), np.float32), "base"),
        (13, np.zeros(11, np.float32), "fine_amp"),
        (6, np.zeros(1, np.float64), "x"),
    ]:
        wrong = list(args)
        wrong[k] = bad
        with pytest.raises((ValueError, TypeError), match=name):
            shade(*wrong, **kw)
