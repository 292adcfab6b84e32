"""``WS /v1/sessions/{id}/stream``: the session's calls as messages, plus pushed state.

Protocol (each message a JSON object with a ``type``):
client ``obstacles`` | ``goal`` | ``step`` | ``path`` | ``state`` | ``subscribe`` |
``unsubscribe`` (bodies as the HTTP calls); server ``ack`` | ``command`` | ``path`` |
``state`` | ``error`` (the problem+json body, its ``type`` URI as ``problem_type``).
A bad message gets an ``error`` and the socket stays open;
``subscribe {"hz"}`` steps on the server's clock until the vehicle arrives.
Changes made elsewhere (HTTP, other streams) are pushed as ``state`` messages.
A reply echoes its message's ``id``; ``state`` messages name the session in ``session_id``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from typing import Any

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from pydantic import BaseModel, TypeAdapter, ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from planner_core.errors import shown

from .. import schemas as s
from ..deps import PlannerDep, TenantDep
from ..errors import (
    MessageInvalid,
    SessionNotFound,
    StoreUnavailable,
    TooBig,
    ValidationFailed,
    VersionConflict,
    not_json,
    problem_body,
)
from ..sessions import Planner, stream_origin
from ..store import cancel_and_wait

router = APIRouter(tags=["sessions"])
log = logging.getLogger("service")

_MESSAGE: TypeAdapter[Any] = TypeAdapter(s.ClientMessage)
CLOSE_GONE = 4404  # the session does not exist, was deleted or expired
CLOSE_RETRY = 1013  # "try again later": the store is unreachable
_TICK_REST_S = 0.1  # a ticker's rest after a slow step: longer than a lock waiter's poll


_ID: TypeAdapter[Any] = TypeAdapter(s.MessageId | s.MessageNumber)


def _echoable_id(obj: Any) -> Any:
    """The ``id`` of a message that failed validation, if that field itself is valid."""
    if not isinstance(obj, dict) or "id" not in obj:
        return None
    try:
        return _ID.validate_python(obj["id"], strict=True)
    except ValidationError:
        return None


class _Stream:
    """One connection: a reader, a watcher of the session's events, an optional ticker."""

    def __init__(self, ws: WebSocket, planner: Planner, tenant: str, session_id: str) -> None:
        self.ws, self.planner, self.tenant, self.sid = ws, planner, tenant, session_id
        self.origin = stream_origin()
        self.send_lock = asyncio.Lock()
        self.ticker: tuple[asyncio.Task[None], asyncio.Event] | None = None
        self.reader: asyncio.Task[None] | None = None
        self.closed = False

    async def send(self, kind: str, body: BaseModel | dict[str, Any], ref: Any = None) -> None:
        payload = body.model_dump(mode="json") if isinstance(body, BaseModel) else dict(body)
        msg = {"type": kind, **payload}
        if kind == "state":  # a reply's "id" is the message's, as in every reply
            msg["session_id"] = payload["id"]
        if ref is not None:
            msg["id"] = ref
        async with self.send_lock:
            if self.closed:
                return  # the reply of work that ended after the close: nobody to tell
            await self.ws.send_json(msg)

    async def close(self, exc: BaseException, code: int, ref: Any = None) -> None:
        """Say why, and close, once: the reader and the watcher can both find the session
        gone (the second error was sent on a closed socket and logged as a bug)."""
        if self.closed:
            return
        with contextlib.suppress(Exception):  # the client may be gone already
            await self.error(exc, ref)
            await self.ws.close(code)
        self.closed = True

    async def error(self, exc: BaseException, ref: Any = None) -> None:
        if isinstance(exc, SessionNotFound) and exc.errors is None:  # as HTTP names it
            sid = shown(self.sid)
            exc.errors = [{"loc": ["path", "session_id"], "msg": exc.detail, "input": sid}]
        body = problem_body(exc)
        body["problem_type"] = body.pop("type")  # "type" names the message kind here
        for item in body.get("errors") or ():
            if item["loc"][:1] == ["body"]:  # the message is the body: as its own checks say
                item["loc"] = item["loc"][1:]
        await self.send("error", body, ref)

    async def run(self) -> None:
        try:
            state = await self.planner.get_session(self.tenant, self.sid)
        except Exception as exc:  # gone, or the store is down: say so, then close
            await self.close(exc, CLOSE_GONE if isinstance(exc, SessionNotFound) else CLOSE_RETRY)
            return
        # From the version just read: a change made before the subscription takes hold
        # (on another replica, say) is then still pushed.
        events = self.planner.store.subscribe(self.tenant, self.sid, since=state.version)
        watcher = asyncio.create_task(self.watch(events, state.version))
        try:
            await self.send("state", state)  # the client may be gone already
            # A task of its own, which the watcher stops when the session is gone: else
            # the stream outlived its close while a step waited for the session's lock,
            # and the client waited 10 s for the connection to end (an audit).
            self.reader = asyncio.create_task(self.read())
            await asyncio.wait({self.reader})
            if not self.reader.cancelled():
                self.reader.result()
        finally:
            # The client is gone: nobody is left to tell, so stop them all at once.
            for task in (self.reader, watcher, self.ticker[0] if self.ticker else None):
                if task is not None:
                    await cancel_and_wait(task)

    async def read(self) -> None:
        limit = self.planner.settings.max_body_bytes
        while not self.closed:
            frame = await self.ws.receive()
            if frame["type"] == "websocket.disconnect":
                return
            text: str | None = frame.get("text")
            raw: str | bytes = (frame.get("bytes") or b"") if text is None else text
            # The limit is in bytes, as for a body; isascii() is O(1).
            size = len(text.encode()) if text is not None and not text.isascii() else len(raw)
            if size > limit:
                why = f"message of {size} bytes exceeds {limit}"
                item = {"loc": ["message"], "msg": why, "input": f"<{size} bytes>"}
                await self.error(TooBig(why, errors=[item]))
                continue
            try:
                # A binary frame is read as a body is, strictly: decoded with replacement,
                # two ids that differ in a bad byte were one obstacle.
                obj = json.loads(raw)
                msg = _MESSAGE.validate_python(obj)
            except ValidationError as exc:
                # The message is refused, but its id may still be good: echo it if it is.
                await self.error(MessageInvalid(exc), _echoable_id(obj))
                continue
            except (ValueError, RecursionError) as exc:  # see not_json
                item = {**not_json(exc, raw), "loc": ["message"]}
                await self.error(
                    ValidationFailed(f"message is not JSON: {item['msg']}", errors=[item])
                )
                continue
            try:
                await self.handle(msg)
            except SessionNotFound as exc:
                await self.close(exc, CLOSE_GONE, msg.id)
                return
            except WebSocketDisconnect:
                return
            except Exception as exc:  # every other error is reported; the socket stays open
                if isinstance(exc, VersionConflict) and exc.errors is None:
                    sent = getattr(msg, "version", None)
                    exc.errors = [{"loc": ["version"], "msg": exc.detail, "input": shown(sent)}]
                await self.error(exc, msg.id)

    async def handle(self, msg: Any) -> None:
        p, t, sid, ref = self.planner, self.tenant, self.sid, msg.id
        if isinstance(msg, s.WsObstacles):
            body = s.ObstacleUpdate(upsert=msg.upsert, remove=msg.remove, clear=msg.clear)
            out = await p.update_obstacles(t, sid, body, msg.version, self.origin)
            await self.send("ack", {"for": "obstacles", **out.model_dump(mode="json")}, ref)
        elif isinstance(msg, s.WsGoal):
            state = await p.set_goal(t, sid, s.GoalUpdate(goal=msg.goal), msg.version, self.origin)
            await self.send(
                "ack", {"for": "goal", "version": state.version, "goal": state.goal}, ref
            )
        elif isinstance(msg, s.WsStep):
            req = s.StepRequest(moves=msg.moves, iterations=msg.iterations)
            await self.send("command", await p.step(t, sid, req, msg.version, self.origin), ref)
        elif isinstance(msg, s.WsPath):
            await self.send("path", await p.path(t, sid), ref)
        elif isinstance(msg, s.WsState):
            await self.send("state", await p.get_session(t, sid), ref)
        elif isinstance(msg, s.WsSubscribe):
            hz = min(msg.hz, p.settings.max_stream_hz)
            await self.stop_ticker()
            stop = asyncio.Event()
            self.ticker = (asyncio.create_task(self.tick(hz, ref, stop)), stop)
            await self.send("ack", {"for": "subscribe", "hz": hz}, ref)
        elif isinstance(msg, s.WsUnsubscribe):
            await self.stop_ticker()
            await self.send("ack", {"for": "unsubscribe"}, ref)

    async def stop_ticker(self) -> None:
        """Stop the ticker once the step it may be in is done and its command sent.
        (Cancelled mid-step, it would change the session without telling the client.)"""
        if self.ticker is None:
            return
        task, stop = self.ticker
        self.ticker = None
        stop.set()
        await asyncio.wait([task])

    async def tick(self, hz: float, ref: Any, stop: asyncio.Event) -> None:
        period, t0, k = 1.0 / hz, time.monotonic(), 0
        while not stop.is_set():
            started = time.monotonic()
            try:
                out = await self.planner.step(
                    self.tenant, self.sid, s.StepRequest(), None, self.origin
                )
            except SessionNotFound:
                return  # the watcher reports it and closes
            except Exception as exc:
                await self.error(exc, ref)
                return
            await self.send("command", out, ref)
            if out.status == "arrived":
                if self.ticker is not None and self.ticker[1] is stop:
                    self.ticker = None
                return
            # A step that takes over half the period holds the session's lock most of the
            # time: rest, so that a change waiting for the lock (another replica polls for
            # it every 50 ms at most) gets a turn, and start the schedule again from here.
            k += 1
            now = time.monotonic()
            if now - started > period / 2:
                wait, t0, k = _TICK_REST_S, now + _TICK_REST_S, 0
            else:
                wait = max(0.0, t0 + k * period - now)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), wait)

    async def watch(self, events: Any, version: int) -> None:
        """Push the session's state after each change made elsewhere, until it is gone.
        ``version``: the one the client was last shown."""
        try:
            async for ev in events:
                if ev.origin == self.origin or ev.kind not in ("obstacles", "goal", "step"):
                    continue
                if ev.version <= version:
                    continue  # a push for a later event already showed it
                version = await self.push(ev.kind)
        except SessionNotFound:
            pass  # deleted before the subscription took hold: as after it, below
        except StoreUnavailable as exc:
            # The subscription itself failed: a stream that can no longer hear changes
            # says so and closes, so that the client reconnects, rather than go deaf.
            await self.close(exc, CLOSE_RETRY)
            return
        await self.close(
            SessionNotFound(f"session {self.sid!r} was deleted or expired"), CLOSE_GONE
        )
        if self.reader is not None:
            self.reader.cancel()  # its work can only find the session gone

    async def push(self, kind: str) -> int:
        """Send the session's state after a change and return its version; a store that is
        briefly away is waited for (the change must not go untold), a session that is gone
        is not (its events end with the deletion)."""
        pause = 0.1
        while True:
            try:
                state = await self.planner.get_session(self.tenant, self.sid)
            except SessionNotFound:
                return 0
            except StoreUnavailable:
                await asyncio.sleep(pause)
                pause = min(pause * 2, 2.0)
                continue
            await self.send("state", {"event": kind, **state.model_dump(mode="json")})
            return state.version


@router.websocket("/v1/sessions/{session_id}/stream")
async def stream(ws: WebSocket, session_id: str, planner: PlannerDep, tenant: TenantDep) -> None:
    await ws.accept()
    try:
        await _Stream(ws, planner, tenant, session_id).run()
    except WebSocketDisconnect:
        return
    except Exception:  # past the handshake no exception handler can answer: a bug, logged
        log.exception("stream of session %s failed", session_id)
        with contextlib.suppress(Exception):
            await ws.close(1011)


async def no_route(ws: WebSocket) -> None:
    """A handshake to any other path: the 404 problem HTTP gets there (Starlette's default
    is a bare 403 with no body)."""
    raise StarletteHTTPException(404)
