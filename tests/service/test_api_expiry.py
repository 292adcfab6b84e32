"""Idle sessions are freed after the TTL (lazily on access and by the sweeper)."""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest
from fastapi.testclient import TestClient
from service_support import SMALL

from service.settings import Settings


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


def test_every_expired_session_is_counted_once(
    make_client: Callable[..., TestClient], monkeypatch: pytest.MonkeyPatch
) -> None:
    # Regression (audits): planner_sessions_expired_total counted only the sweeper's
    # sessions; those freed by a create at the limit, found expired by a read, or freed
    # by the store to make room were dropped uncounted. The sweeper is held off here, so
    # only those paths free them.
    monkeypatch.setattr(Settings, "sweep_interval_s", property(lambda self: 3600.0))
    body = {"map": {"rows": SMALL}, "start": [0, 0], "goal": [7, 4]}

    def expired(c: TestClient) -> str:
        name = "planner_sessions_expired_total "
        (line,) = [ln for ln in c.get("/metrics").text.splitlines() if ln.startswith(name)]
        return line.split()[-1]

    at_limit = make_client(session_ttl_s=1.0, max_sessions=3)
    for _ in range(3):
        assert at_limit.post("/v1/sessions", json=body).status_code == 201
    time.sleep(1.1)  # then well under a second to the end: the new ones stay
    assert at_limit.post("/v1/sessions", json=body).status_code == 201  # frees all 3
    assert expired(at_limit) == "3"

    c = make_client(session_ttl_s=1.0, max_sessions=4)
    sids = [c.post("/v1/sessions", json=body).json()["id"] for _ in range(3)]
    time.sleep(1.1)
    assert c.get(f"/v1/sessions/{sids[0]}").json()["code"] == "SessionNotFound"  # a read
    assert c.post("/v1/sessions", json=body).status_code == 201  # the store frees 2 more
    c.portal.call(c.app.state.planner.expire_idle)  # type: ignore[attr-defined, union-attr]
    assert expired(c) == "3"
