"""The v1 HTTP API in-process: maps, sessions, obstacles, goal, step, path, activity."""

from __future__ import annotations

import base64
import io
import json
import struct
import time
import zlib
from collections.abc import Callable
from typing import Any

import anyio
import numpy as np
import pytest
from fastapi.testclient import TestClient
from service_support import SMALL

from service.client import ApiError, PlannerClient


def pgm(rows: list[str]) -> bytes:
    """A P5 image, top image row = y = height - 1 (map_server's convention)."""
    h, w = len(rows), len(rows[0])
    pixels = bytes(0 if c == "#" else 254 for row in reversed(rows) for c in row)
    return f"P5\n{w} {h}\n255\n".encode() + pixels


@pytest.mark.parametrize(
    "body",
    [
        {"rows": SMALL, "resolution": 0.5, "origin": [1.0, 2.0]},
        {
            "width": 8,
            "height": 5,
            "resolution": 0.5,
            "origin": [1.0, 2.0, 0.0],
            "obstacles": [[2, 1], [3, 1], [2, 2], [3, 2], [6, 2], [6, 3]],
        },
        {
            "info": {
                "width": 8,
                "height": 5,
                "resolution": 0.5,
                "origin": {"position": {"x": 1.0, "y": 2.0}},
            },
            "data": [100 if c == "#" else 0 for row in SMALL for c in row],
        },
        {
            "image_data": base64.b64encode(pgm(SMALL)).decode(),
            "image": "small.pgm",
            "resolution": 0.5,
            "origin": [1.0, 2.0, 0.0],
        },
    ],
    ids=["rows", "cells", "occupancy", "ros"],
)
def test_map_formats_agree(api: PlannerClient, body: dict[str, object]) -> None:
    m = api.create_map(body)
    assert (m["width"], m["height"], m["resolution"]) == (8, 5, 0.5)
    assert m["origin"][:2] == [1.0, 2.0] and m["blocked_cells"] == 6
    assert api.get_map(m["id"]) == {**m, "sessions": 0}
    s = api.create_session(map_id=m["id"], start=[0, 0], goal=[7, 4])
    assert s["map"] == {"id": m["id"], "width": 8, "height": 5}
    assert s["pose"] == {"x": 1.25, "y": 2.25} and s["goal_pose"] == {"x": 4.75, "y": 4.25}


def test_session_lifecycle(api: PlannerClient) -> None:
    s = api.create_session(map={"rows": SMALL}, start=[0, 0], goal=[7, 4])
    assert s["status"] == "waiting" and s["position"] == [0, 0] and s["goal"] == [7, 4]
    assert s["version"] == 1 and s["pose"] is None
    p = s["params"]
    assert (p["model"], p["gamma"], p["E"], p["beta"]) == ("discrete", 3.0, 200.0, 0.01)
    assert (p["safety_margin"], p["safety_mode"], p["corner_cutting"]) == (0, "hard", False)
    assert p["iterations_per_step"] == "converge"
    assert api.get_session(s["id"])["id"] == s["id"]

    path = api.path(s["id"])
    assert path["status"] in ("moving", "arrived") and path["converged"]
    assert path["path"][0] == [0, 0] and path["path"][-1] == [7, 4]
    assert path["length"] > 0 and path["turns"] >= 0
    assert api.get_session(s["id"])["position"] == [0, 0]  # the path does not move the vehicle

    step = api.step(s["id"])
    assert step["status"] == "moving" and step["command"] == step["position"]
    assert step["position"] == path["path"][1] and step["version"] == 2
    assert "commands" not in step or step["commands"] is None

    many = api.step(s["id"], moves=50)
    assert many["status"] == "arrived" and many["position"] == [7, 4]
    assert many["commands"][-1] == [7, 4] and many["commands"][0] == path["path"][2]
    assert api.get_session(s["id"])["status"] == "arrived"

    api.delete_session(s["id"])
    with pytest.raises(ApiError) as err:
        api.get_session(s["id"])
    assert err.value.code == "SessionNotFound" and err.value.status == 404


def test_inline_map_is_freed_with_its_session(api: PlannerClient) -> None:
    s = api.create_session(map={"rows": SMALL}, start=[0, 0], goal=[7, 4])
    assert api.get_map(s["map"]["id"])["sessions"] == 1
    with pytest.raises(ApiError) as err:
        api.delete_map(s["map"]["id"])
    assert err.value.code == "MapInUse"
    api.delete_session(s["id"])
    with pytest.raises(ApiError):
        api.get_map(s["map"]["id"])


def test_an_inline_map_is_not_shared_with_another_session(api: PlannerClient) -> None:
    # Regression (an audit): a second session created on the first one's inline map lost
    # it when the first was deleted (memory store: the map was gone while in use; Redis:
    # every call on the second answered MapNotFound, its own delete included).
    a = api.create_session(map={"rows": SMALL}, start=[0, 0], goal=[7, 4])
    with pytest.raises(ApiError) as err:
        api.create_session(map_id=a["map"]["id"], start=[0, 0], goal=[7, 4])
    assert err.value.status == 409 and err.value.code == "MapNotShared"
    assert err.value.problem["errors"][0]["loc"] == ["body", "map_id"]
    shared = api.create_map({"rows": SMALL})["id"]
    b = api.create_session(map_id=shared, start=[0, 0], goal=[7, 4])
    api.delete_session(a["id"])
    assert api.path(b["id"])["status"] in ("moving", "arrived")


def test_iterations_per_step_beyond_the_request_limit_is_refused(api: PlannerClient) -> None:
    # Regression (an audit): the session was created, and then every step answered 413.
    with pytest.raises(ApiError) as err:
        api.create_session(
            map={"rows": SMALL}, start=[0, 0], goal=[7, 4],
            params={"iterations_per_step": 2**31 - 1},
        )  # fmt: skip
    assert err.value.status == 422
    assert err.value.problem["errors"][0]["loc"] == ["body", "params", "iterations_per_step"]


def test_obstacles_replace_cells_and_steer(api: PlannerClient) -> None:
    s = api.create_session(map={"rows": ["......"] * 3}, start=[0, 1], goal=[5, 1])
    out = api.update_obstacles(
        s["id"], upsert=[{"id": "car-7", "cells": [[2, 1]]}, {"id": "car-3", "cells": [[4, 0]]}]
    )
    assert out == {"version": 2, "obstacles": 2}
    out = api.update_obstacles(
        s["id"], upsert=[{"id": "car-7", "cells": [[3, 1], [3, 0]]}], remove=["car-3"]
    )
    assert out == {"version": 3, "obstacles": 1}
    path = api.path(s["id"])["path"]
    assert [3, 1] not in path and [3, 0] not in path
    assert api.update_obstacles(s["id"], clear=True)["obstacles"] == 0
    assert [3, 1] in api.path(s["id"])["path"]


def _cell_colour(png: bytes, x: int, y: int) -> tuple[int, ...]:
    """The colour of cell (x, y) in a heat map of 16-pixel cells (one IDAT, filter 0)."""
    w = struct.unpack(">I", png[16:20])[0]
    raw = zlib.decompress(png[41:-12])
    row = raw[(16 * y) * (1 + 3 * w) + 1 :][: 3 * w]
    return tuple(row[3 * 16 * x : 3 * 16 * x + 3])


def test_obstacle_ttl_expires(client: TestClient, api: PlannerClient) -> None:
    s = api.create_session(map={"rows": ["......"] * 3}, start=[0, 1], goal=[5, 1])
    api.update_obstacles(s["id"], upsert=[{"id": "blip", "cells": [[2, 1]], "ttl_s": 0.05}])
    url = f"/v1/sessions/{s['id']}/activity?format=png"
    car = _cell_colour(client.get(url).content, 2, 1)
    time.sleep(0.1)
    # Regression: the session counted the obstacle until a step or path expired it, and
    # the heat map drew it until then (an audit).
    assert api.get_session(s["id"])["obstacles"] == 0
    assert _cell_colour(client.get(url).content, 2, 1) != car
    assert [2, 1] in api.path(s["id"])["path"]
    assert api.get_session(s["id"])["obstacles"] == 0
    # The acknowledgement counts as the session does (an audit: it counted a TTL below the
    # clock's resolution, expired at once, that GET did not).
    ack = api.update_obstacles(s["id"], upsert=[{"id": "gone", "cells": [[2, 1]], "ttl_s": 1e-9}])
    assert ack["obstacles"] == api.get_session(s["id"])["obstacles"] == 0


def test_moving_goal(api: PlannerClient) -> None:
    s = api.create_session(map={"rows": SMALL}, start=[0, 0], goal=[7, 4])
    api.step(s["id"])
    g = api.set_goal(s["id"], [0, 4])
    assert g["goal"] == [0, 4] and g["version"] == 3
    assert api.step(s["id"], moves=30)["position"] == [0, 4]


def test_a_one_pass_cap_converges_over_requests(api: PlannerClient) -> None:
    # Regression: with max_iterations=1 every converge after the first refined nothing
    # (planner_core counted an ordered pass it did not make), so the session never
    # converged however often it was asked.
    rows = ["." * 24] * 24
    capped = api.create_session(map={"rows": rows}, start=[0, 0], goal=[23, 23],
                                params={"max_iterations": 1})  # fmt: skip
    free = api.create_session(map={"rows": rows}, start=[0, 0], goal=[23, 23])
    paths = [api.path(capped["id"]) for _ in range(12)]
    assert not paths[0]["converged"]
    assert paths[-1]["converged"] and paths[-1]["status"] in ("moving", "arrived")
    assert paths[-1]["path"] == api.path(free["id"])["path"]


def test_move_rule_weighted(api: PlannerClient) -> None:
    # Eq. (5) steps aside to a diagonal neighbour that is a little more active and goes the
    # long way round, over the top row; ranked by w_ij x_j the vehicle keeps to the bottom
    # row, the optimum (the map of the library's test of the same name).
    rows = ["............#.#..", "..#..#....##..#.#", "..#..#.....##....", "..............##."]
    eq5 = api.create_session(map={"rows": rows}, start=[16, 0], goal=[0, 1])
    assert eq5["params"]["move_rule"] == "activity"
    assert api.path(eq5["id"])["length"] == pytest.approx(9 + 7 * 2**0.5)
    s = api.create_session(map={"rows": rows}, start=[16, 0], goal=[0, 1],
                           params={"move_rule": "weighted"})  # fmt: skip
    assert s["params"]["move_rule"] == "weighted"
    path = api.path(s["id"])
    assert path["length"] == pytest.approx(11 + 5 * 2**0.5) and [10, 3] in path["path"]
    assert api.step(s["id"])["position"] == path["path"][1]


def test_real_time_mode(api: PlannerClient) -> None:
    s = api.create_session(
        map={"rows": ["." * 20]}, start=[0, 0], goal=[19, 0], params={"iterations_per_step": 1}
    )
    assert s["params"]["iterations_per_step"] == 1
    first = api.step(s["id"])
    assert first["status"] == "waiting" and first["position"] == [0, 0]  # no activity yet
    assert first["iteration"] == 1
    moves = [api.step(s["id"]) for _ in range(60)]
    assert moves[-1]["status"] == "arrived"
    xs = [m["position"][0] for m in moves]
    assert xs == sorted(xs)


def test_real_time_mode_says_when_the_goal_is_out_of_reach(api: PlannerClient) -> None:
    # Before session 20 the vehicle went on climbing the old goal's decaying landscape.
    rows = ["..........", "..........", "......####", "......#...", "......#..."]
    s = api.create_session(
        map={"rows": rows}, start=[5, 4], goal=[0, 0], params={"iterations_per_step": 3}
    )
    assert "arrived" in [api.step(s["id"])["status"] for _ in range(30)]
    api.set_goal(s["id"], [8, 4])  # walled off
    out = api.step(s["id"])
    assert (out["status"], out["position"]) == ("unreachable", [0, 0])
    api.set_goal(s["id"], [9, 0])
    statuses = [api.step(s["id"])["status"] for _ in range(40)]
    assert "unreachable" not in statuses and statuses[-1] == "arrived"


@pytest.mark.parametrize("params", [{}, {"iterations_per_step": 3}])
def test_a_step_of_many_moves_stops_at_unreachable(
    api: PlannerClient, params: dict[str, int]
) -> None:
    # As Network.advance does: before session 21 the service went on running the model for
    # every move asked for, and answered the same cell over and over.
    walled = {"rows": ["..#..", "..#..", "..#.."]}
    s = api.create_session(map=walled, start=[0, 0], goal=[4, 2], params=params)
    api.step(s["id"])
    before = api.step(s["id"])
    assert before["status"] == "unreachable"
    out = api.step(s["id"], moves=50)
    assert (out["status"], out["commands"]) == ("unreachable", [[0, 0]])
    assert out["iteration"] - before["iteration"] <= params.get("iterations_per_step", 0)


def test_activity_encodings(client: TestClient, api: PlannerClient) -> None:
    s = api.create_session(map={"rows": SMALL}, start=[0, 0], goal=[7, 4])
    api.path(s["id"])
    a = api.activity(s["id"])
    assert (a["encoding"], a["width"], a["height"]) == ("log", 8, 5)
    assert a["data"][4][7] == pytest.approx(0.0, abs=1e-9)  # log(1) at the goal
    assert a["data"][1][2] is None  # obstacles are -inf
    arr = np.load(io.BytesIO(api.activity(s["id"], "npy")))
    assert arr.shape == (5, 8) and np.isneginf(arr[1, 2])
    png = client.get(f"/v1/sessions/{s['id']}/activity", params={"format": "png"})
    assert png.headers["content-type"] == "image/png"
    data = png.content
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = struct.unpack(">II", data[16:24])
    assert (w, h) == (8 * 16, 5 * 16)
    assert zlib.decompress(data[41:-12])  # IDAT is the single data chunk


def test_json_activity_streams_without_content_length(client: TestClient) -> None:
    n = 300  # 174 rows per ~1 MB piece: two pieces
    sid = client.post(
        "/v1/sessions", json={"map": {"rows": ["." * n] * n}, "start": [0, 0], "goal": [n - 1, 0]}
    ).json()["id"]
    client.get(f"/v1/sessions/{sid}/path")
    with client.stream("GET", f"/v1/sessions/{sid}/activity") as resp:
        assert resp.status_code == 200
        assert resp.headers["content-type"] == "application/json"
        assert "content-length" not in resp.headers
        body = json.loads(resp.read())
    npy = np.load(io.BytesIO(client.get(f"/v1/sessions/{sid}/activity?format=npy").content))
    data = np.array([[-np.inf if v is None else v for v in row] for row in body["data"]])
    assert body["width"] == body["height"] == n
    assert np.array_equal(data, npy)


def test_health_and_metrics(client: TestClient, api: PlannerClient) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}
    assert client.get("/readyz").json() == {"status": "ok"}
    s = api.create_session(map={"rows": SMALL}, start=[0, 0], goal=[7, 4])
    api.step(s["id"])
    text = client.get("/metrics").text
    assert "planner_sessions 1" in text
    assert (
        'planner_http_requests_total{method="POST",route="/v1/sessions/{session_id}/step",'
        'status="200"} 1' in text
    )
    assert "planner_convergence_seconds_count 1" in text
    iterations = next(
        line for line in text.splitlines() if line.startswith("planner_iterations_total")
    )
    assert int(iterations.split()[1]) > 0
    # Regression (an audit): each made-up method added ~17 series, before any key check.
    lines = len(client.get("/metrics").text.splitlines())
    for i in range(50):
        assert client.request(f"M{i:05d}", "/healthz").status_code == 405
    text = client.get("/metrics").text
    assert len(text.splitlines()) <= lines + 40  # one "other" method's series, not 50
    assert 'method="other",route="/healthz",status="405"} 50' in text


def test_a_step_with_many_iterations_keeps_to_the_request_budget(
    make_client: Callable[..., TestClient],
) -> None:
    # Regression (an audit): a step with `iterations` was not given the request's time
    # budget, so {"moves": 1, "iterations": 2000} on a large shunting map held its session
    # locked (and a core busy) for minutes. It now answers unconverged once it is spent.
    c = make_client(request_time_budget_s=0.3)
    body = {"map": {"rows": ["." * 400] * 400}, "start": [0, 0], "goal": [399, 399],
            "params": {"model": "shunting"}}  # fmt: skip
    sid = c.post("/v1/sessions", json=body).json()["id"]
    c.post(f"/v1/sessions/{sid}/step", json={"moves": 1, "iterations": 1})  # compiled
    t0 = time.perf_counter()
    resp = c.post(f"/v1/sessions/{sid}/step", json={"moves": 1, "iterations": 1_000_000})
    seconds = time.perf_counter() - t0
    assert resp.status_code == 200 and resp.json()["converged"] is False
    assert 1 < resp.json()["iteration"] < 1_000_000
    assert seconds < 5.0  # 0.3 s of iterating, and the rest of the request


def test_the_request_budget_counts_the_wait_for_the_store(
    make_client: Callable[..., TestClient],
) -> None:
    # Regression (an audit): the budget started when the store ran the change, so a step
    # retried after its replica lost the session's lock answered after twice the budget.
    c = make_client(request_time_budget_s=0.2)
    body = {"map": {"rows": ["." * 300] * 300}, "start": [0, 0], "goal": [299, 299]}
    sid = c.post("/v1/sessions", json=body).json()["id"]
    store = c.app.state.planner.store  # type: ignore[attr-defined]
    mutate = store.mutate

    async def slow(*args: Any, **kwargs: Any) -> Any:
        await anyio.sleep(0.3)  # the lock's wait, or a retry, spends the whole budget
        return await mutate(*args, **kwargs)

    store.mutate = slow
    step = c.post(f"/v1/sessions/{sid}/step", json={}).json()
    path = c.get(f"/v1/sessions/{sid}/path").json()
    assert step["converged"] is False and step["status"] == "waiting"
    assert path["converged"] is False
    store.mutate = mutate
    assert c.post(f"/v1/sessions/{sid}/step", json={}).json()["converged"] is True
