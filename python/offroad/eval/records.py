"""How evaluations keep their results: `RunLog`, a JSON-lines log appended as each task
finishes (so an interrupted run resumes where it stopped), and the markdown tables of reports.
The atomic writers live in `offroad.files`."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from offroad.files import write_atomic


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


class RunLog:
    """A run's finished tasks in `path` (JSON lines): a header line with the run's `settings`,
    then one `{"key": ..., "row": {...}}` line per task, appended, flushed and synced as each
    finishes. Opening an existing log with the same settings resumes it (`done` holds its rows;
    a last line cut short by a crash is dropped); other settings are refused, naming the
    difference, unless `fresh` starts over."""

    def __init__(self, path: Path, settings: Mapping[str, Any], fresh: bool = False):
        self.path = path
        self.settings = json.loads(json.dumps(dict(settings)))
        self.done: dict[str, dict[str, Any]] = {}
        if path.exists() and not fresh:
            self._resume()
        else:
            write_atomic(path, json.dumps({"settings": self.settings}) + "\n")

    def _resume(self) -> None:
        text = self.path.read_text()
        lines = text.split("\n")
        try:
            header = json.loads(lines[0])["settings"]
        except (ValueError, KeyError, TypeError):
            raise ValueError(
                f"out: {self.path} is not a run log of offroad's (pass --fresh to replace it)"
            ) from None
        if header != self.settings:
            diff = sorted(
                k for k in set(header) | set(self.settings) if header.get(k) != self.settings.get(k)
            )
            raise ValueError(
                f"out: {self.path} holds a run with other settings ({', '.join(diff)}); pass "
                "--fresh to start over or choose another --out"
            )
        good = [lines[0]]
        for line in lines[1:]:
            if not line.strip():
                continue
            try:
                entry = json.loads(line)
                self.done[str(entry["key"])] = entry["row"]
            except (ValueError, KeyError, TypeError):
                break  # a line cut short by a crash: that task runs again
            good.append(line)
        if len(good) != len([ln for ln in lines if ln.strip()]) or not text.endswith("\n"):
            write_atomic(self.path, "\n".join(good) + "\n")

    def add(self, key: str, row: Mapping[str, Any]) -> None:
        line = json.dumps({"key": key, "row": dict(row)})
        with self.path.open("a") as f:
            f.write(line + "\n")
            f.flush()
            os.fsync(f.fileno())
        self.done[key] = json.loads(json.dumps(dict(row)))
