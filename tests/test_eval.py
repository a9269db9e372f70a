"""The evaluations: dataset loaders (shared real frames and hand-made layouts), `eval
seg` (both IoU conventions checked exactly on a hand-made dataset, resume, best-of-N, saved
masks) and `eval prompts` (the paper's scoring rule, case by case, through a scripted
reasoner)."""

from __future__ import annotations

import itertools
import json
import pickle
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner, Result

from helpers import REAL, needs_real_frames
from offroad.cli import app
from offroad.eval import datasets
from offroad.eval import prompts as study
from offroad.eval import seg as evseg
from offroad.perception import segment_frame
from offroad.perception.masks import Regions
from offroad.vlm import Answer, Query, ask, make_reasoner
from offroad.vlm.model_free import best_union

needs_data = needs_real_frames
runner = CliRunner()


def write_rgb(path: Path, image: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))


def write_gray(path: Path, values: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), values.astype(np.uint8))


# --- loaders ------------------------------------------------------------------------------------


@needs_data
def test_loaders_on_the_shared_frames() -> None:
    """Counts, shapes and drivable fractions of the real frames in ../shared/data/offroad."""
    want = {
        "orfd": (3, {(1280, 720): 3}, 0.276, 0.241, 0.309),
        "rugd": (16, {(688, 550): 16}, 0.476, 0.381, 0.632),
        "rellis3d": (1, {(1920, 1200): 1}, 0.190, 0.190, 0.190),
    }
    for name, (frames, sizes, mean, lo, hi) in want.items():
        m = datasets.summarize(datasets.open_dataset(name, REAL / name))
        assert (m.frames, m.sizes) == (frames, sizes), name
        assert (m.drivable_mean, m.drivable_min, m.drivable_max) == pytest.approx(
            (mean, lo, hi), abs=1e-3
        ), name
    names = [s.name for s in datasets.open_dataset("orfd", REAL / "orfd").samples()]
    assert names == ["orfd", "orfd2", "orfd3"]
    # The drivable set is a parameter: grass alone is 0.198 of RUGD's pixels on average (at most
    # 0.465 of a frame), against 0.476 for the whole navigable set.
    grass = datasets.summarize(datasets.open_dataset("rugd", REAL / "rugd", drivable=["grass"]))
    assert grass.frames == 16
    assert (grass.drivable_mean, grass.drivable_max) == pytest.approx((0.198, 0.465), abs=1e-3)


def test_generic_layout_and_its_errors(tmp_path: Path) -> None:
    root = tmp_path / "set"
    image = np.full((30, 40, 3), 90, np.uint8)
    mask = np.zeros((30, 40), np.uint8)
    mask[15:] = 255
    write_rgb(root / "images" / "a.png", image)
    write_gray(root / "masks" / "a.png", mask)
    write_rgb(root / "images" / "b.jpg", image)
    write_gray(root / "masks" / "b.png", mask // 255)  # 0/1 masks too
    ds = datasets.open_dataset("generic", root)
    frames = list(ds.frames())
    assert [f.name for f in frames] == ["a", "b"]
    assert all(f.drivable.sum() == 15 * 40 for f in frames)

    write_rgb(root / "images" / "c.png", image)
    with pytest.raises(ValueError, match=r"no ground truth .*masks/c\.png for image"):
        ds.samples()
    write_gray(root / "masks" / "c.png", np.arange(30 * 40).reshape(30, 40) % 3)
    with pytest.raises(ValueError, match=r"binary mask .*c\.png"):
        list(ds.frames())
    write_gray(root / "masks" / "c.png", np.zeros((10, 10)))
    with pytest.raises(ValueError, match=r"ground truth .*c\.png is 10 x 10, its image .* 40 x 30"):
        list(ds.frames())
    (root / "images" / "c.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match=r"cannot read .*c\.png"):
        list(ds.frames())
    with pytest.raises(ValueError, match=r"^root: no generic folder"):
        datasets.open_dataset("generic", tmp_path / "nowhere").samples()
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match=r"^root: no generic images under"):
        datasets.open_dataset("generic", tmp_path / "empty").samples()
    with pytest.raises(ValueError, match="^dataset: expected one of"):
        datasets.open_dataset("kitti", root)
    with pytest.raises(ValueError, match="^drivable"):
        datasets.open_dataset("orfd", root, ["grass"])


def test_the_datasets_own_layouts(tmp_path: Path) -> None:
    """ORFD's split/sequence folders, RUGD's frames/annotations folders and RELLIS-3D's
    pylon_camera_node folders are found under their roots."""
    image = np.full((20, 30, 3), 120, np.uint8)
    gt = np.zeros((20, 30), np.uint8)
    gt[10:] = 255
    gt[:2] = 128  # "unreachable" is not drivable
    orfd = tmp_path / "ORFD" / "testing" / "y0609_1923"
    write_rgb(orfd / "image_data" / "1623.png", image)
    write_gray(orfd / "gt_image" / "1623_fillcolor.png", gt)
    (f,) = datasets.open_dataset("orfd", tmp_path / "ORFD").frames()
    assert f.name == "testing/y0609_1923/1623" and f.drivable.sum() == 10 * 30

    rugd = tmp_path / "RUGD"
    (rugd).mkdir()
    (rugd / "RUGD_annotation-colormap.txt").write_text("0 void 0 0 0\n1 dirt 108 64 20\n")
    label = np.zeros((20, 30, 3), np.uint8)
    label[5:] = (108, 64, 20)
    write_rgb(rugd / "RUGD_frames-with-annotations" / "creek" / "creek_00001.png", image)
    write_rgb(rugd / "RUGD_annotations" / "creek" / "creek_00001.png", label)
    (f,) = datasets.open_dataset("rugd", rugd, ["dirt"]).frames()
    assert f.name == "creek/creek_00001" and f.drivable.sum() == 15 * 30
    with pytest.raises(ValueError, match="^drivable: expected RUGD class names"):
        datasets.open_dataset("rugd", rugd, ["lava"]).samples()
    (rugd / "RUGD_annotation-colormap.txt").unlink()
    with pytest.raises(ValueError, match="no colour map"):
        datasets.open_dataset("rugd", rugd).samples()

    rellis = tmp_path / "Rellis-3D" / "00000"
    write_rgb(rellis / "pylon_camera_node" / "frame000001.jpg", image)
    ids = np.zeros((20, 30), np.uint8)
    ids[12:] = 3  # grass
    write_gray(rellis / "pylon_camera_node_label_id" / "frame000001.png", ids)
    (f,) = datasets.open_dataset("rellis3d", tmp_path / "Rellis-3D").frames()
    assert f.drivable.sum() == 8 * 30
    (f,) = datasets.open_dataset("rellis3d", tmp_path / "Rellis-3D", ["0"]).frames()
    assert f.drivable.sum() == 12 * 30


# --- eval seg: exact numbers on a hand-made dataset ---------------------------------------------


class Quadrants:
    """A segmenter whose masks are the image's four quadrants (each prompt gets its own)."""

    name = "quadrants"

    def segment(self, image: np.ndarray, points: np.ndarray) -> np.ndarray:
        h, w = image.shape[:2]
        out = np.zeros((len(points), h, w), bool)
        for k, (x, y) in enumerate(points):
            r, c = int(y >= h // 2), int(x >= w // 2)
            out[k, r * h // 2 : (r + 1) * h // 2, c * w // 2 : (c + 1) * w // 2] = True
        return out


def quadrant_dataset(root: Path) -> None:
    """Two 100 x 100 images. Image 1: drivable = the top-left quadrant and 750 pixels of the
    top-right. Image 2: the bottom half less 500 pixels of the bottom-right, and 100 pixels of
    the top-left."""
    image = np.full((100, 100, 3), 100, np.uint8)
    one = np.zeros((100, 100), np.uint8)
    one[:50, :50] = 255
    one[:15, 50:] = 255  # 750 pixels: 30 % of the top-right
    two = np.zeros((100, 100), np.uint8)
    two[50:] = 255
    two[90:, 50:] = 0  # 500 pixels off the bottom-right (80 % left)
    two[:10, :10] = 255  # 100 pixels of the top-left (4 %)
    for name, gt in (("one", one), ("two", two)):
        write_rgb(root / "images" / f"{name}.png", image)
        write_gray(root / "masks" / f"{name}.png", gt)


@pytest.fixture
def quadrants(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    monkeypatch.setattr(evseg, "make_segmenter", lambda spec: Quadrants())
    root = tmp_path / "quad"
    quadrant_dataset(root)
    return root


def test_eval_seg_numbers_are_exact(quadrants: Path, tmp_path: Path) -> None:
    """The majority oracle takes the top-left quadrant of image 1 (IoU 2500 / 3250) and the
    bottom half of image 2 (4500 / 5100); the dataset IoU sums the confusion counts
    (7000 / 8350), unlike the mean of per-image IoUs."""
    settings = evseg.SegSettings("generic", str(quadrants), None, "classical", "oracle")
    out = tmp_path / "out"
    report = evseg.evaluate(settings, out, save_masks=tmp_path / "masks")
    one, two = report.rows
    assert (one.tp, one.fp, one.fn, one.tn) == (2500, 0, 750, 6750)
    assert (two.tp, two.fp, two.fn, two.tn) == (4500, 500, 100, 4900)
    m = report.summary
    assert m.mean_iou == pytest.approx((2500 / 3250 + 4500 / 5100) / 2)
    assert m.dataset_iou == pytest.approx(7000 / 8350)
    assert m.precision == pytest.approx(7000 / 7500) and m.recall == pytest.approx(7000 / 7850)
    assert m.frames == 2 and m.failures == 0 and one.masks == 4
    saved = cv2.imread(str(tmp_path / "masks" / "two.png"), cv2.IMREAD_GRAYSCALE)
    assert saved.shape == (100, 100) and (saved[50:] == 255).all() and (saved[:50] == 0).all()
    # The reports: markdown with both conventions, JSON and one CSV row per image.
    md = (out / "seg.md").read_text()
    assert "0.838" in md and f"{m.mean_iou:.3f}" in md and "single run" in md
    data = json.loads((out / "seg.json").read_text())
    assert data["summary"]["dataset_iou"] == pytest.approx(7000 / 8350)
    assert len((out / "seg.csv").read_text().strip().splitlines()) == 3
    # The upper bound keeps image 1's top-left alone too: adding the top-right would give
    # 3250 / 5000.
    bound = evseg.evaluate(
        evseg.SegSettings("generic", str(quadrants), None, "classical", "best-union"),
        tmp_path / "bound",
    )
    assert bound.rows[0].iou == pytest.approx(2500 / 3250)


def test_eval_seg_resumes_and_refuses_other_settings(quadrants: Path, tmp_path: Path) -> None:
    settings = evseg.SegSettings("generic", str(quadrants), None, "classical", "oracle")
    out = tmp_path / "out"
    first = evseg.evaluate(settings, out, limit=1)
    assert [r.name for r in first.rows] == ["one"]
    # A crash while appending leaves a partial last line: it is dropped and its image rerun.
    with (out / "rows.jsonl").open("a") as f:
        f.write('{"key": "two", "row": {"na')
    seen: list[str] = []
    starts: list[tuple[int, int]] = []
    second = evseg.evaluate(
        settings, out, on_row=lambda r: seen.append(r.name), on_start=lambda *a: starts.append(a)
    )
    assert seen == ["two"] and starts == [(2, 1)] and second.resumed == 1
    assert second.summary.dataset_iou == pytest.approx(7000 / 8350)
    lines = (out / "rows.jsonl").read_text().splitlines()
    assert len(lines) == 3 and all(json.loads(line) for line in lines)
    other = evseg.SegSettings("generic", str(quadrants), None, "classical", "heuristic")
    with pytest.raises(ValueError, match=r"^out: .* other settings \(reasoner\)"):
        evseg.evaluate(other, out)
    again = evseg.evaluate(other, out, fresh=True)
    assert again.resumed == 0 and len(again.rows) == 2


def test_eval_seg_best_of_keeps_the_best_attempt(quadrants: Path, tmp_path: Path) -> None:
    """Best-of-6 with a fallible oracle (error 0.5, built afresh per image) keeps, per image,
    the best of the six answers the same oracle gives when asked six times by hand; the report
    says best-of-6."""
    spec = "oracle:0.5:3"
    best = evseg.evaluate(
        evseg.SegSettings("generic", str(quadrants), None, "classical", spec, best_of=6),
        tmp_path / "b",
    )
    once = evseg.evaluate(
        evseg.SegSettings("generic", str(quadrants), None, "classical", spec), tmp_path / "a"
    )
    for frame, row, first in zip(
        datasets.open_dataset("generic", quadrants).frames(), best.rows, once.rows, strict=True
    ):
        seg = segment_frame(Quadrants(), frame.image)
        oracle = make_reasoner(spec)
        tries = [
            evseg.iou_of(
                *evseg.confusion(
                    ask(oracle, frame.image, seg, labels=frame.drivable).mask, frame.drivable
                )[:3]
            )
            for _ in range(6)
        ]
        assert row.iou == pytest.approx(max(tries)) and first.iou == pytest.approx(tries[0])
    assert best.summary.label == "best-of-6" and "best-of-6" in (tmp_path / "b/seg.md").read_text()
    assert all(r.attempts == 6 for r in best.rows)


def test_eval_seg_bad_arguments(quadrants: Path, tmp_path: Path) -> None:
    base = dict(dataset="generic", root=str(quadrants), drivable=None, segmenter="classical")
    for kwargs, match in (
        (dict(reasoner="oracle", best_of=0), "^best_of"),
        (dict(reasoner="oracle", prompt="loud"), "^prompt"),
        (dict(reasoner="wizard"), "^spec"),
        (dict(reasoner="oracle", segmenter="sam3"), "^spec"),
    ):
        settings = evseg.SegSettings(**(base | kwargs))  # type: ignore[arg-type]
        with pytest.raises(ValueError, match=match):
            evseg.evaluate(settings, tmp_path / "x")
    assert not (tmp_path / "x").exists()


def test_best_union_is_the_optimum_for_disjoint_masks() -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        labels = rng.integers(0, 5, (12, 12))
        masks = np.array([labels == k for k in range(5)])
        truth = rng.random((12, 12)) < 0.5
        rows, score = best_union(masks, truth)
        brute = max(
            evseg.iou_of(*evseg.confusion(np.logical_or.reduce(masks[list(c)]), truth)[:3])
            for r in range(1, 6)
            for c in itertools.combinations(range(5), r)
        )
        assert score == pytest.approx(brute)
        union = np.logical_or.reduce(masks[rows])
        assert evseg.iou_of(*evseg.confusion(union, truth)[:3]) == pytest.approx(score)


@needs_data
def test_cli_eval_seg_on_the_shared_frames(tmp_path: Path) -> None:
    """The heuristic and the upper bound on ORFD, through the command, with both conventions;
    a second run resumes."""
    figures = {}
    for reasoner in ("heuristic", "best-union"):
        out = tmp_path / reasoner
        args = ["eval", "seg", "--dataset", "orfd", "--root", str(REAL / "orfd")]
        args += ["--reasoner", reasoner, "--out", str(out)]
        result = runner.invoke(app, args)
        assert result.exit_code == 0, result.output
        figures[reasoner] = json.loads((out / "seg.json").read_text())["summary"]
        again = runner.invoke(app, args)
        assert again.exit_code == 0 and "resuming: 3 of 3" in again.output
    assert figures["best-union"]["mean_iou"] > 0.86 and figures["best-union"]["dataset_iou"] > 0.86
    assert 0.4 < figures["heuristic"]["mean_iou"] < figures["best-union"]["mean_iou"]


# --- eval prompts: the scoring rule -------------------------------------------------------------


def four_regions() -> tuple[Regions, np.ndarray]:
    """Masks A, B, C, D (ids 1-4) in four bands of a 10 x 100 image; ground truth: all of A
    (60 px) and of B (40 px), 5 of C's 10 px (exactly half: not drivable), none of D."""
    h, w = 10, 100
    bounds = [(0, 60), (60, 64), (64, 65), (65, 100)]
    masks = np.zeros((4, h, w), bool)
    for k, (a, b) in enumerate(bounds):
        masks[k, :, a:b] = True
    truth = masks[0] | masks[1]
    truth[:5, 64] = True  # half of C
    return Regions(masks, np.arange(1, 5), np.zeros((4, 2), np.int64)), truth


@pytest.mark.parametrize(
    ("ids", "want"),
    [
        ([1, 2], 1.0),  # every drivable mask
        ([1], 1.0),  # one mask with enough space (600 of 640 drivable pixels)
        ([2], 0.0),  # drivable, but too little space (40 of 640)
        ([1, 3], 0.5),  # enough, plus a non-drivable mask
        ([1, 2, 4], 0.5),
        ([1, 2, 3, 4], 0.0),  # every mask
        ([3], 0.0),  # only non-drivable masks
        ([3, 4], 0.0),
        ([], 0.0),
        ([2, 3, 4], 0.0),  # too little drivable space, and non-drivable masks
    ],
)
def test_the_paper_scoring_rule(ids: list[int], want: float) -> None:
    regions, truth = four_regions()
    assert study.score(ids, regions, truth, 0.5, 0.5) == want


def test_the_scoring_parameters() -> None:
    regions, truth = four_regions()
    # C is exactly half drivable: drivable only below a majority of 0.5.
    assert study.drivable_masks(regions, truth, majority=0.5) == {1, 2}
    assert study.drivable_masks(regions, truth, majority=0.4) == {1, 2, 3}
    assert study.score([2], regions, truth, majority=0.5, coverage=0.05) == 1.0
    assert study.score([1], regions, truth, majority=0.5, coverage=0.99) == 0.0
    # Every mask drivable: naming every mask names all drivable ones.
    assert study.score([1, 2, 3, 4], regions, np.ones_like(truth), 0.5, 0.5) == 1.0
    # No drivable mask: only an empty answer is right.
    none = np.zeros_like(truth)
    assert study.score([], regions, none, 0.5, 0.5) == 1.0
    assert study.score([4], regions, none, 0.5, 0.5) == 0.0


def strip_regions() -> tuple[Regions, np.ndarray]:
    """Masks 1, 2, 3 over columns 0-2, 3-5 and 6-9 of a 1 x 10 image; ground truth: columns
    0-1 and 3-4, so that 1 and 2 are two thirds drivable (each with a pixel outside the truth)
    and 3 not at all."""
    masks = np.zeros((3, 1, 10), bool)
    for k, (a, b) in enumerate([(0, 3), (3, 6), (6, 10)]):
        masks[k, :, a:b] = True
    truth = np.zeros((1, 10), bool)
    truth[0, [0, 1, 3, 4]] = True
    return Regions(masks, np.arange(1, 4), np.zeros((3, 2), np.int64)), truth


def test_the_scoring_rule_at_its_bounds() -> None:
    regions, truth = strip_regions()
    # Coverage counts the named masks' pixels inside the truth only (2 of 4, not mask 1's 3),
    # and exactly the coverage share is enough.
    assert study.score([1], regions, truth, 0.5, coverage=0.5) == 1.0
    assert study.score([1], regions, truth, 0.5, coverage=0.75) == 0.0
    # Naming every drivable mask is enough however little of the truth they cover.
    wide, truth_wide = four_regions()
    truth_wide[:4, 65:100] = True  # 140 of D's 350 px: D stays not drivable
    assert study.drivable_masks(wide, truth_wide, 0.5) == {1, 2}
    assert study.score([1, 2], wide, truth_wide, 0.5, coverage=0.9) == 1.0
    # Naming every mask scores 0, also with a number that is not drawn besides.
    four, truth4 = four_regions()
    assert study.score([1, 2, 3, 4, 99], four, truth4, 0.5, 0.5) == 0.0
    # A Regions whose ids and masks disagree in length is refused, not scored on a part.
    broken = Regions(regions.masks, regions.ids[:2], regions.anchors[:2])
    with pytest.raises(ValueError):
        study.drivable_masks(broken, truth, 0.5)


class Scripted:
    """Answers each prompt combination from its script: a list of answers taken in turn by
    that combination's calls (in this process the study asks image by image, repeat by
    repeat), cycled. An answer names masks by the quadrant they cover: "tl", "tr", "bl", "br"."""

    name = "scripted"

    def __init__(self, script: dict[str, list[list[str]]]):
        self.script = script
        self.calls = dict.fromkeys(script, 0)

    def choose(self, query: Query) -> Answer:
        design = (
            "full_context"
            if "You are a driving agent" in query.prompt
            else "specific"
            if "Which mask number is" in query.prompt
            else "general"
        )
        fmt = "collage" if query.shown.shape[1] > query.image.shape[1] else "annotated"
        name = f"{design}-{'snp' if query.single else 'mnp'}-{fmt}"
        answers = self.script[name]
        words = answers[self.calls[name] % len(answers)]
        self.calls[name] += 1
        h, w = query.image.shape[:2]
        spot = {"tl": (0, 0), "tr": (0, w - 1), "bl": (h - 1, 0), "br": (h - 1, w - 1)}
        ids = [
            int(i)
            for word in words
            for i, m in zip(query.regions.ids, query.regions.masks, strict=True)
            if m[spot[word]]
        ]
        return Answer(ids, query.regions.union(ids), raw=" ".join(words), model=self.name)


def test_the_prompt_study_tables(quadrants: Path, tmp_path: Path) -> None:
    """A scripted model answers the twelve combinations differently; each cell's total is the
    rule's score summed over the two quadrant images (see `quadrant_dataset`: image 1's only
    drivable mask is tl, tr being 30 % drivable; image 2's are bl (2500 of its 4600 drivable
    pixels) and br (2000)), each image's score the mean over its 2 repeats. Script entries run
    image 1 repeat 1, repeat 2, image 2 repeat 1, repeat 2, then cycle."""
    script = {p: [["tl", "bl"]] for p in study.COLUMNS}  # 0.5 (bl is not drivable) + 0.5
    script["general-snp-annotated"] = [["tl"]]  # 1 + 0 (tl is not drivable in image 2)
    script["specific-mnp-collage"] = [["tl"], ["tl"], ["bl", "br"], ["bl", "br"]]  # 1 + 1
    script["full_context-mnp-collage"] = [["tl", "tr", "bl", "br"]]  # every mask: 0 + 0
    # Image 1: every mask (0), then tl (1); image 2: bl, enough space (1), then br, too little
    # (0): 0.5 + 0.5.
    script["general-mnp-collage"] = [["tl", "tr", "bl", "br"], ["tl"], ["bl"], ["br"]]
    script["specific-snp-annotated"] = [["tr"]]  # 0 (not drivable) + 0
    script["full_context-snp-collage"] = [["br"]]  # 0 (not drivable) + 0 (too little space)
    settings = study.StudySettings(
        "generic", str(quadrants), None, "classical", ["scripted"], repeats=2
    )
    report = study.evaluate(settings, tmp_path / "out", reasoners={"scripted": Scripted(script)})
    cells = report.cells["scripted"]
    want = {p: 1.0 for p in study.COLUMNS}
    want |= {
        "specific-mnp-collage": 2.0,
        "full_context-mnp-collage": 0.0,
        "specific-snp-annotated": 0.0,
        "full_context-snp-collage": 0.0,
    }
    assert {p: c.total for p, c in cells.items()} == want
    assert all(c.images == 2 for c in cells.values())
    best, cell = report.best("scripted")
    assert best == "specific-mnp-collage" and cell.total == 2.0
    assert cell.miou == pytest.approx((2500 / 3250 + 4500 / 5100) / 2)
    md = (tmp_path / "out" / "prompts.md").read_text()
    # annotated MNP FC, G, S, then annotated SNP FC, G, S (the paper's order)
    assert "| scripted | 1.0/2 | 1.0/2 | 1.0/2 | 1.0/2 | 1.0/2 | 0.0/2 |" in md
    assert "| 2.0/2 |" in md
    assert len((tmp_path / "out" / "prompts.csv").read_text().strip().splitlines()) == 1 + 12 * 4
    with pytest.raises(ValueError, match="^reasoners: reasoner objects run in this process"):
        study.evaluate(
            settings, tmp_path / "o2", workers=2, reasoners={"scripted": Scripted(script)}
        )
    with pytest.raises(ValueError, match="^repeats"):
        study.evaluate(
            study.StudySettings(
                "generic", str(quadrants), None, "classical", ["heuristic"], repeats=0
            ),
            tmp_path / "o3",
        )


def test_a_run_builds_each_segmenter_once_and_segments_each_image_once(
    quadrants: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The runs hold their segmenters (`Segmenters`), not the module: one per run and spec; the
    prompt study segments each image once for all its combinations."""
    built: list[str] = []
    segmented: list[int] = []

    class Counted(Quadrants):
        def segment(self, image: np.ndarray, points: np.ndarray) -> np.ndarray:
            segmented.append(1)
            return super().segment(image, points)

    def make(spec: str) -> Counted:
        built.append(spec)
        return Counted()

    monkeypatch.setattr(evseg, "make_segmenter", make)
    settings = study.StudySettings(
        "generic", str(quadrants), None, "classical", ["heuristic", "best-union"], repeats=1
    )
    report = study.evaluate(settings, tmp_path / "prompts")
    assert len(report.rows) == 2 * 2 * 12
    assert built == ["classical"] and len(segmented) == 2
    evseg.evaluate(
        evseg.SegSettings("generic", str(quadrants), None, "classical", "oracle"), tmp_path / "s"
    )
    assert built == ["classical"] * 2 and len(segmented) == 4
    # A copy for a worker process starts empty: segmenters (SAM2's weights) do not travel.
    segmenters = evseg.Segmenters()
    first = segmenters("classical")
    assert segmenters("classical") is first and len(built) == 3
    copy = pickle.loads(pickle.dumps(segmenters))
    assert copy("classical") is not first and len(built) == 4


@needs_data
def test_cli_eval_prompts_on_the_shared_frames(tmp_path: Path) -> None:
    started = time.perf_counter()
    args = ["eval", "prompts", "--dataset", "rugd", "--root", str(REAL / "rugd")]
    args += ["--limit", "2", "--repeats", "1"]
    args += ["--reasoner", "heuristic", "--reasoner", "best-union", "--out", str(tmp_path)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "prompt study" in result.output and "best prompt" in result.output
    data = json.loads((tmp_path / "prompts.json").read_text())
    assert set(data["best"]) == {"heuristic", "best-union"}
    assert len(data["rows"]) == 2 * 2 * 12
    assert time.perf_counter() - started < 120


def test_eval_bounds_reads_each_shared_dataset_present(tmp_path: Path) -> None:
    from offroad.eval.segmentation import evaluate_datasets
    from offroad.perception import make_segmenter

    seg = make_segmenter("classical")
    assert evaluate_datasets(seg, tmp_path) == {}
    bad = CliRunner().invoke(app, ["eval", "bounds", "--data", str(tmp_path / "none")])
    assert bad.exit_code == 2 and "no data under" in bad.output
    if not REAL.is_dir():
        pytest.skip(f"real-frame extra: no real frames at {REAL}")
    rows = evaluate_datasets(seg, REAL)
    assert set(rows) == {"orfd", "rugd", "rellis3d"}
    for name, bounds in rows.items():
        assert bounds, name
        assert all(0.0 <= b.single <= b.best3 <= b.any_union <= 1.0 for b in bounds), name


# --- bad samples: one line naming the file, or skipped with --skip-bad --------------------------


def spoil(root: Path, kind: str) -> tuple[str, str]:
    """Spoils image `two` of the quadrant dataset in one way; returns the file's name and the
    words the error must contain."""
    if kind == "truncated":
        path = root / "images" / "two.png"
        path.write_bytes(path.read_bytes()[:200])
        return "images/two.png", "truncated"
    if kind == "size":
        write_gray(root / "masks" / "two.png", np.zeros((40, 60), np.uint8))
        return "masks/two.png", "is 60 x 40, its image"
    write_rgb(root / "masks" / "two.png", np.zeros((100, 100, 3), np.uint8))
    return "masks/two.png", "expected a one-channel image"


# Each command with each kind of bad sample `spoil` makes.
BAD_SAMPLES = [(c, k) for c in ("seg", "prompts") for k in ("truncated", "size", "channels")]
EVAL_ARGS = {
    "seg": ["--reasoner", "oracle"],
    "prompts": ["--reasoner", "oracle", "--repeats", "1"],
}


def run_eval(command: str, root: Path, out: Path, *more: str) -> Result:
    """`offroad eval COMMAND` on the generic dataset at `root`, with the oracle."""
    args = ["eval", command, "--dataset", "generic", "--root", str(root)]
    return runner.invoke(app, [*args, *EVAL_ARGS[command], "--out", str(out), *more])


@pytest.mark.parametrize(("command", "kind"), BAD_SAMPLES)
def test_cli_eval_names_a_bad_sample_in_one_line(
    quadrants: Path, tmp_path: Path, command: str, kind: str
) -> None:
    file, words = spoil(quadrants, kind)
    result = run_eval(command, quadrants, tmp_path / "out")
    assert result.exit_code == 2, result.output
    last = result.output.strip().splitlines()[-1]
    assert words in last and file in last and "--skip-bad" in last, result.output
    assert "Traceback" not in result.output and "TaskError" not in result.output


@pytest.mark.parametrize(("command", "kind"), BAD_SAMPLES)
def test_cli_eval_skip_bad_goes_on_and_reports_what_it_skipped(
    quadrants: Path, tmp_path: Path, command: str, kind: str
) -> None:
    file, words = spoil(quadrants, kind)
    out = tmp_path / "out"
    result = run_eval(command, quadrants, out, "--skip-bad")
    assert result.exit_code == 0, result.output
    flat = " ".join(result.output.split())
    assert "skipped 1 bad image(s):" in flat and "two: " in flat and words in flat
    report = json.loads((out / f"{command}.json").read_text())
    assert [k["name"] for k in report["skipped"]] == ["two"]
    assert words in report["skipped"][0]["reason"] and file in report["skipped"][0]["reason"]
    names = {r["name"] if command == "seg" else r["image"] for r in report["rows"]}
    assert names == {"one"}
    md = (out / f"{command}.md").read_text()
    assert "Skipped 1 bad image(s)" in md and words in md


def test_eval_seg_library_raises_bad_sample_in_worker_processes(
    quadrants: Path, tmp_path: Path
) -> None:
    """With worker processes too, a bad sample is a `BadSample` (a ValueError) naming the file,
    not a `TaskError`."""
    spoil(quadrants, "truncated")
    settings = evseg.SegSettings("generic", str(quadrants), None, "classical", "oracle")
    with pytest.raises(datasets.BadSample, match=r"two\.png is truncated"):
        evseg.evaluate(settings, tmp_path / "out", workers=2)


def test_cli_eval_bounds_names_a_bad_sample_in_one_line(tmp_path: Path) -> None:
    """`eval bounds` reads the same files: a truncated image is one line naming it, exit 2."""
    orfd = tmp_path / "data" / "orfd"
    write_rgb(orfd / "image_data" / "a.png", np.full((30, 40, 3), 90, np.uint8))
    write_gray(orfd / "gt_image" / "a_fillcolor.png", np.zeros((30, 40), np.uint8))
    image = orfd / "image_data" / "a.png"
    image.write_bytes(image.read_bytes()[:60])
    bad = runner.invoke(app, ["eval", "bounds", "--data", str(tmp_path / "data")])
    assert bad.exit_code == 2, bad.output
    lines = bad.output.strip().splitlines()
    assert len(lines) == 1 and "a.png is truncated" in lines[0]


def two_level_regions() -> tuple[Regions, np.ndarray]:
    """Three vertical bands (fine masks 1, 2, 3) and a coarse mask 4 = 1 + 2; bands 1 and 2
    are the drivable ground truth."""
    h, w = 30, 60
    masks = np.zeros((4, h, w), bool)
    for k in range(3):
        masks[k, :, 20 * k : 20 * (k + 1)] = True
    masks[3] = masks[0] | masks[1]
    parts = ((1,), (2,), (3,), (1, 2))
    regions = Regions(
        masks, np.arange(1, 5), np.array([[10, 15], [30, 15], [50, 15], [20, 15]]), parts
    )
    return regions, masks[3].copy()


def test_the_score_judges_two_levels_on_the_fine_masks() -> None:
    """A coarse mask named stands for its parts: naming it is naming all drivable masks (1),
    naming it with the rest is naming every mask (0), a part and a wrong mask is 0.5."""
    regions, truth = two_level_regions()
    got = {
        tuple(ids): study.score(ids, regions, truth, 0.5, 0.5)
        for ids in ([4], [1, 2], [4, 1], [4, 3], [1, 2, 3], [3], [1, 3], [1])
    }
    assert got == {
        (4,): 1.0,
        (1, 2): 1.0,
        (4, 1): 1.0,
        (4, 3): 0.0,  # every fine mask, through the coarse one
        (1, 2, 3): 0.0,
        (3,): 0.0,
        (1, 3): 0.5,  # half the drivable ground is enough space, and a wrong mask
        (1,): 1.0,
    }
    # The same rule without parts: the fine masks alone.
    fine = regions.fine
    assert study.score([1, 2, 3], fine, truth, 0.5, 0.5) == 0.0
    assert study.score([1, 2], fine, truth, 0.5, 0.5) == 1.0


def test_every_mask_is_judged_on_the_fine_level() -> None:
    from offroad.vlm.parse import FAILURE_ALL, judge, names_every_mask

    regions, _ = two_level_regions()
    ids, parts = [1, 2, 3, 4], regions.parts
    assert names_every_mask([4, 3], ids, parts) and names_every_mask([1, 2, 3], ids, parts)
    assert not names_every_mask([4], ids, parts) and not names_every_mask([1, 2], ids, parts)
    assert not names_every_mask([1, 2, 3], ids)  # without parts: 4 is not named
    assert judge([4, 3], ids, False, parts) == FAILURE_ALL
    assert judge([4, 3], ids, True, parts) is None  # SNP: never "every mask"
    assert judge([4], ids, False, parts) is None
