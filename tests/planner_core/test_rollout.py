"""The compiled roll-out of plan_path follows navigation.choose_move exactly, and the
path metrics count what they should."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracle import random_map, serpentine
from scipy import ndimage

from planner_core import GridMap, Network, Params
from planner_core.navigation import MOVES, choose_move, path_metrics


def _python_rollout(net: Network, start: tuple[int, int]) -> list[tuple[int, int]]:
    p = net.params
    L, kind = net.activity(), net._kind
    path, seen, cell, heading = [start], {start}, start, None
    while cell != net.goal:
        move, _ = choose_move(L, kind, cell, heading, None, corner_cutting=p.corner_cutting,
                              turn_tolerance=p.turn_tolerance,
                              diagonal_penalty=p.diagonal_penalty)  # fmt: skip
        if move is None or move in seen:
            break
        heading = (move[0] - cell[0], move[1] - cell[1])
        cell = move
        path.append(cell)
        seen.add(cell)
    return path


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 10**6),
    corner_cutting=st.booleans(),
    turn_tolerance=st.sampled_from([0.0, 1e-6, 0.5, 3.0]),
    margin=st.sampled_from([0, 1]),
    density=st.sampled_from([0.1, 0.25, 0.4]),
    move_rule=st.sampled_from(["activity", "weighted"]),
)
def test_plan_path_equals_the_python_rollout(seed, corner_cutting, turn_tolerance, margin,
                                             density, move_rule):  # fmt: skip
    rng = np.random.default_rng(seed)
    blocked, start, goal = random_map(rng, int(rng.integers(4, 25)), int(rng.integers(4, 25)),
                                      density)  # fmt: skip
    params = Params(corner_cutting=corner_cutting, turn_tolerance=turn_tolerance,
                    safety_margin=margin, move_rule=move_rule)  # fmt: skip
    net = Network(GridMap.from_array(blocked), goal, start, params)
    net.converge()
    result = net.plan_path()
    expected = _python_rollout(net, start)
    if result.status == "unreachable":
        assert result.path == [start]
    else:
        assert result.path == expected
    # The metrics the kernel counts along the way: those of path_metrics, with clearance
    # from a distance transform of the obstacles (none on an empty map).
    clearance = None
    if blocked.any():
        edt = ndimage.distance_transform_edt(~blocked)
        clearance = edt[[y for _, y in result.path], [x for x, _ in result.path]]
    length, turns, min_c, mean_c = path_metrics(result.path, clearance)
    assert (result.length, result.turns) == (length, turns)
    assert result.min_clearance == min_c
    if mean_c is None:
        assert result.mean_clearance is None
    else:
        assert result.mean_clearance == pytest.approx(mean_c, rel=1e-12)


def test_an_exact_tie_keeps_the_heading_in_both_rollouts_with_no_tolerance():
    # An audit: with turn_tolerance=0 the compiled roll-out kept the heading on an exact
    # tie and choose_move did not, so the path planned split from the path driven at
    # (4, 6). A soft margin and the weighted rule make ties there.
    rows = [
        "........##..", ".#..##.###..", ".#....#.....", "...##...##..", "..#.#.#.#...",
        "...#...##...", ".......###..", ".#.#........", ".#..#....#..", ".#.........#",
        ".#.#.###...#", ".###.####...",
    ]  # fmt: skip
    grid = GridMap.from_rows(rows)
    params = Params(safety_margin=2, safety_mode="soft", move_rule="weighted", turn_tolerance=0)
    planned = Network(grid, (0, 10), (11, 3), params).plan_path()
    driven = [(11, 3)] + [r.position for r in Network(grid, (0, 10), (11, 3), params).advance(200)]
    assert planned.status == "arrived" and planned.path == driven
    net = Network(grid, (0, 10), (11, 3), params)
    net.converge()
    assert _python_rollout(net, (11, 3)) == planned.path


def test_a_path_longer_than_the_first_buffer_comes_back_whole():
    # The kernel starts with room for 4 (W + H) cells and doubles it as the path grows. One
    # corridor winding through 20 rows of 40 cells: 781 cells against the first 316 (819
    # free, less the two corner cells that the diagonals skip at each of 19 turns).
    rows, width = 20, 40
    blocked = serpentine(rows, width)
    start, goal = (0, 0), (0 if rows % 2 == 0 else width - 1, 2 * rows - 2)  # the far end
    net = Network(GridMap.from_array(blocked), goal, start)
    net.converge()
    result = net.plan_path()
    assert result.status == "arrived"
    assert int((~blocked).sum()) == 819
    assert len(result.path) == 819 - 2 * (rows - 1) > 4 * (width + 2 * rows - 1)
    assert result.path == _python_rollout(net, start)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.sampled_from(MOVES), max_size=60), st.integers(0, 50), st.integers(0, 50))
def test_path_metrics_count_length_and_turns(moves, x0, y0):
    path = [(x0, y0)]
    for dx, dy in moves:
        path.append((path[-1][0] + dx, path[-1][1] + dy))
    diagonal = sum(1 for dx, dy in moves if dx and dy)
    turns = sum(1 for a, b in zip(moves, moves[1:], strict=False) if a != b)
    clearance = np.arange(len(path), dtype=np.float64) + 1.0
    length, got_turns, min_c, mean_c = path_metrics(path, clearance)
    assert length == pytest.approx(len(moves) - diagonal + math.sqrt(2.0) * diagonal)
    assert got_turns == turns
    assert min_c == 1.0 and mean_c == pytest.approx(clearance.mean())
    assert path_metrics(np.array(path), None)[:2] == (length, got_turns)
