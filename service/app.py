"""The app factory: ``create_app(settings)``."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
from collections.abc import AsyncIterator
from typing import Any
from urllib.parse import parse_qsl, urlencode, urlsplit

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from planner_core.warmup import warm_up

from . import __version__, errors
from .auth import DEFAULT_TENANT, Authenticator
from .errors import StoreUnavailable
from .metrics import Metrics
from .middleware import BodyLimit, RequestLog, RequestMetrics
from .routes import health, maps, sessions, stream
from .sessions import Planner
from .settings import Settings
from .store import cancel_and_wait, open_store

__all__ = ["create_app"]

log = logging.getLogger("service")

DESCRIPTION = """Neural-dynamics trajectory planning (Luo et al.) as a service.

A session is one vehicle on one map with one goal; the server keeps its network (activity
landscape, moving obstacles, position) between calls and evolves it. Positions are `[x, y]`
cells. Errors are `application/problem+json` with a stable `code`.

When the service has API keys (`PLANNER_API_KEYS`), every `/v1` call and the stream's
handshake send `Authorization: Bearer <key>`; a key sees only its tenant's maps and sessions
(others' are 404). Over a key's rate limit the answer is 429 `RateLimited` with
`Retry-After`. A request's `X-Request-ID` (or a generated one) is echoed and logged.
"""


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()
    metrics = Metrics()

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store = open_store(
            settings.store_url,
            max_sessions=settings.max_sessions,
            max_maps=settings.max_maps,
            session_ttl_s=settings.session_ttl_s,
            max_session_cells=settings.max_session_cells,
            timeout_s=settings.store_timeout_s,
        )
        log.info("store: %s", _shown_store(settings.store_url))
        auth = Authenticator.from_settings(settings, redis_client=getattr(store, "client", None))
        if auth.open:
            log.warning("no API keys configured: every caller is tenant %r", DEFAULT_TENANT)
        app.state.auth = auth
        planner = Planner(store, settings, metrics)
        app.state.planner = planner
        sweeper = asyncio.create_task(_sweep(planner, settings.sweep_interval_s))
        if settings.warm_up:
            # A daemon thread: shutting down never waits for a compile in progress.
            threading.Thread(target=_warm_up, name="planner-warm-up", daemon=True).start()
        try:
            yield
        finally:
            await cancel_and_wait(sweeper)
            await store.close()

    app = FastAPI(
        title="traffic-map-planner",
        version=__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
        # A path with a trailing slash is not found (a problem naming it), not a bare 307
        # to a Location built from the Host header.
        redirect_slashes=False,
    )
    errors.install(app)
    for module in (maps, sessions, stream, health):
        app.include_router(module.router)
    app.add_api_websocket_route("/{path:path}", stream.no_route)  # last: after every route
    app.add_middleware(
        BodyLimit, max_bytes=settings.max_body_bytes, timeout_s=settings.body_timeout_s
    )
    app.add_middleware(RequestMetrics, metrics=metrics)
    app.add_middleware(RequestLog)  # outermost: even a refused body is logged with its id

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = _problem_media_types(
                get_openapi(
                    title=app.title,
                    version=app.version,
                    description=app.description,
                    routes=app.routes,
                )
            )
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
    return app


def _shown_store(url: str) -> str:
    """The store URL for a log line: without its password (redis-py also takes one in
    the query, ``?password=``)."""
    original = parts = urlsplit(url)
    if parts.password is not None:
        host = parts.hostname or ""
        host = f"[{host}]" if ":" in host else host  # IPv6
        port = f":{parts.port}" if parts.port else ""
        parts = parts._replace(netloc=f"{parts.username or ''}:***@{host}{port}")
    query = parse_qsl(parts.query)
    if any(k.lower() == "password" for k, _ in query):
        masked = [(k, "***" if k.lower() == "password" else v) for k, v in query]
        parts = parts._replace(query=urlencode(masked, safe="*"))
    return url if parts == original else parts.geturl()


def _warm_up() -> None:
    """Compile the kernels (or load them from numba's cache) before a request needs them:
    without a cache each kind of plan would first wait 10-30 s for the compiler."""
    try:
        log.info("planner kernels ready in %.1f s", warm_up())
    except Exception:  # the kernels then compile on first use instead
        log.exception("warming up the planner's kernels failed")


async def _sweep(planner: Planner, interval: float) -> None:
    while True:
        await asyncio.sleep(interval)
        try:
            await planner.expire_idle()
        except StoreUnavailable as exc:  # expected while Redis is away: no traceback
            log.warning("expiring idle sessions failed: %s (%s)", exc.detail, exc.__cause__)
        except Exception:  # the sweeper must outlive a failing store call
            log.exception("expiring idle sessions failed")


def _problem_media_types(spec: dict[str, Any]) -> dict[str, Any]:
    """Error responses are served as application/problem+json: declare them so."""
    for item in spec.get("paths", {}).values():
        for op in item.values():
            for status, resp in op.get("responses", {}).items():
                content = resp.get("content", {})
                if status[0] in "45" and "application/json" in content:
                    content[errors.PROBLEM_JSON] = content.pop("application/json")
    schemas = spec.get("components", {}).get("schemas", {})
    for unused in ("HTTPValidationError", "ValidationError"):
        schemas.pop(unused, None)
    # The routes that can answer 401 take the API key as a bearer token; a service without
    # keys (PLANNER_API_KEYS unset) needs none, hence the empty alternative.
    spec.setdefault("components", {})["securitySchemes"] = {
        "apiKey": {"type": "http", "scheme": "bearer", "description": "when the service has keys"}
    }
    for item in spec.get("paths", {}).values():
        for op in item.values():
            if "401" in op.get("responses", {}):
                op["security"] = [{"apiKey": []}, {}]
    return spec
