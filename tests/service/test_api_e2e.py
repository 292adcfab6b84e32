"""Against a real ``python -m service`` (uvicorn) on 127.0.0.1."""

from __future__ import annotations

import asyncio
import gc
import statistics
import time
from collections.abc import Callable
from typing import Any

import httpx
import pytest
from service_support import SMALL, Server, blocked_cells, scenario

from service.client import ApiError, AsyncPlannerClient, PlannerClient

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("name", ["double_u", "room"])
def test_scenarios_over_http(server: Server, name: str) -> None:
    rows, start, goal, extra = scenario(name)
    blocked = blocked_cells(rows)
    with PlannerClient(server.url) as api:
        m = api.create_map({"rows": rows, "resolution": 0.1})
        s = api.create_session(map_id=m["id"], start=start, goal=goal, params=extra)
        assert s["pose"] is not None
        for _ in range(500):
            out = api.step(s["id"])
            assert tuple(out["command"]) not in blocked
            if out["status"] == "arrived":
                break
        assert out["position"] == goal
        api.delete_session(s["id"])
        api.delete_map(m["id"])


def test_moving_obstacle_crossing_the_path_over_the_stream(server: Server) -> None:
    """A car sweeps up and down across the corridor; the vehicle is never on one of its cells."""
    width, height = 24, 7
    rows = ["." * width] * height
    with PlannerClient(server.url) as api:
        s = api.create_session(map={"rows": rows}, start=[0, 3], goal=[width - 1, 3])
        with api.stream(s["id"]) as st:
            assert st.recv(timeout=10)["type"] == "state"
            position, t, seen_block = [0, 3], 0, False
            while position != [width - 1, 3]:
                t += 1
                assert t < 200, "did not arrive"
                y = abs((t % 12) - 6)  # 0..6..0: the car crosses the vehicle's row
                car = [[11, y], [12, y]]
                st.obstacles(upsert=[{"id": "car", "cells": car}])
                ack = st.recv(timeout=10)
                assert ack["type"] == "ack" and ack["obstacles"] == 1
                st.step()
                cmd = st.recv(timeout=10)
                assert cmd["type"] == "command", cmd
                position = cmd["position"]
                assert position not in car, f"hit the car at t={t}: {position}"
                seen_block = seen_block or (y == 3 and position[0] in (10, 13))
            assert position == [width - 1, 3]


def test_a_stream_message_over_the_body_limit_is_an_error_not_a_close() -> None:
    # Regression (an audit): uvicorn's frame limit was the body limit itself, so it closed
    # the socket (1009) before the stream could answer TooBig.
    with Server({"PLANNER_MAX_BODY_BYTES": "4096"}) as srv, PlannerClient(srv.url) as api:
        s = api.create_session(map={"rows": SMALL}, start=[0, 0], goal=[7, 4])
        with api.stream(s["id"]) as st:
            assert st.recv(timeout=10)["type"] == "state"
            st.obstacles(upsert=[{"id": "x", "cells": [[1, 1]] * 800}])  # ~6.4 kB
            err = st.recv(timeout=10)
            assert err["type"] == "error" and err["code"] == "TooBig", err
            st.step()
            assert st.recv(timeout=10)["type"] == "command"


def test_subscribe_over_the_stream(server: Server) -> None:
    with PlannerClient(server.url) as api:
        s = api.create_session(map={"rows": SMALL}, start=[0, 0], goal=[7, 4])
        with api.stream(s["id"]) as st:
            st.recv(timeout=10)
            st.subscribe(hz=20)
            assert st.recv(timeout=10)["for"] == "subscribe"
            t0 = time.monotonic()
            statuses = []
            while not statuses or statuses[-1] != "arrived":
                msg = st.recv(timeout=10)
                if msg["type"] == "command":
                    statuses.append(msg["status"])
            elapsed = time.monotonic() - t0
            assert elapsed >= (len(statuses) - 1) / 20 * 0.8  # on the server's clock


def test_async_stream(server: Server) -> None:
    async def main() -> None:
        async with AsyncPlannerClient(server.url) as api:
            s = await api.create_session(map={"rows": SMALL}, start=[0, 0], goal=[7, 4])
            st = await api.stream(s["id"])
            async with st:
                assert (await st.recv())["type"] == "state"
                await st.step(moves=20)
                msg = await st.recv()
                assert msg["type"] == "command" and msg["status"] == "arrived"
            # Regression (an audit): stream() was a coroutine, so this raised TypeError.
            async with api.stream(s["id"]) as opened:
                assert (await opened.recv())["type"] == "state"
            assert opened._ws.state.name == "CLOSED"

    asyncio.run(main())


def test_concurrent_updates_all_land(server: Server) -> None:
    async def main() -> None:
        async with AsyncPlannerClient(server.url) as api:
            s = await api.create_session(map={"rows": ["." * 40] * 40}, start=[0, 0], goal=[39, 39])
            n = 40
            outs = await asyncio.gather(
                *[
                    api.update_obstacles(s["id"], upsert=[{"id": f"o{i}", "cells": [[i, 20]]}])
                    for i in range(n)
                ]
            )
            assert sorted(o["version"] for o in outs) == list(range(2, n + 2))
            state = await api.get_session(s["id"])
            assert state["obstacles"] == n and state["version"] == n + 1

            # With If-Match on the same version exactly one wins.
            v = state["version"]
            results = await asyncio.gather(
                *[api.update_obstacles(s["id"], remove=[f"o{i}"], if_match=v) for i in range(10)],
                return_exceptions=True,
            )
            wins = [r for r in results if not isinstance(r, BaseException)]
            conflicts = [r for r in results if isinstance(r, ApiError)]
            assert len(wins) == 1 and len(conflicts) == 9
            assert {c.code for c in conflicts} == {"VersionConflict"}

    asyncio.run(main())


def serpentine(n: int) -> list[str]:
    rows = []
    for y in range(n):
        if y % 4 == 1:
            rows.append("." + "#" * (n - 1))
        elif y % 4 == 3:
            rows.append("#" * (n - 1) + ".")
        else:
            rows.append("." * n)
    return rows


@pytest.fixture(scope="module")
def tight_server() -> Server:
    with Server({"PLANNER_REQUEST_TIME_BUDGET_S": "0.5", "PLANNER_MAX_CELLS": "5000000"}) as srv:
        yield srv  # type: ignore[misc]


@pytest.fixture
def tighter_server() -> Server:
    # Warm, the whole 2000² serpentine converges in ~0.3 s here: two requests of 0.5 s could
    # finish it (this test then failed). Two of 0.05 s do ~7% of its cell updates.
    with Server({"PLANNER_REQUEST_TIME_BUDGET_S": "0.05", "PLANNER_MAX_CELLS": "5000000"}) as srv:
        yield srv  # type: ignore[misc]


def test_time_budget_returns_unconverged(tighter_server: Server) -> None:
    with PlannerClient(tighter_server.url, timeout=120) as api:
        n = 2000
        s = api.create_session(map={"rows": serpentine(n)}, start=[n - 1, n - 1], goal=[0, 0])
        t0 = time.monotonic()
        out = api.step(s["id"])
        elapsed = time.monotonic() - t0
        assert out["converged"] is False and out["position"] == [n - 1, n - 1]
        assert elapsed < 15  # the solver checks its budget once per chunk
        path = api.path(s["id"])
        # The ordered pass always completes (the kernel since def97ac), so the rollout may
        # already reach the goal on the unconverged landscape; it never claims convergence.
        assert path["converged"] is False and path["status"] in ("waiting", "arrived")
        if path["status"] == "arrived":
            assert path["path"][0] == [n - 1, n - 1] and path["path"][-1] == [0, 0]


# The remaining stall is numpy 2.4's hash-based np.unique (planner_core/network.py,
# Network._take_pending and _with_neighbours): ~1.6 s on 2M seeds, holding the GIL for up to
# ~0.5 s at a time. With a sort-based unique the worst small request measured 22-85 ms.
def test_big_session_does_not_stall_small_ones(tight_server: Server) -> None:
    n = 2000
    with PlannerClient(tight_server.url, timeout=120) as api:
        big = api.create_session(map={"rows": serpentine(n)}, start=[n - 1, n - 1], goal=[0, 0])
        small = api.create_session(map={"rows": SMALL}, start=[0, 0], goal=[7, 4])
        api.step(small["id"])  # warm

    async def main() -> list[float]:
        async with httpx.AsyncClient(base_url=tight_server.url, timeout=120) as c:
            waits = []
            # Two heavy steps: the second resumes from ~2M pending cells (the stalling case).
            for _ in range(2):
                heavy = asyncio.create_task(
                    c.post(f"/v1/sessions/{big['id']}/step", json={"moves": 3})
                )
                await asyncio.sleep(0.05)
                while not heavy.done():
                    t0 = time.monotonic()
                    r = await c.get(f"/v1/sessions/{small['id']}")
                    assert r.status_code == 200
                    waits.append(time.monotonic() - t0)
                await heavy
            return waits

    assert _second_worst(_without_gc(lambda: asyncio.run(main()))) < 0.25


def _without_gc(run: Callable[[], Any]) -> Any:
    """Run the polling client without Python's cyclic GC: late in the full suite this test
    process holds millions of objects, and one full collection paused the client itself for
    0.2-0.3 s, which the waits measured as if the server had stalled."""
    gc.collect()
    gc.disable()
    try:
        return run()
    finally:
        gc.enable()


def _second_worst(waits: list[float]) -> float:
    """A stall holds up a small request in each of the two heavy ones; one slow wait alone
    is this shared host's scheduling (seen once: 0.24 s among 296 polls)."""
    assert len(waits) >= 2, waits
    return sorted(waits)[-2]


# Encoding a 2000x2000 landscape takes ~0.3 s (PNG) to ~2 s (JSON). On the event loop it held
# every other request that long (worst small GET 0.31-0.49 s here, 2 cores); in a worker
# thread, JSON one row at a time, the worst measured 7-66 ms.
@pytest.mark.parametrize("fmt", ["json", "png"])
def test_big_activity_does_not_stall_small_ones(tight_server: Server, fmt: str) -> None:
    n = 2000
    with PlannerClient(tight_server.url, timeout=120) as api:
        big = api.create_session(map={"rows": ["." * n] * n}, start=[n - 1, n - 1], goal=[0, 0])
        api.step(big["id"])  # a finite landscape: the longer JSON
        small = api.create_session(map={"rows": SMALL}, start=[0, 0], goal=[7, 4])
        api.get_session(small["id"])  # warm

    async def main() -> list[float]:
        async with httpx.AsyncClient(base_url=tight_server.url, timeout=120) as c:
            waits = []
            for _ in range(2):
                heavy = asyncio.create_task(
                    c.get(f"/v1/sessions/{big['id']}/activity", params={"format": fmt})
                )
                await asyncio.sleep(0.05)
                while not heavy.done():
                    t0 = time.monotonic()
                    r = await c.get(f"/v1/sessions/{small['id']}")
                    assert r.status_code == 200
                    waits.append(time.monotonic() - t0)
                done = await heavy
                assert done.status_code == 200
                if fmt == "json":  # streamed in ~1 MB pieces, not joined into one body
                    assert done.headers.get("transfer-encoding") == "chunked"
                    assert "content-length" not in done.headers
            return waits

    waits = _without_gc(lambda: asyncio.run(main()))
    # Encoding on the event loop holds every poll for the whole encoding (0.3-2 s): a
    # handful of polls, all slow. When the JSON body was joined into one ~50 MB bytes, one
    # wait per download late in the full suite reached 0.2-0.6 s (3 of 9 CI runs, never
    # alone); it now streams in ~1 MB pieces. The test still bounds the typical wait and
    # the count, not the worst: this machine is shared.
    assert len(waits) >= 20 and statistics.median(waits) < 0.05, (sorted(waits)[-3:], len(waits))
