"""`offroad paper`: the paper's six tables, with its figures and ours side by side, in one
report (`offroad.paper`)."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Annotated

import typer

from offroad.cli.common import console, say, user_errors


def paper(
    out: Annotated[Path, typer.Option(help="A new or empty folder for report.md and its runs.")],
    reasoner: Annotated[
        list[str] | None,
        typer.Option(
            help="A model for the model rows (repeatable): a reasoner spec such as "
            "'openai:MODEL[@BASE_URL]' [default: the model-free oracle, oracle:0.1 and "
            "heuristic]."
        ),
    ] = None,
    runs: Annotated[
        int,
        typer.Option(
            min=1, help="Runs per route, asks per prompt and image, RUGD's best-of (the paper: 5)."
        ),
    ] = 5,
    sam2: Annotated[
        str | None,
        typer.Option(
            help="SAM2 weights for Table 1: a checkpoint or 'random' [default: random weights "
            "where SAM2 is installed]."
        ),
    ] = None,
    root: Annotated[
        Path | None,
        typer.Option(
            help="A folder with orfd/, rugd/, o2dtd/ (any of them) for Tables 5 and 6 "
            "[default: $OFFROAD_DATA, when set; else their rows say 'not run']."
        ),
    ] = None,
    quick: Annotated[
        bool, typer.Option(help="Every table from a short drive and one run each (minutes).")
    ] = False,
    workers: Annotated[
        int | None,
        typer.Option(min=1, help="Processes for the closed-loop runs [default: one per core]."),
    ] = None,
) -> None:
    """Reproduce the paper's tables: real time, reachability, the prompt study, the VLMs at
    their best configuration, drivable IoU on real datasets and its average against the
    paper's baselines; writes OUT/report.md (the paper's figures beside ours, the command, the
    machine and the date) and OUT/report.json."""
    from offroad.eval import datasets
    from offroad.paper import PaperSettings, run_paper

    base = root if root is not None else datasets.data_dir()
    settings = PaperSettings(
        list(reasoner or []),
        runs,
        sam2,
        None if base is None else str(base.expanduser()),
        quick,
        workers,
    )
    command = "offroad " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    with (
        user_errors(ValueError, TypeError, ImportError, prefix="error: "),
        console.status("offroad paper") as status,
    ):
        report = run_paper(settings, out, command, lambda line: status.update(line))
    say(f"wrote {report} and {report.with_suffix('.json')}")
