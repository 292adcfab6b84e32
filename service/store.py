"""Where maps and sessions live between requests.

``SessionStore`` is the interface the routes rely on; ``MemoryStore`` keeps everything in
this process. A shared store (Redis) implements the same interface with the session state
held as ``Network.to_bytes()`` and events published on a channel, so that a WebSocket stream
on any replica sees the updates made through any other.

Invariants: a map is stored once and shared by the sessions that use it; every change to a
session goes through ``mutate``, which runs one change at a time per session, checks the
expected version, bumps ``version`` and publishes a ``SessionEvent``; CPU work runs in a
worker thread, never on the event loop.
"""

from __future__ import annotations

import abc
import asyncio
import contextlib
import secrets
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, TypeVar, cast

import anyio.to_thread

from .errors import (
    MapInUse,
    MapNotFound,
    SessionNotFound,
    TooManyMaps,
    TooManySessions,
    VersionConflict,
)

if TYPE_CHECKING:
    from planner_core.grid import GridMap
    from planner_core.network import Network

__all__ = [
    "MapRecord",
    "MemoryStore",
    "SessionEvent",
    "SessionState",
    "SessionStore",
    "open_store",
]

T = TypeVar("T")
EventKind = Literal["created", "obstacles", "goal", "step", "deleted", "expired"]


def new_id() -> str:
    # 128 random bits: ids are unguessable (uuid4 carries only 122).
    return secrets.token_hex(16)


@dataclass
class MapRecord:
    id: str
    tenant: str
    grid: GridMap
    created_at: float
    owner_session: str | None = None  # an inline map: freed with its session


@dataclass
class SessionState:
    """One vehicle on one map with one goal; ``network`` holds the evolving landscape."""

    id: str
    tenant: str
    map_id: str
    network: Network
    iterations_per_step: int | None  # None: converge before every move
    status: str = "waiting"
    converged: bool = False
    version: int = 1
    created_at: float = field(default_factory=time.time)
    touched_at: float = field(default_factory=time.time)


class Unchanged(Exception):  # noqa: N818 (a signal, not an error)
    """Raised by a change function that found nothing to change (a step of a vehicle that
    has arrived, or whose goal is unreachable, on a converged landscape): the store keeps
    the version, stores and publishes nothing, and ``mutate`` returns ``result``, built
    with the version the session keeps."""

    def __init__(self, result: object) -> None:
        super().__init__("unchanged")
        self.result = result


@dataclass(frozen=True)
class SessionEvent:
    session_id: str
    kind: EventKind
    version: int
    origin: str | None = None  # who made the change (a stream's id), to avoid echoes


class SessionStore(abc.ABC):
    """Maps by id, sessions by id, per-session serialised mutation and change events."""

    def __init__(self, *, max_sessions: int, max_maps: int, session_ttl_s: float) -> None:
        self.max_sessions = max_sessions
        self.max_maps = max_maps
        self.session_ttl_s = session_ttl_s

    @abc.abstractmethod
    async def ping(self) -> None:
        """Raise when the store cannot be reached."""

    @abc.abstractmethod
    async def close(self) -> None:
        """Release connections; sessions of a shared store survive."""

    # maps
    @abc.abstractmethod
    async def put_map(
        self, tenant: str, grid: GridMap, *, owner_session: str | None = None
    ) -> MapRecord: ...

    @abc.abstractmethod
    async def get_map(self, tenant: str, map_id: str) -> MapRecord: ...

    @abc.abstractmethod
    async def map_usage(self, tenant: str, map_id: str) -> int:
        """Number of sessions using the map."""

    @abc.abstractmethod
    async def delete_map(self, tenant: str, map_id: str) -> None:
        """Raise MapInUse while sessions use it."""

    # sessions
    @abc.abstractmethod
    async def add_session(self, state: SessionState) -> None:
        """Store a new session; raise TooManySessions at the limit."""

    @abc.abstractmethod
    async def mutate(
        self,
        tenant: str,
        session_id: str,
        fn: Callable[[SessionState], T],
        *,
        expected_version: int | None = None,
        event: EventKind | None = None,
        origin: str | None = None,
        offload: bool = True,
    ) -> T:
        """Run ``fn(state)`` alone on the session (in a worker thread unless ``offload`` is
        false). With ``event`` the change bumps ``version`` before ``fn`` runs and is
        published, unless ``fn`` raises :class:`Unchanged`; without, it is a read (a
        landscape may still converge further)."""

    @abc.abstractmethod
    async def delete_session(
        self, tenant: str, session_id: str, *, expected_version: int | None = None
    ) -> None: ...

    @abc.abstractmethod
    async def count_sessions(self) -> int: ...

    @abc.abstractmethod
    async def expire_idle(self, now: float | None = None) -> list[str]:
        """Free the sessions idle for longer than the TTL; returns the ids of those freed
        since the last call, by it or on the way (a read that found one expired)."""

    @abc.abstractmethod
    def subscribe(
        self, tenant: str, session_id: str, *, since: int = 0
    ) -> AsyncIterator[SessionEvent]:
        """Change events of one session until it is deleted or expires. A session already
        past version ``since`` (a change made before the subscription took hold) gives a
        ``step`` event with its version first."""


async def cancel_and_wait(task: asyncio.Task[Any]) -> None:
    """Cancel ``task`` and wait until it has ended, whatever it raised.

    Not ``task.cancel()`` and then ``await task`` under ``suppress(CancelledError)``: that
    also swallows a cancellation of the caller arriving meanwhile, and an audit found a
    stream ticker that went on stepping after its ``unsubscribe`` because of it.
    """
    # Cancelled again while it has not ended: a cancellation can be lost (redis-py's
    # asyncio client returns normally from a command cancelled while it opens a
    # connection, and a stream's watcher then polled on for as long as its session lived).
    while not task.done():
        task.cancel()
        await asyncio.wait([task], timeout=0.5)
    if not task.cancelled():
        task.exception()  # looked at: what it ended with is not the caller's to raise


async def _to_the_end(fn: Callable[[SessionState], T], state: SessionState) -> tuple[T, bool]:
    """``fn(state)`` in a worker thread, waited for even when the caller is cancelled.

    A thread cannot be stopped, and ``fn`` changes the state in place: a change made
    after the caller gave up must still be counted. (anyio's shield does not hold off
    ``Task.cancel``, which is how a stream stops its ticker.) Returns the result and
    whether a cancellation arrived meanwhile.
    """
    work = asyncio.ensure_future(anyio.to_thread.run_sync(fn, state))
    cancelled = False
    while not work.done():
        try:
            await asyncio.shield(work)
        except asyncio.CancelledError:
            cancelled = True
        except BaseException:
            break  # raised by fn: work.result() raises it again
    if cancelled and isinstance(work.exception(), Unchanged):
        raise asyncio.CancelledError  # nothing changed, so nothing to count: just stop
    return work.result(), cancelled


class MemoryStore(SessionStore):
    """Everything in this process; per-session ``asyncio.Lock``s serialise the changes."""

    def __init__(
        self,
        *,
        max_sessions: int,
        max_maps: int,
        session_ttl_s: float,
        max_session_cells: int | None = None,
    ) -> None:
        super().__init__(max_sessions=max_sessions, max_maps=max_maps, session_ttl_s=session_ttl_s)
        # The sessions' networks live in this process: bounded by their cells, since a
        # converged one holds ~37 bytes a cell (a 2000² session ~150 MB).
        self.max_session_cells = max_session_cells
        self._maps: dict[str, MapRecord] = {}
        self._sessions: dict[str, SessionState] = {}
        self._locks: dict[str, asyncio.Lock] = {}
        self._subs: dict[str, set[asyncio.Queue[SessionEvent | None]]] = {}
        # Freed by the TTL since expire_idle last said so: on a read, or to make room.
        self._expired: list[str] = []

    async def ping(self) -> None:
        return None

    async def close(self) -> None:
        self._subs.clear()

    # maps
    async def put_map(
        self, tenant: str, grid: GridMap, *, owner_session: str | None = None
    ) -> MapRecord:
        if owner_session is None and sum(m.owner_session is None for m in self._maps.values()) >= (
            self.max_maps
        ):
            raise TooManyMaps(f"the store holds its limit of {self.max_maps} maps")
        rec = MapRecord(new_id(), tenant, grid, time.time(), owner_session)
        self._maps[rec.id] = rec
        return rec

    async def get_map(self, tenant: str, map_id: str) -> MapRecord:
        rec = self._maps.get(map_id)
        if rec is None or rec.tenant != tenant:
            raise MapNotFound(f"map {map_id!r} does not exist")
        return rec

    async def map_usage(self, tenant: str, map_id: str) -> int:
        return sum(s.map_id == map_id and s.tenant == tenant for s in self._live())

    async def delete_map(self, tenant: str, map_id: str) -> None:
        rec = await self.get_map(tenant, map_id)
        users = await self.map_usage(tenant, map_id)
        owner_lives = rec.owner_session is not None and rec.owner_session in self._sessions
        if users or owner_lives:  # an inline map outlives no session (a failed create's)
            raise MapInUse(f"map {map_id!r} is used by {max(users, 1)} session(s)")
        del self._maps[map_id]

    # sessions
    def _live(self) -> list[SessionState]:
        return list(self._sessions.values())

    async def add_session(self, state: SessionState) -> None:
        self._drop_idle()
        if len(self._sessions) >= self.max_sessions:
            raise TooManySessions(f"the store holds its limit of {self.max_sessions} sessions")
        if self.max_session_cells is not None:
            held = sum(st.network.grid.n_cells for st in self._sessions.values())
            cells = state.network.grid.n_cells
            if held + cells > self.max_session_cells:
                raise TooManySessions(
                    f"the sessions hold {held} cells, and {cells} more would pass the limit "
                    f"of {self.max_session_cells} (PLANNER_MAX_SESSION_CELLS)"
                )
        await self.get_map(state.tenant, state.map_id)
        self._sessions[state.id] = state
        self._locks[state.id] = asyncio.Lock()
        self._publish(SessionEvent(state.id, "created", state.version))

    def _get(self, tenant: str, session_id: str) -> SessionState:
        state = self._sessions.get(session_id)
        if state is None or state.tenant != tenant:
            raise SessionNotFound(f"session {session_id!r} does not exist (or has expired)")
        if (
            time.time() - state.touched_at > self.session_ttl_s
            and not self._locks[session_id].locked()
        ):
            self._drop(session_id, "expired")
            raise SessionNotFound(f"session {session_id!r} has expired")
        return state

    async def mutate(
        self,
        tenant: str,
        session_id: str,
        fn: Callable[[SessionState], T],
        *,
        expected_version: int | None = None,
        event: EventKind | None = None,
        origin: str | None = None,
        offload: bool = True,
    ) -> T:
        self._get(tenant, session_id)
        async with self._locks[session_id]:
            state = self._get(tenant, session_id)
            if expected_version is not None and expected_version != state.version:
                raise VersionConflict(
                    f"session {session_id!r} is at version {state.version}, not {expected_version}"
                )
            before = state.version
            if event is not None:
                state.version += 1
            changed = True
            try:
                result, cancelled = await _to_the_end(fn, state) if offload else (fn(state), False)
            except Unchanged as nothing:
                state.version, changed = before, False
                result, cancelled = cast(T, nothing.result), False
            except BaseException:
                state.version = before
                raise
            finally:
                state.touched_at = time.time()
            if session_id not in self._sessions:  # expired while the worker ran
                raise SessionNotFound(f"session {session_id!r} has expired")
            if event is not None and changed:
                self._publish(SessionEvent(session_id, event, state.version, origin))
            if cancelled:
                raise asyncio.CancelledError  # the change is counted; the caller still stops
            return result

    async def delete_session(
        self, tenant: str, session_id: str, *, expected_version: int | None = None
    ) -> None:
        self._get(tenant, session_id)
        async with self._locks[session_id]:
            state = self._get(tenant, session_id)
            if expected_version is not None and expected_version != state.version:
                raise VersionConflict(
                    f"session {session_id!r} is at version {state.version}, not {expected_version}"
                )
            self._drop(session_id, "deleted")

    def _drop(self, session_id: str, kind: EventKind) -> None:
        state = self._sessions.pop(session_id, None)
        self._locks.pop(session_id, None)
        if state is None:
            return
        if kind == "expired":
            self._expired.append(session_id)
        owned = self._maps.get(state.map_id)
        if owned is not None and owned.owner_session == session_id:
            del self._maps[state.map_id]
        self._publish(SessionEvent(session_id, kind, state.version))
        for q in self._subs.pop(session_id, set()):
            _offer(q, None)

    async def count_sessions(self) -> int:
        return len(self._sessions)

    async def expire_idle(self, now: float | None = None) -> list[str]:
        self._drop_idle(now)
        freed, self._expired = self._expired, []
        return freed

    def _drop_idle(self, now: float | None = None) -> None:
        now = time.time() if now is None else now
        idle = [
            s.id
            for s in self._live()
            if now - s.touched_at > self.session_ttl_s and not self._locks[s.id].locked()
        ]
        for sid in idle:
            self._drop(sid, "expired")

    def _publish(self, event: SessionEvent) -> None:
        for q in self._subs.get(event.session_id, ()):
            _offer(q, event)

    async def subscribe(
        self, tenant: str, session_id: str, *, since: int = 0
    ) -> AsyncIterator[SessionEvent]:
        state = self._get(tenant, session_id)
        q: asyncio.Queue[SessionEvent | None] = asyncio.Queue(maxsize=256)
        self._subs.setdefault(session_id, set()).add(q)
        try:
            if since and state.version > since:
                yield SessionEvent(session_id, "step", state.version)
            while (event := await q.get()) is not None:
                yield event
        finally:
            subs = self._subs.get(session_id)
            if subs is not None:
                subs.discard(q)
                if not subs:
                    del self._subs[session_id]


def _offer(q: asyncio.Queue[SessionEvent | None], item: SessionEvent | None) -> None:
    """Enqueue without blocking; a slow subscriber loses its oldest events, not the last one."""
    while True:
        try:
            q.put_nowait(item)
            return
        except asyncio.QueueFull:
            with contextlib.suppress(asyncio.QueueEmpty):
                q.get_nowait()


def open_store(
    url: str,
    *,
    max_sessions: int,
    max_maps: int,
    session_ttl_s: float,
    max_session_cells: int | None = None,
    timeout_s: float = 5.0,
) -> SessionStore:
    """The store named by ``url`` (``memory://`` or ``redis://``). ``max_session_cells``
    bounds the memory store only: with Redis the networks live in Redis, between calls.
    ``timeout_s`` bounds each Redis call."""
    if url.startswith("memory://"):
        return MemoryStore(
            max_sessions=max_sessions,
            max_maps=max_maps,
            session_ttl_s=session_ttl_s,
            max_session_cells=max_session_cells,
        )
    if url.startswith(("redis://", "rediss://")):
        from .redis_store import RedisStore

        return RedisStore.from_url(
            url,
            max_sessions=max_sessions,
            max_maps=max_maps,
            session_ttl_s=session_ttl_s,
            timeout_s=timeout_s,
        )
    raise ValueError(f"unsupported store_url {url!r}")
