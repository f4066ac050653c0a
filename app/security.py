"""The request guard in front of every route: Host allow-list, token, bounded JSON bodies,
same-origin writes, and honest ``OPTIONS`` / ``405`` answers.

A pure ASGI middleware (:class:`RequestGuard`), checked in this order; each refusal is JSON
``{"detail": ...}``:

1. **Host** must name an allowed host (the bound address, ``localhost``, ``127.0.0.1``,
   ``[::1]``, and each ``--allow-host``), whatever the port: a page on
   ``attacker.example`` that re-resolves its name to 127.0.0.1 (DNS rebinding) sends its own
   name and gets 403.
2. **Token** (only when one is set: ``flowviz serve --host`` beyond loopback): ``?token=``,
   ``Authorization: Bearer`` or the ``flowviz_token`` cookie, which a response to a request
   carrying a valid ``?token=`` sets, so the page's own fetches (and the viser websocket on
   the same host) carry it. Missing or wrong: 401.
3. **Methods**: ``OPTIONS`` answers 204 with ``Allow`` listing the path's methods; a method
   the path does not have answers 405 with the full ``Allow`` (Starlette's own lists only
   the first route's).
4. **Writes** (POST, PUT, PATCH, DELETE): an ``Origin`` (else ``Referer``) must be the same
   origin as the request's Host (403); no Origin and no Referer is a non-browser client
   and passes. A body, or any Content-Type, must be ``application/json`` (415): cross-site
   "simple" requests (text/plain, forms) are never read.
5. **Body size**: more than :data:`MAX_BODY_BYTES` answers 413, from Content-Length or, for a
   streamed body, as soon as the count passes it; the body is read here (bounded) and
   replayed to the route. A body that is not UTF-8 answers 422 like any malformed JSON.
"""

from __future__ import annotations

import json
import secrets
from dataclasses import dataclass, field
from http.cookies import SimpleCookie
from urllib.parse import parse_qs, urlsplit

from starlette.routing import compile_path

LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")
MAX_BODY_BYTES = 256 * 1024
TOKEN_COOKIE = "flowviz_token"
HTTP_METHODS = frozenset({"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"})
WRITE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})


def new_token() -> str:
    return secrets.token_urlsafe(24)


def host_name(value: str) -> str:
    """The host of a ``Host`` header or URL netloc, lower-case, without port or brackets."""
    value = value.strip().lower()
    if value.startswith("["):
        end = value.find("]")
        return value[1:end] if end > 0 else value
    if value.count(":") == 1:
        return value.split(":", 1)[0]
    return value  # a bare name, or an unbracketed IPv6 address


@dataclass(frozen=True)
class GuardPolicy:
    """Which hosts may be named, the token (None: none required), the body cap."""

    allowed_hosts: frozenset[str] = field(default_factory=lambda: frozenset(LOOPBACK_NAMES))
    token: str | None = None
    max_body_bytes: int = MAX_BODY_BYTES

    @classmethod
    def for_bind(
        cls, host: str, allow_hosts: tuple[str, ...] = (), token: str | None = None
    ) -> GuardPolicy:
        names = {*LOOPBACK_NAMES, host_name(host), *(host_name(h) for h in allow_hosts)}
        names.discard("")
        return cls(frozenset(names), token)

    def host_allowed(self, host_header: str | None) -> bool:
        return host_header is not None and host_name(host_header) in self.allowed_hosts


class RequestGuard:
    def __init__(self, app, policy: GuardPolicy):
        self.app = app
        self.policy = policy

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        headers = _headers(scope)
        host = headers.get("host")
        if not self.policy.host_allowed(host):
            allowed = ", ".join(sorted(self.policy.allowed_hosts))
            return await _refuse(
                send,
                scope,
                403,
                f"host {str(host)[:80]!r} is not allowed (allowed: {allowed}; the server's "
                "operator can allow more hosts, docs/app.md)",
            )
        set_cookie = None
        if self.policy.token is not None:
            given, from_query = _token_of(scope, headers)
            if given is None or not secrets.compare_digest(given, self.policy.token):
                what = "a wrong token" if given is not None else "no token"
                return await _refuse(
                    send,
                    scope,
                    401,
                    f"{what}: this server requires the token printed at start-up "
                    "(open the printed URL with ?token=..., or send Authorization: Bearer)",
                )
            if from_query:
                set_cookie = (
                    f"{TOKEN_COOKIE}={self.policy.token}; Path=/; HttpOnly; SameSite=Strict"
                )
        if scope["type"] == "websocket":
            return await self.app(scope, receive, send)

        method = scope["method"]
        methods = _path_methods(scope)
        if methods:
            allow = ", ".join(sorted({*methods, "OPTIONS"}))
            if method == "OPTIONS":
                return await _send(send, 204, b"", [(b"allow", allow.encode())])
            if method not in methods:
                return await _refuse(
                    send,
                    scope,
                    405,
                    f"method {method} not allowed here; allowed: {allow}",
                    [(b"allow", allow.encode())],
                )
        if method in WRITE_METHODS:
            refusal = _write_refusal(headers)
            if refusal is not None:
                return await _refuse(send, scope, *refusal)
        if method in WRITE_METHODS or "content-length" in headers:
            body = await _read_bounded(receive, headers, self.policy.max_body_bytes)
            if isinstance(body, tuple):
                return await _refuse(send, scope, *body)
            receive = _replay(body, receive)
        if set_cookie is not None:
            send = _with_cookie(send, set_cookie)
        return await self.app(scope, receive, send)


def handshake_refusal(policy: GuardPolicy, headers: dict[str, str], query: str) -> str | None:
    """Why a websocket handshake (the viser viewer's) is refused, or None: the Host, the
    token (query, bearer or cookie) and the Origin, as for the API's writes."""
    host = headers.get("host")
    if not policy.host_allowed(host):
        return f"host {str(host)[:80]!r} is not allowed"
    if policy.token is not None:
        given, _ = _token_of({"query_string": query.encode("latin-1")}, headers)
        if given is None or not secrets.compare_digest(given, policy.token):
            return "no token or a wrong token"
    origin = headers.get("origin")
    if origin is not None:
        parts = urlsplit(origin) if origin != "null" else None
        if parts is None or parts.netloc.lower() != str(host).lower():
            return f"cross-origin websocket refused: Origin {origin[:80]!r}"
    return None


def _headers(scope) -> dict[str, str]:
    out: dict[str, str] = {}
    for k, v in scope.get("headers", ()):
        out.setdefault(k.decode("latin-1").lower(), v.decode("latin-1"))
    return out


def _token_of(scope, headers) -> tuple[str | None, bool]:
    query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
    if query.get("token"):
        return query["token"][0], True
    auth = headers.get("authorization", "")
    if auth.lower().startswith("bearer "):
        return auth[7:].strip(), False
    if "cookie" in headers:
        jar = SimpleCookie()
        try:
            jar.load(headers["cookie"])
        except Exception:
            return None, False
        if TOKEN_COOKIE in jar:
            return jar[TOKEN_COOKIE].value, False
    return None, False


def _write_refusal(headers) -> tuple[int, str] | None:
    origin = headers.get("origin")
    source, what = (origin, "Origin") if origin is not None else (headers.get("referer"), "Referer")
    if source is not None:
        parts = urlsplit(source) if source != "null" else None
        if parts is None or parts.scheme not in ("http", "https") or not parts.netloc:
            return 403, f"cross-origin write refused: {what} {source[:80]!r} is not this server"
        if parts.netloc.lower() != headers.get("host", "").lower():
            return (
                403,
                f"cross-origin write refused: {what} {source[:80]!r} is not this server "
                f"({headers.get('host')}); state changes are accepted from this server's own "
                "page or from clients that send no Origin/Referer",
            )
    ctype = headers.get("content-type")
    has_body = headers.get("content-length", "0") not in ("", "0") or "transfer-encoding" in headers
    if ctype is None:
        if has_body:
            return 415, "a request body must be JSON: send Content-Type: application/json"
        return None
    if ctype.split(";", 1)[0].strip().lower() != "application/json":
        return 415, f"Content-Type {ctype[:60]!r} refused: state changes take application/json"
    return None


async def _read_bounded(receive, headers, cap: int):
    """The whole body (bytes), or (status, detail) when it is over ``cap`` or not UTF-8."""
    length = headers.get("content-length")
    if length is not None:
        if not length.isdigit():
            return 400, f"bad Content-Length {length[:40]!r}"
        if int(length) > cap:
            return 413, f"request body of {int(length):,} bytes is over the limit of {cap:,}"
    chunks, total = [], 0
    while True:
        message = await receive()
        if message["type"] == "http.disconnect":
            break
        chunk = message.get("body", b"")
        total += len(chunk)
        if total > cap:
            return 413, f"request body is over the limit of {cap:,} bytes"
        chunks.append(chunk)
        if not message.get("more_body", False):
            break
    body = b"".join(chunks)
    if body and (headers.get("content-type") or "").lower().startswith("application/json"):
        try:
            body.decode("utf-8")
        except UnicodeDecodeError as exc:
            return 422, [
                {
                    "type": "json_invalid",
                    "loc": ["body", exc.start],
                    "msg": f"JSON decode error: the body is not UTF-8 (byte {exc.start})",
                }
            ]
    return body


def _replay(body: bytes, receive):
    sent = False

    async def replay():
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        return await receive()

    return replay


def _with_cookie(send, cookie: str):
    async def wrapped(message):
        if message["type"] == "http.response.start":
            message = {
                **message,
                "headers": [*message.get("headers", []), (b"set-cookie", cookie.encode())],
            }
        await send(message)

    return wrapped


def _path_methods(scope) -> set[str]:
    """Every method the app's OpenAPI paths answer on this path (empty: no such path)."""
    table = _method_table(scope.get("app"))
    path = scope.get("path", "")
    methods: set[str] = set()
    for regex, route_methods in table:
        if regex.match(path):
            methods |= route_methods
    return methods


_TABLES: dict[int, list] = {}


def _method_table(app) -> list:
    """(path regex, methods) of every documented path, built once per app."""
    if app is None or not hasattr(app, "openapi"):
        return []
    key = id(app)
    if key not in _TABLES:
        table = []
        for template, ops in app.openapi().get("paths", {}).items():
            regex = compile_path(template)[0]
            methods = {m.upper() for m in ops if m.upper() in HTTP_METHODS}
            table.append((regex, methods))
        _TABLES[key] = table
    return _TABLES[key]


async def _refuse(send, scope, status: int, detail, extra_headers=()):
    if scope["type"] == "websocket":
        # refuse the handshake (ASGI websocket denial response where supported, else close)
        await send({"type": "websocket.close", "code": 1008})
        return
    body = json.dumps({"detail": detail}).encode()
    await _send(send, status, body, [(b"content-type", b"application/json"), *extra_headers])


async def _send(send, status: int, body: bytes, headers) -> None:
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [(b"content-length", str(len(body)).encode()), *headers],
        }
    )
    await send({"type": "http.response.body", "body": body})
