"""`offroad segment`: one photo through the segmentation (and, with --reasoner, the reasoner),
with the pictures and masks written to a folder."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from offroad.cli import tables
from offroad.cli.common import SegmenterOpt, TaskOpt, console, fail, say, user_errors

if TYPE_CHECKING:
    import numpy as np

    from offroad.perception import Segmentation


def segment(
    image: Annotated[Path, typer.Argument(help="A photo (any format OpenCV reads).")],
    segmenter: SegmenterOpt = "classical",
    out: Annotated[Path, typer.Option(help="Folder for the outputs.")] = Path("out/segment"),
    reasoner: Annotated[
        str | None,
        typer.Option(help="'heuristic', 'openai:MODEL[@BASE_URL]', or a chain 'A,B'."),
    ] = None,
    prompt: Annotated[
        str, typer.Option(help="DESIGN-KIND-FORMAT, e.g. general-snp-annotated.")
    ] = "specific-mnp-collage",
    task: TaskOpt = "drivable area",
) -> None:
    """Segment a photo from the prompt grid, number the masks, and write annotated.png,
    collage.png and masks.npz (masks (K, H, W) bool, ids (K,), anchors (K, 2)); with
    --reasoner, also ask which masks are drivable and write drivable.png and
    drivable_overlay.png."""
    from offroad.eval.datasets import read_rgb
    from offroad.perception import make_segmenter, segment_frame

    with user_errors(ValueError, TypeError, ImportError):
        rgb = read_rgb(image)
        seg = make_segmenter(segmenter)
    result = segment_frame(seg, rgb)
    write_segmentation(out, result)
    h, w = rgb.shape[:2]
    console.print(tables.segmentation_line(result, w, h, seg.name), highlight=False)
    console.print(tables.stages(result.seconds))
    say(f"wrote {out / 'annotated.png'}, {out / 'collage.png'}, {out / 'masks.npz'}")
    if reasoner is None:
        return
    from offroad.vlm import ask, make_reasoner

    with user_errors(ValueError, TypeError, ImportError):
        thinker = make_reasoner(reasoner)
        answer = ask(thinker, rgb, result, prompt, task=task)
    drivable, overlay = out / "drivable.png", out / "drivable_overlay.png"
    write_drivable(drivable, overlay, rgb, answer.mask)
    say(*tables.answer_lines(answer, thinker.name, drivable, overlay))


def write_segmentation(out: Path, result: Segmentation) -> None:
    """Writes annotated.png, collage.png and masks.npz (masks, ids, anchors) into `out`; a user
    error if a picture cannot be written."""
    import cv2
    import numpy as np

    out.mkdir(parents=True, exist_ok=True)
    for name, picture in (("annotated.png", result.annotated), ("collage.png", result.collage)):
        if not cv2.imwrite(str(out / name), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR)):
            fail(f"out: could not write {out / name}")
    r = result.regions
    np.savez_compressed(out / "masks.npz", masks=r.masks, ids=r.ids, anchors=r.anchors)


def write_drivable(drivable: Path, overlay: Path, rgb: np.ndarray, mask: np.ndarray) -> None:
    """Writes the drivable `mask` (255 drivable, 0 not) to `drivable` and the photo with the
    drivable part tinted green to `overlay`."""
    import cv2
    import numpy as np

    tint = rgb.copy()
    tint[mask] = (0.5 * tint[mask] + 0.5 * np.array([0, 255, 0])).astype(np.uint8)
    cv2.imwrite(str(drivable), mask.astype(np.uint8) * 255)
    cv2.imwrite(str(overlay), cv2.cvtColor(tint, cv2.COLOR_RGB2BGR))
