"""One frame through the segmentation module: prompts, masks, post-processing and drawing, with
the time each stage took."""

from __future__ import annotations

import io
import time
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np

from offroad.config import PerceptionConfig
from offroad.files import encode_rgb, write_atomic
from offroad.perception.coarse import add_coarse
from offroad.perception.draw import annotate, collage
from offroad.perception.masks import (
    Regions,
    postprocess,
    postprocess_partition,
    scaled_area_threshold,
)
from offroad.perception.prompts import prompt_grid
from offroad.perception.segmenters import Segmenter, check_image


def fit_within(image: np.ndarray, max_side: int) -> np.ndarray:
    """`image` ((H, W, ...) array) downscaled with OpenCV's INTER_AREA, its aspect kept, so that
    its longer side is at most `max_side`; `image` itself when it fits already."""
    if isinstance(max_side, bool) or not isinstance(max_side, int) or max_side < 1:
        raise ValueError(f"max_side: expected a positive number of pixels, got {max_side!r}")
    h, w = image.shape[:2]
    if max(h, w) <= max_side:
        return image
    scale = max_side / max(h, w)
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA)


@dataclass(frozen=True)
class Segmentation:
    """What one frame gave: the numbered `regions`, the `prompts` used, the segmenter's label
    image where it made one (`labels`, (H, W) int: a segmenter with `partition`; else None),
    seconds per stage, and the `annotated` image and the `collage` (RGB), drawn on `image` when
    first read (their time is then `seconds["draw"]`)."""

    regions: Regions
    image: np.ndarray
    prompts: np.ndarray
    seconds: dict[str, float] = field(default_factory=dict)
    labels: np.ndarray | None = None

    @cached_property
    def annotated(self) -> np.ndarray:
        t = time.perf_counter()
        out = annotate(self.image, self.regions)
        self.seconds["draw"] = self.seconds.get("draw", 0.0) + time.perf_counter() - t
        return out

    @cached_property
    def collage(self) -> np.ndarray:
        shown = self.annotated
        t = time.perf_counter()
        out = collage(self.image, shown)
        self.seconds["draw"] = self.seconds.get("draw", 0.0) + time.perf_counter() - t
        return out


def segment_frame(
    segmenter: Segmenter,
    image: np.ndarray,
    config: PerceptionConfig | None = None,
    *,
    draw: bool = True,
    cloud: np.ndarray | None = None,
) -> Segmentation:
    """Runs `segmenter` on `image` with the prompt grid of `config`, then the paper's merging,
    area filter and numbering, and draws the overlay and the collage (with `draw=False`, only
    when they are first read: the closed loop needs them only for the ticks that ask the
    reasoner). A segmenter that offers `partition(image, points)` (segments of one label image)
    takes the fast exact path, and its masks (disjoint) get the coarse level
    (`offroad.perception.coarse.add_coarse`, with `config.coarse`): unions of adjacent masks that
    belong together, numbered after them; `cloud` ((H, W, 3), the pixel-aligned point cloud,
    NaN where none) adds the ground's flatness to what it compares. Other segmenters' masks
    (SAM2's) overlap already and are left as they are."""
    cfg = config or PerceptionConfig()
    image = check_image(image)
    h, w = image.shape[:2]
    times: dict[str, float] = {}
    t = time.perf_counter()
    points = prompt_grid(h, w, cfg.prompts_per_side, cfg.prompt_lo, cfg.prompt_hi)
    tau_area = scaled_area_threshold(h, w, cfg.tau_area)
    partition = getattr(segmenter, "partition", None)
    # With the coarse level, the segmenter's own small copy of the image where it offers it.
    partition_small = getattr(segmenter, "partition_small", None) if cfg.coarse else None
    labels = small = None
    if partition is not None:
        if partition_small is not None:
            labels, under, small = partition_small(image, points)
        else:
            labels, under = partition(image, points)
        times["segment"] = time.perf_counter() - t
        t = time.perf_counter()
        regions = postprocess_partition(labels, under, tau_area, cfg.first_id)
    else:
        masks = segmenter.segment(image, points)
        times["segment"] = time.perf_counter() - t
        t = time.perf_counter()
        regions = postprocess(masks, cfg.tau_iou, tau_area, cfg.first_id)
    times["postprocess"] = time.perf_counter() - t
    result = Segmentation(regions, image, points, times, labels)
    if cfg.coarse:
        result = with_coarse(result, cfg, cloud, small)
    if draw:
        result.collage  # noqa: B018 (drawn now, and timed)
    return result


def with_coarse(
    result: Segmentation,
    config: PerceptionConfig | None = None,
    cloud: np.ndarray | None = None,
    small: np.ndarray | None = None,
) -> Segmentation:
    """`result`, segmented with the coarse level off (a partition's: `result.labels` set), with
    the coarse level of `config` added (`add_coarse`; `cloud` as `segment_frame` takes it), its
    time as `seconds["coarse"]` (`small`: the segmenter's own small copy, where it made one):
    `segment_frame` adds it so, and the closed loop, which segments every tick for the tracker
    and the map, adds it only on the ticks that ask the reasoner. `result` itself
    where there is nothing to add (no label image, the coarse level off, or there already)."""
    cfg = config or PerceptionConfig()
    if not cfg.coarse or result.labels is None or result.regions.parts is not None:
        return result
    t = time.perf_counter()
    regions = add_coarse(
        result.regions, result.image, cfg, cloud, labels=result.labels, small=small
    )
    seconds = dict(result.seconds)
    seconds["coarse"] = time.perf_counter() - t
    return Segmentation(regions, result.image, result.prompts, seconds, result.labels)


def write_segmentation(out: Path, result: Segmentation) -> list[Path]:
    """Writes `result` into the folder `out`: annotated.png, collage.png and masks.npz (masks
    (K, H, W) bool, ids (K,), anchors (K, 2)), each atomically; the paths written. A file that
    cannot be written is a ValueError naming it."""
    r = result.regions
    npz = io.BytesIO()
    np.savez_compressed(npz, masks=r.masks, ids=r.ids, anchors=r.anchors)
    files = {
        out / "annotated.png": encode_rgb(result.annotated),
        out / "collage.png": encode_rgb(result.collage),
        out / "masks.npz": npz.getvalue(),
    }
    for path, data in files.items():
        try:
            write_atomic(path, data)
        except OSError as e:
            raise ValueError(f"out: could not write {path} ({e.strerror or e})") from None
    return list(files)
