"""The reply parser under hostile replies: random text, random JSON-ish structures (deep
nesting, huge and non-integer numbers, NaN and Infinity, unicode digits, long strings) and
crafted ones (nesting deeper than json reads, unbalanced fences, look-alike letters). It never
raises, and it keeps its contract: the ids are drawn ones, in order named, without repeats; the
dropped ones were not drawn; the failure is the one `judge` gives."""

from __future__ import annotations

import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from offroad.vlm.parse import FAILURE_ALL, FAILURE_NONE, ParsedAnswer, judge, parse_answer

DRAWN = [1, 2, 3, 5, 8]


def check(reply: str, drawn: list[int], single: bool) -> ParsedAnswer:
    got = parse_answer(reply, drawn, single)
    assert isinstance(got, ParsedAnswer)
    assert all(type(i) is int and i in drawn for i in got.ids), got
    assert len(set(got.ids)) == len(got.ids)
    assert all(type(i) is int and i not in drawn for i in got.dropped), got
    assert len(set(got.dropped)) == len(got.dropped)
    if single:
        assert len(got.ids) <= 1
    assert got.failure in (None, FAILURE_NONE, FAILURE_ALL)
    assert got.failure == judge(got.ids, drawn, single)
    return got


def deep(n: int, inner: str = "", kind: str = "[") -> str:
    if kind == "[":
        return "[" * n + inner + "]" * n
    return '{"a":' * n + (inner or "1") + "}" * n


# A string inside the innermost bracket that is not JSON on its own, so the whole (deep) value
# is the one json.loads is asked to read.
ADVERSARIAL = [
    "```json\n" + "[" * 3000 + "]" * 3000 + "\n```",
    "```json\n" + deep(3000, '"["') + "\n```",
    "```json\n" + deep(3000, '"[2"') + "\n```",
    "```json\n" + deep(3000, '"{"', "{") + "\n```",
    "```json\n" + deep(100_000, '"["') + "\n```",
    deep(3000, '"["'),
    "```json\n" + deep(990, '"[3 and 5"') + "\n```",  # as deep as json reads, then walked
    "```json\n" + deep(990, '"{3"', "{") + "\n```",
    "```json\n[2, 3]",  # unbalanced fences
    "```\n```json\n```" * 1000,
    "```" * 5001,
    "[" * 100_000,
    "{" * 100_000 + "2",
    "ſix and ſeven",  # long s: re.I matches it to "s"
    "fıve, eıght, nıne",  # dotless i: re.I matches it to "i"
    "Answer: ſix",
    '{"ids": "ſeven"}',
    "３ and ٣ and ５",  # fullwidth and Arabic-Indic digits
    '{"ids": [1e400, -1e400, NaN, Infinity, -Infinity, 2.0, -3, 1e3]}',
    '{"ids": [' + "9" * 5000 + "]}",  # past int's digit limit
    '{"ids": [' + "9" * 4000 + ", 5]}",
    "10**5000 " + "1" * 5000,
    '"' + "x" * 1_000_000 + '"',
    "<think>" * 10_000 + "3",
    "</think>" * 10_000 + "3",
    "\x00\ud800\udfff\ufeff 2",
]


@pytest.mark.parametrize("reply", ADVERSARIAL, ids=range(len(ADVERSARIAL)))
@pytest.mark.parametrize("single", [False, True])
def test_crafted_replies_never_raise(reply: str, single: bool) -> None:
    check(reply, DRAWN, single)


def test_deep_nesting_is_read_or_skipped() -> None:
    # too deep for json: skipped like any other text that is not JSON
    assert parse_answer("```json\n" + "[" * 3000 + "]" * 3000 + "\n```", DRAWN).ids == []
    # as deep as json reads: its numbers are found
    got = parse_answer("```json\n" + deep(990, '"[3 and 5"') + "\n```", DRAWN)
    assert got.ids == [3, 5]
    assert parse_answer("```json\n" + deep(900, "3", "{") + "\n```", DRAWN).ids == [3]


def test_look_alike_letters_are_not_number_words() -> None:
    assert parse_answer("ſix and two", [2, 6, 7]).ids == [2]
    assert parse_answer("Answer: fıve", [5]).failure == FAILURE_NONE
    assert parse_answer("SIX and Two", [2, 6, 7]).ids == [6, 2]  # ASCII case still ignored


def test_json_numbers_that_are_not_ids() -> None:
    reply = '{"ids": [1e400, NaN, Infinity, -3, 2.0, 3, true, "5"]}'
    got = parse_answer(reply, DRAWN)
    assert got.ids == [3, 5] and got.dropped == [-3]


# -- random replies ----------------------------------------------------------------------------

NUMBER_TEXT = st.one_of(
    st.integers(-(10**6), 10**6).map(str),
    st.sampled_from(
        ["1e400", "-1e400", "10**5000", "9" * 5000, "NaN", "Infinity", "-Infinity", "0.5", "-0"]
    ),
    st.sampled_from(["３", "٣", "𝟑", "٥", "७", "¹", "½", "ⅷ"]),
    st.sampled_from(["one", "Twenty", "ſix", "fıve", "eighteen", "zero"]),
)
JSON_LEAF = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**30), 10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    NUMBER_TEXT,
)
JSON_VALUE = st.recursive(
    JSON_LEAF,
    lambda children: st.one_of(
        st.lists(children, max_size=4),
        st.dictionaries(
            st.one_of(st.sampled_from(["ids", "masks", "mask", "answer", "id"]), st.text()),
            children,
            max_size=4,
        ),
    ),
    max_leaves=20,
)
PIECES = st.one_of(
    st.text(max_size=30),
    NUMBER_TEXT,
    st.sampled_from(
        [
            "```",
            "```json\n",
            "<think>",
            "</think>",
            "Answer:",
            "Final answer: ",
            "[",
            "]",
            "{",
            "}",
            '"',
            ",",
            " and ",
            " not ",
            "none",
            "mask ",
            "\n",
            ".",
            ";",
            "*",
            "#",
        ]
    ),
    JSON_VALUE.map(lambda v: json.dumps(v, ensure_ascii=False)),
    st.builds(
        deep,
        st.integers(0, 1500),
        st.sampled_from(["", "2", '"["', '"{"']),
        st.sampled_from(["[", "{"]),
    ),
    st.text(min_size=1, max_size=3).map(lambda s: s * 2000),
)
REPLY = st.lists(PIECES, max_size=12).map("".join)
DRAWN_IDS = st.lists(st.integers(0, 40), max_size=8, unique=True)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(REPLY, DRAWN_IDS, st.booleans())
def test_random_replies_never_raise(reply: str, drawn: list[int], single: bool) -> None:
    check(reply, drawn, single)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    JSON_VALUE, st.sampled_from(["{}", "```json\n{}\n```", "Answer: {}", "{}```"]), st.booleans()
)
def test_random_json_never_raises(value: object, frame: str, single: bool) -> None:
    check(frame.replace("{}", json.dumps(value, ensure_ascii=False), 1), DRAWN, single)


@settings(max_examples=300, deadline=None)
@given(st.text(), st.booleans())
def test_random_text_never_raises(reply: str, single: bool) -> None:
    check(reply, DRAWN, single)
