"""Atomic file writers shared by labelling, evaluation and export: a file holds either its
old content or all of the new, never a part, and the PNG encoders of masks and images."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

_UMASK = os.umask(0o022)  # read once (os.umask can only read by setting), put back at once
os.umask(_UMASK)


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
