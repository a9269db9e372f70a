"""What every `offroad` command shares: the console, the options several commands spell the same
way, the parsing of number lists, and the one way a user error ends a command (one printed line
and exit code 2)."""

from __future__ import annotations

import inspect
import math
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, NoReturn

import typer
from rich.console import Console
from rich.markup import escape
from typer.core import TyperGroup

if TYPE_CHECKING:
    # typer's own copy of click, which its commands are made of.
    from typer._click import Command, Context

    from offroad.viewer import RerunOutput

# Piped or captured output gets room for the whole table instead of the 80-column default.
console = Console(width=None if sys.stdout.isatty() else 110)

USER_ERROR = 2  # the exit code of a bad argument, file or setting


def first_paragraph(text: str) -> str:
    """The first paragraph of a docstring as one line."""
    return " ".join(inspect.cleandoc(text).split("\n\n")[0].split())


def readable_help(command: Command) -> Command:
    """`command`'s help as typer's rich formatting should show it, once: square brackets that
    rich would read as markup (`[default: 5]`, `offroad[ray]`, `MODEL[@BASE_URL]`) escaped, in
    its own text and its options'; and its line in a group's listing (`short_help`) the first
    paragraph of its text as one line, which typer would otherwise break where the docstring's
    lines end."""
    if getattr(command, "_readable_help", False):
        return command
    if command.help:
        command.short_help = escape(first_paragraph(command.help))
        command.help = escape(inspect.cleandoc(command.help))
    for param in command.params:
        text = getattr(param, "help", None)
        if text:
            param.help = escape(text)  # type: ignore[attr-defined]
    command._readable_help = True  # type: ignore[attr-defined]
    return command


class HelpGroup(TyperGroup):
    """The command groups of `offroad`: every subcommand's help made readable
    (`readable_help`) as it is looked up, for its own --help and for the group's listing."""

    def get_command(self, ctx: Context, cmd_name: str) -> Command | None:
        command = super().get_command(ctx, cmd_name)
        return None if command is None else readable_help(command)


SegmenterOpt = Annotated[
    str,
    typer.Option(help="'classical', 'sam2:CHECKPOINT[:CONFIG]' or 'sam2:random[:SIZE]'."),
]
TaskOpt = Annotated[str, typer.Option(help="'drivable area' or 'open trail'.")]
PromptOpt = Annotated[
    str, typer.Option(help="DESIGN-KIND-FORMAT, e.g. general-snp-annotated or main-mnp-collage.")
]
PromptSetOpt = Annotated[
    str,
    typer.Option(help="The prompts' wording: 'paper' (the paper's, word for word) or 'offroad'."),
]
TerrainOpt = Annotated[
    str | None,
    typer.Option(
        help="What a Specific prompt names, comma-separated (e.g. 'the dirt path,the grass "
        "path'; default: 'the dirt path' for the open trail, the drivable classes otherwise)."
    ),
]


def terrain_list(terrain: str | None) -> list[str] | None:
    """The --terrain phrases as a list (None: the task's default)."""
    return None if terrain is None else [t.strip() for t in terrain.split(",")]


DatasetOpt = Annotated[str, typer.Option(help="orfd, rugd, rellis3d, o2dtd or generic.")]
RootOpt = Annotated[
    Path | None,
    typer.Option(help="The dataset's folder (default: $OFFROAD_DATA/DATASET, when that is set)."),
]
DrivableOpt = Annotated[
    str | None,
    typer.Option(help="Drivable classes, comma-separated: RUGD names, RELLIS-3D or O2DTD ids."),
]
WorkersOpt = Annotated[
    int, typer.Option(min=1, help="Processes on this machine (1: in this process).")
]
RayOpt = Annotated[
    str | None,
    typer.Option(help="Run on a Ray cluster: its address, 'auto', or 'local' (pip offroad[ray])."),
]
FreshOpt = Annotated[bool, typer.Option(help="Start over instead of resuming OUT.")]
SkipBadOpt = Annotated[
    bool,
    typer.Option(
        help="Go on past a bad image or mask (unreadable, truncated, wrong size or channels); "
        "the report lists what was skipped and why."
    ),
]
LimitOpt = Annotated[int | None, typer.Option(min=1, help="Only the first N images.")]
ImageTopicOpt = Annotated[str, typer.Option(help="sensor_msgs/Image or CompressedImage topic.")]
CloudTopicOpt = Annotated[
    str, typer.Option(help="Organised sensor_msgs/PointCloud2, pixel-aligned with the image.")
]
OdomTopicOpt = Annotated[
    str | None,
    typer.Option(help="nav_msgs/Odometry, PoseStamped or PoseWithCovarianceStamped ('' none)."),
]

RerunOpt = Annotated[
    Path | None,
    typer.Option(
        metavar="FILE.rrd",
        help="Record every perception tick for the Rerun viewer in this file (needs the "
        "offroad[rerun] extra; open it with: rerun FILE.rrd).",
    ),
]
RerunServeOpt = Annotated[
    bool,
    typer.Option(
        "--rerun-serve",
        help="Stream the same recording live over gRPC, on all interfaces, while the command "
        "runs (connect a viewer with: rerun --connect URL, the URL it prints).",
    ),
]
DEFAULT_RERUN_PORT = 9876  # rerun's own default
RerunPortOpt = Annotated[
    int | None,
    typer.Option(
        min=1, max=65535, help=f"With --rerun-serve: the port [default: {DEFAULT_RERUN_PORT}]."
    ),
]


def say(*lines: str) -> None:
    """Prints each line as it is (no highlighting)."""
    for line in lines:
        console.print(line, highlight=False)


def fail(message: str, code: int = USER_ERROR) -> NoReturn:
    """Ends the command: `message` printed as one line (never wrapped, however long its file
    names), then exit code `code`."""
    console.print(message, markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(code) from None


@contextmanager
def user_errors(
    *kinds: type[Exception], prefix: str = "", code: int = USER_ERROR
) -> Iterator[None]:
    """Turns an exception of `kinds` raised in the block into one line, `prefix` then the
    exception's message, and exit code `code`; anything else propagates."""
    try:
        yield
    except kinds as e:
        fail(f"{prefix}{e}", code)


@contextmanager
def rerun_output(
    path: Path | None, serve: bool, port: int | None, name: str
) -> Iterator[RerunOutput | None]:
    """The Rerun recording `--rerun PATH` and `--rerun-serve` ask for (None when neither does):
    bad options end the command as user errors; the .rrd is named when the block ends well and
    removed when it fails."""
    if port is not None and not serve:
        fail("--rerun-port: only with --rerun-serve")
    if path is None and not serve:
        yield None
        return
    from offroad.viewer import open_output

    with user_errors(ValueError, ImportError):
        output = open_output(path, (port or DEFAULT_RERUN_PORT) if serve else None, name)
    if output.url is not None:
        say(f"streaming the run to Rerun at {output.url} (connect: rerun --connect {output.url})")
    ok = False
    try:
        yield output
        ok = True
    finally:
        output.close(ok)


def numbers(text: str | None, n: int, arg: str) -> tuple[float, ...] | None:
    """`text` as `n` finite numbers separated by commas or spaces (None for None); a user error
    naming `arg` otherwise."""
    if text is None:
        return None
    try:
        v = tuple(float(a) for a in text.replace(",", " ").split())
    except ValueError:
        v = ()
    if len(v) != n or not all(math.isfinite(a) for a in v):
        fail(f"{arg}: expected {n} numbers separated by commas, got {text!r}")
    return v


def point(text: str | None, arg: str) -> tuple[float, float] | None:
    """`text` as an 'X,Y' point (None for None); a user error naming `arg` otherwise."""
    v = numbers(text, 2, arg)
    return None if v is None else (v[0], v[1])
