"""Reading a reasoner's reply: the mask numbers it names, however it says them.

Handled: "3, 5", "Masks 3 and 5.", JSON (`{"ids": [3, 5]}`, `[3, 5]`, `{"mask": 3}`), markdown
and code fences, a `<think>...</think>` block (or any text before a final `</think>`), a line
such as "Answer: 3" or "Final answer: ..." taking precedence over the reasoning before it, and
numbers in words up to twenty, and clauses that deny ("1 is sky", "3 is not drivable") left out
when others affirm. Ids that were not drawn are dropped and counted; with SNP the
first valid id is kept; naming every mask (when there are several) is a failure, as the paper
scores it; naming none means no drivable area was found.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field

WORDS = {
    w: i
    for i, w in enumerate(
        "zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen "
        "fifteen sixteen seventeen eighteen nineteen twenty".split()
    )
}
NO_AREA = re.compile(
    r"\b(none|no (?:drivable|traversable|suitable|open)|nothing is|there is no)\b", re.I
)
FINAL = re.compile(
    r"^\W*(?:final\s+)?(?:answer|drivable(?:\s+masks?)?|masks?|ids?|result)\s*[:=-]\s*(.+)$",
    re.I | re.M,
)
# Number words match ASCII letters only: under re.I alone "ſix" (long s) and "fıve" (dotless i)
# would match too, and name no key of WORDS.
NUMBER = re.compile(r"(?<![\w.])(\d{1,4})(?![\w.]*\d)|\b(?a:(" + "|".join(WORDS) + r"))\b", re.I)
FAILURE_ALL = "named every mask"
FAILURE_NONE = "no drivable area"


@dataclass(frozen=True)
class ParsedAnswer:
    """The valid `ids` named (in the order named, no repeats), the `dropped` ones that were not
    drawn, and `failure` (None, "no drivable area" or "named every mask")."""

    ids: list[int]
    dropped: list[int] = field(default_factory=list)
    failure: str | None = None


def _strip_thinking(text: str) -> str:
    if "</think>" in text:
        return text.rsplit("</think>", 1)[1]
    return re.sub(r"<think>.*", "", text, flags=re.S) if "<think>" in text else text


def _json_numbers(text: str) -> list[int] | None:
    """Numbers from the last JSON value in the text (a code fence's, or a bare one), if any."""
    candidates = re.findall(r"```(?:json)?\s*(.*?)```", text, flags=re.S)
    candidates += re.findall(r"(\{[^{}]*\}|\[[^\[\]]*\])", text)
    for blob in reversed(candidates):
        try:
            value = json.loads(blob)
        except (ValueError, RecursionError):  # not JSON, or nested deeper than json can read
            continue
        found = list(_walk(value))
        if found or isinstance(value, dict | list):
            return found
    return None


KEYS = ("ids", "masks", "mask", "drivable", "drivable_masks", "answer", "regions", "id")


def _walk(value: object) -> Iterable[int]:
    """The ints in `value`, depth first in order (a dict's first key of KEYS only, if it has
    one); iterative, so no nesting that json reads can exhaust the stack."""
    stack: list[Iterator[object]] = [iter([value])]
    while stack:
        item = next(stack[-1], _DONE)
        if item is _DONE:
            stack.pop()
        elif isinstance(item, bool):
            continue
        elif isinstance(item, int):
            yield item
        elif isinstance(item, str):
            yield from _text_numbers(item)
        elif isinstance(item, list):
            stack.append(iter(item))
        elif isinstance(item, dict):
            key = next((k for k in KEYS if k in item), None)
            stack.append(iter([item[key]]) if key is not None else iter(item.values()))


_DONE = object()


NEGATIVE = re.compile(
    r"\b(not|non|never|except|excluding|sky|trees?|bush(?:es)?|obstacles?|water)\b|n't\b", re.I
)


def _affirmed_numbers(text: str) -> list[int]:
    """Numbers from the clauses that do not deny them ("2 and 8 are drivable; 1 is sky": 2, 8),
    or from all of the text when every clause with a number denies."""
    clauses = [c for c in re.split(r"[.;\n]", text) if NUMBER.search(c)]
    kept = [c for c in clauses if not NEGATIVE.search(c)]
    return _text_numbers(" ".join(kept if kept else clauses))


def _text_numbers(text: str) -> list[int]:
    out = []
    for digits, word in NUMBER.findall(text):
        out.append(int(digits) if digits else WORDS[word.lower()])
    return out


def names_every_mask(
    ids: Iterable[int],
    drawn: Iterable[int],
    parts: Sequence[Sequence[int]] | None = None,
) -> bool:
    """Whether naming `ids` names every one of several masks `drawn`: every id, or, where the
    masks come at two levels (`parts`: for each drawn id the fine ids it is the union of), every
    fine mask, some named by themselves, some through a coarse mask that holds them."""
    valid = [int(i) for i in drawn]
    named = {int(i) for i in ids}
    if parts is None:
        return len(set(valid)) > 1 and named >= set(valid)
    fine = {int(p) for ps in parts for p in ps}
    covered = {int(p) for i, ps in zip(valid, parts, strict=True) if i in named for p in ps}
    return len(fine) > 1 and covered >= fine


def judge(
    ids: list[int],
    drawn: Iterable[int],
    single: bool,
    parts: Sequence[Sequence[int]] | None = None,
) -> str | None:
    """Why an answer naming the valid `ids` among `drawn` does not count, or None: naming none
    is "no drivable area"; naming every one of several masks (MNP; with `parts`, every fine
    mask, see `names_every_mask`) is "named every mask"."""
    if not ids:
        return FAILURE_NONE
    if not single and names_every_mask(ids, drawn, parts):
        return FAILURE_ALL
    return None


def parse_answer(
    reply: str,
    drawn: Iterable[int],
    single: bool = False,
    parts: Sequence[Sequence[int]] | None = None,
) -> ParsedAnswer:
    """The ids `reply` names among `drawn` (see the module doc); `parts` as `judge` takes it."""
    if not isinstance(reply, str):
        raise TypeError(f"reply: expected the reply's text, got {type(reply).__name__}")
    valid = [int(i) for i in drawn]
    text = _strip_thinking(reply).replace("*", " ").replace("#", " ")
    numbers = _json_numbers(text)
    if numbers is None:
        finals = FINAL.findall(text)
        source = finals[-1] if finals else text
        numbers = _affirmed_numbers(source)
        if not numbers and NO_AREA.search(text):
            return ParsedAnswer([], [], FAILURE_NONE)
    ids: list[int] = []
    dropped: list[int] = []
    for n in numbers:
        if n in valid:
            if n not in ids:
                ids.append(n)
        elif n not in dropped:
            dropped.append(n)
    if single:
        ids = ids[:1]
    return ParsedAnswer(ids, dropped, judge(ids, valid, single, parts))
