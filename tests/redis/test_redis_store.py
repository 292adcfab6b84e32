"""RedisStore against a real redis-server started by the fixture (never a system one)."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any, TypeVar

import pytest
import redis
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from redis.exceptions import TimeoutError as RedisTimeoutError

from planner_core import _state
from planner_core.errors import StaleStateError
from planner_core.grid import GridMap
from planner_core.network import Network
from service.errors import (
    MapInUse,
    MapNotFound,
    PlannerInputError,
    SessionBusy,
    SessionNotFound,
    TooManyMaps,
    TooManySessions,
    VersionConflict,
)
from service.redis_store import (
    _SESSION_MAGIC,
    RedisStore,
    StoreUnavailableError,
    _framed,
    _unframed,
    decode_grid,
    decode_session,
    encode_grid,
    encode_session,
)
from service.store import MemoryStore, SessionEvent, SessionState, new_id

if TYPE_CHECKING:
    from fastapi.testclient import TestClient

RedisServer = Any  # the conftest fixture type

T = TypeVar("T")
ROWS = ["........", "..##....", "..##..#.", "......#.", "........"]


def run(coro: Awaitable[T]) -> T:
    return asyncio.run(coro)  # type: ignore[arg-type]


def make_store(srv: RedisServer, **kw: Any) -> RedisStore:
    # A 1 s call limit (the service's is PLANNER_STORE_TIMEOUT_S): the fault tests wait it.
    base: dict[str, Any] = {
        "max_sessions": 100, "max_maps": 100, "session_ttl_s": 60.0, "timeout_s": 1.0
    }  # fmt: skip
    return RedisStore.from_url(srv.url, **{**base, **kw})


def state_on(grid: GridMap, tenant: str, map_id: str, **kw: Any) -> SessionState:
    net = Network(grid, (7, 4), (0, 0))
    return SessionState(
        id=new_id(),
        tenant=tenant,
        map_id=map_id,
        network=net,
        iterations_per_step=kw.pop("ips", None),
        **kw,
    )


async def stored_session(a: RedisStore) -> tuple[GridMap, Any, SessionState]:
    """A map of ROWS for tenant "t" and one session on it, stored."""
    grid = GridMap.from_rows(ROWS)
    rec = await a.put_map("t", grid)
    s = state_on(grid, "t", rec.id)
    await a.add_session(s)
    return grid, rec, s


async def with_stores(srv: RedisServer, n: int, body: Callable[..., Awaitable[T]], **kw: Any) -> T:
    stores = [make_store(srv, **kw) for _ in range(n)]
    try:
        return await body(*stores)
    finally:
        for s in stores:
            await s.close()


# -- the binary forms -------------------------------------------------------------------


@st.composite
def networks(draw: st.DrawFn) -> Network:
    w, h = draw(st.integers(2, 12)), draw(st.integers(2, 12))
    cells = [(x, y) for y in range(h) for x in range(w)]
    start, goal = draw(st.sampled_from(cells)), draw(st.sampled_from(cells))
    blocked = draw(st.sets(st.sampled_from(cells), max_size=len(cells) // 3)) - {start, goal}
    res = draw(st.none() | st.floats(0.01, 10, allow_nan=False))
    origin = tuple(draw(st.floats(-1e6, 1e6, allow_nan=False)) for _ in range(3))
    grid = GridMap.from_cells(w, h, sorted(blocked), resolution=res, origin=origin)
    net = Network(grid, goal, start)
    for i in range(draw(st.integers(0, 3))):
        obs = draw(st.lists(st.sampled_from(cells), min_size=1, max_size=4))
        ttl = draw(st.none() | st.floats(1, 100))
        net.upsert_obstacle(f"o{i}", obs, ttl, now=1000.0)
    net.step(draw(st.integers(0, 30)))
    return net


@given(
    net=networks(),
    status=st.sampled_from(["waiting", "moving", "arrived"]),
    ips=st.none() | st.integers(1, 50),
    version=st.integers(1, 10**12),
)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_session_and_grid_round_trip(
    net: Network, status: str, ips: int | None, version: int
) -> None:
    grid = decode_grid(encode_grid(net.grid))
    assert grid == net.grid and grid.digest == net.grid.digest
    assert grid.resolution == net.grid.resolution and grid.origin == net.grid.origin
    state = SessionState(
        id=new_id(),
        tenant="t",
        map_id="m",
        network=net,
        iterations_per_step=ips,
        status=status,
        version=version,
    )
    back = decode_session(encode_session(state), grid, version=version, touched_at=5.0)
    assert back.network.to_bytes() == net.to_bytes()
    assert (back.id, back.tenant, back.map_id, back.iterations_per_step, back.status) == (
        state.id,
        state.tenant,
        state.map_id,
        ips,
        status,
    )
    assert back.version == version and back.created_at == state.created_at
    # the restored network evolves exactly as the original
    assert back.network.step(5) == net.step(5)
    assert back.network.to_bytes() == net.to_bytes()


def test_formats_are_versioned() -> None:
    from planner_core.errors import StateFormatError

    blob = encode_grid(GridMap.from_rows(ROWS))
    assert blob[:4] == b"TMPG"
    with pytest.raises(StateFormatError):
        decode_grid(blob[:4] + b"\x09\x00" + blob[6:])
    with pytest.raises(StateFormatError):
        decode_grid(b"nope" + blob[4:])


# -- maps -------------------------------------------------------------------------------


@pytest.mark.redis
def test_maps_are_stored_once_and_per_tenant(redis_server: RedisServer) -> None:
    async def body(a: RedisStore, b: RedisStore) -> None:
        grid = GridMap.from_rows(ROWS, resolution=0.5)
        rec = await a.put_map("t1", grid)
        assert len(rec.id) == 32
        got = await b.get_map("t1", rec.id)  # another replica, empty cache
        assert got.grid == grid and got.owner_session is None
        with pytest.raises(MapNotFound):
            await b.get_map("t2", rec.id)
        s1, s2 = state_on(grid, "t1", rec.id), state_on(grid, "t1", rec.id)
        await a.add_session(s1)
        await b.add_session(s2)
        assert await a.map_usage("t1", rec.id) == 2
        r = redis.Redis(port=redis_server.port)
        try:
            assert r.hget(f"planner:sess:{s1.id}", "rec") is not None
            assert len(r.keys("planner:map:*")) == 1  # one copy, two sessions
        finally:
            r.close()
        with pytest.raises(MapInUse):
            await b.delete_map("t1", rec.id)
        with pytest.raises(MapNotFound):
            await b.delete_map("t2", rec.id)
        await a.delete_session("t1", s1.id)
        await a.delete_session("t1", s2.id)
        assert await a.map_usage("t1", rec.id) == 0
        await b.delete_map("t1", rec.id)
        with pytest.raises(MapNotFound):
            await a.get_map("t1", rec.id)

    run(with_stores(redis_server, 2, body))


@pytest.mark.redis
def test_map_limit_and_inline_maps(redis_server: RedisServer) -> None:
    async def body(a: RedisStore) -> None:
        grid = GridMap.from_rows(ROWS)
        await a.put_map("t", grid)
        with pytest.raises(TooManyMaps):
            await a.put_map("t", grid)
        sid = new_id()
        inline = await a.put_map("t", grid, owner_session=sid)  # inline maps are not counted
        st_ = state_on(grid, "t", inline.id)
        st_.id = sid
        await a.add_session(st_)
        # Regression (an audit): the map's set of users had no expiry, so every inline
        # session that expired (rather than being deleted) left it in Redis for good.
        users_ttl = await a.client.pttl(a._k("mapusers", "t", inline.id))
        map_ttl = await a.client.pttl(a._k("map", "t", inline.id))
        assert 0 < users_ttl <= a._ttl_ms and abs(users_ttl - map_ttl) < 1000
        with pytest.raises(MapInUse):
            await a.delete_map("t", inline.id)
        await a.delete_session("t", sid)
        with pytest.raises(MapNotFound):  # freed with its session
            await a.get_map("t", inline.id)

    run(with_stores(redis_server, 1, body, max_maps=1))


@pytest.mark.parametrize("kind", ["memory", pytest.param("redis", marks=pytest.mark.redis)])
def test_an_orphaned_inline_map_can_be_deleted(kind: str, request: pytest.FixtureRequest) -> None:
    """create_session's rollback: the session never got stored, so its map is not in use."""

    async def body() -> None:
        kw: dict[str, Any] = {"max_sessions": 10, "max_maps": 10, "session_ttl_s": 60.0}
        store = (
            MemoryStore(**kw) if kind == "memory"
            else make_store(request.getfixturevalue("redis_server"), **kw)
        )  # fmt: skip
        try:
            rec = await store.put_map("t", GridMap.from_rows(ROWS), owner_session=new_id())
            await store.delete_map("t", rec.id)
            with pytest.raises(MapNotFound):
                await store.get_map("t", rec.id)
        finally:
            await store.close()

    run(body())


@pytest.mark.parametrize(
    ("map_id", "shown"), [("\\ud800", "\\ud800"), ("", "''"), ("a" * 129, "aaaa")]
)
def test_a_map_id_that_is_no_id_is_a_validation_error(
    store_client: TestClient, map_id: str, shown: str
) -> None:
    # Regression: a lone surrogate in map_id could not be encoded into a Redis key, a 500.
    raw = '{"map_id": "' + map_id + '", "start": [0, 0], "goal": [1, 0]}'  # JSON escapes kept
    headers = {"content-type": "application/json"}
    resp = store_client.post("/v1/sessions", content=raw, headers=headers)
    assert resp.status_code == 422, resp.text
    body = resp.json()
    assert body["code"] == "ValidationError" and body["errors"][0]["loc"] == ["body", "map_id"]
    assert shown in body["errors"][0]["input"] and shown in body["detail"]  # named back


def test_the_landscape_a_no_valid_path_answer_converged_is_kept(store_client: TestClient) -> None:
    # Regression: GET path raised NoValidPath inside the store's call, so the Redis store
    # dropped the landscape it had converged while the memory store kept it, and the next
    # real-time step moved on the stale landscape under Redis but not in memory.
    client = store_client
    body = {
        "map": {"rows": ["..#..", "..#..", "..#.."]}, "start": [0, 0], "goal": [4, 2],
        "params": {"iterations_per_step": 1},
    }  # fmt: skip
    sid = client.post("/v1/sessions", json=body).json()["id"]
    assert client.get(f"/v1/sessions/{sid}").json()["converged"] is False
    resp = client.get(f"/v1/sessions/{sid}/path")
    assert resp.status_code == 422 and resp.json()["code"] == "NoValidPath"
    assert client.get(f"/v1/sessions/{sid}").json()["converged"] is True
    step = client.post(f"/v1/sessions/{sid}/step", json={}).json()
    assert (step["status"], step["position"]) == ("unreachable", [0, 0])


def test_a_failed_create_reports_its_own_error(monkeypatch: pytest.MonkeyPatch) -> None:
    """A store refusing the session (a limit hit in a race) is reported as such, not as
    MapInUse from the rollback, and the inline map is freed."""
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*httpx2.*")
        from fastapi.testclient import TestClient

    from service.app import create_app
    from service.settings import Settings

    with TestClient(create_app(Settings())) as c:
        store = c.app.state.planner.store  # type: ignore[attr-defined]

        async def refuse(state: SessionState) -> None:
            raise TooManySessions("the store holds its limit")

        monkeypatch.setattr(store, "add_session", refuse)
        r = c.post("/v1/sessions", json={"map": {"rows": ROWS}, "start": [0, 0], "goal": [7, 4]})
        assert r.status_code == 429 and r.json()["code"] == "TooManySessions", r.text
        assert store._maps == {}


# -- sessions ---------------------------------------------------------------------------


@pytest.mark.redis
def test_mutate_versions_events_and_isolation(redis_server: RedisServer) -> None:
    async def body(a: RedisStore, b: RedisStore) -> None:
        grid = GridMap.from_rows(ROWS)
        rec = await a.put_map("t1", grid)
        s = state_on(grid, "t1", rec.id)
        await a.add_session(s)
        events: list[SessionEvent] = []

        async def listen() -> None:
            async for ev in a.subscribe("t1", s.id):
                events.append(ev)

        listener = asyncio.create_task(listen())
        await asyncio.sleep(0.2)

        def upsert(state: SessionState) -> int:
            state.network.upsert_obstacle("x", [(5, 0)])
            return state.version

        assert await b.mutate("t1", s.id, upsert, event="obstacles", origin="me") == 2
        got = await a.mutate("t1", s.id, lambda st: (st.version, dict(st.network.obstacles)))
        assert got[0] == 2 and "x" in got[1]
        with pytest.raises(VersionConflict):
            await a.mutate("t1", s.id, upsert, expected_version=1, event="obstacles")
        for fn in (
            lambda: a.mutate("t2", s.id, upsert, event="obstacles"),
            lambda: a.mutate("t2", s.id, lambda st: st.version),
            lambda: a.delete_session("t2", s.id),
        ):
            with pytest.raises(SessionNotFound):
                await fn()
        with pytest.raises(SessionNotFound):
            async for _ in b.subscribe("t2", s.id):
                pass

        # a failing change commits nothing
        def boom(state: SessionState) -> None:
            state.network.clear_obstacles()
            raise RuntimeError("boom")

        with pytest.raises(RuntimeError):
            await b.mutate("t1", s.id, boom, event="obstacles")
        assert await a.mutate("t1", s.id, lambda st: (st.version, len(st.network.obstacles))) == (
            2,
            1,
        )
        with pytest.raises(VersionConflict):
            await b.delete_session("t1", s.id, expected_version=1)
        await b.delete_session("t1", s.id, expected_version=2)
        await asyncio.wait_for(listener, 5)
        assert [(e.kind, e.version, e.origin) for e in events] == [
            ("obstacles", 2, "me"),
            ("deleted", 2, None),
        ]
        with pytest.raises(SessionNotFound):
            await a.mutate("t1", s.id, lambda st: st.version)

    run(with_stores(redis_server, 2, body))


@pytest.mark.redis
def test_concurrent_changes_from_two_replicas_are_all_kept(redis_server: RedisServer) -> None:
    n_tasks, per_task = 8, 10

    async def body(a: RedisStore, b: RedisStore) -> None:
        grid = GridMap.from_rows(["." * 40] * 30)
        rec = await a.put_map("t", grid)
        s = state_on(grid, "t", rec.id)
        await a.add_session(s)

        async def worker(store: RedisStore, k: int) -> None:
            for i in range(per_task):
                oid = f"w{k}-{i}"
                cell = (k * per_task + i) % 40, (k * per_task + i) // 40

                def apply(state: SessionState, oid: str = oid, cell: Any = cell) -> None:
                    state.network.upsert_obstacle(oid, [cell])
                    state.network.step(1)

                await store.mutate("t", s.id, apply, event="obstacles")

        await asyncio.gather(*(worker(a if k % 2 else b, k) for k in range(n_tasks)))
        version, n_obs = await b.mutate(
            "t", s.id, lambda st: (st.version, len(st.network.obstacles))
        )
        assert n_obs == n_tasks * per_task
        assert version == 1 + n_tasks * per_task

    run(with_stores(redis_server, 2, body))


@pytest.mark.redis
def test_a_crashed_holders_lock_expires(redis_server: RedisServer) -> None:
    async def body(a: RedisStore) -> None:
        grid, rec, s = await stored_session(a)
        # a holder that died: its token is not ours and nobody renews it
        await a.client.set(f"planner:lock:{s.id}", "dead-holder", px=600)
        t0 = time.monotonic()
        v = await a.mutate("t", s.id, lambda st: st.version, event="goal")
        waited = time.monotonic() - t0
        assert v == 2 and 0.4 < waited < 3
        assert await a.client.exists(f"planner:lock:{s.id}") == 0  # released after use

    run(with_stores(redis_server, 1, body))


@pytest.mark.redis
def test_a_lock_request_redis_runs_after_a_stall_is_released(redis_server: RedisServer) -> None:
    # Regression (an audit): a change sent while Redis was stopped timed out, but its lock
    # request sat in the socket and ran on SIGCONT. Nobody owned that lock, so the next
    # change waited out its expiry (lock_ttl_s).
    async def body(a: RedisStore) -> None:
        grid, rec, s = await stored_session(a)
        # Once, so that Redis has the lock script: else the late request fails (NOSCRIPT).
        await a.mutate("t", s.id, lambda st: st.version, event="goal")
        redis_server.pause()
        try:
            with pytest.raises(StoreUnavailableError):
                await a.mutate("t", s.id, lambda st: st.version, event="goal")
        finally:
            redis_server.resume()
        t0 = time.monotonic()
        assert await a.mutate("t", s.id, lambda st: st.version, event="goal") == 3
        assert time.monotonic() - t0 < 2.5  # the lock's expiry is 5 s
        assert await a.client.exists(f"planner:lock:{s.id}") == 0

    run(with_stores(redis_server, 1, body, lock_ttl_s=5.0, timeout_s=0.5))


@pytest.mark.redis
def test_the_lock_follow_up_survives_an_unexpected_answer(
    redis_server: RedisServer, caplog: pytest.LogCaptureFixture
) -> None:
    async def body(a: RedisStore) -> None:
        async def broken(name: str, keys: list[str], args: list[Any]) -> Any:
            raise RuntimeError("an answer nobody expected")

        a._script = broken  # type: ignore[method-assign]
        timed_out = StoreUnavailableError("session store unreachable (lock)")
        timed_out.__cause__ = RedisTimeoutError("Timeout reading from socket")
        a._release_when_back("planner:lock:x", "token", timed_out)
        assert a._sweeper is not None
        await asyncio.wait_for(a._sweeper, 5)  # ends, and without an exception
        assert a._unsure == {}

    run(with_stores(redis_server, 1, body))
    assert "releasing unsure session locks failed" in caplog.text


@pytest.mark.redis
def test_only_a_timed_out_lock_request_is_followed_up(redis_server: RedisServer) -> None:
    # An audit of the fix above: with Redis down (connection refused), each failed change
    # left a task retrying every 0.2 s for a minute, 0.8 cores for 400 of them.
    async def body(a: RedisStore) -> None:
        grid, rec, s = await stored_session(a)
        await a.mutate("t", s.id, lambda st: st.version, event="goal")
        redis_server.stop()
        for _ in range(50):
            with pytest.raises(StoreUnavailableError):
                await a.mutate("t", s.id, lambda st: st.version, event="goal")
        assert a._unsure == {}  # nothing was sent, so nothing can hold the lock
        redis_server.start()
        # Another holder's lock is never what a follow-up deletes: it compares the token.
        await a.client.set(f"planner:lock:{s.id}", "other-holder", px=5000)
        redis_server.pause()
        try:
            with pytest.raises((StoreUnavailableError, SessionBusy)):
                await a.mutate("t", s.id, lambda st: st.version, event="goal")
        finally:
            redis_server.resume()
        await asyncio.sleep(1.0)
        assert a._unsure == {}  # settled
        assert await a.client.get(f"planner:lock:{s.id}") == b"other-holder"

    run(with_stores(redis_server, 1, body, timeout_s=0.5, lock_wait_s=0.3))


@pytest.mark.redis
def test_a_lock_held_past_the_wait_is_session_busy_not_store_unavailable(
    redis_server: RedisServer,
) -> None:
    # An audit: a ticker holding a big session's lock made other replicas' updates fail
    # after 30 s as StoreUnavailable, with Redis healthy.
    async def body(a: RedisStore) -> None:
        grid, rec, s = await stored_session(a)
        await a.client.set(f"planner:lock:{s.id}", "busy-holder", px=5000)
        with pytest.raises(SessionBusy) as busy:
            await a.mutate("t", s.id, lambda st: st.version, event="goal")
        assert busy.value.status == 503 and busy.value.headers == {"Retry-After": "1"}
        assert not isinstance(busy.value, StoreUnavailableError)

    run(with_stores(redis_server, 1, body, lock_wait_s=0.3))


@pytest.mark.redis
def test_a_stale_holder_cannot_overwrite_a_newer_version(redis_server: RedisServer) -> None:
    """If a lock expires under a slow holder and another commits, the CAS makes it retry."""

    async def body(a: RedisStore) -> None:
        grid, rec, s = await stored_session(a)
        sync = redis.Redis(port=redis_server.port)
        calls = []

        def apply(state: SessionState) -> int:
            calls.append(state.version)
            if len(calls) == 1:  # someone else commits meanwhile (version 1 -> 2)
                sync.hset(f"planner:sess:{s.id}", "version", 2)
            state.network.upsert_obstacle(f"o{len(calls)}", [(0, 4)])
            return state.version

        try:
            assert await a.mutate("t", s.id, apply, event="obstacles") == 3
        finally:
            sync.close()
        assert calls == [2, 3]

    run(with_stores(redis_server, 1, body))


@pytest.mark.redis
def test_idle_ttl_is_redis_expiry_refreshed_on_access(redis_server: RedisServer) -> None:
    async def body(a: RedisStore) -> None:
        grid = GridMap.from_rows(ROWS)
        inline_sid = new_id()
        rec = await a.put_map("t", grid, owner_session=inline_sid)
        s = state_on(grid, "t", rec.id)
        s.id = inline_sid
        await a.add_session(s)
        key = f"planner:sess:{s.id}"
        assert 0 < await a.client.pttl(key) <= 1000
        for _ in range(4):  # accesses keep it alive past its TTL
            await asyncio.sleep(0.4)
            await a.mutate("t", s.id, lambda st: st.version)
        assert await a.count_sessions() == 1
        await asyncio.sleep(1.2)
        assert await a.client.exists(key) == 0
        assert await a.client.exists(f"planner:map:t:{rec.id}") == 0  # its inline map too
        with pytest.raises(SessionNotFound):
            await a.mutate("t", s.id, lambda st: st.version)
        assert await a.count_sessions() == 0
        assert await a.expire_idle() == [s.id]  # the index entry is swept
        assert await a.expire_idle() == []

    run(with_stores(redis_server, 1, body, session_ttl_s=1.0))


@pytest.mark.redis
def test_expire_idle_frees_and_notifies(redis_server: RedisServer) -> None:
    async def body(a: RedisStore, b: RedisStore) -> None:
        grid, rec, s = await stored_session(a)
        seen: list[str] = []

        async def listen() -> None:
            async for ev in a.subscribe("t", s.id):
                seen.append(ev.kind)

        task = asyncio.create_task(listen())
        await asyncio.sleep(0.2)
        assert await b.expire_idle() == []
        assert await b.expire_idle(now=time.time() + 120) == [s.id]
        await asyncio.wait_for(task, 5)
        assert seen == ["expired"]
        assert await a.map_usage("t", rec.id) == 0

    run(with_stores(redis_server, 2, body))


@pytest.mark.redis
def test_redis_down_is_store_unavailable_quickly_then_recovers(
    durable_redis: RedisServer,
) -> None:
    async def body(a: RedisStore) -> None:
        grid, rec, s = await stored_session(a)
        await a.mutate(
            "t", s.id, lambda st: st.network.upsert_obstacle("k", [(1, 1)]), event="obstacles"
        )
        durable_redis.stop()
        for call in (
            a.ping,
            lambda: a.mutate("t", s.id, lambda st: st.version),
            lambda: a.mutate("t", s.id, lambda st: st.version, event="step"),
            lambda: a.put_map("t", grid),
            a.count_sessions,
        ):
            t0 = time.monotonic()
            with pytest.raises(StoreUnavailableError):
                await call()
            assert time.monotonic() - t0 < 3
        assert a.metrics.errors() >= 5
        assert 'planner_store_errors_total{op="ping"' in a.metrics.render()
        durable_redis.start()
        await a.ping()
        assert await a.mutate("t", s.id, lambda st: (st.version, sorted(st.network.obstacles))) == (
            2,
            ["k"],
        )

    run(with_stores(durable_redis, 1, body))


@pytest.mark.redis
def test_metrics_survive_an_outage_and_show_the_store(durable_redis: RedisServer) -> None:
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*httpx2.*")
        from fastapi.testclient import TestClient

    from service.app import create_app
    from service.settings import Settings

    with TestClient(create_app(Settings(store_url=durable_redis.url))) as c:
        c.post("/v1/maps", json={"rows": ROWS})
        text = c.get("/metrics").text
        assert "planner_sessions 0" in text and 'planner_store_seconds_count{op="count"}' in text
        durable_redis.stop()
        assert c.get("/readyz").json()["code"] == "StoreUnavailable"
        r = c.get("/metrics")
        assert r.status_code == 200, r.text  # the scrape that reports the outage must work
        assert "planner_sessions -1" in r.text
        assert 'planner_store_errors_total{op="count",error="ConnectionError"}' in r.text
        durable_redis.start()
        assert "planner_sessions 0" in c.get("/metrics").text


@pytest.mark.redis
def test_a_session_whose_stored_parameters_are_now_rejected_is_gone(
    redis_server: RedisServer,
) -> None:
    # An earlier version accepted a shunting network at radius 2.3 with mu = 1, which
    # Params now rejects (B * sum(w) = 12.4 >= A). Loading it must neither be a 500 nor
    # pin the parameter error on a request that sent none.
    async def body(a: RedisStore) -> None:
        grid = GridMap.from_rows(ROWS)
        rec = await a.put_map("t1", grid)
        s = state_on(grid, "t1", rec.id)
        await a.add_session(s)
        raw = redis.Redis.from_url(redis_server.url)
        key = a._k("sess", s.id)
        head, net_bytes = _unframed(_SESSION_MAGIC, raw.hget(key, "rec"), "session")
        header, arrays = _state.unpack(net_bytes)
        header["params"].update(model="shunting", radius=2.3, mu=1.0)
        raw.hset(key, "rec", _framed(_SESSION_MAGIC, head, _state.pack(header, arrays)))
        with pytest.raises(StaleStateError) as info:
            await a.mutate("t1", s.id, lambda st: st.version)
        assert info.value.field == "params"
        err = PlannerInputError(info.value)
        assert (err.status, err.code) == (410, "StaleState")
        await a.delete_session("t1", s.id)  # it can still be ended
        with pytest.raises(SessionNotFound):
            await a.mutate("t1", s.id, lambda st: st.version)

    run(with_stores(redis_server, 1, body))


@pytest.mark.redis
@pytest.mark.parametrize("lost", ["sent-again", "unanswered"])
def test_a_commit_whose_reply_is_lost_is_applied_once(redis_server: RedisServer, lost: str) -> None:
    # Regression (an audit): a Redis stall of just over the socket timeout lost a commit's
    # reply; redis-py sent the commit again, the version had moved (by that very commit),
    # and the change was applied a second time: one POST /step moved the vehicle twice.
    async def body(a: RedisStore) -> None:
        grid, rec, s = await stored_session(a)
        real = a._scripts["commit"]

        async def lossy(keys: list[str], args: list[Any]) -> Any:
            await real(keys=keys, args=args)
            if lost == "unanswered":
                raise RedisTimeoutError("Timeout reading from socket")
            return await real(keys=keys, args=args)  # what redis-py's retry did

        a._scripts["commit"] = lossy
        calls = []

        def apply(state: SessionState) -> tuple[int, Any]:
            calls.append(state.version)
            state.network.advance(1)
            return state.version, state.network.position

        version, position = await a.mutate("t", s.id, apply, event="step")
        a._scripts["commit"] = real
        assert calls == [2] and version == 2
        assert await a.mutate("t", s.id, lambda st: (st.version, st.network.position)) == (
            2,
            position,
        )

    run(with_stores(redis_server, 1, body))


@pytest.mark.redis
def test_subscribers_cancelled_at_any_moment_leave_no_channel_or_task(
    redis_server: RedisServer,
) -> None:
    # Regression (a soak audit): of 200 streams opened and closed, 168 left their channel
    # subscribed and a watcher polling; 84-114 channels stayed after every session was
    # deleted. A cancellation landing while redis-py opened a connection was lost, and a
    # SUBSCRIBE or UNSUBSCRIBE cut short left the channel behind.
    from service.store import cancel_and_wait

    async def body(a: RedisStore) -> None:
        sids = []
        for _ in range(40):
            _, _, s = await stored_session(a)
            sids.append(s.id)

        async def listen(sid: str) -> None:
            async for _ in a.subscribe("t", sid, since=1):
                pass

        for delay in (0.0, 0.001, 0.003, 0.005, 0.02):
            tasks = [asyncio.create_task(listen(sid)) for sid in sids]
            await asyncio.sleep(delay)
            await asyncio.wait_for(asyncio.gather(*(cancel_and_wait(t) for t in tasks)), timeout=10)
            assert all(t.done() for t in tasks)
        sync = redis.Redis(port=redis_server.port)
        try:
            deadline = time.monotonic() + 10
            while sync.pubsub_channels() and time.monotonic() < deadline:
                await asyncio.sleep(0.2)
            assert sync.pubsub_channels() == []
        finally:
            sync.close()
        assert a._hub.queues == {}

    run(with_stores(redis_server, 1, body, max_sessions=100))


@pytest.mark.redis
def test_expired_sessions_do_not_pile_up_in_an_uploaded_maps_user_set(
    redis_server: RedisServer,
) -> None:
    # Regression (a soak audit): each expired session on an uploaded map left its id in
    # mapusers (500 -> 1000 -> 1500 with no session alive); only a read of the map pruned.
    async def body(a: RedisStore) -> None:
        grid = GridMap.from_rows(ROWS)
        rec = await a.put_map("t", grid)
        users = f"planner:mapusers:t:{rec.id}"
        for _ in range(5):
            batch = [state_on(grid, "t", rec.id) for _ in range(20)]
            for s in batch:
                await a.add_session(s)
            for s in batch:  # expired: the hash is gone, its id is still in the set
                await a.client.delete(f"planner:sess:{s.id}")
        assert await a.client.scard(users) <= 30  # 100 sessions came and went
        assert await a.map_usage("t", rec.id) == 0

    run(with_stores(redis_server, 1, body, max_sessions=1000))


@pytest.mark.redis
def test_a_commit_redis_runs_after_its_timeout_is_refused_and_the_change_done_once(
    redis_server: RedisServer,
) -> None:
    # Regression (an audit): during 2.5 s stalls a change answered 503 could land after
    # the token look-up (14 such 503s): a client retrying it applied it twice. Releasing
    # the lock before the look-up fences the late commit off, so the change is redone
    # on fresh state instead, and stored once.
    async def body(a: RedisStore) -> None:
        _, _, s = await stored_session(a)
        real, release = a._scripts["commit"], a._scripts["release"]
        late: list[Any] = []

        async def stalled_once(keys: list[str], args: list[Any]) -> Any:
            if not late:  # Redis will run this one only after the caller gave up on it
                late.append((keys, args))
                raise RedisTimeoutError("Timeout reading from socket")
            return await real(keys=keys, args=args)

        async def release_then_run_the_late_commit(keys: list[str], args: list[Any]) -> Any:
            out = await release(keys=keys, args=args)
            if len(late) == 1:  # at the worst moment: the version has not moved yet
                late.append(await real(keys=late[0][0], args=late[0][1]))
            return out

        a._scripts["commit"] = stalled_once
        a._scripts["release"] = release_then_run_the_late_commit
        calls = []

        def apply(state: SessionState) -> int:
            calls.append(state.version)
            state.network.upsert_obstacle(f"o{len(calls)}", [(0, 4)])
            return state.version

        assert await a.mutate("t", s.id, apply, event="obstacles") == 2
        assert late[1] == -4  # the late commit: refused, its lock was released
        a._scripts["commit"], a._scripts["release"] = real, release
        assert calls == [2, 2]
        stored = await a.mutate("t", s.id, lambda st: (st.version, sorted(st.network.obstacles)))
        assert stored == (2, ["o2"])

    run(with_stores(redis_server, 1, body))


@pytest.mark.redis
def test_a_session_deleted_between_its_two_reads_is_not_found(
    redis_server: RedisServer, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Regression (an audit): the session hash was read, then its inline map, deleted with
    # the session in between: 404 MapNotFound (7 of 75 GETs racing a delete), and a stream
    # opening then closed with 1013 instead of 4404.
    async def body(a: RedisStore) -> None:
        _, _, s = await stored_session(a)

        async def deleted_meanwhile(tenant: str, map_id: str) -> GridMap:
            raise MapNotFound(f"map {map_id!r} does not exist")

        monkeypatch.setattr(a, "_grid", deleted_meanwhile)
        with pytest.raises(SessionNotFound):
            await a.mutate("t", s.id, lambda st: st.version)

    run(with_stores(redis_server, 1, body))


def test_a_full_redis_refuses_growth_with_507_and_still_reads_and_deletes(
    redis_server: RedisServer,
) -> None:
    # An audit: at maxmemory (noeviction) every write was a 500, and a client could not
    # even delete a session to make room (taking its lock is a write).
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*httpx2.*")
        from fastapi.testclient import TestClient

    from service.app import create_app
    from service.settings import Settings

    rows = ["." * 40] * 30
    with TestClient(create_app(Settings(store_url=redis_server.url, warm_up=False))) as c:
        map_id = c.post("/v1/maps", json={"rows": rows}).json()["id"]
        body = {"map_id": map_id, "start": [0, 0], "goal": [39, 29]}
        kept, dropped = (c.post("/v1/sessions", json=body).json()["id"] for _ in range(2))
        r = redis.Redis(port=redis_server.port)
        r.config_set("maxmemory-policy", "noeviction")
        r.config_set("maxmemory", 1)  # every write that can grow the store is refused
        try:
            refused = {
                "create map": c.post("/v1/maps", json={"rows": rows}),
                "create session": c.post("/v1/sessions", json=body),
                "step": c.post(f"/v1/sessions/{kept}/step", json={}),
                "obstacles": c.post(f"/v1/sessions/{kept}/obstacles",
                                    json={"upsert": [{"id": "car", "cells": [[5, 5]]}]}),
                "goal": c.put(f"/v1/sessions/{kept}/goal", json={"goal": [20, 20]}),
            }  # fmt: skip
            for what, resp in refused.items():
                assert resp.status_code == 507, (what, resp.status_code, resp.text)
                assert resp.headers["content-type"] == "application/problem+json"
                assert resp.json()["code"] == "StoreFull", what
            # Reads work (the path's convergence is just not kept), and so do deletes.
            state = c.get(f"/v1/sessions/{kept}")
            assert state.status_code == 200 and state.json()["version"] == 1
            path = c.get(f"/v1/sessions/{kept}/path")
            assert path.status_code == 200 and path.json()["path"][-1] == [39, 29]
            assert c.delete(f"/v1/sessions/{dropped}").status_code == 204
            assert c.get(f"/v1/sessions/{dropped}").status_code == 404
            with c.websocket_connect(f"/v1/sessions/{kept}/stream") as ws:
                assert ws.receive_json()["type"] == "state"
                ws.send_json({"type": "step", "id": 1})
                err = ws.receive_json()
                assert (err["type"], err["code"], err["id"]) == ("error", "StoreFull", 1)
        finally:
            r.config_set("maxmemory", 0)
        step = c.post(f"/v1/sessions/{kept}/step", json={})
        assert step.status_code == 200 and step.json()["version"] == 2  # nothing half-done
        assert c.post("/v1/sessions", json=body).status_code == 201


def test_ping_refuses_a_redis_too_old_for_the_scripts(
    redis_server: RedisServer, monkeypatch: pytest.MonkeyPatch
) -> None:
    async def body() -> None:
        a = make_store(redis_server)
        try:
            await a.ping()  # the real server (7.x) passes
            b = make_store(redis_server)

            async def old_info(section: str) -> dict[str, str]:
                return {"redis_version": "6.2.14"}

            monkeypatch.setattr(b.client, "info", old_info)
            with pytest.raises(StoreUnavailableError, match=r"Redis 6\.2\.14 is too old"):
                await b.ping()
            # So is every call that runs a script (a verification audit: a 500 each).
            with pytest.raises(StoreUnavailableError, match="too old"):
                await b.put_map("t", GridMap.from_rows(ROWS))
            await b.close()
            c = make_store(redis_server)

            async def fork_info(section: str) -> dict[str, str]:
                return {"redis_version": "unknown-fork"}  # not a version: not refused

            monkeypatch.setattr(c.client, "info", fork_info)
            await c.ping()
            await c.close()
        finally:
            await a.close()

    run(body())
