"""The labelling tool's web server: the page, a small JSON API over a `LabelSession`, and the
images of the folder, on 127.0.0.1 unless told otherwise (stdlib `http.server`, no framework).

Routes (everything else is a 404, and nothing outside DIR is ever served):

- `GET /`: the page (`page.html` of this package).
- `GET /api/session`: the folder, the image names, which are labelled, where to start.
- `GET /api/image/I`: image I's masks (ids, colours, areas), button states, labelled or not.
- `GET /api/image/I/annotated.png`, `GET /api/image/I/truth.png`: the numbered image, and the
  image with the ground truth being built drawn on it.
- `POST /api/image/I/states` `{"states": {"ID": "neutral" | "add" | "subtract"}}`: sets the
  buttons, answers as `GET /api/image/I`.
- `POST /api/image/I/save` (same body): writes `masks/NAME.png` and `masks/NAME.json`, answers
  with where it wrote and the next image.
- `GET /files/PATH`: an image file (png, jpg, jpeg) inside DIR, e.g. `files/images/NAME.png`.

A path with `..` or `.` segments (encoded or not), an empty segment (`//etc/passwd`), a
backslash, or one that resolves outside DIR (a symlink pointing out) is refused with a 403, on
`/files/` and on the image routes alike (`offroad.label.session.contained`). A
POST must be `application/json`, so that another web site cannot submit a form to it; while the
server listens on a loopback address, requests must name it in their Host header (no DNS
rebinding). An image file that cannot be read (truncated, larger than `MAX_PIXELS` by its
header, not an image) is checked before decoding and answered with a 422 naming the file.
"""

from __future__ import annotations

import ipaddress
import json
import re
import socket
import sys
import threading
from dataclasses import asdict
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any
from urllib.parse import unquote

from offroad.config import LABEL_MAX_CONNECTIONS, LABEL_TIMEOUT
from offroad.eval.datasets import IMAGE_SUFFIXES
from offroad.label.session import LabelSession, OutsideDir, contained

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
MAX_BODY = 1 << 20  # bytes a POST may carry
DEFAULT_TIMEOUT = LABEL_TIMEOUT
DEFAULT_MAX_CONNECTIONS = LABEL_MAX_CONNECTIONS
_IMAGE_ROUTE = re.compile(r"^/api/image/([^/]+)(?:/(annotated\.png|truth\.png|states|save))?$")
_PAGE_HEADERS = {
    "Content-Security-Policy": "default-src 'none'; img-src 'self'; script-src 'unsafe-inline'; "
    "style-src 'unsafe-inline'; connect-src 'self'; frame-ancestors 'none'",
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "no-referrer",
}


def _shown(text: str, limit: int = 80) -> str:
    """`text` quoted for a message, cut to `limit` characters (a request can carry megabytes)."""
    return repr(text) if len(text) <= limit else repr(text[:limit]) + f"... ({len(text)} chars)"


class RequestError(Exception):
    """A request the server refuses: the HTTP status and a message for the user."""

    def __init__(self, status: HTTPStatus, message: str) -> None:
        super().__init__(message)
        self.status = status


def page_html() -> bytes:
    """The page, from the package's `page.html`."""
    return resources.files("offroad.label").joinpath("page.html").read_bytes()


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class LabelServer(ThreadingHTTPServer):
    """A `ThreadingHTTPServer` serving one `LabelSession`, bound to `host`:`port` (0: any free
    port), not yet serving; `url` is where the page is. A connection silent for `timeout`
    seconds is closed (a 408 when its body is missing), and beyond `max_connections` at once a
    connection is answered 503."""

    daemon_threads = True

    def __init__(
        self,
        session: LabelSession,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        timeout: float = DEFAULT_TIMEOUT,
        max_connections: int = DEFAULT_MAX_CONNECTIONS,
    ) -> None:
        if not isinstance(port, int) or not 0 <= port <= 65535:
            raise ValueError(f"port: expected 0..65535 (0: any free port), got {port!r}")
        if (
            isinstance(timeout, bool)
            or not isinstance(timeout, int | float)
            or not 0 < timeout < float("inf")
        ):
            raise ValueError(f"timeout: expected a positive number of seconds, got {timeout!r}")
        if isinstance(max_connections, bool) or not isinstance(max_connections, int):
            raise ValueError(
                f"max_connections: expected a positive integer, got {max_connections!r}"
            )
        if max_connections < 1:
            raise ValueError(
                f"max_connections: expected a positive integer, got {max_connections!r}"
            )
        # A connection that sends nothing (or not all its body) holds a thread for at most
        # `timeout` seconds, and at most `max_connections` threads are held at once.
        self.timeout_s = float(timeout)
        self.max_connections = max_connections
        self._slots = threading.BoundedSemaphore(max_connections)
        self._open = 0
        self._open_lock = threading.Lock()
        self.session = session
        self.log_requests = False
        self.page = page_html()
        if ":" in host:  # an IPv6 address such as ::1
            self.address_family = socket.AF_INET6
        super().__init__((host, port), LabelHandler)
        self.host = host
        self.port = int(self.server_address[1])
        # While on a loopback address, only requests that name it (no DNS rebinding).
        self.allowed_hosts: set[str] | None = None
        if is_loopback(host):
            names = {host, "localhost", "127.0.0.1", "[::1]"}
            self.allowed_hosts = {f"{n}:{self.port}" for n in names} | (
                names if self.port == 80 else set()
            )

    @property
    def open_connections(self) -> int:
        """How many connections are being served now."""
        with self._open_lock:
            return self._open

    def process_request(self, request: Any, client_address: Any) -> None:
        if not self._slots.acquire(blocking=False):
            self._refuse(request)
            return
        with self._open_lock:
            self._open += 1
        try:
            super().process_request(request, client_address)
        except BaseException:
            self._release()
            raise

    def process_request_thread(self, request: Any, client_address: Any) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._release()

    def _release(self) -> None:
        with self._open_lock:
            self._open -= 1
        self._slots.release()

    def _refuse(self, request: Any) -> None:
        """Answers a connection beyond `max_connections` with a 503 and closes it, without a
        thread (and without waiting on a client that does not read)."""
        body = json.dumps(
            {
                "error": f"connections: expected at most {self.max_connections} at once, try again",
                "status": 503,
            }
        ).encode()
        head = (
            "HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\n"
            f"Content-Length: {len(body)}\r\nConnection: close\r\nRetry-After: 1\r\n\r\n"
        )
        try:
            request.setblocking(False)
            request.send(head.encode() + body)
        except OSError:
            pass
        self.shutdown_request(request)

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"


class LabelHandler(BaseHTTPRequestHandler):
    """One request: routes it, and turns refusals into JSON errors with a message."""

    server: LabelServer
    server_version = "offroad-label"
    sys_version = ""

    def setup(self) -> None:
        super().setup()
        self.connection.settimeout(self.server.timeout_s)  # rfile and wfile read this socket

    def log_message(self, format: str, *args: object) -> None:  # noqa: A002 - stdlib's name
        if self.server.log_requests:
            sys.stderr.write(f"{self.address_string()} {format % args}\n")

    # Answers.

    def _send(
        self,
        status: HTTPStatus,
        body: bytes,
        content_type: str,
        headers: dict[str, str] | None = None,
    ) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        for k, v in (headers or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, obj: object, status: HTTPStatus = HTTPStatus.OK) -> None:
        self._send(status, json.dumps(obj).encode(), "application/json")

    def _error(self, status: HTTPStatus, message: str) -> None:
        self._json({"error": message, "status": int(status)}, status)

    # Checks.

    def _check_host(self) -> None:
        allowed = self.server.allowed_hosts
        host = self.headers.get("Host", "")
        if allowed is not None and host.lower() not in allowed:
            raise RequestError(
                HTTPStatus.FORBIDDEN,
                f"host: expected a Host header naming this server ({self.server.url}), "
                f"got {host!r}",
            )

    def _segments(self) -> list[str]:
        """The request's path, decoded, as segments; a 400 or 403 for any path that could
        step outside the folder."""
        # The target as sent: http.server folds a leading "//" of `self.path` into "/".
        words = self.requestline.split()
        target = words[1] if len(words) >= 2 else self.path
        raw = target.split("?", 1)[0].split("#", 1)[0]
        if not raw.startswith("/"):
            raise RequestError(
                HTTPStatus.BAD_REQUEST, f"path: expected a path starting with '/', got {raw!r}"
            )
        path = unquote(raw, errors="strict")
        segments = path.split("/")[1:]
        if (
            "\x00" in path
            or "\\" in path
            or any(s in (".", "..") for s in segments)
            or "" in segments[:-1]
        ):
            raise RequestError(
                HTTPStatus.FORBIDDEN,
                f"path: expected a path inside DIR without '.', '..' or empty segments, "
                f"got {raw!r}",
            )
        return segments

    def _index(self, text: str) -> int:
        session = self.server.session
        # More digits than any index has are out of range (int() refuses thousands of digits).
        if not re.fullmatch(r"[0-9]+", text) or len(text.lstrip("0")) > 18:
            raise RequestError(
                HTTPStatus.BAD_REQUEST,
                f"index: expected an image index in 0..{len(session) - 1}, got {_shown(text)}",
            )
        try:
            return session.check_index(int(text.lstrip("0") or "0"))
        except ValueError as e:
            raise RequestError(HTTPStatus.BAD_REQUEST, str(e)) from None

    def _body(self) -> dict:
        ctype = self.headers.get("Content-Type", "").split(";", 1)[0].strip().lower()
        if ctype != "application/json":
            raise RequestError(
                HTTPStatus.UNSUPPORTED_MEDIA_TYPE,
                f"Content-Type: expected application/json, got {ctype or 'none'!r}",
            )
        length = self.headers.get("Content-Length")
        # ASCII digits only: str.isdigit also takes digits such as '\u00b2' that int() refuses.
        if length is None or not re.fullmatch(r"[0-9]+", length):
            raise RequestError(
                HTTPStatus.LENGTH_REQUIRED, "Content-Length: expected the body's length in bytes"
            )
        if len(length.lstrip("0")) > len(str(MAX_BODY)) or int(length) > MAX_BODY:
            raise RequestError(
                HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
                f"body: expected at most {MAX_BODY} bytes, got {_shown(length, 20)}",
            )
        try:
            raw = self.rfile.read(int(length))
        except TimeoutError:
            self.close_connection = True
            raise RequestError(
                HTTPStatus.REQUEST_TIMEOUT,
                f"body: expected {length} bytes within {self.server.timeout_s:g} s",
            ) from None
        if len(raw) < int(length):
            self.close_connection = True
            raise RequestError(
                HTTPStatus.BAD_REQUEST, f"body: expected {length} bytes, got {len(raw)}"
            )
        try:
            body = json.loads(raw)
        except (ValueError, UnicodeDecodeError) as e:
            raise RequestError(HTTPStatus.BAD_REQUEST, f"body: expected JSON, got {e}") from None
        except RecursionError:
            raise RequestError(
                HTTPStatus.BAD_REQUEST,
                'body: expected a JSON object {"states": {id: state}}, got JSON nested too deep '
                "to read",
            ) from None
        if not isinstance(body, dict) or "states" not in body:
            raise RequestError(
                HTTPStatus.BAD_REQUEST,
                'body: expected a JSON object {"states": {id: state}}, got '
                + (f"keys {sorted(body)}" if isinstance(body, dict) else type(body).__name__),
            )
        return body

    # Routes.

    def _summary(self) -> dict:
        s = self.server.session
        labelled = s.labelled_all()
        return {
            "dir": str(s.root),
            "count": len(s),
            "names": s.names,
            "files": [p.relative_to(s.root).as_posix() for p in s.images],
            "labelled": labelled,
            "all_labelled": all(labelled),
            "start": s.start_index(),
            "segmenter": s.segmenter_spec,
        }

    def _view(self, index: int) -> dict:
        view = asdict(self.server.session.view(index))
        view["states"] = {str(k): v for k, v in view["states"].items()}
        return view

    def _file(self, segments: list[str]) -> None:
        root = self.server.session.root
        rel = "/".join(segments[1:])
        try:
            target = contained(root, root / rel, f"path: {_shown(rel)}")
            if target.suffix.lower() not in IMAGE_SUFFIXES:
                raise RequestError(
                    HTTPStatus.FORBIDDEN,
                    f"path: only the images of DIR ({', '.join(IMAGE_SUFFIXES)}) are served, "
                    f"got {_shown(rel)}",
                )
            if not target.is_file():
                raise RequestError(HTTPStatus.NOT_FOUND, f"path: no image {_shown(rel)} in DIR")
            data = target.read_bytes()
        except OutsideDir as e:
            raise RequestError(HTTPStatus.FORBIDDEN, str(e)) from None
        except OSError as e:  # a name too long, a file that vanished or may not be read
            raise RequestError(
                HTTPStatus.NOT_FOUND, f"path: no image {_shown(rel)} in DIR ({e.strerror})"
            ) from None
        ctype = {".png": "image/png", ".bmp": "image/bmp"}.get(target.suffix.lower(), "image/jpeg")
        self._send(HTTPStatus.OK, data, ctype)

    def _handle(self, method: str) -> None:
        self._check_host()
        segments = self._segments()
        path = "/" + "/".join(segments)
        session = self.server.session
        if method == "GET" and path in ("/", "/index.html"):
            self._send(HTTPStatus.OK, self.server.page, "text/html; charset=utf-8", _PAGE_HEADERS)
            return
        if method == "GET" and path == "/api/session":
            self._json(self._summary())
            return
        if method == "GET" and segments[0] == "files" and len(segments) > 1:
            self._file(segments)
            return
        m = _IMAGE_ROUTE.match(path)
        if m is None:
            raise RequestError(HTTPStatus.NOT_FOUND, f"path: nothing at {path!r}")
        index, action = self._index(m.group(1)), m.group(2)
        wanted = "POST" if action in ("states", "save") else "GET"
        if method != wanted:
            raise RequestError(
                HTTPStatus.METHOD_NOT_ALLOWED, f"method: {path!r} expects {wanted}, got {method}"
            )
        if action in (None, "annotated.png", "truth.png"):
            try:  # the image is read (and checked) on first use: a bad file is the client's 422
                if action is None:
                    self._json(self._view(index))
                elif action == "annotated.png":
                    self._send(HTTPStatus.OK, session.annotated_png(index), "image/png")
                else:
                    self._send(HTTPStatus.OK, session.overlay_png(index), "image/png")
            except OutsideDir as e:
                raise RequestError(HTTPStatus.FORBIDDEN, str(e)) from None
            except ValueError as e:
                raise RequestError(HTTPStatus.UNPROCESSABLE_ENTITY, str(e)) from None
            except OSError as e:  # the image vanished or may not be read
                raise RequestError(
                    HTTPStatus.UNPROCESSABLE_ENTITY,
                    f"image: {session.images[index].name!r} cannot be read ({e.strerror})",
                ) from None
        else:
            body = self._body()
            try:
                if action == "states":
                    session.set_states(index, body["states"])
                    self._json(self._view(index))
                    return
                saved = session.save(index, body["states"])
            except OutsideDir as e:
                raise RequestError(HTTPStatus.FORBIDDEN, str(e)) from None
            except ValueError as e:
                raise RequestError(HTTPStatus.BAD_REQUEST, str(e)) from None
            except OSError as e:
                raise RequestError(
                    HTTPStatus.INTERNAL_SERVER_ERROR, f"save: could not write the mask: {e}"
                ) from None
            summary = self._summary()
            self._json(
                {
                    "saved": saved.relative_to(session.root).as_posix(),
                    "next": index + 1 if index + 1 < len(session) else None,
                    **summary,
                }
            )

    def _dispatch(self, method: str) -> None:
        try:
            self._handle(method)
        except RequestError as e:
            self._error(e.status, str(e))
        except UnicodeDecodeError:
            self._error(HTTPStatus.BAD_REQUEST, "path: expected UTF-8 after percent-decoding")
        except (BrokenPipeError, ConnectionResetError, TimeoutError):
            self.close_connection = True
        except Exception as e:  # noqa: BLE001 - a message for the page, not a dropped request
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, f"{type(e).__name__}: {e}")

    def do_GET(self) -> None:  # noqa: N802 - http.server's name
        self._dispatch("GET")

    def do_HEAD(self) -> None:  # noqa: N802
        self._dispatch("GET")

    def do_POST(self) -> None:  # noqa: N802
        self._dispatch("POST")

    def do_PUT(self) -> None:  # noqa: N802
        self._dispatch("PUT")

    def do_DELETE(self) -> None:  # noqa: N802
        self._dispatch("DELETE")


# `make_server(session, host, port, timeout, max_connections)`: the server, as `LabelServer`.
make_server = LabelServer


def serve_in_thread(server: LabelServer) -> threading.Thread:
    """Starts `server.serve_forever` in a daemon thread (tests; `server.shutdown()` stops it)."""
    thread = threading.Thread(
        target=server.serve_forever,
        kwargs={"poll_interval": 0.05},
        name="offroad-label",
        daemon=True,
    )
    thread.start()
    return thread
