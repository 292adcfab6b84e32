"""Fixtures: the ASGI app in-process (TestClient) and a real uvicorn on 127.0.0.1."""

from __future__ import annotations

import sys
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

with warnings.catch_warnings():
    # starlette 1.x prefers httpx2 for its TestClient; the project depends on httpx.
    warnings.filterwarnings("ignore", message=".*httpx2.*")
    from fastapi.testclient import TestClient

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from service_support import Server  # noqa: E402

from service.app import create_app  # noqa: E402
from service.client import PlannerClient  # noqa: E402
from service.settings import Settings  # noqa: E402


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


@pytest.fixture(scope="module")
def server() -> Iterator[Server]:
    """A real ``python -m service`` process on a free 127.0.0.1 port, always stopped."""
    with Server({"PLANNER_MAX_SESSIONS": "200", "PLANNER_REQUEST_TIME_BUDGET_S": "20"}) as srv:
        yield srv
