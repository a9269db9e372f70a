"""`offroad eval prompts`: the paper's prompt and visual-format study.

For each model (a reasoner spec), the twelve combinations of visual format (annotated,
collage), output constraint (SNP: one number, MNP: any) and linguistic design (Full Context,
General, Specific) are each asked `repeats` times (default 5) about every image of a set, and
every answer is scored by the paper's rule (`score`):

- 1 when the answer names all drivable masks, or drivable masks that give the planner enough
  drivable space (they cover at least `coverage` of the image's drivable ground truth), and no
  other mask;
- 0.5 when it does that and also names a non-drivable mask;
- 0 when it names every mask (while some are not drivable), only non-drivable ones, nothing, or
  too little drivable space.

A mask counts as drivable when more than `majority` of its pixels are drivable in the ground
truth. Where the masks come at two levels (fine masks and coarse unions of them), "all drivable
masks" and "every mask" are judged on the fine level: a coarse mask named stands for its
parts. Defaults: `majority` 0.5, `coverage` 0.5. An image with no drivable mask scores 1 for an
empty answer and 0 for any other.

An image's score for a (model, combination) is the mean over its repeats; the table gives the
total over the images, out of their number (the paper's first table). Per model, at its best
combination, it also gives the mIoU of the answers and the mean inference time (the second).
Each image is one task: it is segmented once, with the pipeline's defaults, and every
combination not yet done is asked about it. Rows are kept in `OUT/rows.jsonl` as each image
finishes (a rerun resumes) and the reports go to `OUT/prompts.md`, `.json` and `.csv`. A bad
sample stops the run with a `BadSample` naming the file; with `skip_bad` the run goes on and
the reports list each image skipped and why, as `eval seg`'s do.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Collection, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from offroad.eval.datasets import Dataset, Sample, Skipped, open_dataset
from offroad.eval.records import RunLog, markdown_table
from offroad.eval.seg import Segmenters, run_checked, skipped_table
from offroad.files import write_atomic, write_csv, write_json
from offroad.perception.masks import Regions, iou
from offroad.perception.pipeline import Segmentation, segment_frame
from offroad.perception.segmenters import parse_spec
from offroad.vlm import Reasoner, ask, make_reasoner
from offroad.vlm.parse import names_every_mask
from offroad.vlm.prompts import PROMPTS, STUDY_DESIGNS, build_prompt, prompt_spec

# The paper's column order: format, then output constraint (MNP first), then linguistic design.
COLUMNS = tuple(
    f"{d}-{k}-{f}" for f in ("annotated", "collage") for k in ("mnp", "snp") for d in STUDY_DESIGNS
)
assert set(COLUMNS) <= set(PROMPTS)
SHORT = {"full_context": "FC", "general": "G", "specific": "S", "main": "M"}


def column_title(name: str) -> str:
    design, kind, fmt = name.split("-")
    return f"{fmt[:4]} {kind.upper()} {SHORT[design]}"


def drivable_masks(regions: Regions, truth: np.ndarray, majority: float) -> set[int]:
    """The ids of the masks more than `majority` of whose pixels are drivable in `truth`."""
    out = set()
    for i, m in zip(regions.ids, regions.masks, strict=True):
        area = int(np.count_nonzero(m))
        if area and np.count_nonzero(m & truth) / area > majority:
            out.add(int(i))
    return out


def score(
    ids: Sequence[int], regions: Regions, truth: np.ndarray, majority: float, coverage: float
) -> float:
    """The paper's score of an answer naming `ids` among `regions`, against the drivable
    ground truth `truth`, with the thresholds `majority` and `coverage` (see the module's text;
    `StudySettings` holds the study's)."""
    named = {int(i) for i in ids}
    drivable = drivable_masks(regions, truth, majority)
    if not drivable:
        return 1.0 if not named else 0.0
    good, bad = named & drivable, named - drivable
    if not good or (bad and names_every_mask(named, regions.ids, regions.parts)):
        return 0.0
    if regions.parts is None:
        whole = good >= drivable
    else:  # every drivable fine mask named, by itself or through a coarse mask holding it
        parts = dict(zip((int(i) for i in regions.ids), regions.parts, strict=True))
        fine = {i for i in drivable if len(parts[i]) == 1}
        whole = fine <= {int(p) for i in good for p in parts[i]}
    if whole:
        enough = True
    else:
        rows = [j for j, i in enumerate(regions.ids) if int(i) in good]
        union = np.logical_or.reduce(regions.masks[rows])
        enough = bool(np.count_nonzero(union & truth) >= coverage * np.count_nonzero(truth))
    if not enough:
        return 0.0
    return 1.0 if not bad else 0.5


@dataclass(frozen=True)
class StudySettings:
    """What determines a study's rows (a resumed study must have the same)."""

    dataset: str
    root: str
    drivable: list[str] | None
    segmenter: str
    reasoners: list[str]
    repeats: int = 5
    majority: float = 0.5
    coverage: float = 0.5
    task: str = "drivable area"
    prompts: list[str] = field(default_factory=lambda: list(COLUMNS))
    prompt_set: str = "paper"
    terrain: list[str] | None = None

    def check(self, given: Collection[str] = ()) -> None:
        """Raises for a bad setting; the specs in `given` come as reasoner objects."""
        parse_spec(self.segmenter)
        if not self.reasoners:
            raise ValueError("reasoners: expected at least one reasoner spec")
        for r in self.reasoners:
            if r not in given:
                make_reasoner(r)
        if not isinstance(self.repeats, int) or self.repeats < 1:
            raise ValueError(f"repeats: expected a whole number >= 1, got {self.repeats!r}")
        for arg in ("majority", "coverage"):
            v = getattr(self, arg)
            if not (isinstance(v, int | float) and 0.0 <= v <= 1.0):
                raise ValueError(f"{arg}: expected a fraction in [0, 1], got {v!r}")
        unknown = [p for p in self.prompts if p not in PROMPTS]
        if unknown or not self.prompts:
            raise ValueError(f"prompts: expected names among {list(COLUMNS)}, got {unknown}")
        for p in self.prompts:
            build_prompt(prompt_spec(p), [1], None, self.task, self.terrain, self.prompt_set)


@dataclass(frozen=True)
class StudyRow:
    """One (model, prompt, image): each repeat's score, IoU, reasoner seconds, ids, failure."""

    model: str
    prompt: str
    image: str
    scores: list[float]
    ious: list[float]
    seconds: list[float]
    ids: list[list[int]]
    failures: list[str | None]

    @property
    def key(self) -> str:
        return f"{self.model}|{self.prompt}|{self.image}"


@dataclass(frozen=True)
class StudyTask:
    """One image and the (model, prompt) combinations still to ask about it, in order."""

    dataset: Dataset
    sample: Sample
    settings: StudySettings
    combinations: tuple[tuple[str, str], ...]
    # Reasoner objects instead of some model specs (in this process only, e.g. for tests).
    reasoners: dict[str, Reasoner] = field(default_factory=dict)
    skip_bad: bool = False


def run_image(task: StudyTask, segmenters: Segmenters) -> list[StudyRow] | Skipped:
    """The task's image, segmented once (the segmenter from `segmenters`), and each of its
    combinations on it. A bad sample raises `BadSample`, or with `skip_bad` is returned as
    `Skipped`."""
    frame = task.dataset.load_or_skip(task.sample, task.skip_bad)
    if isinstance(frame, Skipped):
        return frame
    seg = segment_frame(segmenters(task.settings.segmenter), frame.image)
    return [
        run_combination(task, seg, frame.image, frame.drivable, model, prompt)
        for model, prompt in task.combinations
    ]


def run_combination(
    task: StudyTask,
    seg: Segmentation,
    image: np.ndarray,
    truth: np.ndarray,
    model: str,
    prompt: str,
) -> StudyRow:
    """One model and prompt on the task's image (`seg` its segmentation, `truth` its drivable
    ground truth), `repeats` times."""
    s = task.settings
    reasoner = task.reasoners[model] if model in task.reasoners else make_reasoner(model)
    scores, ious, seconds, ids, failures = [], [], [], [], []
    for _ in range(s.repeats):
        t = time.perf_counter()
        a = ask(
            reasoner,
            image,
            seg,
            prompt,
            task=s.task,
            labels=truth,
            terrain=s.terrain,
            prompt_set=s.prompt_set,
        )
        seconds.append(time.perf_counter() - t)
        scores.append(score(a.ids, seg.regions, truth, s.majority, s.coverage))
        ious.append(iou(a.mask, truth))
        ids.append([int(i) for i in a.ids])
        failures.append(a.failure)
    return StudyRow(model, prompt, task.sample.name, scores, ious, seconds, ids, failures)


@dataclass(frozen=True)
class Cell:
    """A (model, prompt) over the images: the total score (sum of per-image means) out of
    `images`, the mIoU and the mean reasoner seconds."""

    total: float
    images: int
    miou: float
    seconds: float


@dataclass(frozen=True)
class StudyReport:
    settings: StudySettings
    rows: list[StudyRow]
    cells: dict[str, dict[str, Cell]]  # model -> prompt -> cell
    skipped: list[Skipped] = field(default_factory=list)

    def best(self, model: str) -> tuple[str, Cell]:
        """The model's best prompt: the highest total (then the higher mIoU, then the order of
        the columns)."""
        cells = self.cells[model]
        name = max(
            (p for p in self.settings.prompts),
            key=lambda p: (cells[p].total, cells[p].miou, -self.settings.prompts.index(p)),
        )
        return name, cells[name]


def tabulate(settings: StudySettings, rows: Sequence[StudyRow]) -> dict[str, dict[str, Cell]]:
    cells: dict[str, dict[str, Cell]] = {}
    for model in settings.reasoners:
        cells[model] = {}
        for p in settings.prompts:
            mine = [r for r in rows if r.model == model and r.prompt == p]
            n = len(mine)
            calls = [t for r in mine for t in r.seconds]
            cells[model][p] = Cell(
                total=float(sum(np.mean(r.scores) for r in mine)),
                images=n,
                miou=float(np.mean([np.mean(r.ious) for r in mine])) if n else 0.0,
                seconds=float(np.mean(calls)) if calls else 0.0,
            )
    return cells


def evaluate(
    settings: StudySettings,
    out: Path,
    *,
    workers: int | None = 1,
    ray: str | None = None,
    fresh: bool = False,
    limit: int | None = None,
    reasoners: dict[str, Reasoner] | None = None,
    skip_bad: bool = False,
    on_start: Callable[[int, int], None] | None = None,
    on_row: Callable[[StudyRow | Skipped], None] | None = None,
) -> StudyReport:
    """Runs (or resumes) the study; `reasoners` may give objects for some of the specs (used in
    this process only). Writes `out/prompts.{md,json,csv}`. A bad sample raises `BadSample`
    naming its file; with `skip_bad` the run goes on without it and the report lists it
    (`on_row` gets a `Skipped` once per combination it would have had)."""
    settings.check(reasoners or {})
    if limit is not None and limit < 1:
        raise ValueError(f"limit: expected a number of images >= 1, got {limit!r}")
    if reasoners and (ray is not None or (workers or 2) > 1):
        raise ValueError("reasoners: reasoner objects run in this process only (workers=1)")
    dataset = open_dataset(settings.dataset, settings.root, settings.drivable)
    samples = dataset.samples()[:limit]
    log = RunLog(out / "rows.jsonl", asdict(settings), fresh)
    combinations = [(m, p) for m in settings.reasoners for p in settings.prompts]
    tasks = []
    for sample in samples:
        left = tuple((m, p) for m, p in combinations if f"{m}|{p}|{sample.name}" not in log.done)
        if left:
            tasks.append(StudyTask(dataset, sample, settings, left, reasoners or {}, skip_bad))
    total = len(samples) * len(combinations)
    if on_start is not None:
        on_start(total, total - sum(len(t.combinations) for t in tasks))

    skipped: list[Skipped] = []

    def done(i: int, rows: list[StudyRow] | Skipped) -> None:
        if isinstance(rows, Skipped):
            skipped.append(rows)
            for _ in tasks[i].combinations:
                if on_row is not None:
                    on_row(rows)
            return
        for row in rows:
            log.add(row.key, asdict(row))
            if on_row is not None:
                on_row(row)

    run = functools.partial(run_image, segmenters=Segmenters())
    run_checked(run, tasks, workers=workers, ray=ray, on_done=done)
    rows = [
        StudyRow(**log.done[f"{m}|{p}|{sample.name}"])
        for sample in samples
        for m, p in combinations
        if f"{m}|{p}|{sample.name}" in log.done
    ]
    report = StudyReport(settings, rows, tabulate(settings, rows), skipped)
    write_reports(report, out)
    return report


def score_table(report: StudyReport) -> tuple[list[str], list[list[str]]]:
    s = report.settings
    header = ["model"] + [column_title(p) for p in s.prompts]
    rows = [
        [m] + [f"{report.cells[m][p].total:.1f}/{report.cells[m][p].images}" for p in s.prompts]
        for m in s.reasoners
    ]
    return header, rows


def best_table(report: StudyReport) -> tuple[list[str], list[list[str]]]:
    header = ["model", "best prompt", "score", "mIoU", "inference ms"]
    rows = []
    for m in report.settings.reasoners:
        p, c = report.best(m)
        rows.append([m, p, f"{c.total:.1f}/{c.images}", f"{c.miou:.3f}", f"{1e3 * c.seconds:.1f}"])
    return header, rows


def markdown(report: StudyReport) -> str:
    s = report.settings
    drivable = f", drivable classes {', '.join(s.drivable)}" if s.drivable else ""
    key = ", ".join(f"{v} = {k.replace('_', ' ')}" for k, v in SHORT.items())
    return "\n".join(
        [
            f"# eval prompts: {s.dataset}",
            "",
            f"Root `{s.root}`{drivable}; segmenter `{s.segmenter}`; {s.repeats} repeats per "
            f"image; a mask is drivable above {s.majority:g} drivable, enough space is "
            f"{s.coverage:g} of the drivable ground truth; the {s.prompt_set} prompt set. "
            f"Columns: format (anno[tated], coll[age]), MNP / SNP, design ({key}); cells: total "
            "score / images.",
            "",
            markdown_table(*score_table(report)),
            "",
            "Each model at its best prompt:",
            "",
            markdown_table(*best_table(report)),
            "",
        ]
        + ([skipped_table(report.skipped), ""] if report.skipped else [])
    )


def write_reports(report: StudyReport, out: Path) -> None:
    write_atomic(out / "prompts.md", markdown(report))
    write_json(
        out / "prompts.json",
        {
            "settings": asdict(report.settings),
            "cells": {
                m: {p: asdict(c) for p, c in cells.items()} for m, cells in report.cells.items()
            },
            "best": {m: report.best(m)[0] for m in report.settings.reasoners},
            "rows": [asdict(r) for r in report.rows],
            "skipped": [asdict(k) for k in report.skipped],
        },
    )
    write_csv(
        out / "prompts.csv",
        [
            {
                "model": r.model,
                "prompt": r.prompt,
                "image": r.image,
                "repeat": k,
                "score": r.scores[k],
                "iou": r.ious[k],
                "seconds": r.seconds[k],
                "ids": r.ids[k],
                "failure": r.failures[k] or "",
            }
            for r in report.rows
            for k in range(len(r.scores))
        ],
    )
