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

import heapq

import cv2
import numpy as np

from offroad.config import PerceptionConfig
from offroad.perception.masks import Regions

_VAR_FLOOR = 4.0  # smallest variance a feature of a group may have (Lab units^2)
_EDGE_SMOOTH = 1.0  # Gaussian sigma (pixels of the small copy) before the boundary contrast


def _features(
    small: np.ndarray,
    lightness: float,
    flatness: float,
    points: np.ndarray | None,
) -> np.ndarray:
    """(h, w, D) float64 per-pixel features of the small RGB copy `small` (h, w, 3): Lab (L
    times `lightness`), gradient magnitude, and, with `points` (the full-size cloud), `flatness`
    times |n_z| (NaN where the cloud has no point)."""
    size = (small.shape[1], small.shape[0])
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
        every = bool(valid.all())
        flat = labels.ravel() if every else labels[valid]
        f = feat.reshape(-1, feat.shape[2]) if every else feat[valid]
        ok = np.isfinite(f)
        d = f.shape[1]
        if ok.all():
            # Every feature counted at every pixel: one count for all of them.
            n = np.bincount(flat, minlength=k).astype(np.float64)
            self.counts = np.repeat(n[:, None], d, 1)
        else:
            f = np.where(ok, f, 0.0)
            self.counts = np.stack([np.bincount(flat, ok[:, j], k) for j in range(d)], 1)
        self.sums = np.stack([np.bincount(flat, f[:, j], k) for j in range(d)], 1)
        self.squares = np.stack([np.bincount(flat, f[:, j] ** 2, k) for j in range(d)], 1)
        # Adjacency through the pixels no mask holds: each goes to the nearest mask.
        if not every and valid.any():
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
        # Each pair's key lo * k + hi in a key space of k * k (k is at most a few dozen): one
        # bincount instead of sorting the keys.
        key = lo.astype(np.int64) * k + hi
        contrast = np.bincount(key, diff[cut], k * k)
        length = np.bincount(key, minlength=k * k).astype(np.float64)
        keys = np.flatnonzero(length)
        self.edges: dict[tuple[int, int], list[float]] = {
            (int(q // k), int(q % k)): [float(contrast[q]), float(length[q])] for q in keys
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
    members: list[frozenset[int]] = [frozenset([i]) for i in range(k)]
    d = graph.sums.shape[1]
    # Each node's feature mean and variance (rows: the fine masks, then the merged nodes).
    mean = np.zeros((2 * k, d))
    var = np.ones((2 * k, d))
    n = np.maximum(graph.counts, 1.0)
    mean[:k] = graph.sums / n
    var[:k] = np.maximum(graph.squares / n - mean[:k] ** 2, _VAR_FLOOR)
    # Adjacency: per node, its neighbours' summed boundary contrast and length.
    near: list[dict[int, list[float]]] = [{} for _ in range(2 * k)]
    for (a, b), (c, ln) in graph.edges.items():
        near[a][b] = near[b][a] = [c, ln]

    def distances(x: int, others: list[int]) -> list[float]:
        """The pair distances of node `x` to the nodes `others` (its neighbours)."""
        fisher = ((mean[others] - mean[x]) ** 2 / (var[others] + var[x])).sum(1)
        c = np.array([near[x][o][0] for o in others])
        ln = np.array([near[x][o][1] for o in others])
        return np.sqrt(fisher * c / np.maximum(ln, 1.0)).tolist()

    # A heap of (distance, lower node, higher node): the smallest pair first, ties by the pair.
    # A merge changes only the pairs of the new node; pairs of merged nodes are skipped.
    heap: list[tuple[float, int, int]] = []
    for a in range(k):
        up = [b for b in near[a] if b > a]
        if up:
            heap.extend(zip(distances(a, up), [a] * len(up), up, strict=True))
    heapq.heapify(heap)
    alive = [True] * (2 * k)
    out = []
    node = k
    while heap:
        _, x, y = heapq.heappop(heap)
        if not (alive[x] and alive[y]):
            continue
        alive[x] = alive[y] = False
        members.append(members[x] | members[y])
        m, v = graph.stats(sorted(members[node]))
        mean[node], var[node] = m, v
        merged = near[node]
        for z in (x, y):
            for o, (c, ln) in near[z].items():
                if o in (x, y):
                    continue
                old = merged.setdefault(o, [0.0, 0.0])
                old[0] += c
                old[1] += ln
                del near[o][z]
        for o, v2 in merged.items():
            near[o][node] = v2
        others = sorted(merged)
        if others:
            for dist, o in zip(distances(node, others), others, strict=True):
                heapq.heappush(heap, (dist, o, node))
        out.append(members[node])
        node += 1
    return out


def _pairs(graph: _Graph, k: int, area: np.ndarray) -> list[frozenset[int]]:
    """Each fine mask (largest `area` first) with its neighbour of the nearest mean Lab
    colour."""
    mean = graph.sums[:, :3] / np.maximum(graph.counts[:, :3], 1.0)
    if not graph.edges:
        return []
    ab = np.array(list(graph.edges))
    dist = [float(np.linalg.norm(v)) for v in mean[ab[:, 0]] - mean[ab[:, 1]]]
    nearest: dict[int, tuple[float, int]] = {}
    for (a, b), d in zip(graph.edges, dist, strict=True):
        for x, y in ((a, b), (b, a)):
            if x not in nearest or (d, y) < nearest[x]:
                nearest[x] = (d, y)
    order = sorted(nearest, key=lambda i: (-area[i], i))
    return [frozenset([i, nearest[i][1]]) for i in order]


def _size(h: int, w: int, width: int) -> tuple[int, int]:
    """The small copy's (width, height): at most `width` pixels wide, the aspect kept."""
    ww = min(w, width)
    return ww, max(1, round(h * ww / w))


def _samples(h: int, w: int, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The rows and columns of the (h, w) image that the small copy's pixels sample (nearest,
    as cv2.INTER_NEAREST does)."""
    return np.arange(size[1]) * h // size[1], np.arange(size[0]) * w // size[0]


def _fill_thin(index: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """`index` (the small copy's mask row per pixel, -1 for none) with each mask too thin to
    survive the small copy given its own pixels there."""
    k, h, w = masks.shape
    sh, sw = index.shape
    present = np.bincount(index[index >= 0], minlength=k)
    for i in np.flatnonzero(present[:k] == 0).tolist():
        ys, xs = np.nonzero(masks[i])
        index[ys * sh // h, xs * sw // w] = i
    return index


def _index_of_masks(masks: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The small copy's index image of the disjoint `masks`: each pixel's mask row, -1 where no
    mask is."""
    rows, cols = _samples(masks.shape[1], masks.shape[2], size)
    sampled = masks[:, rows[:, None], cols[None, :]]
    index = np.where(sampled.any(0), sampled.argmax(0), -1).astype(np.int32)
    return _fill_thin(index, masks)


def _index_of_labels(labels: np.ndarray, regions: Regions, size: tuple[int, int]) -> np.ndarray:
    """`_index_of_masks` of `regions.masks` when mask i is `labels == labels[anchor i]` (the
    segments of a partition, as `postprocess_partition` makes them): `labels` sampled on the
    small copy's pixels, each label mapped to its mask row by a lookup table."""
    h, w = regions.masks.shape[1:]
    if (
        not isinstance(labels, np.ndarray)
        or labels.shape != (h, w)
        or labels.dtype.kind not in "iu"
    ):
        raise ValueError(
            f"labels: expected an ({h}, {w}) integer label image, got "
            + (
                f"{labels.shape} {labels.dtype}"
                if isinstance(labels, np.ndarray)
                else type(labels).__name__
            )
        )
    rows, cols = _samples(h, w, size)
    sampled = labels[rows[:, None], cols[None, :]].astype(np.int64)
    own = labels[regions.anchors[:, 1], regions.anchors[:, 0]].astype(np.int64)
    if sampled.min() < 0 or own.min() < 0:
        raise ValueError("labels: expected non-negative segment labels")
    lut = np.full(max(int(sampled.max()), int(own.max())) + 1, -1, np.int32)
    lut[own] = np.arange(len(own), dtype=np.int32)
    return _fill_thin(lut[sampled], regions.masks)


def _check(cap: int, width: int, lightness: float, flatness: float) -> None:
    if not isinstance(cap, int) or isinstance(cap, bool) or cap < 0:
        raise ValueError(f"cap: expected a non-negative number of masks, got {cap!r}")
    if not isinstance(width, int) or isinstance(width, bool) or width < 2:
        raise ValueError(f"width: expected at least 2 pixels, got {width!r}")
    for arg, v in (("lightness", lightness), ("flatness", flatness)):
        if not (np.isfinite(v) and v >= 0):
            raise ValueError(f"{arg}: expected a non-negative weight, got {v!r}")


def _check_points(points: np.ndarray | None, h: int, w: int) -> None:
    if points is not None and (points.ndim != 3 or points.shape != (h, w, 3)):
        raise ValueError(f"points: expected an ({h}, {w}, 3) point cloud, got {points.shape}")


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
    _check(cap, width, lightness, flatness)
    k, h, w = masks.shape
    if image.shape[:2] != (h, w):
        raise ValueError(f"masks: expected the image's size {image.shape[:2]}, got {(h, w)}")
    _check_points(points, h, w)
    if k < 3 or cap == 0:
        return []  # two masks: their union is all of them, no group to add
    size = _size(h, w, width)
    small = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    area = np.array([np.count_nonzero(m) for m in masks], np.float64)
    return _groups(_index_of_masks(masks, size), small, area, cap, lightness, flatness, points)


def _groups(
    index: np.ndarray,
    small: np.ndarray,
    area: np.ndarray,
    cap: int,
    lightness: float,
    flatness: float,
    points: np.ndarray | None,
) -> list[tuple[int, ...]]:
    """`coarse_groups` of the K masks (`area` their pixel counts) measured on the small copy:
    `index` (h, w), each pixel's mask row (-1 for none), and `small` (h, w, 3) RGB."""
    k = len(area)
    feat = _features(small, lightness, flatness, points)
    graph = _Graph(index, feat, feat[..., :3], k)
    everything = frozenset(range(k))
    tree = [g for g in _tree(graph, k) if g != everything]
    tree.sort(key=lambda g: -area[sorted(g)].sum())  # stable: ties keep the merge order
    out = list(dict.fromkeys(tree + _pairs(graph, k, area)))
    return [tuple(sorted(g)) for g in out[:cap]]


def _anchors(
    masks: np.ndarray,
    index: np.ndarray,
    groups: list[tuple[int, ...]],
    taken: list[tuple[int, int]],
) -> list[tuple[int, int]]:
    """Where to draw each coarse mask's number (`masks` (n, H, W), the unions of `groups` of
    the fine rows `index` (h, w) holds): the pixel (x, y) of the mask nearest to the point of
    a grid over its small copy (every other pixel, where the copy is big enough) farthest from
    both its border and the numbers already placed (`taken`, the fine ones', then each coarse
    one's as it is placed), so that the number sits inside the region and not on a part's
    number."""
    h, w = masks.shape[1:]
    sh, sw = index.shape
    stride = 2 if min(sh, sw) >= 8 else 1
    grid = index[::stride, ::stride]
    k = int(index.max()) + 1 if index.size else 0
    # Each grid cell's centre (full-size pixels), and the squared distance of each to the
    # nearest number placed, kept up to date as numbers are placed.
    gx = (np.arange(grid.shape[1]) * stride + 0.5) * w / sw
    gy = (np.arange(grid.shape[0]) * stride + 0.5) * h / sh
    near2 = np.full(grid.shape, np.inf)

    def place(x: float, y: float) -> None:
        np.minimum(near2, (gy[:, None] - y) ** 2 + (gx[None, :] - x) ** 2, out=near2)

    for x, y in taken:
        place(float(x), float(y))
    out: list[tuple[int, int]] = []
    for mask, g in zip(masks, groups, strict=True):
        lut = np.zeros(max(k, max(g) + 1) + 1, np.uint8)
        lut[np.asarray(g) + 1] = 1
        cells = lut[grid + 1]
        if cells.any():
            padded = cv2.copyMakeBorder(cells, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
            # Both distances in pixels of the small copy.
            score = cv2.distanceTransform(padded, cv2.DIST_L2, 3)[1:-1, 1:-1] * stride
            if taken or out:
                score = np.minimum(score, np.sqrt(near2) * (sw / w))
            score = np.where(cells > 0, score, -1.0)
            cy, cx = np.unravel_index(int(np.argmax(score)), score.shape)
            sy, sx = cy * stride, cx * stride
        else:
            # A group too thin for the grid: its first pixel on the small copy.
            sy, sx = np.unravel_index(int(np.argmax(lut[index + 1])), index.shape)
        x, y = min(w - 1, int((sx + 0.5) * w / sw)), min(h - 1, int((sy + 0.5) * h / sh))
        if not mask[y, x]:
            x, y = _nearest_pixel(mask, x, y, 2 * (-(-w // sw)) + 2)
        out.append((x, y))
        place(float(x), float(y))
    return out


def _nearest_pixel(mask: np.ndarray, x: int, y: int, r: int) -> tuple[int, int]:
    """The pixel of `mask` nearest to (x, y), the first in row-major order among ties: looked
    for within `r` pixels first (what is nearer than r + 1 there is nearest in all of it)."""
    h, w = mask.shape
    y0, x0 = max(0, y - r), max(0, x - r)
    ys, xs = np.nonzero(mask[y0 : y + r + 1, x0 : x + r + 1])
    ys, xs = ys + y0, xs + x0
    d2 = (xs - x) ** 2 + (ys - y) ** 2
    if len(d2) == 0 or d2.min() >= (r + 1) ** 2:
        ys, xs = np.nonzero(mask)
        d2 = (xs - x) ** 2 + (ys - y) ** 2
    j = int(np.argmin(d2))
    return int(xs[j]), int(ys[j])


def _unions(fine: np.ndarray, groups: list[tuple[int, ...]]) -> np.ndarray:
    """(K + n, H, W) bool: the fine masks, then the union of each group of their rows. Smaller
    groups are made first, and a group is the OR of the largest groups already made inside it
    (disjoint) and its remaining rows: fewer passes over full-size masks than one per part."""
    k = len(fine)
    out = np.empty((k + len(groups), *fine.shape[1:]), bool)
    out[:k] = fine
    made: list[tuple[frozenset[int], int]] = []
    for n in sorted(range(len(groups)), key=lambda i: len(groups[i])):
        g = frozenset(groups[n])
        left, rows = set(g), []
        for s, row in sorted(made, key=lambda m: -len(m[0])):
            if s < g and s <= left:
                rows.append(row)
                left -= s
        rows += sorted(left)
        np.logical_or(out[rows[0]], out[rows[1]], out=out[k + n])
        for row in rows[2:]:
            np.logical_or(out[k + n], out[row], out=out[k + n])
        made.append((g, k + n))
    return out


def add_coarse(
    regions: Regions,
    image: np.ndarray,
    config: PerceptionConfig | None = None,
    points: np.ndarray | None = None,
    *,
    labels: np.ndarray | None = None,
    small: np.ndarray | None = None,
) -> Regions:
    """`regions` (the fine level: disjoint masks) with the coarse masks of `coarse_groups`
    appended, numbered on from the last fine id, `config.max_masks` masks in all at most (and
    `config.coarse_max` coarse ones); each coarse mask is the exact union of its parts
    (`Regions.parts`), its number drawn inside it away from the others. The fine masks, ids
    and anchors are unchanged; with `config.coarse` False, `regions` itself.

    `labels` (H, W) int, where the fine masks are segments of a label image (mask i is `labels
    == labels[anchor i]`, as `postprocess_partition` makes them), and `small`, the image
    already shrunk with INTER_AREA to the copy the coarse level measures on (what the
    classical segmenter works on), save work and give the same result; a `small` of another
    size is not used."""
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
    _check(cap, cfg.coarse_width, cfg.coarse_lightness, cfg.coarse_flatness)
    h, w = regions.masks.shape[1:]
    if image.shape[:2] != (h, w):
        raise ValueError(f"image: expected the masks' size {(h, w)}, got {image.shape[:2]}")
    _check_points(points, h, w)
    if cap == 0:
        return regions
    size = _size(h, w, cfg.coarse_width)
    if labels is None:
        index = _index_of_masks(regions.masks, size)
    else:
        index = _index_of_labels(labels, regions, size)
    if small is None or small.shape != (size[1], size[0], 3) or small.dtype != np.uint8:
        small = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    area = np.array([np.count_nonzero(m) for m in regions.masks], np.float64)
    groups = _groups(index, small, area, cap, cfg.coarse_lightness, cfg.coarse_flatness, points)
    if not groups:
        return regions
    masks = _unions(regions.masks, groups)
    taken = [(int(x), int(y)) for x, y in regions.anchors]
    anchors = taken + _anchors(masks[k:], index, groups, taken)
    first = int(regions.ids[-1]) + 1
    ids = np.concatenate([regions.ids, np.arange(first, first + len(groups), dtype=np.int64)])
    parts = tuple((int(i),) for i in regions.ids) + tuple(
        tuple(int(regions.ids[j]) for j in g) for g in groups
    )
    return Regions(masks, ids, np.array(anchors, np.int64).reshape(-1, 2), parts)
