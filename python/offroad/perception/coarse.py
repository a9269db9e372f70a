"""The coarse level of the numbered masks: unions of adjacent fine masks that belong together,
as SAM2's multi-mask output gives a whole region beside its parts, so that a single number
can name a whole drivable area the fine level splits into several masks.

The fine masks (disjoint, as the classical segmenter makes them) are the nodes of a region
adjacency graph, measured on a small copy of the image (`width` pixels wide): per mask the
mean and variance of its CIE Lab colour (L weighted by `lightness`), of its texture (the
gradient magnitude of its grey level) and, where a point cloud is given, of its flatness
(how upright each point's surface normal is, weighted by `flatness`). Two kinds of groups are
made from it:

1. A hierarchical agglomerative merge: the adjacent pair with the smallest distance merges
   first, again and again until one region is left; the distance of a pair is the geometric
   mean of the Fisher distance of their statistics (sum over the features of (mean
   difference)^2 / (sum of variances)) and the mean colour difference across their shared
   boundary (a weak boundary between similar regions merges early; a gradual change, such as
   a trail fading into the distance, does not stop it). Every node of that tree but the root
   (all masks) is a candidate, largest first.
2. Each fine mask with its neighbour of the nearest mean colour, largest mask first: the part
   and what it most plausibly continues into, which the tree can miss when a uniform region
   (a paved road) is far, by the Fisher distance, from everything around it.

The candidates (tree first, then pairs, duplicates left out) are kept up to a cap: the
caller's room under the frame's total of numbered masks. What the cap drops are the smaller
tree nodes and the pairs of the smaller masks. The defaults were chosen by the upper bounds of
`offroad.eval.segmentation` on the real frames (see docs/perception.md); no label is read here.
"""

from __future__ import annotations

import cv2
import numpy as np

from offroad.config import PerceptionConfig
from offroad.perception.masks import Regions

_VAR_FLOOR = 4.0  # smallest variance a feature of a group may have (Lab units^2)
_EDGE_SMOOTH = 1.0  # Gaussian sigma (pixels of the small copy) before the boundary contrast


def _features(
    image: np.ndarray, size: tuple[int, int], lightness: float, flatness: float, points
) -> np.ndarray:
    """(h, w, D) float64 per-pixel features of the small copy `size` (w, h): Lab (L times
    `lightness`), gradient magnitude, and, with `points`, `flatness` times |n_z| (NaN where the
    cloud has no point)."""
    small = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    lab = cv2.cvtColor(small, cv2.COLOR_RGB2LAB).astype(np.float64)
    lab[..., 0] *= lightness
    grey = cv2.cvtColor(small, cv2.COLOR_RGB2GRAY).astype(np.float64)
    grad = np.hypot(cv2.Sobel(grey, cv2.CV_64F, 1, 0), cv2.Sobel(grey, cv2.CV_64F, 0, 1))
    chans = [lab, grad[..., None]]
    if points is not None:
        p = cv2.resize(points.astype(np.float32), size, interpolation=cv2.INTER_NEAREST)
        p = p.astype(np.float64)
        # The surface normal from the neighbours to the right and below (the last column and
        # row repeat the one before).
        dx = np.diff(p, axis=1) if size[0] > 1 else np.full_like(p, np.nan)
        dy = np.diff(p, axis=0) if size[1] > 1 else np.full_like(p, np.nan)
        dx = np.concatenate([dx, dx[:, -1:]], 1)[:, : size[0]]
        dy = np.concatenate([dy, dy[-1:]], 0)[: size[1]]
        n = np.cross(dx, dy)
        with np.errstate(invalid="ignore", divide="ignore"):
            upright = np.abs(n[..., 2]) / np.linalg.norm(n, axis=-1)
        chans.append(flatness * upright[..., None])
    return np.concatenate(chans, axis=2)


class _Graph:
    """Per group: pixel counts, feature sums and sums of squares (per feature, NaN left out);
    per adjacent pair: the summed colour difference across its boundary and its length."""

    def __init__(self, labels: np.ndarray, feat: np.ndarray, lab: np.ndarray, k: int):
        valid = labels >= 0
        flat = labels[valid]
        f = feat[valid]
        ok = np.isfinite(f)
        f = np.where(ok, f, 0.0)
        d = f.shape[1]
        self.counts = np.stack([np.bincount(flat, ok[:, j], k) for j in range(d)], 1)
        self.sums = np.stack([np.bincount(flat, f[:, j], k) for j in range(d)], 1)
        self.squares = np.stack([np.bincount(flat, f[:, j] ** 2, k) for j in range(d)], 1)
        # Adjacency through the pixels no mask holds: each goes to the nearest mask.
        if not valid.all() and valid.any():
            _, near = cv2.distanceTransformWithLabels(
                (~valid).astype(np.uint8), cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_PIXEL
            )
            # `near` numbers the mask pixels (row-major order) that each pixel is nearest to.
            labels = flat[near - 1]
        smooth = cv2.GaussianBlur(lab.astype(np.float32), (0, 0), _EDGE_SMOOTH)
        a = np.concatenate([labels[:, :-1].ravel(), labels[:-1].ravel()])
        b = np.concatenate([labels[:, 1:].ravel(), labels[1:].ravel()])
        diff = np.concatenate(
            [
                np.linalg.norm(smooth[:, :-1] - smooth[:, 1:], axis=-1).ravel(),
                np.linalg.norm(smooth[:-1] - smooth[1:], axis=-1).ravel(),
            ]
        ).astype(np.float64)
        cut = a != b
        lo, hi = np.minimum(a[cut], b[cut]), np.maximum(a[cut], b[cut])
        keys, inverse = np.unique(lo.astype(np.int64) * k + hi, return_inverse=True)
        contrast = np.bincount(inverse, diff[cut], len(keys))
        length = np.bincount(inverse, minlength=len(keys)).astype(np.float64)
        self.edges: dict[tuple[int, int], list[float]] = {
            (int(key // k), int(key % k)): [float(c), float(n)]
            for key, c, n in zip(keys, contrast, length, strict=True)
        }

    def stats(self, rows: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """The mean and variance (floored) of each feature over the groups `rows`."""
        n = np.maximum(self.counts[rows].sum(0), 1.0)
        mean = self.sums[rows].sum(0) / n
        var = np.maximum(self.squares[rows].sum(0) / n - mean**2, _VAR_FLOOR)
        return mean, var


def _tree(graph: _Graph, k: int) -> list[frozenset[int]]:
    """The nodes (fine-mask index sets of 2 or more) of the agglomerative merge, in the order
    they form."""
    members: dict[int, frozenset[int]] = {i: frozenset([i]) for i in range(k)}
    stats = {i: graph.stats([i]) for i in range(k)}
    edges = {pair: list(v) for pair, v in graph.edges.items()}

    def distance(x: int, y: int) -> float:
        (mx, vx), (my, vy) = stats[x], stats[y]
        fisher = float(((mx - my) ** 2 / (vx + vy)).sum())
        contrast, length = edges[(min(x, y), max(x, y))]
        return float(np.sqrt(fisher * contrast / max(length, 1.0)))

    # Distances are cached: a merge changes only the pairs of the new node.
    dist = {pair: distance(*pair) for pair in edges}
    out = []
    node = k
    while edges:
        x, y = min(dist, key=lambda pair: (dist[pair], pair))
        members[node] = members[x] | members[y]
        stats[node] = graph.stats(sorted(members[node]))
        merged: dict[tuple[int, int], list[float]] = {}
        for (a, b), (c, n) in edges.items():
            if (a, b) == (x, y):
                continue
            a2, b2 = (node if a in (x, y) else a), (node if b in (x, y) else b)
            key = (min(a2, b2), max(a2, b2))
            old = merged.setdefault(key, [0.0, 0.0])
            old[0] += c
            old[1] += n
        edges = merged
        dist = {pair: (distance(*pair) if node in pair else dist[pair]) for pair in edges}
        out.append(members[node])
        node += 1
    return out


def _pairs(graph: _Graph, k: int, area: np.ndarray) -> list[frozenset[int]]:
    """Each fine mask (largest `area` first) with its neighbour of the nearest mean Lab
    colour."""
    mean = np.stack([graph.stats([i])[0][:3] for i in range(k)]) if k else np.zeros((0, 3))
    nearest: dict[int, tuple[float, int]] = {}
    for a, b in graph.edges:
        d = float(np.linalg.norm(mean[a] - mean[b]))
        for x, y in ((a, b), (b, a)):
            if x not in nearest or (d, y) < nearest[x]:
                nearest[x] = (d, y)
    order = sorted(nearest, key=lambda i: (-area[i], i))
    return [frozenset([i, nearest[i][1]]) for i in order]


def coarse_groups(
    image: np.ndarray,
    masks: np.ndarray,
    cap: int,
    *,
    width: int = 160,
    lightness: float = 0.7,
    flatness: float = 100.0,
    points: np.ndarray | None = None,
) -> list[tuple[int, ...]]:
    """At most `cap` groups (sorted row indices into `masks`, 2 or more each, none all of them)
    of the disjoint fine `masks` (K, H, W) bool on `image` (H, W, 3) uint8 RGB that belong
    together (see the module's text); `points` (H, W, 3), the pixel-aligned point cloud (NaN
    where none), adds flatness to what is compared."""
    return _groups(image, masks, cap, width, lightness, flatness, points)[0]


def _groups(
    image: np.ndarray,
    masks: np.ndarray,
    cap: int,
    width: int,
    lightness: float,
    flatness: float,
    points: np.ndarray | None,
) -> tuple[list[tuple[int, ...]], np.ndarray | None]:
    """`coarse_groups`, and the index image of the small copy it measured (each pixel's mask
    row, -1 for none; None where it measured nothing)."""
    if not isinstance(cap, int) or isinstance(cap, bool) or cap < 0:
        raise ValueError(f"cap: expected a non-negative number of masks, got {cap!r}")
    if not isinstance(width, int) or isinstance(width, bool) or width < 2:
        raise ValueError(f"width: expected at least 2 pixels, got {width!r}")
    for arg, v in (("lightness", lightness), ("flatness", flatness)):
        if not (np.isfinite(v) and v >= 0):
            raise ValueError(f"{arg}: expected a non-negative weight, got {v!r}")
    k, h, w = masks.shape
    if image.shape[:2] != (h, w):
        raise ValueError(f"masks: expected the image's size {image.shape[:2]}, got {(h, w)}")
    if points is not None and (points.ndim != 3 or points.shape != (h, w, 3)):
        raise ValueError(f"points: expected an ({h}, {w}, 3) point cloud, got {points.shape}")
    if k < 3 or cap == 0:
        return [], None  # two masks: their union is all of them, no group to add
    ww = min(w, width)
    size = (ww, max(1, round(h * ww / w)))
    # Each mask's pixels on the small copy (nearest sampling, as cv2.INTER_NEAREST does): one
    # index image, -1 where no mask is.
    rows = np.arange(size[1]) * h // size[1]
    cols = np.arange(size[0]) * w // size[0]
    sampled = masks[:, rows[:, None], cols[None, :]]
    labels = np.where(sampled.any(0), sampled.argmax(0), -1).astype(np.int32)
    present = np.unique(labels[labels >= 0])
    if len(present) < k:
        # A mask too thin to survive the small copy: give it its own pixels there.
        for i in sorted(set(range(k)) - set(present.tolist())):
            ys, xs = np.nonzero(masks[i])
            labels[ys * size[1] // h, xs * ww // w] = i
    feat = _features(image, size, lightness, flatness, points)
    graph = _Graph(labels, feat, feat[..., :3], k)
    area = np.array([np.count_nonzero(m) for m in masks], np.float64)
    everything = frozenset(range(k))
    tree = [g for g in _tree(graph, k) if g != everything]
    tree.sort(key=lambda g: -area[sorted(g)].sum())  # stable: ties keep the merge order
    out = list(dict.fromkeys(tree + _pairs(graph, k, area)))
    return [tuple(sorted(g)) for g in out[:cap]], labels


def _free_anchor(
    mask: np.ndarray, small: np.ndarray, taken: list[tuple[int, int]]
) -> tuple[int, int]:
    """Where to draw a coarse mask's number: the pixel (x, y) of `mask` (H, W) nearest to the
    point of its small copy `small` (h, w) farthest from both its border and the numbers
    already placed (`taken`, pixels of `mask`), so that the number sits inside the region and
    not on a part's number."""
    h, w = mask.shape
    sh, sw = small.shape
    inside = cv2.distanceTransform(np.pad(small, 1).astype(np.uint8), cv2.DIST_L2, 3)[1:-1, 1:-1]
    score = inside
    if taken:
        t = np.array(taken, np.float64)
        gx = (np.arange(sw) + 0.5) * w / sw
        gy = (np.arange(sh) + 0.5) * h / sh
        # Distance to the nearest number, in pixels of the small copy.
        dx = (gx[None, :] - t[:, :1]) ** 2  # (n, sw)
        dy = (gy[None, :] - t[:, 1:]) ** 2  # (n, sh)
        near = np.sqrt((dy[:, :, None] + dx[:, None, :]).min(0)) * sw / w
        score = np.minimum(inside, near)
    score = np.where(small, score, -1.0)
    sy, sx = np.unravel_index(int(np.argmax(score)), score.shape)
    x, y = min(w - 1, int((sx + 0.5) * w / sw)), min(h - 1, int((sy + 0.5) * h / sh))
    if mask[y, x]:
        return x, y
    ys, xs = np.nonzero(mask)
    j = int(np.argmin((xs - x) ** 2 + (ys - y) ** 2))
    return int(xs[j]), int(ys[j])


def add_coarse(
    regions: Regions,
    image: np.ndarray,
    config: PerceptionConfig | None = None,
    points: np.ndarray | None = None,
) -> Regions:
    """`regions` (the fine level: disjoint masks) with the coarse masks of `coarse_groups`
    appended, numbered on from the last fine id, `config.max_masks` masks in all at most (and
    `config.coarse_max` coarse ones); each coarse mask is the exact union of its parts
    (`Regions.parts`), its number drawn inside it away from the others. The fine masks, ids
    and anchors are unchanged; with `config.coarse` False, `regions` itself."""
    cfg = config or PerceptionConfig()
    if not cfg.coarse or len(regions) < 3:
        return regions
    if regions.parts is not None:
        raise ValueError("regions: expected the fine level only (regions.parts is None)")
    for arg, n in (("max_masks", cfg.max_masks), ("coarse_max", cfg.coarse_max)):
        if not isinstance(n, int) or isinstance(n, bool) or n < 0:
            raise ValueError(f"config.{arg}: expected a non-negative number of masks, got {n!r}")
    k = len(regions)
    cap = max(0, min(cfg.coarse_max, cfg.max_masks - k))
    groups, small = _groups(
        image,
        regions.masks,
        cap,
        cfg.coarse_width,
        cfg.coarse_lightness,
        cfg.coarse_flatness,
        points,
    )
    if not groups or small is None:
        return regions
    h, w = regions.masks.shape[1:]
    masks = np.zeros((k + len(groups), h, w), bool)
    masks[:k] = regions.masks
    taken = [(int(x), int(y)) for x, y in regions.anchors]
    anchors = list(taken)
    for n, g in enumerate(groups):
        for j in g:
            masks[k + n] |= regions.masks[j]
        anchors.append(_free_anchor(masks[k + n], np.isin(small, g), anchors))
    first = int(regions.ids[-1]) + 1
    ids = np.concatenate([regions.ids, np.arange(first, first + len(groups), dtype=np.int64)])
    parts = tuple((int(i),) for i in regions.ids) + tuple(
        tuple(int(regions.ids[j]) for j in g) for g in groups
    )
    return Regions(masks, ids, np.array(anchors, np.int64).reshape(-1, 2), parts)
