"""Fixtures: the ASGI app in-process (TestClient) and a real uvicorn on 127.0.0.1."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

with warnings.catch_warnings():
    # starlette 1.x prefers httpx2 for its TestClient; the project depends on httpx.
    warnings.filterwarnings("ignore", message=".*httpx2.*")
    from fastapi.testclient import TestClient

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from service.app import create_app  # noqa: E402
from service.client import PlannerClient  # noqa: E402
from service.settings import Settings  # noqa: E402

SMALL = ["........", "..##....", "..##..#.", "......#.", "........"]


@pytest.fixture
def settings() -> Settings:
    return Settings(max_cells=250_000, max_sessions=20, max_body_bytes=1 << 20)


@pytest.fixture
def make_client() -> Iterator[Callable[..., TestClient]]:
    """A TestClient (lifespan entered) for an app built with the given settings overrides."""
    open_clients: list[TestClient] = []

    def make(**overrides: Any) -> TestClient:
        base = {"max_cells": 250_000, "max_sessions": 20, "max_body_bytes": 1 << 20}
        c = TestClient(create_app(Settings(**{**base, **overrides})))
        c.__enter__()
        open_clients.append(c)
        return c

    yield make
    for c in open_clients:
        c.__exit__(None, None, None)


@pytest.fixture
def client(make_client: Callable[..., TestClient]) -> TestClient:
    return make_client()


@pytest.fixture
def api(client: TestClient) -> PlannerClient:
    return PlannerClient(client=client)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


class Server:
    def __init__(self, env: dict[str, str]) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        full_env = {**os.environ, **env, "PYTHONPATH": str(ROOT)}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "service", "--host", "127.0.0.1", "--port", str(self.port),
             "--log-level", "warning"],
            cwd=ROOT,
            env=full_env,
        )
        deadline = time.monotonic() + 30
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode}")
            try:
                if httpx.get(self.url + "/healthz", timeout=1).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                self.stop()
                raise RuntimeError("server did not start in 30 s")
            time.sleep(0.1)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)


@pytest.fixture(scope="module")
def server() -> Iterator[Server]:
    """A real ``python -m service`` process on a free 127.0.0.1 port, always stopped."""
    srv = Server({"PLANNER_MAX_SESSIONS": "200", "PLANNER_REQUEST_TIME_BUDGET_S": "20"})
    try:
        yield srv
    finally:
        srv.stop()
