"""Python client for fleet tools: ``PlannerClient`` (sync), ``AsyncPlannerClient`` and the
WebSocket stream of a session.

>>> with PlannerClient("http://127.0.0.1:8000") as api:  # doctest: +SKIP
...     s = api.create_session(map={"rows": ["....", ".#..", "...."]}, start=[0, 0], goal=[3, 2])
...     while api.step(s["id"])["status"] not in ("arrived", "unreachable"):
...         pass

Errors the service answers come back as ``ApiError`` carrying the problem+json body
(``.status``, ``.code``, ``.detail``, ``.problem``, ``.headers``, ``.retry_after``), a
refused stream handshake included. Transport failures are httpx's (``httpx.ConnectError``,
``httpx.TimeoutException``) and, on a stream, websockets' (``ConnectionClosed``).
"""

from __future__ import annotations

import asyncio
import json
import numbers
from collections.abc import (
    AsyncIterator,
    Callable,
    Coroutine,
    Generator,
    Iterable,
    Iterator,
    Mapping,
    Sequence,
)
from dataclasses import dataclass
from types import TracebackType
from typing import Any
from urllib.parse import quote

import httpx
from websockets.exceptions import InvalidStatus

__all__ = [
    "ApiError",
    "AsyncPlannerClient",
    "AsyncStream",
    "OpeningStream",
    "PlannerClient",
    "StreamRefused",
    "SyncStream",
]

Json = dict[str, Any]
CellLike = Sequence[int]
MessageId = str | int


class ApiError(Exception):
    """A problem+json error answer (or a non-JSON error) from the service.

    ``retry_after`` is the answer's ``Retry-After`` in seconds (429 ``RateLimited``, 503
    ``SessionBusy``), else None.
    """

    def __init__(
        self, status: int, problem: Json, headers: Mapping[str, str] | None = None
    ) -> None:
        self.status = status
        self.problem = problem
        self.headers = httpx.Headers(headers or {})
        self.code: str = str(problem.get("code", f"HTTP{status}"))
        self.detail: str = str(problem.get("detail", ""))
        # Exception's, not the next class's: StreamRefused's other base takes a response.
        Exception.__init__(self, f"{status} {self.code}: {self.detail}")

    def __reduce__(self) -> tuple[Any, ...]:  # pickle and copy rebuild it from these
        return (type(self), (self.status, self.problem, dict(self.headers)))

    @property
    def retry_after(self) -> float | None:
        try:
            return float(self.headers["retry-after"])
        except (KeyError, ValueError):
            return None  # absent, or an HTTP date, which this service never sends


def _problem(status: int, body: bytes, headers: Mapping[str, str]) -> ApiError:
    try:
        problem = json.loads(body)
    except ValueError:
        problem = {"detail": body.decode("utf-8", "replace")}
    return ApiError(status, problem if isinstance(problem, dict) else {}, headers)


@dataclass(frozen=True)
class _Call:
    method: str
    path: str
    body: Any = None
    headers: dict[str, str] | None = None
    params: dict[str, str] | None = None


def _if_match(version: int | None) -> dict[str, str] | None:
    return None if version is None else {"If-Match": f'"{version}"'}


def _cell(c: CellLike) -> Any:
    """A cell as JSON can carry it: numpy scalars as Python numbers, and nothing else
    changed, so a fraction, a bool or a third coordinate reaches the server, which names
    it (int() truncated 0.7 to 0 and took True for 1)."""
    if isinstance(c, str | bytes) or not isinstance(c, Iterable):
        return c
    return [_number(v) for v in c]


def _number(v: Any) -> Any:
    if v is None or isinstance(v, bool | int | float | str):
        return v
    if getattr(v, "shape", None) == () and callable(getattr(v, "item", None)):
        return v.item()  # a numpy scalar (int64, float32, bool_), which json cannot write
    if isinstance(v, numbers.Integral):
        return int(v)
    return v


def _upserts(upsert: Sequence[Json] | None) -> list[Any]:
    """Obstacle upserts as JSON can carry them: cells as ``_cell`` sends them, and a
    numpy ``ttl_s`` as a Python number."""
    return [_upsert(u) for u in upsert or ()]


def _upsert(u: Any) -> Any:
    if not isinstance(u, Mapping):
        return u  # the server names what is wrong with it
    out = {k: _number(v) for k, v in u.items()}
    cells = u.get("cells")
    if isinstance(cells, Iterable) and not isinstance(cells, str | bytes):
        out["cells"] = [_cell(c) for c in cells]
    return out


def _seg(value: str) -> str:
    """``value`` as one path segment: a "/", "?" or ".." in an id reached another
    resource (deleting session "../maps/<id>" deleted the map)."""
    q = quote(str(value), safe="")
    return q.replace(".", "%2E") if q in {".", ".."} else q


class _Api:
    """The calls, as data; the sync and async clients only differ in how they send them."""

    @staticmethod
    def create_map(map: Json) -> _Call:
        return _Call("POST", "/v1/maps", map)

    @staticmethod
    def get_map(map_id: str) -> _Call:
        return _Call("GET", f"/v1/maps/{_seg(map_id)}")

    @staticmethod
    def delete_map(map_id: str) -> _Call:
        return _Call("DELETE", f"/v1/maps/{_seg(map_id)}")

    @staticmethod
    def create_session(
        start: CellLike,
        goal: CellLike,
        map: Json | None,
        map_id: str | None,
        params: Json | None,
    ) -> _Call:
        body: Json = {"start": _cell(start), "goal": _cell(goal)}
        if map is not None:
            body["map"] = map
        if map_id is not None:
            body["map_id"] = map_id
        if params:
            body["params"] = params
        return _Call("POST", "/v1/sessions", body)

    @staticmethod
    def get_session(sid: str) -> _Call:
        return _Call("GET", f"/v1/sessions/{_seg(sid)}")

    @staticmethod
    def delete_session(sid: str, if_match: int | None) -> _Call:
        return _Call("DELETE", f"/v1/sessions/{_seg(sid)}", headers=_if_match(if_match))

    @staticmethod
    def update_obstacles(
        sid: str,
        upsert: Sequence[Json] | None,
        remove: Sequence[str] | None,
        clear: bool,
        if_match: int | None,
    ) -> _Call:
        body = {"upsert": _upserts(upsert), "remove": list(remove or ()), "clear": clear}
        return _Call("POST", f"/v1/sessions/{_seg(sid)}/obstacles", body, _if_match(if_match))

    @staticmethod
    def set_goal(sid: str, goal: CellLike, if_match: int | None) -> _Call:
        return _Call(
            "PUT", f"/v1/sessions/{_seg(sid)}/goal", {"goal": _cell(goal)}, _if_match(if_match)
        )

    @staticmethod
    def step(sid: str, moves: int, iterations: int | None, if_match: int | None) -> _Call:
        body = {"moves": moves, "iterations": iterations}
        return _Call("POST", f"/v1/sessions/{_seg(sid)}/step", body, _if_match(if_match))

    @staticmethod
    def path(sid: str) -> _Call:
        return _Call("GET", f"/v1/sessions/{_seg(sid)}/path")

    @staticmethod
    def activity(sid: str, format: str) -> _Call:
        return _Call("GET", f"/v1/sessions/{_seg(sid)}/activity", params={"format": format})


def _result(resp: httpx.Response) -> Any:
    if resp.status_code >= 400:
        raise _problem(resp.status_code, resp.read(), resp.headers)
    if resp.status_code == 204:
        return None
    if resp.headers.get("content-type", "").startswith("application/json"):
        return resp.json()
    return resp.content


def _ws_url(base_url: str, sid: str) -> str:
    url = httpx.URL(base_url)
    scheme = "wss" if url.scheme == "https" else "ws"
    path = f"{url.path.rstrip('/')}/v1/sessions/{_seg(sid)}/stream"
    return str(url.copy_with(scheme=scheme, path=path))


class PlannerClient:
    """Synchronous client. ``client`` may be any ``httpx.Client`` (e.g. a TestClient)."""

    def __init__(
        self,
        base_url: str = "http://127.0.0.1:8000",
        *,
        timeout: float = 60.0,
        api_key: str | None = None,
        client: httpx.Client | None = None,
    ) -> None:
        self.base_url = base_url
        self._headers = _auth_headers(api_key)
        self._http = client or httpx.Client(base_url=base_url, timeout=timeout)
        self._http.headers.update(self._headers)

    def __enter__(self) -> PlannerClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def _send(self, call: _Call) -> Any:
        resp = self._http.request(
            call.method, call.path, json=call.body, headers=call.headers, params=call.params
        )
        return _result(resp)

    def create_map(self, map: Json) -> Json:
        result: Json = self._send(_Api.create_map(map))
        return result

    def get_map(self, map_id: str) -> Json:
        result: Json = self._send(_Api.get_map(map_id))
        return result

    def delete_map(self, map_id: str) -> None:
        self._send(_Api.delete_map(map_id))

    def create_session(
        self,
        *,
        start: CellLike,
        goal: CellLike,
        map: Json | None = None,
        map_id: str | None = None,
        params: Json | None = None,
    ) -> Json:
        result: Json = self._send(_Api.create_session(start, goal, map, map_id, params))
        return result

    def get_session(self, sid: str) -> Json:
        result: Json = self._send(_Api.get_session(sid))
        return result

    def delete_session(self, sid: str, *, if_match: int | None = None) -> None:
        self._send(_Api.delete_session(sid, if_match))

    def update_obstacles(
        self,
        sid: str,
        *,
        upsert: Sequence[Json] | None = None,
        remove: Sequence[str] | None = None,
        clear: bool = False,
        if_match: int | None = None,
    ) -> Json:
        result: Json = self._send(_Api.update_obstacles(sid, upsert, remove, clear, if_match))
        return result

    def set_goal(self, sid: str, goal: CellLike, *, if_match: int | None = None) -> Json:
        result: Json = self._send(_Api.set_goal(sid, goal, if_match))
        return result

    def step(
        self,
        sid: str,
        moves: int = 1,
        *,
        iterations: int | None = None,
        if_match: int | None = None,
    ) -> Json:
        result: Json = self._send(_Api.step(sid, moves, iterations, if_match))
        return result

    def path(self, sid: str) -> Json:
        result: Json = self._send(_Api.path(sid))
        return result

    def activity(self, sid: str, format: str = "json") -> Any:
        return self._send(_Api.activity(sid, format))

    def stream(self, sid: str, *, open_timeout: float = 10.0) -> SyncStream:
        """The session's WebSocket stream (a real server only; not through a TestClient)."""
        from websockets.exceptions import InvalidStatus
        from websockets.sync.client import connect

        try:
            cm = connect(
                _ws_url(self.base_url, sid),
                open_timeout=open_timeout,
                additional_headers=self._headers,
            )
            return SyncStream(cm.__enter__(), cm)
        except InvalidStatus as exc:
            raise StreamRefused(exc.response) from exc


class AsyncPlannerClient:
    """Asynchronous client; same methods as ``PlannerClient``, awaited."""

    def __init__(
        self,
        base_url: str = "http://127.0.0.1:8000",
        *,
        timeout: float = 60.0,
        api_key: str | None = None,
        client: httpx.AsyncClient | None = None,
    ) -> None:
        self.base_url = base_url
        self._headers = _auth_headers(api_key)
        self._http = client or httpx.AsyncClient(base_url=base_url, timeout=timeout)
        self._http.headers.update(self._headers)

    async def __aenter__(self) -> AsyncPlannerClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        await self._http.aclose()

    async def _send(self, call: _Call) -> Any:
        resp = await self._http.request(
            call.method, call.path, json=call.body, headers=call.headers, params=call.params
        )
        return _result(resp)

    async def create_map(self, map: Json) -> Json:
        result: Json = await self._send(_Api.create_map(map))
        return result

    async def get_map(self, map_id: str) -> Json:
        result: Json = await self._send(_Api.get_map(map_id))
        return result

    async def delete_map(self, map_id: str) -> None:
        await self._send(_Api.delete_map(map_id))

    async def create_session(
        self,
        *,
        start: CellLike,
        goal: CellLike,
        map: Json | None = None,
        map_id: str | None = None,
        params: Json | None = None,
    ) -> Json:
        result: Json = await self._send(_Api.create_session(start, goal, map, map_id, params))
        return result

    async def get_session(self, sid: str) -> Json:
        result: Json = await self._send(_Api.get_session(sid))
        return result

    async def delete_session(self, sid: str, *, if_match: int | None = None) -> None:
        await self._send(_Api.delete_session(sid, if_match))

    async def update_obstacles(
        self,
        sid: str,
        *,
        upsert: Sequence[Json] | None = None,
        remove: Sequence[str] | None = None,
        clear: bool = False,
        if_match: int | None = None,
    ) -> Json:
        result: Json = await self._send(_Api.update_obstacles(sid, upsert, remove, clear, if_match))
        return result

    async def set_goal(self, sid: str, goal: CellLike, *, if_match: int | None = None) -> Json:
        result: Json = await self._send(_Api.set_goal(sid, goal, if_match))
        return result

    async def step(
        self,
        sid: str,
        moves: int = 1,
        *,
        iterations: int | None = None,
        if_match: int | None = None,
    ) -> Json:
        result: Json = await self._send(_Api.step(sid, moves, iterations, if_match))
        return result

    async def path(self, sid: str) -> Json:
        result: Json = await self._send(_Api.path(sid))
        return result

    async def activity(self, sid: str, format: str = "json") -> Any:
        return await self._send(_Api.activity(sid, format))

    def stream(self, sid: str, *, open_timeout: float = 10.0) -> OpeningStream:
        """The session's WebSocket stream: ``async with api.stream(sid) as ws`` closes it
        on the way out; ``ws = await api.stream(sid)`` leaves that to ``ws.close()``."""
        from websockets.asyncio.client import connect
        from websockets.exceptions import InvalidStatus

        async def open_it() -> AsyncStream:
            try:
                ws = await connect(
                    _ws_url(self.base_url, sid),
                    open_timeout=open_timeout,
                    additional_headers=self._headers,
                )
            except InvalidStatus as exc:
                raise StreamRefused(exc.response) from exc
            return AsyncStream(ws)

        return OpeningStream(open_it)


class StreamRefused(ApiError, InvalidStatus):
    """A refused stream handshake (401, 429...): an ``ApiError`` like an HTTP call's, and
    websockets' ``InvalidStatus``, which callers caught before it was an ApiError."""

    def __init__(self, response: Any) -> None:
        error = _problem(response.status_code, response.body or b"", response.headers)
        ApiError.__init__(self, error.status, error.problem, error.headers)
        self.response = response

    def __str__(self) -> str:
        return str(self.args[0])

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.response,))


def _auth_headers(api_key: str | None) -> dict[str, str]:
    # The same bearer key goes on every request and on the WebSocket handshake.
    return {} if api_key is None else {"Authorization": f"Bearer {api_key}"}


def _msg(kind: str, **fields: Any) -> str:
    return json.dumps({"type": kind, **{k: v for k, v in fields.items() if v is not None}})


def _obstacles(
    upsert: Sequence[Json],
    remove: Sequence[str],
    clear: bool,
    id: MessageId | None,
    version: int | None,
) -> str:
    fields = {"upsert": _upserts(upsert), "remove": list(remove), "clear": clear}
    return _msg("obstacles", **fields, id=id, version=version)


class SyncStream:
    """A session's stream: send typed messages, read ``{"type": ...}`` replies."""

    def __init__(self, ws: Any, cm: Any = None) -> None:
        self._ws, self._cm = ws, cm

    def __enter__(self) -> SyncStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._cm is not None:
            self._cm.__exit__(None, None, None)
            self._cm = None
        else:
            self._ws.close()

    def send(self, message: Json) -> None:
        self._ws.send(json.dumps(message))

    def recv(self, timeout: float | None = None) -> Json:
        """The next message; ``TimeoutError`` when none comes within ``timeout`` seconds."""
        result: Json = json.loads(self._ws.recv(timeout=timeout))
        return result

    def __iter__(self) -> Iterator[Json]:
        while True:
            yield self.recv()

    def obstacles(
        self,
        upsert: Sequence[Json] = (),
        remove: Sequence[str] = (),
        clear: bool = False,
        *,
        id: MessageId | None = None,
        version: int | None = None,
    ) -> None:
        self._ws.send(_obstacles(upsert, remove, clear, id, version))

    def goal(
        self, goal: CellLike, *, id: MessageId | None = None, version: int | None = None
    ) -> None:
        self._ws.send(_msg("goal", goal=_cell(goal), id=id, version=version))

    def step(
        self,
        moves: int = 1,
        iterations: int | None = None,
        *,
        id: MessageId | None = None,
        version: int | None = None,
    ) -> None:
        self._ws.send(_msg("step", moves=moves, iterations=iterations, id=id, version=version))

    def path(self, *, id: MessageId | None = None) -> None:
        self._ws.send(_msg("path", id=id))

    def state(self, *, id: MessageId | None = None) -> None:
        self._ws.send(_msg("state", id=id))

    def subscribe(self, hz: float = 10.0, *, id: MessageId | None = None) -> None:
        self._ws.send(_msg("subscribe", hz=hz, id=id))

    def unsubscribe(self, *, id: MessageId | None = None) -> None:
        self._ws.send(_msg("unsubscribe", id=id))


class OpeningStream:
    """An ``AsyncStream`` being opened: await it, or use it with ``async with``."""

    def __init__(self, open_it: Callable[[], Coroutine[Any, Any, AsyncStream]]) -> None:
        self._open = open_it
        self._stream: AsyncStream | None = None

    def __await__(self) -> Generator[Any, None, AsyncStream]:
        return self._open().__await__()

    async def __aenter__(self) -> AsyncStream:
        self._stream = await self._open()
        return self._stream

    async def __aexit__(self, *exc: object) -> None:
        if self._stream is not None:
            await self._stream.close()


class AsyncStream:
    """The async counterpart of ``SyncStream``."""

    def __init__(self, ws: Any) -> None:
        self._ws = ws

    async def __aenter__(self) -> AsyncStream:
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()

    async def close(self) -> None:
        await self._ws.close()

    async def send(self, message: Json) -> None:
        await self._ws.send(json.dumps(message))

    async def recv(self, timeout: float | None = None) -> Json:
        """The next message; ``TimeoutError`` when none comes within ``timeout`` seconds."""
        async with asyncio.timeout(timeout):
            result: Json = json.loads(await self._ws.recv())
        return result

    async def __aiter__(self) -> AsyncIterator[Json]:
        while True:
            yield await self.recv()

    async def obstacles(
        self,
        upsert: Sequence[Json] = (),
        remove: Sequence[str] = (),
        clear: bool = False,
        *,
        id: MessageId | None = None,
        version: int | None = None,
    ) -> None:
        await self._ws.send(_obstacles(upsert, remove, clear, id, version))

    async def goal(
        self, goal: CellLike, *, id: MessageId | None = None, version: int | None = None
    ) -> None:
        await self._ws.send(_msg("goal", goal=_cell(goal), id=id, version=version))

    async def step(
        self,
        moves: int = 1,
        iterations: int | None = None,
        *,
        id: MessageId | None = None,
        version: int | None = None,
    ) -> None:
        await self._ws.send(
            _msg("step", moves=moves, iterations=iterations, id=id, version=version)
        )

    async def path(self, *, id: MessageId | None = None) -> None:
        await self._ws.send(_msg("path", id=id))

    async def state(self, *, id: MessageId | None = None) -> None:
        await self._ws.send(_msg("state", id=id))

    async def subscribe(self, hz: float = 10.0, *, id: MessageId | None = None) -> None:
        await self._ws.send(_msg("subscribe", hz=hz, id=id))

    async def unsubscribe(self, *, id: MessageId | None = None) -> None:
        await self._ws.send(_msg("unsubscribe", id=id))
