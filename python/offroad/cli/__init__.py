"""The `offroad` command line: the closed-loop demo, the worked example, segmentation, the
evaluations, the benchmarks, bags and ROS, the simulator's datasets and the labelling tool.
This module builds the root `app`; each command group has its own module, over `common`
(console, shared options, user errors), `tables` (what is printed) and `progress`."""

from __future__ import annotations

import typer

from offroad.cli import bag, bench, demo, evaluation, label, segment, sim

app = typer.Typer(help="offroad: zero-shot off-road navigation.", no_args_is_help=True)
app.command()(demo.demo)
app.command()(demo.example)
app.command()(segment.segment)
app.command(context_settings=bag.ROS_CONTEXT)(bag.ros)
app.command()(label.label)
app.add_typer(bench.app, name="bench")
app.add_typer(evaluation.app, name="eval")
app.add_typer(bag.app, name="bag")
app.add_typer(sim.app, name="sim")

__all__ = ["app"]
