"""Fixtures: a redis-server of our own on a free 127.0.0.1 port (never a system one), and
``python -m service`` replicas pointed at it. Everything started here is stopped here."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx
import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from service.app import create_app  # noqa: E402
from service.settings import Settings  # noqa: E402

with warnings.catch_warnings():
    # starlette 1.x prefers httpx2 for its TestClient; the project depends on httpx.
    warnings.filterwarnings("ignore", message=".*httpx2.*")
    from fastapi.testclient import TestClient

REDIS_SERVER = shutil.which("redis-server")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    skip = pytest.mark.skip(reason="redis-server is not installed")
    for item in items:
        if "redis" in item.keywords and REDIS_SERVER is None:
            item.add_marker(skip)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


class RedisServer:
    """A throw-away ``redis-server``: no RDB/AOF, its own directory, its own port."""

    def __init__(self, *, persist: bool = False) -> None:
        self.persist = persist  # AOF with fsync on every write: survives a SIGKILL
        self.port = free_port()
        self.dir = tempfile.mkdtemp(prefix="planner-redis-")
        self.url = f"redis://127.0.0.1:{self.port}/0"
        self.proc: subprocess.Popen[bytes] | None = None
        self.start()

    def start(self) -> None:
        assert REDIS_SERVER is not None
        self.proc = subprocess.Popen(
            [REDIS_SERVER, "--port", str(self.port), "--bind", "127.0.0.1", "--save", "",
             "--appendonly", "yes" if self.persist else "no", "--appendfsync", "always",
             "--dir", self.dir, "--daemonize", "no", "--loglevel", "warning"],
            stdout=subprocess.DEVNULL,
        )  # fmt: skip
        deadline = time.monotonic() + 10
        while True:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.2) as s:
                    s.sendall(b"PING\r\n")
                    if s.recv(16).startswith(b"+PONG"):
                        return
            except OSError:
                pass
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"redis-server on port {self.port} did not start")
            time.sleep(0.02)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)  # an outage, not a shutdown
            self.proc.wait(timeout=10)
        self.proc = None

    def pause(self) -> None:
        """Stall the server (SIGSTOP): connections stay open, nothing is answered."""
        assert self.proc is not None
        self.proc.send_signal(signal.SIGSTOP)

    def resume(self) -> None:
        assert self.proc is not None
        self.proc.send_signal(signal.SIGCONT)

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.resume()  # a stopped process would wait for SIGKILL all the same, but say so
        self.stop()
        shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture
def redis_server() -> Iterator[RedisServer]:
    """A fresh redis-server per test; stopped (and its directory removed) afterwards."""
    srv = RedisServer()
    try:
        yield srv
    finally:
        srv.close()


@pytest.fixture
def durable_redis() -> Iterator[RedisServer]:
    """A redis-server with an fsync-always AOF, for outage-and-restart tests."""
    srv = RedisServer(persist=True)
    try:
        yield srv
    finally:
        srv.close()


@pytest.fixture(params=["memory", pytest.param("redis", marks=pytest.mark.redis)])
def store_client(request: pytest.FixtureRequest) -> Iterator[TestClient]:
    """The app in-process (TestClient) on the memory store, and on a redis-server of its
    own: a test using it runs against both."""
    if request.param == "redis":
        url = request.getfixturevalue("redis_server").url
    else:
        url = "memory://"
    with TestClient(create_app(Settings(store_url=url, warm_up=False))) as client:
        yield client


class Replica:
    """``python -m service`` (the image's entry command) on a free port."""

    def __init__(self, env: dict[str, str]) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {**os.environ, **env, "PYTHONPATH": str(ROOT), "PLANNER_PORT": str(self.port)}
        self.proc = subprocess.Popen(
            [*entry_command(), "--log-level", "warning"], cwd=ROOT, env=self.env
        )
        deadline = time.monotonic() + 30
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"replica exited with {self.proc.returncode}")
            try:
                if httpx.get(self.url + "/healthz", timeout=1).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                self.kill()
                raise RuntimeError("replica did not start in 30 s")
            time.sleep(0.1)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.kill()


@pytest.fixture
def start_replicas() -> Iterator[Callable[..., list[Replica]]]:
    """``start(redis, n=2, **env)``: replicas sharing one Redis; all stopped afterwards."""
    started: list[Replica] = []

    def start(redis: RedisServer, n: int = 2, **env: str) -> list[Replica]:
        base = {
            "PLANNER_STORE_URL": redis.url,
            "PLANNER_HOST": "127.0.0.1",
            "PLANNER_MAX_SESSIONS": "200",
            "PLANNER_REQUEST_TIME_BUDGET_S": "20",
            "PLANNER_API_KEYS": "",
        }
        out = []
        for _ in range(n):
            out.append(Replica({**base, **env}))
            started.append(out[-1])
        return out

    try:
        yield start
    finally:
        for r in started:
            r.stop()


@pytest.fixture
def replicas(
    redis_server: RedisServer, start_replicas: Callable[..., list[Replica]]
) -> list[Replica]:
    """Two open replicas sharing ``redis_server``."""
    return start_replicas(redis_server)


def entry_command() -> list[str]:
    """What the image runs: plain ``python -m service``, configured by the environment."""
    return [sys.executable, "-m", "service"]


@pytest.fixture
def entry() -> tuple[list[str], Path]:
    """The replicas' entry command and the directory it runs in."""
    return entry_command(), ROOT
