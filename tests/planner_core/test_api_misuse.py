"""Regressions from an audit of the Python API with wrong types and odd call orders: each
is refused with a planner_core error naming the field, and a refused call changes nothing."""

from __future__ import annotations

import copy
import enum
import pickle
from typing import Any

import numpy as np
import pytest

from planner_core import Car, GridMap, InvalidParameterError, Network, Params, _state
from planner_core.errors import OutOfBoundsError, StartOutsideMapError, StateFormatError
from planner_core.navigation import choose_move, path_metrics
from planner_core.scenarios import city_grid

ROWS = ["......", ".####.", "......"]


def net(**kw: Any) -> Network:
    return Network(GridMap.from_rows(ROWS), (5, 0), (0, 0), **kw)


def test_obstacles_is_a_read_only_live_view() -> None:
    # It was the network's own ObstacleSet: its upsert put a wall the landscape never saw
    # (the path went through it) and left a state from_bytes refused.
    n = net()
    with pytest.raises(AttributeError):
        n.obstacles.upsert("wall", [(2, 0)], None, 0.0)  # type: ignore[attr-defined]
    with pytest.raises(TypeError):
        n.obstacles["wall"] = n.obstacles.get("x")  # type: ignore[index]
    view = n.obstacles
    n.upsert_obstacle("car", [(2, 0)], now=0.0)
    assert list(view) == ["car"] and view["car"].cells == ((2, 0),)
    assert (2, 0) not in n.plan_path(now=0.0).path


def test_a_spent_budget_leaves_the_later_moves_to_the_landscape_as_it_is() -> None:
    # Each later move still ran a converge chunk of 20,000 updates: 400 moves under a
    # budget of 0 took 9x as long as a whole converge on 200².
    rng = np.random.default_rng(1)
    blocked = rng.random((200, 200)) < 0.2
    blocked[0, 0] = blocked[-1, -1] = False
    grid = GridMap.from_array(blocked)
    one, many = Network(grid, (199, 199), (0, 0)), Network(grid, (199, 199), (0, 0))
    one.advance(1, time_budget=0.0, now=0.0)
    many.advance(400, time_budget=0.0, now=0.0)
    assert many.iteration == one.iteration > 0  # only the first move's converge ran


@pytest.mark.parametrize("name", ["A", "B", "D", "E"])
def test_magnitudes_that_overflow_the_shunting_terms_are_refused(name: str) -> None:
    # B = A/10 = E/100 = 1e155 was accepted and never converged (activity rose away from
    # the goal, cells beside it went to -inf).
    with pytest.raises(InvalidParameterError) as info:
        Params(model="shunting", **{name: 1e101})
    assert info.value.field == name
    Params(model="shunting", A=1e100, B=1e98, D=1e100, E=1e100)


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda: Params(model=np.array(["discrete", "x"])), "model"),
        (lambda: Params(safety_mode=np.array(["hard"])), "safety_mode"),
        (lambda: Params(move_rule=["weighted"]), "move_rule"),
        (lambda: Params().replace(zzz=1), "zzz"),
        (lambda: net().update_obstacles(clear="no"), "clear"),
        (lambda: net().update_obstacles(clear=np.array([1, 2])), "clear"),
        (lambda: net().to_bytes(include_map=np.array([1, 0])), "include_map"),
        (lambda: net(now="x"), "now"),
        (lambda: net(now=float("nan")), "now"),
    ],
)
def test_flags_and_names_of_the_wrong_type_are_refused(call: Any, field: str) -> None:
    # Bare ValueErrors ("truth value ... ambiguous"), a TypeError, or silently taken:
    # clear="no" cleared every obstacle.
    with pytest.raises(InvalidParameterError) as info:
        call()
    assert info.value.field == field


def test_replace_keeps_the_defaults_that_follow_the_model() -> None:
    assert Params().replace(model="shunting").e_input == Params(model="shunting").e_input


def test_a_refused_call_expires_nothing_and_converges_nothing() -> None:
    n = net()
    n.upsert_obstacle("t", [(3, 2)], ttl=1.0, now=0.0)
    with pytest.raises(InvalidParameterError):
        n.step(-1, now=100.0)
    with pytest.raises(InvalidParameterError):
        n.converge(max_iterations=-1, now=100.0)
    with pytest.raises(StartOutsideMapError):
        n.plan_path((99, 99), now=100.0)
    assert list(n.obstacles) == ["t"] and n.iteration == 0


@pytest.mark.parametrize("dtype", ["<i8", "<M8[s]", "<c16", "<f4"])
def test_a_state_whose_activity_has_another_dtype_is_refused(dtype: str) -> None:
    # An int64 activity loaded as converged at -4.6e18, and the vehicle deadlocked.
    n = net()
    n.converge(now=0.0)
    header, arrays = _state.unpack(n.to_bytes())
    same_size = np.dtype(dtype).itemsize == 8 and dtype != "<c16"
    arrays["L"] = arrays["L"].view(dtype) if same_size else arrays["L"].astype(dtype)
    with pytest.raises(StateFormatError) as info:
        Network.from_bytes(_state.pack(header, arrays))
    assert info.value.field == "L"
    big_endian = {**arrays, "L": n.activity().astype(">f8")}
    assert Network.from_bytes(_state.pack(header, big_endian)).activity().tolist() == (
        n.activity().tolist()
    )


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda: Car("c", ((1, 1), (2, 1), (3, 1))).cells(1.0), "t"),  # was a TypeError
        (lambda: Car("c", ()), "route"),  # cells(0) was a ZeroDivisionError
        (lambda: Car("c", ((1, 1), (2, 1)), length=5), "length"),  # repeated cells
        (lambda: Car("c", ((1, 1), "x")), "route"),
        (lambda: Car("", ((1, 1),)), "id"),
        (lambda: Car("c", ((1, 1), (2, 1)), speed=0.5), "speed"),
        (lambda: city_grid(n_cars=10**5), "n_cars"),  # 3.5 s and 424 MB, growing
    ],
)
def test_cars_and_city_grids_are_checked(call: Any, field: str) -> None:
    with pytest.raises(InvalidParameterError) as info:
        call()
    assert info.value.field == field


def test_a_car_given_its_route_as_a_list_drives_it() -> None:
    car = Car("c", [(1, 1), (2, 1), (3, 1)])  # type: ignore[arg-type]
    assert car.route == ((1, 1), (2, 1), (3, 1)) and car.cells(4) == ((2, 1), (1, 1))


@pytest.mark.parametrize(
    ("path", "clearance", "field"),
    [
        ([(0, 0), (0, 7)], None, "path"),  # was length 1.0: a jump counted as a step
        ([(0, 0), (1.9, 0.9)], None, "path"),  # was truncated to (1, 0)
        ([(0, 0), (1,)], None, "path"),
        ((c for c in [(0, 0)]), None, "path"),
        ([(10**30, 0)], None, "path"),
        ([(0, 0), (1, 0)], [1.0], "clearance"),
    ],
)
def test_path_metrics_refuses_what_is_no_path(path: Any, clearance: Any, field: str) -> None:
    with pytest.raises(InvalidParameterError) as info:
        path_metrics(path, clearance)
    assert info.value.field == field


def test_path_metrics_counts_a_wait_as_no_step() -> None:
    # [(0, 0)] * 3 measured 2.0 cells long.
    assert path_metrics([(0, 0)] * 3, None) == (0.0, 0, None, None)
    waited = [(0, 0), (1, 0), (1, 0), (2, 1)]
    assert path_metrics(waited, None)[:2] == path_metrics([(0, 0), (1, 0), (2, 1)], None)[:2]


def test_choose_move_refuses_a_cell_off_the_map() -> None:
    # (5, 5) was an IndexError, and (-1, 0) silently read the other edge of the map.
    n = net()
    L, kind = n.activity(), np.zeros((3, 6), dtype=np.uint8)
    for cell in [(5, 5), (-1, 0)]:
        with pytest.raises(OutOfBoundsError):
            choose_move(L, kind, cell, None, None, corner_cutting=False, turn_tolerance=0.0)


def test_path_metrics_takes_empty_arrays_and_refuses_cells_that_wrap() -> None:
    # A verification: np.empty((0, 2)) (float) was refused after the checks above came
    # in, and [[2**64 - 1, 0], [0, 0]] as uint64 passed the jump check as one step.
    assert path_metrics(np.empty((0, 2)), None) == (0.0, 0, None, None)
    assert path_metrics(np.array([]), None) == (0.0, 0, None, None)
    for far in (np.array([[2**64 - 1, 0], [0, 0]], np.uint64), [[-(2**63), 0], [2**63 - 1, 0]]):
        with pytest.raises(InvalidParameterError):
            path_metrics(far, None)


def test_the_obstacles_view_copies_and_pickles_as_a_snapshot() -> None:
    # A verification: the first view (a mappingproxy) could not be copied or pickled.
    n = net()
    n.upsert_obstacle("car", [(2, 0)], now=0.0)
    for snapshot in (copy.copy(n.obstacles), copy.deepcopy(n.obstacles)):
        assert snapshot == {"car": n.obstacles["car"]} and type(snapshot) is dict
    assert pickle.loads(pickle.dumps(n.obstacles)) == dict(n.obstacles)


def test_names_may_be_str_subclasses_and_magnitudes_any_float() -> None:
    # A verification: type() is str refused np.str_ and StrEnum members, which the old
    # check took; comparing a float32 with 1e100 warned of an overflow (an error here).
    class Model(enum.StrEnum):
        SHUNTING = "shunting"

    for model in (np.str_("shunting"), Model.SHUNTING):
        p = Params(model=model, safety_mode=np.str_("soft"), A=np.float32(15))
        assert type(p.model) is str and p.model == "shunting" and type(p.safety_mode) is str
        assert Network.from_bytes(net(params=p).to_bytes()).params == p
