"""The WebSocket stream in-process (TestClient.websocket_connect)."""

from __future__ import annotations

import asyncio
import json
import time
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from service_support import SMALL, free_port
from starlette.testclient import WebSocketDenialResponse


def new_session(client: TestClient, **params: Any) -> str:
    body = {"map": {"rows": SMALL}, "start": [0, 0], "goal": [7, 4], "params": params}
    sid: str = client.post("/v1/sessions", json=body).json()["id"]
    return sid


def test_calls_over_the_stream(client: TestClient) -> None:
    sid = new_session(client)
    with client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        state = ws.receive_json()
        assert state["type"] == "state" and state["id"] == state["session_id"] == sid
        assert state["version"] == 1
        ws.send_json({"type": "obstacles", "upsert": [{"id": "c", "cells": [[1, 1]]}], "id": 1})
        assert ws.receive_json() == {
            "type": "ack",
            "for": "obstacles",
            "version": 2,
            "obstacles": 1,
            "id": 1,
        }
        ws.send_json({"type": "path"})
        path = ws.receive_json()
        assert path["type"] == "path" and [1, 1] not in path["path"]
        ws.send_json({"type": "step", "moves": 2})
        cmd = ws.receive_json()
        assert cmd["type"] == "command" and len(cmd["commands"]) == 2
        ws.send_json({"type": "goal", "goal": [0, 4]})
        assert ws.receive_json()["goal"] == [0, 4]
        ws.send_json({"type": "state"})
        assert ws.receive_json()["version"] == 4  # obstacles, step, goal
        # Regression (an audit): a reply's echoed id replaced the session's id, which
        # every state message now also gives as session_id.
        ws.send_json({"type": "state", "id": "q"})
        reply = ws.receive_json()
        assert (reply["id"], reply["session_id"]) == ("q", sid)


def test_http_updates_are_pushed(client: TestClient) -> None:
    sid = new_session(client)
    with client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        ws.receive_json()
        client.post(
            f"/v1/sessions/{sid}/obstacles", json={"upsert": [{"id": "car", "cells": [[4, 4]]}]}
        )
        pushed = ws.receive_json()
        assert pushed["type"] == "state" and pushed["event"] == "obstacles"
        assert pushed["version"] == 2 and pushed["obstacles"] == 1
        ws.send_json({"type": "path"})
        assert [4, 4] not in ws.receive_json()["path"]  # the stream sees the HTTP update


def test_subscribe_steps_until_arrival(client: TestClient) -> None:
    sid = new_session(client)
    with client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        ws.receive_json()
        ws.send_json({"type": "subscribe", "hz": 100})
        assert ws.receive_json() == {"type": "ack", "for": "subscribe", "hz": 100}
        statuses = []
        while not statuses or statuses[-1] != "arrived":
            msg = ws.receive_json()
            assert msg["type"] == "command"
            statuses.append(msg["status"])
        assert msg["position"] == [7, 4] and len(statuses) >= 7
        ws.send_json({"type": "state"})
        assert ws.receive_json()["status"] == "arrived"  # the ticker stopped


def test_unsubscribe(client: TestClient) -> None:
    sid = new_session(client, iterations_per_step=0)  # never moves: the ticker runs on
    with client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        ws.receive_json()
        ws.send_json({"type": "subscribe", "hz": 200})
        ws.receive_json()
        assert ws.receive_json()["status"] == "waiting"
        ws.send_json({"type": "unsubscribe", "id": "u"})
        while (msg := ws.receive_json())["type"] == "command":
            pass
        assert msg == {"type": "ack", "for": "unsubscribe", "id": "u"}
        ws.send_json({"type": "state"})
        assert ws.receive_json()["type"] == "state"


def test_deleted_session_closes_the_stream(client: TestClient) -> None:
    sid = new_session(client)
    with client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        ws.receive_json()
        assert client.delete(f"/v1/sessions/{sid}").status_code == 204
        msg = ws.receive_json()
        assert msg["type"] == "error" and msg["code"] == "SessionNotFound"
        closed = ws.receive()
        assert closed["type"] == "websocket.close" and closed["code"] == 4404


@pytest.mark.slow
def test_a_session_deleted_under_steps_closes_its_streams_at_once() -> None:
    # Regression (an audit): streams sending steps back to back while their session was
    # deleted: a reader whose step found the session gone sent its own error on the
    # socket the watcher had closed, logged as a bug ("stream of session ... failed"),
    # and a client could wait 10 s for the connection to end. A real server, as the
    # in-process client does not wait for the closing handshake.
    from test_api_settings import Proc
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed

    port = free_port()
    url = f"http://127.0.0.1:{port}"
    proc = Proc(PLANNER_PORT=str(port), PLANNER_WARM_UP="false")
    try:
        proc.wait_healthy(url)

        async def stepper(sid: str, deleted: list[float]) -> tuple[float, int | None, str]:
            async with connect(url.replace("http", "ws") + f"/v1/sessions/{sid}/stream") as ws:
                await ws.recv()
                last, k = "", 0
                try:
                    while True:
                        k += 1
                        await ws.send(json.dumps({"type": "step", "id": k, "iterations": 20}))
                        last = json.loads(await ws.recv())["type"]
                except ConnectionClosed as exc:
                    code = exc.rcvd.code if exc.rcvd else None
                    return time.monotonic() - deleted[0], code, last

        async def main() -> list[tuple[float, int | None, str]]:
            body = {"map": {"width": 100, "height": 100, "obstacles": []}, "start": [0, 0],
                    "goal": [99, 99], "params": {"iterations_per_step": 20}}  # fmt: skip
            out = []
            async with httpx.AsyncClient(base_url=url, timeout=60) as c:
                for _ in range(3):
                    sid = (await c.post("/v1/sessions", json=body)).json()["id"]
                    deleted = [0.0]
                    tasks = [asyncio.create_task(stepper(sid, deleted)) for _ in range(3)]
                    await asyncio.sleep(0.5)
                    deleted[0] = time.monotonic()
                    assert (await c.delete(f"/v1/sessions/{sid}")).status_code == 204
                    out += await asyncio.gather(*tasks)
            return out

        for after, code, last in asyncio.run(main()):
            assert code == 4404 and last == "error" and after < 3, (after, code, last)
    finally:
        proc.stop()
        log = proc.stderr()
        proc.err.close()
    errors = [ln for ln in log.splitlines() if '"level": "error"' in ln]
    assert not errors, errors[:3]


@pytest.mark.parametrize(
    "path", ["/v1/sessions/x/stream/", "/v1/sessions/x", "/nope", "/healthz", "/v1/a/b/stream"]
)
def test_a_handshake_to_no_stream_is_the_404_problem_http_gets(
    client: TestClient, path: str
) -> None:
    # Regression (an audit): Starlette's default was a bare 403 with an empty body.
    with pytest.raises(WebSocketDenialResponse) as refused:
        client.websocket_connect(path).__enter__()
    answer = refused.value
    assert answer.status_code == 404
    assert answer.headers["content-type"] == "application/problem+json"
    body = answer.json()
    assert (body["code"], body["status"]) == ("NotFound", 404)
    assert body["errors"] == [{"loc": ["path"], "msg": "no route matches", "input": repr(path)}]
    if path not in ("/healthz", "/v1/sessions/x"):  # HTTP routes, not streams
        assert client.get(path).json() == body
