"""A reasoner that asks any OpenAI-compatible chat-completions endpoint (OpenAI, vLLM, SGLang,
llama.cpp, Ollama, LM Studio...) which numbered regions are drivable.

One user message carries the prompt and the picture (a base64 data URL). With `structured`,
the reply is constrained by a JSON schema that allows only the drawn ids; an endpoint that
refuses `response_format` is asked again in plain text, and is not offered it again. Retries
(429, 5xx, timeouts, dropped connections) are done here, with jittered exponential backoff, so
they can be counted; after the last one the `Answer` names the error: `choose` never raises
for a bad or missing reply, nor reads more of one than `max_reply_bytes`. The API key is read
from the environment and never appears in a log, an error, an answer or the reasoner's repr.
"""

from __future__ import annotations

import base64
import logging
import os
import random
import re
import time
from collections.abc import Callable
from typing import Any
from urllib.parse import urlsplit, urlunsplit

import cv2
import numpy as np

from offroad.vlm.parse import parse_answer
from offroad.vlm.types import Answer, Query

log = logging.getLogger(__name__)

OPENAI_BASE_URL = "https://api.openai.com/v1"
NO_KEY = "not-needed"  # sent to a local server when the key's variable is unset
SCRUB_MIN = 8  # characters: shorter keys are placeholders, not secrets, and are not scrubbed
IMAGE_FORMATS = {"png": ("png", ".png"), "jpeg": ("jpeg", ".jpg"), "jpg": ("jpeg", ".jpg")}
JPEG_QUALITY = 95
BACKOFF_BASE = 0.5  # seconds before the first retry; doubled for each next one
BACKOFF_MAX = 30.0  # seconds, the longest wait between two tries
RETRY_AFTER_MAX = 60.0  # seconds: a server's Retry-After is honoured up to this
MAX_REPLY_BYTES = 4 * 2**20  # the default cap on a reply's body, decoded
RETRY_STATUS = frozenset({408, 429})  # and every 5xx
# A refused response_format: the message mentions it (vLLM, llama.cpp, OpenAI and LiteLLM
# all name the parameter or the feature).
REFUSED_SCHEMA = re.compile(
    r"response_format|json_schema|json schema|structured output|guided", re.I
)
# Models that reject sampling parameters (temperature other than 1, top_p, seed).
REASONING_MODEL = re.compile(r"^(gpt-5|o[134])(\b|[-_.]|$)", re.I)


def is_reasoning_model(model: str) -> bool:
    """True for GPT-5 and o-series models ("gpt-5-mini", "o3", "o4-mini", "openai/o1"), which
    take no temperature, top_p or seed."""
    return bool(REASONING_MODEL.match(model.rsplit("/", 1)[-1]))


def ids_schema(ids: list[int], single: bool) -> dict[str, Any]:
    """The `response_format` that lets a reply name only `ids` (at most one with `single`)."""
    array: dict[str, Any] = {"type": "array", "items": {"type": "integer", "enum": list(ids)}}
    if single:
        array["maxItems"] = 1
    return {
        "type": "json_schema",
        "json_schema": {
            "name": "drivable_regions",
            "strict": True,
            "schema": {
                "type": "object",
                "properties": {"ids": array},
                "required": ["ids"],
                "additionalProperties": False,
            },
        },
    }


def encode_image(image: np.ndarray, image_format: str = "png") -> str:
    """`image` (H, W, 3) uint8 RGB as a `data:image/...;base64,...` URL."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise TypeError("query.shown: expected an (H, W, 3) uint8 RGB numpy array")
    if image.ndim != 3 or image.shape[2] != 3 or image.shape[0] < 1 or image.shape[1] < 1:
        raise ValueError(f"query.shown: expected shape (H, W, 3), got {image.shape}")
    mime, ext = IMAGE_FORMATS[image_format]
    params = [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY] if mime == "jpeg" else []
    ok, buf = cv2.imencode(ext, np.ascontiguousarray(image[..., ::-1]), params)
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 3-channel image
        raise ValueError("query.shown: OpenCV could not encode the picture")
    return f"data:image/{mime};base64,{base64.b64encode(buf.tobytes()).decode('ascii')}"


def _redact_url(url: str) -> str:
    """`url` with any user:password part replaced by ***."""
    parts = urlsplit(url)
    if "@" not in parts.netloc:
        return url
    host = parts.netloc.rsplit("@", 1)[1]
    return urlunsplit(parts._replace(netloc=f"***@{host}"))


class ReplyTooLarge(Exception):
    """A reply's body is longer than the reasoner's `max_reply_bytes`."""

    def __init__(self, limit: int) -> None:
        super().__init__(f"reply larger than max_reply_bytes={limit} bytes")
        self.limit = limit


# The keys of live reasoners, scrubbed from the records of the loggers that can show what a
# server sent (the SDK's and httpx's debug logs print response headers).
_SECRETS: set[str] = set()
LEAKY_LOGGERS = (
    "openai",
    "openai._base_client",
    "httpx",
    "httpcore",
    "httpcore.connection",
    "httpcore.http11",
    "httpcore.http2",
    "httpcore.proxy",
)


def _scrub_secrets(text: str) -> str:
    for secret in _SECRETS:
        text = text.replace(secret, "***")
    return text


class _ScrubSecrets(logging.Filter):
    """Rewrites a record's message (and traceback) without the keys in `_SECRETS`."""

    def filter(self, record: logging.LogRecord) -> bool:
        if not _SECRETS:
            return True
        text = record.getMessage()
        clean = _scrub_secrets(text)
        if clean != text:
            record.msg, record.args = clean, ()
        if record.exc_info and not record.exc_text:
            record.exc_text = logging.Formatter().formatException(record.exc_info)
        if record.exc_text:
            record.exc_text = _scrub_secrets(record.exc_text)
        return True


_SCRUB_FILTER = _ScrubSecrets()


def _guard_logs(secret: str) -> None:
    _SECRETS.add(secret)
    for name in LEAKY_LOGGERS:
        logger = logging.getLogger(name)
        if _SCRUB_FILTER not in logger.filters:
            logger.addFilter(_SCRUB_FILTER)


def _capped_client(openai: Any, max_bytes: int, secret: str, deadline: float) -> Any:
    """An httpx client (the SDK's defaults) that reads a body only up to `max_bytes` decoded
    bytes: a longer one, by its Content-Length or as it arrives, raises `ReplyTooLarge` and the
    connection is closed without reading the rest. `secret` is scrubbed from what the server
    sent (the body, the headers, the reason phrase) before the SDK sees any of it.

    A request ends within `deadline` seconds in all (httpx's timeout is per read, so a server
    sending a byte now and then would hold it for ever): a timer shuts the connection's socket
    down, and the request raises httpx's ReadTimeout. Each request opens its own connection
    (no keep-alive) so that the timer knows the socket."""
    import socket
    import threading

    import httpx

    raw_secret = secret.encode()

    def scrub(data: bytes) -> bytes:
        return data.replace(raw_secret, b"***") if raw_secret else data

    class CappedClient(openai.DefaultHttpxClient):
        def send(self, request: Any, *, stream: bool = False, **kwargs: Any) -> Any:
            ends = time.monotonic() + deadline
            sockets: list[Any] = []
            expired = threading.Event()

            def trace(event: str, info: dict[str, Any]) -> None:
                if event == "connection.connect_tcp.complete":
                    sock = info["return_value"].get_extra_info("socket")
                    if sock is not None:
                        sockets.append(sock)
                        if expired.is_set():
                            cut()

            def cut() -> None:
                expired.set()
                for sock in sockets:
                    try:
                        sock.shutdown(socket.SHUT_RDWR)
                    except OSError:
                        pass  # already closed

            request.extensions = {**request.extensions, "trace": trace}
            timer = threading.Timer(deadline, cut)
            timer.daemon = True
            timer.start()
            try:
                return self._send_capped(request, stream, ends, **kwargs)
            except httpx.TimeoutException:
                raise
            except Exception as error:
                if expired.is_set() or time.monotonic() >= ends:
                    raise httpx.ReadTimeout(
                        f"no complete reply within {deadline:g} s", request=request
                    ) from error
                raise
            finally:
                timer.cancel()

        def _send_capped(self, request: Any, stream: bool, ends: float, **kwargs: Any) -> Any:
            response = super().send(request, stream=True, **kwargs)
            if raw_secret:
                response.headers = httpx.Headers([(k, scrub(v)) for k, v in response.headers.raw])
                phrase = response.extensions.get("reason_phrase")
                if isinstance(phrase, bytes):
                    response.extensions["reason_phrase"] = scrub(phrase)
            if stream:
                return response
            try:
                length = response.headers.get("content-length", "")
                encoded = response.headers.get("content-encoding", "identity") != "identity"
                declared = length.isascii() and length.isdigit()  # "²" is a digit to isdigit
                if declared and not encoded and int(length) > max_bytes:
                    raise ReplyTooLarge(max_bytes)
                chunks, total = [], 0
                for chunk in response.iter_bytes():
                    if time.monotonic() >= ends:
                        raise httpx.ReadTimeout("past the deadline", request=request)
                    total += len(chunk)
                    if total > max_bytes:
                        raise ReplyTooLarge(max_bytes)
                    chunks.append(chunk)
                # What Response.read() stores: the body is then read, as the SDK expects.
                response._content = scrub(b"".join(chunks))
            finally:
                response.close()
            return response

    return CappedClient(
        headers={"accept-encoding": "identity"},
        limits=httpx.Limits(max_connections=100, max_keepalive_connections=0),
    )


def _check_number(name: str, value: object, low: float, high: float, low_open: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"{name}: expected a number, got {value!r}")
    value = float(value)
    too_low = value <= low if low_open else value < low
    if not np.isfinite(value) or too_low or value > high:
        bounds = f"{'(' if low_open else '['}{low:g}, {high:g}]"
        raise ValueError(f"{name}: expected a number in {bounds}, got {value!r}")
    return value


class OpenAIReasoner:
    """Asks `model` at `base_url` (default: OpenAI's API; never the `OPENAI_BASE_URL`
    variable, so a spec always says where it goes) through the `openai` SDK.

    `api_key_env` names the environment variable holding the key (unset: a placeholder, for
    a local server; an error for OpenAI's own API). `timeout` seconds per try, for all of it
    (connecting, sending, every read of the reply); `max_retries`
    more tries after a 429, 5xx, timeout or dropped connection, waiting `backoff_base * 2**k`
    seconds (times a seeded jitter in [0.5, 1.5), at most `BACKOFF_MAX`, at least a server's
    Retry-After) through `sleep`; `retry_budget` retries in all over the reasoner's life (a
    run: a server that is down costs each call its tries only until the budget is spent, and
    each call after that one try; None: no bound). `temperature`, `top_p` and `seed` are
    sent except to GPT-5 and o-series models. `structured` asks for JSON that can name only
    the drawn ids. `image_format` "png" (lossless) or "jpeg". A reply's body longer than
    `max_reply_bytes` (default `MAX_REPLY_BYTES`, 4 MiB) is not read on: the answer's failure
    names the limit.
    """

    def __init__(
        self,
        model: str,
        base_url: str | None = None,
        *,
        api_key_env: str = "OPENAI_API_KEY",
        timeout: float = 60.0,
        max_retries: int = 3,
        retry_budget: int | None = 20,
        temperature: float = 0.0,
        top_p: float = 1.0,
        seed: int = 0,
        structured: bool = True,
        image_format: str = "png",
        backoff_base: float = BACKOFF_BASE,
        max_reply_bytes: int = MAX_REPLY_BYTES,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not isinstance(model, str) or not model.strip() or model != model.strip():
            raise ValueError(f"model: expected a model name, got {model!r}")
        if base_url is not None:
            if not isinstance(base_url, str):
                raise TypeError(f"base_url: expected a URL string or None, got {base_url!r}")
            parts = urlsplit(base_url)
            if parts.scheme not in ("http", "https") or not parts.hostname:
                raise ValueError(
                    f"base_url: expected an http(s) URL such as http://127.0.0.1:8000/v1, "
                    f"got {_redact_url(base_url)!r}"
                )
        if not isinstance(api_key_env, str) or not re.fullmatch(
            r"[A-Za-z_][A-Za-z0-9_]*", api_key_env
        ):
            raise ValueError(
                f"api_key_env: expected an environment variable's name, got {api_key_env!r}"
            )
        self.timeout = _check_number("timeout", timeout, 0.0, 3600.0, low_open=True)
        if isinstance(max_retries, bool) or not isinstance(max_retries, int) or max_retries < 0:
            raise ValueError(f"max_retries: expected an integer >= 0, got {max_retries!r}")
        if retry_budget is not None and (
            isinstance(retry_budget, bool) or not isinstance(retry_budget, int) or retry_budget < 0
        ):
            raise ValueError(
                f"retry_budget: expected an integer >= 0 or None, got {retry_budget!r}"
            )
        self.temperature = _check_number("temperature", temperature, 0.0, 2.0, low_open=False)
        self.top_p = _check_number("top_p", top_p, 0.0, 1.0, low_open=True)
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
            raise TypeError(f"seed: expected an integer, got {seed!r}")
        if not isinstance(structured, bool):
            raise TypeError(f"structured: expected True or False, got {structured!r}")
        if image_format not in IMAGE_FORMATS:
            raise ValueError(
                f"image_format: expected one of {sorted(IMAGE_FORMATS)}, got {image_format!r}"
            )
        self.backoff_base = _check_number("backoff_base", backoff_base, 0.0, 60.0, low_open=False)
        if (
            isinstance(max_reply_bytes, bool)
            or not isinstance(max_reply_bytes, int)
            or max_reply_bytes < 1
        ):
            raise ValueError(
                f"max_reply_bytes: expected an integer >= 1 (bytes), got {max_reply_bytes!r}"
            )
        if not callable(sleep):
            raise TypeError(f"sleep: expected a function of seconds, got {sleep!r}")

        key = os.environ.get(api_key_env, "")
        if not key:
            if base_url is None:
                raise ValueError(
                    f"api_key_env: the environment variable {api_key_env} is not set "
                    "(OpenAI's API needs a key; a local server takes a base_url)"
                )
            key = NO_KEY
        try:
            import openai
        except ImportError as e:  # pragma: no cover - the venv has it
            raise ImportError(
                f"the openai reasoner needs the openai package: pip install 'openai>=1.40' ({e})"
            ) from e

        self.model = model
        self.base_url = base_url
        self.api_key_env = api_key_env
        self.max_retries = max_retries
        self.retry_budget = retry_budget
        self.retries_spent = 0  # retries after transient failures, over all calls
        self.max_reply_bytes = max_reply_bytes
        self.seed = int(seed)
        self.structured = structured
        self.image_format = image_format
        self.sampling = not is_reasoning_model(model)
        self.structured_refused = False  # set once the endpoint refuses response_format
        self.name = f"openai:{model}" + (f"@{_redact_url(base_url)}" if base_url else "")
        self._sleep = sleep
        self._rng = random.Random(self.seed)
        self._openai = openai
        # Scrubbed from everything given back; a "key" this short is a placeholder ("EMPTY").
        self._secret = key if key != NO_KEY and len(key) >= SCRUB_MIN else ""
        if self._secret:
            _guard_logs(self._secret)
        self._client = openai.OpenAI(
            base_url=base_url or OPENAI_BASE_URL,
            api_key=key,
            timeout=self.timeout,
            max_retries=0,
            http_client=_capped_client(openai, max_reply_bytes, self._secret, self.timeout),
        )

    @property
    def cache_key(self) -> list[object]:
        """What makes two answers comparable, for `offroad.vlm.Cached` (never the key): the
        model, the endpoint and the sampling parameters actually sent."""
        sampling = [self.temperature, self.top_p, self.seed] if self.sampling else None
        url = _redact_url(self.base_url) if self.base_url else None
        return [self.model, url, sampling, self.structured, self.image_format]

    def __repr__(self) -> str:
        return (
            f"OpenAIReasoner(model={self.model!r}, base_url="
            f"{_redact_url(self.base_url) if self.base_url else None!r}, "
            f"api_key_env={self.api_key_env!r}, timeout={self.timeout}, "
            f"max_retries={self.max_retries}, structured={self.structured})"
        )

    def __getstate__(self) -> dict[str, Any]:
        raise TypeError("OpenAIReasoner holds an API client and key: it is not pickled")

    def close(self) -> None:
        """Close the HTTP connections."""
        self._client.close()

    # -- the request -------------------------------------------------------------------

    def request(self, query: Query, structured: bool) -> dict[str, Any]:
        """The keyword arguments of `chat.completions.create` for `query`."""
        url = encode_image(query.shown, self.image_format)
        kwargs: dict[str, Any] = {
            "model": self.model,
            "messages": [
                {
                    "role": "user",
                    "content": [
                        {"type": "text", "text": query.prompt},
                        {"type": "image_url", "image_url": {"url": url}},
                    ],
                }
            ],
        }
        if self.sampling:
            kwargs.update(temperature=self.temperature, top_p=self.top_p, seed=self.seed)
        if structured:
            kwargs["response_format"] = ids_schema(query.ids, query.single)
        return kwargs

    # -- answering ---------------------------------------------------------------------

    def _scrub(self, text: str) -> str:
        return text.replace(self._secret, "***") if self._secret else text

    def _answer(self, query: Query, ids: list[int] | None = None, **fields: Any) -> Answer:
        ids = list(ids or [])
        fields.setdefault("model", self.model)
        return Answer(ids=ids, mask=query.regions.union(ids), **fields)

    def _delay(self, attempt: int, error: Exception) -> float:
        delay = min(BACKOFF_MAX, self.backoff_base * 2**attempt * (0.5 + self._rng.random()))
        response = getattr(error, "response", None)
        header = response.headers.get("retry-after") if response is not None else None
        try:
            after = float(header) if header is not None else None
        except ValueError:
            after = None
        if after is not None and 0.0 <= after <= RETRY_AFTER_MAX:
            delay = max(delay, after)
        return delay

    def _describe(self, error: Exception) -> str:
        openai = self._openai
        too_large = _too_large(error)
        if too_large is not None:
            text = f"reply too large: more than max_reply_bytes={too_large.limit} bytes"
        elif isinstance(error, openai.APITimeoutError):
            text = f"timeout after {self.timeout:g} s"
        elif isinstance(error, openai.APIConnectionError):
            cause = error.__cause__
            text = "connection error" + (f": {type(cause).__name__}: {cause}" if cause else "")
        elif isinstance(error, openai.APIStatusError):
            body = error.body
            said = body.get("message") if isinstance(body, dict) else None
            text = f"HTTP {error.status_code}: {said if isinstance(said, str) else error.message}"
        else:
            text = f"malformed response: {type(error).__name__}: {error}"
        return self._scrub(text)[:500]

    def _retryable(self, error: Exception) -> bool:
        openai = self._openai
        if _too_large(error) is not None:  # the same server would send it again
            return False
        if isinstance(error, openai.APIConnectionError):  # timeouts included
            return True
        if isinstance(error, openai.APIStatusError):
            return error.status_code in RETRY_STATUS or error.status_code >= 500
        return False

    def _refused_schema(self, error: Exception) -> bool:
        openai = self._openai
        if not isinstance(error, openai.APIStatusError) or error.status_code not in (400, 422):
            return False
        return bool(REFUSED_SCHEMA.search(f"{error.message} {error.body}"))

    def choose(self, query: Query) -> Answer:
        """Ask the endpoint about `query`; the `Answer` records the exchange, and its
        `failure` says what went wrong (never an exception, except for a bad `query`)."""
        if not isinstance(query, Query):
            raise TypeError(f"query: expected a Query, got {type(query).__name__}")
        drawn = query.ids
        if not drawn:  # nothing to name: not worth a request
            return self._answer(query, failure="no drivable area")
        structured = self.structured and not self.structured_refused
        retries = 0
        attempt = 0  # transient failures so far
        while True:
            kwargs = self.request(query, structured)
            start = time.perf_counter()
            try:
                response = self._client.chat.completions.create(**kwargs)
            except Exception as error:  # noqa: BLE001 - every failure becomes an Answer
                latency = time.perf_counter() - start
                if structured and self._refused_schema(error):
                    log.warning("%s refused response_format; asking in plain text", self.name)
                    self.structured_refused = True
                    structured = False
                    retries += 1
                    continue
                spent = self.retry_budget is not None and self.retries_spent >= self.retry_budget
                if self._retryable(error) and attempt < self.max_retries and not spent:
                    delay = self._delay(attempt, error)
                    log.warning(
                        "%s: %s; retry %d of %d in %.2f s",
                        self.name,
                        self._describe(error),
                        attempt + 1,
                        self.max_retries,
                        delay,
                    )
                    self._sleep(delay)
                    attempt += 1
                    retries += 1
                    self.retries_spent += 1
                    continue
                failure = self._describe(error)
                if self._retryable(error) and attempt < self.max_retries and spent:
                    failure += (
                        f" (not retried: the run's retry_budget of {self.retry_budget} is spent)"
                    )
                return self._answer(query, latency=latency, retries=retries, failure=failure)
            latency = time.perf_counter() - start
            return self._read(query, response, latency, retries)

    def _read(self, query: Query, response: object, latency: float, retries: int) -> Answer:
        record: dict[str, Any] = {"latency": latency, "retries": retries}
        choices = getattr(response, "choices", None)
        if not isinstance(choices, list) or not choices:
            kind = type(response).__name__
            return self._answer(
                query,
                failure=f"malformed response: no choices ({kind})",
                raw=self._scrub(response if isinstance(response, str) else ""),
                **record,
            )
        served = getattr(response, "model", None)
        if isinstance(served, str) and served:
            record["model"] = self._scrub(served)[:500]
        message = getattr(choices[0], "message", None)
        content = getattr(message, "content", None)
        if not isinstance(content, str):
            refusal = getattr(message, "refusal", None)
            failure = f"refused: {refusal}" if refusal else "malformed response: no content"
            return self._answer(query, failure=self._scrub(str(failure))[:500], **record)
        parsed = parse_answer(content, query.ids, query.single, query.regions.parts)
        return self._answer(
            query,
            ids=parsed.ids,
            raw=self._scrub(content),
            dropped=parsed.dropped,
            failure=parsed.failure,
            **record,
        )


def _too_large(error: BaseException) -> ReplyTooLarge | None:
    """The `ReplyTooLarge` behind `error` (the SDK wraps it in a connection error), if any."""
    seen: BaseException | None = error
    for _ in range(4):
        if isinstance(seen, ReplyTooLarge) or seen is None:
            return seen
        seen = seen.__cause__ or seen.__context__
    return None
