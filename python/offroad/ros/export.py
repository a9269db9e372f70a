"""Bags and datasets out of drives: `export_frames` (`offroad bag export`: a bag's camera images
into the generic dataset layout, the paper's dataset step; `offroad label` then makes their
ground truth), `SimRecorder` (a simulated run recorded as a ROS 2 bag with a ZED's topics and
the stack's outputs) and `export_sim` (`offroad sim export`: simulated frames with their
ground-truth drivable masks, in the generic layout).

The simulator's cloud is in the map frame, so its `frame_id` is "map", as is the odometry's
header frame: `offroad bag run` then uses the points as they are.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from offroad.files import check_folder, encode_rgb, write_atomic, write_mask
from offroad.ros import messages as m
from offroad.ros.bag import BagError, BagInputs, BagOutputs, Topics
from offroad.ros.run import OUTPUTS, Publisher
from offroad.stack import NavStack, Snapshot

# A ZED 2's topics (its ROS 2 wrapper's defaults).
ZED_IMAGE = "/zed/zed_node/rgb/image_rect_color"
ZED_CLOUD = "/zed/zed_node/point_cloud/cloud_registered"
ZED_ODOM = "/zed/zed_node/odom"
# Simulated stamps start here (2024-01-01), as a recorded drive's would.
EPOCH_NS = 1_704_067_200 * 1_000_000_000


def _write_png(path: Path, rgb: np.ndarray) -> None:
    write_atomic(path, encode_rgb(rgb))


@dataclass(frozen=True)
class Exported:
    frames: int
    out: Path
    error: str | None = None


def export_frames(bag: Path | str, image_topic: str, out: Path | str, every: int = 1) -> Exported:
    """Every `every`-th image of `image_topic` as `out/images/NNNNNN_STAMP.png` (a generic
    dataset without masks yet). An error part-way keeps the images written before it."""
    folder = Path(out) / "images"
    check_folder(Path(out), "out", BagError)
    n = 0
    with BagInputs(bag, Topics(image_topic)) as inputs:
        try:
            for frame in inputs.frames(every):
                _write_png(folder / f"{frame.index:06d}_{frame.stamp}.png", frame.rgb)
                n += 1
        except BagError as e:
            return Exported(n, Path(out), f"{e} (after {n} images, kept in {folder})")
    if n == 0:
        raise BagError(f"image-topic: no images on {image_topic!r} in {bag}")
    return Exported(n, Path(out))


class SimRecorder:
    """Records a simulated run (pass `on_snapshot` and `record_every=1` to the `Navigator`) as a
    ROS 2 bag: the camera (`ZED_IMAGE`, rgb8), the organised cloud (`ZED_CLOUD`, map frame),
    the odometry (`ZED_ODOM`) and the stack's outputs (`offroad.ros.run.OUTPUTS`), all stamped
    `EPOCH_NS` + the simulated time."""

    def __init__(self, path: Path | str, storage: str = "sqlite3"):
        topics = {ZED_IMAGE: m.IMAGE, ZED_CLOUD: m.CLOUD, ZED_ODOM: m.ODOMETRY} | OUTPUTS
        self.bag = BagOutputs(path, topics, storage)
        self.publisher = Publisher(self.bag.types, self.bag.write)
        self.frames = 0
        self.grids: list[np.ndarray] = []

    def __enter__(self) -> SimRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.bag.close()

    def on_snapshot(self, stack: NavStack, snap: Snapshot) -> None:
        t = self.bag.types
        ns = EPOCH_NS + round(snap.t * 1e9)
        f = snap.frame
        self.bag.write(ZED_IMAGE, m.rgb_to_image(t, f.rgb, ns, "zed_left_camera_frame"), ns)
        self.bag.write(ZED_CLOUD, m.points_to_cloud(t, f.points, ns, "map", f.rgb), ns)
        s = stack.state
        self.bag.write(ZED_ODOM, m.odometry(t, s.pose, s.speed, ns, "map", "base_link"), ns)
        self.publisher.tick(stack, ns, ns)
        self.grids.append(stack.grid.to_array())
        self.frames += 1


def export_sim(
    out: Path | str,
    scenario: str = "trail-north",
    seed: int = 0,
    frames: int = 50,
    every: int = 5,
    on_frame: Callable[[int], None] | None = None,
) -> Exported:
    """Drives `scenario` with the oracle and writes every `every`-th perception tick's camera
    image and ground-truth drivable mask as `out/images/NAME.png` and `out/masks/NAME.png`,
    until `frames` are written or the run ends."""
    from offroad.navigation import Navigator
    from offroad.perception import make_segmenter
    from offroad.sim.world import build
    from offroad.vlm import make_reasoner

    if frames < 1 or every < 1:
        raise ValueError(f"frames, every: expected whole numbers >= 1, got {frames}, {every}")
    base = Path(out)
    check_folder(base, "out")
    world, sc = build(scenario, seed)
    written = 0

    def keep(_: NavStack, snap: Snapshot) -> None:
        nonlocal written
        if written >= frames:
            return
        name = f"{scenario}_s{seed}_{written:05d}"
        truth = snap.frame.drivable
        assert truth is not None
        _write_png(base / "images" / f"{name}.png", snap.frame.rgb)
        write_mask(base / "masks" / f"{name}.png", truth)
        written += 1
        if on_frame is not None:
            on_frame(written)

    nav = Navigator(
        world,
        sc,
        make_segmenter("classical"),
        make_reasoner("oracle"),
        seed=seed,
        record_every=every,
        on_snapshot=keep,
    )
    while written < frames and nav.step():
        pass
    return Exported(written, base)
