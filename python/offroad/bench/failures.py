"""The failure report of `offroad bench reach`: for every run that did not reach its goal, why
it ended, where the vehicle stopped, the last global path and local trajectory, what the last
Hybrid A* searches reported, a class for the failure, and one picture (the world as it is and
the map as the vehicle saw it, around where it stopped, with the track, the plans and the
footprint). A user sees why a run failed without a debugger: `failures.md` and
`failures/SCENARIO-REASONER-SEED.png` beside the table."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from offroad.files import write_atomic
from offroad.stack import fault_counts

if TYPE_CHECKING:
    from offroad.navigation import Navigator, RunResult

# How much of the world the picture shows around where the vehicle stopped, and its scale.
PICTURE_HALF = 20.0  # metres
PICTURE_SCALE = 6  # pixels per metre


@dataclass(frozen=True)
class Failure:
    """One failed run, as the report shows it (picklable: a worker makes it)."""

    scenario: str
    reasoner: str
    seed: int
    reason: str  # the run's end reason
    kind: str  # the failure's class (see `classify`)
    t: float  # simulated seconds when it ended
    pose: tuple[float, float, float]  # where the vehicle stopped (rear axle, map frame)
    final_distance: float  # metres from the goal
    faults: dict[str, int]
    recoveries: dict[str, int]
    searches: list[dict[str, object]]  # the last Hybrid A* searches, oldest first
    global_path: list[tuple[float, float]]  # the last global path, metres (every 5th cell)
    trajectory: list[tuple[float, float, float, float]]  # the last local trajectory
    picture: bytes = field(repr=False, default=b"")  # PNG

    @property
    def name(self) -> str:
        """The file name stem of its picture: scenario, reasoner and seed."""
        safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in self.reasoner)
        return f"{self.scenario}-{safe}-{self.seed}"


def classify(reason: str, searches: Sequence[dict[str, object]], faults: dict[str, int]) -> str:
    """A failure's class: how the run ended (`collision`, `left the world`, `stalled`, `no
    progress`, `time limit`) and, where it stalled, what the last searches said: `no global
    path`, a Hybrid A* outcome (`budget_exhausted`, `unreachable`, `start_in_collision`,
    `goal_in_collision`), `perception` (the reasoner kept failing), or `plans found` (the
    planners had plans the vehicle did not make headway on)."""
    if reason.startswith("hit a hazard"):
        return "collision"
    if reason == "left the world":
        return "left the world"
    if reason.startswith("did not move"):
        end = "stalled"
    elif reason.startswith("no nearer"):
        end = "no progress"
    else:
        end = "time limit"
    recent = searches[-6:]
    failed = Counter(str(s["outcome"]) for s in recent if s["outcome"] != "found")
    if not recent and faults.get("no global path"):
        cause = "no global path"
    elif failed and sum(failed.values()) * 2 >= len(recent):
        cause = failed.most_common(1)[0][0]
    elif faults.get("reasoner", 0) > faults.get("no local plan", 0):
        cause = "perception"
    elif faults.get("no global path"):
        cause = "no global path"
    else:
        cause = "plans found"
    return f"{end}: {cause}"


def diagnose(nav: Navigator, result: RunResult) -> Failure:
    """The failure report of a `Navigator` run that did not reach its goal (`result` is its
    `RunResult`), with its picture."""
    searches = [s.__dict__ for s in result.searches]
    faults = fault_counts(result.faults)
    path: list[tuple[float, float]] = []
    if result.global_path is not None and len(result.global_path):
        cells = result.global_path[::5]
        xy = nav.grid.cells_to_world(np.ascontiguousarray(cells, dtype=np.int64))
        path = [(round(float(x), 2), round(float(y), 2)) for x, y in xy]
    traj: list[tuple[float, float, float, float]] = []
    if result.trajectory is not None:
        traj = [tuple(round(float(v), 3) for v in row) for row in result.trajectory]  # type: ignore[misc]
    return Failure(
        scenario=result.scenario,
        reasoner=result.reasoner,
        seed=result.seed,
        reason=result.reason,
        kind=classify(result.reason, searches, faults),
        t=round(result.sim_time, 2),
        pose=tuple(round(float(v), 3) for v in result.final_pose),  # type: ignore[arg-type]
        final_distance=round(result.final_distance, 2),
        faults=faults,
        recoveries=dict(result.recoveries),
        searches=searches,
        global_path=path,
        trajectory=traj,
        picture=picture(nav, result),
    )


def picture(nav: Navigator, result: RunResult) -> bytes:
    """PNG: left, the world around where the vehicle stopped (surfaces, hazards dark red);
    right, the vehicle's map of the same square (free light, occupied dark, unknown grey);
    both with the driven track (red), the last global path (blue), the last local trajectory
    (green) and the vehicle's footprint (yellow), north up."""
    from offroad.demo import world_image
    from offroad.example import grid_image
    from offroad.vehicle import footprint_at

    world, grid = nav.world, nav.grid
    centre = result.final_pose[:2]
    panels = []
    truth = world_image(world)
    panels.append(_panel(truth, world.origin, world.resolution, centre))
    belief = cv2.cvtColor(grid_image(grid), cv2.COLOR_BGR2RGB)
    panels.append(_panel(belief, grid.origin, grid.cell_size, centre))
    v = nav.vehicle
    corners = np.array(
        [
            (-v.rear_overhang, -v.width / 2),
            (v.length - v.rear_overhang, -v.width / 2),
            (v.length - v.rear_overhang, v.width / 2),
            (-v.rear_overhang, v.width / 2),
        ]
    )
    footprint = footprint_at(result.final_pose, corners)
    path = None
    if result.global_path is not None and len(result.global_path):
        path = grid.cells_to_world(np.ascontiguousarray(result.global_path, dtype=np.int64))
    out = []
    for img, to_px in panels:
        _line(img, to_px, result.track[:, 1:3], (230, 30, 30), 2)
        if path is not None:
            _line(img, to_px, path, (40, 90, 230), 2)
        if result.trajectory is not None:
            _line(img, to_px, result.trajectory[:, :2], (0, 170, 0), 2)
        cv2.polylines(img, [to_px(footprint).reshape(-1, 1, 2)], True, (255, 220, 0), 2)
        out.append(img)
    gap = np.full((out[0].shape[0], 6, 3), 255, np.uint8)
    image = np.hstack([out[0], gap, out[1]])
    caption = f"{result.scenario} {result.reasoner} seed {result.seed}: {result.reason}"
    band = np.full((28, image.shape[1], 3), 255, np.uint8)
    cv2.putText(band, caption, (6, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    ok, png = cv2.imencode(".png", cv2.cvtColor(np.vstack([band, image]), cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("could not encode the failure picture")
    return png.tobytes()


ToPixels = Callable[[np.ndarray], np.ndarray]


def _panel(
    image: np.ndarray, origin: tuple[float, float], res: float, centre: tuple[float, float]
) -> tuple[np.ndarray, ToPixels]:
    """The square of `image` (north up, RGB, cells of `res` metres, corner at `origin`) within
    `PICTURE_HALF` of `centre`, scaled to `PICTURE_SCALE` pixels a metre, and the function that
    maps (N, 2) metres to its (N, 2) int32 pixels."""
    n_rows = image.shape[0]
    half = int(math.ceil(PICTURE_HALF / res))
    cj = int(math.floor((centre[0] - origin[0]) / res))
    ci = n_rows - 1 - int(math.floor((centre[1] - origin[1]) / res))
    pad = cv2.copyMakeBorder(image, half, half, half, half, cv2.BORDER_CONSTANT, value=(90,) * 3)
    crop = pad[ci : ci + 2 * half, cj : cj + 2 * half]
    k = PICTURE_SCALE * res
    size = int(round(2 * half * k))
    big = cv2.resize(crop, (size, size), interpolation=cv2.INTER_NEAREST)
    j0, i0 = cj - half, ci - half

    def to_px(xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, float).reshape(-1, 2)
        j = (xy[:, 0] - origin[0]) / res - j0
        i = (n_rows - (xy[:, 1] - origin[1]) / res) - i0
        return np.round(np.column_stack([j, i]) * k).astype(np.int32)

    return np.ascontiguousarray(big), to_px


def _line(img: np.ndarray, to_px: ToPixels, xy: np.ndarray, colour: tuple, width: int) -> None:
    if xy is None or len(xy) < 2:
        return
    pts = to_px(xy)
    cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, colour, width, cv2.LINE_AA)


def markdown(failures: Sequence[Failure]) -> str:
    """The report: a count per class, then one section per failed run."""
    if not failures:
        return "# Failed runs\n\nNone: every run reached its goal.\n"
    lines = ["# Failed runs", "", "| class | runs |", "|---|---|"]
    for kind, n in Counter(f.kind for f in failures).most_common():
        lines.append(f"| {kind} | {n} |")
    for f in failures:
        x, y, h = f.pose
        lines += [
            "",
            f"## {f.scenario}, {f.reasoner}, seed {f.seed}: {f.kind}",
            "",
            f"![{f.name}](failures/{f.name}.png)",
            "",
            f"- ended: {f.reason}, at t = {f.t:g} s",
            f"- stopped at ({x:.2f}, {y:.2f}), heading {math.degrees(h):.0f} deg, "
            f"{f.final_distance:.1f} m from the goal",
            f"- faults: {_counts(f.faults)}; recoveries: {_counts(f.recoveries)}",
            f"- last global path: {len(f.global_path)} points"
            + (f", from {f.global_path[0]} to {f.global_path[-1]}" if f.global_path else ""),
            f"- last local trajectory: {len(f.trajectory)} rows",
            "- last Hybrid A* searches (t, planner, outcome, expansions, ms):",
        ]
        for s in f.searches:
            lines.append(
                f"  - {s['t']:g} s {s['planner']}: {s['outcome']}, {s['expansions']} "
                f"expansions, {1e3 * float(s['seconds']):.0f} ms"  # type: ignore[arg-type]
            )
    return "\n".join(lines) + "\n"


def _counts(d: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in d.items()) or "none"


def write(failures: Sequence[Failure], out: Path) -> Path:
    """`failures.md` and one picture per failed run in `out/failures/`; returns the report."""
    folder = out / "failures"
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.png"):
        old.unlink()  # a rerun's report shows only its own failures
    for f in failures:
        write_atomic(folder / f"{f.name}.png", f.picture)
    report = out / "failures.md"
    write_atomic(report, markdown(failures).encode())
    return report
