"""Files shared by labelling, evaluation and export: settings as safe file names, atomic
writers (a file holds either its old content or all of the new, never a part), the PNG
encoders of masks and images, and the check every image file passes before it is decoded."""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import os
import re
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

_UMASK = os.umask(0o022)  # read once (os.umask can only read by setting), put back at once
os.umask(_UMASK)


def safe_name(setting: str) -> str:
    """`setting` (a spec such as 'openai:gpt-4o@http://host:8000/v1' or 'sam2:/w/tiny.pt') as
    one file name: characters other than letters, digits, '.', '-', '+' and '_' become '_'; a
    name longer than 80 characters keeps its start and a hash of the whole."""
    name = re.sub(r"[^A-Za-z0-9.+_-]", "_", setting).strip(".") or "_"
    if len(name) > 80:
        name = f"{name[:60]}-{hashlib.sha256(setting.encode()).hexdigest()[:12]}"
    return name


def check_folder(path: Path, arg: str, error: type[ValueError] = ValueError) -> None:
    """Whether the folder `path` (named by the argument `arg`) can exist: neither it nor any of
    its parents is a file. Else an `error` (a ValueError kind) naming `arg`; nothing is made."""
    for p in (path, *path.parents):
        if p.exists() and not p.is_dir():
            what = "is a file" if p == path else f"cannot be made: {p} is a file"
            raise error(f"{arg}: {path} {what}, expected a folder")


def write_atomic(path: Path, data: bytes | str) -> None:
    """Writes `data` to `path` so that `path` holds either its old content or all of `data`,
    never a part: a temporary file in the same folder, flushed to disk, then `os.replace`. The
    temporary file is removed when anything fails."""
    path.parent.mkdir(parents=True, exist_ok=True)
    raw = data.encode() if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), 0o666 & ~_UMASK)  # mkstemp's 0600 would hide the files
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    # The rename itself to disk too (best effort: not every file system lets a folder be synced).
    with contextlib.suppress(OSError):
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def encode_mask(mask: np.ndarray) -> bytes:
    """(H, W) bool as the bytes of a one-channel uint8 PNG, 255 where True."""
    ok, buf = cv2.imencode(".png", mask.astype(np.uint8) * 255)
    if not ok:
        raise ValueError(f"mask: could not encode a {mask.shape} mask as PNG")
    return buf.tobytes()


def encode_rgb(image: np.ndarray) -> bytes:
    """An (H, W, 3) uint8 RGB image as PNG bytes."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError(f"image: could not encode a {image.shape} image as PNG")
    return buf.tobytes()


def write_mask(path: Path, mask: np.ndarray) -> None:
    """A (H, W) bool mask as a one-channel PNG (255 drivable, 0 not), atomically."""
    write_atomic(path, encode_mask(mask))


def write_json(path: Path, value: object) -> None:
    write_atomic(path, json.dumps(value, indent=2) + "\n")


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """`rows` (dicts with the same keys) as CSV with a header, atomically; lists become
    space-separated values."""
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow(
                {k: " ".join(map(str, v)) if isinstance(v, list) else v for k, v in r.items()}
            )
    write_atomic(path, buf.getvalue())


# The largest image any reader decodes, in pixels (width x height): 150 megapixels, e.g.
# 12000 x 12000 or 16000 x 9000. Checked from the header before decoding, so a file claiming
# more (a few bytes can claim 100000 x 100000) is refused instead of allocated.
MAX_PIXELS = 150_000_000


def _png_complete(data: bytes) -> bool:
    """Whether the PNG's chunks run whole up to an IEND chunk."""
    at = 8
    while at + 8 <= len(data):
        length = int.from_bytes(data[at : at + 4], "big")
        kind = data[at + 4 : at + 8]
        at += 12 + length  # length, type, data, CRC
        if at > len(data):
            return False
        if kind == b"IEND":
            return True
    return False


def _jpeg_complete(data: bytes) -> bool:
    """Whether the JPEG has an end-of-image marker after its first scan (an EXIF thumbnail's
    own marker comes before the main image's scan, so it does not count)."""
    scan = data.find(b"\xff\xda")
    return scan >= 0 and data.rfind(b"\xff\xd9") > scan


def check_image_file(
    path: Path | str, data: bytes | None = None, what: str = "image"
) -> tuple[int, int]:
    """(width, height) of the image file `path` (its bytes `data` when already read), checked
    before any decoding: a readable image format, at most `MAX_PIXELS` pixels by its header,
    and not truncated (PNG up to its IEND chunk, JPEG up to its end-of-image marker, other
    formats decoded whole by Pillow). A ValueError naming the file and what is wrong
    otherwise, starting with `what`."""
    import io
    import warnings

    from PIL import Image, UnidentifiedImageError

    if data is None:
        try:
            data = Path(path).read_bytes()
        except OSError as e:
            raise ValueError(f"{what}: cannot read {path}: {e.strerror or e}") from None
    if not data:
        raise ValueError(f"{what}: {path} is empty (0 bytes)")
    try:
        with warnings.catch_warnings():
            # Pillow's own decompression-bomb limits: MAX_PIXELS below is the one that counts.
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data)) as im:
                width, height = im.size
                kind = im.format
    except Image.DecompressionBombError:
        raise ValueError(
            f"{what}: {path} claims more pixels by its header than Pillow decodes, more than "
            f"the {MAX_PIXELS} pixels an image may have"
        ) from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError):
        raise ValueError(
            f"{what}: cannot read {path} as an image (not a format Pillow reads)"
        ) from None
    if width < 1 or height < 1:
        raise ValueError(f"{what}: {path} claims {width} x {height} pixels")
    if width * height > MAX_PIXELS:
        raise ValueError(
            f"{what}: {path} is {width} x {height} = {width * height} pixels, more than the "
            f"{MAX_PIXELS} pixels an image may have"
        )
    if kind == "PNG":
        complete = _png_complete(data)
    elif kind == "JPEG":
        complete = _jpeg_complete(data)
    else:
        try:
            with Image.open(io.BytesIO(data)) as im:
                im.load()
            complete = True
        except (OSError, SyntaxError, ValueError):
            complete = False
    if not complete:
        raise ValueError(f"{what}: {path} is truncated (a {kind} file cut short)")
    return width, height
