"""`offroad paper`: the report of the paper's six tables, made in quick mode on frames the
tests make (ORFD and RUGD layouts) and checked table by table against the paper's shape; the
frame positions, the rows of a dataset not given, and bad arguments."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

import made_data
from offroad import paper
from offroad.cli import app
from offroad.eval.prompts import COLUMNS


def tables(report: str) -> dict[str, list[list[str]]]:
    """Each '## Table N...' section's markdown table as rows of cells (the header first)."""
    out = {}
    for part in report.split("\n## ")[1:]:
        title = part.splitlines()[0]
        rows = [
            [c.strip() for c in line.strip().strip("|").split("|")]
            for line in part.splitlines()
            if line.startswith("|") and not line.startswith("|---")
        ]
        out[title.split(".")[0]] = rows
    return out


@pytest.mark.slow
def test_the_quick_report_has_every_table_shaped_as_the_papers(tmp_path: Path) -> None:
    root = tmp_path / "data"
    made_data.orfd(root / "orfd")
    made_data.rugd(root / "rugd")
    out = tmp_path / "report"
    result = CliRunner().invoke(
        app, ["paper", "--out", str(out), "--quick", "--root", str(root), "--workers", "1"]
    )
    assert result.exit_code == 0, result.output
    text = (out / "report.md").read_text()
    assert "Command: `offroad" in text and "Machine: CPU:" in text and "Date: 20" in text
    got = tables(text)
    assert list(got) == [f"Table {k}" for k in range(1, 7)]
    t1 = got["Table 1"]
    picks = paper.study_positions(12)
    frames = (88, 500, 1500, 2000)
    assert t1[0][1:] == [f"frame {f} (ours: {i})" for f, i in zip(frames, picks, strict=True)]
    assert t1[1][1:] == ["13.0", "12.8", "12.5", "12.7"] and t1[2][1:] == ["3.5"] * 4
    assert all(float(c) > 0 for row in t1[3:6] for c in row[1:])  # ours: seconds, measured
    t2 = got["Table 2"]
    assert [r[:2] for r in t2[1:]] == [
        ["S1 to A", "trail-north"],
        ["S1 to B", "trail-east"],
        ["S2 to C", "ditch"],
    ]
    assert [r[2] for r in t2[1:]] == ["100 %, 72.56", "100 %, 163.08", "40 %, 114.97"]
    assert t2[0][3:] == ["ours: oracle"] and all(re.match(r"\d+ % \(\d/1\)", r[3]) for r in t2[1:])
    t3 = got["Table 3"]
    assert len(t3[0]) == 13 and t3[0][1:4] == ["anno MNP FC", "anno MNP G", "anno MNP S"]
    assert t3[0][10:] == ["coll SNP FC", "coll SNP G", "coll SNP S"]
    assert t3[1] == [
        "paper: ChatGPT-4o-latest",
        "2.9",
        "3.7",
        "3.7",
        "4.2",
        "3.8",
        "2.6",
        "3",
        "3",
        "2.9",
        "4.4",
        "4",
        "3.4",
    ]
    ours = {r[0]: [float(c) for c in r[1:]] for r in t3[5:]}
    assert list(ours) == ["ours: heuristic", "ours: oracle", "ours: oracle:0.1"]
    assert all(0 <= v <= 5 for row in ours.values() for v in row)
    assert max(ours["ours: oracle"]) == 5.0  # the oracle's MNP answers are right on every frame
    t4 = got["Table 4"]
    assert t4[0] == ["model", "best combination", "mIoU", "mean inference (s)"]
    assert [r[0] for r in t4[1:6]] == [f"paper: {m}" for m in paper.PAPER_BEST]
    assert {r[1] for r in t4[6:]} <= set(COLUMNS)
    t5 = got["Table 5"]
    assert t5[0] == ["method", "ORFD", "RUGD", "O2DTD"]
    assert t5[1] == ["paper: ours (paper)", "0.9141", "0.8059", "0.3516"]
    for row in t5[3:]:
        assert 0 <= float(row[1]) <= 1 and 0 <= float(row[2]) <= 1
        assert row[3] == "not run: no o2dtd/ under --root"
    t6 = got["Table 6"]
    assert [r[0] for r in t6[1:9]] == [f"paper: {m}" for m in paper.PAPER_AVERAGE]
    assert all("(over ORFD, RUGD only)" in r[1] for r in t6[9:])
    data = (out / "report.json").read_text()
    assert '"tables"' in data and '"quick": true' in data
    for folder in ("sim-set", "study-set", "reach", "prompts", "best", "datasets"):
        assert (out / folder).is_dir()
    # A report is never written over: the folder must be new or empty.
    again = CliRunner().invoke(app, ["paper", "--out", str(out), "--quick"])
    assert again.exit_code == 2 and "out:" in again.output and "not empty" in again.output


def test_study_positions_follow_the_papers_frames() -> None:
    assert paper.study_positions(2001) == [88, 500, 1500, 2000]
    assert paper.study_positions(100) == [4, 25, 74, 99]
    assert paper.study_positions(4) == [0, 1, 2, 3]  # distinct where the set allows
    assert paper.study_positions(1) == [0, 0, 0, 0]
    with pytest.raises(ValueError, match="^frames"):
        paper.study_positions(0)


def test_dataset_rows_say_what_to_pass(tmp_path: Path) -> None:
    """No --root: Tables 5 and 6 keep their rows, each saying 'not run: pass --root'."""
    t5, t6 = paper.real_datasets(tmp_path, paper.PaperSettings(["heuristic"], quick=True), print)
    assert t5.rows[-1] == ["ours: heuristic"] + ["not run: pass --root"] * 3
    assert t6.rows[-1] == ["ours: heuristic", "not run: pass --root"]
    assert len(t6.rows) == 1 + len(paper.PAPER_AVERAGE)


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["--runs", "0"], "--runs"),
        (["--root", "/nonexistent/folder"], "root:"),
        (["--reasoner", "bogus"], "spec:"),
        (["--sam2", "/nonexistent.pt"], "sam2:"),
        pytest.param(
            ["--sam2", "random"],
            "pip install 'offroad[sam2]'",
            marks=pytest.mark.skipif(paper.sam2_installed(), reason="SAM2 is installed here"),
        ),
    ],
)
def test_bad_arguments_are_named(tmp_path: Path, args: list[str], named: str) -> None:
    result = CliRunner().invoke(app, ["paper", "--out", str(tmp_path / "r"), *args])
    assert result.exit_code == 2 and named in result.output, result.output
    assert not (tmp_path / "r").exists()  # nothing made
