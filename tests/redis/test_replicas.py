"""Two ``python -m service`` replicas sharing one real redis-server (started by the fixture)."""

from __future__ import annotations

import concurrent.futures
import json
import subprocess
import sys
import time
from typing import Any

import httpx
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import ClientConnection, connect

pytestmark = [pytest.mark.redis, pytest.mark.slow]

ROWS = ["." * 16] * 8
KEY_A, KEY_B = "key-of-tenant-a", "key-of-tenant-b"


def sha(key: str) -> str:
    import hashlib

    return hashlib.sha256(key.encode()).hexdigest()


KEYS_ENV = f"tenant-a:{sha(KEY_A)},tenant-b:{sha(KEY_B)}"


def bearer(key: str | None) -> dict[str, str]:
    return {} if key is None else {"Authorization": f"Bearer {key}"}


def ws(replica: Any, sid: str, key: str | None = None) -> ClientConnection:
    url = replica.url.replace("http://", "ws://") + f"/v1/sessions/{sid}/stream"
    return connect(url, additional_headers=bearer(key), open_timeout=10)


def recv(conn: ClientConnection, *, until: str | None = None, timeout: float = 10) -> Any:
    deadline = time.monotonic() + timeout
    while True:
        msg = json.loads(conn.recv(timeout=max(0.01, deadline - time.monotonic())))
        if until is None or msg["type"] == until:
            return msg


def new_session(url: str, key: str | None = None, **body: Any) -> dict[str, Any]:
    body = {"map": {"rows": ROWS}, "start": [0, 0], "goal": [15, 7], **body}
    r = httpx.post(url + "/v1/sessions", json=body, headers=bearer(key), timeout=30)
    assert r.status_code == 201, r.text
    out: dict[str, Any] = r.json()
    return out


def test_cross_replica_create_step_update_and_stream(replicas: list[Any]) -> None:
    a, b = replicas
    m = httpx.post(a.url + "/v1/maps", json={"rows": ROWS}).json()
    assert httpx.get(b.url + f"/v1/maps/{m['id']}").status_code == 200
    s = new_session(a.url, map_id=m["id"], map=None)
    assert len(s["id"]) >= 32
    assert httpx.get(b.url + f"/v1/maps/{m['id']}").json()["sessions"] == 1
    step = httpx.post(b.url + f"/v1/sessions/{s['id']}/step", json={}, timeout=30).json()
    assert step["version"] == 2
    with ws(a, s["id"]) as conn:
        assert recv(conn)["type"] == "state"
        up = httpx.post(
            b.url + f"/v1/sessions/{s['id']}/obstacles",
            json={"upsert": [{"id": "car", "cells": [[8, 3]]}]},
        )
        assert up.status_code == 200 and up.json()["version"] == 3
        pushed = recv(conn, until="state")
        assert pushed["event"] == "obstacles" and pushed["version"] == 3
        assert pushed["obstacles"] == 1
    got = httpx.get(a.url + f"/v1/sessions/{s['id']}").json()
    assert got["version"] == 3 and got["position"] == step["position"]
    assert httpx.delete(b.url + f"/v1/sessions/{s['id']}").status_code == 204
    assert httpx.get(a.url + f"/v1/sessions/{s['id']}").status_code == 404


def test_sigkill_mid_stream_loses_nothing(replicas: list[Any]) -> None:
    a, b = replicas
    s = new_session(a.url)
    acked: list[int] = []
    with ws(a, s["id"]) as conn:
        recv(conn)
        for i in range(6):
            conn.send(
                json.dumps(
                    {"type": "obstacles", "upsert": [{"id": f"o{i}", "cells": [[4 + i, 6]]}]}
                )
            )
            acked.append(recv(conn, until="ack")["version"])
            conn.send(json.dumps({"type": "step"}))
            cmd = recv(conn, until="command")
            acked.append(cmd["version"])
        conn.send(json.dumps({"type": "step"}))  # in flight when the replica dies
        a.kill()  # SIGKILL
    last = acked[-1]
    state = httpx.get(b.url + f"/v1/sessions/{s['id']}", timeout=30).json()
    assert state["version"] in (last, last + 1)  # the unacknowledged step may or may not land
    assert state["obstacles"] == 6
    with ws(b, s["id"]) as conn:
        first = recv(conn)
        assert first["type"] == "state" and first["version"] == state["version"]
        for _ in range(100):
            conn.send(json.dumps({"type": "step", "version": state["version"]}))
            cmd = recv(conn, until="command")
            assert cmd["version"] == state["version"] + 1
            state["version"] = cmd["version"]
            if cmd["status"] == "arrived":
                break
        assert cmd["position"] == [15, 7]


def test_concurrent_updates_from_both_replicas_none_lost(replicas: list[Any]) -> None:
    a, b = replicas
    s = new_session(a.url, map={"rows": ["." * 40] * 20})
    n = 30

    def upsert(i: int) -> int:
        url = (a if i % 2 else b).url
        r = httpx.post(
            url + f"/v1/sessions/{s['id']}/obstacles",
            json={"upsert": [{"id": f"o{i}", "cells": [[i, 10]]}]},
            timeout=60,
        )
        assert r.status_code == 200, r.text
        version: int = r.json()["version"]
        return version

    with concurrent.futures.ThreadPoolExecutor(12) as pool:
        versions = list(pool.map(upsert, range(n)))
    assert sorted(versions) == list(range(2, n + 2))  # every change got its own version
    final = httpx.get(b.url + f"/v1/sessions/{s['id']}").json()
    assert final["obstacles"] == n and final["version"] == n + 1


def test_redis_outage_503_then_recovery(durable_redis: Any, start_replicas: Any) -> None:
    (a,) = start_replicas(durable_redis, n=1)
    s = new_session(a.url)
    up = httpx.post(
        a.url + f"/v1/sessions/{s['id']}/obstacles",
        json={"upsert": [{"id": "k", "cells": [[3, 3]]}]},
    )
    assert up.json()["version"] == 2
    durable_redis.stop()
    for method, path in (
        ("GET", f"/v1/sessions/{s['id']}"),
        ("POST", f"/v1/sessions/{s['id']}/step"),
        ("POST", "/v1/maps"),
        ("GET", "/readyz"),
    ):
        t0 = time.monotonic()
        body = {"rows": ROWS} if path == "/v1/maps" else ({} if method == "POST" else None)
        r = httpx.request(method, a.url + path, json=body, timeout=15)
        assert time.monotonic() - t0 < 5, path
        assert r.status_code == 503, (path, r.text)
        assert r.json()["code"] == "StoreUnavailable"
    assert httpx.get(a.url + "/healthz").status_code == 200  # alive, just not ready
    durable_redis.start()
    deadline = time.monotonic() + 15
    while httpx.get(a.url + "/readyz").status_code != 200:
        assert time.monotonic() < deadline, "did not recover"
        time.sleep(0.2)
    got = httpx.get(a.url + f"/v1/sessions/{s['id']}").json()
    assert got["version"] == 2 and got["obstacles"] == 1
    assert httpx.post(a.url + f"/v1/sessions/{s['id']}/step", json={}).json()["version"] == 3


# -- tenants and keys -------------------------------------------------------------------


@pytest.fixture
def keyed(redis_server: Any, start_replicas: Any) -> list[Any]:
    return list(start_replicas(redis_server, PLANNER_API_KEYS=KEYS_ENV))


def test_bad_keys_are_401(keyed: list[Any]) -> None:
    a, _ = keyed
    for headers in (
        {},
        bearer("wrong"),
        {"Authorization": f"Basic {KEY_A}"},
        {"Authorization": "Bearer"},
        {"Authorization": f"Bearer {sha(KEY_A)}"},
    ):
        r = httpx.post(a.url + "/v1/maps", json={"rows": ROWS}, headers=headers)
        assert r.status_code == 401, headers
        assert r.json()["code"] == "Unauthorized"
        assert r.headers["www-authenticate"].startswith("Bearer")
    assert httpx.get(a.url + "/healthz").status_code == 200  # probes need no key
    s = new_session(a.url, KEY_A)
    for key in (None, "wrong"):
        with pytest.raises(InvalidStatus) as refused:
            ws(a, s["id"], key).close()
        # As on HTTP (it was a bare 403: the handshake was closed with 1008).
        answer = refused.value.response
        assert answer.status_code == 401 and answer.headers["www-authenticate"].startswith("Bearer")
        assert answer.headers["content-type"] == "application/problem+json"
        assert json.loads(bytes(answer.body))["code"] == "Unauthorized"


def test_tenant_isolation_on_every_endpoint(keyed: list[Any]) -> None:
    a, b = keyed
    m = httpx.post(a.url + "/v1/maps", json={"rows": ROWS}, headers=bearer(KEY_A)).json()
    s = new_session(a.url, KEY_A, map_id=m["id"], map=None)
    missing = "0" * 32
    calls = [
        ("GET", "/v1/maps/{m}", None),
        ("DELETE", "/v1/maps/{m}", None),
        ("GET", "/v1/sessions/{s}", None),
        ("POST", "/v1/sessions/{s}/step", {}),
        ("POST", "/v1/sessions/{s}/obstacles", {"upsert": []}),
        ("PUT", "/v1/sessions/{s}/goal", {"goal": [1, 1]}),
        ("GET", "/v1/sessions/{s}/path", None),
        ("GET", "/v1/sessions/{s}/activity", None),
        ("DELETE", "/v1/sessions/{s}", None),
    ]
    for method, path, body in calls:
        theirs = httpx.request(
            method, b.url + path.format(m=m["id"], s=s["id"]), json=body, headers=bearer(KEY_B)
        )
        absent = httpx.request(
            method, b.url + path.format(m=missing, s=missing), json=body, headers=bearer(KEY_B)
        )
        assert theirs.status_code == absent.status_code == 404, (path, theirs.text)
        t, n = theirs.json(), absent.json()
        assert t["code"] == n["code"]
        assert t["detail"].replace(m["id"], missing).replace(s["id"], missing) == n["detail"]
    with pytest.raises(httpx.HTTPStatusError):
        httpx.post(
            b.url + "/v1/sessions",
            headers=bearer(KEY_B),
            json={"map_id": m["id"], "start": [0, 0], "goal": [3, 3]},
        ).raise_for_status()
    closes = []
    for sid in (s["id"], missing):
        with ws(b, sid, KEY_B) as conn:
            err = recv(conn)
            assert err["type"] == "error" and err["code"] == "SessionNotFound"
            with pytest.raises(ConnectionClosed):
                conn.recv(timeout=5)
            closes.append(conn.close_code)
    assert closes[0] == closes[1] == 4404
    # the owner still sees everything intact
    got = httpx.get(a.url + f"/v1/sessions/{s['id']}", headers=bearer(KEY_A)).json()
    assert got["version"] == 1
    with ws(a, s["id"], KEY_A) as conn:
        assert recv(conn)["type"] == "state"


def test_rate_limit_per_key(redis_server: Any, start_replicas: Any) -> None:
    (a,) = start_replicas(
        redis_server,
        n=1,
        PLANNER_API_KEYS=KEYS_ENV,
        PLANNER_RATE_LIMIT_PER_S="0.5",
        PLANNER_RATE_LIMIT_BURST="3",
    )
    codes = [httpx.get(a.url + "/v1/maps/x", headers=bearer(KEY_A)) for _ in range(4)]
    assert [r.status_code for r in codes] == [404, 404, 404, 429]
    limited = codes[-1]
    assert limited.json()["code"] == "RateLimited"
    assert int(limited.headers["retry-after"]) >= 1
    # another key has its own bucket
    assert httpx.get(a.url + "/v1/maps/x", headers=bearer(KEY_B)).status_code == 404
    # and a stream's handshake is limited the same way, with the same answer
    with pytest.raises(InvalidStatus) as refused:
        ws(a, "x", KEY_A).close()
    assert refused.value.response.status_code == 429
    assert int(refused.value.response.headers["retry-after"]) >= 1


def test_refuses_an_open_non_loopback_bind(redis_server: Any, entry: Any) -> None:
    cmd, root = entry
    env = {
        "PLANNER_STORE_URL": redis_server.url,
        "PLANNER_API_KEYS": "",
        "PLANNER_HOST": "0.0.0.0",
        "PLANNER_PORT": "0",
        "PYTHONPATH": str(root),
        "PATH": "/usr/bin:/bin",
    }
    p = subprocess.run(cmd, env=env, cwd=root, capture_output=True, text=True, timeout=60)
    assert p.returncode != 0
    assert "refusing to bind 0.0.0.0 without API keys" in p.stderr


def test_hash_key_subcommand() -> None:
    p = subprocess.run(
        [sys.executable, "-m", "service", "hash-key", "--tenant", "a"],
        input="secret\n",
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 0 and p.stdout.strip() == f"a:{sha('secret')}"
