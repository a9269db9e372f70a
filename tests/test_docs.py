"""The docs tell the truth about the command line and about themselves: every `offroad ...`
command that README.md and docs/*.md show (in code blocks and inline code) names a command that
exists and only options it has, README.md names every command and stays short, and every
relative link (and the heading it points at) exists."""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path

import pytest
import typer.main
from typer.testing import CliRunner

from offroad.cli import app

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
README_MAX_LINES = 250

FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```", re.M | re.S)
INLINE = re.compile(r"`([^`]+)`")  # may wrap onto the next line
# The executable: `offroad` alone or at the end of a path (`.venv/bin/offroad`), then a space
# or the end; `offroad.planner`, `offroad[ray]` and `offroad/ros` are not it.
EXECUTABLE = re.compile(r"(?:^|(?<=[\s/]))offroad(?=\s|$)")
OPTION = re.compile(r"(?<![\w-])--[A-Za-z][\w-]*")
SUBCOMMANDS = re.compile(r"^[a-z][a-z0-9-]*(\|[a-z][a-z0-9-]*)*$")  # `run`, `run|export|info`
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
HEADING = re.compile(r"^#{1,6}\s+(.*?)\s*#*\s*$", re.M)


def code_blocks(text: str) -> list[tuple[str, str]]:
    """(language, body) of every fenced code block."""
    return [(m.group(1).strip(), m.group(2)) for m in FENCE.finditer(text)]


def prose(text: str) -> str:
    """The text without its fenced code blocks."""
    return FENCE.sub("", text)


def shell_lines(body: str) -> list[str]:
    """The lines of a shell block, with backslash continuations joined."""
    return body.replace("\\\n", " ").splitlines()


def commands_in(line: str) -> list[str]:
    """Each `offroad ...` command in a line of text: from the executable to the next one, to a
    `&&` or to the end of the line (a trailing comment that lists options is kept: it documents
    that command's options)."""
    starts = [m.end() for m in EXECUTABLE.finditer(line)]
    found = []
    for i, start in enumerate(starts):
        end = starts[i + 1] - len("offroad") if i + 1 < len(starts) else len(line)
        found.append(line[start:end].split("&&")[0])
    return found


def documented_commands() -> dict[tuple[str, ...], dict[str, set[str]]]:
    """Every command path shown in the docs, with the options shown for it and where."""
    shown: dict[tuple[str, ...], dict[str, set[str]]] = {}
    for doc in DOCS:
        text = doc.read_text()
        lines = [
            line
            for lang, body in code_blocks(text)
            if lang not in ("python", "py", "json", "toml", "yaml")
            for line in shell_lines(body)
        ]
        spans = [" ".join(span.split()) for span in INLINE.findall(prose(text))]
        lines += [span for span in spans if EXECUTABLE.search(span)]
        for line in lines:
            for rest in commands_in(line):
                for path, options in split_command(rest):
                    seen = shown.setdefault(path, {})
                    seen.setdefault("", set()).add(doc.name)
                    for option in options:
                        seen.setdefault(option, set()).add(doc.name)
    return shown


@cache
def click_root() -> object:
    return typer.main.get_command(app)


def split_command(rest: str) -> list[tuple[tuple[str, ...], list[str]]]:
    """The command paths (subcommand names after `offroad`) of the rest of a command line, with
    its `--options`. `bag run|export|info` is three paths; a word after a group that names none
    of its commands is kept in the path, so that its `--help` fails."""
    words = rest.split()
    options = [o.split("=")[0] for o in OPTION.findall(rest)]
    paths: list[tuple[str, ...]] = [()]
    while words and SUBCOMMANDS.match(words[0]):
        if not all(hasattr(command_at(p), "commands") for p in paths):
            break  # the command's argument, not a subcommand
        names = words.pop(0).split("|")
        paths = [(*p, n) for p in paths for n in names]
        if any(command_at(p) is None for p in paths):
            break  # no such command: kept, so that its --help fails
    return [(p, options) for p in paths]


def command_at(path: tuple[str, ...]) -> object:
    command = click_root()
    for name in path:
        command = getattr(command, "commands", {}).get(name)
        if command is None:
            return None
    return command


def command_options(path: tuple[str, ...]) -> set[str]:
    """Every option name the command at `path` accepts (both spellings of a flag)."""
    command = command_at(path)
    names = {"--help"}
    for param in command.params:  # type: ignore[attr-defined]
        names.update(o for o in (*param.opts, *param.secondary_opts) if o.startswith("--"))
    return names


SHOWN = documented_commands()


@pytest.mark.parametrize("path", sorted(SHOWN), ids=lambda p: " ".join(("offroad", *p)))
def test_command_help_and_options(path: tuple[str, ...]) -> None:
    result = CliRunner().invoke(app, [*path, "--help"], prog_name="offroad")
    assert result.exit_code == 0, f"offroad {' '.join(path)} --help: {result.output}"
    accepted = command_options(path)
    for option, where in SHOWN[path].items():
        if not option:
            continue
        # An option the command takes, or one its help names (`offroad ros --ros-args`).
        assert option in accepted or option in result.output, (
            f"offroad {' '.join(path)} has no {option} (shown in {', '.join(sorted(where))})"
        )


def every_command(command: object, path: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """Every command and group of the app, as paths."""
    subcommands = getattr(command, "commands", {})
    return [path] + [p for n, c in subcommands.items() for p in every_command(c, (*path, n))]


def test_readme_names_every_command() -> None:
    missing = [
        "offroad " + " ".join(path)
        for path in every_command(click_root())[1:]
        if "README.md" not in SHOWN.get(path, {}).get("", set())
    ]
    assert not missing, f"README.md's table of commands lacks {', '.join(missing)}"


def test_readme_is_short() -> None:
    lines = (ROOT / "README.md").read_text().count("\n")
    assert lines <= README_MAX_LINES, f"README.md has {lines} lines (at most {README_MAX_LINES})"


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)
    return re.sub(r"[^\w\- ]", "", text.lower()).replace(" ", "-")


def anchors(doc: Path) -> set[str]:
    return {slug(h) for h in HEADING.findall(prose(doc.read_text()))}


@pytest.mark.parametrize("doc", DOCS, ids=lambda d: str(d.relative_to(ROOT)))
def test_relative_links_exist(doc: Path) -> None:
    for target in LINK.findall(prose(doc.read_text())):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto:
            continue
        file, _, anchor = target.partition("#")
        path = (doc.parent / file).resolve() if file else doc
        assert path.exists(), f"{doc.name}: {target} points to no file"
        if anchor and path.suffix == ".md":
            assert anchor in anchors(path), f"{doc.name}: {target}: no such heading"
