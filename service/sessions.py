"""Session operations: input models in, response models out, state kept in the store.

Every change runs inside ``SessionStore.mutate`` (serialised per session, in a worker
thread); the network is evolved in place, never rebuilt on an update.
"""

from __future__ import annotations

import base64
import binascii
import dataclasses
import math
import time
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import anyio.to_thread
import numpy as np
import numpy.typing as npt

from planner_core.errors import (
    GoalOutsideMapError,
    InvalidMapError,
    MapTooLargeError,
    NoPathError,
    PlannerError,
    shown,
)
from planner_core.grid import GridMap
from planner_core.network import Network
from planner_core.params import Params

from . import logs
from . import schemas as s
from .errors import (
    MapNotFound,
    MapNotShared,
    PlannerInputError,
    TooBig,
    TooManySessions,
    ValidationFailed,
    located,
)
from .metrics import Metrics
from .settings import Settings
from .store import MapRecord, SessionState, SessionStore, Unchanged, new_id

__all__ = ["ActivitySnapshot", "Planner", "build_grid"]

Cellt = tuple[int, int]

# Every planner parameter's name: an error naming one is located under body.params.
_PARAM_FIELDS = frozenset(f.name for f in dataclasses.fields(Params))


def _item(loc: Sequence[str | int], msg: str, value: object) -> dict[str, Any]:
    """One entry of a problem's ``errors``: the field, why, and the value sent."""
    return {"loc": list(loc), "msg": msg, "input": shown(value)}


def _cell(c: Sequence[int]) -> Cellt:
    return (int(c[0]), int(c[1]))


def _live_obstacles(net: Network, now: float) -> int:
    """Moving obstacles alive at ``now``: expired ones count no more, although only the next
    step or path removes them (a TTL below the clock's resolution has expired at once)."""
    return sum(o.expires_at is None or o.expires_at > now for o in net.obstacles.values())


def _position(net: Network) -> Cellt:
    pos = net.position
    assert pos is not None  # sessions always have a vehicle
    return _cell(pos)


def _origin(o: Sequence[float] | None) -> tuple[float, float, float] | None:
    if o is None:
        return None
    return (float(o[0]), float(o[1]), float(o[2]) if len(o) > 2 else 0.0)


# Where each kind of map body states its size: a map over the cell limit is reported there
# (planner_core names its count of cells, "cells", which is no field of these bodies).
_SIZE_FIELD = {
    s.RowsMap: "rows",
    s.CellsMap: "width",
    s.OccupancyGridMap: "info",
    s.RosMap: "image_data",
}


def build_grid(m: s.MapIn, *, max_cells: int) -> GridMap:
    """The GridMap described by ``m``; planner_core validates the content."""
    try:
        return _build_grid(m, max_cells=max_cells)
    except MapTooLargeError as exc:
        if exc.field != "cells":
            raise
        field = _SIZE_FIELD[type(m)]  # quoted as sent there; the message has the count
        raise MapTooLargeError(exc.message, field=field, value=getattr(m, field)) from exc


def _build_grid(m: s.MapIn, *, max_cells: int) -> GridMap:
    kw: dict[str, Any] = {"max_cells": max_cells}
    if m.resolution is not None:
        kw["resolution"] = m.resolution
    if (origin := _origin(m.origin)) is not None:
        kw["origin"] = origin
    if isinstance(m, s.RowsMap):
        return GridMap.from_rows(m.rows, **kw)
    if isinstance(m, s.CellsMap):
        return GridMap.from_cells(m.width, m.height, [_cell(c) for c in m.obstacles], **kw)
    if isinstance(m, s.OccupancyGridMap):
        return GridMap.from_occupancy_grid(
            {"info": m.info, "data": m.data},
            unknown_blocked=m.unknown_blocked,
            occupied_threshold=m.occupied_threshold,
            **kw,
        )
    try:
        image = base64.b64decode(m.image_data, validate=True)
    except (binascii.Error, ValueError) as exc:
        raise InvalidMapError(
            "image_data is not valid base64", field="image_data", value=m.image_data
        ) from exc
    meta = m.model_dump(exclude={"image_data", "unknown_blocked", "resolution", "origin"})
    try:
        return GridMap.from_ros(meta, image, unknown_blocked=m.unknown_blocked, **kw)
    except InvalidMapError as exc:
        if exc.field != "image":
            raise
        # The library names the image file; the client sent it as image_data.
        raise type(exc)(exc.message, field="image_data", value=exc.value) from exc


def _pose(grid: GridMap, cell: Cellt) -> s.Pose | None:
    if grid.resolution is None:
        return None
    x, y = grid.cell_to_world(cell)
    return s.Pose(x=x, y=y)


def _finite_or_none(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def _map_out(rec: MapRecord, users: int) -> s.MapOut:
    g = rec.grid
    return s.MapOut(
        id=rec.id,
        width=g.width,
        height=g.height,
        resolution=g.resolution,
        origin=[float(v) for v in g.origin],
        n_cells=g.n_cells,
        blocked_cells=int(g.blocked.sum()),
        digest=g.digest,
        sessions=users,
    )


@dataclass(frozen=True)
class ActivitySnapshot:
    """A copy of the landscape and what the heat map draws on it."""

    log_activity: npt.NDArray[np.float64]
    blocked: npt.NDArray[np.bool_]
    dynamic: npt.NDArray[np.bool_]
    virtual: npt.NDArray[np.bool_]
    position: Cellt
    goal: Cellt
    iteration: int


class Planner:
    """The service's operations on maps and sessions (one instance per app)."""

    def __init__(self, store: SessionStore, settings: Settings, metrics: Metrics) -> None:
        self.store = store
        self.settings = settings
        self.metrics = metrics

    # --- maps -----------------------------------------------------------------------------

    async def create_map(self, tenant: str, body: s.MapIn) -> s.MapOut:
        grid = await self._grid(body, loc=("body",))
        rec = await self.store.put_map(tenant, grid)
        return _map_out(rec, 0)

    async def get_map(self, tenant: str, map_id: str) -> s.MapOut:
        rec = await self.store.get_map(tenant, map_id)
        return _map_out(rec, await self.store.map_usage(tenant, map_id))

    async def delete_map(self, tenant: str, map_id: str) -> None:
        await self.store.delete_map(tenant, map_id)

    async def _grid(self, body: s.MapIn, *, loc: tuple[str, ...]) -> GridMap:
        def build() -> GridMap:
            with located(*loc):
                return build_grid(body, max_cells=self.settings.max_cells)

        return await anyio.to_thread.run_sync(build)

    # --- sessions -------------------------------------------------------------------------

    def _out(self, st: SessionState) -> s.SessionOut:
        net = st.network
        now = time.time()
        g = net.grid
        params: dict[str, Any] = {
            **net.params.to_dict(),
            "iterations_per_step": "converge"
            if st.iterations_per_step is None
            else st.iterations_per_step,
        }
        pos, goal = _position(net), _cell(net.goal)
        return s.SessionOut(
            id=st.id,
            position=list(pos),
            goal=list(goal),
            status=st.status,  # type: ignore[arg-type]
            iteration=int(net.iteration),
            version=st.version,
            converged=bool(net.converged),
            obstacles=_live_obstacles(net, now),
            params=s.ParamsOut.model_validate(params),
            map=s.MapRef(id=st.map_id, width=g.width, height=g.height),
            pose=_pose(g, pos),
            goal_pose=_pose(g, goal),
            expires_at=st.touched_at + self.store.session_ttl_s,
        )

    async def create_session(self, tenant: str, body: s.SessionCreate) -> s.SessionOut:
        with located("body", "params"):
            params = Params.from_dict(body.params.core_dict())
        ips = body.params.iterations_per_step
        cap = self.settings.max_iterations_per_request
        if ips != "converge" and int(ips) > cap:
            # Every step would then be refused (413): refuse the session instead.
            msg = f"iterations_per_step={ips} exceeds the limit of {cap} iterations per request"
            where = _item(("body", "params", "iterations_per_step"), msg, ips)
            raise ValidationFailed(msg, errors=[where])
        if await self.store.count_sessions() >= self.store.max_sessions:
            await self.expire_idle()  # counted, as the sweeper's are
        if await self.store.count_sessions() >= self.store.max_sessions:
            limit = self.store.max_sessions
            raise TooManySessions(f"the store holds its limit of {limit} sessions")
        sid = new_id()
        logs.bind(session_id=sid)  # the access line of POST /v1/sessions names it
        if body.map_id is not None:
            try:
                rec: MapRecord | None = await self.store.get_map(tenant, body.map_id)
            except MapNotFound as exc:
                where = _item(("body", "map_id"), exc.detail, body.map_id)
                raise MapNotFound(exc.detail, errors=[where]) from None
            assert rec is not None
            if rec.owner_session is not None:
                # An inline map lives and expires with its own session: a second session
                # on it would lose its map when the first ends.
                msg = (
                    f"map {body.map_id!r} is the inline map of session {rec.owner_session!r}; "
                    "upload it with POST /v1/maps to share it between sessions"
                )
                raise MapNotShared(msg, errors=[_item(("body", "map_id"), msg, body.map_id)])
            grid = rec.grid
        else:
            assert body.map is not None
            rec, grid = None, await self._grid(body.map, loc=("body", "map"))
        start, goal = _cell(body.start), _cell(body.goal)

        def build() -> Network:
            try:
                return Network(grid, goal, start, params, now=time.time())
            except PlannerError as exc:
                # A metre margin meets the map's resolution only here: still a parameter.
                loc = ("body", "params") if exc.field in _PARAM_FIELDS else ("body",)
                raise PlannerInputError(exc, loc) from exc

        net = await anyio.to_thread.run_sync(build)
        if rec is None:
            rec = await self.store.put_map(tenant, grid, owner_session=sid)
        state = SessionState(
            id=sid,
            tenant=tenant,
            map_id=rec.id,
            network=net,
            iterations_per_step=None if ips == "converge" else int(ips),
            status="arrived" if start == goal else "waiting",
        )
        try:
            await self.store.add_session(state)
        except BaseException:
            if rec.owner_session == sid:
                await self.store.delete_map(tenant, rec.id)
            raise
        self.metrics.session_created()
        return self._out(state)

    async def get_session(self, tenant: str, sid: str) -> s.SessionOut:
        return await self.store.mutate(tenant, sid, self._out, offload=False)

    async def delete_session(self, tenant: str, sid: str, if_match: int | None) -> None:
        await self.store.delete_session(tenant, sid, expected_version=if_match)

    async def update_obstacles(
        self,
        tenant: str,
        sid: str,
        body: s.ObstacleUpdate,
        if_match: int | None = None,
        origin: str | None = None,
    ) -> s.ObstacleUpdateOut:
        def apply(st: SessionState) -> s.ObstacleUpdateOut:
            net, now = st.network, time.time()
            net.expire(now=now)
            upsert = [(ob.id, [_cell(c) for c in ob.cells], ob.ttl_s) for ob in body.upsert]
            with located("body"):  # all of it or nothing: a bad update changes nothing
                net.update_obstacles(
                    upsert, body.remove, clear=body.clear, now=now,
                    max_cells=self.settings.max_obstacle_cells,
                )  # fmt: skip
            return s.ObstacleUpdateOut(version=st.version, obstacles=_live_obstacles(net, now))

        return await self.store.mutate(
            tenant, sid, apply, expected_version=if_match, event="obstacles", origin=origin
        )

    async def set_goal(
        self,
        tenant: str,
        sid: str,
        body: s.GoalUpdate,
        if_match: int | None = None,
        origin: str | None = None,
    ) -> s.SessionOut:
        def apply(st: SessionState) -> s.SessionOut:
            with located("body"):
                cell = _cell(body.goal)
                if not st.network.grid.in_bounds(cell):
                    g = st.network.grid
                    raise GoalOutsideMapError(
                        f"goal {cell} is outside the {g.width}x{g.height} map",
                        field="goal",
                        value=list(cell),
                    )
                st.network.set_goal(cell)
            st.status = "arrived" if _position(st.network) == cell else "waiting"
            return self._out(st)

        return await self.store.mutate(
            tenant, sid, apply, expected_version=if_match, event="goal", origin=origin
        )

    def _converge(self, net: Network, deadline: float, iterations_left: int) -> tuple[int, bool]:
        budget = deadline - time.monotonic()
        if budget <= 0 or iterations_left <= 0:
            return 0, bool(net.converged)
        r = net.converge(
            max_iterations=min(net.params.max_iterations, iterations_left), time_budget=budget
        )
        self.metrics.convergence(float(r.seconds), int(r.iterations))
        return int(r.iterations), bool(r.converged)

    async def step(
        self,
        tenant: str,
        sid: str,
        body: s.StepRequest,
        if_match: int | None = None,
        origin: str | None = None,
    ) -> s.StepOut:
        cap = self.settings.max_iterations_per_request
        if body.moves > self.settings.max_moves_per_request:
            msg = (
                f"moves={body.moves} exceeds the limit of "
                f"{self.settings.max_moves_per_request} per request"
            )
            raise TooBig(msg, errors=[_item(("body", "moves"), msg, body.moves)])
        if body.iterations is not None and body.iterations * body.moves > cap:
            msg = f"moves x iterations exceeds the limit of {cap} iterations per request"
            raise TooBig(msg, errors=[_item(("body", "iterations"), msg, body.iterations)])

        # The budget runs from the request's arrival: waiting for the session's lock, or a
        # store's retry after losing it, spends it too.
        deadline = time.monotonic() + self.settings.request_time_budget_s

        def apply(st: SessionState) -> s.StepOut:
            net = st.network
            found = (st.status, int(net.iteration), _position(net), tuple(net.obstacles))
            iters = body.iterations if body.iterations is not None else st.iterations_per_step
            if iters is not None and iters * body.moves > cap:
                msg = (
                    f"moves x iterations_per_step ({iters}) exceeds the limit of {cap} per request"
                )
                raise TooBig(msg, errors=[_item(("body", "moves"), msg, body.moves)])
            left, converged, commands = cap, True, []
            status, position = st.status, _position(net)
            for _ in range(body.moves):
                now = time.time()
                if iters is None:
                    net.expire(now=now)
                    ran, converged = self._converge(net, deadline, left)
                    left -= ran
                    if not converged:  # converge mode moves only on a stationary landscape
                        status = "waiting" if status != "arrived" else status
                        break
                    results = net.advance(1, 0, now=now)
                else:
                    before = net.iteration
                    budget = max(0.0, deadline - time.monotonic())
                    results = net.advance(1, iters, now=now, time_budget=budget)
                    self.metrics.iterations(int(net.iteration) - int(before))
                    converged = bool(net.converged)
                for r in results:
                    commands.append(list(_cell(r.command)))
                    status, position = str(r.status), _cell(r.position)
                # Network.advance stops there too: more moves would answer the same cell.
                if status in ("arrived", "unreachable") or time.monotonic() >= deadline:
                    break
            left_as = (status, int(net.iteration), position, tuple(net.obstacles))
            # Arrived, or unreachable on a converged landscape, with nothing expired: the
            # step found nothing to do. It is no change, and takes no version (a ticker
            # would otherwise move the ETag on ten times a second, for nothing).
            unchanged = status in ("arrived", "unreachable") and left_as == found
            st.status = status
            if not commands:
                commands.append(list(position))
            out = s.StepOut(
                command=commands[0],
                position=list(position),
                status=status,  # type: ignore[arg-type]
                iteration=int(net.iteration),
                version=st.version - 1 if unchanged else st.version,
                converged=converged,
                commands=commands if body.moves > 1 else None,
                pose=_pose(net.grid, position),
            )
            if unchanged:
                raise Unchanged(out)
            return out

        return await self.store.mutate(
            tenant, sid, apply, expected_version=if_match, event="step", origin=origin
        )

    async def path(self, tenant: str, sid: str) -> s.PathOut:
        deadline = time.monotonic() + self.settings.request_time_budget_s  # as in step()

        def run(st: SessionState) -> s.PathOut | NoPathError:
            net = st.network
            now = time.time()  # one reading: plan_path would otherwise expire at another
            net.expire(now=now)
            ran, _ = self._converge(net, deadline, self.settings.max_iterations_per_request)
            p = net.plan_path(time_budget=max(0.0, deadline - time.monotonic()), now=now)
            converged = bool(net.converged)
            if str(p.status) == "unreachable":
                # Returned, not raised: a store drops what a call that raises did, and the
                # landscape converged on the way is the session's to keep.
                return NoPathError(
                    p.reason or f"goal {tuple(net.goal)} cannot be reached from {net.position}",
                    field="goal",
                    value=list(net.goal),
                )
            return s.PathOut(
                status=str(p.status),  # type: ignore[arg-type]
                path=[list(_cell(c)) for c in p.path],
                length=float(p.length),
                length_m=_finite_or_none(p.length_m),
                turns=int(p.turns),
                min_clearance=_finite_or_none(p.min_clearance),
                mean_clearance=_finite_or_none(p.mean_clearance),
                iterations=ran + int(p.iterations),
                converged=converged,
                reason=p.reason,
            )

        out = await self.store.mutate(tenant, sid, run)
        if isinstance(out, NoPathError):
            raise out
        return out

    async def activity(self, tenant: str, sid: str) -> ActivitySnapshot:
        def run(st: SessionState) -> ActivitySnapshot:
            net = st.network
            net.expire(now=time.time())  # as path() does: no expired car in the picture
            blocked = np.asarray(net.grid.blocked, dtype=bool)
            return ActivitySnapshot(
                log_activity=np.array(net.activity(), dtype=np.float64),
                blocked=blocked.copy(),
                dynamic=np.asarray(net.blocked_now(), dtype=bool) & ~blocked,
                virtual=np.array(net.virtual(), dtype=bool),
                position=_position(net),
                goal=_cell(net.goal),
                iteration=int(net.iteration),
            )

        return await self.store.mutate(tenant, sid, run)

    async def expire_idle(self) -> int:
        n = len(await self.store.expire_idle())
        if n:
            self.metrics.sessions_expired(n)
        return n


def stream_origin() -> str:
    return "ws-" + uuid.uuid4().hex[:12]
