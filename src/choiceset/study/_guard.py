"""The study server's request guard: an ASGI middleware in front of every route (private).

In order, for every HTTP request:

* the ``Host`` header must name one of the hosts the server was started for (DNS rebinding);
* a body larger than :data:`MAX_BODY_BYTES` is a 413, a POST or PUT without ``Content-Length``
  a 411;
* a state-changing request (any method but GET, HEAD and OPTIONS) that is not authenticated by
  ``Authorization: Bearer`` must come from the server's own origin (``Origin``, or ``Referer``
  where a browser sends no ``Origin``) and carry the session's CSRF token in ``X-CSRF-Token``;
  otherwise it is a 403. Browsers attach an ``Authorization`` header to a cross-origin request
  only after a CORS preflight, which this server never grants, so a Bearer request is not a
  forgery;
* its body must be strict JSON: ``NaN``, ``Infinity`` and numbers out of the float64 range
  (``1e400``) are a 422, never a 500.

Every answer, the guard's own refusals included, carries the security headers, and the CSRF
token of the request's session in ``X-CSRF-Token`` (a page reads it from any same-origin
answer; another origin cannot read answers at all). Each refused request is one log line.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import sys
from collections.abc import Awaitable, Callable, Iterable, MutableMapping
from typing import Any
from urllib.parse import urlsplit

from starlette.datastructures import Headers, MutableHeaders
from starlette.requests import cookie_parser
from starlette.responses import JSONResponse

__all__ = ["CSRF_HEADER", "MAX_BODY_BYTES", "SECURITY_HEADERS", "Guard", "csrf_token", "log"]

#: Requests with a larger body are refused with 413.
MAX_BODY_BYTES = 256 * 1024
CSRF_HEADER = "x-csrf-token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
SECURITY_HEADERS: dict[str, str] = {
    "X-Content-Type-Options": "nosniff",
    "X-Frame-Options": "DENY",
    # "same-origin": same-origin requests keep their Origin and Referer (the CSRF check reads
    # them; "no-referrer" would make a browser send "Origin: null"), other origins get neither.
    "Referrer-Policy": "same-origin",
    "Cache-Control": "no-store",
    "Content-Security-Policy": (
        "default-src 'self'; img-src 'self' data:; font-src 'self' data:; "
        "style-src 'self' 'unsafe-inline'; frame-ancestors 'none'; base-uri 'none'; "
        "form-action 'self'"
    ),
}

log = logging.getLogger("choiceset.study")

Message = MutableMapping[str, Any]
Scope = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]


def csrf_token(session: str) -> str:
    """The CSRF token of a session (participant or experimenter) token: a hash that only a
    holder of the session token (an HttpOnly cookie) or a same-origin page can know."""
    return hashlib.sha256(b"choiceset-csrf\0" + session.encode()).hexdigest()


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


def _finite_float(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):
        raise ValueError(f"number {text[:40]} is out of the float64 range")
    return v


def _bounded_int(text: str) -> int:
    v = int(text)
    if len(text) > 300 and abs(v) > sys.float_info.max:
        raise ValueError(f"number {text[:40]}... is out of the float64 range")
    return v


def strict_json(body: bytes) -> Any:
    """``body`` parsed as strict JSON (ValueError naming the problem otherwise)."""
    try:
        return json.loads(
            body,
            parse_constant=_reject_constant,
            parse_float=_finite_float,
            parse_int=_bounded_int,
        )
    except RecursionError:
        raise ValueError("JSON nested too deeply") from None
    except UnicodeDecodeError:
        raise ValueError("the body is not UTF-8") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"invalid JSON ({exc.msg} at position {exc.pos})") from None


def _origin(url: str) -> str:
    parts = urlsplit(url)
    if not parts.scheme or not parts.netloc:
        return ""
    return f"{parts.scheme}://{parts.netloc}".lower()


def host_name(host_header: str) -> str:
    """The host of a ``Host`` header (no port; IPv6 without brackets), lower case."""
    h = host_header.strip().lower()
    if h.startswith("["):
        return h[1 : h.find("]")] if "]" in h else ""
    return h.rsplit(":", 1)[0] if h.count(":") == 1 else h


class Guard:
    """The middleware; ``expected_csrf(path, cookies)`` gives the tokens a request may carry
    (empty: it has no session a token could belong to), ``bearer_ok(value)`` checks an
    ``Authorization`` header."""

    def __init__(
        self,
        app: Any,
        *,
        hosts: Iterable[str],
        expected_csrf: Callable[[str, dict[str, str]], set[str]],
        issued_csrf: Callable[[str, dict[str, str]], str],
        bearer_ok: Callable[[str], bool],
    ) -> None:
        self.app = app
        self.hosts = {h.lower().strip("[]") for h in hosts}
        self.expected_csrf = expected_csrf
        self.issued_csrf = issued_csrf
        self.bearer_ok = bearer_ok

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        cookies = cookie_parser(headers.get("cookie", ""))
        path: str = scope["path"]
        method: str = scope["method"]

        async def send_secure(message: Message) -> None:
            if message["type"] == "http.response.start":
                out = MutableHeaders(scope=message)
                for k, v in SECURITY_HEADERS.items():
                    out[k] = v
                if CSRF_HEADER not in out:
                    token = self.issued_csrf(path, cookies)
                    if token:
                        out[CSRF_HEADER] = token
            await send(message)

        async def refuse(status: int, detail: str) -> None:
            log.warning("refused %s %s %s: %s", status, method, path[:200], detail)
            await JSONResponse({"detail": detail}, status_code=status)(scope, receive, send_secure)

        host = host_name(headers.get("host", ""))
        if host not in self.hosts:
            await refuse(400, f"host {host[:100]!r} is not served here")
            return
        length = headers.get("content-length")
        if length is not None and (not length.isdigit() or int(length) > MAX_BODY_BYTES):
            await refuse(413, f"request body larger than {MAX_BODY_BYTES} bytes")
            return
        if method in ("POST", "PUT", "PATCH") and length is None:
            await refuse(411, "a Content-Length header is required")
            return
        if method in SAFE_METHODS:
            await self.app(scope, receive, send_secure)
            return
        if not self.bearer_ok(headers.get("authorization", "")):
            own = f"{scope.get('scheme', 'http')}://{headers.get('host', '')}".lower()
            origin = headers.get("origin")
            seen = origin if origin is not None else _origin(headers.get("referer", ""))
            if not seen or seen.lower() != own:
                await refuse(403, f"cross-origin request refused (origin {seen[:100]!r})")
                return
            sent = headers.get(CSRF_HEADER, "")
            if not sent or sent not in self.expected_csrf(path, cookies):
                await refuse(403, "missing or wrong CSRF token (X-CSRF-Token)")
                return
        chunks = []
        more = True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            chunks.append(message.get("body", b""))
            more = message.get("more_body", False)
        body = b"".join(chunks)
        if len(body) > MAX_BODY_BYTES:
            await refuse(413, f"request body larger than {MAX_BODY_BYTES} bytes")
            return
        if body.strip():
            try:
                strict_json(body)
            except ValueError as exc:
                await refuse(422, f"request body: {exc}")
                return
        sent_body = False

        async def replay() -> Message:
            nonlocal sent_body
            if not sent_body:
                sent_body = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send_secure)
