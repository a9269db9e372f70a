"""The `offroad` command line: the worked example and the benchmarks."""

from __future__ import annotations

import sys
from enum import Enum
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

app = typer.Typer(help="offroad: zero-shot off-road navigation.", no_args_is_help=True)
bench_app = typer.Typer(help="Benchmarks against plain-numpy baselines.", no_args_is_help=True)
app.add_typer(bench_app, name="bench")
# Piped or captured output gets room for the whole table instead of the 80-column default.
console = Console(width=None if sys.stdout.isatty() else 110)


class CloudChoice(str, Enum):
    """Which clouds `bench voxelize` runs."""

    camera = "camera"
    uniform = "uniform"
    both = "both"


@app.command()
def example(
    out: Annotated[Path, typer.Option(help="Folder for grid.png.")] = Path("out/example"),
    seed: Annotated[int, typer.Option(help="Seed of the scene and the sensor noise.")] = 0,
) -> None:
    """Simulate one labelled camera frame, voxelise it into a 600 x 600 grid, write a PNG."""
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
    console.print(f"grid image: {result.png}")


@bench_app.command("voxelize")
def bench_voxelize(
    points: Annotated[int, typer.Option(min=1, help="Points per cloud.")] = 1_000_000,
    repeats: Annotated[int, typer.Option(min=1, help="Timed calls of each.")] = 15,
    cloud: Annotated[CloudChoice, typer.Option(help="Which cloud(s).")] = CloudChoice.both,
) -> None:
    """Time offroad's voxelize against the fastest numpy version of the same rule."""
    from offroad.bench import voxelize as bench

    kinds = bench.CLOUDS if cloud is CloudChoice.both else (cloud.value,)
    rows = [bench.bench_cloud(kind, points, repeats) for kind in kinds]
    console.print(bench.table(rows, repeats))
    console.print(bench.variants_line(rows))
