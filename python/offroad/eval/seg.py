"""`offroad eval seg`: the drivable-area IoU of the whole perception step (segmenter, prompt,
reasoner) on a labelled dataset.

For every image: the predicted drivable mask, its confusion counts against the ground truth,
its IoU, and the time taken by segmentation (prompts, masks, post-processing, drawing) and by
the reasoner. The summary gives both conventions: the mean of per-image IoUs, and the dataset
IoU from one confusion matrix summed over all images (ORFD's own test script's), with that
matrix's precision, recall and F1.

`best_of` N asks the reasoner N times per image and keeps the best IoU, as the paper did for
RUGD (the segmentation, deterministic, is computed once); such figures are labelled best-of-N.
The reasoner is built afresh for each image from its spec, and is given the ground truth only
as `Query.labels` (which the oracle and best-union read and a VLM never sees), so a run's rows
are the same whichever process or machine computes them.

A run keeps its rows in `OUT/rows.jsonl` as they finish; rerunning with the same settings and
`--out` resumes it. The reports go to `OUT/seg.md`, `OUT/seg.json` and `OUT/seg.csv`. A run
builds each segmenter once (`Segmenters`; once per task in worker processes).

A bad sample (an unreadable or truncated image, a mask of another size or with three channels)
stops the run with a `BadSample` naming the file; with `skip_bad` the run goes on without it,
and the reports list each image skipped and why (a later run tries it again).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from offroad.eval.datasets import BadSample, Dataset, Sample, Skipped, open_dataset
from offroad.eval.records import RunLog, markdown_table
from offroad.files import write_atomic, write_csv, write_json
from offroad.files import write_mask as save_mask
from offroad.perception.pipeline import Segmentation, segment_frame
from offroad.perception.segmenters import Segmenter, make_segmenter, parse_spec
from offroad.vlm import ask, build_prompt, make_reasoner, prompt_spec


@dataclass(frozen=True)
class SegSettings:
    """What determines a run's rows (a resumed run must have the same)."""

    dataset: str
    root: str
    drivable: list[str] | None
    segmenter: str
    reasoner: str
    prompt: str = "specific-mnp-collage"
    task: str = "drivable area"
    best_of: int = 1
    prompt_set: str = "paper"
    terrain: list[str] | None = None

    def check(self) -> None:
        build_prompt(prompt_spec(self.prompt), [1], None, self.task, self.terrain, self.prompt_set)
        if not isinstance(self.best_of, int) or self.best_of < 1:
            raise ValueError(f"best_of: expected a whole number >= 1, got {self.best_of!r}")
        parse_spec(self.segmenter)
        make_reasoner(self.reasoner)


@dataclass(frozen=True)
class Row:
    """One image: confusion counts (true/false positives/negatives in pixels), IoU, the ids
    chosen, masks shown, seconds per stage, and the reasoner's failure if any (best attempt)."""

    name: str
    iou: float
    tp: int
    fp: int
    fn: int
    tn: int
    masks: int
    ids: list[int]
    segment_ms: float
    reason_ms: float
    attempts: int
    failure: str | None


@dataclass(frozen=True)
class Task:
    dataset: Dataset
    sample: Sample
    settings: SegSettings
    save_masks: str | None
    skip_bad: bool = False


class Segmenters:
    """The segmenters of one evaluation run, one per spec, each built when first asked for
    (SAM2 loads its weights once): `segmenters(spec)`. A copy sent to a worker process starts
    empty (segmenters do not travel), so there each task builds its own."""

    def __init__(self) -> None:
        self._built: dict[str, Segmenter] = {}

    def __call__(self, spec: str) -> Segmenter:
        if spec not in self._built:
            self._built[spec] = make_segmenter(spec)
        return self._built[spec]

    def __reduce__(self) -> tuple[type[Segmenters], tuple[()]]:
        return (Segmenters, ())


def confusion(pred: np.ndarray, truth: np.ndarray) -> tuple[int, int, int, int]:
    """(tp, fp, fn, tn) pixel counts of `pred` against `truth`, both (H, W) bool."""
    tp = int(np.count_nonzero(pred & truth))
    fp = int(np.count_nonzero(pred)) - tp
    fn = int(np.count_nonzero(truth)) - tp
    return tp, fp, fn, int(truth.size) - tp - fp - fn


def iou_of(tp: int, fp: int, fn: int) -> float:
    return tp / (tp + fp + fn) if tp + fp + fn else 1.0


def run_image(task: Task, segmenters: Segmenters) -> Row | Skipped:
    """One image through segmentation (the segmenter from `segmenters`) and the reasoner
    (`best_of` times); saves the kept mask under `save_masks` when asked. A bad sample raises
    `BadSample`, or with `skip_bad` is returned as `Skipped`."""
    s = task.settings
    frame = task.dataset.load_or_skip(task.sample, task.skip_bad)
    if isinstance(frame, Skipped):
        return frame
    t = time.perf_counter()
    segmentation: Segmentation = segment_frame(segmenters(s.segmenter), frame.image)
    segment_s = time.perf_counter() - t
    reasoner = make_reasoner(s.reasoner)
    best: tuple[float, Any, tuple[int, int, int, int], float] | None = None
    for _ in range(s.best_of):
        t = time.perf_counter()
        answer = ask(
            reasoner,
            frame.image,
            segmentation,
            s.prompt,
            task=s.task,
            labels=frame.drivable,
            terrain=s.terrain,
            prompt_set=s.prompt_set,
        )
        reason_s = time.perf_counter() - t
        counts = confusion(answer.mask, frame.drivable)
        score = iou_of(*counts[:3])
        if best is None or score > best[0]:
            best = (score, answer, counts, reason_s)
    assert best is not None
    score, answer, (tp, fp, fn, tn), reason_s = best
    if task.save_masks is not None:
        save_mask(Path(task.save_masks) / f"{frame.name}.png", answer.mask)
    return Row(
        frame.name,
        score,
        tp,
        fp,
        fn,
        tn,
        len(segmentation.regions),
        [int(i) for i in answer.ids],
        1e3 * segment_s,
        1e3 * reason_s,
        s.best_of,
        answer.failure,
    )


@dataclass(frozen=True)
class Summary:
    frames: int
    mean_iou: float
    dataset_iou: float
    precision: float
    recall: float
    f1: float
    segment_ms: float
    reason_ms: float
    failures: int
    best_of: int

    @property
    def label(self) -> str:
        return f"best-of-{self.best_of}" if self.best_of > 1 else "single run"


def summarize(rows: Sequence[Row], best_of: int = 1) -> Summary:
    tp, fp, fn = (sum(getattr(r, k) for r in rows) for k in ("tp", "fp", "fn"))
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    n = max(1, len(rows))
    return Summary(
        frames=len(rows),
        mean_iou=sum(r.iou for r in rows) / n,
        dataset_iou=iou_of(tp, fp, fn),
        precision=precision,
        recall=recall,
        f1=2 * precision * recall / (precision + recall) if precision + recall else 0.0,
        segment_ms=sum(r.segment_ms for r in rows) / n,
        reason_ms=sum(r.reason_ms for r in rows) / n,
        failures=sum(r.failure is not None for r in rows),
        best_of=best_of,
    )


@dataclass(frozen=True)
class Report:
    settings: SegSettings
    rows: list[Row]
    summary: Summary
    resumed: int
    skipped: list[Skipped] = field(default_factory=list)


def evaluate(
    settings: SegSettings,
    out: Path,
    *,
    workers: int | None = 1,
    ray: str | None = None,
    fresh: bool = False,
    save_masks: Path | None = None,
    limit: int | None = None,
    skip_bad: bool = False,
    on_start: Callable[[int, int], None] | None = None,
    on_row: Callable[[Row | Skipped], None] | None = None,
) -> Report:
    """Runs (or resumes) the evaluation `settings` names, keeping rows in `out/rows.jsonl` and
    writing the reports to `out/`. `on_start(total, already_done)` and `on_row(row)` report
    progress (`on_row` gets a `Skipped` for an image left out). A bad sample raises `BadSample`
    naming its file; with `skip_bad` the run goes on and the report lists it."""
    settings.check()
    if limit is not None and limit < 1:
        raise ValueError(f"limit: expected a number of images >= 1, got {limit!r}")
    dataset = open_dataset(settings.dataset, settings.root, settings.drivable)
    samples = dataset.samples()[:limit]
    log = RunLog(out / "rows.jsonl", asdict(settings), fresh)
    todo = [s for s in samples if s.name not in log.done]
    if on_start is not None:
        on_start(len(samples), len(samples) - len(todo))
    masks = str(save_masks) if save_masks is not None else None
    tasks = [Task(dataset, s, settings, masks, skip_bad) for s in todo]
    skipped: list[Skipped] = []

    def done(_: int, row: Row | Skipped) -> None:
        if isinstance(row, Skipped):
            skipped.append(row)
        else:
            log.add(row.name, asdict(row))
        if on_row is not None:
            on_row(row)

    run = functools.partial(run_image, segmenters=Segmenters())
    run_checked(run, tasks, workers=workers, ray=ray, on_done=done)
    rows = [Row(**log.done[s.name]) for s in samples if s.name in log.done]
    report = Report(
        settings, rows, summarize(rows, settings.best_of), len(samples) - len(todo), skipped
    )
    write_reports(report, out)
    return report


def run_checked(fn: Callable[[Any], Any], tasks: Sequence[Any], **kw: Any) -> None:
    """`run_tasks(fn, tasks, **kw)`, a task's `BadSample` raised as it is (one message naming
    the file) instead of inside the `TaskError`."""
    from offroad.parallel import TaskError, run_tasks

    try:
        run_tasks(fn, tasks, **kw)
    except TaskError as e:
        if isinstance(e.error, BadSample):
            raise BadSample(str(e.error)) from None
        raise


def skipped_table(skipped: Sequence[Skipped]) -> str:
    """The images a run skipped, as markdown: a heading line and a table (image, why)."""
    return "\n".join(
        [
            f"Skipped {len(skipped)} bad image(s) (skip_bad):",
            "",
            markdown_table(("image", "why"), [(k.name, k.reason) for k in skipped]),
        ]
    )


def write_reports(report: Report, out: Path) -> None:
    """`out/seg.md`, `out/seg.json` and `out/seg.csv` (one row per image)."""
    write_atomic(out / "seg.md", markdown(report))
    write_json(
        out / "seg.json",
        {
            "settings": asdict(report.settings),
            "summary": asdict(report.summary) | {"label": report.summary.label},
            "rows": [asdict(r) for r in report.rows],
            "skipped": [asdict(k) for k in report.skipped],
        },
    )
    write_csv(out / "seg.csv", [asdict(r) for r in report.rows])


SUMMARY_HEADER = (
    "frames",
    "mean IoU (per image)",
    "dataset IoU (summed)",
    "precision",
    "recall",
    "F1",
    "segment ms",
    "reasoner ms",
    "failures",
    "runs",
)


def summary_cells(m: Summary) -> list[str]:
    return [
        str(m.frames),
        f"{m.mean_iou:.3f}",
        f"{m.dataset_iou:.3f}",
        f"{m.precision:.3f}",
        f"{m.recall:.3f}",
        f"{m.f1:.3f}",
        f"{m.segment_ms:.1f}",
        f"{m.reason_ms:.1f}",
        str(m.failures),
        m.label,
    ]


def markdown(report: Report, per_image_max: int = 50) -> str:
    s, m = report.settings, report.summary
    drivable = f", drivable classes {', '.join(s.drivable)}" if s.drivable else ""
    parts = [
        f"# eval seg: {s.dataset} ({m.label})",
        "",
        f"Root `{s.root}`{drivable}; segmenter `{s.segmenter}`, reasoner `{s.reasoner}`, "
        f"prompt `{s.prompt}` ({s.prompt_set} set), task '{s.task}'.",
        "",
        markdown_table(SUMMARY_HEADER, [summary_cells(m)]),
    ]
    if len(report.rows) <= per_image_max:
        parts += [
            "",
            markdown_table(
                ("image", "IoU", "masks", "ids", "segment ms", "reasoner ms", "failure"),
                [
                    (
                        r.name,
                        f"{r.iou:.3f}",
                        r.masks,
                        " ".join(map(str, r.ids)),
                        f"{r.segment_ms:.1f}",
                        f"{r.reason_ms:.1f}",
                        r.failure or "",
                    )
                    for r in report.rows
                ],
            ),
        ]
    if report.skipped:
        parts += ["", skipped_table(report.skipped)]
    return "\n".join(parts) + "\n"
