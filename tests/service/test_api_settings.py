"""Settings reach the real entry point: ``python -m service`` binds where the environment
(or a flag) says, refuses an open non-loopback bind, and logs JSON lines with request ids."""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import anyio.to_thread
import httpx
import pytest
from fastapi.testclient import TestClient
from service_support import ROOT, SMALL, free_port

from service import logs
from service.__main__ import unknown_settings
from service.app import _shown_store, create_app
from service.middleware import REQUEST_ID
from service.settings import Settings
from service.store import open_store

pytestmark = pytest.mark.slow

KEY = "a-long-enough-test-key"
KEYS_ENV = f"tenant-a:{hashlib.sha256(KEY.encode()).hexdigest()}"


def _env(**env: str) -> dict[str, str]:
    base = {k: v for k, v in os.environ.items() if not k.startswith("PLANNER_")}
    return {**base, "PYTHONPATH": str(ROOT), **env}


class Proc:
    """``python -m service`` with its stderr in a file (the logs); always stopped."""

    def __init__(self, *args: str, **env: str) -> None:
        self.err = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "service", *args], cwd=ROOT, env=_env(**env),
            stdout=subprocess.DEVNULL, stderr=self.err,
        )  # fmt: skip

    def wait_healthy(self, url: str, timeout: float = 30) -> None:
        deadline = time.monotonic() + timeout
        while True:
            assert self.proc.poll() is None, f"exited {self.proc.returncode}: {self.stderr()}"
            try:
                if httpx.get(url + "/healthz", timeout=1).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            assert time.monotonic() < deadline, "did not start in time"
            time.sleep(0.1)

    def stderr(self) -> str:
        self.err.seek(0)
        return self.err.read()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)


@pytest.fixture
def start() -> Iterator[Callable[..., Proc]]:
    started: list[Proc] = []

    def run(*args: str, **env: str) -> Proc:
        started.append(Proc(*args, **env))
        return started[-1]

    yield run
    for p in started:
        p.stop()
        p.err.close()


def refused(url: str) -> bool:
    try:
        httpx.get(url + "/healthz", timeout=1)
    except httpx.TransportError:
        return True
    return False


def run_to_exit(*args: str, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "service", *args], cwd=ROOT, env=_env(**env),
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip


# -- the bind -----------------------------------------------------------------------------


def test_env_host_and_port_are_the_bind(start: Callable[..., Proc]) -> None:
    port = free_port()
    p = start(PLANNER_HOST="127.0.0.2", PLANNER_PORT=str(port))
    p.wait_healthy(f"http://127.0.0.2:{port}")
    assert refused(f"http://127.0.0.1:{port}")  # really 127.0.0.2, not the default host


def test_port_flag_overrides_the_env(start: Callable[..., Proc]) -> None:
    env_port, flag_port = free_port(), free_port()
    p = start("--port", str(flag_port), PLANNER_PORT=str(env_port))
    p.wait_healthy(f"http://127.0.0.1:{flag_port}")
    assert refused(f"http://127.0.0.1:{env_port}")


def test_open_non_loopback_bind_is_refused() -> None:
    p = run_to_exit(PLANNER_HOST="0.0.0.0", PLANNER_PORT=str(free_port()))
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [
        "refusing to bind 0.0.0.0 without API keys: set PLANNER_API_KEYS "
        "(or PLANNER_ALLOW_OPEN=true to serve unauthenticated on purpose)"
    ]


@pytest.mark.parametrize("env", [{"PLANNER_ALLOW_OPEN": "true"}, {"PLANNER_API_KEYS": KEYS_ENV}])
def test_non_loopback_bind_when_allowed_or_keyed(
    env: dict[str, str], start: Callable[..., Proc]
) -> None:
    port = free_port()
    start(PLANNER_HOST="0.0.0.0", PLANNER_PORT=str(port), **env).wait_healthy(
        f"http://127.0.0.1:{port}"
    )


def test_a_plain_text_key_fails_at_start_up_without_echoing_it() -> None:
    p = run_to_exit(PLANNER_API_KEYS="tenant-a:hunter2-plain", PLANNER_PORT=str(free_port()))
    assert p.returncode == 2
    assert "PLANNER_API_KEYS" in p.stderr and "sha256" in p.stderr
    assert "hunter2" not in p.stderr


def test_keys_are_required_on_every_route_and_the_stream(start: Callable[..., Proc]) -> None:
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    start(PLANNER_PORT=str(port), PLANNER_API_KEYS=KEYS_ENV).wait_healthy(url)
    r = httpx.post(url + "/v1/maps", json={"rows": SMALL})
    assert r.status_code == 401 and r.json()["code"] == "Unauthorized"
    assert r.headers["www-authenticate"].startswith("Bearer")
    ok = httpx.post(url + "/v1/maps", json={"rows": SMALL},
                    headers={"Authorization": f"Bearer {KEY}"})  # fmt: skip
    assert ok.status_code == 201
    assert httpx.get(url + "/readyz").status_code == 200  # probes stay open


# -- logs ---------------------------------------------------------------------------------


def test_json_logs_carry_the_request_id(start: Callable[..., Proc]) -> None:
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    p = start(PLANNER_PORT=str(port))
    p.wait_healthy(url)
    r = httpx.get(url + "/v1/sessions/nope", headers={REQUEST_ID: "trace-123"})
    assert r.status_code == 404 and r.headers[REQUEST_ID] == "trace-123"
    generated = httpx.get(url + "/v1/maps/nope").headers[REQUEST_ID]
    assert len(generated) == 16
    p.stop()
    records = [json.loads(line) for line in p.stderr().splitlines() if line.strip()]
    assert all({"ts", "level", "logger", "msg"} <= rec.keys() for rec in records)
    assert any(rec["logger"].startswith("uvicorn") for rec in records)  # uvicorn's too
    assert any("no API keys" in rec["msg"] for rec in records)  # the open-service warning
    (line,) = [rec for rec in records if rec.get("request_id") == "trace-123"]
    assert line["method"] == "GET" and line["path"] == "/v1/sessions/nope"
    assert line["status"] == 404 and line["session_id"] == "nope"
    assert line["duration_ms"] >= 0 and line["logger"] == "service.access"
    assert [rec["path"] for rec in records if rec.get("request_id") == generated] == [
        "/v1/maps/nope"
    ]


def test_the_kernels_are_warmed_up_at_start_up(start: Callable[..., Proc]) -> None:
    port = free_port()
    p = start(PLANNER_PORT=str(port))
    p.wait_healthy(f"http://127.0.0.1:{port}")
    # From numba's cache (earlier tests filled it) this takes ~1 s; cold, about 2 minutes.
    deadline = time.monotonic() + 300
    while "planner kernels ready" not in p.stderr():
        assert time.monotonic() < deadline, p.stderr()
        time.sleep(0.1)
    (rec,) = [json.loads(ln) for ln in p.stderr().splitlines() if "kernels ready" in ln]
    assert rec["logger"] == "service" and rec["level"] == "info"


def test_text_logs_when_asked(start: Callable[..., Proc]) -> None:
    port = free_port()
    p = start(PLANNER_PORT=str(port), PLANNER_LOG_FORMAT="text")
    p.wait_healthy(f"http://127.0.0.1:{port}")
    httpx.get(f"http://127.0.0.1:{port}/v1/maps/x", headers={REQUEST_ID: "t-1"})
    p.stop()
    (line,) = [ln for ln in p.stderr().splitlines() if "request_id=t-1" in ln]
    assert " info service.access GET /v1/maps/x 404 " in line and "status=404" in line


@pytest.mark.parametrize("fmt", ["text", "json"])
def test_a_path_cannot_forge_log_lines(start: Callable[..., Proc], fmt: str) -> None:
    # Regression (an audit): in text logs a %0a in the path was decoded and written raw,
    # so "GET /v1/maps/zz\n<ts> error service.access FORGED" made a line of its own;
    # JSON logs wrote U+0085 and U+2028 raw, where splitlines() breaks too.
    port = free_port()
    p = start(PLANNER_PORT=str(port), PLANNER_LOG_FORMAT=fmt, PLANNER_WARM_UP="false")
    p.wait_healthy(f"http://127.0.0.1:{port}")
    for path in ("zz%0aFORGED%1b[31m", "zz%C2%85FORGED%E2%80%A8FORGED"):
        r = httpx.get(f"http://127.0.0.1:{port}/v1/maps/{path}", headers={REQUEST_ID: "f-1"})
        assert r.status_code == 404
    p.stop()
    text = p.stderr()
    forged = [ln for ln in text.splitlines() if "FORGED" in ln]
    assert len(forged) == 2 and all("/v1/maps/zz" in ln for ln in forged), forged
    assert "\x1b" not in text  # no raw escape reaches a terminal either
    if fmt == "json":
        assert all(json.loads(ln) for ln in text.splitlines() if ln.strip())


def _capture(caplog: pytest.LogCaptureFixture) -> list[dict[str, Any]]:
    fmt = logs.JsonFormatter()
    return [json.loads(fmt.format(r)) for r in caplog.records if r.name == "service.access"]


def test_request_id_round_trip_in_process(
    make_client: Callable[..., TestClient], caplog: pytest.LogCaptureFixture
) -> None:
    c = make_client(api_keys=KEYS_ENV)
    auth = {"Authorization": f"Bearer {KEY}"}
    with caplog.at_level(logging.DEBUG, logger="service"):
        sid = c.post("/v1/sessions", json={"map": {"rows": SMALL}, "start": [0, 0],
                                           "goal": [7, 4]},
                     headers={**auth, REQUEST_ID: "new-1"}).json()["id"]  # fmt: skip
        r = c.post(f"/v1/sessions/{sid}/step", json={}, headers={**auth, REQUEST_ID: "abc.1"})
        forged = c.get("/healthz", headers={REQUEST_ID: 'x"\n{"level": "error"}'})
        refused = c.get(f"/v1/sessions/{sid}", headers={REQUEST_ID: "nokey"})
        with c.websocket_connect(f"/v1/sessions/{sid}/stream",
                                 headers={**auth, REQUEST_ID: "ws-1"}) as ws:  # fmt: skip
            assert ws.receive_json()["type"] == "state"
    assert r.headers[REQUEST_ID] == "abc.1" and refused.status_code == 401
    assert forged.headers[REQUEST_ID] != 'x"\n{"level": "error"}'  # replaced, not echoed
    lines = {rec["request_id"]: rec for rec in _capture(caplog)}
    created = lines["new-1"]  # the id is bound once it exists, before the route returns
    assert created["session_id"] == sid and created["status"] == 201
    step = lines["abc.1"]
    assert step["session_id"] == sid and step["status"] == 200 and step["method"] == "POST"
    assert lines[forged.headers[REQUEST_ID]]["level"] == "debug"  # probes are quiet
    assert lines["ws-1"]["method"] == "WS" and lines["ws-1"]["session_id"] == sid
    # The key's tenant on every line of an authenticated request; none on a refused one.
    assert [lines[k]["tenant"] for k in ("new-1", "abc.1", "ws-1")] == ["tenant-a"] * 3
    assert "tenant" not in lines["nokey"] and "tenant" not in lines[forged.headers[REQUEST_ID]]


def test_handler_logs_carry_the_request_id(make_client: Callable[..., TestClient]) -> None:
    c = make_client()
    out = io.StringIO()
    handler = logging.StreamHandler(out)
    handler.setFormatter(logs.JsonFormatter())
    inner = logging.getLogger("service.test")
    inner.addHandler(handler)

    def in_a_worker() -> None:
        inner.warning("inside the handler")

    async def boom() -> None:
        await anyio.to_thread.run_sync(in_a_worker)

    c.app.router.add_api_route("/boom", boom)  # type: ignore[attr-defined]
    try:
        c.get("/boom", headers={REQUEST_ID: "inner-1"})
    finally:
        inner.removeHandler(handler)
    rec = json.loads(out.getvalue())
    assert rec["request_id"] == "inner-1" and rec["msg"] == "inside the handler"
    assert rec["path"] == "/boom" and rec["level"] == "warning"
    assert logs.context() == {}  # nothing leaks out of the request


def test_a_bug_is_logged_with_its_own_request_id() -> None:
    # An audit: the traceback of a 500 (logged by Starlette's outermost middleware, after
    # the request log's) carried the previous request's id, method and path on a kept-alive
    # connection, or none.
    app = create_app(Settings(warm_up=False))
    out = io.StringIO()
    handler = logging.StreamHandler(out)
    handler.setFormatter(logs.JsonFormatter())
    errors = logging.getLogger("service.errors")
    errors.addHandler(handler)

    async def bug() -> None:
        raise RuntimeError("a bug")

    app.router.add_api_route("/bug", bug)
    try:
        with TestClient(app, raise_server_exceptions=False) as c:
            assert c.get("/healthz", headers={REQUEST_ID: "before-1"}).status_code == 200
            r = c.get("/bug", headers={REQUEST_ID: "bug-1"})
    finally:
        errors.removeHandler(handler)
    assert r.status_code == 500 and r.json()["code"] == "InternalError"
    (rec,) = [json.loads(line) for line in out.getvalue().splitlines()]
    assert rec["msg"] == "unhandled error on GET /bug" and "RuntimeError: a bug" in rec["exc"]
    assert (rec["request_id"], rec["path"], rec["method"]) == ("bug-1", "/bug", "GET")


def test_settings_reject_bad_values() -> None:
    with pytest.raises(ValueError, match="sha256"):
        Settings(api_keys="a:plain")
    with pytest.raises(ValueError):
        Settings(rate_limit_burst=0)
    with pytest.raises(ValueError):
        Settings(log_format="xml")  # type: ignore[arg-type]
    assert Settings(api_keys=KEYS_ENV, rate_limit_per_s=2).rate_limit_burst == 20


def test_open_app_warns_and_uses_the_default_tenant(
    make_client: Callable[..., TestClient], caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.WARNING, logger="service"):
        c = make_client()
    assert "no API keys configured" in caplog.text
    assert c.post("/v1/maps", json={"rows": SMALL}).status_code == 201


def test_keys_in_process_401_and_rate_limit(make_client: Callable[..., TestClient]) -> None:
    c = make_client(api_keys=KEYS_ENV, rate_limit_per_s=0.01, rate_limit_burst=2)
    assert c.get("/v1/maps/x").json()["code"] == "Unauthorized"
    auth = {"Authorization": f"Bearer {KEY}"}
    assert [c.get("/v1/maps/x", headers=auth).status_code for _ in range(3)] == [404, 404, 429]
    limited = c.get("/v1/maps/x", headers=auth)
    assert limited.json()["code"] == "RateLimited" and int(limited.headers["retry-after"]) >= 1
    assert "Retry-After" in str(Path(ROOT / "openapi" / "openapi.json").read_text())


def test_a_body_that_stops_arriving_gets_408(start: Callable[..., Proc]) -> None:
    # Regression (an audit): a Content-Length of 100 with 2 bytes sent was waited for
    # forever (90 s and counting); uvicorn itself has no body timeout.
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    p = start(PLANNER_PORT=str(port), PLANNER_BODY_TIMEOUT_S="0.5", PLANNER_WARM_UP="false")
    p.wait_healthy(url)
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(
            b"POST /v1/maps HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            b"Content-Length: 100\r\n\r\n{}"
        )
        t0 = time.monotonic()
        reply = b""
        while chunk := s.recv(65536):  # the server closes after answering
            reply += chunk
    assert time.monotonic() - t0 < 5
    head, _, body = reply.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 408 ") and b"application/problem+json" in head
    problem = json.loads(body)
    assert problem["code"] == "RequestTimeout" and problem["errors"][0]["loc"] == ["body"]
    assert problem["errors"][0]["input"] == "<2 bytes>"
    # A whole body is read as before.
    assert httpx.post(url + "/v1/maps", json={"rows": ["...."]}).status_code == 201


# -- start-up checks and shutdown (an operations audit, session 23) -----------------------


@pytest.mark.parametrize(
    ("env", "named"),
    [
        ({"PLANNER_SESSION_TTL_S": "inf"}, "PLANNER_SESSION_TTL_S"),
        ({"PLANNER_SESSION_TTL_S": "1e300"}, "PLANNER_SESSION_TTL_S"),
        ({"PLANNER_REQUEST_TIME_BUDGET_S": "nan"}, "finite"),
        ({"PLANNER_STORE_URL": "redis://127.0.0.1:abc/0"}, "Port could not be cast"),
        ({"PLANNER_STORE_URL": "redis://u:s3cret@127.0.0.1:abc/0"}, "PLANNER_STORE_URL"),
        ({"PLANNER_STORE_URL": "redis://127.0.0.1:6379/zero"}, "must be a number"),
        ({"PLANNER_STORE_URL": "http://u:s3cret@h:1/0"}, "got 'http'"),
        ({"PLANNER_STORE_URL": "u:s3cret@h:1/0"}, "got no scheme"),
        ({"PLANNER_STORE_TIMEOUT_S": "0"}, "PLANNER_STORE_TIMEOUT_S"),
        ({"PLANNER_SHUTDOWN_TIMEOUT_S": "-1"}, "PLANNER_SHUTDOWN_TIMEOUT_S"),
        ({"PLANNER_HOST": "bad host name", "PLANNER_ALLOW_OPEN": "true"}, "cannot bind"),
    ],
)
def test_a_bad_setting_stops_start_up_with_a_message(env: dict[str, str], named: str) -> None:
    # Regressions: a port of "abc" and an unresolvable host passed the checks and start-up
    # died with a traceback; a TTL of inf passed, and every create then answered 500.
    p = run_to_exit(PLANNER_PORT=str(free_port()), PLANNER_WARM_UP="false", **env)
    assert p.returncode == 2, p.stderr
    assert named in p.stderr and "Traceback" not in p.stderr
    assert "s3cret" not in p.stderr


def test_a_key_without_a_tenant_is_not_echoed() -> None:
    # Regression: "api_keys[0]: expected 'tenant:<sha256 hex>', got 'plaintextkey'".
    for keys in ("plaintextkey", "my-secret:key:with:colons"):
        p = run_to_exit(PLANNER_API_KEYS=keys, PLANNER_PORT=str(free_port()))
        assert p.returncode == 2 and "PLANNER_API_KEYS" in p.stderr
        assert "plaintextkey" not in p.stderr and "secret" not in p.stderr


def test_unknown_settings_are_warned_about_with_a_guess() -> None:
    env = {"PLANNER_STORE_ULR": "redis://x", "PLANNER_MAX_CELL": "9", "PLANNER_PORT": "1"}
    assert unknown_settings({**env, "HOME": "/"}) == [
        ("PLANNER_MAX_CELL", "PLANNER_MAX_CELLS"),
        ("PLANNER_STORE_ULR", "PLANNER_STORE_URL"),
    ]
    assert unknown_settings({"PLANNER_ZZZ": "1"}) == [("PLANNER_ZZZ", None)]
    # pydantic-settings reads names in any case; scripts/_env.sh reads PLANNER_VENV.
    assert unknown_settings({"PLANNER_Log_Format": "text", "PLANNER_VENV": ".v"}) == []
    # pydantic-settings lower-cases a name; "ſ".upper() is "S", so it must not match.
    assert unknown_settings({"PLANNER_ſTORE_URL": "x"}) == [
        ("PLANNER_ſTORE_URL", "PLANNER_STORE_URL")
    ]
    assert unknown_settings({"planner_log_formt": "x"}) == [
        ("planner_log_formt", "PLANNER_LOG_FORMAT")
    ]


def test_start_up_logs_the_store_and_unknown_settings(start: Callable[..., Proc]) -> None:
    port = free_port()
    p = start(PLANNER_PORT=str(port), PLANNER_WARM_UP="false", PLANNER_STORE_ULR="redis://x")
    p.wait_healthy(f"http://127.0.0.1:{port}")
    p.stop()
    lines = [json.loads(line) for line in p.stderr().splitlines() if line.startswith("{")]
    msgs = [line["msg"] for line in lines]
    assert "store: memory://" in msgs
    assert (
        "PLANNER_STORE_ULR is not a setting and is ignored (did you mean PLANNER_STORE_URL?)"
        in msgs
    )
    assert not any("color_message" in line for line in lines)  # uvicorn's ANSI copy


def test_the_store_url_is_logged_without_its_password() -> None:
    assert _shown_store("redis://u:pw@h:6380/1") == "redis://u:***@h:6380/1"
    assert _shown_store("rediss://:pw@h/0") == "rediss://:***@h/0"
    assert _shown_store("redis://h:6379/0") == "redis://h:6379/0"
    assert _shown_store("redis://:pw@[::1]:6379/0") == "redis://:***@[::1]:6379/0"
    assert _shown_store("redis://h/0?password=top&db=1") == "redis://h/0?password=***&db=1"


def test_shutdown_waits_for_a_trickled_body_only_so_long(start: Callable[..., Proc]) -> None:
    # Regression: a client sending a byte every few seconds (under the body timeout) kept
    # the process alive 40 s after SIGTERM, past compose's stop_grace_period.
    port = free_port()
    p = start(PLANNER_PORT=str(port), PLANNER_WARM_UP="false", PLANNER_SHUTDOWN_TIMEOUT_S="1")
    p.wait_healthy(f"http://127.0.0.1:{port}")
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(
            b"POST /v1/maps HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            b"Content-Length: 1000\r\n\r\n{"
        )
        time.sleep(0.3)
        p.proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        while p.proc.poll() is None and time.monotonic() - t0 < 15:
            s.sendall(b" ")  # a byte at a time, well within the body timeout
            time.sleep(0.2)
        assert p.proc.poll() is not None, "still running 15 s after SIGTERM"
        assert time.monotonic() - t0 < 5


def test_the_store_timeout_reaches_the_redis_client() -> None:
    store = open_store(
        "redis://127.0.0.1:1/0", max_sessions=1, max_maps=1, session_ttl_s=1, timeout_s=7.5
    )
    kwargs = store.client.connection_pool.connection_kwargs  # type: ignore[attr-defined]
    assert kwargs["socket_timeout"] == kwargs["socket_connect_timeout"] == 7.5
    assert Settings().store_timeout_s == 5.0


def test_a_stream_line_says_its_close_code_and_the_client(
    make_client: Callable[..., TestClient], caplog: pytest.LogCaptureFixture
) -> None:
    # A stream the server closed was logged as "WS ... 101" alone (an audit).
    c = make_client()
    with caplog.at_level(logging.INFO, logger="service"):
        with c.websocket_connect("/v1/sessions/nope/stream", headers={REQUEST_ID: "ws-x"}) as ws:
            assert ws.receive_json()["code"] == "SessionNotFound"
        c.get("/v1/maps/nope", headers={REQUEST_ID: "http-x"})
        sid = c.post("/v1/sessions", json={"map": {"rows": SMALL}, "start": [0, 0],
                                           "goal": [7, 4]}).json()["id"]  # fmt: skip
        with c.websocket_connect(f"/v1/sessions/{sid}/stream", headers={REQUEST_ID: "ws-y"}) as ws:
            assert ws.receive_json()["type"] == "state"
            ws.close(code=4000)  # the client closes this one
        time.sleep(0.2)  # the server's task notices the close
    lines = {rec["request_id"]: rec for rec in _capture(caplog)}
    assert lines["ws-x"]["status"] == 101 and lines["ws-x"]["close_code"] == 4404
    assert lines["ws-y"]["close_code"] == 4000
    assert lines["http-x"]["client"] == "testclient" and "close_code" not in lines["http-x"]
