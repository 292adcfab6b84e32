"""A client that vanishes mid-stream leaves its session consistent (real replicas, Redis)."""

from __future__ import annotations

import contextlib
import json
import socket
import struct
import time
from typing import Any

import httpx
import pytest
from test_replicas import new_session, recv, ws
from websockets.exceptions import ConnectionClosed

pytestmark = [pytest.mark.redis, pytest.mark.slow]

# A long corridor, so the vehicle is still driving when the client disappears.
ROWS = ["." * 60] * 3


def _state(replica: Any, sid: str) -> dict[str, Any]:
    r = httpx.get(replica.url + f"/v1/sessions/{sid}", timeout=30)
    assert r.status_code == 200, r.text
    out: dict[str, Any] = r.json()
    return out


def test_a_client_dropped_mid_subscription_leaves_the_session_consistent(
    replicas: list[Any],
) -> None:
    a, b = replicas
    s = new_session(a.url, map={"rows": ROWS}, start=[0, 1], goal=[59, 1])
    # Closing the already-dead connection on the way out may fail; that is the client's
    # side and not under test.
    with contextlib.suppress(OSError, ConnectionClosed), ws(a, s["id"]) as conn:
        recv(conn)
        conn.send(json.dumps({"type": "obstacles", "upsert": [{"id": "car", "cells": [[30, 0]]}]}))
        recv(conn, until="ack")
        conn.send(json.dumps({"type": "subscribe", "hz": 20}))
        recv(conn, until="command")
        # Vanish without a close frame (a reset): a crashed fleet tool or a cut network.
        linger = struct.pack("ii", 1, 0)
        conn.socket.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, linger)
        conn.socket.close()

    # The server notices and stops stepping for the vanished client.
    deadline = time.monotonic() + 10
    before = _state(b, s["id"])
    while True:
        time.sleep(0.5)
        after = _state(b, s["id"])
        if after["version"] == before["version"]:
            break
        before = after
        assert time.monotonic() < deadline, "the server kept stepping for a closed stream"
    assert after["status"] in {"moving", "waiting"}
    assert after["obstacles"] == 1
    x, y = after["position"]
    assert y == 1 and 0 < x < 59  # it drove, along the corridor, and stopped

    # Both replicas agree, and the session carries on from the same version.
    assert _state(a, s["id"])["version"] == after["version"]
    r = httpx.post(b.url + f"/v1/sessions/{s['id']}/step", json={"moves": 1}, timeout=30,
                   headers={"If-Match": str(after["version"])})  # fmt: skip
    assert r.status_code == 200, r.text
    assert r.json()["version"] == after["version"] + 1
