"""Drawing what the reasoner is shown: the numbered overlay (each mask tinted in its own colour,
outlined, its number at its anchor) and the collage (the original and the annotated image side
by side)."""

from __future__ import annotations

import colorsys

import cv2
import numpy as np

from offroad.perception.masks import Regions
from offroad.perception.segmenters import check_image


def palette(k: int) -> np.ndarray:
    """(k, 3) uint8 RGB colours, distinct and bright (hues spaced by the golden ratio)."""
    hues = (np.arange(k) * 0.618033988749895) % 1.0
    return np.array(
        [[int(255 * c) for c in colorsys.hsv_to_rgb(h, 0.85, 0.95)] for h in hues], np.uint8
    ).reshape(k, 3)


def annotate(image: np.ndarray, regions: Regions, alpha: float = 0.45) -> np.ndarray:
    """The image (RGB) with every fine mask tinted (opacity `alpha`) and outlined, every coarse
    mask (`Regions.coarse`) outlined thicker, and each numbered at its anchor in white with a
    black outline, the font scaled with the image (legible at any size)."""
    image = check_image(image)
    if regions.masks.shape[1:] != image.shape[:2]:
        raise ValueError(
            f"regions: masks of {regions.masks.shape[1:]} do not fit the image {image.shape[:2]}"
        )
    if not (0.0 <= alpha <= 1.0):
        raise ValueError(f"alpha: expected an opacity in [0, 1], got {alpha!r}")
    # One colour index per pixel (the later mask wins where masks overlap), then one blend.
    # Coarse masks (unions of fine ones) are not tinted: their parts' colours stay visible, and
    # each coarse mask is outlined, thicker, in its own colour instead.
    coarse = regions.coarse
    index = np.zeros(image.shape[:2], np.int32)
    for k, m in enumerate(regions.masks):
        if not coarse[k]:
            index[m] = k + 1
    colours = palette(len(regions))
    # The blend (1 - alpha) * image + alpha * colour in 8 bits: the image's share by a lookup
    # table, each colour's share precomputed, added with OpenCV; untinted pixels copied back.
    a = round(alpha * 256)
    keep = ((np.arange(256) * (256 - a)) >> 8).astype(np.uint8)
    shares = np.concatenate([np.zeros((1, 3), np.uint16), (colours.astype(np.uint16) * a) >> 8])
    shares = shares.astype(np.uint8)  # per index: its colour's share (0: no mask)
    if len(shares) <= 256:  # one byte per pixel's index: OpenCV's table lookup, per channel
        table = np.zeros((256, 1, 3), np.uint8)
        table[: len(shares), 0] = shares
        which = index.astype(np.uint8)
        tint = cv2.LUT(cv2.merge([which, which, which]), table)
    else:
        tint = shares[index]
    out = cv2.add(cv2.LUT(image, keep), tint)
    cv2.copyTo(image, (index == 0).view(np.uint8), out)
    h, w = image.shape[:2]
    thick = max(1, round(min(h, w) / 360))
    for m, c, big in zip(regions.masks, colours, coarse, strict=True):
        if not big:
            contours, _ = cv2.findContours(
                m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
            )
            cv2.drawContours(out, contours, -1, tuple(int(v) for v in c), thick, cv2.LINE_AA)
    if coarse.any():
        _coarse_outlines(out, regions.masks, np.flatnonzero(coarse), colours, 2 * thick)
    scale = max(0.4, min(h, w) / 600)
    font = cv2.FONT_HERSHEY_SIMPLEX
    for i, (x, y) in zip(regions.ids, regions.anchors, strict=True):
        text = str(int(i))
        (tw, th), _ = cv2.getTextSize(text, font, scale, 2 * thick)
        ox = int(np.clip(x - tw // 2, thick + 1, max(thick + 1, w - tw - thick - 1)))
        oy = int(np.clip(y + th // 2, th + thick + 1, h - thick - 2))
        # The outline: the digits in black shifted a pixel (or more on big images) each way.
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                if dx or dy:
                    at = (ox + dx * (thick + 1), oy + dy * (thick + 1))
                    cv2.putText(out, text, at, font, scale, (0, 0, 0), 2 * thick, cv2.LINE_AA)
        cv2.putText(out, text, (ox, oy), font, scale, (255, 255, 255), 2 * thick, cv2.LINE_AA)
    return out


def _coarse_outlines(
    out: np.ndarray, masks: np.ndarray, rows: np.ndarray, colours: np.ndarray, width: int
) -> None:
    """Paints onto `out` the outline of each of the `masks` (K, H, W) of `rows` in its colour
    (`colours` (K, 3); later rows over earlier ones), about `width` pixels wide, inside the
    mask's edge. The outline is found on a copy at most 320 pixels wide (the parts' outlines,
    drawn at full size, show the fine detail): the cells of that copy within a few cells of
    the mask's edge (or the image's), each painted as its block of full-size pixels. No
    anti-aliasing: a few small array operations per mask and one write of the outline
    pixels, instead of tracing and drawing thick polylines."""
    if not len(rows):
        return
    h, w = out.shape[:2]
    step = max(1, -(-w // 320))
    cells = max(1, round(width / step))  # the outline's width in cells of the copy
    kernel = np.ones((2 * cells + 1, 2 * cells + 1), np.uint8)
    at = step // 2
    which = np.zeros(masks[0, at::step, at::step].shape, np.uint8)  # colour row + 1, 0 none
    for n in rows.tolist():
        small = np.ascontiguousarray(masks[n, at::step, at::step]).view(np.uint8)
        # Eroded with the image's outside counted as outside the mask: the copy's border
        # cells are edge cells too.
        inner = cv2.erode(small, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        which[small > inner] = n + 1
    found = cv2.findNonZero(which)  # x, y of each; far faster than np.nonzero here
    if found is None:
        return
    xy = found.reshape(-1, 2).astype(np.int64)
    xs, ys = xy[:, 0], xy[:, 1]
    colour = colours[which[ys, xs] - 1]
    # Each cell's block of full-size pixels, clipped to the image.
    dy, dx = np.divmod(np.arange(step * step), step)
    yy = ys[:, None] * step + dy[None]
    xx = xs[:, None] * step + dx[None]
    keep = (yy < h) & (xx < w)
    flat = (yy * w + xx)[keep]
    out.reshape(-1, 3)[flat] = np.broadcast_to(colour[:, None], (*yy.shape, 3))[keep]


def collage(original: np.ndarray, annotated: np.ndarray, gap: int = 8) -> np.ndarray:
    """The original and the annotated image side by side, `gap` white pixels between."""
    original, annotated = check_image(original, "original"), check_image(annotated, "annotated")
    if original.shape != annotated.shape:
        raise ValueError(
            f"annotated: expected the original's shape {original.shape}, got {annotated.shape}"
        )
    if gap < 0:
        raise ValueError(f"gap: expected a non-negative number of pixels, got {gap}")
    h = original.shape[0]
    return np.concatenate([original, np.full((h, gap, 3), 255, np.uint8), annotated], axis=1)


def drivable_overlay(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The (H, W, 3) uint8 RGB photo with its drivable `mask` (H, W) bool tinted green."""
    tint = rgb.copy()
    tint[mask] = (0.5 * tint[mask] + 0.5 * np.array([0, 255, 0])).astype(np.uint8)
    return tint
