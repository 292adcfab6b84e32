"""Liveness, readiness and Prometheus metrics."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import PlainTextResponse

from ..deps import MetricsDep, StoreDep
from ..errors import StoreUnavailable
from ..schemas import Health
from . import problems

router = APIRouter(tags=["health"])


@router.get("/healthz", operation_id="healthz", summary="The process is alive")
async def healthz() -> Health:
    return Health(status="ok")


@router.get(
    "/readyz", operation_id="readyz", summary="The store is reachable", responses=problems(503)
)
async def readyz(store: StoreDep) -> Health:
    try:
        await store.ping()
    except Exception as exc:
        raise StoreUnavailable(f"store unreachable: {exc}") from exc
    return Health(status="ok")


@router.get(
    "/metrics",
    operation_id="metrics",
    summary="Prometheus metrics (text format 0.0.4)",
    response_class=PlainTextResponse,
    responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}}}},
)
async def metrics(metrics: MetricsDep, store: StoreDep) -> PlainTextResponse:
    try:
        sessions = await store.count_sessions()
    except StoreUnavailable:
        sessions = -1  # an outage is what the store's error counters are scraped for
    text = metrics.render(sessions=sessions)
    own = getattr(store, "metrics", None)  # RedisStore: latency and errors per operation
    if own is not None:
        text += own.render()
    return PlainTextResponse(text, media_type="text/plain; version=0.0.4")
