"""The compiled roll-out of plan_path follows navigation.choose_move exactly."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from oracle import random_map

from planner_core import GridMap, Network, Params
from planner_core.navigation import choose_move


def _python_rollout(net: Network, start: tuple[int, int]) -> list[tuple[int, int]]:
    p = net.params
    L, kind = net.activity(), net._kind
    path, seen, cell, heading = [start], {start}, start, None
    while cell != net.goal:
        move, _ = choose_move(L, kind, cell, heading, None, corner_cutting=p.corner_cutting,
                              turn_tolerance=p.turn_tolerance)  # fmt: skip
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
)
def test_plan_path_equals_the_python_rollout(seed, corner_cutting, turn_tolerance, margin,
                                             density):  # fmt: skip
    rng = np.random.default_rng(seed)
    blocked, start, goal = random_map(rng, int(rng.integers(4, 25)), int(rng.integers(4, 25)),
                                      density)  # fmt: skip
    params = Params(corner_cutting=corner_cutting, turn_tolerance=turn_tolerance,
                    safety_margin=margin)  # fmt: skip
    net = Network(GridMap.from_array(blocked), goal, start, params)
    net.converge()
    result = net.plan_path()
    expected = _python_rollout(net, start)
    if result.status == "unreachable":
        assert result.path == [start]
    else:
        assert result.path == expected
