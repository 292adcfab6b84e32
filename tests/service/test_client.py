"""The fleet client as a user drives it: what it sends, and what it raises."""

from __future__ import annotations

import asyncio
import copy
import pickle
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from fastapi.testclient import TestClient
from service_support import SMALL, Server

from service.client import ApiError, AsyncPlannerClient, PlannerClient


@pytest.mark.parametrize(
    "crafted", ["../maps/{map}", "x/../../maps/{map}", "..", ".", "{map}?x=1", "{map}#y"]
)
def test_an_id_is_one_path_segment(api: PlannerClient, crafted: str) -> None:
    # Regression (an audit): ids went into URLs unescaped, so deleting the session
    # "../maps/<id>" deleted the map, and get_session("x/../../../healthz") was /healthz.
    m = api.create_map({"rows": SMALL})
    sid = crafted.format(map=m["id"])
    for call in (api.get_session, api.delete_session, api.path):
        with pytest.raises(ApiError) as err:
            call(sid)
        # A "/" in the id matches no route (NotFound), and no other resource either.
        assert err.value.code in {"SessionNotFound", "NotFound"}, err.value
        assert "/v1/sessions/" in err.value.detail or err.value.code == "SessionNotFound"
    with pytest.raises(ApiError) as err:
        api.get_map(crafted.format(map="") or "..")
    assert err.value.status == 404
    assert api.get_map(m["id"])["id"] == m["id"]


@pytest.mark.parametrize(
    ("start", "loc"),
    [([0.7, 0], ["body", "start", 0]), ([True, 0], ["body", "start", 0]),
     (["0", 0], ["body", "start", 0]), ([0, 0, 5], ["body", "start"])],
)  # fmt: skip
def test_a_cell_reaches_the_server_as_given(api: PlannerClient, start: list, loc: list) -> None:
    # Regression (an audit): the client ran int() on each coordinate, so 0.7 became 0,
    # True 1 and "0" 0, and a third coordinate was dropped; the server refuses them all.
    with pytest.raises(ApiError) as err:
        api.create_session(map={"rows": SMALL}, start=start, goal=[7, 4])
    assert err.value.code == "ValidationError"
    assert err.value.problem["errors"][0]["loc"] == loc


def test_numpy_cells_are_sent_as_numbers(api: PlannerClient) -> None:
    s = api.create_session(
        map={"rows": SMALL}, start=np.array([0, 0]), goal=(np.int32(7), np.float32(4.0))
    )
    assert s["goal"] == [7, 4]
    assert api.set_goal(s["id"], np.array([6, 4], dtype=np.uint8))["goal"] == [6, 4]
    with pytest.raises(ApiError) as err:  # a numpy bool is refused by the server, by name
        api.set_goal(s["id"], [np.bool_(True), 4])
    assert err.value.problem["errors"][0]["loc"] == ["body", "goal", 0]


def test_numpy_numbers_in_obstacles_are_sent_as_numbers(api: PlannerClient) -> None:
    # A verification: json could not write np.int64 in an upsert's cells.
    s = api.create_session(map={"rows": SMALL}, start=[0, 0], goal=[7, 4])
    upsert = [{"id": "car", "cells": np.array([[3, 0], [3, 1]]), "ttl_s": np.float32(5)}]
    out = api.update_obstacles(s["id"], upsert=upsert)
    assert out["obstacles"] == 1


def test_an_error_pickles_and_copies() -> None:
    # A verification: ApiError(status, problem) could not be rebuilt from its args.
    err = ApiError(429, {"code": "RateLimited", "detail": "slow down"}, {"Retry-After": "2"})
    for again in (pickle.loads(pickle.dumps(err)), copy.copy(err), copy.deepcopy(err)):
        assert (again.status, again.code, again.retry_after) == (429, "RateLimited", 2.0)
        assert str(again) == str(err)


def test_an_error_keeps_its_headers_and_retry_after(
    make_client: Callable[..., TestClient],
) -> None:
    api = PlannerClient(client=make_client(rate_limit_per_s=0.5, rate_limit_burst=1))
    api.create_map({"rows": SMALL})
    with pytest.raises(ApiError) as err:
        api.create_map({"rows": SMALL})
    assert (err.value.status, err.value.code) == (429, "RateLimited")
    assert err.value.retry_after is not None and err.value.retry_after > 0
    assert err.value.headers["content-type"] == "application/problem+json"
    with pytest.raises(ApiError) as other:
        PlannerClient(client=make_client()).get_session("nope")
    assert other.value.retry_after is None


@pytest.fixture(scope="module")
def server() -> Iterator[Server]:
    with Server({"PLANNER_MAX_SESSIONS": "50"}) as srv:
        yield srv


def test_stream_helpers_carry_an_id_and_a_version(server: Server) -> None:
    with PlannerClient(server.url) as api:
        s = api.create_session(map={"rows": SMALL}, start=[0, 0], goal=[7, 4])
        with api.stream(s["id"]) as ws:
            assert ws.recv(timeout=10)["type"] == "state"
            ws.step(1, id="a")
            reply = ws.recv(timeout=10)
            assert (reply["type"], reply["id"]) == ("command", "a")
            ws.goal([6, 4], id=7, version=reply["version"] + 5)
            err = ws.recv(timeout=10)
            assert (err["type"], err["id"], err["code"]) == ("error", 7, "VersionConflict")
            for call, kind in ((ws.path, "path"), (ws.state, "state")):
                call(id=kind)
                got = ws.recv(timeout=10)
                assert (got["type"], got["id"]) == (kind, kind)
            car = [{"id": "car", "cells": [[np.int64(3), np.int32(0)]]}]  # numpy, as HTTP
            ws.obstacles(car, id=9, version=reply["version"])
            ack = ws.recv(timeout=10)
            assert (ack["type"], ack["id"]) == ("ack", 9), ack
            with pytest.raises(TimeoutError):
                ws.recv(timeout=0.2)


def test_async_recv_takes_a_timeout(server: Server) -> None:
    async def main() -> None:
        async with AsyncPlannerClient(server.url) as api:
            s = await api.create_session(map={"rows": SMALL}, start=[0, 0], goal=[7, 4])
            async with api.stream(s["id"]) as ws:
                assert (await ws.recv(timeout=10))["type"] == "state"
                await ws.step(1, id=1)
                assert (await ws.recv(timeout=10))["id"] == 1
                with pytest.raises(TimeoutError):
                    await ws.recv(timeout=0.2)

    asyncio.run(main())
