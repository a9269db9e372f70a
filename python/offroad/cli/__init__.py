"""The `offroad` command line: the closed-loop demo, the worked example, segmentation, the
evaluations, the benchmarks, bags and ROS, the simulator's datasets and the labelling tool.
This module builds the root `app`; each command group has its own module, over `common`
(console, shared options, user errors), `tables` (what is printed) and `progress`."""

from __future__ import annotations

import os
import sys
import tempfile
import time
import traceback
from pathlib import Path

import typer

from offroad.cli import bag, bench, demo, evaluation, label, paper, segment, sim
from offroad.cli.common import HelpGroup

app = typer.Typer(
    cls=HelpGroup, help="offroad: zero-shot off-road navigation.", no_args_is_help=True
)
app.command()(demo.demo)
app.command()(demo.example)
app.command()(segment.segment)
app.command(context_settings=bag.ROS_CONTEXT)(bag.ros)
app.command()(label.label)
app.command()(paper.paper)
app.add_typer(bench.app, name="bench")
app.add_typer(evaluation.app, name="eval")
app.add_typer(bag.app, name="bag")
app.add_typer(sim.app, name="sim")


def main() -> None:
    """The `offroad` console script: `app`, with an unexpected internal error (a bug: user
    errors are one line and exit 2 already) printed as one line that says where its full
    report was written, exit 1. Reports go to $OFFROAD_REPORT_DIR, else the temporary folder."""
    try:
        app(prog_name="offroad")
    except Exception as e:
        folder = Path(os.environ.get("OFFROAD_REPORT_DIR") or tempfile.gettempdir())
        report = folder / f"offroad-error-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}.txt"
        text = f"offroad {' '.join(sys.argv[1:])}\n\n{traceback.format_exc()}"
        try:
            folder.mkdir(parents=True, exist_ok=True)
            report.write_text(text)
            where = f"the full report is in {report}"
        except OSError as w:
            where = f"no report could be written to {folder} ({w.strerror or w})"
        print(
            f"offroad: internal error: {type(e).__name__}: {e} ({where}; please include it "
            "in a bug report)",
            file=sys.stderr,
        )
        sys.exit(1)


__all__ = ["app", "main"]
