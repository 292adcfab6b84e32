"""``/v1/sessions``: one vehicle on one map with one goal, evolved between calls."""

from __future__ import annotations

from collections.abc import AsyncIterator
from typing import Annotated, Literal

import anyio.to_thread
from fastapi import APIRouter, Query, Response
from fastapi.responses import StreamingResponse

from ..deps import IfMatchDep, PlannerDep, TenantDep
from ..render import activity_json_chunk, heatmap_png, json_rows_per_chunk, npy_bytes
from ..schemas import (
    Activity,
    GoalUpdate,
    ObstacleUpdate,
    ObstacleUpdateOut,
    PathOut,
    SessionCreate,
    SessionOut,
    StepOut,
    StepRequest,
)
from ..sessions import ActivitySnapshot
from . import TENANT_PROBLEMS, problems, versioned

router = APIRouter(prefix="/v1/sessions", tags=["sessions"], responses=TENANT_PROBLEMS)


def _etag(response: Response, version: int) -> None:
    response.headers["ETag"] = f'"{version}"'


@router.post(
    "",
    status_code=201,
    operation_id="create_session",
    summary="Start a session: a map (inline or map_id), start, goal and model parameters",
    responses={**versioned(201), **problems(404, 408, 409, 413, 415, 422, 429, 507)},
)
async def create_session(
    body: SessionCreate, planner: PlannerDep, tenant: TenantDep, response: Response
) -> SessionOut:
    out = await planner.create_session(tenant, body)
    _etag(response, out.version)
    return out


@router.get(
    "/{session_id}",
    operation_id="get_session",
    summary="The session's state",
    responses={**versioned(), **problems(404, 410, 422)},
)
async def get_session(
    session_id: str, planner: PlannerDep, tenant: TenantDep, response: Response
) -> SessionOut:
    out = await planner.get_session(tenant, session_id)
    _etag(response, out.version)
    return out


@router.delete(
    "/{session_id}",
    status_code=204,
    operation_id="delete_session",
    summary="End a session and free its state",
    responses=problems(404, 409, 422),
)
async def delete_session(
    session_id: str, planner: PlannerDep, tenant: TenantDep, if_match: IfMatchDep
) -> Response:
    await planner.delete_session(tenant, session_id, if_match)
    return Response(status_code=204)


@router.post(
    "/{session_id}/obstacles",
    operation_id="update_obstacles",
    summary="Upsert / remove moving obstacles (static map cells are untouched)",
    responses={**versioned(), **problems(404, 408, 409, 410, 413, 415, 422, 507)},
)
async def update_obstacles(
    session_id: str,
    body: ObstacleUpdate,
    planner: PlannerDep,
    tenant: TenantDep,
    if_match: IfMatchDep,
    response: Response,
) -> ObstacleUpdateOut:
    out = await planner.update_obstacles(tenant, session_id, body, if_match)
    _etag(response, out.version)
    return out


@router.put(
    "/{session_id}/goal",
    operation_id="set_goal",
    summary="Move the goal (a moving target)",
    responses={**versioned(), **problems(404, 408, 409, 410, 413, 415, 422, 507)},
)
async def set_goal(
    session_id: str,
    body: GoalUpdate,
    planner: PlannerDep,
    tenant: TenantDep,
    if_match: IfMatchDep,
    response: Response,
) -> SessionOut:
    out = await planner.set_goal(tenant, session_id, body, if_match)
    _etag(response, out.version)
    return out


@router.post(
    "/{session_id}/step",
    operation_id="step_session",
    summary="Evolve the landscape and move the vehicle to its next command location(s)",
    responses={**versioned(), **problems(404, 408, 409, 410, 413, 415, 422, 507)},
)
async def step_session(
    session_id: str,
    planner: PlannerDep,
    tenant: TenantDep,
    if_match: IfMatchDep,
    response: Response,
    body: StepRequest | None = None,
) -> StepOut:
    out = await planner.step(tenant, session_id, body or StepRequest(), if_match)
    _etag(response, out.version)
    return out


@router.get(
    "/{session_id}/path",
    operation_id="get_path",
    summary="The whole path to the goal on the converged landscape; the vehicle is not moved",
    responses=problems(404, 410, 422),
)
async def get_path(session_id: str, planner: PlannerDep, tenant: TenantDep) -> PathOut:
    return await planner.path(tenant, session_id)


@router.get(
    "/{session_id}/activity",
    operation_id="get_activity",
    summary="The activity landscape: JSON (log units), .npy or a PNG heat map",
    response_model=Activity,
    responses={
        200: {
            "content": {
                "application/x-npy": {"schema": {"type": "string", "format": "binary"}},
                "image/png": {"schema": {"type": "string", "format": "binary"}},
            }
        },
        **problems(404, 410, 422),
    },
)
async def get_activity(
    session_id: str,
    planner: PlannerDep,
    tenant: TenantDep,
    format: Annotated[Literal["json", "npy", "png"], Query()] = "json",
) -> Response:
    snap = await planner.activity(tenant, session_id)
    if format == "json":
        # Streamed in ~1 MB pieces (chunked, no Content-Length): a 2000² landscape is ~50 MB
        # of JSON, and joining it into one body under the GIL was the likely cause of other
        # requests waiting 0.2-0.6 s.
        return StreamingResponse(_json_pieces(snap), media_type=_MEDIA[format])
    # Encoding a big landscape takes up to seconds: in a worker thread, off the event loop.
    body = await anyio.to_thread.run_sync(_encode, snap, format)
    return Response(body, media_type=_MEDIA[format])


async def _json_pieces(snap: ActivitySnapshot) -> AsyncIterator[bytes]:
    h, w = snap.log_activity.shape
    step = json_rows_per_chunk(w)
    for y in range(0, h, step):
        yield await anyio.to_thread.run_sync(
            activity_json_chunk, snap.log_activity, snap.iteration, y, min(h, y + step)
        )


_MEDIA = {"json": "application/json", "npy": "application/x-npy", "png": "image/png"}


def _encode(snap: ActivitySnapshot, format: str) -> bytes:
    if format == "npy":
        return npy_bytes(snap.log_activity)
    return heatmap_png(
        snap.log_activity,
        blocked=snap.blocked,
        dynamic=snap.dynamic,
        virtual=snap.virtual,
        position=snap.position,
        goal=snap.goal,
    )
