"""The fleet client against a service that requires API keys: HTTP and the stream."""

from __future__ import annotations

import asyncio
import pickle
from collections.abc import Iterator

import pytest
from service_support import SMALL, free_port
from test_api_settings import KEY, KEYS_ENV, Proc
from websockets.exceptions import InvalidStatus

from service.client import ApiError, AsyncPlannerClient, PlannerClient


@pytest.fixture(scope="module")
def keyed_url() -> Iterator[str]:
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    proc = Proc(PLANNER_PORT=str(port), PLANNER_API_KEYS=KEYS_ENV)
    try:
        proc.wait_healthy(url)
        yield url
    finally:
        proc.stop()
        proc.err.close()


def test_client_without_a_key_is_refused(keyed_url: str) -> None:
    with PlannerClient(keyed_url) as api, pytest.raises(ApiError) as err:
        api.create_map({"rows": SMALL})
    assert err.value.status == 401 and err.value.code == "Unauthorized"


def test_client_with_a_key_uses_http_and_the_stream(keyed_url: str) -> None:
    with PlannerClient(keyed_url, api_key=KEY) as api:
        s = api.create_session(map={"rows": SMALL}, start=[0, 0], goal=[7, 4])
        assert api.step(s["id"])["status"] in {"moving", "arrived"}
        with api.stream(s["id"]) as ws:
            ws.step(1)
            kinds = {ws.recv(timeout=10)["type"] for _ in range(2)}
        assert "command" in kinds


def test_async_client_with_a_key_streams(keyed_url: str) -> None:
    async def main() -> set[str]:
        async with AsyncPlannerClient(keyed_url, api_key=KEY) as api:
            s = await api.create_session(map={"rows": SMALL}, start=[0, 0], goal=[7, 4])
            async with await api.stream(s["id"]) as ws:
                await ws.step(1)
                return {(await asyncio.wait_for(ws.recv(), 10))["type"] for _ in range(2)}

    assert "command" in asyncio.run(main())


def test_a_refused_stream_handshake_raises_the_problem(keyed_url: str) -> None:
    # Regression (an audit): websockets' InvalidStatus came through, not ApiError.
    with PlannerClient(keyed_url, api_key=KEY) as api:
        sid = api.create_session(map={"rows": SMALL}, start=[0, 0], goal=[7, 4])["id"]
    with PlannerClient(keyed_url, api_key="wrong") as api, pytest.raises(ApiError) as err:
        api.stream(sid)
    assert (err.value.status, err.value.code) == (401, "Unauthorized")
    assert err.value.problem["status"] == 401
    # Still websockets' own exception, which callers caught before (a verification).
    assert isinstance(err.value, InvalidStatus) and err.value.response.status_code == 401
    again = pickle.loads(pickle.dumps(err.value))
    assert (again.code, again.response.status_code, str(again)) == (
        "Unauthorized",
        401,
        str(err.value),
    )

    async def main() -> None:
        async with AsyncPlannerClient(keyed_url) as api:
            await api.stream(sid)

    with pytest.raises(ApiError) as aerr:
        asyncio.run(main())
    assert (aerr.value.status, aerr.value.code) == (401, "Unauthorized")
