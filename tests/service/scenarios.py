"""The paper's scenarios as (rows, start, goal): planner_core.scenarios when it is there."""

from __future__ import annotations

from typing import Any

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
