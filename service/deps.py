"""Dependencies the routes take through ``Annotated[..., Depends()]`` aliases."""

from __future__ import annotations

import re
from typing import Annotated, cast

from fastapi import Depends, Header
from pydantic.json_schema import SkipJsonSchema
from starlette.requests import HTTPConnection

from planner_core.errors import shown

from .auth import DEFAULT_TENANT, require_tenant
from .errors import ValidationFailed
from .metrics import Metrics
from .sessions import Planner
from .settings import Settings
from .store import SessionStore

__all__ = [
    "DEFAULT_TENANT",
    "IfMatchDep",
    "MetricsDep",
    "PlannerDep",
    "SettingsDep",
    "StoreDep",
    "TenantDep",
    "get_planner",
    "get_tenant",
]

_VERSION = r'^\s*(?:\*|(?:W/)?(?:"(\d{1,18})"|(\d{1,18})))\s*$'  # a version, or * (any)
_ETAG = re.compile(_VERSION)


# async def, all of them: a sync dependency waits for a thread of the pool the heavy work uses.
def _planner(conn: HTTPConnection) -> Planner:
    return cast(Planner, conn.app.state.planner)


async def get_planner(conn: HTTPConnection) -> Planner:
    return _planner(conn)


async def get_store(conn: HTTPConnection) -> SessionStore:
    return _planner(conn).store


async def get_settings(conn: HTTPConnection) -> Settings:
    return _planner(conn).settings


async def get_metrics(conn: HTTPConnection) -> Metrics:
    return _planner(conn).metrics


# The caller's tenant from its API key (``default`` when no keys are configured); 401/429.
get_tenant = require_tenant


async def get_if_match(
    if_match: Annotated[
        str | SkipJsonSchema[None],  # a header is a string or absent, never null
        Header(
            description="the session version the change expects; 409 VersionConflict if stale",
            pattern=_VERSION,
            json_schema_extra={"pattern": _VERSION},  # dropped from the spec with the None
        ),
    ] = None,
) -> int | None:
    return parse_version(if_match)


def parse_version(value: str | None) -> int | None:
    if value is None or value.strip() == "*":
        return None
    m = _ETAG.match(value)
    if m is None:
        raise ValidationFailed(
            f"If-Match {value!r} is not a session version",
            errors=[
                {
                    "loc": ["header", "if-match"],
                    "msg": "expected a version number",
                    "input": shown(value),
                }
            ],
        )
    return int(m.group(1) or m.group(2))


PlannerDep = Annotated[Planner, Depends(get_planner)]
StoreDep = Annotated[SessionStore, Depends(get_store)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
MetricsDep = Annotated[Metrics, Depends(get_metrics)]
TenantDep = Annotated[str, Depends(require_tenant)]
IfMatchDep = Annotated[int | None, Depends(get_if_match)]
