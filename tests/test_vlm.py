"""VLM reasoning without a model: the reply parser against a corpus of ugly replies, the twelve
prompts, the oracle (exact and with its seeded error model), the heuristic baseline on real
frames, fallback chains, self-consistency, the disk cache, specs and the command."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from helpers import REAL, SHARED_DATA, needs_real_frames
from offroad.cli import app
from offroad.eval import datasets
from offroad.perception import make_segmenter, postprocess, segment_frame
from offroad.perception.masks import iou
from offroad.vlm import (
    PROMPTS,
    Answer,
    Cached,
    Chain,
    OracleReasoner,
    Query,
    SelfConsistent,
    ask,
    build_prompt,
    make_reasoner,
    parse_answer,
    prompt_spec,
)

# --- the parser ------------------------------------------------------------------------------

DRAWN = list(range(1, 11))
CORPUS = [
    ("3, 5", [3, 5], None),
    ("Masks 3 and 5.", [3, 5], None),
    ("3 and 5", [3, 5], None),
    ('{"ids": [3, 5]}', [3, 5], None),
    ('```json\n{"drivable": [2, 4]}\n```', [2, 4], None),
    ("[7]", [7], None),
    ('{"mask": 6}', [6], None),
    ("<think>7 looks like grass. Maybe 9?</think>\nThe answer is 4", [4], None),
    ("<think>\nlong reasoning about 1, 2 and 3\n</think>\n\n**Answer:** 8", [8], None),
    ("Answer: three and five", [3, 5], None),
    ("I think mask 3 (about 40% of the image) is the trail.\nFinal answer: 3", [3], None),
    # the answer line after reasoning that names other masks, in capitals
    ("Mask 2 looks like grass and mask 7 is a rock.\nFINAL ANSWER: 4", [4], None),
    ("Regions 2 and 8 are drivable; 1 is sky.", [2, 8], None),
    ("Mask 3 is not drivable. Mask 5 is.", [5], None),
    ("- Mask 2: dirt road\n- Mask 6: gravel", [2, 6], None),
    ("mask 12 and 4", [4], None),
    ("Drivable masks: 4, 4, 9", [4, 9], None),
    ("None of the masks are drivable.", [], "no drivable area"),
    ("There is no drivable area in this image.", [], "no drivable area"),
    ("", [], "no drivable area"),
    ("[]", [], "no drivable area"),
    ("1, 2, 3, 4, 5, 6, 7, 8, 9, 10", list(range(1, 11)), "named every mask"),
    ("42", [], "no drivable area"),
]


@pytest.mark.parametrize(("reply", "ids", "failure"), CORPUS)
def test_the_parser_reads_ugly_replies(reply, ids, failure) -> None:
    got = parse_answer(reply, DRAWN)
    assert got.ids == ids and got.failure == failure, got


def test_naming_every_mask_is_judged_only_among_several() -> None:
    assert parse_answer("1", [1]).failure is None  # the one mask drawn may be drivable
    assert parse_answer("1, 2", [1, 2]).failure == "named every mask"
    assert parse_answer("2, 1", [1, 2, 3]).failure is None
    assert parse_answer("1, 2", [1, 2], single=True).ids == [1]


def test_parser_snp_drops_and_types() -> None:
    assert parse_answer("5, 3", DRAWN, single=True).ids == [5]
    got = parse_answer("mask 12, then 4 and 99", DRAWN)
    assert got.ids == [4] and got.dropped == [12, 99]
    assert parse_answer("1, 2", [1, 2], single=True).failure is None  # SNP naming one of two
    assert parse_answer("1", [1]).failure is None  # a single mask named is not "every mask"
    with pytest.raises(TypeError, match="^reply"):
        parse_answer(None, DRAWN)  # type: ignore[arg-type]


# --- prompts ---------------------------------------------------------------------------------


# The paper's prompts, word for word (its text, as ../shared/PAPER.md quotes it).
PAPER_QUOTES = {
    # (prompt, task, terrain): the paper's text
    ("main-mnp-collage", "drivable area", None): "Given a collage of original image and "
    "corresponding segmentation masks. Identify all drivable areas. Drivable areas include "
    "dirt, sand, asphalt, gravel, mulch, concrete, and rockbed given they are obstacle free. "
    "Output numbers only.",
    ("specific-snp-annotated", "open trail", None): "Which mask number is the dirt path? "
    "Output number only.",
    ("specific-mnp-annotated", "open trail", ("the dirt path", "the grass path")): "Which mask "
    "number is the dirt path and which mask number is the grass path? Output numbers only.",
    ("general-mnp-annotated", "drivable area", None): "Identify the number(s) on the mask(s) "
    "marking the drivable surface(s). Output number(s) only.",
    ("full_context-snp-collage", "drivable area", None): "You are a driving agent for an "
    "offroad car. Given a collage of original image and corresponding segmentation masks. "
    "Identify the drivable area. Drivable areas include dirt, sand, asphalt, gravel, mulch, "
    "concrete, patchy grass and rockbed. Output one mask number only.",
}


def test_the_paper_prompts_word_for_word() -> None:
    for (name, task, terrain), quote in PAPER_QUOTES.items():
        assert build_prompt(prompt_spec(name), [1, 2, 3], task=task, terrain=terrain) == quote


@pytest.mark.skipif(not (SHARED_DATA.parent / "PAPER.md").is_file(), reason="no ../shared/PAPER.md")
def test_the_paper_prompts_match_paper_md() -> None:
    """Each of the paper's prompts quoted in ../shared/PAPER.md is one of ours, to the letter."""
    import re

    text = (SHARED_DATA.parent / "PAPER.md").read_text()
    section = text.split("## Its prompts, word for word")[1].split("\n## ")[0]
    quotes = []
    for block in re.findall(r"((?:^ *> .*\n)+)", section, flags=re.M):
        joined = " ".join(line.strip()[2:].strip() for line in block.splitlines())
        quotes += re.findall(r'"([^"]+)"', joined)
    assert len(quotes) == 5, quotes
    assert sorted(quotes) == sorted(PAPER_QUOTES.values())


def test_prompt_kinds_and_formats_change_only_their_sentence() -> None:
    collage = "Given a collage of original image and corresponding segmentation masks."
    for design in ("specific", "general", "full_context", "main"):
        for task in ("drivable area", "open trail"):
            text = {
                (k, f): build_prompt(prompt_spec(f"{design}-{k}-{f}"), [1, 2], task=task)
                for k in ("snp", "mnp")
                for f in ("annotated", "collage")
            }
            for k in ("snp", "mnp"):
                assert collage in text[(k, "collage")] and collage not in text[(k, "annotated")]
                assert text[(k, "collage")].replace(collage + " ", "") == text[(k, "annotated")]
            snp, mnp = text[("snp", "annotated")], text[("mnp", "annotated")]
            assert snp.split(" Output ")[0] == mnp.split(" Output ")[0]  # only the last sentence
            assert snp.endswith(("Output one mask number only.", "Output number only."))
            assert mnp.endswith(("Output numbers only.", "Output number(s) only."))


def test_prompt_parameters() -> None:
    assert len(PROMPTS) == 16  # the study's twelve and the main example's four
    specific = build_prompt(prompt_spec("specific-mnp-annotated"), [1], classes=("dirt", "gravel"))
    assert specific == "Which mask number is the dirt or gravel? Output numbers only."
    trail = build_prompt(prompt_spec("specific-snp-collage"), [1], task="open trail")
    assert trail.endswith("Which mask number is the dirt path? Output number only.")
    general = build_prompt(prompt_spec("general-mnp-annotated"), [1], classes=("dirt", "gravel"))
    assert "dirt" not in general  # General says nothing about the scene
    full = build_prompt(prompt_spec("full_context-mnp-annotated"), [1], task="open trail")
    assert "Identify the open trail." in full
    mine = build_prompt(prompt_spec("full_context-mnp-annotated"), [1], classes=["mud"])
    assert "Drivable areas include mud." in mine
    with pytest.raises(ValueError, match="^prompt"):
        prompt_spec("specific-mnp")
    with pytest.raises(ValueError, match="^task"):
        build_prompt(prompt_spec(), [1], task="road")
    with pytest.raises(ValueError, match="^classes"):
        build_prompt(prompt_spec("main-mnp-collage"), [1], classes=())
    with pytest.raises(ValueError, match="^terrain"):
        build_prompt(prompt_spec(), [1], terrain=["the dirt path", " "])
    with pytest.raises(ValueError, match="^prompt_set"):
        build_prompt(prompt_spec(), [1], prompt_set="mine")


def test_the_offroad_prompt_set_keeps_the_earlier_texts() -> None:
    for name, spec in PROMPTS.items():
        text = build_prompt(spec, [1, 2, 3], prompt_set="offroad")
        assert text and spec.name == name
        assert ("exactly one number" in text) == spec.single
        assert ("on the left" in text) == (spec.format == "collage")
    specific = build_prompt(
        prompt_spec("specific-mnp-annotated"), [1], classes=("dirt", "gravel"), prompt_set="offroad"
    )
    assert "dirt or gravel" in specific
    full = build_prompt(
        prompt_spec("full_context-snp-collage"), [4, 7], task="open trail", prompt_set="offroad"
    )
    assert "4, 7" in full and "open trail" in full
    main = build_prompt(prompt_spec("main-mnp-collage"), [1], prompt_set="offroad")
    assert main == build_prompt(prompt_spec("specific-mnp-collage"), [1], prompt_set="offroad")


# --- the oracle ------------------------------------------------------------------------------


def scene_query(single: bool = False) -> tuple[Query, np.ndarray]:
    """Four vertical bands, the middle two drivable in the ground truth."""
    h, w = 60, 80
    masks = np.zeros((4, h, w), bool)
    for k in range(4):
        masks[k, :, k * 20 : (k + 1) * 20] = True
    truth = np.zeros((h, w), bool)
    truth[:, 20:60] = True
    truth[:, 15:20] = True  # a sliver of band 1 (a quarter of it): not a majority
    regions = postprocess(masks, tau_iou=0.5, tau_area=0, first_id=1)
    image = np.zeros((h, w, 3), np.uint8)
    return Query(image, image, regions, "which?", single, labels=truth), truth


def test_the_oracle_answers_from_the_labels() -> None:
    q, truth = scene_query()
    a = OracleReasoner().choose(q)
    assert a.ids == [2, 3] and a.failure is None and a.model == "oracle"
    np.testing.assert_array_equal(a.mask, q.regions.union([2, 3]))
    snp = OracleReasoner().choose(scene_query(single=True)[0])
    assert len(snp.ids) == 1 and snp.ids[0] in (2, 3)
    with pytest.raises(ValueError, match="^query"):
        OracleReasoner().choose(Query(q.image, q.shown, q.regions, "x"))


def test_the_oracle_snp_names_the_drivable_mask_with_most_room() -> None:
    """SNP: of the drivable masks, the one with the most drivable pixels, not the purest: a
    small wholly drivable mask loses to a large one 90 % drivable."""
    h, w = 60, 100
    masks = np.zeros((3, h, w), bool)
    masks[0, :, :10] = True  # 600 px, all drivable
    masks[1, :, 10:60] = True  # 3000 px, 2700 drivable
    masks[2, :, 60:] = True  # not drivable
    truth = np.zeros((h, w), bool)
    truth[:, :55] = True
    truth[:6, 10:55] = False
    regions = postprocess(masks, tau_iou=0.5, tau_area=0, first_id=1)
    image = np.zeros((h, w, 3), np.uint8)
    q = Query(image, image, regions, "which?", True, labels=truth)
    big = int(regions.ids[int(np.argmax([m[:, 30].all() for m in regions.masks]))])
    assert OracleReasoner().choose(q).ids == [big]
    mnp = OracleReasoner().choose(Query(image, image, regions, "which?", False, labels=truth))
    assert len(mnp.ids) == 2 and big in mnp.ids


def test_the_oracle_error_model_is_seeded() -> None:
    q, _ = scene_query()
    runs = [[OracleReasoner(0.5, seed=s).choose(q).ids for _ in range(5)] for s in (1, 1, 2)]
    assert runs[0] == runs[1] and runs[0] != runs[2]
    assert any(ids != [2, 3] for ids in runs[0])


# --- wrappers --------------------------------------------------------------------------------


class Scripted:
    """A reasoner that replies from a list, in turn."""

    def __init__(self, replies: list[str], name: str = "scripted"):
        self.replies, self.name, self.calls = list(replies), name, 0

    def choose(self, query: Query) -> Answer:
        reply = self.replies[self.calls % len(self.replies)]
        self.calls += 1
        p = parse_answer(reply, query.ids, query.single)
        mask = query.regions.union(p.ids) if p.ids else np.zeros(query.image.shape[:2], bool)
        return Answer(
            p.ids, mask, raw=reply, model=self.name, retries=1, dropped=p.dropped, failure=p.failure
        )


def test_a_chain_asks_the_next_when_one_finds_nothing() -> None:
    q, _ = scene_query()
    first, second = Scripted(["none"], "a"), Scripted(["2, 3"], "b")
    a = Chain([first, second]).choose(q)
    assert a.ids == [2, 3] and a.model == "b" and a.retries == 2
    good = Chain([Scripted(["4"], "a"), second]).choose(q)
    assert good.model == "a" and second.calls == 1
    with pytest.raises(ValueError, match="^reasoners"):
        Chain([])


def test_self_consistency_keeps_the_majority() -> None:
    q, _ = scene_query()
    voter = SelfConsistent(Scripted(["2, 3", "2", "2, 4"]), k=3)
    a = voter.choose(q)
    assert a.ids == [2] and a.raw.count("---") == 2
    with pytest.raises(ValueError, match="^k"):
        SelfConsistent(Scripted(["1"]), k=0)


def test_the_cache_replays_answers(tmp_path: Path) -> None:
    q, _ = scene_query()
    inner = Scripted(["2, 3", "4"])
    cached = Cached(inner, tmp_path)
    first, again = cached.choose(q), cached.choose(q)
    assert first.ids == again.ids == [2, 3] and again.cache and not first.cache
    assert inner.calls == 1
    other = Query(q.image, q.shown, q.regions, "another prompt", labels=q.labels)
    assert cached.choose(other).ids == [4] and inner.calls == 2
    for f in tmp_path.glob("*.json"):
        f.write_text("{broken")
    assert not cached.choose(q).cache and inner.calls == 3


@pytest.mark.parametrize(
    "text",
    [
        "[" * 3000 + "]" * 3000,  # deeper than json reads
        '{"ids": [1e400], "raw": "", "model": ""}',  # int(inf) overflows
        '{"ids": [NaN], "raw": "", "model": ""}',
        '{"ids": ["2"], "raw": "", "model": ""}',
        '{"ids": [2], "raw": 5, "model": ""}',
        '{"ids": [2], "raw": "", "model": null}',
        '{"ids": [2], "raw": "", "model": "", "dropped": "x"}',
        '{"ids": [2], "raw": "", "model": "", "failure": "made up"}',
        "[2, 3]",
        "null",
    ],
)
def test_a_cache_file_not_written_by_the_cache_is_asked_again(tmp_path: Path, text: str) -> None:
    q, _ = scene_query()
    inner = Scripted(["2, 3", "4"])
    cached = Cached(inner, tmp_path)
    cached.choose(q)
    (f,) = tmp_path.glob("*.json")
    f.write_text(text)
    again = cached.choose(q)
    assert not again.cache and again.ids == [4] and inner.calls == 2
    assert cached.choose(q).cache  # rewritten
    assert [p.name for p in tmp_path.iterdir()] == [f.name]  # no temporary file left


def test_specs() -> None:
    assert make_reasoner("oracle").name == "oracle"
    assert make_reasoner("oracle:0.2:7").name == "oracle:0.2:7"
    assert make_reasoner("heuristic").name == "heuristic"
    assert make_reasoner("heuristic,oracle").name == "heuristic,oracle"
    assert make_reasoner("heuristic", votes=3).name == "heuristicx3"
    for spec, exc in (
        ("", TypeError),
        ("gpt", ValueError),
        ("oracle:x", ValueError),
        ("heuristic,", ValueError),
    ):
        with pytest.raises(exc, match="^spec"):
            make_reasoner(spec)


# --- the heuristic baseline on real frames -----------------------------------------------------


@needs_real_frames
def test_the_heuristic_baseline_on_real_frames() -> None:
    """Measured (not tuned to a number): mean IoU ORFD 0.52, RUGD 0.83, RELLIS-3D 0.24; the
    oracle on the same masks 0.86, 0.90, 0.46. The floors sit under the heuristic's figures."""
    seg = make_segmenter("classical")
    heuristic = make_reasoner("heuristic")
    means = {}
    for name in ("orfd", "rugd", "rellis3d"):
        ious = []
        for f in datasets.open_dataset(name, REAL / name).frames():
            a = ask(heuristic, f.image, segment_frame(seg, f.image))
            assert a.mask.shape == f.drivable.shape and a.model == "heuristic"
            ious.append(iou(a.mask, f.drivable))
        means[name] = float(np.mean(ious))
    assert means["rugd"] > 0.75 and means["orfd"] > 0.45


# --- the command -----------------------------------------------------------------------------


def test_cli_segment_with_a_reasoner(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    image = np.zeros((180, 320, 3), np.uint8)
    image[:60] = (140, 180, 235)
    image[60:] = (150, 120, 90)
    image = np.clip(image + rng.normal(0, 6, image.shape), 0, 255).astype(np.uint8)
    photo = tmp_path / "p.png"
    cv2.imwrite(str(photo), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    out = tmp_path / "out"
    args = [
        "segment",
        str(photo),
        "--out",
        str(out),
        "--reasoner",
        "heuristic",
        "--prompt",
        "general-snp-annotated",
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "reasoner heuristic" in result.output and "drivable:" in result.output
    drivable = cv2.imread(str(out / "drivable.png"), cv2.IMREAD_GRAYSCALE)
    assert drivable.shape == (180, 320) and drivable[150].mean() > 200 and drivable[10].mean() < 50
    bad = CliRunner().invoke(app, ["segment", str(photo), "--out", str(out), "--reasoner", "gpt"])
    assert bad.exit_code == 2 and "spec" in bad.output
    bad = CliRunner().invoke(
        app, ["segment", str(photo), "--out", str(out), "--reasoner", "heuristic", "--prompt", "x"]
    )
    assert bad.exit_code == 2 and "prompt" in bad.output


def test_prompt_set_is_checked_where_it_is_given(tmp_path: Path) -> None:
    from offroad.config import NavConfig
    from offroad.navigation import Navigator
    from offroad.sim.world import build

    assert NavConfig().prompt_set == "paper"
    world, scen = build("short", 0)
    for bad, named in (({"prompt_set": "mine"}, "^prompt_set"), ({"terrain": ("",)}, "^terrain")):
        with pytest.raises(ValueError, match=named):
            Navigator(
                world, scen, make_segmenter("classical"), OracleReasoner(), config=NavConfig(**bad)
            )
    image = np.zeros((90, 120, 3), np.uint8)
    image[40:] = (150, 120, 90)
    photo = tmp_path / "a.png"
    cv2.imwrite(str(photo), image)
    run = CliRunner().invoke
    common = ["segment", str(photo), "--out", str(tmp_path / "o"), "--reasoner", "heuristic"]
    ok = run(app, [*common, "--prompt-set", "offroad", "--terrain", "the dirt path"])
    assert ok.exit_code == 0, ok.output
    bad = run(app, [*common, "--prompt-set", "mine"])
    assert bad.exit_code == 2 and "prompt_set: expected one of" in bad.output
