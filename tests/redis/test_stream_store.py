"""The stream against each store: what it does when a change races its opening or the
store goes away (in-process app, the memory store and a redis-server of its own)."""

from __future__ import annotations

import asyncio
import logging
import time
from typing import Any

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from service import schemas as s
from service.errors import SessionNotFound, StoreUnavailable
from service.sessions import Planner
from service.store import cancel_and_wait

ROWS = ["........", "..##....", "..##..#.", "......#.", "........"]


def new_session(client: TestClient) -> str:
    r = client.post("/v1/sessions", json={"map": {"rows": ROWS}, "start": [0, 0], "goal": [7, 4]})
    assert r.status_code == 201, r.text
    sid: str = r.json()["id"]
    return sid


def planner_of(client: TestClient) -> Planner:
    p: Planner = client.app.state.planner  # type: ignore[attr-defined]
    return p


def test_a_change_made_as_the_stream_opens_is_pushed(
    store_client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Regression (an audit): a change committed on another replica between the stream's
    # first read and its SUBSCRIBE was never pushed, in 8 of 40 trials.
    sid = new_session(store_client)
    planner = planner_of(store_client)
    real = planner.get_session
    raced = False

    async def read_then_race(tenant: str, session_id: str) -> s.SessionOut:
        nonlocal raced
        out = await real(tenant, session_id)
        if not raced:  # the stream's first read; "another replica" changes the session
            raced = True
            body = s.ObstacleUpdate(upsert=[s.ObstacleUpsert(id="car", cells=[[4, 0]])])
            await planner.update_obstacles(tenant, session_id, body, None, "elsewhere")
        return out

    monkeypatch.setattr(planner, "get_session", read_then_race)
    with store_client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        first = ws.receive_json()
        assert first["type"] == "state" and first["version"] == 1, first
        pushed = ws.receive_json()
        assert pushed["type"] == "state" and pushed["version"] == 2, pushed
        assert pushed["obstacles"] == 1


def test_a_store_away_at_the_handshake_is_an_error_then_close(
    store_client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Regression (an audit): the stream's first read raised StoreUnavailable into FastAPI's
    # handler, which read request.method off a WebSocket: a traceback and a dropped socket.
    sid = new_session(store_client)

    async def away(*_: Any) -> s.SessionOut:
        raise StoreUnavailable("session store unreachable (load)")

    monkeypatch.setattr(planner_of(store_client), "get_session", away)
    with store_client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        err = ws.receive_json()
        assert err["type"] == "error" and err["code"] == "StoreUnavailable", err
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_json()
    assert closed.value.code == 1013


def test_a_push_waits_for_a_store_that_is_briefly_away(
    store_client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Regression (an audit): a StoreUnavailable while reading the state to push ended the
    # watcher; the socket stayed open and never pushed again.
    sid = new_session(store_client)
    planner = planner_of(store_client)
    real = planner.get_session
    calls = 0

    async def flaky(tenant: str, session_id: str) -> s.SessionOut:
        nonlocal calls
        calls += 1
        if calls in (2, 3):  # the first push's reads
            raise StoreUnavailable("session store unreachable (load)")
        return await real(tenant, session_id)

    monkeypatch.setattr(planner, "get_session", flaky)
    with store_client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        assert ws.receive_json()["version"] == 1
        for n in (1, 2):
            r = store_client.post(
                f"/v1/sessions/{sid}/obstacles",
                json={"upsert": [{"id": f"car{n}", "cells": [[4, 0]]}]},
            )
            assert r.status_code == 200
            pushed = ws.receive_json()
            assert pushed["type"] == "state" and pushed["obstacles"] == n, pushed


def test_an_outage_is_logged_without_a_traceback(
    store_client: TestClient, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    # An audit: every expected 503 was logged as "unhandled error" with a traceback.
    sid = new_session(store_client)

    async def away(*_: Any) -> s.SessionOut:
        raise StoreUnavailable("session store unreachable (load)") from ConnectionError("gone")

    monkeypatch.setattr(planner_of(store_client), "get_session", away)
    with caplog.at_level(logging.WARNING, logger="service"):
        r = store_client.get(f"/v1/sessions/{sid}")
    assert r.status_code == 503 and r.json()["code"] == "StoreUnavailable"
    records = [rec for rec in caplog.records if "StoreUnavailable on" in rec.getMessage()]
    assert records and records[0].levelno == logging.WARNING and records[0].exc_info is None
    assert "gone" in records[0].getMessage()


def test_a_ticker_whose_steps_overrun_leaves_the_lock_free_between_them(
    store_client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Regression (an audit): steps longer than the period were taken back to back, and
    # updates from another replica waited up to 30 s for the lock, then got a 503.
    sid = new_session(store_client)
    planner = planner_of(store_client)
    real, spans = planner.step, []

    async def slow_step(*args: Any, **kw: Any) -> s.StepOut:
        t = time.monotonic()
        await asyncio.sleep(0.03)
        out = await real(*args, **kw)
        spans.append((t, time.monotonic()))
        return out

    monkeypatch.setattr(planner, "step", slow_step)
    with store_client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        ws.receive_json()
        ws.send_json({"type": "subscribe", "hz": 100})
        assert ws.receive_json()["type"] == "ack"
        while ws.receive_json().get("status") != "arrived":
            pass
    gaps = [b[0] - a[1] for a, b in zip(spans, spans[1:], strict=False)]
    assert len(gaps) >= 5 and min(gaps) >= 0.004, gaps  # a rest of half the 10 ms period


def test_a_step_with_nothing_to_do_takes_no_version(store_client: TestClient) -> None:
    # Regression (an audit): a subscribed ticker on an unreachable goal stepped 32 times in
    # 1.5 s and moved the version to 32, so every If-Match from other clients failed.
    c = store_client
    walled = {"map": {"rows": ["..#.."]}, "start": [0, 0], "goal": [4, 0]}
    sid = c.post("/v1/sessions", json=walled).json()["id"]
    first = c.post(f"/v1/sessions/{sid}/step", json={})
    assert first.json()["status"] == "unreachable"
    version = first.json()["version"]
    for _ in range(3):
        again = c.post(f"/v1/sessions/{sid}/step", json={}, headers={"If-Match": str(version)})
        assert again.status_code == 200 and again.json()["version"] == version, again.json()
        assert again.headers["etag"] == f'"{version}"'
    with c.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        ws.receive_json()
        ws.send_json({"type": "subscribe", "hz": 100, "id": "t"})
        assert ws.receive_json()["type"] == "ack"
        for _ in range(5):
            tick = ws.receive_json()
            assert tick["status"] == "unreachable" and tick["version"] == version, tick
        ws.send_json({"type": "unsubscribe", "id": "u"})
        while (msg := ws.receive_json())["id"] != "u":  # ticks sent before it arrived
            assert msg["type"] == "command"
        ws.send_json({"type": "state", "id": "s"})
        assert ws.receive_json()["id"] == "s"  # no tick after the unsubscribe's ack
    # A change is still one: clearing the wall's neighbour moves the version on.
    moved = c.post(
        f"/v1/sessions/{sid}/obstacles", json={"upsert": [{"id": "a", "cells": [[1, 0]]}]}
    )
    assert moved.json()["version"] == version + 1
    # An arrived vehicle's steps are no change either.
    sid = c.post(
        "/v1/sessions", json={"map": {"rows": ["..."]}, "start": [0, 0], "goal": [2, 0]}
    ).json()["id"]
    v = c.post(f"/v1/sessions/{sid}/step", json={"moves": 5}).json()
    assert v["status"] == "arrived"
    assert c.post(f"/v1/sessions/{sid}/step", json={}).json()["version"] == v["version"]


def test_an_unsubscribe_lets_the_step_in_flight_finish_and_tell(
    store_client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Regression (an audit): unsubscribe cancelled the ticker mid-step; the step was still
    # stored (and published under the stream's own origin, which the stream skips), so the
    # session went one move past what the client was told. In 2 of 30 Redis trials the
    # cancellation was swallowed instead, and the ticker never stopped.
    sid = new_session(store_client)
    planner = planner_of(store_client)
    real, started = planner.step, []

    async def slow_step(*args: Any, **kw: Any) -> s.StepOut:
        started.append(time.monotonic())
        await asyncio.sleep(0.05)
        return await real(*args, **kw)

    monkeypatch.setattr(planner, "step", slow_step)
    with store_client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        ws.receive_json()
        ws.send_json({"type": "subscribe", "hz": 5, "id": "t"})
        assert ws.receive_json()["type"] == "ack"
        time.sleep(0.02)  # the first step is in flight
        ws.send_json({"type": "unsubscribe", "id": "u"})
        told = []
        while (msg := ws.receive_json())["id"] != "u":
            told.append(msg)
        assert told and told[-1]["type"] == "command"
        time.sleep(0.3)  # a ticker still running at 5 Hz would step again meanwhile
        ws.send_json({"type": "state", "id": "s"})
        state = ws.receive_json()
    assert state["id"] == "s" and state["version"] == told[-1]["version"], (state, told)
    assert len(started) == len(told)


def test_a_push_that_showed_a_later_version_is_not_repeated(
    store_client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Regression (an audit): 23% of pushes repeated a version: the push for an event read
    # the newer state, and the newer state's own event pushed it again.
    sid = new_session(store_client)
    planner = planner_of(store_client)
    real, reads = planner.get_session, 0

    async def read_late(tenant: str, session_id: str) -> s.SessionOut:
        nonlocal reads
        reads += 1
        if reads == 2:  # the first push's read: another change lands first
            body = s.ObstacleUpdate(upsert=[s.ObstacleUpsert(id="b", cells=[[5, 0]])])
            await planner.update_obstacles(tenant, session_id, body, None, "elsewhere")
        return await real(tenant, session_id)

    monkeypatch.setattr(planner, "get_session", read_late)
    with store_client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        assert ws.receive_json()["version"] == 1
        pushed = []
        # One change at a time, each push awaited: with both posted first, the first push
        # could read past both and the test waited for a second push for ever (it hung
        # in a CI run).
        for n, cell in ((1, [4, 0]), (2, [6, 0])):
            r = store_client.post(
                f"/v1/sessions/{sid}/obstacles",
                json={"upsert": [{"id": f"car{n}", "cells": [cell]}]},
            )
            assert r.status_code == 200
            pushed.append(ws.receive_json()["version"])
        ws.send_json({"type": "state", "id": "s"})
        while (msg := ws.receive_json()).get("id") != "s":
            pushed.append(msg["version"])
    assert pushed == [3, 4], pushed


def test_a_session_deleted_before_the_subscription_closes_the_stream(
    store_client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Regression (an audit): the subscription's own "not found" ended the watcher quietly;
    # the socket stayed open and silent (5 of 40 trials on Redis).
    sid = new_session(store_client)
    store = planner_of(store_client).store

    async def gone(*_: Any, **__: Any) -> Any:
        raise SessionNotFound(f"session {sid!r} does not exist (or has expired)")
        yield  # an async generator, as subscribe is

    monkeypatch.setattr(store, "subscribe", gone)
    with store_client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        assert ws.receive_json()["type"] == "state"
        err = ws.receive_json()
        assert err["type"] == "error" and err["code"] == "SessionNotFound", err
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_json()
    assert closed.value.code == 4404


def test_cancel_and_wait_lets_the_callers_own_cancellation_through() -> None:
    # The pattern the audit found swallowing a ticker's cancellation: suppressing the
    # CancelledError of 'await task' also suppresses the caller's.
    async def main() -> bool:
        async def slow_to_stop() -> None:
            try:
                await asyncio.sleep(10)
            finally:
                await asyncio.sleep(0.05)  # cleanup that takes a while (a lock release)

        async def caller() -> None:
            inner = asyncio.create_task(slow_to_stop())
            await asyncio.sleep(0)
            await cancel_and_wait(inner)
            await asyncio.sleep(10)  # must not be reached once the caller is cancelled

        outer = asyncio.create_task(caller())
        await asyncio.sleep(0.01)
        outer.cancel()  # while it waits for the inner task's cleanup
        done, _ = await asyncio.wait([outer], timeout=1)
        return bool(done) and outer.cancelled()

    assert asyncio.run(main())


def test_a_client_gone_before_its_first_state_leaves_no_subscription(
    store_client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Regression (an audit): a stream reset right after its handshake raised on its first
    # send, before the block that stops the watcher: 200 such streams left 200 channels
    # subscribed and 200 watchers polling Redis for as long as their sessions lived.
    from service.routes import stream as stream_module

    sid = new_session(store_client)
    store = planner_of(store_client).store

    async def gone(self: Any, kind: str, *_: Any, **__: Any) -> None:
        raise WebSocketDisconnect(1006)

    monkeypatch.setattr(stream_module._Stream, "send", gone)
    with store_client.websocket_connect(f"/v1/sessions/{sid}/stream"):
        pass
    subscribers = getattr(store, "_subs", None)
    if subscribers is None:
        subscribers = store._hub.queues  # type: ignore[attr-defined]
    deadline = time.monotonic() + 5
    while subscribers and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not subscribers
