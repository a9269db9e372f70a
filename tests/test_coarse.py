"""The coarse level of the numbered masks (`offroad.perception.coarse`): what it merges on
frames made here, the cap on masks a frame, the fine level unchanged, overlapping masks in the
bounds, in `Regions.union` and in the reasoners, hostile input, and the targets on the real
frames of `../shared/data` (skipped, saying why, where they are absent)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from helpers import REAL, names, needs_real_frames
from offroad.config import PerceptionConfig
from offroad.eval import segmentation as ev
from offroad.perception import make_segmenter, segment_frame
from offroad.perception.coarse import add_coarse, coarse_groups
from offroad.perception.draw import annotate
from offroad.perception.masks import Regions, postprocess_partition, scaled_area_threshold
from offroad.perception.prompts import prompt_grid
from offroad.vlm.model_free import BestUnionReasoner, HeuristicReasoner, OracleReasoner
from offroad.vlm.types import Query

FINE = PerceptionConfig(coarse=False)


def three_grounds(h: int = 180, w: int = 320) -> tuple[np.ndarray, np.ndarray]:
    """An image and its three masks: two grounds of similar brown textures side by side (the
    left a little darker, with finer grain) and a very different blue region above both."""
    rng = np.random.default_rng(1)
    img = np.zeros((h, w, 3), np.float64)
    masks = np.zeros((3, h, w), bool)
    masks[0, h // 3 :, : w // 2] = True
    masks[1, h // 3 :, w // 2 :] = True
    masks[2, : h // 3] = True
    img[masks[0]] = (120, 95, 70)
    img[masks[1]] = (130, 102, 76)
    img[masks[2]] = (70, 120, 230)
    img += rng.normal(0, 8, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8), masks


def scene(seed: int = 0, h: int = 180, w: int = 320) -> np.ndarray:
    """Sky, a tree line, grass and a trail, with noise: a frame the classical segmenter cuts into
    several masks."""
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w, 3), np.float64)
    img[: h // 3] = (150, 180, 230)
    img[h // 3 : h // 2] = (40, 90, 40)
    img[h // 2 :] = (70, 130, 60)
    ys, xs = np.mgrid[h // 2 : h, 0:w]
    trail = np.abs(xs - w / 2) < (ys - h / 2) * 0.9 + 10
    img[h // 2 :][trail] = (150, 120, 90)
    img[h // 2 :, : w // 4] += (25, 10, 0)  # a second grass, a little different
    return np.clip(img + rng.normal(0, 10, img.shape), 0, 255).astype(np.uint8)


def test_similar_grounds_merge_and_the_different_region_does_not() -> None:
    img, masks = three_grounds()
    groups = coarse_groups(img, masks, 10)
    # The merge's only node short of everything is the two grounds; the blue region comes in
    # only as a nearest-colour pair, after it.
    assert groups[0] == (0, 1)
    assert all(len(g) == 2 for g in groups)
    assert coarse_groups(img, masks, 1) == [(0, 1)]
    assert coarse_groups(img, masks, 0) == []


def test_coarse_masks_are_unions_of_their_parts_numbered_after_the_fine_ones() -> None:
    seg = make_segmenter("classical")
    img = scene()
    fine = segment_frame(seg, img, FINE).regions
    both = segment_frame(seg, img).regions
    assert len(fine) >= 3 and len(both) > len(fine)
    assert both.parts is not None and fine.parts is None
    assert list(both.ids) == list(range(1, len(both) + 1))
    for m, p, c in zip(both.masks, both.parts, both.coarse, strict=True):
        assert c == (len(p) > 1)
        assert np.array_equal(m, both.union(list(p)))
    # Every number sits on its own mask, and no two on the same pixel.
    for (x, y), m in zip(both.anchors, both.masks, strict=True):
        assert m[y, x]
    assert len({(int(x), int(y)) for x, y in both.anchors}) == len(both)
    # The union of a coarse mask and its parts is the coarse mask.
    k = int(np.flatnonzero(both.coarse)[0])
    ids = [int(both.ids[k]), *both.parts[k]]
    assert np.array_equal(both.union(ids), both.masks[k])
    annotate(img, both)  # draws overlapping masks


def test_the_fine_level_is_unchanged_when_coarse_is_on_or_off() -> None:
    seg = make_segmenter("classical")
    for seed in range(3):
        img = scene(seed)
        off = segment_frame(seg, img, FINE)
        on = segment_frame(seg, img)
        assert off.regions.parts is None
        assert np.array_equal(on.regions.fine.masks, off.regions.masks)
        assert np.array_equal(on.regions.fine.ids, off.regions.ids)
        assert np.array_equal(on.regions.fine.anchors, off.regions.anchors)
        assert off.labels is not None and np.array_equal(on.labels, off.labels)
        assert "coarse" not in off.seconds and "coarse" in on.seconds


def test_at_most_max_masks_a_frame_and_at_most_coarse_max_coarse_ones() -> None:
    seg = make_segmenter("classical")
    rng = np.random.default_rng(3)
    # A patchwork of 48 flat colours: many fine masks.
    tiles = rng.integers(0, 256, (6, 8, 3)).astype(np.uint8)
    img = np.kron(tiles, np.ones((30, 40, 1), np.uint8))
    for cfg in (PerceptionConfig(), PerceptionConfig(max_masks=12), PerceptionConfig(coarse_max=2)):
        r = segment_frame(seg, img, cfg).regions
        k = len(r.fine)
        assert len(r) <= max(cfg.max_masks, k)
        assert int(r.coarse.sum()) <= min(cfg.coarse_max, max(0, cfg.max_masks - k))
    # A cap under the fine masks' count leaves the fine ones all there and adds none.
    fine = segment_frame(seg, img, FINE).regions
    r = segment_frame(seg, img, PerceptionConfig(max_masks=len(fine) - 1)).regions
    assert len(r) == len(fine) and not r.coarse.any()


def test_the_label_image_and_the_segmenters_copy_give_the_same_coarse_level() -> None:
    seg = make_segmenter("classical")
    img = scene(2)
    h, w = img.shape[:2]
    points = prompt_grid(h, w, FINE.prompts_per_side, FINE.prompt_lo, FINE.prompt_hi)
    labels, under, small = seg.partition_small(img, points)
    assert small.shape == (90, 160, 3) and small.dtype == np.uint8
    fine = postprocess_partition(labels, under, scaled_area_threshold(h, w, FINE.tau_area), 1)
    slow = add_coarse(fine, img)
    fast = add_coarse(fine, img, labels=labels, small=small)
    assert slow.parts == fast.parts and slow.parts is not None
    assert np.array_equal(slow.masks, fast.masks)
    assert np.array_equal(slow.anchors, fast.anchors)
    # A copy of another size is not used; a label image of another size is an error.
    odd = add_coarse(fine, img, labels=labels, small=small[:, :-1])
    assert odd.parts == slow.parts
    with pytest.raises(ValueError) as e:
        add_coarse(fine, img, labels=labels[:-1])
    assert names(e.value, "labels")


@pytest.mark.parametrize("shape", [(16, 16), (3, 5), (1, 1)])
def test_hostile_frames(shape: tuple[int, int]) -> None:
    seg = make_segmenter("classical")
    h, w = shape
    rng = np.random.default_rng(0)
    for img in (
        np.full((h, w, 3), 128, np.uint8),  # one region only
        rng.integers(120, 136, (h, w, 3)).astype(np.uint8),  # all alike
    ):
        r = segment_frame(seg, img).regions
        assert len(r) <= 25 and not r.coarse.any() or len(r.fine) >= 3


def test_hostile_inputs_to_the_coarse_level() -> None:
    img, masks = three_grounds()
    # All masks alike: still unions of 2 or more, never all of them.
    same = np.full_like(img, 128)
    for g in coarse_groups(same, masks, 10):
        assert 2 <= len(g) < 3
    # A cloud adds flatness: the ground flat, the blue region upright.
    h, w = img.shape[:2]
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    cloud = np.dstack([xs * 0.01, ys * 0.01, np.zeros_like(xs)])
    cloud[: h // 3, :, 1] = 0.0
    cloud[: h // 3, :, 2] = -ys[: h // 3] * 0.01
    cloud[0, 0] = np.nan
    assert coarse_groups(img, masks, 10, points=cloud)[0] == (0, 1)
    with pytest.raises(ValueError) as e:
        coarse_groups(img, masks, -1)
    assert names(e.value, "cap")
    with pytest.raises(ValueError) as e:
        coarse_groups(img, masks, 3, points=cloud[:10])
    assert names(e.value, "points")
    with pytest.raises(ValueError) as e:
        coarse_groups(img, masks, 3, width=1)
    assert names(e.value, "width")
    with pytest.raises(ValueError) as e:
        add_coarse(
            Regions(masks, np.arange(1, 4), np.zeros((3, 2), np.int64)),
            img,
            PerceptionConfig(max_masks=-1),
        )
    assert names(e.value, "config.max_masks")


def two_level_regions() -> tuple[Regions, np.ndarray]:
    """Three fine strips and a coarse mask over the first two; the truth is those two."""
    masks = np.zeros((4, 10, 30), bool)
    masks[0, :, :10] = masks[1, :, 10:20] = masks[2, :, 20:] = True
    masks[3] = masks[0] | masks[1]
    truth = masks[3].copy()
    parts = ((1,), (2,), (3,), (1, 2))
    return Regions(masks, np.arange(1, 5), np.zeros((4, 2), np.int64), parts), truth


def test_bounds_and_unions_of_overlapping_masks() -> None:
    regions, truth = two_level_regions()
    b = ev.bounds(regions, truth)
    assert b.single == pytest.approx(1.0) and b.best3 == pytest.approx(1.0)
    assert b.any_union == pytest.approx(1.0) and b.masks == 4
    assert b.fine is not None
    assert b.fine.single == pytest.approx(0.5) and b.fine.any_union == pytest.approx(1.0)
    assert b.fine.masks == 3
    m = ev.mean([b, b])
    assert m.fine is not None and m.fine.single == pytest.approx(0.5)
    assert np.array_equal(regions.union([4, 1, 2]), truth)
    assert np.array_equal(regions.union([4, 3]), np.ones_like(truth))
    assert len(regions.fine) == 3 and regions.fine.parts is None


def test_reasoners_with_a_coarse_level() -> None:
    regions, truth = two_level_regions()
    img = np.zeros((10, 30, 3), np.uint8)
    mnp = Query(img, img, regions, "x", labels=truth)
    a = OracleReasoner().choose(mnp)
    assert np.array_equal(a.mask, truth) and set(a.ids) == {1, 2}  # MNP: the fine masks
    assert OracleReasoner().choose(replace(mnp, single=True)).ids == [4]  # SNP: the most room
    assert BestUnionReasoner().choose(replace(mnp, single=True)).ids == [4]
    # A fallible oracle answers MNP with and without the coarse level alike, draw for draw.
    fine = replace(mnp, regions=regions.fine)
    with_coarse, without = OracleReasoner(0.3, seed=5), OracleReasoner(0.3, seed=5)
    for _ in range(20):
        assert with_coarse.choose(mnp).ids == without.choose(fine).ids
    # The heuristic's multi-number answer is its answer on the fine masks alone: a coarse mask
    # never widens it (nor does one with only some of its parts named), and never appears.
    img = np.zeros((10, 30, 3), np.uint8)
    img[:, :20] = (150, 120, 90)  # earth under the two drivable strips, sky-blue beside them
    img[:, 20:] = (140, 180, 235)
    heuristic = HeuristicReasoner(threshold=0.45)  # strips 1 and 2, and the coarse 4, above
    both, alone = (heuristic.choose(Query(img, img, r, "x")) for r in (regions, regions.fine))
    assert both.ids == alone.ids == [1, 2]
    np.testing.assert_array_equal(both.mask, alone.mask)


@needs_real_frames
def test_targets_on_the_real_frames() -> None:
    rows = ev.evaluate_datasets(make_segmenter("classical"), REAL)
    assert {"orfd", "rugd"} <= set(rows), f"expected ORFD and RUGD under {REAL}"
    rugd, orfd = ev.mean(rows["rugd"]), ev.mean(rows["orfd"])
    assert rugd.single >= 0.65 and orfd.single >= 0.85
    assert rugd.best3 >= 0.75
    # The best union of any masks is not below the fine level's (0.926 RUGD, 0.888 ORFD).
    for frames in rows.values():
        for r in frames:
            assert r.fine is not None and r.any_union >= r.fine.any_union - 1e-9
            assert r.masks <= 25
    assert rugd.any_union >= 0.925 and orfd.any_union >= 0.887


def test_the_loop_asks_with_both_levels_and_segments_the_fine_one_every_tick() -> None:
    """In the closed loop the reasoner sees both levels, while the ticks that do not ask
    segment the fine level only."""
    from offroad.navigation import Navigator
    from offroad.sim.world import build

    world, scen = build("short", 0)
    asked: list[Regions] = []

    class Spy:
        name = "spy"

        def choose(self, query: Query):  # type: ignore[no-untyped-def]
            asked.append(query.regions)
            return OracleReasoner().choose(query)

    nav = Navigator(world, scen, make_segmenter("classical"), Spy(), seed=0)
    for _ in range(60):
        nav.step()
    assert asked and all(r.parts is not None and r.coarse.any() for r in asked)
    assert nav.last_segmentation is not None and nav.last_segmentation.regions.parts is not None
    assert len(asked) < nav.perception_ticks  # most ticks only track
    assert len(nav.stage_seconds["segment"]) == nav.perception_ticks  # one figure a tick
