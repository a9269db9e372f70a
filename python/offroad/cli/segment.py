"""`offroad segment`: one photo through the segmentation (and, with --reasoner, the reasoner),
with the pictures and masks written to a folder."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from offroad.cli import tables
from offroad.cli.common import (
    PromptOpt,
    PromptSetOpt,
    SegmenterOpt,
    TaskOpt,
    TerrainOpt,
    console,
    say,
    terrain_list,
    user_errors,
)
from offroad.config import SEGMENT_MAX_SIDE as MAX_SIDE


def segment(
    image: Annotated[
        Path,
        typer.Argument(help=f"A photo (PNG, JPEG, BMP), segmented at most {MAX_SIDE} px a side."),
    ],
    segmenter: SegmenterOpt = "classical",
    out: Annotated[Path, typer.Option(help="Folder for the outputs.")] = Path("out/segment"),
    reasoner: Annotated[
        str | None,
        typer.Option(help="'heuristic', 'openai:MODEL[@BASE_URL]', or a chain 'A,B'."),
    ] = None,
    prompt: PromptOpt = "specific-mnp-collage",
    prompt_set: PromptSetOpt = "paper",
    task: TaskOpt = "drivable area",
    terrain: TerrainOpt = None,
) -> None:
    """Segment a photo from the prompt grid, number the masks, and write annotated.png,
    collage.png and masks.npz (masks (K, H, W) bool, ids (K,), anchors (K, 2)); with
    --reasoner, also ask which masks are drivable and write drivable.png and
    drivable_overlay.png. A photo larger than MAX_SIDE pixels a side is downscaled to it
    first (the output says so), and the outputs are at that size."""
    from offroad.eval.datasets import read_rgb
    from offroad.perception import make_segmenter, segment_frame
    from offroad.perception.pipeline import fit_within, write_segmentation

    with user_errors(ValueError, TypeError, ImportError):
        photo = read_rgb(image)
        seg = make_segmenter(segmenter)
    rgb = fit_within(photo, MAX_SIDE)
    if rgb.shape != photo.shape:
        (h, w), (fh, fw) = photo.shape[:2], rgb.shape[:2]
        say(f"{image}: downscaled from {w} x {h} to {fw} x {fh} (at most {MAX_SIDE} a side)")
    result = segment_frame(seg, rgb)
    with user_errors(ValueError):
        write_segmentation(out, result)
    h, w = rgb.shape[:2]
    console.print(tables.segmentation_line(result, w, h, seg.name), highlight=False)
    console.print(tables.stages(result.seconds))
    say(f"wrote {out / 'annotated.png'}, {out / 'collage.png'}, {out / 'masks.npz'}")
    if reasoner is None:
        return
    from offroad.files import encode_rgb, write_atomic, write_mask
    from offroad.perception.draw import drivable_overlay
    from offroad.vlm import ask, make_reasoner

    with user_errors(ValueError, TypeError, ImportError):
        thinker = make_reasoner(reasoner)
        answer = ask(
            thinker,
            rgb,
            result,
            prompt,
            task=task,
            terrain=terrain_list(terrain),
            prompt_set=prompt_set,
        )
    drivable, overlay = out / "drivable.png", out / "drivable_overlay.png"
    with user_errors(OSError, prefix=f"out: could not write into {out}: "):
        write_mask(drivable, answer.mask)
        write_atomic(overlay, encode_rgb(drivable_overlay(rgb, answer.mask)))
    say(*tables.answer_lines(answer, thinker.name, drivable, overlay))
