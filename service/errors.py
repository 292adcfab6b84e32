"""The one place where errors become RFC 9457 ``application/problem+json`` bodies.

planner_core errors, request validation, HTTP errors and the service's own errors are all
mapped here; the WebSocket stream sends the same body under ``{"type": "error", ...}``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import re
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError, WebSocketRequestValidationError
from pydantic import ValidationError as PydanticValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import JSONResponse
from starlette.routing import Match

from planner_core import errors as core

from .schemas import MAP_KINDS

__all__ = [
    "PROBLEM_JSON",
    "MapInUse",
    "MapNotFound",
    "MessageInvalid",
    "PlannerInputError",
    "RequestTimeout",
    "ServiceError",
    "SessionNotFound",
    "StoreFull",
    "StoreUnavailable",
    "TooBig",
    "TooManyMaps",
    "TooManySessions",
    "UnsupportedMediaType",
    "ValidationFailed",
    "VersionConflict",
    "install",
    "located",
    "problem_body",
    "problem_response",
]

log = logging.getLogger("service.errors")

PROBLEM_JSON = "application/problem+json"
TYPE_PREFIX = "urn:traffic-map-planner:problem:"

Loc = Sequence[str | int]


class ServiceError(Exception):
    """An error with a stable ``code`` and HTTP ``status``; rendered as problem+json."""

    status = 500
    code = "InternalError"
    title = "Internal error"
    headers: dict[str, str] | None = None  # sent with the response (WWW-Authenticate, ...)

    def __init__(self, detail: str, *, errors: list[dict[str, Any]] | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.errors = errors


class SessionNotFound(ServiceError):
    status, code, title = 404, "SessionNotFound", "Session not found"


class MapNotFound(ServiceError):
    status, code, title = 404, "MapNotFound", "Map not found"


class MapInUse(ServiceError):
    status, code, title = 409, "MapInUse", "Map is used by sessions"


class MapNotShared(ServiceError):
    status, code, title = 409, "MapNotShared", "Map is another session's inline map"


class VersionConflict(ServiceError):
    status, code, title = 409, "VersionConflict", "Version conflict"


class TooBig(ServiceError):
    status, code, title = 413, "TooBig", "Request too big"


class RequestTimeout(ServiceError):
    status, code, title = 408, "RequestTimeout", "Request body timed out"


class TooManySessions(ServiceError):
    status, code, title = 429, "TooManySessions", "Too many sessions"


class TooManyMaps(ServiceError):
    status, code, title = 429, "TooManyMaps", "Too many maps"


class StoreUnavailable(ServiceError):
    status, code, title = 503, "StoreUnavailable", "Store unreachable"


class SessionBusy(ServiceError):
    """A session whose lock another change held past the wait (the store is reachable)."""

    status, code, title = 503, "SessionBusy", "Session busy"
    headers = {"Retry-After": "1"}


class StoreFull(ServiceError):
    """Redis refused a write at its ``maxmemory`` (noeviction): nothing was stored. Deletes
    and reads still work, so that clients can make room."""

    status, code, title = 507, "StoreFull", "Store full"


class _NoRoute(ServiceError):
    status, code, title = 404, "NotFound", "Not found"


class ValidationFailed(ServiceError):
    status, code, title = 422, "ValidationError", "Validation error"


class MessageInvalid(Exception):
    """A WebSocket message that failed validation (its locations start at the message)."""

    def __init__(self, cause: PydanticValidationError) -> None:
        super().__init__(str(cause))
        self.cause = cause


class UnsupportedMediaType(ServiceError):
    status, code, title = 415, "UnsupportedMediaType", "Unsupported media type"


# planner_core error class -> (HTTP status, title); the most specific class wins (MRO order).
_CORE: dict[type[core.PlannerError], tuple[int, str]] = {
    core.MapTooLargeError: (413, "Map too big"),
    core.InvalidMapError: (422, "Invalid map"),
    core.InvalidParameterError: (422, "Validation error"),
    core.StartOutsideMapError: (422, "Start outside the map"),
    core.GoalOutsideMapError: (422, "Goal outside the map"),
    core.OutOfBoundsError: (422, "Cell outside the map"),
    core.StartOccupiedError: (422, "Start occupied"),
    core.GoalOccupiedError: (422, "Goal occupied"),
    core.OccupiedError: (422, "Cell occupied"),
    core.NoPathError: (422, "No valid path"),
    core.StaleStateError: (410, "Stored session no longer accepted"),
    core.StateFormatError: (500, "Invalid stored state"),
    core.PlannerError: (422, "Planner error"),
}


_PART = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def _segments(field: str) -> list[str | int]:
    """planner_core's dotted field name as FastAPI's locations:
    ``"upsert[2].cells[0]"`` -> ``["upsert", 2, "cells", 0]``."""
    return [int(index) if index else name for name, index in _PART.findall(field)]


class PlannerInputError(ServiceError):
    """A planner_core error raised while handling the input found at ``loc``."""

    def __init__(self, exc: core.PlannerError, loc: Loc = ()) -> None:
        status, title = next(_CORE[k] for k in type(exc).__mro__ if k in _CORE)
        where = list(loc) + (_segments(exc.field) if exc.field else [])
        errs = (
            [{"loc": where, "msg": exc.message, "input": core.shown(exc.value)}] if where else None
        )
        super().__init__(exc.message, errors=errs)
        self.status, self.code, self.title = status, exc.code, title


@contextmanager
def located(*loc: str | int) -> Iterator[None]:
    """Report planner_core errors raised inside the block as errors of the input at ``loc``."""
    try:
        yield
    except core.PlannerError as exc:
        raise PlannerInputError(exc, loc) from exc


_HTTP_CODES = {
    400: ("BadRequest", "Bad request"),
    404: ("NotFound", "Not found"),
    405: ("MethodNotAllowed", "Method not allowed"),
    406: ("NotAcceptable", "Not acceptable"),
    413: ("TooBig", "Request too big"),
    415: ("UnsupportedMediaType", "Unsupported media type"),
}


def _problem(
    status: int, code: str, title: str, detail: str, errors: list[dict[str, Any]] | None = None
) -> dict[str, Any]:
    body: dict[str, Any] = {
        "type": TYPE_PREFIX + code,
        "title": title,
        "status": status,
        "detail": detail,
        "code": code,
    }
    if errors is not None:
        body["errors"] = errors
    return body


# The most problem items one answer lists (its detail still counts them all): a body of a
# million bad values made a reply of 300 MB, built on the event loop.
MAX_ITEMS = 20

# What pydantic puts in a location for the branch of a union it tried: a constrained or
# literal type, a plain one (``int | None``), a map's kind. Not fields a client sent.
_BRANCH = re.compile(r"(?:constrained-)?(?:int|str|float|bool)|[a-z-]+\[.*\]")
_TAG_ERRORS = frozenset({"union_tag_invalid", "union_tag_not_found"})


def json_excerpt(doc: str | bytes, pos: int) -> str:
    """What was sent around position ``pos`` of a document that is not JSON, as an item's
    ``input``: the 40 characters from 20 before it; bytes as text where they are UTF-8."""
    start = max(pos - 20, 0)
    part = doc[start : start + 40]
    if isinstance(part, bytes):
        with contextlib.suppress(UnicodeDecodeError):
            return core.shown(part.decode())
    return core.shown(part)


def not_json(exc: BaseException, doc: str | bytes) -> dict[str, Any]:
    """The problem item for a document json.loads refused with ``exc``: not UTF-8
    (UnicodeDecodeError), past its limits (a ValueError for an integer of more than 4300
    digits, RecursionError for nesting too deep), or no JSON at all (JSONDecodeError)."""
    item: dict[str, Any] = {"loc": [], "msg": str(exc), "type": "json_invalid"}
    if isinstance(exc, json.JSONDecodeError):
        item["msg"] = f"{json_reason(exc.msg)} at character {exc.pos}"
        item["input"] = json_excerpt(exc.doc, exc.pos)
    elif isinstance(exc, UnicodeDecodeError):
        item["input"] = json_excerpt(exc.object, exc.start)
    else:
        item["input"] = json_excerpt(doc, 0)
    return item


def json_reason(msg: str) -> str:
    """The json module's reason, ready for " at character N" (some end in "at")."""
    return msg.removesuffix(" at")


def _validation_errors(
    errors: Sequence[Any], *, tagged: bool = False, doc: object = None
) -> list[dict[str, Any]]:
    """Pydantic's errors as problem items: ``loc`` names fields only.

    ``tagged``: the errors of a WebSocket message, whose union puts the message's type
    first in every location. ``doc``: the body FastAPI could not parse, if any.
    """
    out = []
    for e in errors[:MAX_ITEMS]:
        loc = list(e.get("loc", ()))
        kind = str(e.get("type", "value_error"))
        ctx = e.get("ctx") or {}
        if tagged and kind not in _TAG_ERRORS:
            loc = loc[1:]
        loc = [p for p in loc if isinstance(p, int) or not (p in MAP_KINDS or _BRANCH.fullmatch(p))]
        item: dict[str, Any] = {"loc": loc, "msg": str(e.get("msg", "invalid")), "type": kind}
        if kind in _TAG_ERRORS and tagged:
            item["loc"] = ["type"]
            if "tag" in ctx:
                item["input"] = core.shown(ctx["tag"])
        elif kind == "json_invalid" and loc[:1] == ["body"]:
            # FastAPI's location is (body, character offset), its input an empty dict.
            item["loc"] = ["body"]
            item["msg"] = f"{item['msg']}: {json_reason(str(ctx.get('error', 'invalid JSON')))}"
            if len(loc) > 1:
                item["msg"] += f" at character {loc[1]}"
                if isinstance(doc, str | bytes):
                    item["input"] = json_excerpt(doc, int(loc[1]))
        elif "input" in e and kind != "missing":
            # A missing field's "input" is the object around it, not a value that was sent.
            item["input"] = core.shown(e["input"])
        out.append(item)
    return out


def problem_body(exc: BaseException) -> dict[str, Any]:
    """The problem+json body for any exception (unknown ones are 500s: bugs)."""
    if isinstance(exc, ServiceError):
        return _problem(exc.status, exc.code, exc.title, exc.detail, exc.errors)
    if isinstance(exc, core.PlannerError):
        return problem_body(PlannerInputError(exc))
    if isinstance(
        exc,
        RequestValidationError | WebSocketRequestValidationError | PydanticValidationError,
    ):
        found = exc.errors()
        errs = _validation_errors(found, doc=getattr(exc, "body", None))
        return _problem(
            422, "ValidationError", "Validation error", _summary(errs, len(found)), errs
        )
    if isinstance(exc, MessageInvalid):
        found = exc.cause.errors()
        errs = _validation_errors(found, tagged=True)
        return _problem(
            422, "ValidationError", "Validation error", _summary(errs, len(found)), errs
        )
    if isinstance(exc, StarletteHTTPException) and exc.status_code == 400:
        # FastAPI's "error parsing the body" (e.g. not UTF-8): invalid JSON, as json_invalid,
        # with the parser's reason (nested too deep, an integer of too many digits).
        why = f": {exc.__cause__}" if exc.__cause__ is not None else ""
        errs = [{"loc": ["body"], "msg": f"{exc.detail}{why}", "type": "json_invalid"}]
        return _problem(422, "ValidationError", "Validation error", _summary(errs), errs)
    if isinstance(exc, StarletteHTTPException):
        code, title = _HTTP_CODES.get(exc.status_code, (f"HTTP{exc.status_code}", "HTTP error"))
        return _problem(exc.status_code, code, title, str(exc.detail))
    return _problem(500, "InternalError", "Internal error", "unexpected error; this is a bug")


def _summary(errs: list[dict[str, Any]], total: int | None = None) -> str:
    """The first item as a sentence; ``total``: how many there were before the cap."""
    if not errs:
        return "invalid request"
    first = errs[0]
    where = ".".join(str(p) for p in first["loc"])
    got = f", got {first['input']}" if "input" in first else ""
    n = len(errs) if total is None else total
    more = f" (and {n - 1} more)" if n > 1 else ""
    return f"{where + ': ' if where else ''}{first['msg']}{got}{more}"


def problem_response(exc: BaseException, headers: dict[str, str] | None = None) -> JSONResponse:
    body = problem_body(exc)
    own = exc.headers if isinstance(exc, ServiceError | StarletteHTTPException) else None
    if own:
        headers = {**own, **(headers or {})}
    return JSONResponse(body, status_code=body["status"], media_type=PROBLEM_JSON, headers=headers)


_METHODS = ("DELETE", "GET", "HEAD", "OPTIONS", "PATCH", "POST", "PUT")


def _allowed(request: Request) -> str:
    """Every method some route serves at this path (starlette names only the first route's).

    Asked of the routes method by method: FastAPI wraps an included router in one route
    object, which answers for its routes' methods but does not list them.
    """
    return ", ".join(
        m
        for m in _METHODS
        if any(
            route.matches({**request.scope, "method": m})[0] == Match.FULL
            for route in request.app.routes
        )
    )


def _is_json(content_type: str) -> bool:
    main, _, sub = content_type.split(";", 1)[0].strip().lower().partition("/")
    return main == "application" and (sub == "json" or sub.endswith("+json"))


async def _handle(request: Request, exc: Exception) -> JSONResponse:
    if isinstance(exc, RequestValidationError):
        # FastAPI does not parse a body sent without a JSON Content-Type (curl -d sends a
        # form type), and the field errors it then reports would blame the body's content.
        sent = request.headers.get("content-type")
        if not _is_json(sent or "") and await request.body():
            exc = UnsupportedMediaType(
                f"send the body as Content-Type: application/json, got {core.shown(sent)}",
                errors=[{
                    "loc": ["header", "content-type"],
                    "msg": "expected application/json",
                    "input": core.shown(sent),
                }],
            )  # fmt: skip
    if type(exc) is StarletteHTTPException and exc.status_code == 400 and exc.__cause__:
        # FastAPI's "error parsing the body" (not UTF-8, nested too deep, an integer of too
        # many digits): quote what was sent, as for any other JSON error.
        item = not_json(exc.__cause__, await request.body())
        item["loc"], item["msg"] = ["body"], f"{exc.detail}: {item['msg']}"
        exc = ValidationFailed(_summary([item]), errors=[item])
    if isinstance(exc, VersionConflict) and exc.errors is None:
        sent = request.headers.get("if-match")
        exc.errors = [{"loc": ["header", "if-match"], "msg": exc.detail, "input": core.shown(sent)}]
    if type(exc) is StarletteHTTPException and exc.status_code == 404:
        # No route matched (an id holding "/", a trailing slash): name the path.
        path = core.shown(request.url.path)
        exc = _NoRoute(
            f"no resource at {path}",
            errors=[{"loc": ["path"], "msg": "no route matches", "input": path}],
        )
    if isinstance(exc, SessionNotFound | MapNotFound | MapInUse) and exc.errors is None:
        # Raised deep in a store, which does not know where the id came from: the path.
        name = "session_id" if isinstance(exc, SessionNotFound) else "map_id"
        if name in request.path_params:
            value = core.shown(request.path_params[name])
            exc.errors = [{"loc": ["path", name], "msg": exc.detail, "input": value}]
    method = request.scope.get("method", "WS")  # a WebSocket has none
    if isinstance(exc, StoreUnavailable | SessionBusy | StoreFull):  # expected: no traceback
        cause = exc.__cause__ or exc.__context__
        log.warning("%s on %s %s: %s%s", exc.code, method, request.url.path, exc.detail,
                    f" ({cause})" if cause is not None else "")  # fmt: skip
    elif problem_body(exc)["status"] >= 500:
        log.exception("unhandled error on %s %s", method, request.url.path, exc_info=exc)
    if isinstance(exc, StarletteHTTPException) and exc.status_code == 405:
        return problem_response(exc, headers={"Allow": _allowed(request)})
    return problem_response(exc)


def install(app: FastAPI) -> None:
    """Register every handler; FastAPI's default 422 body is replaced."""
    for cls in (
        ServiceError,
        core.PlannerError,
        RequestValidationError,
        StarletteHTTPException,
        PydanticValidationError,
        Exception,
    ):
        app.add_exception_handler(cls, _handle)
