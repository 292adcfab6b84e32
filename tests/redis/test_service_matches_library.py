"""The service is the library behind HTTP: random sessions replayed on a Network beside it.

Each example creates a session on a random map with random parameters, then sends random
obstacle updates (some with a time-to-live), goal moves, steps (with the session's or the
request's iterations per move), path requests and ticks of a fake clock that both sides
read, applies each one to a :class:`planner_core.Network` built from the same inputs, and
compares what comes back.
With the Redis store every request decodes the session's stored state and encodes it
again, so this also checks that nothing a request does is lost or changed on the way.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner_core import GridMap, Network, Params
from planner_core.errors import PlannerError

if TYPE_CHECKING:
    from fastapi.testclient import TestClient

Cell = tuple[int, int]


@st.composite
def sessions(draw: st.DrawFn) -> dict[str, Any]:
    w, h = draw(st.integers(3, 12)), draw(st.integers(3, 10))
    # About a quarter of the cells blocked.
    blocked = draw(st.lists(st.sampled_from([False, False, False, True]),
                            min_size=w * h, max_size=w * h))  # fmt: skip
    rows = ["".join("#" if blocked[y * w + x] else "." for x in range(w)) for y in range(h)]
    free = [(x, y) for y in range(h) for x in range(w) if rows[y][x] == "."]
    if len(free) < 2:
        rows, free = ["." * w] * h, [(x, y) for y in range(h) for x in range(w)]
    start, goal = draw(st.lists(st.sampled_from(free), min_size=2, max_size=2, unique=True))
    params = draw(st.fixed_dictionaries({}, optional={
        "model": st.just("shunting"),
        "safety_margin": st.just(1),
        "safety_mode": st.just("soft"),
        "corner_cutting": st.just(True),
        "move_rule": st.just("weighted"),
        "radius": st.just(2.3),
    }))  # fmt: skip
    cell = st.sampled_from(free)
    oid = st.sampled_from(["a", "b", "c"])
    op = st.one_of(
        # an obstacle with no time-to-live, or one that a tick or two expires
        st.tuples(
            st.just("upsert"),
            oid,
            st.lists(cell, max_size=3),
            st.none() | st.sampled_from([0.5, 1.5]),
        ),  # fmt: skip
        st.tuples(st.just("tick"), st.sampled_from([0.4, 1.0])),
        st.tuples(st.just("remove"), oid),
        st.tuples(st.just("clear")),
        st.tuples(st.just("goal"), cell),
        # moves, and the request's own iterations per move (None: the session's setting)
        st.tuples(st.just("step"), st.integers(1, 3), st.none() | st.integers(0, 4)),
        st.tuples(st.just("path")),
    )
    return {
        "rows": rows,
        "start": start,
        "goal": goal,
        "params": params,
        "iterations_per_step": draw(st.one_of(st.just("converge"), st.integers(1, 6))),
        "ops": draw(st.lists(op, min_size=1, max_size=20)),
    }


class Clock:
    """``time.time`` for the app and the library alike: it moves only on a tick."""

    def __init__(self) -> None:
        self.now = _real_time()

    def __call__(self) -> float:
        return self.now


_real_time = time.time


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> Iterator[Clock]:
    c = Clock()
    monkeypatch.setattr(time, "time", c)
    yield c


def lib_step(net: Network, moves: int, per_step: int | str, now: float) -> dict[str, Any]:
    """What POST step does, on the library: converge (or k iterations) before each move."""
    commands, status = [], None
    for _ in range(moves):
        if per_step == "converge":
            net.expire(now)
            net.converge()
            results = net.advance(1, 0, now=now)
        else:
            results = net.advance(1, int(per_step), now=now)
        commands += [list(r.command) for r in results]
        status = str(results[-1].status)
        if status in ("arrived", "unreachable"):  # as advance(moves) stops
            break
    return {"commands": commands, "status": status, "position": list(net.position or ())}


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(case=sessions())
def test_every_answer_is_the_librarys(
    store_client: TestClient, clock: Clock, case: dict[str, Any]
) -> None:
    client = store_client
    params = case["params"]
    clock.now = _real_time()
    try:
        net = Network(GridMap.from_rows(case["rows"]), case["goal"], case["start"],
                      Params(**params), now=clock.now)  # fmt: skip
    except PlannerError:
        net = None  # parameters the model rejects (a shunting gain too high): a 422 too
    body = {
        "map": {"rows": case["rows"]}, "start": list(case["start"]), "goal": list(case["goal"]),
        "params": {**params, "iterations_per_step": case["iterations_per_step"]},
    }  # fmt: skip
    resp = client.post("/v1/sessions", json=body)
    if net is None:
        assert resp.status_code == 422, resp.text
        return
    assert resp.status_code == 201, resp.text
    sid = resp.json()["id"]
    try:
        for i, op in enumerate(case["ops"]):
            where = f"op {i} {op}"
            if op[0] == "tick":
                clock.now += op[1]
            elif op[0] == "upsert":
                ob = {"id": op[1], "cells": [list(c) for c in op[2]], "ttl_s": op[3]}
                r = client.post(f"/v1/sessions/{sid}/obstacles", json={"upsert": [ob]})
                net.expire(clock.now)
                net.upsert_obstacle(op[1], op[2], op[3], now=clock.now)
                assert r.status_code == 200 and r.json()["obstacles"] == len(net.obstacles), where
            elif op[0] == "remove":
                r = client.post(f"/v1/sessions/{sid}/obstacles", json={"remove": [op[1]]})
                net.expire(clock.now)
                net.remove_obstacle(op[1])
                assert r.status_code == 200 and r.json()["obstacles"] == len(net.obstacles), where
            elif op[0] == "clear":
                r = client.post(f"/v1/sessions/{sid}/obstacles", json={"clear": True})
                net.expire(clock.now)
                net.clear_obstacles()
                assert r.status_code == 200 and r.json()["obstacles"] == 0, where
            elif op[0] == "goal":
                r = client.put(f"/v1/sessions/{sid}/goal", json={"goal": list(op[1])})
                try:
                    net.set_goal(op[1])
                except PlannerError as exc:
                    assert r.status_code == 422 and r.json()["code"] == exc.code, where
                else:
                    assert r.status_code == 200, (where, r.text)
            elif op[0] == "step":
                r = client.post(f"/v1/sessions/{sid}/step",
                                json={"moves": op[1], "iterations": op[2]})  # fmt: skip
                assert r.status_code == 200, (where, r.text)
                got = r.json()
                commands = got["commands"] if op[1] > 1 else [got["command"]]
                per_step = case["iterations_per_step"] if op[2] is None else op[2]
                want = lib_step(net, op[1], per_step, clock.now)
                assert (commands, got["status"], got["position"]) == (
                    want["commands"], want["status"], want["position"]), where  # fmt: skip
            else:
                r = client.get(f"/v1/sessions/{sid}/path")
                net.expire(clock.now)
                net.converge()
                p = net.plan_path(now=clock.now)
                if str(p.status) == "unreachable":
                    assert r.status_code == 422 and r.json()["code"] == "NoValidPath", where
                else:
                    assert r.status_code == 200, (where, r.text)
                    got = r.json()
                    assert got["path"] == [list(c) for c in p.path], where
                    assert got["status"] == str(p.status), where
    finally:
        client.delete(f"/v1/sessions/{sid}")
