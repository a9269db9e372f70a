"""What the commands print, built from the library's results: the rich tables and the report
lines, one function per table or group of lines, so that the commands only parse, call and
print. (The benchmarks' own tables live beside them in `offroad.bench`.)"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from rich.table import Table
from rich.text import Text

if TYPE_CHECKING:
    from offroad.bench.reach import RunSummary
    from offroad.demo import DemoOutputs
    from offroad.eval import datasets
    from offroad.eval import seg as eval_seg
    from offroad.eval.movingai import MapResult
    from offroad.eval.segmentation import Bounds
    from offroad.example import ExampleResult
    from offroad.label import LabelSession
    from offroad.perception import Segmentation
    from offroad.ros.run import BagRun
    from offroad.vlm import Answer

DEMO_METRICS = (
    "reached",
    "reason",
    "sim_time_s",
    "wall_time_s",
    "distance_m",
    "perception_ticks",
    "reasoner_calls",
    "hazard_cells",
    "faults",
    "peak_rss_mb",
)


def demo(scenario: str, metrics: Mapping[str, object]) -> Table:
    """The demo's metrics (`RunResult.metrics()`) and the mean / max time of each stage."""
    t = Table(title=f"offroad demo: {scenario}, reasoner {metrics['reasoner']}")
    t.add_column("metric")
    t.add_column("value", justify="right")
    for key in DEMO_METRICS:
        t.add_row(key, str(metrics[key]))
    stages = metrics["stages"]
    assert isinstance(stages, dict)
    for k, v in stages.items():
        t.add_row(f"{k} (mean / max ms)", f"{v['mean_ms']:.1f} / {v['max_ms']:.1f}")
    return t


def demo_files(outputs: DemoOutputs, bag: Path | None, rerun: Path | None = None) -> list[str]:
    """The files the demo wrote (the animations with their sizes), the bag if it recorded one
    and the Rerun recording if it saved one."""
    paths = [outputs.world_png, outputs.grid_png, outputs.animation, outputs.video]
    lines = []
    for path in (*paths, outputs.metrics):
        if path is None or not path.exists():
            continue
        size = f" ({path.stat().st_size / 1e6:.1f} MB)" if path.suffix in (".gif", ".mp4") else ""
        lines.append(f"wrote {path}{size}")
    if bag is not None:
        lines.append(f"wrote the ROS 2 bag {bag}")
    if rerun is not None:
        lines.append(f"wrote the Rerun recording {rerun} (open it with: rerun {rerun})")
    return lines


def example_voxelize(result: ExampleResult) -> Table:
    """The worked example's voxelisation report."""
    r = result.report
    t = Table(title=f"voxelize: {result.n_points:,} points")
    t.add_column("field")
    t.add_column("value", justify="right")
    for field in ("points_used", "dropped_outside", "dropped_nonfinite", "cells_observed"):
        t.add_row(field, f"{getattr(r, field):,}")
    t.add_row("changed_cells", f"{len(r.changed_cells):,} cells")
    return t


def example_plans(result: ExampleResult) -> list[str]:
    """The worked example's D* Lite path and Hybrid A* trajectory, or why there is none."""
    gx, gy = result.goal
    if result.path is None or result.local is None:
        return [f"no path to the goal ({gx:.1f}, {gy:.1f}): {result.no_path}"]
    p, local = result.path, result.local
    lx, ly, lh = local.goal
    return [
        f"D* Lite: {len(p.cells)} cells, {p.cost:.1f} m to the goal ({gx:.1f}, {gy:.1f}), "
        f"{p.expanded:,} expanded",
        f"Hybrid A*: {len(local.trajectory)} poses, {local.length:.1f} m to the local goal "
        f"({lx:.1f}, {ly:.1f}, {math.degrees(lh):.0f} deg) in "
        f"{1e3 * local.stats.seconds:.1f} ms, {local.stats.expansions:,} expansions",
    ]


def segmentation_line(result: Segmentation, width: int, height: int, segmenter: str) -> str:
    """How many masks a frame gave, their ids and the prompts."""
    r = result.regions
    return (
        f"{len(r)} masks (ids {r.ids[0] if len(r) else '-'}..{r.ids[-1] if len(r) else '-'}) "
        f"on a {width} x {height} image from {len(result.prompts)} prompts, segmenter {segmenter}"
    )


def stages(seconds: Mapping[str, float]) -> Table:
    """Milliseconds per stage, and their total."""
    t = Table(title="stages")
    t.add_column("stage")
    t.add_column("ms", justify="right")
    for stage, s in seconds.items():
        t.add_row(stage, f"{1e3 * s:.1f}")
    t.add_row("total", f"{1e3 * sum(seconds.values()):.1f}")
    return t


def answer_lines(answer: Answer, reasoner: str, drivable: Path, overlay: Path) -> list[str]:
    """The reasoner's choice (ids, failures, time, retries), its reply and the drivable share
    of the image written to `drivable` and `overlay`."""
    return [
        f"reasoner {answer.model or reasoner}: ids {answer.ids}"
        + (f", dropped {answer.dropped}" if answer.dropped else "")
        + (f", FAILED: {answer.failure}" if answer.failure else "")
        + f", {1e3 * answer.latency:.0f} ms, {answer.retries} retries"
        + (", from the cache" if answer.cache else ""),
        f"reply: {answer.raw[:300]}",
        f"drivable: {100 * answer.mask.mean():.1f}% of the image; wrote {drivable}, {overlay}",
    ]


def bounds(segmenter: str, root: Path, rows: Mapping[str, list[Bounds]]) -> Table:
    """The segmentation's upper bounds per dataset (`offroad.eval.segmentation.evaluate`): one
    row per level where the masks come at two (the fine masks alone, then fine and coarse)."""
    from offroad.eval import segmentation as ev

    # Titles naming a user's folder are plain text: a '[' in a path is not rich markup.
    t = Table(title=Text(f"segmentation upper bounds ({segmenter}, {root})"))
    for col in (
        "dataset",
        "level",
        "frames",
        "single mask",
        "best 3",
        "any union",
        "masks / frame",
        "max masks",
    ):
        t.add_column(col, justify="left" if col in ("dataset", "level") else "right")
    for name, frames in rows.items():
        levels: list[tuple[str, list[Bounds]]] = [("all", frames)]
        fine = [r.fine for r in frames if r.fine is not None]
        if frames and len(fine) == len(frames):
            levels = [("fine", fine), ("fine+coarse", frames)]
        for n, (level, got) in enumerate(levels):
            m = ev.mean(got)
            t.add_row(
                name if n == 0 else "",
                level,
                str(len(got)),
                f"{m.single:.3f}",
                f"{m.best3:.3f}",
                f"{m.any_union:.3f}",
                f"{sum(r.masks for r in got) / max(1, len(got)):.1f}",
                str(max((r.masks for r in got), default=0)),
            )
    return t


def dataset_summary(dataset: str, root: Path, m: datasets.Summary) -> Table:
    """What a dataset holds: frames, sizes and the drivable fraction."""
    t = Table(title=Text(f"{dataset}: {root}"))
    for col in ("frames", "sizes (w x h: frames)", "drivable mean", "min", "max"):
        t.add_column(col, justify="right")
    sizes = ", ".join(f"{w} x {h}: {n}" for (w, h), n in sorted(m.sizes.items()))
    t.add_row(
        str(m.frames),
        sizes,
        f"{m.drivable_mean:.3f}",
        f"{m.drivable_min:.3f}",
        f"{m.drivable_max:.3f}",
    )
    return t


def seg_summary(dataset: str, reasoner: str, summary: eval_seg.Summary) -> Table:
    """An `eval seg` run's summary row."""
    from offroad.eval import seg as ev

    t = Table(title=f"eval seg: {dataset}, {reasoner}, {summary.label}")
    for col in ev.SUMMARY_HEADER:
        t.add_column(col, justify="right")
    t.add_row(*ev.summary_cells(summary))
    return t


def text_table(title: str, header: Sequence[str], rows: Sequence[Sequence[str]]) -> Table:
    """A table of the prompt study's cells: the model and prompt columns to the left, numbers
    to the right."""
    t = Table(title=title)
    for col in header:
        t.add_column(col, justify="left" if col in ("model", "best prompt") else "right")
    for r in rows:
        t.add_row(*r)
    return t


def reach_plan(runs: int, workers: int | None, ray: str | None) -> str:
    """How many runs `bench reach` makes, and where."""
    if ray:
        where = f"on Ray ({ray})"
    else:
        where = "in this process" if workers == 1 else f"in {workers or 'all'} processes"
    return f"{runs} runs {where}"


def reach_run(s: RunSummary) -> str:
    """One finished run of `bench reach`."""
    return (
        f"{s.scenario} {s.reasoner} seed {s.seed}: "
        f"{'reached' if s.reached else s.reason} in {s.sim_time:.1f} s "
        f"(wall {s.wall_time:.1f} s)"
    )


def movingai(root: Path, results: Sequence[MapResult]) -> Table:
    """D* Lite on each MovingAI map: scenarios matched, the largest error and the times."""
    from offroad.eval.movingai import TOLERANCE

    t = Table(title=Text(f"D* Lite on MovingAI scenarios ({root}), tolerance {TOLERANCE:g}"))
    for col in ("map", "size", "matched", "max error", "total s", "mean ms", "max ms"):
        t.add_column(col, justify="left" if col == "map" else "right")
    t.add_column("expanded\nper scenario", justify="right")
    for r in results:
        t.add_row(
            r.name,
            f"{r.width} x {r.height}",
            f"{r.matched} / {r.total}",
            f"{r.max_error:.1e}",
            f"{r.seconds:.2f}",
            f"{1e3 * r.seconds / max(1, r.total):.2f}",
            f"{r.max_ms:.1f}",
            f"{r.expanded / max(1, r.total):,.0f}",
        )
    return t


def movingai_matched(results: Sequence[MapResult]) -> str:
    """How many of all the scenarios D* Lite matched."""
    matched = sum(r.matched for r in results)
    total = sum(r.total for r in results)
    return f"{matched} / {total} scenarios matched the optimal length"


def movingai_missed(results: Sequence[MapResult], most: int = 10) -> list[str]:
    """The first `most` scenarios whose optimal length D* Lite missed."""
    missed = [(r.name, s, cost) for r in results for s, cost in r.mismatches]
    return [
        f"missed: {name} {s.start} -> {s.goal}: {cost} vs {s.optimal}"
        for name, s, cost in missed[:most]
    ]


def bag_topics(bag: Path, rows: Sequence[tuple[str, str, int]]) -> Table:
    """A bag's topics, their types and message counts (`offroad.ros.bag.topic_table`)."""
    t = Table(title=str(bag))
    for col in ("topic", "type", "messages"):
        t.add_column(col, justify="right" if col == "messages" else "left")
    for topic, kind, n in rows:
        t.add_row(topic, kind, str(n))
    return t


def bag_run(result: BagRun, storage: str) -> str:
    """A bag run: frames, time, reasoner calls, the faults by kind and the bag written."""
    from offroad.stack import fault_counts

    stack = result.stack
    assert stack is not None
    kinds = fault_counts(stack.faults)
    return (
        f"{result.frames} frames in {result.seconds:.1f} s; {stack.reasoner_calls} reasoner "
        f"calls; faults {kinds or 'none'}; wrote {result.out} ({storage})"
    )


def label_folder(session: LabelSession, directory: Path, segmenter: str) -> str:
    """The labelling session's folder: images, how many are labelled, where masks go."""
    done = sum(session.labelled_all())
    return (
        f"{len(session)} images in {directory}, {done} labelled; masks go to "
        f"{session.masks_dir}; segmenter {segmenter}"
    )
