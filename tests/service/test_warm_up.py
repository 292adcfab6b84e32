"""The service compiles the planner's kernels at start-up, in the background, unless told
not to (``PLANNER_WARM_UP=false``); a failing warm-up is logged and the service serves."""

from __future__ import annotations

import threading
from collections.abc import Callable

import pytest
from fastapi.testclient import TestClient

import service.app as app_module


def _record(calls: list[str], done: threading.Event) -> Callable[[], float]:
    def fake() -> float:
        calls.append(threading.current_thread().name)
        done.set()
        return 0.0

    return fake


def test_start_up_warms_the_kernels_in_a_thread(
    monkeypatch: pytest.MonkeyPatch, make_client: Callable[..., TestClient]
) -> None:
    calls: list[str] = []
    done = threading.Event()
    monkeypatch.setattr(app_module, "warm_up", _record(calls, done))
    client = make_client()
    assert done.wait(10)
    assert calls == ["planner-warm-up"]
    assert client.get("/healthz").status_code == 200


def test_warm_up_can_be_turned_off(
    monkeypatch: pytest.MonkeyPatch, make_client: Callable[..., TestClient]
) -> None:
    calls: list[str] = []
    monkeypatch.setattr(app_module, "warm_up", _record(calls, threading.Event()))
    make_client(warm_up=False).get("/healthz")
    assert calls == []


def test_a_failing_warm_up_is_logged_and_the_service_serves(
    monkeypatch: pytest.MonkeyPatch,
    make_client: Callable[..., TestClient],
    caplog: pytest.LogCaptureFixture,
) -> None:
    done = threading.Event()

    def broken() -> float:
        done.set()
        raise RuntimeError("no compiler")

    monkeypatch.setattr(app_module, "warm_up", broken)
    client = make_client()
    assert done.wait(10)
    for _ in range(100):  # the log record follows the exception in that thread
        if any("warming up" in r.getMessage() for r in caplog.records):
            break
        threading.Event().wait(0.05)
    (record,) = [r for r in caplog.records if "warming up" in r.getMessage()]
    assert record.levelname == "ERROR" and record.exc_info is not None
    r = client.post("/v1/sessions", json={"map": {"rows": ["...", "..."]}, "start": [0, 0],
                                          "goal": [2, 1]})  # fmt: skip
    assert r.status_code == 201
    assert client.get(f"/v1/sessions/{r.json()['id']}/path").json()["status"] == "arrived"
