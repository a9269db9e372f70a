"""`offroad eval ...`: the evaluations on labelled data (a dataset's folder from `--root`, or
`$OFFROAD_DATA/DATASET`): the segmentation's upper bounds, what a dataset holds, the
drivable-area IoU and the prompt study."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from offroad.cli import progress, tables
from offroad.cli.common import (
    DatasetOpt,
    DrivableOpt,
    FreshOpt,
    HelpGroup,
    LimitOpt,
    PromptOpt,
    PromptSetOpt,
    RayOpt,
    RootOpt,
    SegmenterOpt,
    SkipBadOpt,
    TaskOpt,
    TerrainOpt,
    WorkersOpt,
    console,
    fail,
    terrain_list,
    user_errors,
)

app = typer.Typer(
    cls=HelpGroup,
    help="Evaluations on labelled frames: --root DIR, or $OFFROAD_DATA/DATASET.",
    no_args_is_help=True,
)


R = TypeVar("R")


def _run(title: str, evaluate: Callable[..., R], settings: object, folder: Path, **kw: Any) -> R:
    """`evaluate(settings, folder, **kw)` under the images' progress bar, its user errors
    (bad settings, a missing backend, a bad sample) printed as one line."""
    from offroad.eval.datasets import BadSample

    try:
        with progress.images(title) as bar:
            return evaluate(settings, folder, on_start=bar.on_start, on_row=bar.on_row, **kw)
    except BadSample as e:
        fail(f"error: {e} (--skip-bad goes on without it)")
    except (ValueError, TypeError, ImportError) as e:
        fail(f"error: {e}")


def plain(*lines: str) -> None:
    """Prints each line as it is: image names and folders are a user's, and a '[' in them is
    not rich markup."""
    for line in lines:
        console.print(line, markup=False, highlight=False)


def say_skipped(skipped: list[Any]) -> None:
    """The images a run skipped (with --skip-bad) and why, one line each."""
    if skipped:
        plain(
            f"skipped {len(skipped)} bad image(s):", *(f"  {k.name}: {k.reason}" for k in skipped)
        )


def dataset_root(dataset: str, root: Path | None) -> str:
    """The root the evaluation reads: `root`, or `$OFFROAD_DATA/DATASET`; without either, one
    line saying what to pass, the layout and where the dataset is published (exit 2)."""
    from offroad.eval import datasets

    with user_errors(ValueError):
        return str(datasets.resolve_root(dataset, root).resolve())


def run_folder(kind: str, dataset: str, *settings: str) -> Path:
    """The default output folder of a run: `out/KIND/DATASET/SETTING/...`, one folder level per
    setting (segmenter, reasoner, prompt), each made safe as a file name, so that trying another
    reasoner or prompt starts its own run instead of refusing the first one's folder."""
    from offroad.files import safe_name

    return Path("out", kind, dataset, *(safe_name(s) for s in settings))


def drivable_classes(drivable: str | None) -> list[str] | None:
    """The --drivable classes as a list (None: the dataset's own)."""
    return drivable.split(",") if drivable else None


def data(
    dataset: str, root: Path | None, drivable: str | None
) -> tuple[str, str, list[str] | None]:
    """The dataset options as the evaluations' settings take them: name, root, classes."""
    return dataset, dataset_root(dataset, root), drivable_classes(drivable)


@app.command("bounds")
def eval_bounds(
    segmenter: SegmenterOpt = "classical",
    data: Annotated[
        Path | None,
        typer.Option(
            help="Folder with orfd/, rugd/, rellis3d/, o2dtd/ (any of them; default: "
            "$OFFROAD_DATA, when that is set)."
        ),
    ] = None,
) -> None:
    """Upper bounds on the drivable-area IoU a perfect reasoner could reach from the
    segmentation: best single mask, best union of at most 3, best union of any, per dataset."""
    from offroad.eval import datasets
    from offroad.eval import segmentation as ev
    from offroad.perception import make_segmenter

    base = data if data is not None else datasets.data_dir()
    if base is None:
        fail(
            f"data: no folder given: pass --data DIR, or set {datasets.DATA_ENV}=DIR, holding "
            f"any of {', '.join(n + '/' for n in datasets.LABELLED)}, each in its own layout "
            "(offroad eval data --dataset NAME, without --root, says which)"
        )
    root = base.expanduser()
    if not root.is_dir():
        fail(f"data: no data under {root} (pass --data DIR)")
    with user_errors(ValueError, TypeError, ImportError, prefix="error: "):
        seg = make_segmenter(segmenter)
        rows = ev.evaluate_datasets(seg, root)
    console.print(tables.bounds(seg.name, root, rows))


@app.command("data")
def eval_data(dataset: DatasetOpt, root: RootOpt = None, drivable: DrivableOpt = None) -> None:
    """What a dataset holds: frames, image sizes and the drivable fraction of its ground
    truth."""
    from offroad.eval import datasets

    with user_errors(ValueError):
        ds = datasets.open_dataset(*data(dataset, root, drivable))
        m = datasets.summarize(ds)
    console.print(tables.dataset_summary(dataset, ds.root, m))


@app.command("seg")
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
    prompt: PromptOpt = "specific-mnp-collage",
    prompt_set: PromptSetOpt = "paper",
    task: TaskOpt = "drivable area",
    terrain: TerrainOpt = None,
    best_of: Annotated[
        int, typer.Option(min=1, help="Ask N times per image and keep the best (best-of-N).")
    ] = 1,
    save_masks: Annotated[
        Path | None, typer.Option(help="Folder for the predicted masks (NAME.png).")
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            help="Output folder (default: out/eval-seg/DATASET/SEGMENTER/REASONER/PROMPT)."
        ),
    ] = None,
    workers: WorkersOpt = 1,
    ray: RayOpt = None,
    fresh: FreshOpt = False,
    limit: LimitOpt = None,
    skip_bad: SkipBadOpt = False,
) -> None:
    """The drivable-area IoU of segmenter + prompt + reasoner on a labelled dataset: per image
    and summed (ORFD's convention), with the time of each stage; resumable."""
    from offroad.eval import seg as ev

    settings = ev.SegSettings(
        *data(dataset, root, drivable),
        segmenter,
        reasoner,
        prompt,
        task,
        best_of,
        prompt_set,
        terrain_list(terrain),
    )
    folder = out or run_folder(
        "eval-seg",
        dataset,
        segmenter,
        reasoner,
        prompt + ("" if prompt_set == "paper" else "-offroad"),
    )
    report = _run(
        f"eval seg {dataset}",
        ev.evaluate,
        settings,
        folder,
        save_masks=save_masks,
        workers=workers,
        ray=ray,
        fresh=fresh,
        limit=limit,
        skip_bad=skip_bad,
    )
    console.print(tables.seg_summary(dataset, reasoner, report.summary))
    say_skipped(report.skipped)
    plain(
        f"wrote {folder / 'seg.md'}, {folder / 'seg.json'}, {folder / 'seg.csv'}"
        + (f"; masks in {save_masks}" if save_masks else "")
    )


@app.command("prompts")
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
    task: TaskOpt = "drivable area",
    prompt_set: PromptSetOpt = "paper",
    terrain: TerrainOpt = None,
    out: Annotated[
        Path | None,
        typer.Option(help="Output folder (default: out/eval-prompts/DATASET/SEGMENTER/REASONERS)."),
    ] = None,
    workers: WorkersOpt = 1,
    ray: RayOpt = None,
    fresh: FreshOpt = False,
    limit: LimitOpt = None,
    skip_bad: SkipBadOpt = False,
) -> None:
    """The paper's prompt study: each model on the twelve prompt combinations (format x
    SNP/MNP x design), repeated, scored by the paper's rule; then each model's mIoU and
    inference time at its best combination."""
    from offroad.eval import prompts as ev

    settings = ev.StudySettings(
        *data(dataset, root, drivable),
        segmenter,
        reasoner or ["heuristic"],
        repeats,
        majority,
        coverage,
        task,
        prompt_set=prompt_set,
        terrain=terrain_list(terrain),
    )
    folder = out or run_folder(
        "eval-prompts",
        dataset,
        segmenter,
        "+".join(reasoner or ["heuristic"]) + ("" if prompt_set == "paper" else "-offroad"),
    )
    report = _run(
        f"eval prompts {dataset}",
        ev.evaluate,
        settings,
        folder,
        workers=workers,
        ray=ray,
        fresh=fresh,
        limit=limit,
        skip_bad=skip_bad,
    )
    console.print(
        tables.text_table(f"prompt study: {dataset}, total score / images", *ev.score_table(report))
    )
    console.print(tables.text_table("each model at its best prompt", *ev.best_table(report)))
    say_skipped(report.skipped)
    plain(f"wrote {folder / 'prompts.md'}, {folder / 'prompts.json'}, {folder / 'prompts.csv'}")
