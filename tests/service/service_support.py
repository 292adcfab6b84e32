"""Helpers shared by the service tests: a real uvicorn process, small maps, scenarios."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[2]
SMALL = ["........", "..##....", "..##..#.", "......#.", "........"]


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
            [
                sys.executable,
                "-m",
                "service",
                "--host",
                "127.0.0.1",
                "--port",
                str(self.port),
                "--log-level",
                "warning",
            ],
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

    def __enter__(self) -> Server:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)


DOUBLE_U = [
    "......................",
    "......................",
    "..##################..",
    "..#................#..",
    "..#................#..",
    "..#..############..#..",
    "..#..#..........#..#..",
    "..#..#..........#..#..",
    "..#..#..........#..#..",
    "..#..#..........#..#..",
    "..#..#..........#..#..",
    "..#..#..........#..#..",
    "......................",
    "......................",
]
ROOM = [
    "....................",
    "....................",
    "..#######..#######..",
    "..#..............#..",
    "..#..............#..",
    "..#..............#..",
    "..................#.",
    "..#..............#..",
    "..#..............#..",
    "..#..............#..",
    "..#######..#######..",
    "....................",
]


def scenario(name: str) -> tuple[list[str], list[int], list[int], dict[str, Any]]:
    try:
        from planner_core import scenarios as core_scenarios
    except ImportError:
        core_scenarios = None
    if core_scenarios is not None:
        sc = getattr(core_scenarios, {"double_u": "double_u", "room": "four_doors_room"}[name])()
        return sc.grid.to_rows(), list(sc.start), list(sc.goal), {}
    if name == "double_u":
        return DOUBLE_U, [10, 8], [10, 13], {}
    return ROOM, [10, 6], [0, 0], {}


def blocked_cells(rows: list[str]) -> set[tuple[int, int]]:
    return {(x, y) for y, row in enumerate(rows) for x, c in enumerate(row) if c == "#"}
