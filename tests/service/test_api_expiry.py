"""Idle sessions are freed after the TTL (lazily on access and by the sweeper)."""

from __future__ import annotations

import time
from collections.abc import Callable

from fastapi.testclient import TestClient
from service_support import SMALL


def test_idle_session_expires(make_client: Callable[..., TestClient]) -> None:
    c = make_client(session_ttl_s=0.3)
    s = c.post("/v1/sessions", json={"map": {"rows": SMALL}, "start": [0, 0], "goal": [7, 4]})
    sid, mid = s.json()["id"], s.json()["map"]["id"]
    assert s.json()["expires_at"] > time.time()
    for _ in range(4):  # activity keeps it alive
        time.sleep(0.15)
        assert c.post(f"/v1/sessions/{sid}/step", json={}).status_code == 200
    deadline = time.monotonic() + 5
    while "planner_sessions 0" not in c.get("/metrics").text:  # the sweeper frees it
        assert time.monotonic() < deadline, "session was not swept"
        time.sleep(0.05)
    assert "planner_sessions_expired_total 1" in c.get("/metrics").text
    assert c.get(f"/v1/sessions/{sid}").json()["code"] == "SessionNotFound"
    assert c.get(f"/v1/maps/{mid}").status_code == 404  # its inline map went with it


def test_expired_sessions_free_their_slots(make_client: Callable[..., TestClient]) -> None:
    c = make_client(session_ttl_s=0.2, max_sessions=1)
    body = {"map": {"rows": SMALL}, "start": [0, 0], "goal": [7, 4]}
    assert c.post("/v1/sessions", json=body).status_code == 201
    assert c.post("/v1/sessions", json=body).json()["code"] == "TooManySessions"
    time.sleep(0.3)
    assert c.post("/v1/sessions", json=body).status_code == 201


def test_shared_map_survives_its_sessions(make_client: Callable[..., TestClient]) -> None:
    c = make_client(session_ttl_s=0.2)
    mid = c.post("/v1/maps", json={"rows": SMALL}).json()["id"]
    c.post("/v1/sessions", json={"map_id": mid, "start": [0, 0], "goal": [7, 4]})
    time.sleep(0.3)
    assert c.delete(f"/v1/maps/{mid}").status_code == 204
