"""Numbers at the edges of what Python holds get a named PlannerError, never a crash.

Two kinds of value broke the checks before: an int of more than 4300 digits, which
``str()`` and ``repr()`` refuse (the error message itself raised ValueError), and an int
beyond 1.8e308, which ``float()`` and ``math.isfinite`` refuse (OverflowError). Before the
fix, 207 of the cases below raised one of those, or a numba TypingError.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

import planner_core as pc
from planner_core import GridMap, Network, Params
from planner_core.errors import shown

HUGE = 10**5000  # too long for str()
WIDE = 10**400  # prints, but too large for a float
EXTREMES = [HUGE, -HUGE, WIDE, -WIDE, 2**63, math.inf, math.nan]
GRID = GridMap.from_rows(["....", "....", "...."])
METRIC = GridMap.from_rows(["...."], resolution=0.5)


def _net() -> Network:
    return Network(GRID, goal=(0, 0))


# Each takes the extreme value and passes it in one place.
ENTRY_POINTS: dict[str, Callable[[Any], object]] = {
    **{
        f"Params({f.name})": (lambda v, name=f.name: Params(**{name: v}))
        for f in dataclasses.fields(Params)
    },
    "from_cells width": lambda v: GridMap.from_cells(v, 3, []),
    "from_cells cell": lambda v: GridMap.from_cells(3, 3, [(v, 0)]),
    "from_cells max_cells": lambda v: GridMap.from_cells(3, 3, [], max_cells=v),
    "from_rows resolution": lambda v: GridMap.from_rows(["."], resolution=v),
    "from_rows origin": lambda v: GridMap.from_rows(["."], resolution=1.0, origin=(v, 0, 0)),
    "occupancy data": lambda v: GridMap.from_occupancy_grid(
        {"info": {"width": 2, "height": 1}, "data": [v, 0]}
    ),
    "occupancy height": lambda v: GridMap.from_occupancy_grid(
        {"info": {"width": 1, "height": v}, "data": [0]}
    ),
    "occupancy origin": lambda v: GridMap.from_occupancy_grid(
        {"info": {"width": 1, "height": 1, "origin": {"position": {"x": v, "y": 0}}}, "data": [0]}
    ),
    "occupancy threshold": lambda v: GridMap.from_occupancy_grid(
        {"info": {"width": 1, "height": 1}, "data": [0]}, occupied_threshold=v
    ),
    "json obstacles": lambda v: GridMap.from_json({"width": 2, "height": 2, "obstacles": [[1, v]]}),
    "is_blocked": lambda v: GRID.is_blocked((v, 0)),
    "cell_to_world": lambda v: GRID.cell_to_world((0, v)),
    "world_to_cell": lambda v: METRIC.world_to_cell((v, 0.0)),
    "Network goal": lambda v: Network(GRID, goal=(v, 0)),
    "Network start": lambda v: Network(GRID, goal=(0, 0), start=(1, v)),
    "Network now": lambda v: Network(GRID, goal=(0, 0), now=v),
    "set_goal": lambda v: _net().set_goal((v, 1)),
    "set_position": lambda v: _net().set_position((1, v)),
    "upsert cell": lambda v: _net().upsert_obstacle("car", [(v, 0)]),
    "upsert ttl": lambda v: _net().upsert_obstacle("car", [(1, 1)], ttl=v),
    "upsert now": lambda v: _net().upsert_obstacle("car", [(1, 1)], ttl=1.0, now=v),
    "expire": lambda v: _net().expire(v),
    "step k": lambda v: _net().step(v),
    "step now": lambda v: _net().step(1, now=v),
    "converge max_iterations": lambda v: _net().converge(max_iterations=v),
    "converge time_budget": lambda v: _net().converge(time_budget=v),
    "advance moves": lambda v: Network(GRID, goal=(0, 0), start=(3, 2)).advance(v),
    "plan_path start": lambda v: _net().plan_path((v, 0)),
    "plan_path max_length": lambda v: _net().plan_path((3, 2), max_length=v),
    "city_grid blocks": lambda v: pc.city_grid(v),
    "city_grid seed": lambda v: pc.city_grid(n_cars=1, seed=v),
}


@pytest.mark.parametrize(
    "value", EXTREMES, ids=["huge", "-huge", "wide", "-wide", "2**63", "inf", "nan"]
)
@pytest.mark.parametrize("entry", ENTRY_POINTS)
def test_extreme_numbers_are_accepted_or_named(entry: str, value: object) -> None:
    try:
        ENTRY_POINTS[entry](value)
    except pc.PlannerError as exc:
        assert exc.field, exc
        assert len(exc.message) < 400, exc.message  # bounded even for a 5000-digit int


def test_shown_bounds_every_value() -> None:
    assert shown(HUGE) == "<int of 16610 bits>"
    assert shown([1, (-HUGE, "x")]) == "[1, (<int of 16610 bits>, 'x')]"
    assert shown(2**100) == repr(2**100)
    assert len(shown("#" * 10_000)) < 80
    assert len(shown(list(range(10_000)))) < 80
    assert shown(np.float64(0.5)) == repr(np.float64(0.5))


def test_a_huge_int_is_named_in_the_message() -> None:
    with pytest.raises(pc.InvalidParameterError, match=r"gamma=<int of 1329 bits>") as err:
        Params(gamma=WIDE)
    assert err.value.field == "gamma"
    assert err.value.value == WIDE  # kept as given, for the caller's own report
    with pytest.raises(pc.GoalOutsideMapError, match=r"\(<int of 16610 bits>, 0\)"):
        Network(GRID, goal=(HUGE, 0))


def test_a_ttl_beyond_a_float_never_expires_as_inf_does() -> None:
    net = _net()
    net.upsert_obstacle("wide", [(1, 1)], ttl=WIDE, now=0.0)
    net.upsert_obstacle("inf", [(2, 1)], ttl=math.inf, now=0.0)
    assert net.expire(1e300) == []
    assert net.obstacles["wide"].expires_at == net.obstacles["inf"].expires_at == math.inf


def test_a_time_budget_beyond_the_kernels_int64_converges() -> None:
    # Regression: the chunk size rate * budget overflowed the kernel's int64 (a numba
    # TypingError at 2**63 seconds, OverflowError at 1e308).
    for budget in (2**63, 1e308, WIDE):
        net = _net()
        assert net.converge(time_budget=budget).converged


def test_world_to_cell_whose_quotient_overflows_is_outside() -> None:
    tiny = GridMap.from_rows(["..."], resolution=1e-300)
    with pytest.raises(pc.OutOfBoundsError, match=r"more cells away than a float holds") as err:
        tiny.world_to_cell((1e308, 0.0))
    assert err.value.field == "point"
    assert tiny.world_to_cell((2.5e-300, 0.0)) == (2, 0)


def test_a_city_too_large_is_refused_before_it_is_built() -> None:
    with pytest.raises(pc.MapTooLargeError) as err:
        pc.city_grid(blocks=2000, block_size=10, street_width=10)
    assert err.value.field == "cells"
