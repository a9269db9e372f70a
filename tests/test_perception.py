"""The segmentation module: the prompt grid, the paper's merging / area filter / numbering
(exact on synthetic masks), drawing, the classical segmenter on synthetic and real frames (the
upper bounds a perfect reasoner could reach), the command and the benchmark."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from skimage.segmentation import felzenszwalb
from typer.testing import CliRunner

from helpers import REAL, needs_real_frames
from offroad.cli import app
from offroad.config import NavConfig, PerceptionConfig
from offroad.eval import datasets
from offroad.eval import segmentation as ev
from offroad.perception import (
    ClassicalSegmenter,
    DrivableTracker,
    FlowPropagator,
    Propagator,
    Regions,
    annotate,
    collage,
    make_propagator,
    make_segmenter,
    merge_by_iou,
    postprocess,
    postprocess_partition,
    prompt_grid,
    scaled_area_threshold,
    segment_frame,
)
from offroad.perception.classical import refine_boundaries, split_and_merge
from offroad.perception.draw import palette
from offroad.perception.masks import anchor, iou

needs_data = needs_real_frames
CFG = PerceptionConfig()
NAV = NavConfig()


def box(h: int, w: int, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    m = np.zeros((h, w), bool)
    m[y0:y1, x0:x1] = True
    return m


# --- the prompt grid -------------------------------------------------------------------------


def test_prompt_grid_spans_the_bounds_row_by_row() -> None:
    p = prompt_grid(360, 640)
    assert p.shape == (64, 2)
    np.testing.assert_allclose(p[0], (0.05 * 640, 0.05 * 360))
    np.testing.assert_allclose(p[-1], (0.95 * 640, 0.95 * 360))
    assert (np.diff(p[:8, 0]) > 0).all() and (p[:8, 1] == p[0, 1]).all()  # the first row
    q = prompt_grid(100, 200, n=3, lo=(0.0, 0.5), hi=(1.0, 1.0))
    assert (
        q[:, 0].min() == 0 and q[:, 0].max() == 199 and q[:, 1].min() == 50 and q[:, 1].max() == 99
    )


@pytest.mark.parametrize(
    ("kwargs", "exc", "arg"),
    [
        ({"n": 0}, ValueError, "n"),
        ({"height": 0}, ValueError, "height"),
        ({"lo": (0.5, 0.5), "hi": (0.4, 0.9)}, ValueError, "lo"),
        ({"hi": (1.5, 1.0)}, ValueError, "hi"),
        ({"width": 2.5}, TypeError, "height"),
    ],
)
def test_bad_prompt_grids(kwargs, exc, arg) -> None:
    args = {"height": 10, "width": 10} | kwargs
    with pytest.raises(exc) as info:
        prompt_grid(**args)
    assert str(info.value).startswith(arg)


# --- merging, filtering, numbering (exact) ---------------------------------------------------


def test_masks_merge_while_iou_reaches_the_threshold() -> None:
    h, w = 40, 60
    a = box(h, w, 0, 0, 20, 20)  # 400 px
    b = box(h, w, 0, 0, 20, 25)  # IoU(a, b) = 400 / 500 = 0.8
    c = box(h, w, 0, 0, 20, 40)  # IoU(a | b, c) = 500 / 800 = 0.625
    d = box(h, w, 40, 0, 60, 10)  # apart
    out = merge_by_iou(np.array([a, b, c, d, a]), 0.5)
    assert len(out) == 2
    np.testing.assert_array_equal(out[0], a | b | c)
    np.testing.assert_array_equal(out[1], d)
    # at 0.7 only a and b merge (0.8), and the result meets c at 0.625 < 0.7
    out = merge_by_iou(np.array([a, b, c, d]), 0.7)
    assert len(out) == 3 and (out[0] == (a | b)).all()
    # empty masks vanish; identical ones merge even at IoU 1
    assert len(merge_by_iou(np.array([a, a, np.zeros_like(a)]), 1.0)) == 1
    # a mask covering exactly half of another has IoU 0.5: the default threshold merges it
    assert (a.sum(), c.sum()) == (400, 800) and (a <= c).all()
    out = merge_by_iou(np.array([a, c]), 0.5)
    assert len(out) == 1 and (out[0] == c).all()
    assert len(merge_by_iou(np.array([a, c]), 0.5001)) == 2


def naive_merge(masks: np.ndarray, tau: float) -> list[np.ndarray]:
    """The merge rule on images: OR the pair of highest IoU while it is >= tau (ties: the
    first pair in row order), first-seen order, identical and empty masks first."""
    alive: list[np.ndarray] = []
    for m in masks:
        if m.any() and not any((m == a).all() for a in alive):
            alive.append(m.copy())
    while len(alive) > 1:
        best, pair = -1.0, (0, 0)
        for i in range(len(alive)):
            for j in range(len(alive)):
                if i != j:
                    v = (alive[i] & alive[j]).sum() / (alive[i] | alive[j]).sum()
                    if v > best:
                        best, pair = v, (i, j)
        if best < tau:
            break
        i, j = min(pair), max(pair)
        alive[i] = alive[i] | alive[j]
        alive.pop(j)
    return alive


def test_merging_equals_the_rule_applied_to_images() -> None:
    """On random overlapping masks (noisy, like SAM2's with random weights), the incremental
    merge gives the masks the rule gives when applied to whole images."""
    rng = np.random.default_rng(5)
    for trial in range(30):
        k = int(rng.integers(2, 9))
        base = rng.random((k, 12, 16))
        masks = base < rng.uniform(0.2, 0.8, (k, 1, 1))
        if trial % 3 == 0:  # blobs that overlap a lot
            masks = np.array([box(12, 16, 0, 0, int(rng.integers(4, 16)), 12) for _ in range(k)])
        tau = float(rng.uniform(0.2, 0.9))
        got = merge_by_iou(masks, tau)
        want = naive_merge(masks, tau)
        assert len(got) == len(want), trial
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)


def test_merging_more_than_64_masks_equals_the_rule() -> None:
    """Over 64 masks a pixel's membership takes more than one 64-bit key (the other branch of
    the code): the same masks as the rule on images, merging or not."""
    rng = np.random.default_rng(11)
    for k, density, tau in ((70, 0.5, 0.9), (67, 0.5, 0.36), (130, 0.3, 0.5)):
        masks = rng.random((k, 10, 12)) < density
        masks[5] = masks[3]  # identical masks merge first
        masks[9] = False  # an empty one is left out
        got = merge_by_iou(masks, tau)
        want = naive_merge(masks, tau)
        assert len(got) == len(want) < k - 1, (k, tau)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)


def test_iou_of_two_masks() -> None:
    a = box(20, 40, 0, 0, 20, 20)  # 400 px
    c = box(20, 40, 0, 0, 40, 20)  # 800 px, holding a
    assert iou(a, c) == iou(c, a) == 0.5
    assert iou(a, a) == 1.0
    assert iou(a, ~a & c) == 0.0
    half = box(20, 40, 10, 0, 30, 20)  # 400 px, 200 of them in a
    assert iou(a, half) == pytest.approx(200 / 600)
    empty = np.zeros((20, 40), bool)
    assert iou(empty, empty) == 1.0 and iou(a, empty) == 0.0


def test_masks_of_no_rows_or_columns_are_refused() -> None:
    for shape in ((2, 0, 5), (2, 5, 0), (5, 5)):
        with pytest.raises(ValueError, match="^masks: expected shape"):
            merge_by_iou(np.zeros(shape, bool), 0.5)


def test_area_filter_scales_with_the_image() -> None:
    assert scaled_area_threshold(720, 1280) == 10_000
    assert scaled_area_threshold(360, 640) == 2_500
    assert scaled_area_threshold(100, 100) == pytest.approx(10_000 * 10_000 / 921_600)  # 108.5
    h, w = 72, 128  # a hundredth of the reference area: the threshold is 100 px
    big = box(h, w, 0, 0, 10, 10)  # 100 px: kept
    small = box(h, w, 50, 50, 59, 61)  # 99 px: dropped
    r = postprocess(np.array([small, big]), CFG.tau_iou, scaled_area_threshold(h, w), 1)
    assert len(r) == 1 and (r.masks[0] == big).all()
    assert scaled_area_threshold(h, w, CFG.tau_area) == scaled_area_threshold(h, w) == 100


def test_numbering_order_ids_and_anchors() -> None:
    h, w = 100, 100
    top_right = box(h, w, 60, 0, 100, 30)
    top_left = box(h, w, 0, 0, 40, 30)
    bottom = box(h, w, 0, 60, 100, 100)
    ring = box(h, w, 30, 32, 70, 58) & ~box(h, w, 40, 38, 60, 52)  # its centre is a hole
    r = postprocess(np.array([bottom, top_right, ring, top_left]), 0.5, tau_area=0, first_id=7)
    assert r.ids.tolist() == [7, 8, 9, 10]
    np.testing.assert_array_equal(r.masks[0], top_left)
    np.testing.assert_array_equal(r.masks[1], top_right)
    np.testing.assert_array_equal(r.masks[3], bottom)
    assert tuple(r.anchors[0]) == (20, 14) and tuple(r.anchors[3]) == (50, 80)
    x, y = r.anchors[2]
    assert ring[y, x]  # moved onto the mask
    ys, xs = np.nonzero(ring)
    d = np.hypot(xs - xs.mean(), ys - ys.mean())
    assert np.hypot(x - xs.mean(), y - ys.mean()) == pytest.approx(d.min())
    np.testing.assert_array_equal(r.union([7, 10]), top_left | bottom)
    with pytest.raises(ValueError, match="ids"):
        r.union([99])


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 10_000),
    st.integers(1, 12),
    st.integers(8, 40),
    st.integers(8, 40),
    st.sampled_from([1, 1_000_003]),
)
def test_the_partition_path_equals_the_general_one(seed, segments, h, w, spread) -> None:
    """Also with labels numbered sparsely (`spread`: a user's label image), which takes the
    weighted counts instead of the (label, column) tables."""
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, segments, (h // 4 + 1, w // 4 + 1)) * spread
    labels = cv2.resize(labels.astype(np.int32), (w, h), interpolation=cv2.INTER_NEAREST)
    under = labels[rng.integers(0, h, 20), rng.integers(0, w, 20)]
    tau = float(rng.integers(0, h * w // 4))
    fast = postprocess_partition(labels, under, tau, 3)
    slow = postprocess(labels[None] == under[:, None, None], 0.5, tau, 3)
    for a, b in ((fast.masks, slow.masks), (fast.ids, slow.ids), (fast.anchors, slow.anchors)):
        np.testing.assert_array_equal(a, b)


def test_bad_masks() -> None:
    with pytest.raises(TypeError, match="^masks"):
        postprocess(np.zeros((2, 5, 5), np.uint8), 0.5, 0, 1)
    with pytest.raises(ValueError, match="^masks"):
        postprocess(np.zeros((5, 5), bool), 0.5, 0, 1)
    with pytest.raises(ValueError, match="^tau_iou"):
        merge_by_iou(np.zeros((1, 5, 5), bool), 0.0)
    with pytest.raises(ValueError, match="^mask"):
        anchor(np.zeros((4, 4), bool))


# --- drawing ---------------------------------------------------------------------------------


def test_overlay_numbers_and_collage() -> None:
    h, w = 120, 200
    image = np.full((h, w, 3), 90, np.uint8)
    r = postprocess(np.array([box(h, w, 0, 0, 100, 120), box(h, w, 100, 0, 200, 120)]), 0.5, 0, 1)
    out = annotate(image, r)
    assert out.shape == image.shape and out.dtype == np.uint8
    assert not np.array_equal(out[10, 10], out[10, 190])  # two colours
    for x, y in r.anchors:  # a white digit on a dark outline at each anchor
        patch = out[max(0, y - 12) : y + 12, max(0, x - 12) : x + 12]
        assert (patch == 255).all(axis=2).any() and (patch.astype(int).sum(axis=2) < 150).any()
    # The tint is (1 - alpha) image + alpha colour to within one level, outside the drawing.
    tint = palette(2)[0].astype(int)
    want = 90 * (1 - 0.45) + 0.45 * tint
    assert np.abs(out[60, 20].astype(int) - want).max() <= 1.5
    many = postprocess(np.eye(300, dtype=bool)[:, None, :].repeat(2, 1), 0.5, 0, 1)
    assert annotate(np.full((2, 300, 3), 90, np.uint8), many).shape == (2, 300, 3)  # > 255
    both = collage(image, out)
    assert both.shape == (h, 2 * w + 8, 3)
    np.testing.assert_array_equal(both[:, :w], image)
    np.testing.assert_array_equal(both[:, w + 8 :], out)
    with pytest.raises(ValueError, match="^regions"):
        annotate(np.zeros((10, 10, 3), np.uint8), r)
    with pytest.raises(ValueError, match="^annotated"):
        collage(image, out[:10])


# --- segmenters ------------------------------------------------------------------------------


def synthetic_scene(
    h: int = 180, w: int = 320, seed: int = 0
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Sky on top, grass below, a brown trail up the middle, with noise; and the masks of the
    sky, the trail and the grass left of it."""
    rng = np.random.default_rng(seed)
    ys, xs = np.mgrid[0:h, 0:w]
    sky = ys < h // 3
    trail = ~sky & (np.abs(xs - w / 2) < (ys - h / 3) * 0.6 + 6)
    grass = ~sky & ~trail
    img = np.zeros((h, w, 3), np.float64)
    img[sky] = (135, 180, 235)
    img[grass] = (60, 130, 50)
    img[trail] = (160, 120, 80)
    img += rng.normal(0, 8, img.shape)
    left = grass & (xs < w / 2)  # the trail cuts the grass in two
    return np.clip(img, 0, 255).astype(np.uint8), {"sky": sky, "trail": trail, "grass": left}


def test_classical_segments_follow_the_scene() -> None:
    image, truth = synthetic_scene()
    seg = make_segmenter("classical")
    h, w = image.shape[:2]
    points = np.array([[w / 2, h - 5], [w / 2, 10], [10, h - 10]])
    masks = seg.segment(image, points)
    assert masks.shape == (3, h, w) and masks.dtype == np.bool_
    for m, name in zip(masks, ("trail", "sky", "grass"), strict=True):
        assert iou(m, truth[name]) > 0.85, name
    r = segment_frame(seg, image).regions
    assert 3 <= len(r) <= 25
    assert max(iou(m, truth["trail"]) for m in r.masks) > 0.85


@pytest.mark.parametrize(
    ("spec", "exc"),
    [
        ("sam2", ValueError),
        ("sam2:", ValueError),
        ("flood", ValueError),
        ("classical:x", ValueError),
        ("sam2:random:huge", ValueError),
        ("sam2:random:configs/x.yml", ValueError),
        (3, TypeError),
    ],
)
def test_bad_segmenter_specs(spec, exc) -> None:
    with pytest.raises(exc, match="^spec"):
        make_segmenter(spec)


def test_random_sam2_specs_name_a_model_size_or_a_config() -> None:
    from offroad.perception.segmenters import parse_spec

    assert parse_spec("sam2:random") == ("sam2", "random", None)
    assert parse_spec("sam2:random:small") == ("sam2", "random", "small")
    yaml = "configs/sam2.1/sam2.1_hiera_l.yaml"
    assert parse_spec(f"sam2:random:{yaml}") == ("sam2", "random", yaml)
    # A checkpoint file that happens to be called "random" is given as a path.
    assert parse_spec("sam2:./random:tiny") == ("sam2", "./random", "tiny")


def test_bad_images_and_points() -> None:
    seg = ClassicalSegmenter()
    image, _ = synthetic_scene(40, 60)
    good = np.array([[5.0, 5.0]])
    for bad, exc in [
        (image.astype(np.float32), TypeError),
        (image[..., :2], ValueError),
        (np.zeros((0, 10, 3), np.uint8), ValueError),
        ([[1, 2, 3]], TypeError),
    ]:
        with pytest.raises(exc, match="^image"):
            seg.segment(bad, good)
    for bad, exc in [
        (np.zeros((0, 2)), ValueError),
        (np.array([[100.0, 5.0]]), ValueError),
        (np.array([[np.nan, 5.0]]), ValueError),
        (np.array([1.0, 2.0]), ValueError),
        ([[1.0, 2.0]], TypeError),
    ]:
        with pytest.raises(exc, match="^points"):
            seg.segment(image, bad)
    with pytest.raises(ValueError, match="^work_width"):
        ClassicalSegmenter(work_width=4)
    for kw, arg in [
        ({"fine_scale": -1.0}, "fine_scale"),
        ({"split": float("nan")}, "split"),
        ({"fine_min_size": 0}, "fine_min_size"),
        ({"min_area": 1.5}, "min_area"),
        ({"max_segments": 0}, "max_segments"),
        ({"refine_width": 0}, "refine_width"),
    ]:
        with pytest.raises(ValueError, match=f"^{arg}"):
            ClassicalSegmenter(**kw)


def test_without_splitting_and_refining_it_is_the_plain_graph_segmentation() -> None:
    image, _ = synthetic_scene()
    h, w = image.shape[:2]
    small = cv2.resize(image, (160, 90), interpolation=cv2.INTER_AREA)
    lab = cv2.cvtColor(small, cv2.COLOR_RGB2LAB).astype(np.float64)
    lab[..., 0] *= 0.7
    plain = felzenszwalb(lab, scale=8000.0, sigma=1.2, min_size=300, channel_axis=2)
    expected = cv2.resize(plain.astype(np.int32), (w, h), interpolation=cv2.INTER_NEAREST)
    got = ClassicalSegmenter(fine_scale=None, refine_width=None).labels(image)
    np.testing.assert_array_equal(got, expected)


def test_split_and_merge_keeps_clear_splits_and_merges_the_rest() -> None:
    # One coarse segment; four fine pieces: left (dark), right (bright), a sliver of the
    # right's colour (too small to stay), and a strip like the left one (merges back).
    h, w = 20, 40
    coarse = np.zeros((h, w), np.int64)
    fine = np.zeros((h, w), np.int64)
    fine[:, 20:] = 1
    fine[:2, 20:22] = 2
    fine[:, 10:14] = 3
    rng = np.random.default_rng(1)
    feat = rng.normal(0, 2, (h, w, 3))
    feat[:, 20:] += 60.0
    out = split_and_merge(coarse, fine, feat, min_area=10, split=4.0, max_segments=24)
    assert out.max() == 1  # two segments: left and right
    assert len(np.unique(out[:, :20])) == 1 and len(np.unique(out[:, 20:])) == 1
    assert out[0, 0] != out[0, 39]
    # A cap of one segment merges even clear splits; another coarse segment is never touched.
    assert split_and_merge(coarse, fine, feat, 10, 4.0, max_segments=1).max() == 0
    two = coarse.copy()
    two[:, 30:] = 1
    out = split_and_merge(two, fine, feat, 10, 4.0, max_segments=1)
    for c in (0, 1):  # every segment lies in one coarse segment
        assert len(np.unique(out[two == c])) == 1
    # With seeds, the right half (no seed on it) joins the left one despite the colour.
    out = split_and_merge(coarse, fine, feat, 10, 4.0, 24, seeds=(np.array([5]), np.array([5])))
    assert out.max() == 0


def test_boundaries_are_refined_at_the_larger_size() -> None:
    # Two noisy colours split by a slanted line; the small copy's staircase is smoothed out.
    h, w = 90, 160
    ys, xs = np.mgrid[0 : 2 * h, 0 : 2 * w]
    truth = xs > 0.7 * ys + 60
    noise = np.random.default_rng(0).normal(0, 8, (2 * h, 2 * w, 3))
    big = np.where(truth[..., None], 170.0, 60.0) + noise
    lab = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
    seg = (lab[..., 0] > 115).astype(np.int32)
    plain = cv2.resize(seg, (2 * w, 2 * h), interpolation=cv2.INTER_NEAREST).astype(bool)
    refined = refine_boundaries(seg, lab, big).astype(bool)
    assert refined.shape == truth.shape
    assert (refined != truth).sum() < 0.2 * (plain != truth).sum()


# --- real frames: what a perfect reasoner could get ------------------------------------------


@needs_data
def test_upper_bounds_on_real_frames() -> None:
    """Measured: ORFD single 0.80, best 3 0.89, any 0.89, 11.0 masks a frame (at most 14);
    RUGD 0.42, 0.71, 0.93, 15.2 masks (at most 23); RELLIS-3D 0.32, 0.56, 0.66, 18 masks. The
    thresholds sit a little under."""
    seg = make_segmenter("classical")
    orfd = ev.evaluate(seg, datasets.open_dataset("orfd", REAL / "orfd").frames())
    rugd = ev.evaluate(seg, datasets.open_dataset("rugd", REAL / "rugd").frames())
    rellis = ev.evaluate(seg, datasets.open_dataset("rellis3d", REAL / "rellis3d").frames())
    assert len(orfd) == 3 and len(rugd) == 16 and len(rellis) == 1
    o, r, e = ev.mean(orfd), ev.mean(rugd), ev.mean(rellis)
    assert o.best3 >= 0.87 and o.any_union >= 0.87 and o.single >= 0.77
    assert r.best3 >= 0.68 and r.any_union >= 0.91 and r.single >= 0.39
    assert e.best3 >= 0.52 and e.any_union >= 0.62
    assert max(b.masks for b in orfd + rugd + rellis) <= 25


def test_bounds_are_exact_for_disjoint_masks() -> None:
    h, w = 10, 10
    gt = box(h, w, 0, 0, 6, 10)
    masks = np.array([box(h, w, 0, 0, 3, 10), box(h, w, 3, 0, 7, 10), box(h, w, 7, 0, 10, 10)])
    b = ev.bounds(Regions(masks, np.arange(3), np.zeros((3, 2), np.int64)), gt)
    assert b.single == pytest.approx(30 / 60) and b.masks == 3
    assert b.best3 == pytest.approx(60 / 70) and b.any_union == pytest.approx(60 / 70)


@needs_data
def test_dataset_loaders() -> None:
    for name in ("orfd", "rugd", "rellis3d"):
        frames = list(datasets.open_dataset(name, REAL / name).frames())
        assert frames, name
        for f in frames:
            assert f.image.dtype == np.uint8 and f.image.shape[:2] == f.drivable.shape
            assert 0.02 < f.drivable.mean() < 0.98, (name, f.name)
    assert len(datasets.orfd_sequence(REAL / "orfd_sequence")) == 6
    with pytest.raises(ValueError, match="^drivable"):
        next(datasets.open_dataset("rugd", REAL / "rugd", ["lava"]).frames())


# --- the command and the benchmark -----------------------------------------------------------


def test_cli_segment_writes_the_outputs(tmp_path: Path) -> None:
    image, _ = synthetic_scene()
    photo = tmp_path / "photo.jpg"
    cv2.imwrite(str(photo), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["segment", str(photo), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "masks" in result.output and "postprocess" in result.output
    saved = np.load(out / "masks.npz")
    assert saved["masks"].dtype == np.bool_ and saved["masks"].shape[1:] == image.shape[:2]
    assert saved["ids"].tolist() == list(range(1, len(saved["ids"]) + 1))
    collage_png = cv2.imread(str(out / "collage.png"))
    assert collage_png.shape == (image.shape[0], 2 * image.shape[1] + 8, 3)
    assert cv2.imread(str(out / "annotated.png")).shape == image.shape
    bad = CliRunner().invoke(app, ["segment", str(tmp_path / "missing.png"), "--out", str(out)])
    assert bad.exit_code == 2 and "cannot read" in bad.output
    bad = CliRunner().invoke(app, ["segment", str(photo), "--segmenter", "sam2"])
    assert bad.exit_code == 2 and "spec" in bad.output


def test_cli_bench_segment() -> None:
    result = CliRunner().invoke(app, ["bench", "segment", "--repeats", "1"])
    assert result.exit_code == 0, result.output
    assert "640 x 360" in result.output and "1280 x 720" in result.output
    assert result.output.count("met: ") + result.output.count("MISSED: ") == 2


def test_bench_segment_sam2_takes_a_segmenter_spec_as_well() -> None:
    from offroad.bench.sam2_segment import parse_weights

    assert parse_weights("random", None) == ("random", None, None)
    assert parse_weights("random", "small") == ("random", "small", None)
    assert parse_weights("sam2:random", None) == ("random", None, None)
    assert parse_weights("sam2:random:small", None) == ("random", "small", None)
    assert parse_weights("sam2:random:small", "small") == ("random", "small", None)
    assert parse_weights("sam2:w.pt:configs/c.yaml", None) == ("w.pt", None, "configs/c.yaml")
    with pytest.raises(ValueError, match="model: 'sam2:random:small' names the size small"):
        parse_weights("sam2:random:small", "large")
    with pytest.raises(ValueError, match="model: .* names a config"):
        parse_weights("sam2:w.pt:configs/c.yaml", "tiny")
    with pytest.raises(ValueError, match="^spec"):
        parse_weights("sam2:random:huge", None)


def test_cli_bench_segment_sam2_options_and_the_missing_extra(monkeypatch) -> None:
    import sys

    run = CliRunner().invoke
    bad = run(app, ["bench", "segment", "--model", "tiny", "--frames", "2"])
    assert bad.exit_code == 2 and "--model, --frames: only with --sam2" in bad.output
    bad = run(app, ["bench", "segment", "--sam2", "random", "--repeats", "2"])
    assert bad.exit_code == 2 and "--repeats" in bad.output
    bad = run(app, ["bench", "segment", "--sam2", "random", "--size", "512by288"])
    assert bad.exit_code == 2 and "size: expected WxH" in bad.output
    monkeypatch.setitem(sys.modules, "sam2", None)  # as without the extra, torch or not
    bad = run(app, ["bench", "segment", "--sam2", "random"])
    assert bad.exit_code == 2 and "pip install 'offroad[sam2]'" in bad.output


def test_sam2_bench_frames_size_and_generator_settings(tmp_path) -> None:
    from offroad.bench import sam2_segment as bench

    assert bench.parse_size("512x288") == (512, 288) and bench.parse_size(" 64 X 48 ") == (64, 48)
    for bad in ("512", "512x", "0x10", "16x16", "-5x10", "axb"):
        with pytest.raises(ValueError, match="size"):
            bench.parse_size(bad)
    # ORFD's frames in order, taken in turn again when more are asked for, at the asked size.
    folder = tmp_path / "orfd" / "image_data"
    folder.mkdir(parents=True)
    for k, name in enumerate(("b", "a")):
        cv2.imwrite(str(folder / f"{name}.png"), np.full((72, 128, 3), 40 * (k + 1), np.uint8))
    frames, source = bench.load_frames(3, (64, 36), tmp_path)
    assert [f.shape for f in frames] == [(36, 64, 3)] * 3
    assert [int(f[0, 0, 0]) for f in frames] == [80, 40, 80]  # a.png, b.png, a.png
    assert source.startswith("3 ORFD frames (a, b")
    frames, source = bench.load_frames(1, (64, 36), tmp_path)
    assert len(frames) == 1 and source == "1 ORFD frame (a)"
    frames, source = bench.load_frames(2, (64, 36), tmp_path / "nowhere")
    assert len(frames) == 2 and frames[0].shape == (36, 64, 3) and "synthetic" in source
    with pytest.raises(ValueError, match="frames"):
        bench.load_frames(0, (64, 36), tmp_path)
    # The generator: 64 points in one batch, the paper's IoU, the area scaled like tau_area.
    s = bench.amg_settings(288, 512)
    assert (s["points_per_side"], s["points_per_batch"], s["pred_iou_thresh"]) == (8, 64, 0.5)
    assert s["min_mask_region_area"] == round(scaled_area_threshold(288, 512)) == 1600
    assert bench.amg_settings(720, 1280)["min_mask_region_area"] == 10_000


def test_perception_config_defaults() -> None:
    c = PerceptionConfig()
    assert (c.prompts_per_side, c.tau_iou, c.tau_area, c.tracker_reset) == (8, 0.5, 10_000, 20)


# --- tracking --------------------------------------------------------------------------------


def largest_bottom_region(seg):
    """A stand-in reasoner for the tests: the largest numbered region touching the bottom
    edge (the ground ahead), as its mask."""

    def ask(image: np.ndarray) -> np.ndarray:
        r = segment_frame(seg, image).regions
        bottom = [
            (int(m.sum()), int(i)) for i, m in zip(r.ids, r.masks, strict=True) if m[-1].any()
        ]
        return r.union([max(bottom)[1]])

    return ask


def region_under(seg, fx: float, fy: float):
    """A stand-in reasoner: the numbered (fine) region under the point (fx * W, fy * H); the
    coarse masks over it would widen it to a whole area."""

    def ask(image: np.ndarray) -> np.ndarray:
        r = segment_frame(seg, image).regions.fine
        h, w = image.shape[:2]
        x, y = int(fx * (w - 1)), int(fy * (h - 1))
        return r.union([int(i) for i, m in zip(r.ids, r.masks, strict=True) if m[y, x]])

    return ask


def new_tracker(propagator: Propagator, **changes: float) -> DrivableTracker:
    """A tracker with the closed loop's settings (`NavConfig`, `PerceptionConfig`), but for
    `changes`."""
    settings = {
        "reset_every": CFG.tracker_reset,
        "min_area": NAV.track_min_area,
        "min_fraction": NAV.track_min_fraction,
        "min_agreement": NAV.track_agreement,
        "max_age": NAV.track_max_age or None,
    }
    return DrivableTracker(propagator, **(settings | changes))  # type: ignore[arg-type]


def flow(segmenter: object = None, method: str = "dis") -> FlowPropagator:
    """The classical propagator at the closed loop's working width."""
    return FlowPropagator(segmenter, work_width=NAV.track_flow_width, method=method)


@pytest.mark.parametrize("method", ["dis", "farneback"])
def test_the_tracker_follows_a_moving_scene_and_asks_once(method: str) -> None:
    seg = make_segmenter("classical")
    base, truth = synthetic_scene(200, 360)
    tracker = new_tracker(flow(seg, method))
    ask = region_under(seg, 0.5, 0.95)  # the trail
    for shift in range(0, 30, 6):  # the view pans 6 px a frame
        frame = np.roll(base, shift, axis=1)
        step = tracker.update(frame, ask)
        trail = np.roll(truth["trail"], shift, axis=1)
        # as good as asking afresh, within the segmentation's own wobble
        assert iou(step.mask, trail) > max(0.7, 0.85 * iou(ask(frame), trail)), shift
    assert tracker.frames == 5 and tracker.reasoner_calls == 1


def test_the_tracker_asks_again_when_the_track_is_lost() -> None:
    seg = make_segmenter("classical")
    scene, _ = synthetic_scene(120, 200)
    calls = []

    def ask(image):
        calls.append(1)
        return largest_bottom_region(seg)(image)

    tracker = new_tracker(flow(seg))
    tracker.update(scene, ask)
    sky = np.full_like(scene, 200)  # the ground is gone from view
    step = tracker.update(sky, ask)
    assert step.asked and step.why.startswith("lost") and len(calls) == 2


def test_given_segments_are_snapped_to_instead_of_the_segmenters() -> None:
    seg = make_segmenter("classical")
    scene, _ = synthetic_scene(120, 200)
    p = flow(seg)
    p.start(scene, np.zeros((120, 200), bool) | (np.arange(200) < 100)[None, :])
    halves = np.zeros((120, 200), np.int32)
    halves[:, 100:] = 1  # two segments: the left half and the right half
    mask = p.step(scene, halves)
    assert mask[:, :100].all() and not mask[:, 100:].any()
    assert p.agreement == pytest.approx(1.0, abs=0.02)


def test_the_memory_is_cleared_every_reset_frames_without_asking() -> None:
    seg = make_segmenter("classical")
    scene, _ = synthetic_scene(120, 200)
    tracker = new_tracker(flow(seg), reset_every=2)
    steps = [tracker.update(scene, largest_bottom_region(seg)) for _ in range(7)]
    assert [s.reset for s in steps] == [False, False, True, False, True, False, True]
    assert tracker.reasoner_calls == 1 and tracker.resets == 3


def test_a_track_that_holds_is_asked_again_after_max_age_frames() -> None:
    """A carried mask that agrees with every frame's segments can still have drifted: after
    `max_age` frames since the last answer the reasoner is asked again, memory clears or not."""
    seg = make_segmenter("classical")
    scene, _ = synthetic_scene(120, 200)
    tracker = new_tracker(flow(seg), reset_every=2, max_age=5)
    steps = [tracker.update(scene, largest_bottom_region(seg)) for _ in range(11)]
    assert [i for i, s in enumerate(steps) if s.asked] == [0, 5, 10]
    assert steps[5].why == "lost: 5 frames since the reasoner was asked"
    assert [i for i, s in enumerate(steps) if s.reset] == [2, 4, 7, 9]
    unbounded = new_tracker(flow(seg), max_age=None)
    asked = [unbounded.update(scene, largest_bottom_region(seg)).asked for _ in range(12)]
    assert asked == [True] + [False] * 11 and unbounded.reasoner_calls == 1


def test_bad_tracking_input() -> None:
    scene, _ = synthetic_scene(60, 80)
    p = flow()
    with pytest.raises(RuntimeError, match="^step"):
        p.step(scene)
    with pytest.raises(ValueError, match="^mask"):
        p.start(scene, np.zeros((5, 5), bool))
    with pytest.raises(TypeError, match="^mask"):
        p.start(scene, np.zeros((60, 80), np.uint8))
    p.start(scene, np.ones((60, 80), bool))
    with pytest.raises(ValueError, match="^image"):
        p.step(scene[:30])
    with pytest.raises(ValueError, match="^work_width"):
        FlowPropagator(work_width=8)
    with pytest.raises(ValueError, match="^method"):
        FlowPropagator(work_width=64, method="lucas-kanade")
    with pytest.raises(ValueError, match="^segments"):
        p.step(scene, np.zeros((60, 80), np.float32))
    with pytest.raises(ValueError, match="^segments"):
        p.step(scene, np.zeros((30, 80), np.int32))
    with pytest.raises(ValueError, match="^reset_every"):
        new_tracker(p, reset_every=0)
    for age in (0, True, 2.5):
        with pytest.raises(ValueError, match="^max_age"):
            new_tracker(p, max_age=age)
    with pytest.raises(ValueError, match="^min_agreement"):
        new_tracker(p, min_agreement=2.0)
    with pytest.raises(ValueError, match="^min_area"):
        new_tracker(p, min_area=-0.1)
    tracker = new_tracker(flow())
    with pytest.raises(ValueError, match="ask"):
        tracker.update(scene, lambda image: np.zeros((3, 3), bool))


@needs_data
def test_the_orfd_sequence_is_tracked_with_at_most_two_reasoner_calls() -> None:
    """The stand-in reasoner names the segment under a pixel of the road (35 % across, 90 %
    down), and the track counts as lost below an agreement of 0.6 (the value docs/perception.md
    describes; the closed loop's `NavConfig.track_agreement`, 0.9, asks 3 times here).
    Measured: 1 call over the 6 frames; the tracked road equals a fresh answer on every frame
    (IoU 1.0)."""
    seg = make_segmenter("classical")
    ask = region_under(seg, 0.35, 0.9)
    tracker = new_tracker(flow(seg), min_agreement=0.6)
    frames = datasets.orfd_sequence(REAL / "orfd_sequence")
    for frame in frames:
        step = tracker.update(frame, ask)
        assert iou(step.mask, ask(frame)) > 0.9
    assert tracker.frames == 6 and tracker.reasoner_calls <= 2


def test_propagators_by_spec() -> None:
    p = make_propagator("classical", flow_width=240)
    assert isinstance(p, FlowPropagator) and isinstance(p.segmenter, ClassicalSegmenter)
    assert p.work_width == 240
    seg = ClassicalSegmenter(scale=100.0)
    assert make_propagator("classical", seg, flow_width=320).segmenter is seg
    for spec, exc in (("sam2:", ValueError), ("flow", ValueError), (None, TypeError)):
        with pytest.raises(exc, match="^spec"):
            make_propagator(spec, flow_width=320)  # type: ignore[arg-type]
