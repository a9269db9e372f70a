"""Helpers shared by the labelling tool's tests: a folder of small synthetic images with clear
regions (sky, grass, a dirt trail, a rock), made in a temporary folder, never in the repo."""

from __future__ import annotations

import http.client
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from offroad.label import LabelServer, LabelSession, make_server
from offroad.label.server import serve_in_thread

SKY, GRASS, DIRT, ROCK = (135, 190, 235), (40, 140, 40), (150, 110, 60), (90, 90, 90)


def synthetic_image(k: int, width: int = 160, height: int = 120) -> np.ndarray:
    """(H, W, 3) uint8 RGB: sky above a horizon, grass, a dirt trail whose position depends on
    `k`, and a grey rock on the grass, with a little seeded noise."""
    img = np.zeros((height, width, 3), np.uint8)
    horizon = height // 3
    img[:horizon] = SKY
    img[horizon:] = GRASS
    x0 = width // 4 + 12 * k
    pts = np.array([[x0, height], [x0 + 50, height], [x0 + 30, horizon], [x0 + 18, horizon]])
    cv2.fillPoly(img, [pts.astype(np.int32)], DIRT)
    cv2.circle(img, (width - 25 - 5 * k, height - 30), 14, ROCK, -1)
    rng = np.random.default_rng(k)
    noise = rng.normal(0, 3, img.shape)
    return np.clip(img + noise, 0, 255).astype(np.uint8)


def make_folder(root: Path, count: int = 3, subfolder: bool = True) -> list[Path]:
    """Writes `count` synthetic images as PNG (`root/images/NAME.png`, or `root/NAME.png` with
    `subfolder=False`); returns their paths in order."""
    folder = root / "images" if subfolder else root
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(count):
        p = folder / f"frame_{k:03d}.png"
        cv2.imwrite(str(p), cv2.cvtColor(synthetic_image(k), cv2.COLOR_RGB2BGR))
        paths.append(p)
    return paths


@contextmanager
def serving(root: Path, **server_args: Any) -> Iterator[LabelServer]:
    """A labelling server for the folder `root` on a free port of 127.0.0.1, serving in a
    thread until the block ends."""
    server = make_server(LabelSession(root), port=0, **server_args)
    serve_in_thread(server)
    try:
        yield server
    finally:
        server.shutdown()
        server.server_close()


def request(
    server: LabelServer,
    method: str,
    path: str,
    body: bytes | None = None,
    headers: dict[str, str] | None = None,
) -> tuple[int, dict[str, str], bytes]:
    """A raw request to `server`: `path` is sent exactly as given (no normalising), with a Host
    header naming the server unless `headers` gives one, and a Content-Length for a `body`
    unless `headers` gives one. The status, the headers (lower-case names) and the body."""
    sent = {"Host": f"127.0.0.1:{server.port}", **(headers or {})}
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
    try:
        conn.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
        for k, v in sent.items():
            conn.putheader(k, v)
        if body is not None and "Content-Length" not in sent:
            conn.putheader("Content-Length", str(len(body)))
        conn.endheaders(body)
        r = conn.getresponse()
        return r.status, {k.lower(): v for k, v in r.getheaders()}, r.read()
    finally:
        conn.close()
