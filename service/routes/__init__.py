"""One thin router per resource."""

from __future__ import annotations

from typing import Any

from ..schemas import Problem

__all__ = ["problems"]

_WHY = {
    404: "not found",
    409: "conflict (map in use, stale If-Match version)",
    413: "too big (body, map, iterations)",
    422: "invalid input (validation, map, start/goal, no path)",
    429: "a limit of the store reached",
    503: "store unreachable",
}


def problems(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI declarations of the problem+json error responses a route can give."""
    return {st: {"model": Problem, "description": _WHY.get(st, "error")} for st in statuses}
