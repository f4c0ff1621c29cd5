"""The API's front door, an ASGI middleware run before FastAPI sees a request.

In this order, for every HTTP request:

1. **Authentication before the body is read**: without ``Authorization: Bearer <token>`` the
   answer is 401 at once; not one byte of the body is received.
2. **Size before parsing**: a ``Content-Length`` above :data:`MAX_BODY_BYTES` is refused with
   413 before the body is read; a body streamed without a length (chunked) is counted as it
   arrives and refused the same way once it passes the limit, so the daemon never holds more
   than the limit of one request.
3. **Strict JSON**: a JSON body must be plain RFC 8259 JSON: ``NaN``, ``Infinity`` and numbers
   that overflow a double (``1e999``) or integers of more than :data:`MAX_INT_DIGITS` digits
   are refused with 422 (Python's parser would accept them and hand the application values it
   cannot store or echo).

Error replies are bounded: :func:`bounded_validation_errors` keeps at most
:data:`MAX_ERRORS` errors, each with its ``loc``, a message of at most :data:`MAX_MSG_CHARS`
characters and its ``type``, and never the offending input itself.
"""

from __future__ import annotations

import json
import math
from collections.abc import Awaitable, Callable, Iterable
from typing import Any

from gcs_planner.service.daemon.auth import token_matches

#: Largest request body accepted (a plan request is a few hundred bytes).
MAX_BODY_BYTES = 64 * 1024
#: Longest integer literal accepted in a JSON body (a uint64 has 20 digits).
MAX_INT_DIGITS = 20
MAX_ERRORS = 20
MAX_MSG_CHARS = 200
MAX_LOC_PARTS = 8
#: The operator page (``web/``) needs no token to load: the page, its static files and the
#: one-time-code exchange (which hands out the token only for a valid, unused code).  Size and
#: strict-JSON rules still apply to them.
PUBLIC_PATHS = frozenset({"/", "/ui/session"})
PUBLIC_PREFIXES = ("/ui/",)
#: Routes whose body is a file, with their own limit (a flight log sent to the replay view).
FILE_BODY_LIMITS = {"/v1/replay": 64 * 1024 * 1024}

Scope = dict[str, Any]
Receive = Callable[[], Awaitable[dict[str, Any]]]
Send = Callable[[dict[str, Any]], Awaitable[None]]


class BodyRejected(ValueError):
    """A request body refused before the application parsed it."""


def _short(text: Any, n: int = MAX_MSG_CHARS) -> str:
    s = str(text)
    return s if len(s) <= n else s[: n - 3] + "..."


def bounded_validation_errors(errors: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """pydantic/FastAPI error dicts reduced to ``loc``, ``msg``, ``type`` (no ``input``)."""
    out = []
    for k, err in enumerate(errors):
        if k >= MAX_ERRORS:
            out.append({"loc": ["body"], "msg": "more errors not shown", "type": "too_many"})
            break
        loc = [p if isinstance(p, int) else _short(p, 64)
               for p in list(err.get("loc", ()))[:MAX_LOC_PARTS]]
        out.append({"loc": loc, "msg": _short(err.get("msg", "")),
                    "type": _short(err.get("type", "value_error"), 64)})
    return out


def _reject_constant(name: str) -> Any:
    raise BodyRejected(f"{name} is not valid JSON (numbers must be finite)")


def _parse_int(text: str) -> int:
    digits = text.lstrip("-")
    if len(digits) > MAX_INT_DIGITS:
        raise BodyRejected(f"integer of {len(digits)} digits (at most {MAX_INT_DIGITS} accepted)")
    return int(text)


def _parse_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise BodyRejected(f"number {_short(text, 40)} overflows a double")
    return value


def check_json_body(body: bytes) -> None:
    """Raise :class:`BodyRejected` unless ``body`` is strict JSON with finite, bounded numbers."""
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise BodyRejected(f"body is not UTF-8 (byte {exc.start})") from None
    try:
        json.loads(text, parse_constant=_reject_constant, parse_int=_parse_int,
                   parse_float=_parse_float)
    except BodyRejected:
        raise
    except json.JSONDecodeError as exc:
        raise BodyRejected(f"invalid JSON at line {exc.lineno} column {exc.colno}: "
                           f"{exc.msg}") from None
    except (ValueError, RecursionError) as exc:
        raise BodyRejected(f"invalid JSON: {_short(exc, 80)}") from None


async def _reply(send: Send, status: int, detail: Any, headers: dict[str, str] | None = None
                 ) -> None:
    payload = json.dumps({"detail": detail}).encode()
    raw = [(b"content-type", b"application/json"),
           (b"content-length", str(len(payload)).encode()), (b"connection", b"close")]
    raw += [(k.encode(), v.encode()) for k, v in (headers or {}).items()]
    await send({"type": "http.response.start", "status": status, "headers": raw})
    await send({"type": "http.response.body", "body": payload})


class RequestGuard:
    """ASGI middleware: token, then body size, then strict JSON (see the module docstring).

    Parameters
    ----------
    app : ASGI application
    token : str
        The bearer token every request must carry.
    max_body_bytes : int
        Body size limit.
    """

    def __init__(self, app: Callable, *, token: str, max_body_bytes: int = MAX_BODY_BYTES) -> None:
        self.app = app
        self.token = token
        self.max_body_bytes = int(max_body_bytes)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope.get("type") != "http":
            await self.app(scope, receive, send)
            return
        headers: dict[bytes, bytes] = {}
        for k, v in scope.get("headers", ()):
            headers.setdefault(k.lower(), v)
        auth = headers.get(b"authorization", b"").decode("latin-1")
        path = scope.get("path", "")
        public = path in PUBLIC_PATHS or (path.startswith(PUBLIC_PREFIXES)
                                          and scope.get("method") in ("GET", "HEAD"))
        limit = FILE_BODY_LIMITS.get(path, self.max_body_bytes)
        if not public and not token_matches(self.token, auth):
            await _reply(send, 401, "missing or wrong bearer token (see api-token in the data "
                         "dir)", {"www-authenticate": "Bearer"})
            return
        length_text = headers.get(b"content-length")
        if length_text is not None:
            try:
                length = int(length_text)
                if length < 0:
                    raise ValueError
            except ValueError:
                await _reply(send, 400, "bad Content-Length header")
                return
            if length > limit:
                await _reply(send, 413, f"request body of {length} bytes is larger than the "
                             f"{limit}-byte limit")
                return
        if scope.get("method") in ("GET", "HEAD", "OPTIONS", "DELETE") and length_text is None \
                and b"transfer-encoding" not in headers:
            await self.app(scope, receive, send)
            return
        chunks: list[bytes] = []
        total = 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            chunk = message.get("body", b"")
            total += len(chunk)
            if total > limit:
                await _reply(send, 413, f"request body is larger than the "
                             f"{limit}-byte limit")
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        ctype = headers.get(b"content-type", b"").split(b";")[0].strip().lower()
        if body and (ctype == b"application/json" or ctype.endswith(b"+json") or not ctype):
            try:
                check_json_body(body)
            except BodyRejected as exc:
                await _reply(send, 422, [{"loc": ["body"], "msg": _short(exc),
                                          "type": "json_invalid"}])
                return
        sent = False

        async def replay() -> dict[str, Any]:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


__all__ = ["MAX_BODY_BYTES", "BodyRejected", "RequestGuard", "bounded_validation_errors",
           "check_json_body"]
