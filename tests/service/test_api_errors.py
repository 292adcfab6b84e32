"""Every documented error code, produced by a real bad request."""

from __future__ import annotations

import base64
import gzip
from collections.abc import Callable
from typing import Annotated, Any

import pytest
from fastapi.testclient import TestClient
from hypothesis import given
from hypothesis import strategies as st
from pydantic import ConfigDict, Field, TypeAdapter, ValidationError
from service_support import SMALL

from planner_core.errors import shown
from service import schemas

PROBLEM_KEYS = {"type", "title", "status", "detail", "code"}


def problem(resp: Any, status: int, code: str) -> dict[str, Any]:
    assert resp.status_code == status, resp.text
    assert resp.headers["content-type"].startswith("application/problem+json")
    body: dict[str, Any] = resp.json()
    assert PROBLEM_KEYS <= body.keys()
    assert body["code"] == code and body["status"] == status
    assert body["type"].endswith(code)
    return body


def session(client: TestClient, **overrides: Any) -> Any:
    body = {"map": {"rows": SMALL}, "start": [0, 0], "goal": [7, 4], **overrides}
    return client.post("/v1/sessions", json=body)


@pytest.mark.parametrize(
    ("overrides", "code", "loc"),
    [
        ({"map": {"rows": ["...", ".x."]}}, "InvalidMap", ["body", "map", "rows", 1]),
        ({"map": {"rows": ["....", ".."]}}, "InvalidMap", ["body", "map", "rows", 1]),
        ({"start": [8, 0]}, "StartOutsideMap", ["body", "start"]),
        ({"start": [-1, 0]}, "StartOutsideMap", ["body", "start"]),
        ({"goal": [0, 5]}, "GoalOutsideMap", ["body", "goal"]),
        ({"start": [2, 1]}, "StartOccupied", ["body", "start"]),
        ({"goal": [6, 2]}, "GoalOccupied", ["body", "goal"]),
        ({"params": {"gamma": -1}}, "ValidationError", ["body", "params", "gamma"]),
        ({"params": {"radius": 9}}, "ValidationError", ["body", "params", "radius"]),
        ({"params": {"move_rule": "x"}}, "ValidationError", ["body", "params", "move_rule"]),
        # Regression: a diagonal weight that underflowed to 0 was a 500.
        ({"params": {"gamma": 400}}, "ValidationError", ["body", "params", "gamma"]),
        # Regression (an audit): a metre margin on a map without a resolution was located
        # at body.robot_radius, outside params.
        ({"params": {"robot_radius": 0.3}}, "ValidationError", ["body", "params", "robot_radius"]),
    ],
)
def test_session_input_errors(
    client: TestClient, overrides: dict[str, Any], code: str, loc: list[Any]
) -> None:
    body = problem(session(client, **overrides), 422, code)
    assert body["errors"][0]["loc"] == loc
    assert body["detail"]


@pytest.mark.parametrize(
    ("overrides", "code", "shown"),
    [
        ({"start": "3,4"}, "ValidationError", "'3,4'"),
        ({"params": {"gamma": "3"}}, "ValidationError", "'3'"),
        ({"params": {"safety_margin": 10_001}}, "ValidationError", "10001"),
        ({"params": {"beta": 7.5}}, "ValidationError", "7.5"),
        ({"start": [8, 0]}, "StartOutsideMap", "8, 0"),
        ({"map": {"rows": ["." * 30, "." * 29 + "?"]}}, "InvalidMap", "'?'"),
        ({"map": {"width": 3, "height": 2, "obstacles": [[0, 0], [5, 5]]}}, "InvalidMap", "5, 5"),
    ],
)
def test_errors_name_the_value_that_was_sent(
    client: TestClient, overrides: dict[str, Any], code: str, shown: str
) -> None:
    body = problem(session(client, **overrides), 422, code)
    assert shown in body["errors"][0]["input"], body
    assert shown in body["detail"], body


@pytest.mark.parametrize(
    ("body", "loc", "shown"),
    [
        ({"info": {"width": 2, "height": 1}, "data": [0, 300]},
         ["body", "data", 1], "300"),
        ({"info": {"width": 2, "height": 1}, "data": [0, 101]},
         ["body", "data", 1], "101"),
        ({"width": 0, "height": 3}, ["body", "width"], "0"),
        ({"width": 3.5, "height": 3}, ["body", "width"], "3.5"),
        ({"rows": "...."}, ["body", "rows"], "'....'"),
        ({"image_data": ""}, ["body", "image_data"], "''"),
        ({"colour": "red"}, ["body"], "colour"),
    ],
)  # fmt: skip
def test_a_map_is_checked_as_the_kind_its_keys_say(
    client: TestClient, body: dict[str, Any], loc: list[Any], shown: str
) -> None:
    # Regression (an audit): checked against every kind of map, a bad OccupancyGrid came
    # back with eleven errors, the first "body.RowsMap.rows: Field required".
    problem_ = problem(client.post("/v1/maps", json=body), 422, "ValidationError")
    assert len(problem_["errors"]) == 1 and problem_["errors"][0]["loc"] == loc, problem_
    assert shown in problem_["detail"], problem_


def test_unknown_ids_and_images_name_their_field(client: TestClient) -> None:
    # Regression (an audit): 404s carried no errors[] naming the id, and a bad image
    # named "image", a field the client had not sent, or showed no value at all.
    body = problem(client.get("/v1/sessions/nope"), 404, "SessionNotFound")
    assert body["errors"][0]["loc"] == ["path", "session_id"]
    assert body["errors"][0]["input"] == "'nope'"
    body = problem(client.delete("/v1/maps/nope"), 404, "MapNotFound")
    assert body["errors"][0]["loc"] == ["path", "map_id"]
    body = problem(session(client, map=None, map_id="nope"), 404, "MapNotFound")
    assert body["errors"][0]["loc"] == ["body", "map_id"]
    pgm = base64.b64encode(b"P2\n2 2\n255\n1 2 3\n").decode()
    body = problem(client.post("/v1/maps", json={"image_data": pgm, "resolution": 0.05}), 422,
                   "InvalidMap")  # fmt: skip
    assert body["errors"][0]["loc"] == ["body", "image_data"]
    body = problem(client.post("/v1/maps", json={"image_data": "!!!", "resolution": 1}), 422,
                   "InvalidMap")  # fmt: skip
    assert body["errors"][0]["loc"] == ["body", "image_data"]
    assert "!!!" in body["errors"][0]["input"]


def test_an_echoed_value_is_bounded(client: TestClient) -> None:
    # A whole map sent with one bad key does not come back in its error.
    big = {"rows": ["." * 500] * 400, "colour": "x" * 100_000}
    resp = session(client, map=big, start=[0, 0], goal=[1, 0])
    assert resp.status_code == 422 and len(resp.content) < 5_000


def test_lone_surrogate_in_a_row_is_invalid_map(client: TestClient) -> None:
    # Regression: JSON may escape a lone surrogate, which failed to encode: a 500.
    raw = '{"rows": ["...", ".\\ud800."]}'
    headers = {"content-type": "application/json"}
    body = problem(client.post("/v1/maps", content=raw, headers=headers), 422, "InvalidMap")
    assert body["errors"][0]["loc"] == ["body", "rows", 1]
    assert "unknown character" in body["detail"]


def test_a_pgm_sample_beyond_int64_is_invalid_map(client: TestClient) -> None:
    # Regression: the bulk cast of a 20-digit P2 sample overflowed int64: a 500.
    image = base64.b64encode(b"P2\n2 1\n255\n" + b"9" * 20 + b" 0\n").decode()
    resp = client.post("/v1/maps", json={"image_data": image, "resolution": 0.05})
    body = problem(resp, 422, "InvalidMap")
    assert body["errors"][0]["loc"] == ["body", "image_data"]  # the field the image came in
    assert "exceeds maxval 255" in body["detail"]


def test_a_margin_wider_than_the_map_is_no_valid_path(client: TestClient) -> None:
    # Regression (schemathesis): 1 m at a resolution of 5e-324 m is infinitely many cells,
    # and creating the session was a 500.
    tiny = {"rows": SMALL, "resolution": 5e-324}
    resp = session(client, map=tiny, params={"robot_radius": 1.0})
    assert resp.status_code == 201, resp.text
    problem(client.get(f"/v1/sessions/{resp.json()['id']}/path"), 422, "NoValidPath")


def test_no_valid_path(client: TestClient) -> None:
    walled = {"rows": ["..#..", "..#..", "..#.."]}
    sid = session(client, map=walled, start=[0, 0], goal=[4, 2]).json()["id"]
    body = problem(client.get(f"/v1/sessions/{sid}/path"), 422, "NoValidPath")
    assert body["detail"]
    assert [(e["loc"], e["input"]) for e in body["errors"]] == [(["goal"], "[4, 2]")]
    step = client.post(f"/v1/sessions/{sid}/step", json={}).json()
    assert step["status"] == "unreachable" and step["position"] == [0, 0]


def test_validation_error_replaces_fastapi_default(client: TestClient) -> None:
    body = problem(
        client.post("/v1/sessions", json={"start": [0], "goal": "x"}), 422, "ValidationError"
    )
    locs = [e["loc"] for e in body["errors"]]
    assert ["body", "start"] in locs and ["body", "goal"] in locs
    assert all(set(e) >= {"loc", "msg"} for e in body["errors"])
    assert "detail" in body and isinstance(body["detail"], str)


def test_bad_json_is_validation_error(client: TestClient) -> None:
    resp = client.post(
        "/v1/sessions", content=b"{not json", headers={"content-type": "application/json"}
    )
    body = problem(resp, 422, "ValidationError")
    # Regression (an audit): the location was ["body", 1] and the input "{}", not sent;
    # then (another audit) no input at all, where the README promises what was sent.
    assert body["errors"] == [{
        "loc": ["body"], "type": "json_invalid", "input": "'{not json'",
        "msg": "JSON decode error: Expecting property name enclosed in double quotes at "
               "character 1",
    }]  # fmt: skip
    # A long body is quoted around the place the parser stopped.
    sent = b'{"goal": [1, 2], "start": ' + b"x" * 100 + b"}"
    resp = client.post("/v1/sessions", content=sent, headers={"content-type": "application/json"})
    assert problem(resp, 422, "ValidationError")["errors"][0]["input"] == repr(sent[6:46].decode())


def test_a_websocket_message_that_is_not_json_quotes_it(client: TestClient) -> None:
    sid = session(client).json()["id"]
    with client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        ws.receive_json()
        ws.send_text("{oops")
        err = ws.receive_json()
    assert err["errors"] == [{
        "loc": ["message"], "type": "json_invalid", "input": "'{oops'",
        "msg": "Expecting property name enclosed in double quotes at character 1",
    }]  # fmt: skip


def test_locations_name_fields_not_the_branches_of_a_union(client: TestClient) -> None:
    # Regression (an audit): ["body", "params", "iterations_per_step", "constrained-int"].
    body = problem(session(client, params={"iterations_per_step": -1}), 422, "ValidationError")
    assert {tuple(e["loc"]) for e in body["errors"]} == {("body", "params", "iterations_per_step")}
    assert body["detail"].startswith("body.params.iterations_per_step: ")


@pytest.mark.parametrize("content_type", [None, "text/plain", "application/x-www-form-urlencoded"])
def test_a_body_not_sent_as_json_is_unsupported_media_type(
    client: TestClient, content_type: str | None
) -> None:
    # It was a 422 blaming the map ("a map needs rows ..., got b'{"rows": ...}'").
    headers = {"content-type": content_type} if content_type else {}
    resp = client.post("/v1/maps", content=b'{"rows": [".."]}', headers=headers)
    body = problem(resp, 415, "UnsupportedMediaType")
    assert body["errors"][0]["loc"] == ["header", "content-type"]
    assert body["errors"][0]["input"] == repr(content_type)
    sid = session(client).json()["id"]
    problem(
        client.post(f"/v1/sessions/{sid}/step", content=b"{}", headers=headers),
        415,
        "UnsupportedMediaType",
    )
    # An empty body is still a step with the defaults, and +json types are JSON.
    assert client.post(f"/v1/sessions/{sid}/step", headers=headers).status_code == 200
    merge = {"content-type": "application/merge-patch+json"}
    assert client.post("/v1/maps", content=b'{"rows": [".."]}', headers=merge).status_code == 201


def test_both_or_neither_map(client: TestClient) -> None:
    problem(
        client.post("/v1/sessions", json={"start": [0, 0], "goal": [1, 1]}), 422, "ValidationError"
    )


def test_session_not_found(client: TestClient) -> None:
    for method, path in [
        ("GET", ""),
        ("DELETE", ""),
        ("POST", "/step"),
        ("GET", "/path"),
        ("GET", "/activity"),
        ("POST", "/obstacles"),
        ("PUT", "/goal"),
    ]:
        body: dict[str, Any] | None = {"goal": [1, 1]} if path == "/goal" else {}
        resp = client.request(
            method,
            f"/v1/sessions/nope{path}",
            json=body if method != "GET" and method != "DELETE" else None,
        )
        problem(resp, 404, "SessionNotFound")


def test_map_not_found_and_in_use(client: TestClient) -> None:
    problem(client.get("/v1/maps/nope"), 404, "MapNotFound")
    problem(session(client, map=None, map_id="nope"), 404, "MapNotFound")
    mid = client.post("/v1/maps", json={"rows": SMALL}).json()["id"]
    sid = session(client, map=None, map_id=mid).json()["id"]
    in_use = problem(client.delete(f"/v1/maps/{mid}"), 409, "MapInUse")
    assert [(e["loc"], e["input"]) for e in in_use["errors"]] == [(["path", "map_id"], repr(mid))]
    assert client.delete(f"/v1/sessions/{sid}").status_code == 204
    assert client.delete(f"/v1/maps/{mid}").status_code == 204
    problem(client.get(f"/v1/maps/{mid}"), 404, "MapNotFound")


def test_version_conflict(client: TestClient) -> None:
    s = session(client).json()
    sid, v = s["id"], s["version"]
    ok = client.post(
        f"/v1/sessions/{sid}/obstacles", json={"upsert": []}, headers={"If-Match": str(v)}
    )
    assert ok.status_code == 200 and ok.json()["version"] == v + 1
    assert ok.headers["etag"] == f'"{v + 1}"'
    stale = client.post(
        f"/v1/sessions/{sid}/obstacles", json={"upsert": []}, headers={"If-Match": f'"{v}"'}
    )
    problem(stale, 409, "VersionConflict")
    problem(
        client.put(f"/v1/sessions/{sid}/goal", json={"goal": [7, 0]}, headers={"If-Match": "1"}),
        409,
        "VersionConflict",
    )
    problem(client.delete(f"/v1/sessions/{sid}", headers={"If-Match": "1"}), 409, "VersionConflict")
    problem(
        client.post(f"/v1/sessions/{sid}/step", json={}, headers={"If-Match": "abc"}),
        422,
        "ValidationError",
    )
    assert client.get(f"/v1/sessions/{sid}").json()["version"] == v + 1
    # Regression: the header's pattern refused the wildcard before it was read as "any".
    star = client.post(
        f"/v1/sessions/{sid}/obstacles", json={"upsert": []}, headers={"If-Match": "*"}
    )
    assert star.status_code == 200 and star.json()["version"] == v + 2
    assert client.delete(f"/v1/sessions/{sid}", headers={"If-Match": "*"}).status_code == 204


def test_too_big_body(make_client: Callable[..., TestClient]) -> None:
    c = make_client(max_body_bytes=4096)
    rows = ["." * 100] * 100  # ~10 kB of JSON
    body = problem(c.post("/v1/maps", json={"rows": rows}), 413, "TooBig")
    assert "4096" in body["detail"]
    # It names the body and its size, as every other 413 names its field (an audit).
    (item,) = body["errors"]
    assert item["loc"] == ["body"] and int(item["input"].strip("<> bytes")) > 4096

    def chunks() -> Any:  # no Content-Length: counted as it streams
        for _ in range(10):
            yield b" " * 1000

    body = problem(
        c.post("/v1/maps", content=chunks(), headers={"content-type": "application/json"}),
        413,
        "TooBig",
    )
    assert int(body["errors"][0]["input"].strip("<> bytes")) > 4096


def test_too_big_map(make_client: Callable[..., TestClient]) -> None:
    c = make_client(max_cells=100)
    problem(c.post("/v1/maps", json={"width": 11, "height": 10}), 413, "TooBig")
    problem(c.post("/v1/maps", json={"width": 2**31 - 1, "height": 2**31 - 1}), 413, "TooBig")
    problem(c.post("/v1/maps", json={"rows": ["." * 11] * 10}), 413, "TooBig")
    assert c.post("/v1/maps", json={"width": 10, "height": 10}).status_code == 201
    # Regression (an audit): each kind was reported at body.cells, which none of them has.
    pgm = base64.b64encode(b"P5\n11 10\n255\n" + b"\xff" * 110).decode()
    # Then (a verification audit) its input was the count of cells, not what was sent there.
    for body, field in [
        ({"rows": ["." * 11] * 10}, "rows"),
        ({"width": 11, "height": 10}, "width"),
        ({"info": {"width": 11, "height": 10, "resolution": 1}, "data": [0] * 110}, "info"),
        ({"image_data": pgm, "resolution": 1, "origin": [0, 0, 0]}, "image_data"),
    ]:
        (err,) = problem(c.post("/v1/maps", json=body), 413, "TooBig")["errors"]
        assert err["loc"] == ["body", field] and "= 110 cells" in err["msg"], body
        assert err["input"] == shown(body[field]), body


def test_too_many_iterations(make_client: Callable[..., TestClient]) -> None:
    c = make_client(max_iterations_per_request=50)
    sid = session(c).json()["id"]
    problem(c.post(f"/v1/sessions/{sid}/step", json={"moves": 2, "iterations": 30}), 413, "TooBig")
    assert (
        c.post(f"/v1/sessions/{sid}/step", json={"moves": 1, "iterations": 30}).status_code == 200
    )


def test_limits_and_conflicts_name_the_field_and_the_value(
    make_client: Callable[..., TestClient],
) -> None:
    # Regression (an audit): these 413s and 409s named no field.
    c = make_client(max_iterations_per_request=50, max_moves_per_request=5)
    sid = session(c).json()["id"]
    for body, loc, value in [
        ({"moves": 6}, ["body", "moves"], "6"),
        ({"moves": 2, "iterations": 30}, ["body", "iterations"], "30"),
    ]:
        err = problem(c.post(f"/v1/sessions/{sid}/step", json=body), 413, "TooBig")
        assert err["errors"][0]["loc"] == loc and err["errors"][0]["input"] == value, err
    err = problem(
        c.post(f"/v1/sessions/{sid}/step", json={}, headers={"If-Match": '"7"'}),
        409,
        "VersionConflict",
    )
    assert err["errors"] == [
        {"loc": ["header", "if-match"], "msg": err["detail"], "input": "'\"7\"'"}
    ], err
    # An unbalanced quote is no version (it was read as 1), nor are 19 digits.
    for sent in ('"1', "9" * 19):
        resp = c.post(f"/v1/sessions/{sid}/step", json={}, headers={"If-Match": sent})
        err = problem(resp, 422, "ValidationError")
        assert err["errors"][0]["loc"] == ["header", "if-match"]
    with c.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        ws.receive_json()
        # The same over the stream (an audit: 1e300 was a conflict quoting 301 digits).
        for version in (10**18, 1e300, -1):
            ws.send_json({"type": "step", "version": version})
            err = ws.receive_json()
            assert (err["code"], err["errors"][0]["loc"]) == ("ValidationError", ["version"])
        for message, loc in [
            ({"type": "step", "version": 99}, ["version"]),
            ({"type": "goal", "goal": [99, 0]}, ["goal"]),
            ({"type": "step", "moves": 6}, ["moves"]),
        ]:
            ws.send_json(message)
            err = ws.receive_json()
            assert err["type"] == "error" and err["errors"][0]["loc"] == loc, err


def test_the_memory_store_bounds_its_sessions_cells(
    make_client: Callable[..., TestClient],
) -> None:
    # A soak audit: a 96-byte body makes a 2000² session of ~150 MB, and only the number
    # of sessions was bounded (1000 of them would need ~150 GB).
    c = make_client(max_session_cells=100)
    big = {"map": {"width": 8, "height": 8, "obstacles": []}, "start": [0, 0], "goal": [7, 7]}
    first = c.post("/v1/sessions", json=big)
    assert first.status_code == 201
    err = problem(c.post("/v1/sessions", json=big), 429, "TooManySessions")
    assert "64 cells" in err["detail"] and "PLANNER_MAX_SESSION_CELLS" in err["detail"]
    assert session(c, map={"rows": ["...."] * 9}, goal=[3, 8]).status_code == 201  # 36 fit
    assert c.delete(f"/v1/sessions/{first.json()['id']}").status_code == 204
    assert c.post("/v1/sessions", json=big).status_code == 201  # room again


def test_too_many_sessions(make_client: Callable[..., TestClient]) -> None:
    c = make_client(max_sessions=2)
    assert session(c).status_code == 201
    assert session(c).status_code == 201
    problem(session(c), 429, "TooManySessions")


def test_obstacle_outside_map_changes_nothing(client: TestClient) -> None:
    sid = session(client).json()["id"]
    resp = client.post(
        f"/v1/sessions/{sid}/obstacles",
        json={"upsert": [{"id": "a", "cells": [[1, 1]]}, {"id": "b", "cells": [[0, 0], [99, 0]]}]},
    )
    body = problem(resp, 422, "OutOfBounds")
    assert body["errors"][0]["loc"] == ["body", "upsert", 1, "cells", 1]
    s = client.get(f"/v1/sessions/{sid}").json()
    assert s["obstacles"] == 0 and s["version"] == 1


def test_an_obstacle_update_refused_for_coverage_changes_nothing(
    make_client: Callable[..., TestClient],
) -> None:
    # An audit (memory store): the refused update had taken obstacle A off (2, 0) without
    # unblocking it, and 65,535 of 65,536 upserts in one request were kept.
    c = make_client(max_body_bytes=8 << 20, max_obstacle_cells=100_000)
    body = {"map": {"rows": [".....", "####."]}, "start": [0, 0], "goal": [4, 0]}
    sid = c.post("/v1/sessions", json=body).json()["id"]
    url = f"/v1/sessions/{sid}/obstacles"
    many = [{"id": f"o{i}", "cells": [[4, 1]]} for i in range(65536)]
    err = problem(c.post(url, json={"upsert": many}), 422, "ValidationError")
    assert err["errors"][0]["loc"] == ["body", "upsert", 65535, "cells", 0]
    assert c.get(f"/v1/sessions/{sid}").json()["obstacles"] == 0
    assert c.post(url, json={"upsert": [{"id": "A", "cells": [[2, 0]]}]}).status_code == 200
    assert c.post(url, json={"upsert": many[:-1]}).status_code == 200
    err = problem(c.post(url, json={"upsert": [{"id": "A", "cells": [[4, 1]]}]}), 422,
                  "ValidationError")  # fmt: skip
    assert err["errors"][0]["loc"] == ["body", "upsert", 0, "cells", 0]
    state = c.get(f"/v1/sessions/{sid}").json()
    assert state["obstacles"] == 65536 and state["version"] == 3
    assert c.post(url, json={"clear": True}).json()["obstacles"] == 0
    path = c.get(f"/v1/sessions/{sid}/path")
    assert path.status_code == 200 and path.json()["path"][-1] == [4, 0]


def test_moving_obstacles_are_bounded_per_session(make_client: Callable[..., TestClient]) -> None:
    # An audit: nothing bounded them; on Redis 200,000 obstacles made every request on the
    # session take 3 s.
    c = make_client(max_obstacle_cells=10)
    sid = session(c).json()["id"]
    url = f"/v1/sessions/{sid}/obstacles"
    car = {"id": "car", "cells": [[0, 3], [1, 3], [2, 3], [3, 3]]}
    assert c.post(url, json={"upsert": [car, {**car, "id": "van"}]}).json()["obstacles"] == 2
    more = [{"id": "bus", "cells": [[0, 1], [1, 1], [1, 1]]}]  # 8 + 2 cells: the limit
    assert c.post(url, json={"upsert": more}).status_code == 200
    err = problem(c.post(url, json={"upsert": [{"id": "bike", "cells": []}]}), 422,
                  "ValidationError")  # fmt: skip
    assert err["errors"][0]["loc"] == ["body", "upsert"] and err["errors"][0]["input"] == "11"
    assert "limit of 10" in err["detail"]
    # Moving or replacing obstacles within the limit is fine.
    moved = {"upsert": [{"id": "bike", "cells": [[5, 0]]}], "remove": ["bus"]}
    assert c.post(url, json=moved).json()["obstacles"] == 3


def test_goal_errors(client: TestClient) -> None:
    sid = session(client).json()["id"]
    problem(client.put(f"/v1/sessions/{sid}/goal", json={"goal": [99, 0]}), 422, "GoalOutsideMap")
    problem(client.put(f"/v1/sessions/{sid}/goal", json={"goal": [2, 1]}), 422, "GoalOccupied")


def test_http_errors_are_problems(client: TestClient) -> None:
    problem(client.get("/v1/nothing"), 404, "NotFound")
    resp = client.patch("/v1/maps")
    problem(resp, 405, "MethodNotAllowed")
    # Regression: Allow was empty once the routers were included as one route each.
    assert resp.headers["allow"] == "POST"
    resp = client.patch("/v1/sessions/abc")
    problem(resp, 405, "MethodNotAllowed")
    assert resp.headers["allow"] == "DELETE, GET"


def test_websocket_errors_are_problems(client: TestClient) -> None:
    sid = session(client).json()["id"]
    with client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        assert ws.receive_json()["type"] == "state"
        # Nesting past the parser's recursion limit and an integer past Python's digit
        # limit used to escape the handler and close the socket.
        for bad, code in [
            ("{oops", "ValidationError"),
            ('{"type": "fly"}', "ValidationError"),
            ("[" * 100_000 + "]" * 100_000, "ValidationError"),
            ('{"type": "step", "moves": ' + "9" * 5000 + "}", "ValidationError"),
            ('{"type": "goal", "goal": [99, 99]}', "GoalOutsideMap"),
            ('{"type": "step", "version": 999}', "VersionConflict"),
            # Regression: a lone surrogate id ran the step, then its reply
            # could not be encoded and the socket dropped without a frame.
            ('{"type": "step", "id": "\\ud800"}', "ValidationError"),
        ]:
            ws.send_text(bad)
            msg = ws.receive_json()
            assert msg["type"] == "error" and msg["code"] == code, msg
            assert PROBLEM_KEYS <= msg.keys()
        ws.send_json({"type": "step", "id": 7})
        reply = ws.receive_json()
        assert reply["type"] == "command" and reply["id"] == 7  # still open

    # Regression (an audit): an unknown type came back with loc [] and a detail starting
    # ": Input tag ...", and every other location began with the message's type.
    with client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        ws.receive_json()
        for message, loc, quoted in [
            ({"type": "fly"}, ["type"], "'fly'"),
            ({"type": "goal", "goal": [1]}, ["goal"], "[1]"),
            ({"type": "step", "id": {}}, ["id"], "{}"),
        ]:
            ws.send_json(message)
            err = ws.receive_json()
            assert err["errors"][0]["loc"] == loc and err["errors"][0]["input"] == quoted, err
            assert err["detail"].startswith(f"{loc[0]}: "), err


def test_websocket_validation_errors_echo_a_valid_id(client: TestClient) -> None:
    # Regression (an audit): only errors raised while handling a message carried its id,
    # so a client pipelining messages could not tell which one was refused.
    sid = session(client).json()["id"]
    with client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        ws.receive_json()
        for message, echoed in [
            ({"type": "step", "id": "bad", "moves": 0}, "bad"),
            ({"type": "bogus", "id": 3}, 3),
            ({"type": "subscribe", "id": "s", "hz": 0}, "s"),
            ({"type": "subscribe", "id": "t", "hz": 1e-320}, "t"),
            ({"type": "step", "id": True}, None),
            ({"type": "step", "id": "x" * 129}, None),
            ({"type": "step", "id": [1]}, None),
        ]:
            ws.send_json(message)
            err = ws.receive_json()
            assert err["type"] == "error" and err["code"] == "ValidationError", err
            assert err.get("id") == echoed, (message, err)


def test_websocket_message_limit_counts_bytes(make_client: Callable[..., TestClient]) -> None:
    # Regression (an audit): the limit counted characters, so a message of 3x the limit in
    # UTF-8 bytes got through.
    c = make_client(max_body_bytes=2048)
    sid = session(c).json()["id"]
    with c.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        ws.receive_json()
        ws.send_text('{"type": "state", "id": "' + "é" * 1100 + '"}')  # 1.1k chars, 2.2 kB
        err = ws.receive_json()
        assert err["code"] == "TooBig" and "of 2227 bytes" in err["detail"], err
        assert [(e["loc"], e["input"]) for e in err["errors"]] == [(["message"], "<2227 bytes>")]
        ws.send_bytes(b'{"type": "state", "id": "' + "é".encode() * 1100 + b'"}')
        assert ws.receive_json()["code"] == "TooBig"
        ws.send_text('{"type": "state", "id": "' + "é" * 100 + '"}')
        assert ws.receive_json()["type"] == "state"


def test_websocket_unknown_session(client: TestClient) -> None:
    with client.websocket_connect("/v1/sessions/nope/stream") as ws:
        msg = ws.receive_json()
        assert msg["type"] == "error" and msg["code"] == "SessionNotFound"
        # Named as HTTP names it (an audit: the stream's error had no errors).
        assert [(e["loc"], e["input"]) for e in msg["errors"]] == [
            (["path", "session_id"], "'nope'")
        ]


# -- found by a fuzzer run from the spec (schemathesis) and by hand ------------------------


@pytest.mark.parametrize("path", ["/v1/sessions/{sid}/", "/v1/sessions/a%2Fb", "/v1/maps/a%2Fb"])
def test_a_path_no_route_matches_is_a_problem_naming_it(client: TestClient, path: str) -> None:
    # A trailing slash was a bare 307 to a Location taken from the Host header; an id with
    # an encoded slash a 404 that named nothing.
    sid = session(client).json()["id"]
    resp = client.get(path.format(sid=sid), follow_redirects=False)
    body = problem(resp, 404, "NotFound")
    assert body["errors"][0]["loc"] == ["path"]
    assert body["errors"][0]["input"].strip("'") == resp.request.url.path.replace("%2F", "/")


def test_a_body_that_cannot_be_parsed_says_why(client: TestClient) -> None:
    json_type = {"content-type": "application/json"}
    deep = problem(client.post("/v1/maps", content=b"[" * 100_000, headers=json_type), 422,
                   "ValidationError")  # fmt: skip
    assert "recursion" in deep["errors"][0]["msg"] and deep["errors"][0]["loc"] == ["body"]
    digits = b'{"rows": [".."], "resolution": ' + b"1" * 5000 + b"}"
    long = problem(client.post("/v1/maps", content=digits, headers=json_type), 422,
                   "ValidationError")  # fmt: skip
    assert "4300 digits" in long["detail"]
    # Each quotes what was sent (a verification audit: these three had no input).
    assert deep["errors"][0]["input"] == repr("[" * 40)
    assert long["errors"][0]["input"] == repr(digits[:40].decode())
    raw = b'{"rows": ["\xff"]}'
    bad = problem(client.post("/v1/maps", content=raw, headers=json_type), 422, "ValidationError")
    assert "can't decode byte 0xff" in bad["errors"][0]["msg"]
    assert bad["errors"][0]["input"] == repr(raw)
    gzipped = client.post(
        "/v1/maps", content=gzip.compress(b'{"rows": [".."]}'),
        headers={**json_type, "content-encoding": "gzip"},
    )  # fmt: skip
    err = problem(gzipped, 415, "UnsupportedMediaType")["errors"][0]
    assert err["loc"] == ["header", "content-encoding"] and err["input"] == "'gzip'"
    # Decided by the header, once, for a body: not by whether the body happened to parse
    # (a verification audit: a plain body labelled br was taken, a query error with the
    # header and no body was a 415).
    plain = b'{"rows": [".."]}'
    labelled = client.post(
        "/v1/maps", content=plain, headers={**json_type, "content-encoding": "br"}
    )
    problem(labelled, 415, "UnsupportedMediaType")
    empty = client.post("/v1/maps", content=plain, headers={**json_type, "content-encoding": ""})
    assert empty.status_code == 201  # an empty value is identity
    sid = session(client).json()["id"]
    query = client.get(
        f"/v1/sessions/{sid}/activity?format=xyz", headers={"content-encoding": "gzip"}
    )
    assert problem(query, 422, "ValidationError")["errors"][0]["loc"] == ["query", "format"]


def test_map_or_map_id_is_named_with_the_value_sent(client: TestClient) -> None:
    # Regression (an audit): the error was the body's, loc ["body"], quoting it whole.
    both = {"map": {"rows": SMALL}, "map_id": "x", "start": [0, 0], "goal": [7, 4]}
    err = problem(client.post("/v1/sessions", json=both), 422, "ValidationError")["errors"]
    assert [(e["loc"], e["input"]) for e in err] == [(["body", "map_id"], "'x'")]
    assert "not both" in err[0]["msg"] and err[0]["type"] == "value_error"
    neither = {"start": [0, 0], "goal": [7, 4]}
    err = problem(client.post("/v1/sessions", json=neither), 422, "ValidationError")["errors"]
    assert [(e["loc"], e["input"]) for e in err] == [(["body", "map"], "None")]
    # And an empty first row by its index, as any other row (it was ["body", "map", "rows"]).
    rows = {"map": {"rows": ["", "..."]}, "start": [0, 0], "goal": [1, 0]}
    err = problem(client.post("/v1/sessions", json=rows), 422, "InvalidMap")["errors"]
    assert err[0]["loc"] == ["body", "map", "rows", 0]


def test_the_spec_says_which_nulls_the_server_takes(client: TestClient) -> None:
    # The spec let If-Match be null (a header is a string or absent), and its oneOf took
    # {"map": null} alone for a map given, which the server refuses.
    alone = {"map": None, "start": [0, 0], "goal": [7, 4]}
    problem(client.post("/v1/sessions", json=alone), 422, "ValidationError")
    both = {"map": {"rows": SMALL}, "map_id": None, "start": [0, 0], "goal": [7, 4]}
    assert client.post("/v1/sessions", json=both).status_code == 201  # a null is absent
    spec = client.get("/openapi.json").json()
    one_of = spec["components"]["schemas"]["SessionCreate"]["oneOf"]
    assert one_of == [
        {"required": [key], "properties": {key: {"not": {"type": "null"}}}}
        for key in ("map", "map_id")
    ]
    (if_match,) = [
        p for p in spec["paths"]["/v1/sessions/{session_id}/step"]["post"]["parameters"]
        if p["name"] == "if-match"
    ]  # fmt: skip
    assert if_match["schema"]["type"] == "string" and "pattern" in if_match["schema"]
    # An empty row is refused (InvalidMap, from planner_core), and the spec says so.
    rows = spec["components"]["schemas"]["RowsMap"]["properties"]["rows"]
    assert rows["items"] == {"type": "string", "minLength": 1}
    problem(client.post("/v1/maps", json={"rows": [""]}), 422, "InvalidMap")


def test_every_integer_given_as_a_whole_float_is_taken(client: TestClient) -> None:
    # The same for the other integers of the spec (an audit: schemathesis' positive data
    # check failed on moves 2.0, width 6.0...). A fraction is still refused, by name.
    made = client.post("/v1/maps", json={"width": 8.0, "height": 5.0, "obstacles": []})
    assert made.status_code == 201 and (made.json()["width"], made.json()["height"]) == (8, 5)
    params = {"safety_margin": 1.0, "max_iterations": 50.0, "iterations_per_step": 3.0}
    body = {"map_id": made.json()["id"], "start": [0, 0], "goal": [7, 4], "params": params}
    created = client.post("/v1/sessions", json=body)
    assert created.status_code == 201, created.text
    p = created.json()["params"]
    assert (p["safety_margin"], p["max_iterations"], p["iterations_per_step"]) == (1, 50, 3)
    sid = created.json()["id"]
    step = client.post(f"/v1/sessions/{sid}/step", json={"moves": 2.0, "iterations": 4.0})
    assert step.status_code == 200 and len(step.json()["commands"]) == 2, step.text
    err = problem(client.post(f"/v1/sessions/{sid}/step", json={"moves": 2.5}), 422,
                  "ValidationError")  # fmt: skip
    assert err["errors"][0]["loc"] == ["body", "moves"]
    occupancy = {"info": {"width": 2, "height": 1}, "data": [0, 0], "occupied_threshold": 50.0}
    assert client.post("/v1/maps", json=occupancy).status_code == 201
    # Occupancy values too (refused before session 21); a fraction is named by its index.
    occupancy["data"] = [0.0, 100.0]
    made = client.post("/v1/maps", json=occupancy)
    assert made.status_code == 201 and made.json()["blocked_cells"] == 1, made.text
    occupancy["data"] = [0.0, 99.5]
    err = problem(client.post("/v1/maps", json=occupancy), 422, "ValidationError")
    assert (err["errors"][0]["loc"], err["errors"][0]["input"]) == (["body", "data", 1], "99.5")


# Occupancy values item by item, as they were checked before numpy took a list of floats.
_VALUES = TypeAdapter(
    Annotated[list[Annotated[int, Field(ge=-1, le=100)]], schemas.Many],
    config=ConfigDict(strict=True),
)
_ODD_VALUES = st.one_of(
    st.integers(-3, 103),
    st.sampled_from([2**53 + 1, 2**63, 2**70, -(2**64), 2**1024, -(2**1100)]),
    st.integers(-3, 103).map(float),
    st.sampled_from([0.5, 99.5, -0.0, 1e19, 2.0**63, 2.0**53, float("nan"), float("inf")]),
    st.sampled_from([True, False, None, "1", [1]]),
)


def _outcome(validate: Callable[[], Any]) -> Any:
    try:
        return validate()
    except ValidationError as exc:
        return [(e["loc"][-1], e["type"], repr(e["input"])) for e in exc.errors()]


@given(st.lists(_ODD_VALUES, min_size=1, max_size=8))
def test_whole_float_occupancy_values_are_read_as_item_by_item(values: list[Any]) -> None:
    # A list of floats goes through numpy (4M values: 1.6 s to 0.8 s); what it takes
    # and what it refuses, quoting what was sent, must not change.
    def fast() -> Any:
        m = schemas.OccupancyGridMap.model_validate({"info": {}, "data": values})
        return m.data

    assert _outcome(fast) == _outcome(
        lambda: _VALUES.validate_python([schemas._whole(v) for v in values])
    )


def test_a_cell_given_as_whole_floats_is_taken(client: TestClient) -> None:
    # JSON Schema's integer takes 3.0 and so does planner_core; the strict server refused
    # it (a fuzzer: int_type for a valid cell). A fraction is still refused.
    body = {"map": {"rows": SMALL}, "start": [0.0, 0], "goal": [7.0, 4.0]}
    created = client.post("/v1/sessions", json=body)
    assert created.status_code == 201 and created.json()["goal"] == [7, 4]
    sid = created.json()["id"]
    upsert = {"upsert": [{"id": "a", "cells": [[1.0, 1.0]]}]}
    assert client.post(f"/v1/sessions/{sid}/obstacles", json=upsert).status_code == 200
    err = problem(client.put(f"/v1/sessions/{sid}/goal", json={"goal": [1.5, 0]}), 422,
                  "ValidationError")  # fmt: skip
    assert err["errors"][0]["loc"] == ["body", "goal", 0]


# Regressions (an audit): every bad item of a long list, and every unknown key, became a
# problem item. A 15 MB body of a million [null, null] cells took 15 minutes to refuse and
# answered 307 MB; a million unknown keys held the event loop ~7 s in FastAPI alone.
def test_a_long_list_is_refused_at_its_first_bad_item(client: TestClient) -> None:
    sid = session(client).json()["id"]
    cells = [[1, 1]] * 5 + [[None, None]] * 50_000
    resp = client.post(
        f"/v1/sessions/{sid}/obstacles", json={"upsert": [{"id": "a", "cells": cells}]}
    )
    body = problem(resp, 422, "ValidationError")
    assert [e["loc"] for e in body["errors"]] == [
        ["body", "upsert", 0, "cells", 5, 0],
        ["body", "upsert", 0, "cells", 5, 1],
    ]
    bad_rows = {"rows": ["...."] * 3 + [7] * 10_000}
    resp = client.post("/v1/maps", json=bad_rows)
    assert len(problem(resp, 422, "ValidationError")["errors"]) == 1


def test_unknown_keys_past_twenty_name_the_first_twenty(client: TestClient) -> None:
    sid = session(client).json()["id"]
    sent = {f"k{i}": i for i in range(50_000)}
    body = problem(client.post(f"/v1/sessions/{sid}/obstacles", json=sent), 422, "ValidationError")
    assert [e["loc"] for e in body["errors"]] == [["body", f"k{i}"] for i in range(20)]
    assert {e["type"] for e in body["errors"]} == {"extra_forbidden"}
    assert body["errors"][3]["input"] == "3"
    # The known fields are still checked (a verification audit: they were not).
    sent = {"map_id": "m", **{f"k{i}": i for i in range(40)}}
    body = problem(client.post("/v1/sessions", json=sent), 422, "ValidationError")
    missing = [e["loc"] for e in body["errors"] if e["type"] == "missing"]
    assert missing == [["body", "start"], ["body", "goal"]]
    assert body["detail"].endswith("(and 21 more)")  # 2 + 20 reported, 20 keys not
    # A few are each reported, as pydantic does, beside the fields' own errors.
    body = problem(
        client.post(f"/v1/sessions/{sid}/obstacles", json={"x": 1, "remove": 5}),
        422,
        "ValidationError",
    )
    assert sorted(e["loc"] for e in body["errors"]) == [["body", "remove"], ["body", "x"]]
    with client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        ws.receive_json()
        ws.send_json({"type": "step", **sent})
        err = ws.receive_json()
    assert err["code"] == "ValidationError" and len(err["errors"]) == 20


def test_a_problem_lists_twenty_items_and_counts_them_all() -> None:
    from fastapi.exceptions import RequestValidationError

    from service.errors import MAX_ITEMS, problem_body

    found = [
        {"loc": ("body", "x", i), "msg": "bad", "type": "int_type", "input": i} for i in range(50)
    ]
    body = problem_body(RequestValidationError(found))
    assert len(body["errors"]) == MAX_ITEMS == 20
    assert body["detail"] == "body.x.0: bad, got 0 (and 49 more)"


def test_a_binary_frame_that_is_not_utf8_is_refused_not_altered(client: TestClient) -> None:
    # Regression (an audit): binary frames were decoded with replacement, so the ids
    # car-\xff and car-\xfe both became car-\ufffd, and the second replaced the first.
    sid = session(client).json()["id"]
    with client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        ws.receive_json()
        ws.send_bytes(b'{"type":"obstacles","upsert":[{"id":"car-\xff","cells":[[2,0]]}]}')
        err = ws.receive_json()
        assert err["code"] == "ValidationError"
        assert err["errors"][0]["loc"] == ["message"]
        assert "can't decode byte 0xff" in err["errors"][0]["msg"]
        ws.send_bytes(b'{"type":"obstacles","id":2,"upsert":[{"id":"car","cells":[[2,0]]}]}')
        assert ws.receive_json()["obstacles"] == 1  # binary UTF-8 is read as before
    assert client.get(f"/v1/sessions/{sid}").json()["obstacles"] == 1


def test_a_truncated_body_reads_as_one_sentence(client: TestClient) -> None:
    # An audit: "Unterminated string starting at at character 10".
    resp = client.post(
        "/v1/maps", content=b'{"rows": ["..', headers={"content-type": "application/json"}
    )
    msg = problem(resp, 422, "ValidationError")["errors"][0]["msg"]
    assert msg == "JSON decode error: Unterminated string starting at character 10"


def test_a_huge_whole_float_is_quoted_as_sent(client: TestClient) -> None:
    # An audit: 1e308 as a coordinate was quoted as "<int of 1024 bits>".
    body = problem(session(client, start=[1e308, 0]), 422, "ValidationError")
    assert body["errors"][0]["loc"] == ["body", "start", 0]
    assert body["errors"][0]["input"] == "1e+308"
    assert session(client, start=[0.0, 0]).status_code == 201  # a small whole float is an int


def test_a_stream_message_id_is_at_most_64_bits(client: TestClient) -> None:
    # An audit: an integer id of 4000 digits was echoed back in full.
    sid = session(client).json()["id"]
    with client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        ws.receive_json()
        ws.send_text('{"type": "state", "id": ' + "9" * 30 + "}")
        err = ws.receive_json()
        assert err["code"] == "ValidationError" and err["errors"][0]["loc"] == ["id"]
        assert "id" not in err
        for big in (-(2**63), 2**64 - 1):  # signed or unsigned 64 bits
            ws.send_json({"type": "state", "id": big})
            assert ws.receive_json()["id"] == big
        ws.send_json({"type": "state", "id": 2**64})
        assert ws.receive_json()["code"] == "ValidationError"


@pytest.mark.parametrize("name", ["A", "B", "D", "E"])
def test_shunting_magnitudes_past_1e100_are_refused_as_the_spec_says(
    client: TestClient, name: str
) -> None:
    body = problem(
        session(client, params={"model": "shunting", name: 1e101}), 422, "ValidationError"
    )
    assert [e["loc"] for e in body["errors"]] == [["body", "params", name]]
    schema = client.get("/openapi.json").json()["components"]["schemas"]["ParamsIn"]
    (bounded,) = [s for s in schema["properties"][name]["anyOf"] if s.get("type") == "number"]
    assert bounded["maximum"] == 1e100
