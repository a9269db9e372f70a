"""The progress bars of the long commands: the demo's drive, an evaluation's images and a bag
run's frames. Each is a context manager that yields the callbacks the library reports to."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, NamedTuple

from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from offroad.cli.common import console

if TYPE_CHECKING:
    from offroad.navigation import Navigator


@contextmanager
def drive(scenario: str) -> Iterator[Callable[[Navigator], None]]:
    """A bar of the distance covered towards the goal, with the time and the reasoner calls,
    refreshed every 20 steps; yields the navigator's `on_step`."""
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

        yield on_step


class Callbacks(NamedTuple):
    """What an evaluation reports its progress to: `on_start(total, already_done)` and
    `on_row(row)`."""

    on_start: Callable[[int, int], None]
    on_row: Callable[[object], None]


@contextmanager
def images(what: str) -> Iterator[Callbacks]:
    """A bar of the images done out of all, saying how many a resumed run found done."""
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

    with bar:
        yield Callbacks(on_start, lambda _: bar.advance(task))


@contextmanager
def frames(what: str) -> Iterator[Callable[[int, object], None]]:
    """A count of the frames done; yields the bag run's `on_frame(frames, stack)`."""
    with Progress(console=console) as bar:
        task = bar.add_task(what, total=None)
        yield lambda n, _stack: bar.update(task, completed=n)
