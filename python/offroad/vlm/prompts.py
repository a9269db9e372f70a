"""The text prompts: three linguistic designs x two answer kinds x two visual formats, in two
named sets, plus the paper's main example.

The designs are the paper's study (Nasser et al.): *Specific* names terrain of the scene,
*General* asks for any drivable surface and says nothing about the scene, *Full Context* says
what the robot is, what the task is and which ground counts. *SNP* asks for exactly one mask
number, *MNP* for any number of them. The *annotated* format shows the numbered overlay alone,
the *collage* the original image beside it. *main* is the paper's main example (its VLM
inference module's prompt).

- The `paper` set (the default) is the paper's wording word for word. SNP and MNP change only
  the sentence asking for the output, annotated and collage only the collage's sentence
  ("Given a collage of original image and corresponding segmentation masks."), which the
  annotated format leaves out.
- The `offroad` set is this project's earlier texts (longer: they describe the picture, and
  Full Context lists the valid numbers), kept for users who find them better. Its `main` is its
  Specific MNP text.

A prompt is picked by name, `DESIGN-KIND-FORMAT` (e.g. "specific-mnp-collage"), and the set by
`prompt_set`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

DESIGNS = ("specific", "general", "full_context", "main")
STUDY_DESIGNS = ("full_context", "general", "specific")  # the paper's study's three
KINDS = ("snp", "mnp")
FORMATS = ("annotated", "collage")
PROMPT_SETS = ("paper", "offroad")
TASKS = ("drivable area", "open trail")
DEFAULT_PROMPT = "specific-mnp-collage"

# The paper's lists of drivable ground: Full Context's, and its main example's (no patchy grass).
DEFAULT_CLASSES = (
    "dirt",
    "sand",
    "asphalt",
    "gravel",
    "mulch",
    "concrete",
    "patchy grass",
    "rockbed",
)
MAIN_CLASSES = ("dirt", "sand", "asphalt", "gravel", "mulch", "concrete", "rockbed")
# The terrain a Specific prompt names by default, per task: the paper's open-trail example, and
# for the drivable area the paper's class list.
DEFAULT_TERRAIN = {"open trail": ("the dirt path",), "drivable area": None}


@dataclass(frozen=True)
class PromptSpec:
    design: str
    kind: str
    format: str

    @property
    def name(self) -> str:
        return f"{self.design}-{self.kind}-{self.format}"

    @property
    def single(self) -> bool:
        return self.kind == "snp"


PROMPTS = {
    s.name: s for s in (PromptSpec(d, k, f) for d in DESIGNS for k in KINDS for f in FORMATS)
}


def prompt_spec(name: str = DEFAULT_PROMPT) -> PromptSpec:
    """The prompt named `name` (`DESIGN-KIND-FORMAT`, one of `PROMPTS`)."""
    if not isinstance(name, str) or name not in PROMPTS:
        raise ValueError(f"prompt: expected one of {sorted(PROMPTS)}, got {name!r}")
    return PROMPTS[name]


def check_prompt_set(prompt_set: str) -> str:
    if prompt_set not in PROMPT_SETS:
        raise ValueError(f"prompt_set: expected one of {PROMPT_SETS}, got {prompt_set!r}")
    return prompt_set


def _words(items: Sequence[str] | None, default: Sequence[str], arg: str) -> list[str]:
    words = [str(c).strip() for c in (default if items is None else items)]
    if not words or not all(words):
        raise ValueError(f"{arg}: expected at least one non-empty name")
    return words


def _join(words: Sequence[str], last: str, oxford: bool = False) -> str:
    """'a, b and c' (`last` = 'and'), with a comma before `last` when `oxford`."""
    if len(words) == 1:
        return words[0]
    return ", ".join(words[:-1]) + ("," if oxford else "") + f" {last} {words[-1]}"


def build_prompt(
    spec: PromptSpec,
    ids: Iterable[int],
    classes: Sequence[str] | None = None,
    task: str = "drivable area",
    terrain: Sequence[str] | None = None,
    prompt_set: str = "paper",
) -> str:
    """The text of prompt `spec` from set `prompt_set` for a picture whose numbers are `ids`.
    `classes` are the drivable ground types a prompt lists (default: the design's own list);
    `task` is "drivable area" or "open trail"; `terrain` the phrases a Specific prompt names
    (default per task: `DEFAULT_TERRAIN`, the class list for the drivable area)."""
    if not isinstance(spec, PromptSpec):
        raise TypeError(f"spec: expected a PromptSpec (see prompt_spec), got {type(spec).__name__}")
    check_prompt_set(prompt_set)
    if task not in TASKS:
        raise ValueError(f"task: expected one of {TASKS}, got {task!r}")
    ids = [int(i) for i in ids]
    if prompt_set == "offroad":
        return _offroad(spec, ids, _words(classes, DEFAULT_CLASSES, "classes"), task)
    return _paper(spec, classes, task, terrain)


# --- the paper's set -------------------------------------------------------------------------

_COLLAGE = "Given a collage of original image and corresponding segmentation masks."
# The sentence asking for the output, per design and kind, as the paper words it.
_OUTPUT = {
    ("full_context", "snp"): "Output one mask number only.",
    ("full_context", "mnp"): "Output numbers only.",
    ("general", "snp"): "Output one mask number only.",
    ("general", "mnp"): "Output number(s) only.",
    ("specific", "snp"): "Output number only.",
    ("specific", "mnp"): "Output numbers only.",
    ("main", "snp"): "Output one mask number only.",
    ("main", "mnp"): "Output numbers only.",
}


def _paper(
    spec: PromptSpec, classes: Sequence[str] | None, task: str, terrain: Sequence[str] | None
) -> str:
    collage = [_COLLAGE] if spec.format == "collage" else []
    output = _OUTPUT[(spec.design, spec.kind)]
    if spec.design == "full_context":
        listed = _join(_words(classes, DEFAULT_CLASSES, "classes"), "and")
        body = [
            "You are a driving agent for an offroad car.",
            *collage,
            f"Identify the {task}.",
            f"Drivable areas include {listed}.",
        ]
    elif spec.design == "main":
        listed = _join(_words(classes, MAIN_CLASSES, "classes"), "and", oxford=True)
        goal = (
            "Identify all drivable areas." if task == "drivable area" else f"Identify the {task}."
        )
        body = [*collage, goal, f"Drivable areas include {listed} given they are obstacle free."]
    elif spec.design == "general":
        body = [
            *collage,
            "Identify the number(s) on the mask(s) marking the drivable surface(s).",
        ]
    else:
        default = DEFAULT_TERRAIN[task]
        if terrain is None and default is None:
            named = ["the " + _join(_words(classes, DEFAULT_CLASSES, "classes"), "or")]
        else:
            named = _words(terrain, default or (), "terrain")
        if spec.single:
            question = f"Which mask number is {_join(named, 'or')}?"
        else:
            asks = [f"which mask number is {t}" for t in named]
            question = _join(asks, "and")
            question = question[0].upper() + question[1:] + "?"
        body = [*collage, question]
    return " ".join([*body, output])


# --- this project's earlier set --------------------------------------------------------------

_PICTURE = {
    "annotated": "The image is divided into regions, each tinted in its own colour, outlined, and "
    "labelled with a white number.",
    "collage": "The picture shows the original camera image on the left and, on the right, the "
    "same image divided into regions, each tinted in its own colour, outlined, and labelled "
    "with a white number.",
}
_ANSWER = {
    "snp": "Answer with exactly one number: the region that is most clearly {task}.",
    "mnp": "Answer with the numbers of all regions that are {task}, separated by commas.",
}
_DESIGN = {
    "specific": "{picture} Which regions are {task}, that is, {classes}? {answer} Answer with "
    "numbers only.",
    "general": "{picture} Which regions are {task}? {answer} Answer with numbers only.",
    "full_context": "You are the perception system of an off-road vehicle about 3 m long and "
    "1.6 m wide that must find where it can drive. {picture} Ground the vehicle can drive "
    "on is {classes}; trees, bushes, tall vegetation, water, rocks, logs, people, other "
    "vehicles, buildings and the sky are not. Consider each numbered region in turn: a "
    "region counts when most of it is ground the vehicle can drive on and it is reachable "
    "from the bottom of the image. {answer} The valid numbers are {ids}. Reply with the "
    "numbers only, no explanation.",
}


def _offroad(spec: PromptSpec, ids: list[int], classes: list[str], task: str) -> str:
    design = "specific" if spec.design == "main" else spec.design
    part = f"part of the {task}"
    return _DESIGN[design].format(
        picture=_PICTURE[spec.format],
        task=part,
        classes=_join(classes, "or"),
        answer=_ANSWER[spec.kind].format(task=part),
        ids=", ".join(str(i) for i in ids) if ids else "(none)",
    )
