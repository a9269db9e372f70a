"""`offroad demo`: one closed-loop run on the embedded defaults, and what it writes: a top-down
picture of the world with the driven track, the occupancy grid with the global path and the
local trajectories, an animation of the camera view (masks and numbers) beside the map, and the
run's metrics as JSON."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from offroad.config import NavConfig
from offroad.example import grid_image
from offroad.navigation import Navigator, RunResult, Snapshot
from offroad.perception.draw import annotate
from offroad.perception.segmenters import make_segmenter
from offroad.sim.world import Scenario, Terrain, World, build
from offroad.stack import NavStack
from offroad.vlm.specs import make_reasoner

# Top-down colours of the surface classes (RGB).
TOP_COLOURS = {
    Terrain.DIRT: (150, 118, 84),
    Terrain.GRAVEL: (160, 160, 155),
    Terrain.SAND: (214, 194, 142),
    Terrain.PATCHY_GRASS: (122, 150, 80),
    Terrain.TALL_GRASS: (84, 126, 48),
    Terrain.BUSH: (48, 84, 36),
    Terrain.WATER: (70, 100, 140),
}


@dataclass(frozen=True)
class DemoOutputs:
    """Where the demo wrote each thing, and the run."""

    result: RunResult
    world_png: Path
    grid_png: Path
    animation: Path
    metrics: Path


def world_image(
    world: World, track: np.ndarray | None = None, scen: Scenario | None = None
) -> np.ndarray:
    """The world from above, north up, as RGB: surfaces, hazards (dark red: rocks, trunks,
    water, ditches), the driven track (red), the start (yellow) and the goal (cyan)."""
    pal = np.zeros((256, 3), np.uint8)
    for k, c in TOP_COLOURS.items():
        pal[k] = c
    img = pal[world.terrain].copy()
    img[world.hazard] = (120, 20, 20)
    img = np.ascontiguousarray(img[::-1])
    n = world.size

    def px(x: float, y: float) -> tuple[int, int]:
        j = (x - world.origin[0]) / world.resolution
        i = (y - world.origin[1]) / world.resolution
        return int(round(j)), int(round(n - 1 - i))

    if track is not None and len(track) > 1:
        pts = np.array([px(x, y) for x, y in track[:, 1:3]], np.int32)
        cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, (230, 30, 30), 2, cv2.LINE_AA)
    if scen is not None:
        for pose, colour in ((scen.start, (255, 230, 0)), (scen.goal, (0, 230, 255))):
            cv2.circle(img, px(pose[0], pose[1]), 6, colour, -1, cv2.LINE_AA)
            cv2.circle(img, px(pose[0], pose[1]), 6, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def _map_panel(nav: Navigator, snap: Snapshot, size: int) -> np.ndarray:
    """The map around the vehicle (40 m a side), north up, RGB, `size` pixels square."""
    bgr = grid_image(nav.grid, snap.pose, snap.global_path, snap.local)
    h = bgr.shape[0]
    ix, iy = nav.grid.world_to_cells(np.array([snap.pose[:2]]))[0]
    r = int(20.0 / nav.grid.cell_size)
    cx, cy = int(ix), h - 1 - int(iy)
    pad = cv2.copyMakeBorder(bgr, r, r, r, r, cv2.BORDER_CONSTANT, value=(128, 128, 128))
    crop = pad[cy : cy + 2 * r, cx : cx + 2 * r]
    return cv2.cvtColor(
        cv2.resize(crop, (size, size), interpolation=cv2.INTER_NEAREST), cv2.COLOR_BGR2RGB
    )


def animation_frame(nav: Navigator, snap: Snapshot, height: int = 240) -> np.ndarray:
    """The camera view (numbered masks, drivable area tinted) beside the map, RGB."""
    rgb = snap.frame.rgb
    view = annotate(rgb, snap.segmentation.regions) if snap.segmentation is not None else rgb.copy()
    tint = view.copy()
    tint[snap.drivable] = (0.5 * tint[snap.drivable] + 0.5 * np.array([40, 120, 255])).astype(
        np.uint8
    )
    w = int(round(rgb.shape[1] * height / rgb.shape[0]))
    left = cv2.resize(tint, (w, height), interpolation=cv2.INTER_AREA)
    label = f"t {snap.t:5.1f} s" + ("  asked the reasoner" if snap.asked else "")
    cv2.putText(left, label, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(
        left, label, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA
    )
    return np.hstack([left, _map_panel(nav, snap, height)])


class Animation:
    """Collects animation frames as they happen (the map as it was then), at most `max_frames`:
    past that every other frame is dropped and only every other snapshot kept from then on, so
    a long run's memory stays bounded."""

    def __init__(self, max_frames: int = 240, height: int = 240):
        self.max_frames, self.height = max_frames, height
        self.frames: list[Image.Image] = []
        self.every = 1
        self._seen = 0

    def __call__(self, nav: Navigator, snap: Snapshot) -> None:
        self._seen += 1
        if (self._seen - 1) % self.every:
            return
        self.frames.append(Image.fromarray(animation_frame(nav, snap, self.height)))
        if len(self.frames) > self.max_frames:
            self.frames = self.frames[::2]
            self.every *= 2


def write_outputs(
    nav: Navigator, result: RunResult, out: Path, animation_frames: Animation | None = None
) -> DemoOutputs:
    """Writes world.png, grid.png, animation.gif and metrics.json into `out`."""
    out.mkdir(parents=True, exist_ok=True)
    world_png, grid_png = out / "world.png", out / "grid.png"
    img = world_image(nav.world, result.track, nav.scenario)
    if not cv2.imwrite(str(world_png), cv2.cvtColor(img, cv2.COLOR_RGB2BGR)):
        raise OSError(f"out: could not write {world_png}")
    grid = grid_image(nav.grid, nav.state.pose, nav.global_path, None)
    flip = nav.grid.height - 1
    for local in nav.local_history:
        if len(local) > 1:
            cells = nav.grid.world_to_cells(np.ascontiguousarray(local[:, :2]))
            pts = np.column_stack([cells[:, 0], flip - cells[:, 1]]).astype(np.int32)
            cv2.polylines(grid, [pts.reshape(-1, 1, 2)], False, (0, 160, 0), 1, cv2.LINE_AA)
    if len(result.track) > 1:
        cells = nav.grid.world_to_cells(np.ascontiguousarray(result.track[:, 1:3]))
        pts = np.column_stack([cells[:, 0], flip - cells[:, 1]]).astype(np.int32)
        cv2.polylines(grid, [pts.reshape(-1, 1, 2)], False, (0, 0, 230), 1, cv2.LINE_AA)
    if not cv2.imwrite(str(grid_png), grid):
        raise OSError(f"out: could not write {grid_png}")
    animation = out / "animation.gif"
    frames = animation_frames.frames if animation_frames is not None else []
    if frames:
        every = max(1, nav.record_every) * (animation_frames.every if animation_frames else 1)
        step_s = nav.config.dt * nav.config.perception_every * every
        frames[0].save(
            animation,
            save_all=True,
            append_images=frames[1:],
            duration=int(round(1000 * step_s)),
            loop=0,
            optimize=False,
        )
    metrics = out / "metrics.json"
    tmp = metrics.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result.metrics(), indent=2) + "\n")
    tmp.replace(metrics)
    return DemoOutputs(result, world_png, grid_png, animation, metrics)


def run_demo(
    out: Path | str = "out/demo",
    scenario_name: str = "trail-north",
    reasoner: str = "oracle",
    segmenter: str = "classical",
    seed: int = 0,
    record_every: int = 2,
    config: NavConfig | None = None,
    on_step: Callable[[Navigator], None] | None = None,
    bag: Path | str | None = None,
    bag_storage: str = "sqlite3",
) -> DemoOutputs:
    """Runs `scenario_name` in the world of `seed` and writes the outputs into `out`; with
    `bag`, also records every perception tick as a ROS 2 bag there (`offroad.ros.export`)."""
    world, scen = build(scenario_name, seed)
    animation = Animation()

    def navigator(on_snapshot: Callable[[NavStack, Snapshot], None], every: int) -> Navigator:
        return Navigator(
            world,
            scen,
            make_segmenter(segmenter),
            make_reasoner(reasoner),
            config=config,
            seed=seed,
            record_every=every,
            on_snapshot=on_snapshot,
        )

    if bag is None:
        nav = navigator(animation, record_every)  # type: ignore[arg-type]
        result = nav.run(on_step)
        return write_outputs(nav, result, Path(out), animation)
    from offroad.ros.export import SimRecorder

    animation.every = max(1, record_every)  # every tick is recorded, every n-th animated
    with SimRecorder(bag, bag_storage) as recorder:

        def both(nav: NavStack, snap: Snapshot) -> None:
            recorder.on_snapshot(nav, snap)
            animation(nav, snap)  # type: ignore[arg-type]

        nav = navigator(both, 1)
        result = nav.run(on_step)
    return write_outputs(nav, result, Path(out), animation)


__all__ = [
    "Animation",
    "DemoOutputs",
    "animation_frame",
    "run_demo",
    "world_image",
    "write_outputs",
]
