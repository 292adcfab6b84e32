"""Every dependency a route takes is ``async def``: none waits for a worker thread."""

from __future__ import annotations

import inspect
from collections.abc import Iterator

from fastapi.dependencies.models import Dependant
from fastapi.routing import APIRoute, APIWebSocketRoute

from service.routes import health, maps, sessions, stream


def _calls(d: Dependant) -> Iterator[object]:
    for sub in d.dependencies:
        if sub.call is not None:
            yield sub.call
        yield from _calls(sub)


def test_no_dependency_runs_in_the_thread_pool() -> None:
    routers = [m.router for m in (health, maps, sessions, stream)]  # as create_app includes
    routes = [r for rt in routers for r in rt.routes if isinstance(r, APIRoute | APIWebSocketRoute)]
    calls = {c for r in routes for c in _calls(r.dependant)}
    assert calls  # the walk found the dependencies
    sync = sorted(
        getattr(c, "__name__", repr(c)) for c in calls if not inspect.iscoroutinefunction(c)
    )
    assert sync == []
