"""The labelling tool under hostile input: bodies and paths that once reached a 500, image
symlinks that lead outside DIR on every route, and what an interrupted save leaves behind."""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from label_helpers import make_folder, request, serving
from offroad.label import LabelServer, LabelSession, make_server, write_atomic
from offroad.label.server import serve_in_thread


@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[LabelServer, Path]]:
    root = tmp_path / "dir"
    make_folder(root, 2)
    outside = tmp_path / "outside"
    outside.mkdir()
    secret = outside / "secret.png"
    cv2.imwrite(str(secret), np.full((120, 160, 3), 200, np.uint8))
    (root / "images" / "x.jpg").symlink_to(secret)  # image 2: a file outside DIR
    with serving(root) as server:
        yield server, root


def test_hostile_bodies_and_paths_get_a_4xx_naming_the_problem(
    served: tuple[LabelServer, Path],
) -> None:
    server, root = served
    json_type = {"Content-Type": "application/json"}
    deep = b'{"states":' * 50000 + b"{}" + b"}" * 50000
    long_name = "a" * 5000
    for method, path, body, headers, status, start in (
        ("POST", "/api/image/0/states", deep, json_type, 400, "body: "),
        ("POST", "/api/image/0/save", deep, json_type, 400, "body: "),
        ("POST", "/api/image/0/states", b"[" * 100000, json_type, 400, "body: "),
        ("GET", f"/files/{long_name}.png", None, {}, 404, "path: "),
        ("GET", f"/files/images/{long_name}.png", None, {}, 404, "path: "),
        ("GET", f"/files/images/{long_name}/x.png", None, {}, 404, "path: "),
        ("GET", "/api/image/" + "9" * 5000, None, {}, 400, "index: "),
        ("GET", "/api/image/" + "9" * 5000 + "/annotated.png", None, {}, 400, "index: "),
        ("GET", "/api/image/" + "0" * 5000 + "/truth.png", None, {}, 200, ""),
        ("POST", "/api/image/" + "9" * 5000 + "/save", b"{}", json_type, 400, "index: "),
        (
            "POST",
            "/api/image/0/save",
            b"{}",
            {**json_type, "Content-Length": "\u00b2"},  # a digit to str.isdigit, not to int
            411,
            "Content-Length: ",
        ),
        (
            "POST",
            "/api/image/0/save",
            b"{}",
            {**json_type, "Content-Length": "1" + "0" * 5000},
            413,
            "body: ",
        ),
    ):
        got, _, data = request(server, method, path, body, headers)
        assert got == status, (method, path[:60], got, data[:200])
        if status != 200:
            message = json.loads(data)["error"]
            assert message.startswith(start) and len(message) < 400, (path[:60], message)
    assert not (root / "masks").exists()  # none of them wrote anything


def test_an_image_symlinked_outside_dir_is_refused_on_every_route(
    served: tuple[LabelServer, Path],
) -> None:
    server, root = served
    json_type = {"Content-Type": "application/json"}
    for method, path in (
        ("GET", "/files/images/x.jpg"),
        ("GET", "/api/image/2"),
        ("GET", "/api/image/2/annotated.png"),
        ("GET", "/api/image/2/truth.png"),
        ("POST", "/api/image/2/states"),
        ("POST", "/api/image/2/save"),
    ):
        body = b'{"states": {}}' if method == "POST" else None
        got, _, data = request(server, method, path, body, json_type if body else None)
        assert got == 403, (path, got, data[:200])
        assert "leads outside DIR" in json.loads(data)["error"], (path, data)
    assert not (root / "masks").exists()
    got, _, _ = request(server, "GET", "/api/image/1/annotated.png")  # the others still are
    assert got == 200


def test_a_symlinked_image_or_mask_outside_dir_is_not_read(tmp_path: Path) -> None:
    root = tmp_path / "dir"
    make_folder(root, 1)
    outside = tmp_path / "outside"
    outside.mkdir()
    cv2.imwrite(str(outside / "secret.png"), np.full((120, 160), 255, np.uint8))
    (root / "images" / "x.png").symlink_to(outside / "secret.png")
    s = LabelSession(root)
    with pytest.raises(ValueError, match="leads outside DIR"):
        s.segmentation(1)
    (root / "masks").mkdir()
    (root / "masks" / "frame_000.png").symlink_to(outside / "secret.png")
    view = LabelSession(root).view(0)
    assert "leads outside DIR" in view.note and not LabelSession(root).truth(0).any()


def test_opening_dir_removes_what_interrupted_saves_left(tmp_path: Path) -> None:
    make_folder(tmp_path, 2)
    masks = tmp_path / "masks"
    masks.mkdir()
    left = [masks / ".frame_000.png.k2j4h1.tmp", masks / ".frame_001.json.a_b9z.tmp"]
    kept = [masks / "notes.tmp", masks / ".other.png.abc.tmp", masks / "frame_000.png.x.tmp"]
    for p in left + kept:
        p.write_bytes(b"partial")
    (masks / ".frame_001.png.dir.tmp").mkdir()  # not a file: left alone
    LabelSession(tmp_path)
    assert [p.exists() for p in left] == [False, False]
    assert all(p.exists() for p in kept) and (masks / ".frame_001.png.dir.tmp").is_dir()


def test_a_mask_and_record_of_different_saves_start_empty(tmp_path: Path) -> None:
    make_folder(tmp_path, 1)
    s = LabelSession(tmp_path)
    _, seg = s.segmentation(0)
    first, second = (str(int(i)) for i in seg.regions.ids[:2])
    s.save(0, {first: "add"})
    record = (tmp_path / "masks" / "frame_000.json").read_bytes()
    s.save(0, {first: "add", second: "add"})
    # A save interrupted between its two writes: the new mask beside the old record.
    write_atomic(tmp_path / "masks" / "frame_000.json", record)
    reopened = LabelSession(tmp_path)
    view = reopened.view(0)
    assert view.states == {} and "different saves" in view.note
    assert not reopened.truth(0).any()
    # Saving again makes a matching pair.
    reopened.save(0, {second: "add"})
    again = LabelSession(tmp_path).view(0)
    assert again.note == "" and again.states == {int(second): "add"}


def test_a_masks_folder_symlinked_outside_dir_is_not_written(tmp_path: Path) -> None:
    root = tmp_path / "dir"
    make_folder(root, 1)
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / ".frame_000.png.abc.tmp").write_bytes(b"not DIR's")
    (root / "masks").symlink_to(outside, target_is_directory=True)
    s = LabelSession(root)
    assert (outside / ".frame_000.png.abc.tmp").exists()  # not DIR's to clean
    with pytest.raises(ValueError, match=r"^masks/ leads outside DIR"):
        s.save(0, {})
    assert sorted(p.name for p in outside.iterdir()) == [".frame_000.png.abc.tmp"]


def test_idle_connections_time_out_and_are_bounded_in_number(tmp_path: Path) -> None:
    make_folder(tmp_path, 1)
    server = make_server(LabelSession(tmp_path), port=0, timeout=3.0, max_connections=4)
    serve_in_thread(server)
    idle: list[socket.socket] = []
    try:
        for k in range(4):  # two that never send their body, two that send nothing
            sock = socket.create_connection(("127.0.0.1", server.port), timeout=10)
            if k < 2:
                sock.sendall(
                    f"POST /api/image/0/save HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n"
                    "Content-Type: application/json\r\nContent-Length: 100\r\n\r\n{".encode()
                )
            idle.append(sock)
        deadline = time.monotonic() + 5
        while server.open_connections < 4 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert server.open_connections == 4
        threads = threading.active_count()
        # A fifth at once is answered 503 straight away, without a thread.
        status, _, data = request(server, "GET", "/api/session")
        assert status == 503 and json.loads(data)["error"].startswith("connections: ")
        assert threading.active_count() <= threads
        # The silent ones are let go after the timeout: a 408 for a missing body.
        for sock in idle[:2]:
            answer = b""
            while chunk := sock.recv(4096):  # to the close: headers and body may come apart
                answer += chunk
            assert answer.startswith(b"HTTP/1.0 408") or answer.startswith(b"HTTP/1.1 408")
            assert b"body: expected 100 bytes within 3 s" in answer
        for sock in idle[2:]:
            assert sock.recv(4096) == b""  # closed
        deadline = time.monotonic() + 5
        while server.open_connections and time.monotonic() < deadline:
            time.sleep(0.01)
        assert server.open_connections == 0
        status, _, _ = request(server, "GET", "/api/session")
        assert status == 200
    finally:
        for sock in idle:
            sock.close()
        server.shutdown()
        server.server_close()


def test_the_connection_limits_are_checked(tmp_path: Path) -> None:
    make_folder(tmp_path, 1)
    session = LabelSession(tmp_path)
    for kwargs, match in (
        ({"timeout": 0}, "^timeout: expected a positive number"),
        ({"timeout": float("nan")}, "^timeout: expected a positive number"),
        ({"timeout": "10"}, "^timeout: expected a positive number"),
        ({"max_connections": 0}, "^max_connections: expected a positive integer"),
        ({"max_connections": 2.5}, "^max_connections: expected a positive integer"),
    ):
        with pytest.raises(ValueError, match=match):
            make_server(session, port=0, **kwargs)  # type: ignore[arg-type]
