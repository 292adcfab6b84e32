"""Logs: one JSON object a line (or plain text), carrying the current request's context.

``RequestLog`` (in ``middleware``) binds ``request_id``, ``method``, ``path`` (and
``session_id`` when the route has one) for the length of a request; every record logged
meanwhile, in the handler or in a worker thread it started, carries them. ``configure`` is
called by ``python -m service``; an embedding application keeps its own logging set-up.
"""

from __future__ import annotations

import contextvars
import datetime as dt
import json
import logging
import sys
from typing import Any, Literal

__all__ = [
    "JsonFormatter",
    "TextFormatter",
    "bind",
    "configure",
    "context",
    "end_scope",
    "request_scope",
]

_CONTEXT: contextvars.ContextVar[dict[str, Any] | None] = contextvars.ContextVar(
    "planner_log_context", default=None
)
# color_message: uvicorn's copy of a message with ANSI colours, for its own console only.
_STANDARD = set(vars(logging.LogRecord("", 0, "", 0, "", None, None))) | {
    "message",
    "asctime",
    "color_message",
}
# What would start a new line, or move the cursor, where a log is read: C0 and C1 controls
# and Unicode's line and paragraph separators (splitlines() breaks on U+0085 and U+2028).
_CONTROLS = {c: f"\\x{c:02x}" for c in (*range(0x20), 0x7F, *range(0x80, 0xA0))}
_CONTROLS |= {0x2028: "\\u2028", 0x2029: "\\u2029"}
_SEPARATORS = {0x85: "\\u0085", 0x2028: "\\u2028", 0x2029: "\\u2029"}


def context() -> dict[str, Any]:
    """The fields bound to the current request (empty outside one)."""
    return dict(_CONTEXT.get() or {})


def request_scope(**fields: Any) -> contextvars.Token[dict[str, Any] | None]:
    """Start a request's context; ``end_scope(token)`` ends it."""
    return _CONTEXT.set(dict(fields))


def end_scope(token: contextvars.Token[dict[str, Any] | None]) -> None:
    _CONTEXT.reset(token)


def bind(**fields: Any) -> None:
    """Add fields (``session_id``, ``tenant``) to the current request's context, if any."""
    ctx = _CONTEXT.get()
    if ctx is not None:
        ctx.update(fields)


def _fields(record: logging.LogRecord) -> dict[str, Any]:
    out: dict[str, Any] = {
        "ts": dt.datetime.fromtimestamp(record.created, dt.UTC).isoformat(timespec="milliseconds"),
        "level": record.levelname.lower(),
        "logger": record.name,
        "msg": record.getMessage(),
    }
    out.update(context())  # a handler formats as the record is logged, inside the request
    out.update({k: v for k, v in vars(record).items() if k not in _STANDARD})  # extra=...
    return out


class JsonFormatter(logging.Formatter):
    """``{"ts", "level", "logger", "msg", request_id, method, path, status, ...}``."""

    def format(self, record: logging.LogRecord) -> str:
        out = _fields(record)
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        # json.dumps escapes C0 controls; U+0085 and U+2028 it writes as they are.
        return json.dumps(out, default=str, ensure_ascii=False).translate(_SEPARATORS)


class TextFormatter(logging.Formatter):
    """``ts level logger msg key=value ...`` for a terminal."""

    def format(self, record: logging.LogRecord) -> str:
        # Escaped: a path with %0a in it wrote a forged line of its own.
        out = {k: str(v).translate(_CONTROLS) for k, v in _fields(record).items()}
        head = " ".join(out.pop(k) for k in ("ts", "level", "logger", "msg"))
        tail = " ".join(f"{k}={v}" for k, v in out.items())
        text = f"{head} {tail}" if tail else head
        if record.exc_info:
            text += "\n" + self.formatException(record.exc_info)
        return text


def configure(fmt: Literal["json", "text"], level: str = "info") -> None:
    """One handler on the root logger (stderr); uvicorn's loggers propagate to it."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(JsonFormatter() if fmt == "json" else TextFormatter())
    root = logging.getLogger()
    for old in root.handlers[:]:
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(level.upper())
    for name in ("uvicorn", "uvicorn.error", "uvicorn.access"):
        logging.getLogger(name).handlers.clear()
        logging.getLogger(name).propagate = True
