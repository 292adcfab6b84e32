"""The committed openapi/openapi.json is the app's spec; ids and error responses are stable."""

from __future__ import annotations

import json
import subprocess
import sys

from fastapi.testclient import TestClient
from service_support import ROOT

from service.app import create_app
from service.settings import Settings

OPERATIONS = {
    "create_map",
    "get_map",
    "delete_map",
    "create_session",
    "get_session",
    "delete_session",
    "update_obstacles",
    "set_goal",
    "step_session",
    "get_path",
    "get_activity",
    "healthz",
    "readyz",
    "metrics",
}


def spec() -> dict[str, object]:
    return create_app(Settings()).openapi()


def test_committed_spec_is_current() -> None:
    committed = (ROOT / "openapi" / "openapi.json").read_text()
    assert committed == json.dumps(spec(), indent=2, sort_keys=True) + "\n", (
        "openapi/openapi.json is stale: run python scripts/export_openapi.py"
    )
    check = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "export_openapi.py"), "--check"],
        capture_output=True,
        check=False,
    )
    assert check.returncode == 0, check.stderr


def test_operation_ids_and_problem_responses() -> None:
    s = spec()
    ops = {
        op["operationId"]: op
        for item in s["paths"].values()  # type: ignore[attr-defined]
        for op in item.values()
    }
    assert set(ops) == OPERATIONS
    for name, op in ops.items():
        for status, resp in op["responses"].items():
            if status[0] in "45":
                assert list(resp["content"]) == ["application/problem+json"], (name, status)
                assert resp["content"]["application/problem+json"]["schema"]["$ref"].endswith(
                    "/Problem"
                )
    for name in ("create_session", "update_obstacles", "set_goal", "step_session"):
        assert (
            "422" in ops[name]["responses"]
            and "404" in ops[name]["responses"]
            or name == "create_session"
        )
    assert "409" in ops["update_obstacles"]["responses"]
    assert "HTTPValidationError" not in s["components"]["schemas"]  # type: ignore[index]


def test_every_response_that_sends_an_etag_declares_it(client: TestClient) -> None:
    # The spec is what client generators read: a header it leaves out is one they drop.
    ops = {
        op["operationId"]: op
        for item in spec()["paths"].values()  # type: ignore[attr-defined]
        for op in item.values()
    }
    sid_body = {"map": {"rows": ["...", "...", "..."]}, "start": [0, 0], "goal": [2, 2]}
    created = client.post("/v1/sessions", json=sid_body)
    sid = created.json()["id"]
    sent = {
        ("create_session", "201"): created,
        ("get_session", "200"): client.get(f"/v1/sessions/{sid}"),
        ("update_obstacles", "200"): client.post(
            f"/v1/sessions/{sid}/obstacles", json={"upsert": [{"id": "car", "cells": [[1, 0]]}]}
        ),
        ("set_goal", "200"): client.put(f"/v1/sessions/{sid}/goal", json={"goal": [2, 1]}),
        ("step_session", "200"): client.post(f"/v1/sessions/{sid}/step", json={}),
        ("get_path", "200"): client.get(f"/v1/sessions/{sid}/path"),
    }
    for (name, status), resp in sent.items():
        assert resp.status_code == int(status), (name, resp.text)
        declared = ops[name]["responses"][status].get("headers", {})
        assert ("ETag" in declared) == ("etag" in resp.headers), name


def test_the_spec_asks_for_exactly_one_of_map_and_map_id(client: TestClient) -> None:
    # Regression (an audit): bodies with both or neither matched the spec and got a 422.
    schema = spec()["components"]["schemas"]["SessionCreate"]  # type: ignore[index]
    assert [branch["required"] for branch in schema["oneOf"]] == [["map"], ["map_id"]]
    base = {"start": [0, 0], "goal": [1, 0]}
    for body in (base, {**base, "map_id": "m", "map": {"rows": [".."]}}):
        assert client.post("/v1/sessions", json=body).status_code == 422
