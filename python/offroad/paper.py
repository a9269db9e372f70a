"""`offroad paper`: the paper's six tables (Nasser et al.), each with the paper's figures and
ours side by side, made by one command into `OUT/report.md` (and `report.json`).

1. Real time: the mask generator against point prompting, seconds per frame, on the simulated
   set's frames at the paper's positions (its frames 88, 500, 1500 and 2000 of about 2000). For
   the classical segmenter the "mask generator" is the segmenter run on the whole image, every
   segment a mask, and point prompting the segment under each of the 64 grid points; SAM2's are
   its automatic mask generator and point prompting (one point a pass, and ours batched), with
   the weights given or random ones (timing does not depend on them), where SAM2 is installed.
2. Reachability: the paper's S1 to A, S1 to B and S2 to C as the scenarios trail-north,
   trail-east and ditch, `runs` closed-loop runs each (`offroad bench reach`).
3. The prompt study: each model on the twelve combinations, scored by the paper's rule, on the
   simulated set's frames at the paper's positions (`offroad eval prompts`); the paper's scores
   are out of 5, ours are scaled to 5 (the mean score of an image, times 5).
4. Each model at its best combination: mIoU and mean inference time over the whole simulated
   set (`offroad eval seg`).
5. Drivable IoU on ORFD, RUGD (best of `runs`, as the paper did) and O2DTD, from `root/orfd`,
   `root/rugd`, `root/o2dtd` where present, with the paper's main prompt (ORFD and O2DTD asked
   for the open trail, RUGD for the drivable area); the IoU from one confusion matrix summed over
   the frames (ORFD's own convention).
6. The average over the three datasets against the paper's baselines.

The simulated set is made as the paper made its own: a drive (trail-north, the oracle at the
wheel) with its camera frames and ground-truth masks written (`offroad sim export`). With no
`reasoners`, the model-free ones fill the model rows, and the report says they do not read the
prompt's text. `quick` makes every table from a shorter drive and one run each, for CI.
"""

from __future__ import annotations

import datetime
import json
import platform
import shutil
import statistics
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from offroad.eval.records import markdown_table
from offroad.files import safe_name, write_atomic, write_json

# --- the paper's figures (its hardware: RTX 4070 / RTX 3090, i9-9900K) ------------------------

PAPER_FRAMES = (88, 500, 1500, 2000)
PAPER_SET_SIZE = 2000  # the last of its frames: the positions are taken as shares of it
PAPER_REALTIME = {"mask generator": (13.0, 12.8, 12.5, 12.7), "point prompting": (3.5,) * 4}
ROUTES = (("S1 to A", "trail-north"), ("S1 to B", "trail-east"), ("S2 to C", "ditch"))
PAPER_REACH = {"S1 to A": (1.0, 72.56), "S1 to B": (1.0, 163.08), "S2 to C": (0.4, 114.97)}
# Columns of the prompt study, in the paper's order.
PAPER_STUDY = {
    "ChatGPT-4o-latest": (2.9, 3.7, 3.7, 4.2, 3.8, 2.6, 3, 3, 2.9, 4.4, 4, 3.4),
    "Aquila-VL-2B": (0.6, 1.5, 3.2, 2.8, 3.4, 4, 0.1, 0.1, 1.3, 3.2, 2, 1.6),
    "Ivy-VL (3B)": (0.6, 1.1, 1.7, 3.8, 4, 3, 0.6, 0.5, 2.2, 0.2, 2.6, 1.8),
    "MiniCPM-V-2_6-int4 (8B)": (1.1, 2.1, 3, 2.9, 4, 2.8, 0.8, 1.5, 3.3, 1.8, 3.8, 2.4),
}
PAPER_BEST = {
    "GPT-5-Mini": (0.727, 11.86),
    "ChatGPT-4o-latest": (0.557, 3.98),
    "Aquila-VL-2B": (0.515, 0.59),
    "Ivy-VL 3B": (0.477, 0.90),
    "MiniCPM-V-2_6-int4 8B": (0.436, 0.54),
}
DATASETS = ("orfd", "rugd", "o2dtd")
DATASET_TITLES = {"orfd": "ORFD", "rugd": "RUGD", "o2dtd": "O2DTD"}
DATASET_TASKS = {"orfd": "open trail", "rugd": "drivable area", "o2dtd": "open trail"}
PAPER_DATASETS = {"ours (paper)": (0.9141, 0.8059, 0.3516), "PathFormer": (0.7929, 0.6447, 0.8966)}
PAPER_AVERAGE = {
    "Mask2Former": 0.7385,
    "CLIPSeg": 0.6429,
    "CGNet": 0.5541,
    "PSPNet": 0.7461,
    "GroupViT": 0.6899,
    "OCRNet": 0.6119,
    "PathFormer": 0.7781,
    "ours (paper)": 0.6905,
}
MAIN_PROMPT = "main-mnp-collage"  # the paper's VLM inference module's prompt
# The model-free reasoners that stand in for models when none is given: in the loop the oracle
# (reads the simulator's labels) and a noisy one; on frames also the heuristic (no labels).
MODEL_FREE_LOOP = ("oracle", "oracle:0.1")
MODEL_FREE_FRAMES = ("heuristic", "oracle", "oracle:0.1")
NOT_RUN_DATA = "not run: pass --root"


@dataclass(frozen=True)
class PaperSettings:
    """What a report is made with. `reasoners` empty: the model-free ones. `root` holds orfd/,
    rugd/, o2dtd/ (any of them; None: no dataset rows). `sam2`: a checkpoint, 'random', or
    None (random weights where SAM2 is installed, else its rows say how to install it)."""

    reasoners: list[str] = field(default_factory=list)
    runs: int = 5
    sam2: str | None = None
    root: str | None = None
    quick: bool = False
    workers: int | None = None
    seed: int = 0

    def check(self) -> None:
        from offroad.vlm import make_reasoner

        if isinstance(self.runs, bool) or not isinstance(self.runs, int) or self.runs < 1:
            raise ValueError(f"runs: expected a whole number >= 1, got {self.runs!r}")
        for r in self.reasoners:
            make_reasoner(r)
        if self.root is not None and not Path(self.root).is_dir():
            raise ValueError(
                f"root: expected a folder holding orfd/, rugd/ or o2dtd/, got {self.root}"
            )
        if self.sam2 is not None and self.sam2 != "random" and not Path(self.sam2).is_file():
            raise ValueError(f"sam2: expected a checkpoint file or 'random', got {self.sam2!r}")
        if self.sam2 is not None and not sam2_installed():
            raise ImportError(
                "sam2: SAM2 was asked for, but torch and sam2 are not installed here: "
                "pip install 'offroad[sam2]' (without --sam2, Table 1's SAM2 rows say so)"
            )

    @property
    def runs_used(self) -> int:
        return 1 if self.quick else self.runs

    @property
    def loop_models(self) -> list[str]:
        """The reasoners of the closed-loop runs (`quick`, with none given: the oracle only)."""
        return list(self.reasoners) or list(MODEL_FREE_LOOP[: 1 if self.quick else None])

    @property
    def frame_models(self) -> list[str]:
        return list(self.reasoners) or list(MODEL_FREE_FRAMES)


@dataclass
class Table:
    """One of the paper's tables: its title, a note on how ours were made, header and rows."""

    title: str
    note: str
    header: list[str]
    rows: list[list[str]]
    data: dict[str, Any] = field(default_factory=dict)

    def markdown(self) -> str:
        return "\n".join(
            [f"## {self.title}", "", self.note, "", markdown_table(self.header, self.rows)]
        )


Progress = Callable[[str], None]


def study_positions(n: int) -> list[int]:
    """The indices, in a set of `n` frames, at the shares of the paper's frames 88, 500, 1500,
    2000 of its 2000 (distinct where `n` allows)."""
    if n < 1:
        raise ValueError("frames: expected a simulated set of at least one frame")
    out: list[int] = []
    for f in PAPER_FRAMES:
        i = min(n - 1, round(f / PAPER_SET_SIZE * (n - 1)))
        while i in out and i < n - 1:
            i += 1
        out.append(i)
    return out


def make_sim_set(out: Path, s: PaperSettings) -> tuple[Path, Path, list[int]]:
    """The simulated set (`out/sim-set`: a drive's frames) and the study set (`out/study-set`:
    its frames at the paper's positions), and those positions."""
    from offroad.ros.export import export_sim

    frames, every = (12, 4) if s.quick else (1000, 2)
    sim = out / "sim-set"
    export_sim(sim, "trail-north", s.seed, frames, every)
    names = sorted(p.name for p in (sim / "images").glob("*.png"))
    picks = study_positions(len(names))
    study = out / "study-set"
    for folder in ("images", "masks"):
        (study / folder).mkdir(parents=True, exist_ok=True)
        for i in picks:
            shutil.copyfile(sim / folder / names[i], study / folder / names[i])
    return sim, study, picks


# --- 1. real time ------------------------------------------------------------------------------


def _timed(fn: Callable[[], object], repeats: int) -> float:
    """The median seconds of `repeats` calls of `fn`."""
    seconds = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        seconds.append(time.perf_counter() - t)
    return statistics.median(seconds)


def realtime(images: Sequence[np.ndarray], picks: Sequence[int], s: PaperSettings) -> Table:
    from offroad.config import PerceptionConfig
    from offroad.perception.classical import ClassicalSegmenter
    from offroad.perception.masks import postprocess, scaled_area_threshold
    from offroad.perception.pipeline import segment_frame
    from offroad.perception.prompts import prompt_grid

    cfg = PerceptionConfig()
    seg = ClassicalSegmenter()
    repeats = 1 if s.quick else 5
    generator, prompting, loop = [], [], []
    for image in images:
        h, w = image.shape[:2]
        points = prompt_grid(h, w, cfg.prompts_per_side, cfg.prompt_lo, cfg.prompt_hi)
        area = scaled_area_threshold(h, w, cfg.tau_area)

        def automatic(image: np.ndarray = image, area: float = area) -> object:
            labels = seg.labels(image)
            masks = labels[None] == np.unique(labels)[:, None, None]
            return postprocess(masks, cfg.tau_iou, area, cfg.first_id)

        def prompted(image: np.ndarray = image, points: np.ndarray = points, area: float = area):
            return postprocess(seg.segment(image, points), cfg.tau_iou, area, cfg.first_id)

        def pipeline(image: np.ndarray = image) -> object:
            return segment_frame(seg, image, cfg, draw=False)

        generator.append(_timed(automatic, repeats))
        prompting.append(_timed(prompted, repeats))
        loop.append(_timed(pipeline, repeats))
    h, w = images[0].shape[:2]
    rows = [
        [f"paper: {k} (SAM2, RTX 4070)", *(f"{v:.1f}" for v in vals)]
        for k, vals in PAPER_REALTIME.items()
    ]
    rows += [
        ["ours: classical, mask generator (whole image)", *(f"{v:.3f}" for v in generator)],
        ["ours: classical, point prompting (a mask a point)", *(f"{v:.3f}" for v in prompting)],
        ["ours: classical, point prompting as the loop runs it", *(f"{v:.3f}" for v in loop)],
    ]
    data: dict[str, Any] = {
        "classical": {"mask generator": generator, "point prompting": prompting, "loop": loop}
    }
    rows += _sam2_rows(images, s, data)
    header = [
        "s per frame",
        *(f"frame {f} (ours: {i})" for f, i in zip(PAPER_FRAMES, picks, strict=True)),
    ]
    note = (
        f"Our frames are {w} x {h} camera frames of the simulated set at the paper's positions "
        f"(its frame 88 of 2000 is our frame {picks[0]}, ...); the median of "
        f"{_n(repeats, 'timed run')} a frame, post-processing included (merge at IoU 0.5, the "
        "area filter). The classical "
        "mask generator segments the whole image, every segment a mask; its point prompting "
        "makes the mask under each of the 64 points; the loop takes every point's segment from "
        "one label image."
    )
    return Table(
        "Table 1. Real time: mask generator against point prompting", note, header, rows, data
    )


def _sam2_rows(
    images: Sequence[np.ndarray], s: PaperSettings, data: dict[str, Any]
) -> list[list[str]]:
    """SAM2's rows of Table 1 where torch and sam2 are installed (on the GPU when torch sees
    one), else one row saying how to install them."""
    if not sam2_installed():
        return [["ours: SAM2", *["not run: pip install 'offroad[sam2]'"] * len(images)]]
    import torch

    from offroad.bench import sam2_segment as sb

    device = "cuda" if torch.cuda.is_available() else "cpu"
    model, setup = sb.build_model(s.sam2 or "random", device=device)
    size = sb.CPU_SIZE if device == "cpu" else sb.GPU_SIZE
    return sam2_rows(model, setup, images, size, data)


def sam2_installed() -> bool:
    """Whether torch and sam2 (the `offroad[sam2]` extra) can be imported here."""
    import importlib.util

    return all(importlib.util.find_spec(m) is not None for m in ("torch", "sam2"))


def sam2_rows(
    model: Any,
    setup: Any,
    images: Sequence[np.ndarray],
    size: tuple[int, int],
    data: dict[str, Any],
    points_per_side: int | None = None,
) -> list[list[str]]:
    """Table 1's rows for the SAM2 `model` (`setup` from `offroad.bench.sam2_segment`): its
    automatic mask generator, point prompting one point a pass and ours batched, seconds per
    frame on `images` resized to `size` (W, H); the figures also go into `data["sam2"]`."""
    import cv2

    from offroad.bench import sam2_segment as sb

    frames = [cv2.resize(im, size, interpolation=cv2.INTER_AREA) for im in images]
    rows = sb.run(
        model, frames, methods=("amg", "per-point", "batched"), points_per_side=points_per_side
    )
    weights = "random weights" if setup.weights == "random" else setup.weights
    out = []
    for r in rows:
        data.setdefault("sam2", {})[r.method] = r.seconds
        out.append(
            [
                f"ours: SAM2 {setup.model} ({weights}, {setup.device}, "
                f"{size[0]} x {size[1]}), {r.label}"
            ]
            + [f"{v:.2f}" for v in r.seconds]
        )
    return out


# --- 2. reachability ---------------------------------------------------------------------------


def reachability(out: Path, s: PaperSettings, progress: Progress) -> Table:
    from offroad.bench import reach

    summaries = reach.run_suite(
        [sc for _, sc in ROUTES],
        s.loop_models,
        runs=s.runs_used,
        workers=s.workers,
        on_done=lambda r: progress(f"reach {r.scenario} {r.reasoner} seed {r.seed}: {r.reason}"),
    )
    rows_ = reach.table(summaries)
    reach.write(rows_, summaries, out / "reach")
    by = {(r["scenario"], r["reasoner"]): r for r in rows_}
    header = ["start to goal", "scenario", "paper: success, time (s)"]
    header += [f"ours: {m}" for m in s.loop_models]
    rows = []
    for route, scenario in ROUTES:
        rate, t = PAPER_REACH[route]
        row = [route, scenario, f"{100 * rate:.0f} %, {t:.2f}"]
        for m in s.loop_models:
            r = by[(scenario, m)]
            mean = r["mean_time_s"]
            row.append(
                f"{100 * float(r['success_rate']):.0f} % ({r['reached']}/{r['runs']}), "  # type: ignore[arg-type]
                + ("-" if mean is None else f"{mean:.2f}")
            )
        rows.append(row)
    note = (
        f"{_n(s.runs_used, 'run')} a route and reasoner (seeds {_seeds(s.runs_used)}: world "
        "details and sensor noise); time: the mean simulated seconds to the goal of the runs that "
        "reached it. Our S1 is on trail A at y = 8 m (A: trail A's far north, B: trail B's "
        "end); our S2 to C is the ditch scenario, from trail A at y = 50 m to a goal on A "
        "behind the simulated ditch (the paper's S2 is farther back than S1, ours is not: what "
        "it shares is the ditch on the way). Every run and each failure's report: reach/."
    )
    return Table("Table 2. Reachability", note, header, rows, {"table": rows_})


# --- 3 and 4. the prompt study and the best configurations --------------------------------------


def prompt_study(
    study_set: Path, out: Path, s: PaperSettings, progress: Progress
) -> tuple[Table, Any]:
    from offroad.eval import prompts as ev

    settings = ev.StudySettings(
        "generic",
        str(study_set.resolve()),
        None,
        "classical",
        s.frame_models,
        s.runs_used,
        task="open trail",
    )
    report = ev.evaluate(
        settings,
        out / "prompts",
        workers=1,
        on_row=lambda r: progress(f"prompts {getattr(r, 'model', '')} {getattr(r, 'prompt', '')}"),
    )
    header = ["model", *(ev.column_title(p) for p in ev.COLUMNS)]
    rows = [[f"paper: {m}", *(f"{v:g}" for v in vals)] for m, vals in PAPER_STUDY.items()]
    for m in s.frame_models:
        cells = report.cells[m]
        rows.append(
            [f"ours: {m}"]
            + [f"{5 * cells[p].total / max(1, cells[p].images):.1f}" for p in ev.COLUMNS]
        )
    n = max(c.images for c in report.cells[s.frame_models[0]].values())  # the study's frames
    model_free = (
        ""
        if s.reasoners
        else (
            " The model-free reasoners do not read the prompt's text: only SNP against MNP (one "
            "mask or several) changes what they answer, and the format nothing."
        )
    )
    note = (
        f"Columns: format (anno[tated], coll[age]), MNP / SNP, design (FC Full Context, G "
        f"General, S Specific), the paper's order. Ours: {n} frames of the simulated set at "
        f"the paper's positions, each combination asked {_n(s.runs_used, 'time')} an image, scored "
        "by the paper's rule (1: the drivable masks or enough of them; 0.5: and a non-drivable "
        "one; 0: every mask, or none drivable), the mean over the repeats summed over the "
        f"images and scaled to 5 (the paper's maximum).{model_free} Every answer: prompts/."
    )
    return Table("Table 3. The prompt study (score out of 5)", note, header, rows), report


def best_configurations(
    sim_set: Path, out: Path, s: PaperSettings, study: Any, progress: Progress
) -> Table:
    from offroad.eval import seg

    rows = [[f"paper: {m}", "-", f"{miou:.3f}", f"{t:.2f}"] for m, (miou, t) in PAPER_BEST.items()]
    data = {}
    for m in s.frame_models:
        prompt, _ = study.best(m)
        settings = seg.SegSettings(
            "generic", str(sim_set.resolve()), None, "classical", m, prompt, "open trail"
        )
        progress(f"table 4: {m} at {prompt} on the simulated set")
        report = seg.evaluate(settings, out / "best" / safe_name(m), workers=1)
        sm = report.summary
        data[m] = {"prompt": prompt, **asdict(sm)}
        rows.append([f"ours: {m}", prompt, f"{sm.mean_iou:.3f}", f"{sm.reason_ms / 1e3:.4f}"])
    frames = next(iter(data.values()))["frames"] if data else 0
    note = (
        f"Each model at its best combination of Table 3, over the whole simulated set ({frames} "
        "frames; the task: the open trail): the mean of the frames' IoU, and the mean seconds "
        "a call to the model took (the segmentation not included)."
    )
    header = ["model", "best combination", "mIoU", "mean inference (s)"]
    return Table("Table 4. VLMs at their best configuration", note, header, rows, data)


def _n(n: int, what: str) -> str:
    return f"{n} {what}" + ("" if n == 1 else "s")


def _seeds(n: int) -> str:
    return "0" if n == 1 else f"0 to {n - 1}"


# --- 5 and 6. real datasets ---------------------------------------------------------------------


def real_datasets(out: Path, s: PaperSettings, progress: Progress) -> tuple[Table, Table]:
    from offroad.eval import seg

    root = None if s.root is None else Path(s.root)
    found = {d: root / d for d in DATASETS if root is not None and (root / d).is_dir()}
    ious: dict[str, dict[str, float | None]] = {}
    for m in s.frame_models:
        ious[m] = {}
        for d in DATASETS:
            if d not in found:
                ious[m][d] = None
                continue
            best_of = s.runs_used if d == "rugd" else 1
            settings = seg.SegSettings(
                d,
                str(found[d].resolve()),
                None,
                "classical",
                m,
                MAIN_PROMPT,
                DATASET_TASKS[d],
                best_of,
            )
            progress(f"table 5: {m} on {d}")
            report = seg.evaluate(settings, out / "datasets" / d / safe_name(m), workers=1)
            ious[m][d] = report.summary.dataset_iou

    def cell(v: float | None, d: str) -> str:
        if v is not None:
            return f"{v:.4f}"
        if root is None:
            return NOT_RUN_DATA
        return f"not run: no {d}/ under --root"

    header = ["method", *(DATASET_TITLES[d] for d in DATASETS)]
    rows = [[f"paper: {k}", *(f"{v:.4f}" for v in vals)] for k, vals in PAPER_DATASETS.items()]
    rows += [[f"ours: {m}", *(cell(ious[m][d], d) for d in DATASETS)] for m in s.frame_models]
    model_free = (
        ""
        if s.reasoners
        else (
            " The oracle reads the ground truth (an upper bound of the segmentation, not a "
            "result); the heuristic reads no label."
        )
    )
    note = (
        f"Drivable IoU from one confusion matrix over a dataset's frames (ORFD's convention), "
        f"the classical segmenter, the paper's main prompt (`{MAIN_PROMPT}`): ORFD and O2DTD "
        f"asked for the open trail, RUGD for the drivable area (its own drivable classes), RUGD "
        f"the best of {_n(s.runs_used, 'ask')} an image (the paper: best of 5).{model_free}"
    )
    t5 = Table("Table 5. Real datasets: drivable IoU", note, header, rows, {"iou": ious})
    rows6 = [[f"paper: {k}", f"{v:.4f}"] for k, v in PAPER_AVERAGE.items()]
    for m in s.frame_models:
        got = [v for v in ious[m].values() if v is not None]
        if not got:
            rows6.append([f"ours: {m}", NOT_RUN_DATA if root is None else "not run: no dataset"])
        else:
            over = ", ".join(DATASET_TITLES[d] for d in DATASETS if ious[m][d] is not None)
            label = "" if len(got) == len(DATASETS) else f" (over {over} only)"
            rows6.append([f"ours: {m}", f"{sum(got) / len(got):.4f}{label}"])
    note6 = "The mean of Table 5's three IoUs; the paper's baselines as it reports them."
    t6 = Table(
        "Table 6. Average over ORFD, RUGD and O2DTD", note6, ["method", "average IoU"], rows6
    )
    return t5, t6


# --- the report ---------------------------------------------------------------------------------


def _commit() -> str:
    """The short commit of the checkout this module runs from; "unknown" for an installed
    package (whose folder may lie inside some other repository, whose commit is not ours)."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "--show-toplevel", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    lines = out.stdout.split()
    if out.returncode or len(lines) != 2 or Path(lines[0]).resolve() / "python" / "offroad" != here:
        return "unknown"
    return lines[1]


def check_out(out: Path) -> None:
    from offroad.files import check_folder

    check_folder(out, "out")
    if out.is_dir() and any(out.iterdir()):
        raise ValueError(f"out: {out} is not empty; expected a new or empty folder for the report")


def run_paper(
    s: PaperSettings, out: Path, command: str = "offroad paper", progress: Progress | None = None
) -> Path:
    """Makes every table into `out` (a new or empty folder) and writes `out/report.md` and
    `out/report.json` (both whole or not at all, after every table is made)."""
    from offroad.bench.report import cpu
    from offroad.eval.datasets import read_rgb

    s.check()
    check_out(out)
    say = progress or (lambda _: None)
    started = time.perf_counter()
    say("simulated set: driving trail-north")
    sim, study, picks = make_sim_set(out, s)
    images = [read_rgb(p) for p in sorted((study / "images").glob("*.png"))]
    say("table 1: real time")
    tables = [realtime(images, picks, s)]
    say("table 2: reachability")
    tables.append(reachability(out, s, say))
    say("table 3: the prompt study")
    t3, study_report = prompt_study(study, out, s, say)
    tables.append(t3)
    say("table 4: best configurations")
    tables.append(best_configurations(sim, out, s, study_report, say))
    say("tables 5 and 6: real datasets")
    tables += list(real_datasets(out, s, say))
    minutes = (time.perf_counter() - started) / 60
    machine = cpu().line()
    header = [
        "# The paper's tables, reproduced",
        "",
        'Nasser et al., "Visual Prompt Based Reasoning for Offroad Mapping and Navigation using '
        'Multimodal LLMs": each of its tables with its figures (measured on its hardware: RTX '
        "4070 / RTX 3090, i9-9900K) and ours side by side.",
        "",
        f"- Command: `{command}`",
        f"- Settings: {json.dumps(asdict(s))}",
        f"- Models: {', '.join(s.frame_models)}"
        + ("" if s.reasoners else " (model-free reasoners: no --reasoner was given)"),
        f"- Machine: {machine}; {platform.platform()}",
        f"- Date: {datetime.date.today().isoformat()}; offroad commit {_commit()}; "
        f"{minutes:.1f} min",
        f"- Simulated set: {len(list((sim / 'images').glob('*.png')))} frames of a drive "
        f"(trail-north, seed {s.seed}) in sim-set/; the study's frames in study-set/.",
        "",
    ]
    text = "\n".join(header + [t.markdown() + "\n" for t in tables])
    write_json(
        out / "report.json",
        {
            "settings": asdict(s),
            "command": command,
            "machine": machine,
            "minutes": minutes,
            "tables": [asdict(t) for t in tables],
        },
    )
    write_atomic(out / "report.md", text)
    return out / "report.md"
