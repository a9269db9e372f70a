"""The `offroad` command line: the closed-loop demo, the worked example, evaluations and the
benchmarks."""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from enum import Enum
from pathlib import Path
from typing import Annotated, TypeVar

import typer
from rich.console import Console
from rich.table import Table

app = typer.Typer(help="offroad: zero-shot off-road navigation.", no_args_is_help=True)
bench_app = typer.Typer(
    help="Benchmarks: the Rust core against baselines and against known optima.",
    no_args_is_help=True,
)
app.add_typer(bench_app, name="bench")
eval_app = typer.Typer(
    help="Evaluations on real data (../shared/data by default).", no_args_is_help=True
)
app.add_typer(eval_app, name="eval")
# Piped or captured output gets room for the whole table instead of the 80-column default.
console = Console(width=None if sys.stdout.isatty() else 110)
R = TypeVar("R")


class CloudChoice(str, Enum):
    """Which clouds `bench voxelize` runs."""

    camera = "camera"
    uniform = "uniform"
    both = "both"


class DtypeChoice(str, Enum):
    """Which point dtypes `bench voxelize` runs."""

    float32 = "float32"
    float64 = "float64"
    both = "both"


def _timing_table(bench: object, repeats: int) -> None:
    """Runs a timing bench module (`run`, `table`, `verdicts`) and prints its table and verdicts."""
    rows = bench.run(repeats)  # type: ignore[attr-defined]
    console.print(bench.table(rows))  # type: ignore[attr-defined]
    for line in bench.verdicts(rows):  # type: ignore[attr-defined]
        console.print(line, highlight=False)


@app.command()
def demo(
    out: Annotated[
        Path, typer.Option(help="Folder for the pictures, animation and metrics.")
    ] = Path("out/demo"),
    scenario: Annotated[
        str, typer.Option(help="trail-north, trail-east, ditch, bypass-north or short.")
    ] = "trail-north",
    reasoner: Annotated[
        str, typer.Option(help="'oracle', 'heuristic', 'openai:MODEL[@BASE_URL]', or a chain.")
    ] = "oracle",
    segmenter: Annotated[
        str, typer.Option(help="'classical' or 'sam2:CHECKPOINT[:CONFIG]'.")
    ] = "classical",
    seed: Annotated[int, typer.Option(min=0, help="Seed of the world and the sensor noise.")] = 0,
    bag: Annotated[
        Path | None,
        typer.Option(help="Also record the run as a ROS 2 bag in this (new) folder."),
    ] = None,
    bag_storage: Annotated[str, typer.Option(help="The bag's storage: sqlite3 or mcap.")] = (
        "sqlite3"
    ),
) -> None:
    """Drive the simulated vehicle from a scenario's start to its goal with the whole stack
    (segmentation, reasoner, mapping, D* Lite, Hybrid A*, Stanley + PID) and write the world,
    the grid, an animation and the metrics; with --bag, a ROS 2 bag of the camera, the cloud,
    the odometry and the stack's outputs."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from offroad.demo import run_demo
    from offroad.navigation import Navigator

    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        console=console,
    ) as progress:
        task = progress.add_task(scenario, total=None, status="")
        start: list[float] = []

        def on_step(nav: Navigator) -> None:
            if nav.steps % 20:
                return
            d = nav.goal_distance()
            if not start:
                start.append(d)
            progress.update(
                task,
                total=start[0],
                completed=max(0.0, start[0] - d),
                status=f"t {nav.t:5.1f} s  {d:5.1f} m to go  {nav.reasoner_calls} reasoner calls",
            )

        try:
            outputs = run_demo(
                out,
                scenario,
                reasoner,
                segmenter,
                seed,
                on_step=on_step,
                bag=bag,
                bag_storage=bag_storage,
            )
        except ValueError as e:
            console.print(f"error: {e}", markup=False, highlight=False)
            raise typer.Exit(2) from None
    m = outputs.result.metrics()
    t = Table(title=f"offroad demo: {scenario}, reasoner {m['reasoner']}")
    t.add_column("metric")
    t.add_column("value", justify="right")
    for key in (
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
    ):
        t.add_row(key, str(m[key]))
    stages = m["stages"]
    assert isinstance(stages, dict)
    for k, v in stages.items():
        t.add_row(f"{k} (mean / max ms)", f"{v['mean_ms']:.1f} / {v['max_ms']:.1f}")
    console.print(t)
    for path in (outputs.world_png, outputs.grid_png, outputs.animation, outputs.metrics):
        console.print(f"wrote {path}", highlight=False)
    if bag is not None:
        console.print(f"wrote the ROS 2 bag {bag}", highlight=False)
    if not outputs.result.reached:
        raise typer.Exit(1)


@app.command()
def example(
    out: Annotated[Path, typer.Option(help="Folder for grid.png.")] = Path("out/example"),
    seed: Annotated[int, typer.Option(help="Seed of the scene and the sensor noise.")] = 0,
) -> None:
    """Simulate one labelled camera frame, voxelise it into a 600 x 600 grid, plan a D* Lite
    path and a Hybrid A* trajectory to the trail ahead, and write them as a PNG."""
    from offroad.example import run_example

    result = run_example(out, seed)
    r = result.report
    t = Table(title=f"voxelize: {result.n_points:,} points")
    t.add_column("field")
    t.add_column("value", justify="right")
    for field in ("points_used", "dropped_outside", "dropped_nonfinite", "cells_observed"):
        t.add_row(field, f"{getattr(r, field):,}")
    t.add_row("changed_cells", f"{len(r.changed_cells):,} cells")
    console.print(t)
    gx, gy = result.goal
    if result.path is None or result.local is None:
        console.print(
            f"no path to the goal ({gx:.1f}, {gy:.1f}): {result.no_path}", highlight=False
        )
    else:
        p, local = result.path, result.local
        console.print(
            f"D* Lite: {len(p.cells)} cells, {p.cost:.1f} m to the goal ({gx:.1f}, {gy:.1f}), "
            f"{p.expanded:,} expanded",
            highlight=False,
        )
        lx, ly, lh = local.goal
        console.print(
            f"Hybrid A*: {len(local.trajectory)} poses, {local.length:.1f} m to the local goal "
            f"({lx:.1f}, {ly:.1f}, {math.degrees(lh):.0f} deg) in "
            f"{1e3 * local.stats.seconds:.1f} ms, {local.stats.expansions:,} expansions",
            highlight=False,
        )
    console.print(f"grid image: {result.png}")


@app.command()
def segment(
    image: Annotated[Path, typer.Argument(help="A photo (any format OpenCV reads).")],
    segmenter: Annotated[
        str, typer.Option(help="'classical' or 'sam2:CHECKPOINT[:CONFIG]'.")
    ] = "classical",
    out: Annotated[Path, typer.Option(help="Folder for the outputs.")] = Path("out/segment"),
    reasoner: Annotated[
        str | None,
        typer.Option(help="'heuristic', 'openai:MODEL[@BASE_URL]', or a chain 'A,B'."),
    ] = None,
    prompt: Annotated[
        str, typer.Option(help="DESIGN-KIND-FORMAT, e.g. general-snp-annotated.")
    ] = "specific-mnp-collage",
    task: Annotated[str, typer.Option(help="'drivable area' or 'open trail'.")] = "drivable area",
) -> None:
    """Segment a photo from the prompt grid, number the masks, and write annotated.png,
    collage.png and masks.npz (masks (K, H, W) bool, ids (K,), anchors (K, 2)); with
    --reasoner, also ask which masks are drivable and write drivable.png and
    drivable_overlay.png."""
    import cv2
    import numpy as np

    from offroad.eval.datasets import read_rgb
    from offroad.perception import make_segmenter, segment_frame

    try:
        rgb = read_rgb(image)
        seg = make_segmenter(segmenter)
    except (ValueError, TypeError, ImportError) as e:
        console.print(str(e), markup=False, highlight=False)
        raise typer.Exit(2) from None
    result = segment_frame(seg, rgb)
    out.mkdir(parents=True, exist_ok=True)
    for name, picture in (("annotated.png", result.annotated), ("collage.png", result.collage)):
        if not cv2.imwrite(str(out / name), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR)):
            console.print(f"out: could not write {out / name}", highlight=False)
            raise typer.Exit(2)
    r = result.regions
    np.savez_compressed(out / "masks.npz", masks=r.masks, ids=r.ids, anchors=r.anchors)
    h, w = rgb.shape[:2]
    console.print(
        f"{len(r)} masks (ids {r.ids[0] if len(r) else '-'}..{r.ids[-1] if len(r) else '-'}) "
        f"on a {w} x {h} image from {len(result.prompts)} prompts, segmenter {seg.name}",
        highlight=False,
    )
    t = Table(title="stages")
    t.add_column("stage")
    t.add_column("ms", justify="right")
    for stage, seconds in result.seconds.items():
        t.add_row(stage, f"{1e3 * seconds:.1f}")
    t.add_row("total", f"{1e3 * sum(result.seconds.values()):.1f}")
    console.print(t)
    console.print(
        f"wrote {out / 'annotated.png'}, {out / 'collage.png'}, {out / 'masks.npz'}",
        highlight=False,
    )
    if reasoner is None:
        return
    from offroad.vlm import ask, make_reasoner

    try:
        thinker = make_reasoner(reasoner)
        answer = ask(thinker, rgb, result, prompt, task=task)
    except (ValueError, TypeError, ImportError) as e:
        console.print(str(e), markup=False, highlight=False)
        raise typer.Exit(2) from None
    tint = rgb.copy()
    tint[answer.mask] = (0.5 * tint[answer.mask] + 0.5 * np.array([0, 255, 0])).astype(np.uint8)
    cv2.imwrite(str(out / "drivable.png"), answer.mask.astype(np.uint8) * 255)
    cv2.imwrite(str(out / "drivable_overlay.png"), cv2.cvtColor(tint, cv2.COLOR_RGB2BGR))
    console.print(
        f"reasoner {answer.model or thinker.name}: ids {answer.ids}"
        + (f", dropped {answer.dropped}" if answer.dropped else "")
        + (f", FAILED: {answer.failure}" if answer.failure else "")
        + f", {1e3 * answer.latency:.0f} ms, {answer.retries} retries"
        + (", from the cache" if answer.cache else ""),
        highlight=False,
    )
    console.print(f"reply: {answer.raw[:300]}", highlight=False)
    console.print(
        f"drivable: {100 * answer.mask.mean():.1f}% of the image; wrote "
        f"{out / 'drivable.png'}, {out / 'drivable_overlay.png'}",
        highlight=False,
    )


@eval_app.command("bounds")
def eval_bounds(
    segmenter: Annotated[
        str, typer.Option(help="'classical' or 'sam2:CHECKPOINT[:CONFIG]'.")
    ] = "classical",
    data: Annotated[Path | None, typer.Option(help="Folder with orfd/, rugd/, rellis3d/.")] = None,
) -> None:
    """Upper bounds on the drivable-area IoU a perfect reasoner could reach from the
    segmentation: best single mask, best union of at most 3, best union of any, per dataset."""
    from offroad.eval import datasets
    from offroad.eval import segmentation as ev
    from offroad.perception import make_segmenter

    root = data if data is not None else datasets.default_root()
    if not root.is_dir():
        console.print(f"no data under {root} (pass --data DIR)", highlight=False)
        raise typer.Exit(2)
    seg = make_segmenter(segmenter)
    t = Table(title=f"segmentation upper bounds ({seg.name}, {root})")
    for col in (
        "dataset",
        "frames",
        "single mask",
        "best 3",
        "any union",
        "masks / frame",
        "max masks",
    ):
        t.add_column(col, justify="left" if col == "dataset" else "right")
    for name, load in datasets.SHARED.items():
        if not (root / name).is_dir():
            continue
        rows = ev.evaluate(seg, load(root / name))
        m = ev.mean(rows)
        t.add_row(
            name,
            str(len(rows)),
            f"{m.single:.3f}",
            f"{m.best3:.3f}",
            f"{m.any_union:.3f}",
            f"{sum(r.masks for r in rows) / max(1, len(rows)):.1f}",
            str(max((r.masks for r in rows), default=0)),
        )
    console.print(t)


def _dataset_choice(dataset: str, root: Path | None) -> str:
    """The root the evaluation reads: `root`, or the dataset's copy under ../shared/data."""
    from offroad.eval import datasets

    if root is not None:
        return str(root.expanduser().resolve())
    if dataset == "generic":
        console.print("root: the generic dataset needs --root DIR", highlight=False)
        raise typer.Exit(2)
    return str(datasets.default_root() / dataset)


def _evaluate(what: str, evaluate: Callable[..., R], *args: object, **kwargs: object) -> R:
    """Runs an evaluation (`offroad.eval.seg.evaluate` or `...prompts.evaluate`) behind a rich
    progress bar, exiting 2 with the message for a bad argument."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    bar = Progress(
        "[bold]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=console,
    )
    task = bar.add_task(what, total=None)

    def on_start(total: int, done: int) -> None:
        bar.update(task, total=total, completed=done)
        if done:
            console.print(f"resuming: {done} of {total} already done", highlight=False)

    try:
        with bar:
            return evaluate(*args, on_start=on_start, on_row=lambda _: bar.advance(task), **kwargs)
    except (ValueError, TypeError, ImportError) as e:
        console.print(f"error: {e}", markup=False, highlight=False)
        raise typer.Exit(2) from None


DatasetOpt = Annotated[str, typer.Option(help="orfd, rugd, rellis3d or generic.")]
RootOpt = Annotated[
    Path | None, typer.Option(help="The dataset's folder [default: its copy in ../shared/data].")
]
DrivableOpt = Annotated[
    str | None,
    typer.Option(help="Drivable classes, comma-separated: RUGD names or RELLIS-3D ids."),
]
SegmenterOpt = Annotated[str, typer.Option(help="'classical' or 'sam2:CHECKPOINT[:CONFIG]'.")]
WorkersOpt = Annotated[
    int, typer.Option(min=1, help="Processes on this machine (1: in this process).")
]
RayOpt = Annotated[
    str | None,
    typer.Option(help="Run on a Ray cluster: its address, 'auto', or 'local' (pip offroad[ray])."),
]
FreshOpt = Annotated[bool, typer.Option(help="Start over instead of resuming OUT.")]
LimitOpt = Annotated[int | None, typer.Option(min=1, help="Only the first N images.")]


@eval_app.command("data")
def eval_data(dataset: DatasetOpt, root: RootOpt = None, drivable: DrivableOpt = None) -> None:
    """What a dataset holds: frames, image sizes and the drivable fraction of its ground
    truth."""
    from offroad.eval import datasets

    try:
        ds = datasets.open_dataset(
            dataset, _dataset_choice(dataset, root), drivable.split(",") if drivable else None
        )
        m = datasets.summarize(ds)
    except ValueError as e:
        console.print(str(e), markup=False, highlight=False)
        raise typer.Exit(2) from None
    t = Table(title=f"{dataset}: {ds.root}")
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
    console.print(t)


@eval_app.command("seg")
def eval_seg(
    dataset: DatasetOpt,
    root: RootOpt = None,
    drivable: DrivableOpt = None,
    segmenter: SegmenterOpt = "classical",
    reasoner: Annotated[
        str,
        typer.Option(
            help="'heuristic', 'oracle', 'best-union' (the upper bound: the best union of "
            "masks), 'openai:MODEL[@BASE_URL]' or a chain 'A,B'."
        ),
    ] = "heuristic",
    prompt: Annotated[str, typer.Option(help="DESIGN-KIND-FORMAT.")] = "specific-mnp-collage",
    task: Annotated[str, typer.Option(help="'drivable area' or 'open trail'.")] = "drivable area",
    best_of: Annotated[
        int, typer.Option(min=1, help="Ask N times per image and keep the best (best-of-N).")
    ] = 1,
    save_masks: Annotated[
        Path | None, typer.Option(help="Folder for the predicted masks (NAME.png).")
    ] = None,
    out: Annotated[Path | None, typer.Option(help="[default: out/eval-seg/DATASET]")] = None,
    workers: WorkersOpt = 1,
    ray: RayOpt = None,
    fresh: FreshOpt = False,
    limit: LimitOpt = None,
) -> None:
    """The drivable-area IoU of segmenter + prompt + reasoner on a labelled dataset: per image
    and summed (ORFD's convention), with the time of each stage; resumable."""
    from offroad.eval import seg as ev

    settings = ev.SegSettings(
        dataset,
        _dataset_choice(dataset, root),
        drivable.split(",") if drivable else None,
        segmenter,
        reasoner,
        prompt,
        task,
        best_of,
    )
    folder = out or Path("out/eval-seg") / dataset
    report = _evaluate(
        f"eval seg {dataset}",
        ev.evaluate,
        settings,
        folder,
        workers=workers,
        ray=ray,
        fresh=fresh,
        save_masks=save_masks,
        limit=limit,
    )
    t = Table(title=f"eval seg: {dataset}, {reasoner}, {report.summary.label}")
    for col in ev.SUMMARY_HEADER:
        t.add_column(col, justify="right")
    t.add_row(*ev.summary_cells(report.summary))
    console.print(t)
    console.print(
        f"wrote {folder / 'seg.md'}, {folder / 'seg.json'}, {folder / 'seg.csv'}"
        + (f"; masks in {save_masks}" if save_masks else ""),
        highlight=False,
    )


@eval_app.command("prompts")
def eval_prompts(
    dataset: DatasetOpt,
    root: RootOpt = None,
    drivable: DrivableOpt = None,
    reasoner: Annotated[
        list[str] | None,
        typer.Option(help="A model to study (repeatable): a reasoner spec [default: heuristic]."),
    ] = None,
    repeats: Annotated[int, typer.Option(min=1, help="Times each image is asked.")] = 5,
    segmenter: SegmenterOpt = "classical",
    majority: Annotated[
        float, typer.Option(min=0.0, max=1.0, help="Share of a mask that makes it drivable.")
    ] = 0.5,
    coverage: Annotated[
        float,
        typer.Option(min=0.0, max=1.0, help="Share of the drivable truth that is enough space."),
    ] = 0.5,
    task: Annotated[str, typer.Option(help="'drivable area' or 'open trail'.")] = "drivable area",
    out: Annotated[Path | None, typer.Option(help="[default: out/eval-prompts/DATASET]")] = None,
    workers: WorkersOpt = 1,
    ray: RayOpt = None,
    fresh: FreshOpt = False,
    limit: LimitOpt = None,
) -> None:
    """The paper's prompt study: each model on the twelve prompt combinations (format x
    SNP/MNP x design), repeated, scored by the paper's rule; then each model's mIoU and
    inference time at its best combination."""
    from offroad.eval import prompts as ev

    settings = ev.StudySettings(
        dataset,
        _dataset_choice(dataset, root),
        drivable.split(",") if drivable else None,
        segmenter,
        reasoner or ["heuristic"],
        repeats,
        majority,
        coverage,
        task,
    )
    folder = out or Path("out/eval-prompts") / dataset
    report = _evaluate(
        f"eval prompts {dataset}",
        ev.evaluate,
        settings,
        folder,
        workers=workers,
        ray=ray,
        fresh=fresh,
        limit=limit,
    )
    for title, (header, rows) in (
        (f"prompt study: {dataset}, total score / images", ev.score_table(report)),
        ("each model at its best prompt", ev.best_table(report)),
    ):
        t = Table(title=title)
        for col in header:
            t.add_column(col, justify="left" if col in ("model", "best prompt") else "right")
        for r in rows:
            t.add_row(*r)
        console.print(t)
    console.print(
        f"wrote {folder / 'prompts.md'}, {folder / 'prompts.json'}, {folder / 'prompts.csv'}",
        highlight=False,
    )


class ModelSize(str, Enum):
    """SAM2.1 model sizes (`bench segment --model`)."""

    tiny = "tiny"
    small = "small"
    base_plus = "base_plus"
    large = "large"


class DeviceChoice(str, Enum):
    """Where `bench segment --sam2` runs."""

    cpu = "cpu"
    cuda = "cuda"


@bench_app.command("segment")
def bench_segment(
    repeats: Annotated[
        int | None, typer.Option(min=1, help="Timed frames per size (classical; default 10).")
    ] = None,
    sam2: Annotated[
        str | None,
        typer.Option(
            "--sam2",
            metavar="CHECKPOINT|random",
            help="Time SAM2 instead: its automatic mask generator, point prompting one point "
            "at a time and ours batched. A checkpoint (.pt), or 'random' for random weights "
            "(timing does not depend on them). Needs the offroad\\[sam2] extra.",
        ),
    ] = None,
    model: Annotated[
        ModelSize | None,
        typer.Option(help="With --sam2: the SAM2.1 size (default: the checkpoint's, or tiny)."),
    ] = None,
    device: Annotated[
        DeviceChoice | None, typer.Option(help="With --sam2: cpu (default) or cuda.")
    ] = None,
    size: Annotated[
        str | None,
        typer.Option(
            metavar="WxH",
            help="With --sam2: frames resized to this (default 512x288 on cpu, 1280x720 on cuda).",
        ),
    ] = None,
    frames: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="With --sam2: how many frames (default 3): ORFD's under ../shared/data, "
            "else the synthetic one.",
        ),
    ] = None,
    threads: Annotated[
        int | None,
        typer.Option(min=1, help="With --sam2: torch threads (default: torch's own choice)."),
    ] = None,
    batch: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="With --sam2: prompts per decoder call in our batched method (default: "
            "Sam2Segmenter's, 4 on a CPU and 64 on CUDA).",
        ),
    ] = None,
    reencoded: Annotated[
        bool | None,
        typer.Option(
            "--reencoded/--no-reencoded",
            help="With --sam2: include point prompting with the image encoded again for every "
            "point (64 encoder passes a frame: minutes on a CPU; default: included).",
        ),
    ] = None,
) -> None:
    """Time classical segmentation with the 64-prompt grid, post-processing and drawing on
    640 x 360 and 1280 x 720 frames (ORFD's, resized, where ../shared/data is present); with
    --sam2, time SAM2's automatic mask generator against point prompting, per point and
    batched, on the same model and frames."""
    sam2_only = {
        "--model": model,
        "--device": device,
        "--size": size,
        "--frames": frames,
        "--threads": threads,
        "--batch": batch,
        "--reencoded": reencoded,
    }
    if sam2 is None:
        given = [k for k, v in sam2_only.items() if v is not None]
        if given:
            console.print(f"{', '.join(given)}: only with --sam2", highlight=False)
            raise typer.Exit(2)
        from offroad.bench import segment

        _timing_table(segment, 10 if repeats is None else repeats)
        return
    if repeats is not None:
        console.print("--repeats: not with --sam2 (use --frames)", highlight=False)
        raise typer.Exit(2)
    _bench_sam2(
        sam2,
        model.value if model else None,
        device.value if device else "cpu",
        size,
        3 if frames is None else frames,
        threads,
        batch,
        True if reencoded is None else reencoded,
    )


def _bench_sam2(
    weights: str,
    model: str | None,
    device: str,
    size: str | None,
    frames: int,
    threads: int | None,
    batch: int | None,
    reencoded: bool,
) -> None:
    """`bench segment --sam2`: builds the model, loads the frames, prints the table."""
    import dataclasses

    from offroad.bench import sam2_segment as bench

    try:
        wh = (
            bench.parse_size(size)
            if size
            else (bench.GPU_SIZE if device == "cuda" else bench.CPU_SIZE)
        )
        built, setup = bench.build_model(weights, model, device)
    except (ValueError, TypeError, ImportError, FileNotFoundError, PermissionError) as e:
        console.print(str(e), highlight=False, markup=False)  # "offroad[sam2]" is no markup
        raise typer.Exit(2) from None
    import torch

    if threads is not None:
        torch.set_num_threads(threads)
    images, source = bench.load_frames(frames, wh)
    setup = dataclasses.replace(setup, size=wh, threads=torch.get_num_threads(), source=source)
    methods = [m for m in bench.METHODS if reencoded or m != "per-point-reencoded"]
    rows = bench.run(built, images, methods=methods, batch=batch)
    console.print(bench.table(rows, setup))
    for line in bench.notes(rows, setup):
        console.print(line, highlight=False)


@bench_app.command("reach")
def bench_reach(
    runs: Annotated[int, typer.Option(min=1, help="Runs (seeds) per scenario and reasoner.")] = 5,
    reasoner: Annotated[
        list[str] | None, typer.Option(help="Reasoner specs to compare (repeatable).")
    ] = None,
    scenario: Annotated[
        list[str] | None, typer.Option(help="Scenarios (repeatable) [default: the suite].")
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(min=1, help="Processes on this machine [default: cores; not with --ray]."),
    ] = None,
    ray: Annotated[
        str | None,
        typer.Option(
            metavar="ADDRESS",
            help="Run on a Ray cluster instead: 'auto', 'ray://HOST:10001' or 'local' (start "
            "one here). Needs pip install offroad[ray] (and offroad on the cluster's nodes).",
        ),
    ] = None,
    out: Annotated[Path, typer.Option(help="Folder for reach.md and reach.json.")] = Path(
        "out/reach"
    ),
) -> None:
    """The paper's reachability table: success rate and mean time per start and goal."""
    from offroad.bench.reach import SUITE, markdown, run_suite, table, write
    from offroad.parallel import TaskError

    scenarios = scenario or list(SUITE)
    reasoners = reasoner or ["oracle"]
    total = len(scenarios) * len(reasoners) * runs

    def done(s: object) -> None:
        console.print(
            f"{s.scenario} {s.reasoner} seed {s.seed}: "  # type: ignore[attr-defined]
            f"{'reached' if s.reached else s.reason} in {s.sim_time:.1f} s "  # type: ignore[attr-defined]
            f"(wall {s.wall_time:.1f} s)",  # type: ignore[attr-defined]
            highlight=False,
        )

    if ray:
        where = f"on Ray ({ray})"
    else:
        where = "in this process" if workers == 1 else f"in {workers or 'all'} processes"
    console.print(f"{total} runs {where}", highlight=False)
    try:
        summaries = run_suite(scenarios, reasoners, runs, workers, done, ray=ray)
    except TaskError as e:
        console.print(f"error: {e}", markup=False, highlight=False)
        raise typer.Exit(1) from None
    except (ValueError, ImportError, ConnectionError) as e:
        console.print(f"error: {e}", markup=False, highlight=False)
        raise typer.Exit(2) from None
    rows = table(summaries)
    write(rows, summaries, out)
    console.print(markdown(rows), highlight=False)
    console.print(f"wrote {out / 'reach.md'} and {out / 'reach.json'}", highlight=False)


@bench_app.command("camera")
def bench_camera(
    repeats: Annotated[int, typer.Option(min=1, help="Timed rounds over the poses per size.")] = 5,
) -> None:
    """Time the simulated roof camera (colour, points, labels and range per frame) on
    640 x 360 and 1280 x 720 frames of the seed-0 world, against the 50 ms target for
    640 x 360 on one core (run it pinned: taskset -c 1)."""
    from offroad.bench import camera

    _timing_table(camera, repeats)


@bench_app.command("voxelize")
def bench_voxelize(
    points: Annotated[int, typer.Option(min=1, help="Points per cloud.")] = 1_000_000,
    repeats: Annotated[int, typer.Option(min=1, help="Timed calls of each.")] = 15,
    cloud: Annotated[CloudChoice, typer.Option(help="Which cloud(s).")] = CloudChoice.both,
    dtype: Annotated[
        DtypeChoice, typer.Option(help="The points' dtype (numpy's default is float64).")
    ] = DtypeChoice.float32,
) -> None:
    """Time offroad's voxelize against the fastest numpy version of the same rule."""
    from offroad.bench import voxelize as bench

    kinds = bench.CLOUDS if cloud is CloudChoice.both else (cloud.value,)
    dtypes = bench.DTYPES if dtype is DtypeChoice.both else (dtype.value,)
    rows = [bench.bench_cloud(k, points, repeats, dtype=d) for d in dtypes for k in kinds]
    console.print(bench.table(rows, repeats))
    console.print(bench.variants_line(rows))
    for line in bench.verdicts(rows):
        console.print(line, highlight=False)


@bench_app.command("dstar")
def bench_dstar(
    repeats: Annotated[int, typer.Option(min=1, help="Timed runs of each case.")] = 15,
    size: Annotated[int, typer.Option(min=60, help="Cells a side (the paper's: 600).")] = 600,
    seed: Annotated[int, typer.Option(help="Seed of the random obstacles.")] = 0,
) -> None:
    """Time D* Lite's initial plan and three replans, each against a fresh plan."""
    from offroad.bench import dstar as bench

    try:
        report = bench.run(size, repeats, seed)
    except ValueError as e:
        console.print(str(e), markup=False, highlight=False)
        raise typer.Exit(2) from None
    console.print(bench.table(report))
    for line in bench.verdicts(report):
        console.print(line, highlight=False)


@bench_app.command("hybrid")
def bench_hybrid(
    count: Annotated[int, typer.Option(min=1, help="Scenarios of the suite (seeds 0..N-1).")] = 100,
    repeats: Annotated[int, typer.Option(min=1, help="Timed runs of each query (best kept).")] = 3,
) -> None:
    """Time Hybrid A* over the fixed suite of cluttered 40 m windows, each with a feasible
    query: success rate, median and 95th-percentile time, expansions per second."""
    from offroad.bench import hybrid as bench

    report = bench.run(count, repeats)
    console.print(bench.table(report))
    for line in bench.verdicts(report):
        console.print(line, highlight=False)


@bench_app.command("movingai")
def bench_movingai(
    data: Annotated[
        Path | None,
        typer.Option(help="Folder of .map + .map.scen files [default: ../shared/data/movingai]."),
    ] = None,
    limit: Annotated[
        int | None, typer.Option(min=1, help="Only the first N scenarios of each map.")
    ] = None,
) -> None:
    """Plan every MovingAI scenario with D* Lite (cell size 1) and count the optimal lengths
    reproduced to 1e-4. Exits 1 if any is missed."""
    from offroad.eval import movingai

    root = data if data is not None else movingai.default_data_dir()
    maps = movingai.benchmarks(root) if root.is_dir() else []
    if not maps:
        console.print(f"no MovingAI .map files under {root} (pass --data DIR)", highlight=False)
        raise typer.Exit(2)
    t = Table(title=f"D* Lite on MovingAI scenarios ({root}), tolerance {movingai.TOLERANCE:g}")
    for col in ("map", "size", "matched", "max error", "total s", "mean ms", "max ms"):
        t.add_column(col, justify="left" if col == "map" else "right")
    t.add_column("expanded\nper scenario", justify="right")
    matched = total = 0
    missed = []
    for map_path, scen_path in maps:
        scenarios = movingai.read_scenarios(scen_path)[:limit]
        r = movingai.run_map(map_path, scenarios)
        matched, total = matched + r.matched, total + r.total
        missed += [(r.name, s, cost) for s, cost in r.mismatches]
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
    console.print(t)
    console.print(f"{matched} / {total} scenarios matched the optimal length", highlight=False)
    for name, s, cost in missed[:10]:
        console.print(f"missed: {name} {s.start} -> {s.goal}: {cost} vs {s.optimal}")
    if missed:
        raise typer.Exit(1)


# The labelling tool (issue 8): kept in its own block at the end of the file.


bag_app = typer.Typer(
    help="ROS 1 / ROS 2 bags (sqlite3, mcap): run the stack over a drive, export frames.",
    no_args_is_help=True,
)
app.add_typer(bag_app, name="bag")
sim_app = typer.Typer(help="The simulator's data out: labelled datasets.", no_args_is_help=True)
app.add_typer(sim_app, name="sim")
ZedImage = "/zed/zed_node/rgb/image_rect_color"
ImageTopic = Annotated[str, typer.Option(help="sensor_msgs/Image or CompressedImage topic.")]
CloudTopic = Annotated[
    str, typer.Option(help="Organised sensor_msgs/PointCloud2, pixel-aligned with the image.")
]
OdomTopic = Annotated[
    str | None,
    typer.Option(help="nav_msgs/Odometry, PoseStamped or PoseWithCovarianceStamped ('' none)."),
]


def _floats(text: str | None, n: int, arg: str) -> tuple[float, ...] | None:
    if text is None:
        return None
    try:
        v = tuple(float(a) for a in text.replace(",", " ").split())
    except ValueError:
        v = ()
    if len(v) != n or not all(math.isfinite(a) for a in v):
        console.print(f"{arg}: expected {n} numbers separated by commas, got {text!r}")
        raise typer.Exit(2)
    return v


@bag_app.command("info")
def bag_info(bag: Annotated[Path, typer.Argument(help="A bag folder or file.")]) -> None:
    """The bag's topics, their types and message counts."""
    from offroad.ros.bag import BagError, topic_table

    try:
        rows = topic_table(bag)
    except BagError as e:
        console.print(str(e), markup=False, highlight=False)
        raise typer.Exit(2) from None
    t = Table(title=str(bag))
    for col in ("topic", "type", "messages"):
        t.add_column(col, justify="right" if col == "messages" else "left")
    for topic, kind, n in rows:
        t.add_row(topic, kind, str(n))
    console.print(t)


@bag_app.command("run")
def bag_run(
    bag: Annotated[Path, typer.Argument(help="The recorded drive (a bag folder or file).")],
    out: Annotated[Path, typer.Option(help="The output bag (a new folder).")],
    image_topic: ImageTopic = ZedImage,
    cloud_topic: CloudTopic = "/zed/zed_node/point_cloud/cloud_registered",
    odom_topic: OdomTopic = "/zed/zed_node/odom",
    segmenter: SegmenterOpt = "classical",
    reasoner: Annotated[
        str, typer.Option(help="'heuristic', 'openai:MODEL[@BASE_URL]', or a chain.")
    ] = "heuristic",
    goal: Annotated[
        str | None, typer.Option(help="'X,Y' in the odometry frame [default: the drive's end].")
    ] = None,
    grid_origin: Annotated[
        str | None, typer.Option(help="'X,Y' of the grid's corner [default: centred on start].")
    ] = None,
    camera_pose: Annotated[
        str | None,
        typer.Option(help="'x,y,z,roll,pitch,yaw' of the cloud frame in the odometry's child."),
    ] = None,
    storage: Annotated[str, typer.Option(help="sqlite3 or mcap.")] = "sqlite3",
    sync_tolerance: Annotated[
        float, typer.Option(min=0.0, help="Seconds between an image and its cloud at most.")
    ] = 0.05,
) -> None:
    """Run perception, reasoning, mapping and planning over a recorded drive and write the
    occupancy grid, the global and local paths, the drivable mask and the pose to a new bag,
    stamped like the frames (open it in RViz or Foxglove)."""
    from rich.progress import Progress

    from offroad.perception import make_segmenter
    from offroad.ros.bag import BagError, Topics
    from offroad.ros.run import run_bag
    from offroad.vlm import make_reasoner

    if reasoner.split(":")[0] in ("oracle", "best-union"):
        console.print(
            f"reasoner: {reasoner!r} needs ground-truth labels, which a bag has not; use "
            "'heuristic' or 'openai:MODEL[@BASE_URL]'",
            highlight=False,
        )
        raise typer.Exit(2)
    try:
        seg, thinker = make_segmenter(segmenter), make_reasoner(reasoner)
    except (ValueError, TypeError, ImportError) as e:
        console.print(str(e), markup=False, highlight=False)
        raise typer.Exit(2) from None
    goal_xy = _floats(goal, 2, "goal")
    origin = _floats(grid_origin, 2, "grid-origin")
    mount = _floats(camera_pose, 6, "camera-pose")
    topics = Topics(image_topic, cloud_topic, odom_topic or None)
    with Progress(console=console) as bar:
        task = bar.add_task("bag run", total=None)
        try:
            result = run_bag(
                bag,
                topics,
                out,
                seg,
                thinker,
                goal=goal_xy,  # type: ignore[arg-type]
                grid_origin=origin,  # type: ignore[arg-type]
                camera_pose=mount,
                storage=storage,
                sync_tolerance=sync_tolerance,
                on_frame=lambda n, _stack: bar.update(task, completed=n),
            )
        except BagError as e:
            console.print(str(e), markup=False, highlight=False)
            raise typer.Exit(2) from None
    stack = result.stack
    assert stack is not None
    kinds: dict[str, int] = {}
    for f in stack.faults:
        kinds[f.kind] = kinds.get(f.kind, 0) + 1
    console.print(
        f"{result.frames} frames in {result.seconds:.1f} s; {stack.reasoner_calls} reasoner "
        f"calls; faults {kinds or 'none'}; wrote {result.out} ({storage})",
        highlight=False,
    )
    if result.error is not None:
        console.print(f"error: {result.error}", highlight=False)
        raise typer.Exit(1)


@bag_app.command("export")
def bag_export(
    bag: Annotated[Path, typer.Argument(help="A bag folder or file.")],
    out: Annotated[Path, typer.Option(help="The dataset folder (images/ is written).")],
    image_topic: ImageTopic = ZedImage,
    every: Annotated[int, typer.Option(min=1, help="Keep every N-th image.")] = 1,
) -> None:
    """Extract a bag's camera images into the generic dataset layout (OUT/images/), for
    `offroad label OUT` to make their ground truth and `offroad eval seg --dataset generic`."""
    from offroad.ros.bag import BagError
    from offroad.ros.export import export_frames

    try:
        done = export_frames(bag, image_topic, out, every)
    except BagError as e:
        console.print(str(e), markup=False, highlight=False)
        raise typer.Exit(2) from None
    console.print(f"wrote {done.frames} images to {out / 'images'}", highlight=False)
    if done.error is not None:
        console.print(f"error: {done.error}", highlight=False)
        raise typer.Exit(1)


@sim_app.command("export")
def sim_export(
    out: Annotated[Path, typer.Option(help="The dataset folder (images/, masks/).")],
    scenario: Annotated[str, typer.Option(help="The scenario to drive (with the oracle).")] = (
        "trail-north"
    ),
    seed: Annotated[int, typer.Option(min=0, help="The world's seed.")] = 0,
    frames: Annotated[int, typer.Option(min=1, help="Frames to write at most.")] = 50,
    every: Annotated[int, typer.Option(min=1, help="Keep every N-th perception tick.")] = 5,
) -> None:
    """Drive a scenario and write simulated camera frames with their ground-truth drivable
    masks in the generic dataset layout."""
    from offroad.ros.export import export_sim

    try:
        done = export_sim(out, scenario, seed, frames, every)
    except ValueError as e:
        console.print(str(e), markup=False, highlight=False)
        raise typer.Exit(2) from None
    console.print(
        f"wrote {done.frames} frames to {out / 'images'} and {out / 'masks'}", highlight=False
    )


@app.command(
    context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
)
def ros(ctx: typer.Context) -> None:
    """Run the stack as a live ROS 2 node (needs rclpy: a ROS 2 machine). Parameters go after
    --ros-args, e.g. `offroad ros --ros-args -p goal:="[40.0, 5.0]"`."""
    from offroad.ros.node import main

    try:
        main(list(ctx.args))
    except ImportError as e:
        console.print(str(e), markup=False, highlight=False)
        raise typer.Exit(2) from None


@app.command()
def label(
    directory: Annotated[
        Path,
        typer.Argument(
            metavar="DIR",
            help="Folder of images (DIR/images/ or DIR itself); masks go to DIR/masks/.",
        ),
    ],
    segmenter: Annotated[
        str, typer.Option(help="'classical' or 'sam2:CHECKPOINT[:CONFIG]'.")
    ] = "classical",
    host: Annotated[
        str, typer.Option(help="Address to listen on (127.0.0.1: this machine only).")
    ] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=0, max=65535, help="Port (0: any free one).")] = 8765,
    log: Annotated[bool, typer.Option(help="Print every request.")] = False,
) -> None:
    """Label drivable ground truth in a local web page: each image of DIR is segmented with the
    pipeline's parameters and numbered; each mask's button adds it (one click), subtracts it
    (two) or resets it (three). Save writes DIR/masks/NAME.png (255 drivable, 0 not) and
    NAME.json atomically; reopening DIR resumes at the first image without a mask."""
    from offroad.label import LabelSession, make_server
    from offroad.label.server import is_loopback

    try:
        session = LabelSession(directory, segmenter)
    except (ValueError, TypeError, ImportError) as e:
        console.print(f"error: {e}", markup=False, highlight=False)
        raise typer.Exit(2) from None
    try:
        server = make_server(session, host, port)
    except (OSError, ValueError) as e:
        console.print(f"error: host/port: cannot listen on {host}:{port}: {e}", highlight=False)
        raise typer.Exit(2) from None
    done = sum(session.labelled_all())
    console.print(
        f"{len(session)} images in {directory}, {done} labelled; masks go to "
        f"{session.masks_dir}; segmenter {segmenter}",
        highlight=False,
    )
    if not is_loopback(host):
        console.print(
            f"warning: listening on {host}: whoever reaches it can see the images and write masks",
            highlight=False,
        )
    server.log_requests = log
    console.print(f"open {server.url}  (Ctrl-C stops)", highlight=False)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
