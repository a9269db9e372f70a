"""Image files checked before decoding: a header claiming too many pixels, truncated PNGs and
JPEGs, empty and non-image files are refused with one error naming the file; `offroad segment`
works on large photos at a bounded size."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from offroad.cli import app
from offroad.eval import datasets
from offroad.files import MAX_PIXELS, check_image_file


def huge_header_png(path: Path, width: int = 100_000, height: int = 100_000) -> Path:
    """A tiny PNG whose IHDR claims `width` x `height` (its one IDAT chunk holds nothing)."""

    def chunk(kind: bytes, body: bytes) -> bytes:
        crc = zlib.crc32(kind + body) & 0xFFFFFFFF
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", crc)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    data = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b""))
    path.write_bytes(data + chunk(b"IEND", b""))
    return path


def photo(path: Path, h: int = 120, w: int = 160) -> Path:
    rng = np.random.default_rng(0)
    ok = cv2.imwrite(str(path), rng.integers(0, 255, (h, w, 3), dtype=np.uint8))
    assert ok
    return path


def truncated(path: Path) -> Path:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def bad_files(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """Each bad file and the words its error must contain."""
    text = tmp_path / "notes.png"
    text.write_text("not a picture\n")
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    return {
        "huge": (huge_header_png(tmp_path / "huge.png"), "pixels an image may have"),
        "jpeg": (truncated(photo(tmp_path / "cut.jpg")), "truncated"),
        "png": (truncated(photo(tmp_path / "cut.png")), "truncated"),
        "empty": (empty, "empty"),
        "text": (text, "cannot read"),
    }


@pytest.mark.parametrize("kind", ["huge", "jpeg", "png", "empty", "text"])
def test_read_rgb_refuses_bad_files(tmp_path: Path, kind: str) -> None:
    path, words = bad_files(tmp_path)[kind]
    with pytest.raises(ValueError, match=words) as e:
        datasets.read_rgb(path)
    assert str(path) in str(e.value)
    with pytest.raises(ValueError, match=words):
        check_image_file(path)


def test_huge_header_is_refused_before_decoding(tmp_path: Path) -> None:
    """The 74-byte file is refused by its header, against the documented limit."""
    path = huge_header_png(tmp_path / "huge.png")
    assert path.stat().st_size < 100
    small = huge_header_png(tmp_path / "wide.png", 16_000, 10_000)
    with pytest.raises(ValueError, match="16000 x 10000 = 160000000 pixels"):
        datasets.read_rgb(small)
    with pytest.raises(ValueError, match=f"more than the {MAX_PIXELS} pixels"):
        datasets.read_rgb(path)


def test_good_files_still_read(tmp_path: Path) -> None:
    for name in ("a.png", "a.jpg", "a.bmp"):
        p = photo(tmp_path / name)
        assert check_image_file(p) == (160, 120)
        assert datasets.read_rgb(p).shape == (120, 160, 3)


def test_mask_readers_check_too(tmp_path: Path) -> None:
    """The datasets' mask reader goes through the same check, naming the dataset."""
    root = tmp_path / "ds"
    (root / "images").mkdir(parents=True)
    (root / "masks").mkdir()
    photo(root / "images" / "a.png", 40, 40)
    cv2.imwrite(str(root / "masks" / "a.png"), np.zeros((40, 40), np.uint8))
    truncated(root / "masks" / "a.png")
    ds = datasets.open_dataset("generic", root)
    with pytest.raises(ValueError, match=r"generic: .*a\.png is truncated"):
        ds.load(ds.samples()[0])


@pytest.mark.parametrize("kind", ["huge", "jpeg", "png", "empty", "text"])
def test_segment_cli_refuses_bad_files(tmp_path: Path, kind: str) -> None:
    path, words = bad_files(tmp_path)[kind]
    r = CliRunner().invoke(app, ["segment", str(path), "--out", str(tmp_path / "out")])
    assert r.exit_code == 2, r.output
    assert words in r.output and str(path.name) in r.output
    assert "Traceback" not in r.output and len(r.output.strip().splitlines()) == 1


def test_segment_cli_bounds_the_working_size(tmp_path: Path) -> None:
    """A 10000 x 10000 photo is segmented at a working size of at most `SEGMENT_MAX_SIDE`, and
    the output says so."""
    from offroad.config import SEGMENT_MAX_SIDE

    big = tmp_path / "big.png"
    image = np.zeros((10_000, 10_000, 3), np.uint8)
    image[5000:] = (90, 140, 60)
    assert cv2.imwrite(str(big), image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    del image
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["segment", str(big), "--out", str(out)])
    assert r.exit_code == 0, r.output
    side = SEGMENT_MAX_SIDE
    assert f"downscaled from 10000 x 10000 to {side} x {side}" in " ".join(r.output.split())
    masks = np.load(out / "masks.npz")["masks"]
    assert masks.shape[1:] == (side, side)


def test_fit_within_keeps_the_aspect_and_small_images() -> None:
    from offroad.perception.pipeline import fit_within

    small = np.zeros((30, 40, 3), np.uint8)
    assert fit_within(small, 40) is small
    assert fit_within(np.zeros((300, 1000, 3), np.uint8), 100).shape == (30, 100, 3)
    assert fit_within(np.zeros((1000, 3), np.uint8), 10).shape == (10, 1)
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="max_side"):
            fit_within(small, bad)  # type: ignore[arg-type]


def test_damaged_saved_masks_and_bag_images_are_refused_cleanly(tmp_path: Path) -> None:
    """The labelling session starts a draft empty over a damaged saved mask, and a bag's
    CompressedImage that claims a huge size is a MessageError naming it, both before decoding."""
    from types import SimpleNamespace

    from label_helpers import make_folder
    from offroad.label.session import LabelSession
    from offroad.ros.messages import MessageError, image_to_rgb

    make_folder(tmp_path, 1)
    (tmp_path / "masks").mkdir(exist_ok=True)
    huge = huge_header_png(tmp_path / "masks" / "frame_000.png").read_bytes()
    view = LabelSession(tmp_path).view(0)
    assert view.states == {} and "unreadable" in view.note
    msg = SimpleNamespace(format="png", data=np.frombuffer(huge, np.uint8))
    with pytest.raises(MessageError, match="CompressedImage.*more than"):
        image_to_rgb(msg)
