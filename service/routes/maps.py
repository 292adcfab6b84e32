"""``/v1/maps``: upload a map once, reuse it for many sessions."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Response

from ..deps import PlannerDep, TenantDep
from ..schemas import MapIn, MapOut
from . import TENANT_PROBLEMS, problems

router = APIRouter(prefix="/v1/maps", tags=["maps"], responses=TENANT_PROBLEMS)


@router.post(
    "",
    status_code=201,
    operation_id="create_map",
    summary="Upload a map (rows, width/height/obstacles, OccupancyGrid or ROS map_server)",
    responses=problems(408, 413, 415, 422, 429, 507),
)
async def create_map(
    body: Annotated[MapIn, Body()], planner: PlannerDep, tenant: TenantDep
) -> MapOut:
    return await planner.create_map(tenant, body)


@router.get(
    "/{map_id}", operation_id="get_map", summary="A stored map", responses=problems(404, 422)
)
async def get_map(map_id: str, planner: PlannerDep, tenant: TenantDep) -> MapOut:
    return await planner.get_map(tenant, map_id)


@router.delete(
    "/{map_id}",
    status_code=204,
    operation_id="delete_map",
    summary="Delete a map; refused with 409 while sessions use it",
    responses=problems(404, 409, 422),
)
async def delete_map(map_id: str, planner: PlannerDep, tenant: TenantDep) -> Response:
    await planner.delete_map(tenant, map_id)
    return Response(status_code=204)
