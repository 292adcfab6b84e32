"""One thin router per resource."""

from __future__ import annotations

from typing import Any

from ..schemas import Problem

__all__ = ["TENANT_PROBLEMS", "problems", "versioned"]

_WHY = {
    401: "missing or invalid API key (Unauthorized), when the service has keys",
    404: "not found",
    408: "the body stopped arriving for PLANNER_BODY_TIMEOUT_S (RequestTimeout)",
    409: "conflict (map in use, stale If-Match version)",
    410: "the stored session's parameters are no longer accepted by this version "
    "(StaleState): start a new session",
    413: "too big (body, map, iterations)",
    415: "a body not sent as application/json (UnsupportedMediaType)",
    422: "invalid input (validation, map, start/goal, no path)",
    429: "the key's rate limit (RateLimited, with Retry-After) or a limit of the store reached",
    503: "store unreachable (StoreUnavailable), or the session held by other changes for "
    "longer than the wait (SessionBusy, with Retry-After)",
    507: "the Redis store is at its maxmemory (StoreFull): nothing was stored; reads and "
    "deletes still work",
}
_HEADERS = {
    401: {"WWW-Authenticate": {"description": "Bearer", "schema": {"type": "string"}}},
    429: {
        "Retry-After": {
            "description": "seconds until the key may call again (RateLimited only)",
            "schema": {"type": "integer", "minimum": 1},
        }
    },
    503: {
        "Retry-After": {
            "description": "seconds to wait before trying again (SessionBusy only)",
            "schema": {"type": "integer", "minimum": 1},
        }
    },
}


def problems(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI declarations of the problem+json error responses a route can give."""
    out: dict[int | str, dict[str, Any]] = {}
    for st in statuses:
        out[st] = {"model": Problem, "description": _WHY.get(st, "error")}
        if st in _HEADERS:
            out[st]["headers"] = _HEADERS[st]
    return out


def versioned(status: int = 200) -> dict[int | str, dict[str, Any]]:
    """OpenAPI declaration of a success response that carries the session's version."""
    etag = {
        "description": 'the session\'s version, quoted ("7"): send it back as If-Match',
        "schema": {"type": "string"},
    }
    return {status: {"headers": {"ETag": etag}}}


# What every tenant-scoped route can answer: the key, its rate limit, the shared store.
TENANT_PROBLEMS = problems(401, 429, 503)
