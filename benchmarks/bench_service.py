"""Load the planner service on loopback: requests/s and latency of ``step`` and ``obstacles``.

Run from the repository root::

    python benchmarks/bench_service.py --quick          # under a minute
    python benchmarks/bench_service.py                  # ~5 minutes
    python benchmarks/bench_service.py --duration 5 --sessions 8,32 --sizes 40,256

Everything it needs it starts itself and always stops: ``python -m service`` replicas on
free 127.0.0.1 ports (open mode: no API keys) and, for the Redis configurations, its own
``redis-server`` on a free port with persistence off (never the system one on 6379).

Configurations: ``memory`` (one replica, in-process store), ``redis`` (one replica,
``PLANNER_STORE_URL=redis://...``), ``redis x2`` (two replicas on that Redis; HTTP requests
alternate between them, WebSocket sessions are dealt out in turn). For each map size
(seeded random 20%-blocked n x n, start (0, 0), goal (n-1, n-1)) and session count, every
session loops {move a two-cell obstacle, step once (converge mode)} for ``--duration``
seconds, over HTTP (one shared ``httpx.AsyncClient``) or over its WebSocket stream. On
arrival the goal swaps corners (not counted).

Beside the latencies: ``compute``, the planner's own time for the same operations, called
in this process on the same maps; the store's share, from timing the Redis operations one
change costs (read the session hash, write it back) at the session's size; and the Redis
memory of one session (``MEMORY USAGE`` of its keys) on 40², 256² and 1024² maps.

The load generator shares the machine with the servers, so on a small machine the client
side is part of what is measured. Prints markdown tables on stdout; progress on stderr.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import datetime as dt
import json
import os
import platform
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import redis
from numpy.typing import NDArray
from websockets.asyncio.client import connect

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _maps import random_map  # noqa: E402

from planner_core.grid import GridMap  # noqa: E402
from planner_core.network import Network  # noqa: E402

Cell = tuple[int, int]
OPS = ("step", "obstacles")


def log(*parts: object) -> None:
    print(*parts, file=sys.stderr, flush=True)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _wait(ok: Any, what: str, proc: subprocess.Popen[bytes], timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"{what} exited with {proc.returncode}")
        with contextlib.suppress(Exception):
            if ok():
                return
        if time.monotonic() > deadline:
            raise RuntimeError(f"{what} did not start in {timeout:.0f} s")
        time.sleep(0.1)


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


@contextlib.contextmanager
def redis_server() -> Iterator[str]:
    """A private redis-server on a free loopback port; yields its URL."""
    port = free_port()
    proc = subprocess.Popen(
        [
            "redis-server",
            "--port",
            str(port),
            "--bind",
            "127.0.0.1",
            "--save",
            "",
            "--appendonly",
            "no",
        ],
        stdout=subprocess.DEVNULL,
    )
    url = f"redis://127.0.0.1:{port}/0"
    try:
        _wait(lambda: redis.Redis.from_url(url).ping(), "redis-server", proc)
        yield url
    finally:
        _stop(proc)


@contextlib.contextmanager
def replicas(n: int, store_url: str) -> Iterator[list[str]]:
    """``n`` ``python -m service`` processes on free loopback ports; yields their URLs."""
    env = {k: v for k, v in os.environ.items() if k != "PLANNER_API_KEYS"}
    env.update(
        PYTHONPATH=str(ROOT),
        PLANNER_STORE_URL=store_url,
        PLANNER_MAX_SESSIONS="2000",
        PLANNER_MAX_CELLS="4000000",
    )
    procs: list[subprocess.Popen[bytes]] = []
    urls: list[str] = []
    try:
        for _ in range(n):
            port = free_port()
            procs.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "service",
                        "--host",
                        "127.0.0.1",
                        "--port",
                        str(port),
                        "--log-level",
                        "warning",
                    ],
                    cwd=ROOT,
                    env=env,
                )
            )
            urls.append(f"http://127.0.0.1:{port}")
        for url, proc in zip(urls, procs, strict=True):
            _wait(
                lambda u=url: httpx.get(u + "/healthz", timeout=1).status_code == 200,
                f"replica {url}",
                proc,
            )
        yield urls
    finally:
        for proc in procs:
            _stop(proc)


# --- the workload ------------------------------------------------------------------------


@dataclass
class World:
    """One map and what a session on it needs: rows to send, free cells to drop cars on."""

    n: int
    blocked: NDArray[np.bool_]
    rows: list[str]
    free: NDArray[np.int64]  # (k, 2) x, y

    @classmethod
    def make(cls, n: int) -> World:
        blocked, _ = random_map(n, 0.2, seed=0)
        rows = ["".join("#" if b else "." for b in row) for row in blocked]
        ys, xs = np.nonzero(~blocked)
        return cls(n, blocked, rows, np.column_stack([xs, ys]).astype(np.int64))

    def car(self, rng: np.random.Generator, avoid: Sequence[Cell]) -> list[list[int]]:
        """Two free cells (horizontal neighbours when possible), none next to ``avoid``."""
        while True:
            x, y = (int(v) for v in self.free[rng.integers(len(self.free))])
            cells = [[x, y]]
            if x + 1 < self.n and not self.blocked[y, x + 1]:
                cells.append([x + 1, y])
            if all(max(abs(c[0] - a[0]), abs(c[1] - a[1])) > 1 for c in cells for a in avoid):
                return cells


@dataclass
class Run:
    lat: dict[str, list[float]] = field(default_factory=lambda: {op: [] for op in OPS})
    errors: int = 0
    seconds: float = 0.0


class Session:
    """One vehicle's loop state on the client side."""

    def __init__(self, world: World, sid: str, seed: int) -> None:
        self.world, self.sid = world, sid
        self.rng = np.random.default_rng(seed)
        self.position: Cell = (0, 0)
        self.goal: Cell = (world.n - 1, world.n - 1)

    def obstacle_body(self) -> dict[str, Any]:
        cells = self.world.car(self.rng, [self.position, self.goal])
        return {"upsert": [{"id": "car", "cells": cells}]}

    def after_step(self, out: dict[str, Any]) -> dict[str, Any] | None:
        """Track the vehicle; on arrival the body of the goal change back to the start."""
        self.position = (int(out["position"][0]), int(out["position"][1]))
        if out["status"] != "arrived":
            return None
        self.goal = (0, 0) if self.goal != (0, 0) else (self.world.n - 1, self.world.n - 1)
        return {"goal": list(self.goal)}


async def _create(c: httpx.AsyncClient, url: str, world: World, k: int) -> Session:
    r = await c.post(
        url + "/v1/sessions",
        json={"map": {"rows": world.rows}, "start": [0, 0], "goal": [world.n - 1, world.n - 1]},
    )
    r.raise_for_status()
    return Session(world, r.json()["id"], seed=k)


async def _http_loop(
    c: httpx.AsyncClient, urls: list[str], s: Session, run: Run, stop: float, k: int
) -> None:
    turn = k
    while time.monotonic() < stop:
        for op in OPS:
            url = urls[turn % len(urls)]
            turn += 1
            path = f"{url}/v1/sessions/{s.sid}/"
            t0 = time.perf_counter()
            if op == "obstacles":
                r = await c.post(path + "obstacles", json=s.obstacle_body())
            else:
                r = await c.post(path + "step", json={"moves": 1})
            dt_ = time.perf_counter() - t0
            if r.status_code != 200:
                run.errors += 1
                continue
            run.lat[op].append(dt_)
            if op == "step" and (goal := s.after_step(r.json())) is not None:
                await c.put(path + "goal", json=goal)


async def _ws_loop(url: str, s: Session, run: Run, stop: float) -> None:
    ws_url = url.replace("http://", "ws://") + f"/v1/sessions/{s.sid}/stream"
    async with connect(ws_url, open_timeout=30, max_size=1 << 24) as ws:

        async def call(msg: dict[str, Any], want: str) -> dict[str, Any]:
            await ws.send(json.dumps(msg))
            while True:
                reply: dict[str, Any] = json.loads(await ws.recv())
                if reply["type"] in (want, "error"):
                    return reply

        first = json.loads(await ws.recv())
        assert first["type"] == "state", first
        while time.monotonic() < stop:
            for op in OPS:
                t0 = time.perf_counter()
                if op == "obstacles":
                    reply = await call({"type": "obstacles", **s.obstacle_body()}, "ack")
                else:
                    reply = await call({"type": "step", "moves": 1}, "command")
                dt_ = time.perf_counter() - t0
                if reply["type"] == "error":
                    run.errors += 1
                    continue
                run.lat[op].append(dt_)
                if op == "step" and (goal := s.after_step(reply)) is not None:
                    await call({"type": "goal", **goal}, "ack")


async def load(urls: list[str], world: World, sessions: int, transport: str, secs: float) -> Run:
    limits = httpx.Limits(max_connections=sessions * 2 + 4, max_keepalive_connections=None)
    async with httpx.AsyncClient(timeout=120, limits=limits) as c:
        made = await asyncio.gather(
            *[_create(c, urls[k % len(urls)], world, k) for k in range(sessions)]
        )
        # One warm step each: the first convergence from zero is not the steady state.
        await asyncio.gather(
            *[
                c.post(f"{urls[k % len(urls)]}/v1/sessions/{s.sid}/step", json={"moves": 1})
                for k, s in enumerate(made)
            ]
        )
        run = Run()
        t0 = time.monotonic()
        stop = t0 + secs
        if transport == "http":
            await asyncio.gather(
                *[_http_loop(c, urls, s, run, stop, k) for k, s in enumerate(made)]
            )
        else:
            await asyncio.gather(
                *[_ws_loop(urls[k % len(urls)], s, run, stop) for k, s in enumerate(made)]
            )
        run.seconds = time.monotonic() - t0
        await asyncio.gather(
            *[c.delete(f"{urls[0]}/v1/sessions/{s.sid}") for s in made], return_exceptions=True
        )
    return run


# --- beside the service: the planner alone, the store alone ----------------------------------


def compute_times(world: World, ops: int) -> dict[str, list[float]]:
    """The planner's time for the same loop in this process (what a request's worker does)."""
    grid = GridMap.from_rows(world.rows)
    s = Session(world, "local", seed=0)
    net = Network(grid, s.goal, s.position)
    net.converge()
    out: dict[str, list[float]] = {op: [] for op in OPS}
    for _ in range(ops):
        body = s.obstacle_body()["upsert"][0]
        t0 = time.perf_counter()
        now = time.time()
        net.expire(now=now)
        net.upsert_obstacle("car", [tuple(c) for c in body["cells"]], None, now=now)
        out["obstacles"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        net.expire(now=time.time())
        net.converge(time_budget=10.0)
        r = net.advance(1, 0)[-1]
        out["step"].append(time.perf_counter() - t0)
        if s.after_step({"position": r.position, "status": str(r.status)}) is not None:
            net.set_goal(s.goal)
    return out


def store_round_trip(url: str, nbytes: int, ops: int) -> list[float]:
    """One change's Redis traffic at this size: read the session hash, write it back."""
    r = redis.Redis.from_url(url)
    blob = np.random.default_rng(0).bytes(nbytes)
    r.hset("bench:sess", mapping={"rec": blob, "version": 1})
    out = []
    for _ in range(ops):
        t0 = time.perf_counter()
        r.hgetall("bench:sess")
        r.hset("bench:sess", mapping={"rec": blob, "version": 2})
        out.append(time.perf_counter() - t0)
    r.delete("bench:sess")
    return out


def session_memory(url: str, redis_url: str, worlds: dict[int, World]) -> dict[int, int]:
    """Bytes Redis holds for one session (its keys and its inline map) per map size."""
    r = redis.Redis.from_url(redis_url)
    out = {}
    for n, world in worlds.items():
        before = set(r.scan_iter("*"))
        resp = httpx.post(
            url + "/v1/sessions",
            timeout=120,
            json={"map": {"rows": world.rows}, "start": [0, 0], "goal": [n - 1, n - 1]},
        )
        resp.raise_for_status()
        sid = resp.json()["id"]
        httpx.post(f"{url}/v1/sessions/{sid}/step", json={"moves": 1}, timeout=120)
        new = set(r.scan_iter("*")) - before
        out[n] = sum(int(r.memory_usage(k, samples=0) or 0) for k in new)
        sess = [k for k in new if k.endswith(sid.encode())]
        if sess:
            rec = r.hget(sess[0], "rec")
            out[-n] = len(rec or b"")
        httpx.delete(f"{url}/v1/sessions/{sid}", timeout=60)
    return out


# --- report ------------------------------------------------------------------------------


def ms(values: Sequence[float], q: float) -> float:
    if not values:
        return float("nan")
    return 1e3 * float(np.quantile(np.asarray(values), q))


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="short runs, 8 sessions (< 60 s)")
    p.add_argument("--duration", type=float, help="seconds of load per row (default 8)")
    p.add_argument("--sessions", help="comma-separated session counts (default 8,32)")
    p.add_argument("--sizes", default="40,256", help="map sizes n (n x n)")
    p.add_argument("--transports", default="http,ws")
    p.add_argument("--configs", default="memory,redis,redis x2")
    a = p.parse_args(argv)
    secs = a.duration if a.duration is not None else (1.5 if a.quick else 8.0)
    counts = [int(v) for v in (a.sessions or ("8" if a.quick else "8,32")).split(",")]
    sizes = [int(v) for v in a.sizes.split(",")]
    transports = a.transports.split(",")
    configs = a.configs.split(",")
    worlds = {n: World.make(n) for n in {*sizes, 40, 256, 1024}}

    log("compute in-process ...")
    compute = {n: compute_times(worlds[n], 20 if a.quick else 100) for n in sizes}

    rows: list[tuple[str, ...]] = []
    store_ms: dict[int, float] = {}
    memory: dict[int, int] = {}
    with contextlib.ExitStack() as stack:
        redis_url = ""
        if any(c.startswith("redis") for c in configs):
            redis_url = stack.enter_context(redis_server())
        for config in configs:
            n_rep = 2 if config.endswith("x2") else 1
            store = redis_url if config.startswith("redis") else "memory://"
            if redis_url:
                redis.Redis.from_url(redis_url).flushdb()
            with replicas(n_rep, store) as urls:
                for n in sizes:
                    for k in counts:
                        for tr in transports:
                            log(f"{config} {n}x{n} {k} sessions {tr} ...")
                            run = asyncio.run(load(urls, worlds[n], k, tr, secs))
                            total = sum(len(v) for v in run.lat.values())
                            rows.append(
                                (
                                    config,
                                    f"{n}²",
                                    str(k),
                                    tr,
                                    f"{total / run.seconds:.0f}",
                                    *(
                                        f"{ms(run.lat[op], q):.1f}"
                                        for op in OPS
                                        for q in (0.5, 0.99)
                                    ),
                                    str(run.errors),
                                )
                            )
                if config == "redis" and redis_url:
                    memory = session_memory(
                        urls[0], redis_url, {m: worlds[m] for m in (40, 256, 1024)}
                    )
        if redis_url:
            for n in sizes:
                size = memory.get(-n, 4 * n * n)
                store_ms[n] = ms(store_round_trip(redis_url, size, 200), 0.5)

    print(
        f"\nbench_service: {secs:.0f} s per row, {dt.date.today()}, {platform.node()}, "
        f"{os.cpu_count()} CPUs, Python {platform.python_version()}\n"
    )
    head = (
        "config",
        "map",
        "sessions",
        "transport",
        "req/s",
        "step p50 ms",
        "step p99 ms",
        "obstacles p50 ms",
        "obstacles p99 ms",
        "errors",
    )
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for row in rows:
        print("| " + " | ".join(row) + " |")
    print("\nThe planner alone (in-process, same maps and operations):\n")
    print(
        "| map | step compute p50 ms | step p99 ms | obstacles compute p50 ms | obstacles p99 ms |"
        + (" redis read+write of the session p50 ms |" if store_ms else "")
    )
    print("|---|---|---|---|---|" + ("---|" if store_ms else ""))
    for n in sizes:
        c = compute[n]
        cells = [f"{ms(c[op], q):.2f}" for op in OPS for q in (0.5, 0.99)]
        extra = [f"{store_ms[n]:.2f}"] if store_ms else []
        print(f"| {n}² | " + " | ".join(cells + extra) + " |")
    if memory:
        print("\nRedis memory of one session (all its keys, inline map included):\n")
        print("| map | MEMORY USAGE | of which the session record |")
        print("|---|---|---|")
        for n in (40, 256, 1024):
            if n in memory:
                print(f"| {n}² | {memory[n] / 1024:.0f} KiB | {memory.get(-n, 0) / 1024:.0f} KiB |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
