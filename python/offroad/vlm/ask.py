"""From a segmented frame to the drivable mask: build the prompt and the picture the prompt's
format names, ask the reasoner, and return its `Answer`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from offroad.perception.pipeline import Segmentation
from offroad.vlm.prompts import DEFAULT_PROMPT, build_prompt, prompt_spec
from offroad.vlm.reasoners import Reasoner
from offroad.vlm.types import Answer, Query


def ask(
    reasoner: Reasoner,
    frame: np.ndarray,
    segmentation: Segmentation,
    prompt: str = DEFAULT_PROMPT,
    classes: Sequence[str] | None = None,
    task: str = "drivable area",
    points: np.ndarray | None = None,
    labels: np.ndarray | None = None,
    terrain: Sequence[str] | None = None,
    prompt_set: str = "paper",
) -> Answer:
    """Asks `reasoner` which of `segmentation`'s numbered masks of `frame` are drivable, with
    the prompt named `prompt` from set `prompt_set` (its format picks the annotated image or
    the collage; `classes`, `task` and `terrain` as `build_prompt` takes them)."""
    spec = prompt_spec(prompt)
    text = build_prompt(spec, segmentation.regions.ids, classes, task, terrain, prompt_set)
    shown = segmentation.collage if spec.format == "collage" else segmentation.annotated
    query = Query(frame, shown, segmentation.regions, text, spec.single, points, labels)
    return reasoner.choose(query)
