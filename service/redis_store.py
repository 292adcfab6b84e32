"""``RedisStore``: the ``SessionStore`` shared by replicas through one Redis.

Keys (all under ``prefix``, default ``planner:``)::

    map:{tenant}:{id}      hash  grid (TMPG bytes), digest, created_at, owner ("" or session id)
    maps                   set   keys of the shared (not inline) maps, for the map limit
    mapusers:{tenant}:{id} set   ids of the sessions on a map (pruned on reads and creates)
    sess:{id}              hash  tenant, map_id, owned, rec (TMPS bytes), version, touched_at
    sessions               zset  session id -> touched_at (limit, idle sweep)
    lock:{id}              str   the mutation lock: a random token, PX expiry, renewed while held
    ev:{id}                pub/sub channel of the session's events (JSON)

Invariants: a map is stored once, sessions reference it by id; an inline map (and its
mapusers set) lives and expires with its session. Every change runs under the session lock
*and* commits with a version compare-and-set in one Lua script, so a holder whose lock
expired can never overwrite a newer version (it retries); a crashed holder's lock expires
within ``lock_ttl_s``. Idle TTL is Redis key expiry, refreshed on every access. Redis errors
surface as ``StoreUnavailableError`` (503 ``StoreUnavailable``) within the socket timeouts.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import re
import secrets
import struct
import threading
import time
import zlib
from collections import OrderedDict
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any, TypeVar, cast

import anyio.to_thread
import numpy as np
import redis.asyncio as aioredis
from redis.asyncio.retry import Retry
from redis.backoff import NoBackoff
from redis.exceptions import ConnectionError as RedisConnectionError
from redis.exceptions import OutOfMemoryError as RedisOutOfMemoryError
from redis.exceptions import TimeoutError as RedisTimeoutError

from planner_core.errors import StateFormatError
from planner_core.grid import GridMap
from planner_core.network import Network

from .errors import (
    MapInUse,
    MapNotFound,
    SessionBusy,
    SessionNotFound,
    StoreFull,
    StoreUnavailable,
    TooManyMaps,
    TooManySessions,
    VersionConflict,
)
from .store import (
    EventKind,
    MapRecord,
    SessionEvent,
    SessionState,
    SessionStore,
    Unchanged,
    cancel_and_wait,
)

__all__ = [
    "RedisStore",
    "StoreMetrics",
    "StoreUnavailableError",
    "decode_grid",
    "decode_session",
    "encode_grid",
    "encode_session",
]

log = logging.getLogger("service.redis_store")

T = TypeVar("T")

_UNAVAILABLE = (RedisConnectionError, RedisTimeoutError, OSError, asyncio.TimeoutError)
_TIMEOUTS = (RedisTimeoutError, TimeoutError)  # a command that may have been sent


class StoreUnavailableError(StoreUnavailable):
    """Redis could not be reached (or answered too late); rendered as 503 StoreUnavailable."""


_REDO = -4  # a commit refused for a lost lock: nothing stored, do the change again
# How long a lock request or release that timed out is followed up (_release_when_back),
# and for how many locks at most: past either, a lock expires on its own (lock_ttl_s).
_SWEEP_FOR_S = 60.0
_MAX_SWEPT = 1000


def new_token() -> str:
    """128 random bits, hex."""
    return secrets.token_hex(16)


# ------------------------------------------------------------------------------ formats

_GRID_MAGIC, _SESSION_MAGIC, _FORMAT = b"TMPG", b"TMPS", 1


def _framed(magic: bytes, head: dict[str, Any], body: bytes) -> bytes:
    h = json.dumps(head, separators=(",", ":")).encode()
    return magic + struct.pack("<HI", _FORMAT, len(h)) + h + body


def _unframed(magic: bytes, data: bytes, what: str) -> tuple[dict[str, Any], bytes]:
    if bytes(data[:4]) != magic or len(data) < 10:
        raise StateFormatError(f"not a stored {what} (bad magic)", field=what, value=None)
    version, n = struct.unpack("<HI", bytes(data[4:10]))
    if version != _FORMAT:
        raise StateFormatError(
            f"stored {what} format version {version} is not supported",
            field="version",
            value=version,
        )
    try:
        head = json.loads(bytes(data[10 : 10 + n]))
    except ValueError as exc:
        raise StateFormatError(f"corrupt stored {what}: {exc}", field=what, value=None) from None
    if not isinstance(head, dict):
        raise StateFormatError(f"corrupt stored {what} header", field=what, value=None)
    return head, bytes(data[10 + n :])


def encode_grid(grid: GridMap) -> bytes:
    """``TMPG`` v1: JSON (shape, resolution, origin, digest) + zlib of the packed blocked bits."""
    head = {
        "width": grid.width,
        "height": grid.height,
        "resolution": grid.resolution,
        "origin": list(grid.origin),
        "digest": grid.digest,
    }
    return _framed(
        _GRID_MAGIC, head, zlib.compress(np.packbits(grid.blocked, axis=None).tobytes(), 1)
    )


def decode_grid(data: bytes) -> GridMap:
    """Inverse of :func:`encode_grid`; the digest is checked."""
    head, body = _unframed(_GRID_MAGIC, data, "map")
    try:
        h, w = int(head["height"]), int(head["width"])
        bits = np.unpackbits(np.frombuffer(zlib.decompress(body), np.uint8), count=h * w)
        grid = GridMap.from_array(
            bits.astype(bool).reshape(h, w),
            resolution=head["resolution"],
            origin=cast(tuple[float, float, float], tuple(head["origin"])),
            max_cells=max(1, h * w),
        )
    except (KeyError, TypeError, ValueError, zlib.error) as exc:
        raise StateFormatError(f"corrupt stored map: {exc!r}", field="map", value=None) from None
    if grid.digest != head["digest"]:
        raise StateFormatError("stored map fails its digest", field="map", value=grid.digest)
    return grid


def encode_session(state: SessionState) -> bytes:
    """``TMPS`` v1: the session's fixed fields as JSON + ``Network.to_bytes(include_map=False)``.

    ``version`` and ``touched_at`` are stored beside it (the store compares-and-sets them).
    """
    head = {
        "id": state.id,
        "tenant": state.tenant,
        "map_id": state.map_id,
        "iterations_per_step": state.iterations_per_step,
        "status": state.status,
        "converged": bool(state.converged),
        "created_at": state.created_at,
    }
    return _framed(_SESSION_MAGIC, head, state.network.to_bytes(include_map=False))


def decode_session(data: bytes, grid: GridMap, *, version: int, touched_at: float) -> SessionState:
    """Inverse of :func:`encode_session`, on the session's map."""
    head, body = _unframed(_SESSION_MAGIC, data, "session")
    net = Network.from_bytes(body, grid)
    try:
        ips = head["iterations_per_step"]
        return SessionState(
            id=str(head["id"]),
            tenant=str(head["tenant"]),
            map_id=str(head["map_id"]),
            network=net,
            iterations_per_step=None if ips is None else int(ips),
            status=str(head["status"]),
            converged=bool(head["converged"]),
            version=version,
            created_at=float(head["created_at"]),
            touched_at=touched_at,
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise StateFormatError(
            f"corrupt stored session: {exc!r}", field="session", value=None
        ) from None


# ------------------------------------------------------------------------------ metrics

_BUCKETS = (0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5)


class StoreMetrics:
    """Latency and errors of the store's Redis calls, per operation (Prometheus text)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._hist: dict[str, list[int]] = {}
        self._sum: dict[str, float] = {}
        self._errors: dict[tuple[str, str], int] = {}

    def observe(self, op: str, seconds: float, error: str | None = None) -> None:
        with self._lock:
            counts = self._hist.setdefault(op, [0] * (len(_BUCKETS) + 1))
            counts[next((i for i, b in enumerate(_BUCKETS) if seconds <= b), len(_BUCKETS))] += 1
            self._sum[op] = self._sum.get(op, 0.0) + seconds
            if error is not None:
                self._errors[(op, error)] = self._errors.get((op, error), 0) + 1

    def errors(self) -> int:
        with self._lock:
            return sum(self._errors.values())

    def render(self) -> str:
        with self._lock:
            lines = [
                "# HELP planner_store_seconds Latency of session-store (Redis) operations.",
                "# TYPE planner_store_seconds histogram",
            ]
            for op, counts in sorted(self._hist.items()):
                acc = 0
                for bound, n in zip((*_BUCKETS, float("inf")), counts, strict=True):
                    acc += n
                    le = "+Inf" if bound == float("inf") else repr(bound)
                    lines.append(f'planner_store_seconds_bucket{{op="{op}",le="{le}"}} {acc}')
                lines.append(f'planner_store_seconds_sum{{op="{op}"}} {self._sum[op]!r}')
                lines.append(f'planner_store_seconds_count{{op="{op}"}} {acc}')
            lines += [
                "# HELP planner_store_errors_total Failed session-store operations by kind.",
                "# TYPE planner_store_errors_total counter",
            ]
            for (op, kind), n in sorted(self._errors.items()):
                lines.append(f'planner_store_errors_total{{op="{op}",error="{kind}"}} {n}')
        return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------ Lua

# KEYS: map, maps set; ARGV: max_maps (0: inline map, no limit), ttl_ms (inline), fields...
_PUT_MAP = """
if tonumber(ARGV[1]) > 0 then
  if redis.call('SCARD', KEYS[2]) >= tonumber(ARGV[1]) then return -1 end
  redis.call('SADD', KEYS[2], KEYS[1])
end
redis.call('HSET', KEYS[1], unpack(ARGV, 3))
if tonumber(ARGV[1]) == 0 then redis.call('PEXPIRE', KEYS[1], ARGV[2]) end
return 1
"""

# KEYS: map, mapusers; ARGV: prefix, delete ("1") or count ("0")
# -> live users; -1 missing; -2 an inline map whose session lives
_MAP_USERS = """
if redis.call('EXISTS', KEYS[1]) == 0 then return -1 end
local owner = redis.call('HGET', KEYS[1], 'owner')
if owner and owner ~= '' and redis.call('EXISTS', ARGV[1] .. 'sess:' .. owner) == 1 then
  return -2
end
local n = 0
for _, sid in ipairs(redis.call('SMEMBERS', KEYS[2])) do
  if redis.call('EXISTS', ARGV[1] .. 'sess:' .. sid) == 1 then n = n + 1
  else redis.call('SREM', KEYS[2], sid) end
end
if ARGV[2] == '1' and n == 0 then
  redis.call('DEL', KEYS[1], KEYS[2])
  redis.call('SREM', ARGV[1] .. 'maps', KEYS[1])
end
return n
"""

# KEYS: sess, sessions, map, mapusers
# ARGV: max_sessions, live cutoff, ttl_ms, sid, touched_at, owned, channel, event, prefix,
# fields...
_ADD_SESSION = """
if redis.call('EXISTS', KEYS[3]) == 0 then return -2 end
if redis.call('ZCOUNT', KEYS[2], '(' .. ARGV[2], '+inf') >= tonumber(ARGV[1]) then return -1 end
if redis.call('EXISTS', KEYS[1]) == 1 then return -3 end
redis.call('HSET', KEYS[1], 'touched_at', ARGV[5], unpack(ARGV, 10))
redis.call('PEXPIRE', KEYS[1], ARGV[3])
redis.call('ZADD', KEYS[2], ARGV[5], ARGV[4])
-- An expired session's id stays in the set (its hash, which named the map, is gone):
-- each new session drops up to 8 such ids, so the set stays near its live count.
for _, other in ipairs(redis.call('SRANDMEMBER', KEYS[4], 8)) do
  if redis.call('EXISTS', ARGV[9] .. 'sess:' .. other) == 0 then
    redis.call('SREM', KEYS[4], other)
  end
end
redis.call('SADD', KEYS[4], ARGV[4])
if ARGV[6] == '1' then
  redis.call('PEXPIRE', KEYS[3], ARGV[3])
  redis.call('PEXPIRE', KEYS[4], ARGV[3])
end
redis.call('PUBLISH', ARGV[7], ARGV[8])
return 1
"""

# A script flagged allow-oom runs while Redis is at maxmemory (noeviction). Loading a
# session (which rewrites its touch time), taking and dropping its lock, and deleting it
# are flagged, so that reads and deletes still work when the store is full: clients can
# make room. Everything that grows the store is refused there (StoreFull). Script flags
# need Redis 7.0.

# KEYS: sess, sessions; ARGV: tenant, ttl_ms, touched_at, sid, prefix -> the hash, or nil
_LOAD = """#!lua flags=allow-oom
local f = redis.call('HMGET', KEYS[1], 'tenant', 'map_id', 'owned')
if not f[1] or f[1] ~= ARGV[1] then return false end
redis.call('HSET', KEYS[1], 'touched_at', ARGV[3])
redis.call('PEXPIRE', KEYS[1], ARGV[2])
redis.call('ZADD', KEYS[2], ARGV[3], ARGV[4])
if f[3] == '1' then
  redis.call('PEXPIRE', ARGV[5] .. 'map:' .. f[1] .. ':' .. f[2], ARGV[2])
  redis.call('PEXPIRE', ARGV[5] .. 'mapusers:' .. f[1] .. ':' .. f[2], ARGV[2])
end
return redis.call('HGETALL', KEYS[1])
"""

# KEYS: sess, sessions, map, lock; ARGV: expected version, new version, ttl_ms, touched_at,
# sid, channel, event ("" none), owned, commit token, lock token ("" a read: no lock),
# fields... -> 1 done, 0 version moved on, -1 gone, -4 lock lost. The commit token makes the
# commit idempotent: one sent again because its reply was lost finds its own write and
# answers 1, not 0 (which would apply the change twice). The lock token fences it: once
# its holder has released the lock, a commit Redis runs late is refused.
_COMMIT = """
local v = redis.call('HGET', KEYS[1], 'version')
if not v then return -1 end
if v ~= ARGV[1] then
  if v == ARGV[2] and redis.call('HGET', KEYS[1], 'commit') == ARGV[9] then return 1 end
  return 0
end
if ARGV[10] ~= '' and redis.call('GET', KEYS[4]) ~= ARGV[10] then return -4 end
redis.call('HSET', KEYS[1], 'version', ARGV[2], 'touched_at', ARGV[4], 'commit', ARGV[9],
           unpack(ARGV, 11))
redis.call('PEXPIRE', KEYS[1], ARGV[3])
redis.call('ZADD', KEYS[2], ARGV[4], ARGV[5])
if ARGV[8] == '1' then redis.call('PEXPIRE', KEYS[3], ARGV[3]) end
if ARGV[7] ~= '' then redis.call('PUBLISH', ARGV[6], ARGV[7]) end
return 1
"""

# KEYS: sess, sessions, lock; ARGV: sid, expected version ("" any), prefix, channel, kind,
# idle cutoff ("" none: delete) -> 1 dropped, 0 kept (busy / not idle), -1 gone, -2 conflict
_DROP = """#!lua flags=allow-oom
if ARGV[6] ~= '' and redis.call('EXISTS', KEYS[3]) == 1 then return 0 end
local f = redis.call('HMGET', KEYS[1], 'tenant', 'map_id', 'owned', 'version', 'touched_at')
if not f[1] then
  if redis.call('ZREM', KEYS[2], ARGV[1]) == 1 and ARGV[6] ~= '' then
    redis.call('PUBLISH', ARGV[4], '{"kind":"' .. ARGV[5] .. '","version":0}')
    return 1
  end
  return -1
end
if ARGV[6] ~= '' and tonumber(f[5]) > tonumber(ARGV[6]) then
  redis.call('ZADD', KEYS[2], f[5], ARGV[1])
  return 0
end
if ARGV[2] ~= '' and f[4] ~= ARGV[2] then return -2 end
redis.call('DEL', KEYS[1])
redis.call('ZREM', KEYS[2], ARGV[1])
local mk = ARGV[3] .. 'map:' .. f[1] .. ':' .. f[2]
redis.call('SREM', ARGV[3] .. 'mapusers:' .. f[1] .. ':' .. f[2], ARGV[1])
if f[3] == '1' then redis.call('DEL', mk, ARGV[3] .. 'mapusers:' .. f[1] .. ':' .. f[2]) end
redis.call('PUBLISH', ARGV[4], '{"kind":"' .. ARGV[5] .. '","version":' .. f[4] .. '}')
return 1
"""

# KEYS: lock; ARGV: token, ttl_ms -> OK, or nil when another holds it
_LOCK = """#!lua flags=allow-oom
return redis.call('SET', KEYS[1], ARGV[1], 'NX', 'PX', ARGV[2])
"""

_RENEW = """
if redis.call('GET', KEYS[1]) == ARGV[1] then return redis.call('PEXPIRE', KEYS[1], ARGV[2]) end
return 0
"""

_RELEASE = """
if redis.call('GET', KEYS[1]) == ARGV[1] then return redis.call('DEL', KEYS[1]) end
return 0
"""


# ------------------------------------------------------------------------------ the store


class RedisStore(SessionStore):
    """Maps and sessions in Redis; a per-session lock with expiry plus a version CAS."""

    def __init__(
        self,
        client: aioredis.Redis,
        *,
        max_sessions: int,
        max_maps: int,
        session_ttl_s: float,
        prefix: str = "planner:",
        lock_ttl_s: float = 5.0,
        lock_wait_s: float = 30.0,
        poll_s: float = 2.0,
        grid_cache: int = 64,
        metrics: StoreMetrics | None = None,
    ) -> None:
        super().__init__(max_sessions=max_sessions, max_maps=max_maps, session_ttl_s=session_ttl_s)
        self.client = client
        self.prefix = prefix
        self.lock_ttl_s = lock_ttl_s
        self.lock_wait_s = lock_wait_s
        self.poll_s = poll_s
        self.metrics = metrics or StoreMetrics()
        self._grids: OrderedDict[tuple[str, str], GridMap] = OrderedDict()
        self._grid_cache = grid_cache
        self._version_ok = False
        self._hub = _Hub(self)
        # (lock key, token) -> [give up at, answers so far]; see _release_when_back
        self._unsure: dict[tuple[str, str], list[float]] = {}
        self._sweeper: asyncio.Task[None] | None = None
        self._scripts = {
            name: client.register_script(src)
            for name, src in (
                ("put_map", _PUT_MAP),
                ("map_users", _MAP_USERS),
                ("add", _ADD_SESSION),
                ("load", _LOAD),
                ("commit", _COMMIT),
                ("drop", _DROP),
                ("lock", _LOCK),
                ("renew", _RENEW),
                ("release", _RELEASE),
            )
        }

    @classmethod
    def from_url(
        cls,
        url: str,
        *,
        max_sessions: int,
        max_maps: int,
        session_ttl_s: float,
        timeout_s: float = 5.0,
        **kw: Any,
    ) -> RedisStore:
        """A store on ``redis://host:port/db``; every call is bounded by ``timeout_s``."""
        client = aioredis.Redis.from_url(
            url,
            socket_timeout=timeout_s,
            socket_connect_timeout=timeout_s,
            # One retry on a dropped connection (a pooled one a Redis restart closed), none
            # on a timeout: the command may have run by then, and a counter or a create
            # must not run twice. (A commit may: its token makes it idempotent.)
            retry=Retry(NoBackoff(), 1, supported_errors=(RedisConnectionError,)),
            health_check_interval=0,
        )
        return cls(
            client, max_sessions=max_sessions, max_maps=max_maps, session_ttl_s=session_ttl_s, **kw
        )

    # -- plumbing -------------------------------------------------------------------------

    def _k(self, *parts: str) -> str:
        return self.prefix + ":".join(parts)

    @property
    def _ttl_ms(self) -> int:
        return max(1, int(self.session_ttl_s * 1000))

    async def _call(self, op: str, aw: Awaitable[T]) -> T:
        t0 = time.perf_counter()
        try:
            result = await aw
        except _UNAVAILABLE as exc:
            self.metrics.observe(op, time.perf_counter() - t0, type(exc).__name__)
            # The driver's message names the Redis host and port: logged, not sent.
            raise StoreUnavailableError(f"session store unreachable ({op})") from exc
        except RedisOutOfMemoryError as exc:
            # noeviction at maxmemory: the script stopped at its first write, so nothing
            # was stored.
            self.metrics.observe(op, time.perf_counter() - t0, type(exc).__name__)
            raise StoreFull(
                f"the session store is full ({op}): delete sessions or maps, or give "
                "Redis more memory (maxmemory)"
            ) from exc
        except Exception as exc:
            self.metrics.observe(op, time.perf_counter() - t0, type(exc).__name__)
            raise
        self.metrics.observe(op, time.perf_counter() - t0)
        return result

    async def _script(self, name: str, keys: list[str], args: list[Any]) -> Any:
        if not self._version_ok:  # once: an older Redis cannot run the flagged scripts
            await self._check_version()
        return await self._call(name, self._scripts[name](keys=keys, args=args))

    async def _check_version(self) -> None:
        info = await self._call("ping", self.client.info("server"))
        found = str(info.get("redis_version", ""))
        major = re.match(r"\d+", found)
        # A version that does not read as one (a fork's) is given the benefit of the doubt.
        if major is not None and int(major.group()) < 7:
            raise StoreUnavailableError(f"Redis {found} is too old: 7.0 or newer is needed")
        self._version_ok = True

    async def ping(self) -> None:
        """Reachable, and new enough for the scripts' flags (Redis 7.0): checked once."""
        if self._version_ok:
            await self._call("ping", self.client.ping())
        else:
            await self._check_version()

    async def close(self) -> None:
        if self._sweeper is not None:
            await cancel_and_wait(self._sweeper)
        await self._hub.close()
        with contextlib.suppress(Exception):
            await self.client.aclose()

    # -- maps -----------------------------------------------------------------------------

    def _cache_grid(self, tenant: str, map_id: str, grid: GridMap) -> None:
        self._grids[(tenant, map_id)] = grid
        self._grids.move_to_end((tenant, map_id))
        while len(self._grids) > self._grid_cache:
            self._grids.popitem(last=False)

    async def _grid(self, tenant: str, map_id: str) -> GridMap:
        grid = self._grids.get((tenant, map_id))
        if grid is not None:
            self._grids.move_to_end((tenant, map_id))
            return grid
        key = self._k("map", tenant, map_id)
        data = cast(bytes | None, await self._call("get_map", self.client.hget(key, "grid")))
        if data is None:
            raise MapNotFound(f"map {map_id!r} does not exist")
        grid = await anyio.to_thread.run_sync(decode_grid, data)
        self._cache_grid(tenant, map_id, grid)
        return grid

    async def put_map(
        self, tenant: str, grid: GridMap, *, owner_session: str | None = None
    ) -> MapRecord:
        rec = MapRecord(new_token(), tenant, grid, time.time(), owner_session)
        blob = await anyio.to_thread.run_sync(encode_grid, grid)
        ok = await self._script(
            "put_map",
            [self._k("map", tenant, rec.id), self._k("maps")],
            [
                0 if owner_session else self.max_maps,
                self._ttl_ms,
                "grid", blob,
                "digest", grid.digest,
                "created_at", repr(rec.created_at),
                "owner", owner_session or "",
            ],
        )  # fmt: skip
        if ok == -1:
            raise TooManyMaps(f"the store holds its limit of {self.max_maps} maps")
        self._cache_grid(tenant, rec.id, grid)
        return rec

    async def get_map(self, tenant: str, map_id: str) -> MapRecord:
        key = self._k("map", tenant, map_id)
        created, owner = cast(
            list[bytes | None],
            await self._call("get_map", self.client.hmget(key, ["created_at", "owner"])),
        )
        if created is None:
            self._grids.pop((tenant, map_id), None)
            raise MapNotFound(f"map {map_id!r} does not exist")
        grid = await self._grid(tenant, map_id)
        return MapRecord(map_id, tenant, grid, float(created), (owner or b"").decode() or None)

    async def map_usage(self, tenant: str, map_id: str) -> int:
        n = int(await self._map_users(tenant, map_id, delete=False))
        return 1 if n == -2 else max(n, 0)

    async def _map_users(self, tenant: str, map_id: str, *, delete: bool) -> int:
        keys = [self._k("map", tenant, map_id), self._k("mapusers", tenant, map_id)]
        return int(await self._script("map_users", keys, [self.prefix, "1" if delete else "0"]))

    async def delete_map(self, tenant: str, map_id: str) -> None:
        """Raise MapInUse while sessions use it (an inline map: while its session lives)."""
        n = await self._map_users(tenant, map_id, delete=True)
        if n == -1:
            raise MapNotFound(f"map {map_id!r} does not exist")
        if n:
            raise MapInUse(f"map {map_id!r} is used by {max(n, 1)} session(s)")
        self._grids.pop((tenant, map_id), None)

    # -- sessions -------------------------------------------------------------------------

    def _event(self, kind: EventKind, version: int, origin: str | None) -> str:
        return json.dumps({"kind": kind, "version": version, "origin": origin})

    async def add_session(self, state: SessionState) -> None:
        grid = await self._grid(state.tenant, state.map_id)
        if grid.digest != state.network.grid.digest:
            raise MapNotFound(f"map {state.map_id!r} is not the session's map")
        owned = await self._call(
            "get_map", self.client.hget(self._k("map", state.tenant, state.map_id), "owner")
        )
        blob = await anyio.to_thread.run_sync(encode_session, state)
        now = time.time()
        state.touched_at = now
        r = await self._script(
            "add",
            [
                self._k("sess", state.id),
                self._k("sessions"),
                self._k("map", state.tenant, state.map_id),
                self._k("mapusers", state.tenant, state.map_id),
            ],
            [
                self.max_sessions, repr(now - self.session_ttl_s), self._ttl_ms, state.id,
                repr(now), "1" if owned == state.id.encode() else "0", self._k("ev", state.id),
                self._event("created", state.version, None), self.prefix,
                "tenant", state.tenant, "map_id", state.map_id,
                "owned", "1" if owned == state.id.encode() else "0",
                "version", state.version, "rec", blob,
            ],
        )  # fmt: skip
        if r == -2:
            raise MapNotFound(f"map {state.map_id!r} does not exist")
        if r == -1:
            raise TooManySessions(f"the store holds its limit of {self.max_sessions} sessions")
        if r == -3:
            raise ValueError(f"session {state.id!r} already exists")

    async def _load(self, tenant: str, session_id: str) -> tuple[dict[bytes, bytes], GridMap]:
        now = time.time()
        flat = await self._script(
            "load",
            [self._k("sess", session_id), self._k("sessions")],
            [tenant, self._ttl_ms, repr(now), session_id, self.prefix],
        )
        if not flat:
            raise SessionNotFound(f"session {session_id!r} does not exist (or has expired)")
        fields = dict(zip(flat[::2], flat[1::2], strict=True))
        try:
            return fields, await self._grid(tenant, fields[b"map_id"].decode())
        except MapNotFound:
            # A map in use cannot be deleted, and an inline one goes with its session: the
            # session was deleted between the two reads (an audit saw MapNotFound here).
            raise SessionNotFound(
                f"session {session_id!r} does not exist (or has expired)"
            ) from None

    @staticmethod
    def _decode(fields: dict[bytes, bytes], grid: GridMap) -> SessionState:
        return decode_session(
            fields[b"rec"],
            grid,
            version=int(fields[b"version"]),
            touched_at=float(fields[b"touched_at"]),
        )

    async def _commit(
        self,
        state: SessionState,
        fields: dict[bytes, bytes],
        before: int,
        event: EventKind | None,
        origin: str | None,
        lock: str = "",
    ) -> int:
        """Store ``state`` if the session is still at ``before`` (and, with ``lock``, while
        this caller holds the lock, whose token it is): 1 done, 0 the version moved on,
        -1 gone, ``_REDO`` not done and safe to do again on fresh state."""
        blob = await anyio.to_thread.run_sync(encode_session, state)
        now = time.time()
        state.touched_at = now
        owned = fields.get(b"owned") == b"1"
        key, token = self._k("sess", state.id), new_token()
        lock_key = self._k("lock", state.id)
        try:
            r = await self._script(
                "commit",
                [key, self._k("sessions"), self._k("map", state.tenant, state.map_id), lock_key],
                [
                    before, state.version, self._ttl_ms, repr(now), state.id,
                    self._k("ev", state.id),
                    "" if event is None else self._event(event, state.version, origin),
                    "1" if owned else "0", token, lock, "rec", blob,
                ],
            )  # fmt: skip
        except StoreUnavailableError:
            # The reply was lost, not necessarily the write. Released, the lock refuses a
            # commit Redis would run late, so the look-up after it is the final answer:
            # done, or not done and safe to do again.
            with contextlib.suppress(StoreUnavailableError):
                released = bool(lock) and bool(await self._script("release", [lock_key], [lock]))
                got = await self._call("get", self.client.hmget(key, "version", "commit"))
                if got == [str(state.version).encode(), token.encode()]:
                    return 1
                if released:
                    return _REDO
            raise
        return int(r)

    @contextlib.asynccontextmanager
    async def _locked(self, session_id: str) -> AsyncIterator[str]:
        """Hold ``lock:{id}`` (SET NX PX, renewed while held; compare-and-delete on release);
        yields the lock's token."""
        key, token = self._k("lock", session_id), new_token()
        ttl_ms = max(1, int(self.lock_ttl_s * 1000))
        deadline, pause = time.monotonic() + self.lock_wait_s, 0.002
        while True:
            try:
                if await self._script("lock", [key], [token, ttl_ms]):
                    break
            except StoreUnavailableError as exc:
                self._release_when_back(key, token, exc)
                raise
            if time.monotonic() > deadline:
                raise SessionBusy(
                    f"session {session_id!r} stayed locked by other changes for "
                    f"{self.lock_wait_s:g} s; retry"
                )
            await asyncio.sleep(pause)
            pause = min(pause * 2, 0.05)

        async def renew() -> None:
            while True:
                await asyncio.sleep(self.lock_ttl_s / 3)
                with contextlib.suppress(StoreUnavailableError):
                    await self._script("renew", [key], [token, ttl_ms])

        renewer = asyncio.create_task(renew())
        try:
            yield token
        finally:
            await cancel_and_wait(renewer)
            try:
                await self._script("release", [key], [token])
            except StoreUnavailableError as exc:
                self._release_when_back(key, token, exc)

    def _release_when_back(self, key: str, token: str, exc: StoreUnavailableError) -> None:
        """Delete the lock ``token`` may hold once Redis answers again, in the background.

        A lock request that timed out (Redis stalled, say) may still sit in the socket, and
        Redis runs it when it resumes: the lock is then held by nobody, and every change to
        the session waited out its expiry (~5 s, in an audit). A release that timed out
        leaves it held the same way. A refused connection sent nothing: no follow-up.
        """
        if not isinstance(exc.__cause__, _TIMEOUTS):
            return
        if len(self._unsure) >= _MAX_SWEPT:
            return
        self._unsure[(key, token)] = [time.monotonic() + _SWEEP_FOR_S, 0]
        if self._sweeper is None or self._sweeper.done():
            self._sweeper = asyncio.create_task(self._sweep())

    async def _sweep(self) -> None:
        # One task for every unsure lock, one call per lock per round, backing off while
        # Redis is away. A lock is settled by its release (1), or by three answers: calls
        # sent after Redis has answered are read after whatever sat in the sockets while
        # it stalled (three rather than two for a connection it had yet to accept).
        pause = 0.1
        while self._unsure:
            try:
                for item, (give_up, answers) in list(self._unsure.items()):
                    if time.monotonic() > give_up:
                        del self._unsure[item]
                    elif await self._script("release", [item[0]], [item[1]]) or answers >= 2:
                        del self._unsure[item]
                    else:
                        self._unsure[item][1] = answers + 1
                pause = 0.1
            except StoreUnavailableError:
                await asyncio.sleep(pause)
                pause = min(2 * pause, 2.0)
            except Exception:  # any other answer: this task must not die with locks left
                log.warning("releasing unsure session locks failed", exc_info=True)
                self._unsure.clear()  # they expire on their own (lock_ttl_s)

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
        if event is None:
            return await self._read(tenant, session_id, fn, offload=offload)
        for _ in range(5):
            async with self._locked(session_id) as lock:
                fields, grid = await self._load(tenant, session_id)
                version = int(fields[b"version"])
                if expected_version is not None and expected_version != version:
                    raise VersionConflict(
                        f"session {session_id!r} is at version {version}, not {expected_version}"
                    )

                def run(
                    fields: dict[bytes, bytes] = fields, grid: GridMap = grid
                ) -> tuple[SessionState, T]:
                    state = self._decode(fields, grid)
                    state.version += 1
                    return state, fn(state)

                try:
                    if offload:
                        state, result = await anyio.to_thread.run_sync(run)
                    else:
                        state = await anyio.to_thread.run_sync(self._decode, fields, grid)
                        state.version += 1
                        result = fn(state)
                except Unchanged as nothing:
                    return cast(T, nothing.result)  # nothing to store or to publish
                r = await self._commit(state, fields, version, event, origin, lock)
            if r == 1:
                return result
            if r == -1:
                raise SessionNotFound(f"session {session_id!r} has expired")
            if r == _REDO:
                log.warning("session %s: a change was not stored (lock lost); again", session_id)
                continue
            if expected_version is not None:  # the lock expired and someone else committed
                raise VersionConflict(f"session {session_id!r} moved on from {expected_version}")
            log.warning("session %s: lock lost during a change; retrying", session_id)
        raise StoreUnavailableError(f"session {session_id!r}: could not commit a change")

    async def _read(
        self, tenant: str, session_id: str, fn: Callable[[SessionState], T], *, offload: bool
    ) -> T:
        """A snapshot read; work it did on the landscape is kept if nothing changed meanwhile."""
        fields, grid = await self._load(tenant, session_id)
        if offload:

            def run() -> tuple[SessionState, int, T]:
                state = self._decode(fields, grid)
                it = int(state.network.iteration)
                return state, it, fn(state)

            state, it, result = await anyio.to_thread.run_sync(run)
        else:
            state = await anyio.to_thread.run_sync(self._decode, fields, grid)
            it = int(state.network.iteration)
            result = fn(state)
        if int(state.network.iteration) != it:
            # Keeping the work is a saving, not the read's purpose: a store that is away or
            # full does not fail the read.
            with contextlib.suppress(StoreUnavailableError, StoreFull):
                await self._commit(state, fields, state.version, None, None)
        return result

    async def delete_session(
        self, tenant: str, session_id: str, *, expected_version: int | None = None
    ) -> None:
        async with self._locked(session_id):
            fields, _ = await self._load(tenant, session_id)
            r = await self._script(
                "drop",
                [self._k("sess", session_id), self._k("sessions"), self._k("lock", session_id)],
                [
                    session_id, "" if expected_version is None else expected_version,
                    self.prefix, self._k("ev", session_id), "deleted", "",
                ],
            )  # fmt: skip
        if r == -1:
            raise SessionNotFound(f"session {session_id!r} does not exist (or has expired)")
        if r == -2:
            raise VersionConflict(
                f"session {session_id!r} is at version {int(fields[b'version'])}, "
                f"not {expected_version}"
            )
        if fields.get(b"owned") == b"1":
            self._grids.pop((tenant, fields[b"map_id"].decode()), None)

    async def count_sessions(self) -> int:
        cutoff = repr(time.time() - self.session_ttl_s)
        n = await self._call("count", self.client.zcount(self._k("sessions"), "(" + cutoff, "+inf"))
        return int(n)

    async def expire_idle(self, now: float | None = None) -> list[str]:
        now = time.time() if now is None else now
        cutoff = now - self.session_ttl_s
        ids = cast(
            list[bytes],
            await self._call(
                "sweep", self.client.zrangebyscore(self._k("sessions"), "-inf", repr(cutoff))
            ),
        )
        freed = []
        for raw in ids:
            sid = raw.decode()
            r = await self._script(
                "drop",
                [self._k("sess", sid), self._k("sessions"), self._k("lock", sid)],
                [sid, "", self.prefix, self._k("ev", sid), "expired", repr(cutoff)],
            )
            if r == 1:
                freed.append(sid)
        return freed

    async def subscribe(
        self, tenant: str, session_id: str, *, since: int = 0
    ) -> AsyncIterator[SessionEvent]:
        """Events from the session's channel (any replica); ends on deletion or expiry.

        The stored version is also read when the channel is first subscribed, when no
        event came for ``poll_s`` and after the pub/sub connection came back: a version past
        the last one seen is a change this subscriber was not told of (made before the
        SUBSCRIBE, or lost with the connection), reported as a ``step`` event."""
        key = self._k("sess", session_id)
        tenant_of = cast(bytes | None, await self._call("get", self.client.hget(key, "tenant")))
        if tenant_of is None or tenant_of.decode() != tenant:
            raise SessionNotFound(f"session {session_id!r} does not exist (or has expired)")
        channel = self._k("ev", session_id)
        q: asyncio.Queue[SessionEvent | None] = asyncio.Queue(maxsize=256)
        await self._hub.add(channel, q, session_id)
        last, check = since, bool(since)
        try:
            while True:
                if check:
                    ev, check = None, False
                else:
                    try:
                        ev = await asyncio.wait_for(q.get(), self.poll_s)
                    except TimeoutError:
                        ev = None
                if ev is None and self._hub.closed:
                    return
                if ev is None:  # is it still there, did we miss a change?
                    try:
                        v = await self._call("get", self.client.hget(key, "version"))
                    except StoreUnavailableError:
                        continue
                    if v is None:
                        yield SessionEvent(session_id, "expired", last)
                        return
                    if int(v) > last:
                        last = int(v)
                        yield SessionEvent(session_id, "step", last)
                    continue
                if ev.version <= last and ev.kind not in ("deleted", "expired"):
                    continue  # already reported, by a version check that saw it first
                last = ev.version
                yield ev
                if ev.kind in ("deleted", "expired"):
                    return
        finally:
            # Shielded: the stream's cancel_and_wait cancels again while this has not
            # ended, and a removal cut short would leave the channel subscribed.
            await asyncio.shield(self._hub.remove(channel, q))


class _Hub:
    """One pub/sub connection per store, fanned out to the local subscribers' queues."""

    def __init__(self, store: RedisStore) -> None:
        self.store = store
        self.pubsub: Any = None
        self.queues: dict[str, dict[asyncio.Queue[SessionEvent | None], str]] = {}
        self.task: asyncio.Task[None] | None = None
        self.lock = asyncio.Lock()
        self.closed = False

    async def add(self, channel: str, q: asyncio.Queue[SessionEvent | None], sid: str) -> None:
        async with self.lock:
            if self.pubsub is None:
                self.pubsub = self.store.client.pubsub()
            first = channel not in self.queues
            self.queues.setdefault(channel, {})[q] = sid
            if first:
                try:
                    await self.store._call("subscribe", self.pubsub.subscribe(channel))
                except BaseException:
                    self.queues.pop(channel, None)
                    raise
            if self.task is None or self.task.done():
                self.task = asyncio.create_task(self._run())

    async def remove(self, channel: str, q: asyncio.Queue[SessionEvent | None]) -> None:
        async with self.lock:
            subs = self.queues.get(channel)
            if subs is None:
                return
            subs.pop(q, None)
            if not subs:
                del self.queues[channel]
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(self.pubsub.unsubscribe(channel), 1.0)

    async def _unsubscribe_strays(self, channels: list[bytes]) -> None:
        """Unsubscribe channels no local stream listens to: a SUBSCRIBE or UNSUBSCRIBE cut
        short (a cancelled stream, a stalled Redis) leaves them subscribed otherwise; an
        audit counted 84-114 of 200 such channels after every stream had closed."""
        async with self.lock:
            stray = [c for c in channels if c.decode() not in self.queues]
            if stray:
                with contextlib.suppress(StoreUnavailableError):
                    await self.store._call("unsubscribe", self.pubsub.unsubscribe(*stray))

    async def _run(self) -> None:
        pause, broken = 0.05, False
        while True:
            try:
                if not self.queues and not self.pubsub.subscribed:
                    await asyncio.sleep(0.05)
                    continue
                msg = await self.pubsub.get_message(timeout=1.0)
                if msg is None:  # idle: a moment to look for channels nobody listens to
                    pending = self.pubsub.pending_unsubscribe_channels
                    await self._unsubscribe_strays(
                        [c for c in self.pubsub.channels if c not in pending]
                    )
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # redis-py reconnects and resubscribes on the next call
                if not broken:
                    log.warning("pub/sub connection lost: %s", exc)
                broken = True
                await asyncio.sleep(pause)
                pause = min(pause * 2, 1.0)
                continue
            if broken:  # events may have been missed: let every subscriber check its version
                broken, pause = False, 0.05
                log.info("pub/sub connection restored")
                for subs in list(self.queues.values()):
                    for q in subs:
                        _offer(q, None)
            if msg is None or msg.get("type") not in ("message", "subscribe"):
                continue
            channel = msg["channel"].decode()
            if channel not in self.queues:
                await self._unsubscribe_strays([msg["channel"]])
                continue
            if msg["type"] != "message":
                continue
            try:
                data = json.loads(msg["data"])
            except ValueError:
                continue
            for q, sid in list(self.queues.get(channel, {}).items()):
                _offer(q, SessionEvent(sid, data["kind"], int(data["version"]), data.get("origin")))

    async def close(self) -> None:
        self.closed = True
        if self.task is not None:
            await cancel_and_wait(self.task)
        if self.pubsub is not None:
            with contextlib.suppress(Exception):
                await self.pubsub.aclose()
        for subs in self.queues.values():
            for q in subs:
                _offer(q, None)


def _offer(q: asyncio.Queue[SessionEvent | None], item: SessionEvent | None) -> None:
    """Enqueue without blocking; a slow subscriber loses its oldest events, not the last one."""
    while True:
        try:
            q.put_nowait(item)
            return
        except asyncio.QueueFull:
            with contextlib.suppress(asyncio.QueueEmpty):
                q.get_nowait()
