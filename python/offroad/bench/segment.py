"""`offroad bench segment`: the classical segmenter with the paper's 64-prompt grid, merging,
the area filter, numbering and drawing (overlay and collage), timed per frame on 640 x 360 and
1280 x 720 images: a photo the user gives (`--image`), else ORFD's first frame resized where
`$OFFROAD_DATA/orfd` holds ORFD, else a synthetic scene, which the output says loudly (the
segmenter's time depends on the picture: how many segments its edges make). Each size is timed
with both levels of masks (the default) and with the fine level alone, the two in turn, so the
coarse level's cost shows in one run."""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
from rich.table import Table

from offroad.bench.report import verdict
from offroad.config import PerceptionConfig
from offroad.eval import datasets
from offroad.perception import make_segmenter, segment_frame

SIZES = ((640, 360), (1280, 720))
TARGET_MS = {(640, 360): 40.0, (1280, 720): 80.0}


@dataclass(frozen=True)
class Row:
    size: tuple[int, int]
    source: str
    ms: list[float]
    stages: dict[str, float]  # median ms per stage
    masks: int
    level: str = "fine+coarse"  # the masks made: both levels (the default), or "fine" alone

    @property
    def median(self) -> float:
        return statistics.median(self.ms)


SYNTHETIC = "synthetic frame"


def scene(image: Path | None = None) -> tuple[np.ndarray, str]:
    """A frame to time and what it is: `image` (a ValueError names it when it cannot be read),
    else ORFD's first (from `$OFFROAD_DATA/orfd`), else a synthetic one (`synthetic_scene`)."""
    if image is not None:
        return datasets.read_rgb(image), f"{image.name}"
    try:
        return next(datasets.open_dataset("orfd").frames()).image, "ORFD frame"
    except (StopIteration, FileNotFoundError, ValueError):
        pass
    return synthetic_scene(), SYNTHETIC


def synthetic_scene() -> np.ndarray:
    """A 1280 x 720 RGB frame: sky, tree line, a trail through grass, and noise (seed 0)."""
    rng = np.random.default_rng(0)
    h, w = 720, 1280
    img = np.zeros((h, w, 3), np.uint8)
    img[: h // 3] = (150, 180, 230)
    img[h // 3 : h // 2] = (40, 90, 40)
    img[h // 2 :] = (70, 130, 60)
    ys, xs = np.mgrid[h // 2 : h, 0:w]
    trail = np.abs(xs - w / 2) < (ys - h / 2) * 0.9 + 20
    img[h // 2 :][trail] = (150, 120, 90)
    noise = rng.normal(0, 12, img.shape)
    return np.clip(img + noise, 0, 255).astype(np.uint8)


def run(repeats: int = 10, photo: Path | None = None) -> list[Row]:
    """`repeats` timed frames per size and level (after a warm-up) of `photo`, or `scene()`'s
    frame; the two levels are timed in turn, frame by frame, so that both see the same
    machine."""
    base, source = scene(photo)
    seg = make_segmenter("classical")
    levels = {"fine+coarse": PerceptionConfig(), "fine": replace(PerceptionConfig(), coarse=False)}
    rows = []
    for size in SIZES:
        image = cv2.resize(base, size, interpolation=cv2.INTER_AREA)
        times: dict[str, list[float]] = {k: [] for k in levels}
        stages: dict[str, list[dict[str, float]]] = {k: [] for k in levels}
        masks = {}
        for cfg in levels.values():
            segment_frame(seg, image, cfg)  # warm-up
        for _ in range(repeats):
            for level, cfg in levels.items():
                t = time.perf_counter()
                r = segment_frame(seg, image, cfg)
                times[level].append(1e3 * (time.perf_counter() - t))
                stages[level].append(r.seconds)
                masks[level] = len(r.regions)
        for level in levels:
            done = stages[level]
            per = {k: statistics.median(1e3 * s.get(k, 0.0) for s in done) for k in done[0]}
            rows.append(Row(size, source, times[level], per, masks[level], level))
    return rows


def table(rows: list[Row]) -> Table:
    t = Table(title=f"classical segmentation, 64 prompts, merging and drawing ({rows[0].source})")
    for col in ("size", "level", "masks", "median ms", "min ms"):
        t.add_column(col, justify="right")
    for col in ("segment", "postprocess", "coarse", "draw"):
        t.add_column(col, justify="right")
    for r in rows:
        t.add_row(
            f"{r.size[0]} x {r.size[1]}",
            r.level,
            str(r.masks),
            f"{r.median:.1f}",
            f"{min(r.ms):.1f}",
            *(
                f"{r.stages[k]:.1f}" if k in r.stages else "-"
                for k in ("segment", "postprocess", "coarse", "draw")
            ),
        )
    return t


def verdicts(rows: list[Row]) -> list[str]:
    """Each size's target, met or MISSED; first, when the frame was the synthetic one, a
    warning that says so and how to time a real one."""
    out = []
    if rows and rows[0].source == SYNTHETIC:
        out.append(
            "WARNING: timed a SYNTHETIC frame (no --image given, and no ORFD frame found under "
            "$OFFROAD_DATA/orfd): the segmenter's time depends on the picture, so these figures "
            "may not be yours. Give a real photo: offroad bench segment --image PHOTO.jpg"
        )
    for r in rows:
        if r.level != "fine+coarse":
            continue
        target = TARGET_MS[r.size]
        size = f"{r.size[0]} x {r.size[1]}"
        out.append(verdict(r.median <= target, f"{size} median {r.median:.1f} ms <= {target:g} ms"))
    return out
