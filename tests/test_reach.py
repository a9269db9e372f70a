"""`offroad bench reach`: the seeds it takes, its table, and the failure report of a run that
does not reach its goal (class, where it stopped, the last plans and searches, a picture)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from offroad.bench import failures
from offroad.bench.reach import RunSummary, markdown, parse_seeds, table, write
from offroad.cli import app
from offroad.config import NavConfig
from offroad.navigation import Navigator
from offroad.perception.segmenters import make_segmenter
from offroad.sim.world import build
from offroad.vlm.specs import make_reasoner


@pytest.mark.parametrize(
    ("text", "seeds"),
    [("0-9", list(range(10))), ("40,41,42", [40, 41, 42]), ("3", [3]), ("0-2, 7,1", [0, 1, 2, 7])],
)
def test_seeds_are_ranges_and_lists(text: str, seeds: list[int]) -> None:
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("text", ["", "a", "5-2", "-3", "1,,2", "0-1e9", "0-999999999"])
def test_bad_seeds_are_refused_naming_the_option(text: str) -> None:
    with pytest.raises(ValueError, match="seeds: expected"):
        parse_seeds(text)


def test_runs_and_seeds_together_are_refused() -> None:
    result = CliRunner().invoke(app, ["bench", "reach", "--runs", "2", "--seeds", "0-1"])
    assert result.exit_code == 2
    assert "--runs, --seeds" in result.output


def test_bad_seeds_on_the_command_line_exit_2() -> None:
    result = CliRunner().invoke(app, ["bench", "reach", "--seeds", "x", "--scenario", "short"])
    assert result.exit_code == 2
    assert "seeds: expected" in result.output


@pytest.fixture(scope="module")
def failed_run() -> tuple[Navigator, object]:
    """A run cut short by its time limit while it drives: 8 s on `short`, which takes about
    17 s (its first 5 s are spent at the start: a misjudged view, forgotten)."""
    world, scen = build("short", 0)
    nav = Navigator(
        world,
        scen,
        make_segmenter("classical"),
        make_reasoner("oracle"),
        config=NavConfig(max_time=8.0),
    )
    return nav, nav.run()


def test_a_failed_run_gets_a_report_with_a_picture(failed_run: tuple[Navigator, object]) -> None:
    nav, result = failed_run
    assert not result.reached  # type: ignore[attr-defined]
    f = failures.diagnose(nav, result)
    assert f.kind.startswith("time limit")
    assert f.reason == "time limit (8 s)"
    assert f.searches and all(s["planner"] and s["outcome"] for s in f.searches)
    assert f.global_path and f.trajectory
    x, y, _ = f.pose
    assert np.hypot(x - nav.state.x, y - nav.state.y) < 1e-2
    img = cv2.imdecode(np.frombuffer(f.picture, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None and img.shape[0] > 200 and img.shape[1] > 2 * 200
    # The footprint (yellow) is drawn at the centre of both panels.
    yellow = (img[..., 0] < 60) & (img[..., 1] > 180) & (img[..., 2] > 220)
    assert yellow[:, : img.shape[1] // 2].any() and yellow[:, img.shape[1] // 2 :].any()


def test_the_report_is_written_beside_the_table(
    failed_run: tuple[Navigator, object], tmp_path: Path
) -> None:
    nav, result = failed_run
    f = failures.diagnose(nav, result)
    ok = RunSummary("short", "oracle", 1, True, "reached the goal", 12.0, 9.0, 3, 0, {}, None)
    bad = RunSummary("short", "oracle", 0, False, f.reason, 3.0, 2.0, 1, 0, {}, f)
    rows = table([bad, ok])
    assert rows[0]["reached"] == 1 and rows[0]["failed_seeds"] == [0]
    assert f.kind in markdown(rows)
    stale = tmp_path / "failures" / "old-run-9.png"
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"x")
    write(rows, [bad, ok], tmp_path)
    report = (tmp_path / "failures.md").read_text()
    assert f"## short, oracle, seed 0: {f.kind}" in report
    assert "(failures/short-oracle-0.png)" in report
    assert "last Hybrid A* searches" in report
    assert (tmp_path / "failures" / "short-oracle-0.png").read_bytes() == f.picture
    assert not stale.exists()  # only this run's failures
    data = json.loads((tmp_path / "reach.json").read_text())
    assert data["runs"][0]["failure"]["kind"] == f.kind
    assert "picture" not in data["runs"][0]["failure"]


def test_no_failures_says_so(tmp_path: Path) -> None:
    ok = RunSummary("short", "oracle", 0, True, "reached the goal", 12.0, 9.0, 3, 0, {}, None)
    write(table([ok]), [ok], tmp_path)
    assert "None: every run reached its goal" in (tmp_path / "failures.md").read_text()


@pytest.mark.parametrize(
    ("reason", "outcomes", "faults", "kind"),
    [
        ("hit a hazard at (1.0, 2.0)", ["found"], {}, "collision"),
        ("left the world", [], {}, "left the world"),
        ("did not move for 25 s", ["budget_exhausted"] * 4, {}, "stalled: budget_exhausted"),
        ("did not move for 25 s", ["unreachable", "found"], {}, "stalled: unreachable"),
        ("did not move for 25 s", [], {"no global path": 9}, "stalled: no global path"),
        ("no nearer the goal for 90 s", ["found"] * 5, {}, "no progress: plans found"),
        ("time limit (180 s)", ["found"], {"reasoner": 5}, "time limit: perception"),
    ],
)
def test_failures_are_classified(
    reason: str, outcomes: list[str], faults: dict[str, int], kind: str
) -> None:
    searches = [
        {"t": float(i), "planner": "local", "outcome": o, "expansions": 1, "seconds": 0.1}
        for i, o in enumerate(outcomes)
    ]
    assert failures.classify(reason, searches, faults) == kind
