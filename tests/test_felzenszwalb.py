"""The Rust core's graph-based segmentation (`offroad._planner.felzenszwalb`) against
scikit-image's, whose rule it follows: the same labels on images without tied edge weights,
and on a rendered frame all but the pixels where tied weights were taken in another order."""

from __future__ import annotations

import numpy as np
import pytest

from offroad._planner import felzenszwalb

skimage_segmentation = pytest.importorskip("skimage.segmentation")


def reference(image: np.ndarray, scale: float, min_size: int) -> np.ndarray:
    return skimage_segmentation.felzenszwalb(
        image, scale=scale, sigma=0, min_size=min_size, channel_axis=-1
    )


@pytest.mark.parametrize(
    ("shape", "scale", "min_size", "seed"),
    [
        ((9, 16, 3), 300.0, 5, 0),
        ((90, 160, 3), 8000.0, 300, 1),
        ((90, 160, 3), 2500.0, 50, 2),
        ((37, 23, 1), 50.0, 1, 3),
        ((1, 40, 3), 100.0, 3, 4),
        ((40, 1, 2), 100.0, 3, 5),
        ((1, 1, 3), 10.0, 1, 6),
    ],
)
def test_the_same_labels_as_scikit_image(
    shape: tuple[int, int, int], scale: float, min_size: int, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    # Smooth random blobs: continuous values, so no two edge weights tie.
    image = rng.uniform(0, 255, shape)
    if shape[0] > 2 and shape[1] > 2:
        import scipy.ndimage as ndi

        image = ndi.gaussian_filter(image, sigma=[1.5, 1.5, 0])
    got = felzenszwalb(image, scale, min_size)
    want = reference(image, scale, min_size)
    assert got.dtype == np.int32 and got.shape == shape[:2]
    assert np.array_equal(got, want)


def test_a_rendered_frame_is_segmented_as_scikit_image_does() -> None:
    from offroad.perception.classical import ClassicalSegmenter
    from offroad.sim.camera import Camera, CameraParams
    from offroad.sim.world import build

    world, scen = build("short", 0)
    frame = Camera(CameraParams()).render(world, scen.start, 0)
    seg = ClassicalSegmenter()
    lab = seg._lab(seg._small(frame.rgb, seg.work_width))
    import scipy.ndimage as ndi

    smooth = ndi.gaussian_filter(lab, sigma=[seg.sigma, seg.sigma, 0])
    for scale, min_size in ((seg.scale, seg.min_size), (seg.fine_scale, seg.fine_min_size)):
        got = felzenszwalb(smooth, scale, min_size)
        want = reference(smooth, scale, min_size)
        # Where tied weights merged in another order the partitions may differ a little:
        # each segment of one is (almost all) one segment of the other.
        assert overlap(got, want) > 0.99 and overlap(want, got) > 0.99


def overlap(a: np.ndarray, b: np.ndarray) -> float:
    """The share of pixels that lie in the segment of `b` most of their `a` segment lies in."""
    a, b = a.ravel().astype(np.int64), b.ravel().astype(np.int64)
    joint = np.zeros((a.max() + 1, b.max() + 1), np.int64)
    np.add.at(joint, (a, b), 1)
    return float(joint.max(axis=1).sum() / a.size)


@pytest.mark.parametrize(
    ("image", "scale", "min_size", "exc", "match"),
    [
        (np.zeros((4, 4, 3), np.float32), 1.0, 1, TypeError, "^image"),
        ([[0.0, 1.0]], 1.0, 1, TypeError, "^image"),
        (np.zeros((2, 2, 2, 2)), 1.0, 1, ValueError, "^image"),
        (np.zeros((0, 4, 3)), 1.0, 1, ValueError, "^image"),
        (np.full((4, 4, 3), np.nan), 1.0, 1, ValueError, "^image"),
        (np.zeros((4, 4, 3)), -1.0, 1, ValueError, "^scale"),
        (np.zeros((4, 4, 3)), float("inf"), 1, ValueError, "^scale"),
        (np.zeros((4, 4, 3)), 1.0, -1, ValueError, "^min_size"),
        (np.zeros((4, 4, 3)), 1.0, 2**80, ValueError, "^min_size"),
        (np.zeros((4, 4, 3)), 1.0, 1.5, TypeError, "^min_size"),
    ],
)
def test_bad_arguments_name_themselves(
    image: object, scale: float, min_size: object, exc: type, match: str
) -> None:
    with pytest.raises(exc, match=match):
        felzenszwalb(image, scale, min_size)  # type: ignore[arg-type]


def test_a_strided_view_is_read_as_its_values() -> None:
    rng = np.random.default_rng(9)
    image = rng.uniform(0, 255, (30, 40, 3))
    view = image[::2, ::2]
    assert np.array_equal(felzenszwalb(view, 100.0, 2), felzenszwalb(view.copy(), 100.0, 2))
