"""The in-memory store's own guarantees, below the HTTP layer."""

from __future__ import annotations

import asyncio
import threading

import pytest

from planner_core import GridMap, Network
from service.errors import SessionNotFound
from service.store import MemoryStore, SessionState


async def _store() -> MemoryStore:
    store = MemoryStore(max_sessions=10, max_maps=10, session_ttl_s=60)
    grid = GridMap.from_rows(["...."])
    rec = await store.put_map("t", grid)
    await store.add_session(SessionState("s1", "t", rec.id, Network(grid, (3, 0), (0, 0)), None))
    return store


def _seen(st: SessionState) -> tuple[str, int]:
    return st.status, st.version


def test_a_change_whose_caller_is_cancelled_is_still_counted() -> None:
    # Regression (an audit): a stream that stopped its ticker mid-step cancelled the
    # caller, and the store put the version back although the worker thread went on to
    # move the vehicle: two states shared one version, and no stream was told.
    async def body() -> None:
        store = await _store()
        events = store.subscribe("t", "s1")
        first = asyncio.ensure_future(anext(events))
        await asyncio.sleep(0.01)  # subscribed
        started, release = threading.Event(), threading.Event()

        def move(st: SessionState) -> None:
            started.set()
            release.wait(5)
            st.status = "moving"

        task = asyncio.create_task(store.mutate("t", "s1", move, event="step"))
        await asyncio.to_thread(started.wait, 5)
        task.cancel()
        await asyncio.sleep(0.05)
        release.set()
        with pytest.raises(asyncio.CancelledError):
            await task
        assert await store.mutate("t", "s1", _seen) == ("moving", 2)
        event = await asyncio.wait_for(first, 5)
        assert (event.kind, event.version) == ("step", 2)
        await events.aclose()

    asyncio.run(body())


def test_a_change_that_raises_keeps_the_version() -> None:
    async def body() -> None:
        store = await _store()

        def fail(st: SessionState) -> None:
            raise ValueError("refused")

        with pytest.raises(ValueError, match="refused"):
            await store.mutate("t", "s1", fail, event="step")
        assert await store.mutate("t", "s1", _seen) == ("waiting", 1)

    asyncio.run(body())


def test_sessions_freed_on_the_way_are_counted_by_the_next_sweep() -> None:
    # Regression (an audit): planner_sessions_expired_total counted only the sweeper's
    # sessions; one found expired by a read, or freed to make room, went uncounted.
    async def body() -> None:
        store = MemoryStore(max_sessions=2, max_maps=10, session_ttl_s=0.05)
        grid = GridMap.from_rows(["...."])
        rec = await store.put_map("t", grid)

        async def add(sid: str) -> None:
            net = Network(grid, (3, 0), (0, 0))
            await store.add_session(SessionState(sid, "t", rec.id, net, None))

        await add("a")
        await add("b")
        await asyncio.sleep(0.1)
        with pytest.raises(SessionNotFound):  # a read finds "a" expired
            await store.mutate("t", "a", lambda st: None)
        await add("c")  # frees "b" to make room
        assert sorted(await store.expire_idle()) == ["a", "b"]
        assert await store.expire_idle() == []  # each is counted once

    asyncio.run(body())
