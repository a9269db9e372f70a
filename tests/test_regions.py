"""The Rust core's region merging (`offroad._planner.merge_regions`, the loop of the classical
segmenter's `split_and_merge`) against the pure-Python loop it replaced, kept here as the
reference: the same merges, piece for piece, on random images with and without seeds; and its
arguments checked by name."""

from __future__ import annotations

import heapq

import numpy as np
import pytest

from offroad._planner import felzenszwalb, merge_regions
from offroad.perception.classical import _VAR_FLOOR, Pieces, pieces, split_and_merge


def reference_merge(p: Pieces, min_area: float, split: float, max_segments: int) -> np.ndarray:
    """The Python merging loop the Rust core replaced, verbatim but for its inputs: each
    piece's root."""
    n, d = len(p.counts), p.sums.shape[1]
    # Plain Python floats: the merging loop works on a few hundred pieces one pair at a time.
    cn = p.counts.tolist()
    sm = p.sums.tolist()
    sq = p.squares.tolist()
    nbr: list[set[int]] = [set() for _ in range(n)]
    for i, j in p.pairs.tolist():
        nbr[i].add(j)
        nbr[j].add(i)
    seeded = p.seeded.tolist()

    def distance(i: int, j: int) -> float:
        ni, nj, si, sj, qi, qj = cn[i], cn[j], sm[i], sm[j], sq[i], sq[j]
        total = 0.0
        for k in range(d):
            mi, mj = si[k] / ni, sj[k] / nj
            vi = max(qi[k] / ni - mi * mi, _VAR_FLOOR)
            vj = max(qj[k] / nj - mj * mj, _VAR_FLOOR)
            total += (mi - mj) ** 2 / (vi + vj)
        return total

    def bad(i: int) -> bool:
        return cn[i] < min_area or not seeded[i]

    version = [0] * n
    heap = [(distance(i, j), i, j, 0, 0) for i in range(n) for j in nbr[i] if i < j]
    heapq.heapify(heap)
    parent = list(range(n))
    alive = n
    n_bad = sum(bad(i) for i in range(n))

    def merge(i: int, j: int) -> int:
        nonlocal alive
        if cn[j] > cn[i]:
            i, j = j, i
        cn[i] += cn[j]
        sm[i] = [x + y for x, y in zip(sm[i], sm[j], strict=True)]
        sq[i] = [x + y for x, y in zip(sq[i], sq[j], strict=True)]
        seeded[i] = seeded[i] or seeded[j]
        parent[j] = i
        alive -= 1
        for k in nbr[j]:
            if k != i:
                nbr[k].discard(j)
                nbr[k].add(i)
                nbr[i].add(k)
        nbr[i].discard(j)
        nbr[j] = set()
        version[i] += 1
        for k in nbr[i]:
            heapq.heappush(heap, (distance(i, k), i, k, version[i], version[k]))
        return i

    # First the pieces that cannot stay (small, or unseeded), each into its nearest neighbour.
    deferred = []
    while heap and n_bad:
        c, i, j, vi, vj = heapq.heappop(heap)
        if version[i] != vi or version[j] != vj or parent[i] != i or parent[j] != j:
            continue
        bi, bj = bad(i), bad(j)
        if not (bi or bj):
            deferred.append((c, i, j, vi, vj))
            continue
        r = merge(i, j)
        n_bad += int(bad(r)) - int(bi) - int(bj)
    for e in deferred:
        heapq.heappush(heap, e)
    # Then the similar ones, and enough others to leave at most max_segments.
    while heap and (heap[0][0] < split or alive > max_segments):
        c, i, j, vi, vj = heapq.heappop(heap)
        if version[i] != vi or version[j] != vj or parent[i] != i or parent[j] != j:
            continue
        merge(i, j)
    root = np.array(parent)
    while True:
        up = root[root]
        if (up == root).all():
            break
        root = up
    return root


def _images(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A smooth random Lab-like image (60 x 90) and its coarse and fine felzenszwalb labels."""
    rng = np.random.default_rng(seed)
    small = rng.uniform(0, 100, (6, 9, 3))
    feat = np.kron(small, np.ones((10, 10, 1))) + rng.normal(0, 3, (60, 90, 3))
    coarse = felzenszwalb(feat, 300.0, 30)
    fine = felzenszwalb(feat, 60.0, 8)
    return coarse, fine, feat


@pytest.mark.parametrize("seed", range(12))
def test_the_rust_loop_merges_as_the_python_one_did(seed: int) -> None:
    coarse, fine, feat = _images(seed)
    rng = np.random.default_rng(100 + seed)
    split = float(rng.uniform(0.5, 8.0))
    max_segments = int(rng.integers(2, 40))
    min_area = float(rng.uniform(0, 60))
    for seeds in (None, (rng.integers(0, 60, 8), rng.integers(0, 90, 8))):
        p = pieces(coarse, fine, feat, seeds)
        args = (p.counts, p.sums, p.squares, p.seeded, p.pairs, min_area, split, max_segments)
        np.testing.assert_array_equal(
            merge_regions(*args, _VAR_FLOOR), reference_merge(p, min_area, split, max_segments)
        )
        _, want = np.unique(reference_merge(p, min_area, split, max_segments), return_inverse=True)
        np.testing.assert_array_equal(
            split_and_merge(coarse, fine, feat, min_area, split, max_segments, seeds),
            want.reshape(-1)[p.piece],
        )


def test_merge_regions_names_its_bad_arguments() -> None:
    counts = np.full(3, 5.0)
    sums = np.zeros((3, 2))
    seeded = np.ones(3, bool)
    pairs = np.array([[0, 1], [1, 2]], np.int64)
    args = (counts, sums, sums, seeded, pairs, 0.0, 1.0, 10, 4.0)
    assert merge_regions(*args).shape == (3,)
    cases = {
        0: (np.full(3, 5, np.int32), "counts"),
        1: (np.zeros((2, 2)), "sums"),
        2: (np.zeros((3, 3)), "squares"),
        3: (np.ones(2, bool), "seeded"),
        4: (np.array([[0, 7]], np.int64), "pairs"),
    }
    for k, (bad, name) in cases.items():
        wrong = list(args)
        wrong[k] = bad
        with pytest.raises((ValueError, TypeError), match=name):
            merge_regions(*wrong)
    with pytest.raises(ValueError, match="counts"):
        merge_regions(np.array([5.0, 0.0, 5.0]), *args[1:])
    with pytest.raises(ValueError, match="var_floor"):
        merge_regions(*args[:-1], 0.0)
    with pytest.raises((ValueError, TypeError, OverflowError), match="max_segments"):
        merge_regions(*args[:7], -1, 4.0)
