"""Pure ASGI middleware: request ids and logs, the body-size limit (before any parsing)
and request metrics."""

from __future__ import annotations

import asyncio
import logging
import re
import secrets
import time

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from planner_core.errors import shown

from . import logs
from .errors import RequestTimeout, TooBig, UnsupportedMediaType, problem_response
from .metrics import Metrics

__all__ = ["REQUEST_ID", "BodyLimit", "RequestLog", "RequestMetrics"]

REQUEST_ID = "X-Request-ID"
_CLIENT_ID = re.compile(r"^[A-Za-z0-9._:/+=-]{1,128}$")  # nothing that could forge a log line
_QUIET = frozenset({"/healthz", "/readyz", "/metrics"})  # probes and scrapes: debug level
access_log = logging.getLogger("service.access")


class RequestLog:
    """Give every request an id (the client's ``X-Request-ID`` if sane, else a new one),
    echo it in the response, bind it to the logs, and log one line when the request ends."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        sent = dict(scope["headers"]).get(REQUEST_ID.lower().encode(), b"").decode("latin-1")
        rid = sent if _CLIENT_ID.match(sent) else secrets.token_hex(8)
        method = scope.get("method", "WS")
        token = logs.request_scope(request_id=rid, method=method, path=scope["path"])
        echo = (REQUEST_ID.lower().encode(), rid.encode())
        status = 500
        close: dict[str, int] = {}  # a stream's close code, which its 101 does not tell
        start = time.perf_counter()

        async def send_wrapper(message: Message) -> None:
            nonlocal status
            kind = message["type"]
            if kind in ("http.response.start", "websocket.accept", "websocket.http.response.start"):
                status = int(message.get("status", 101))
                message = {**message, "headers": [*message.get("headers", ()), echo]}
            elif kind == "websocket.close" and status == 500:
                status = 403  # closed during the handshake: the client sees a 403
            elif kind == "websocket.close":
                close.setdefault("close_code", int(message.get("code", 1000)))
            await send(message)

        async def receive_wrapper() -> Message:
            message = await receive()
            if message["type"] == "websocket.disconnect":  # the client closed it
                close.setdefault("close_code", int(message.get("code", 1005)))
            return message

        failed = False
        try:
            await self.app(scope, receive_wrapper, send_wrapper)
        except BaseException:
            failed = True
            raise
        finally:
            sid = (scope.get("path_params") or {}).get("session_id")
            if sid is not None:
                logs.bind(session_id=sid)
            ms = round((time.perf_counter() - start) * 1000, 3)
            level = (
                logging.ERROR if status >= 500
                else logging.DEBUG if scope["path"] in _QUIET and status < 400
                else logging.INFO
            )  # fmt: skip
            peer = scope.get("client")
            extra = {**logs.context(), "status": status, "duration_ms": ms, **close}
            if peer:
                extra["client"] = peer[0]  # behind nginx, nginx (X-Forwarded-For not trusted)
            access_log.log(level, "%s %s %d", method, scope["path"], status, extra=extra)
            # An unexpected error is logged, with its traceback, by Starlette's outermost
            # middleware, after this one: the request's context stays for it. (Reset, it
            # would be the context this task started with, which on a kept-alive
            # connection is the previous request's.) The task ends with the request.
            if not failed:
                logs.end_scope(token)


class BodyLimit:
    """Refuse bodies over ``max_bytes`` with 413 TooBig, counting the bytes as they arrive,
    and with 408 RequestTimeout a body whose next part takes over ``timeout_s`` to come
    (a Content-Length larger than what is sent would otherwise hold the request forever:
    uvicorn has no such timeout)."""

    def __init__(self, app: ASGIApp, max_bytes: int, timeout_s: float = 60.0) -> None:
        self.app, self.max_bytes, self.timeout_s = app, max_bytes, timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope["headers"]).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.max_bytes:
            await self._refuse(scope, receive, send, int(declared))
            return
        # Buffer the (bounded) body so the limit holds whatever the framing, then replay it.
        messages: list[Message] = []
        size = 0
        while True:
            try:
                async with asyncio.timeout(self.timeout_s):
                    message = await receive()
            except TimeoutError:
                await self._timed_out(scope, receive, send, size)
                return
            messages.append(message)
            if message["type"] != "http.request":
                break
            size += len(message.get("body", b""))
            if size > self.max_bytes:
                await self._refuse(scope, receive, send, size)
                return
            if not message.get("more_body", False):
                break
        encoding = dict(scope["headers"]).get(b"content-encoding", b"").strip().lower()
        if size and encoding not in (b"", b"identity"):
            # Not decoded: the JSON parser would fail on it with a message of its own.
            sent = shown(encoding.decode("latin-1"))
            exc = UnsupportedMediaType(
                f"send the body uncompressed: Content-Encoding {sent} is not decoded",
                errors=[{
                    "loc": ["header", "content-encoding"],
                    "msg": "expected no Content-Encoding (identity)",
                    "input": sent,
                }],
            )  # fmt: skip
            await problem_response(exc)(scope, receive, send)
            return

        async def replay() -> Message:
            return messages.pop(0) if messages else await receive()

        await self.app(scope, replay, send)

    async def _timed_out(self, scope: Scope, receive: Receive, send: Send, size: int) -> None:
        msg = f"no more of the body came for {self.timeout_s:g} s (after {size} bytes)"
        exc = RequestTimeout(
            msg, errors=[{"loc": ["body"], "msg": msg, "input": f"<{size} bytes>"}]
        )
        await problem_response(exc, headers={"Connection": "close"})(scope, receive, send)

    async def _refuse(self, scope: Scope, receive: Receive, send: Send, size: int) -> None:
        msg = f"request body of {size} bytes exceeds the limit of {self.max_bytes}"
        exc = TooBig(msg, errors=[{"loc": ["body"], "msg": msg, "input": f"<{size} bytes>"}])
        await problem_response(exc, headers={"Connection": "close"})(scope, receive, send)


class RequestMetrics:
    """Count requests and time them, labelled by route template (not the raw path)."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app, self.metrics = app, metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        status = 500
        start = time.perf_counter()

        async def send_wrapper(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            route = scope.get("route")
            template = getattr(route, "path", None) or "unmatched"
            self.metrics.request(scope["method"], template, status, time.perf_counter() - start)
