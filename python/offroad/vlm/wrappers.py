"""Reasoners built from reasoners: a fallback `Chain`, `SelfConsistent` majority voting, and a
disk `Cached` wrapper."""

from __future__ import annotations

import hashlib
import json
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from offroad.files import write_atomic
from offroad.vlm.parse import FAILURE_ALL, FAILURE_NONE, judge
from offroad.vlm.reasoners import Reasoner
from offroad.vlm.types import Answer, Query


class Chain:
    """Asks each reasoner in turn until one gives an answer without `failure` (the paper asks
    GPT-4o, then GPT-5-mini when 4o finds no drivable area). Returns the first good answer, or
    the last one; `retries` adds up over the chain and `model` says who answered."""

    def __init__(self, reasoners: list[Reasoner]):
        if not reasoners:
            raise ValueError("reasoners: expected at least one reasoner")
        self.reasoners = list(reasoners)
        self.name = ",".join(r.name for r in self.reasoners)

    def choose(self, query: Query) -> Answer:
        retries, answer = 0, None
        for r in self.reasoners:
            answer = r.choose(query)
            retries += answer.retries
            if answer.failure is None:
                break
        assert answer is not None
        return Answer(**{**answer.__dict__, "retries": retries})


class SelfConsistent:
    """Asks `reasoner` `k` times and keeps the ids that more than half of the answers named
    (beyond the paper: against the non-determinism it reports). SNP keeps the most named."""

    def __init__(self, reasoner: Reasoner, k: int = 3):
        if not isinstance(k, int) or k < 1:
            raise ValueError(f"k: expected a positive number of asks, got {k!r}")
        self.reasoner, self.k = reasoner, k
        self.name = f"{reasoner.name}x{k}"

    def choose(self, query: Query) -> Answer:
        answers = [self.reasoner.choose(query) for _ in range(self.k)]
        votes = Counter(i for a in answers if a.failure in (None, FAILURE_ALL) for i in a.ids)
        if query.single:
            ids = [votes.most_common(1)[0][0]] if votes else []
        else:
            ids = [i for i in query.ids if votes[i] * 2 > self.k]
        return Answer(
            ids,
            query.regions.union(ids),
            raw="\n---\n".join(a.raw for a in answers),
            model=answers[-1].model,
            latency=sum(a.latency for a in answers),
            retries=sum(a.retries for a in answers),
            dropped=sorted({d for a in answers for d in a.dropped}),
            failure=judge(ids, query.ids, query.single, query.regions.parts),
        )


class Cached:
    """Keeps `reasoner`'s answers in `folder`, one JSON file a query, keyed by the picture's
    hash, the prompt, the drawn ids and the reasoner's `cache_key` (its model and sampling
    parameters; its name where it has none), so that an experiment reruns exactly and cheaply.
    Files are written atomically; a corrupt file is ignored and rewritten."""

    def __init__(self, reasoner: Reasoner, folder: Path | str):
        self.reasoner = reasoner
        self.folder = Path(folder)
        self.name = reasoner.name

    def key(self, query: Query) -> str:
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(query.shown).tobytes())
        h.update(repr(query.shown.shape).encode())
        identity = getattr(self.reasoner, "cache_key", None)
        h.update(
            json.dumps(
                [query.prompt, query.ids, query.single, identity or self.reasoner.name]
            ).encode()
        )
        return h.hexdigest()

    def choose(self, query: Query) -> Answer:
        path = self.folder / f"{self.key(query)}.json"
        started = time.perf_counter()
        saved = _load(path)
        if saved is not None:
            ids = [i for i in saved["ids"] if i in query.ids]
            return Answer(
                ids,
                query.regions.union(ids),
                raw=saved["raw"],
                model=saved["model"],
                latency=time.perf_counter() - started,
                cache=True,
                dropped=saved["dropped"],
                failure=saved["failure"],
            )
        answer = self.reasoner.choose(query)
        if answer.failure in (None, FAILURE_NONE, FAILURE_ALL):
            record = {
                "ids": answer.ids,
                "raw": answer.raw,
                "model": answer.model,
                "dropped": answer.dropped,
                "failure": answer.failure,
            }
            write_atomic(path, json.dumps(record))
        return answer


def _load(path: Path) -> dict[str, Any] | None:
    """The answer saved in `path`, or None when it is missing, unreadable or not one the cache
    wrote (JSON too deep to read, ids that are not integers, fields of the wrong type)."""
    try:
        saved = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(saved, dict):
        return None
    ids, dropped = saved.get("ids"), saved.get("dropped", [])
    failure = saved.get("failure")
    if not (
        _int_list(ids)
        and _int_list(dropped)
        and isinstance(saved.get("raw"), str)
        and isinstance(saved.get("model"), str)
        and failure in (None, FAILURE_NONE, FAILURE_ALL)
    ):
        return None
    return {**saved, "dropped": dropped, "failure": failure}


def _int_list(value: object) -> bool:
    return isinstance(value, list) and all(type(i) is int for i in value)
