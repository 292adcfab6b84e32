"""Bad parameters and counts raise errors that name the field and the value."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from planner_core import GridMap, InvalidParameterError, Network, Params, PlannerError

BAD_PARAMS: list[tuple[str, Any]] = [
    ("model", "hopfield"),
    ("safety_mode", "medium"),
    ("move_rule", "steepest"),
    ("move_rule", None),
    ("gamma", 0.0),
    ("gamma", "3"),
    ("beta", float("nan")),
    ("beta", True),
    ("tolerance", -1e-12),
    ("radius", 0.5),
    ("E", 0.5),
    ("E", "200"),
    ("safety_margin", 1.5),
    ("safety_margin", -1),
    ("safety_margin", True),
    ("robot_radius", -0.1),
    ("inflation_radius", "0.3"),
    ("corner_cutting", 1),
    # Regressions: these raised a bare TypeError that named no field.
    ("turn_tolerance", "x"),
    ("turn_tolerance", None),
    ("soft_attenuation", "x"),
    ("soft_attenuation", float("inf")),
    ("max_iterations", 0),
    ("max_iterations", 2.5),
    ("max_iterations", 10**20),  # regression: a numba TypingError at the first converge
    # Regressions: the diagonal weight exp(-2 gamma) underflowed to 0 and building the
    # network raised a bare "math domain error" (a 500 in the service).
    ("gamma", 400.0),
    ("gamma", 1e300),
]


@pytest.mark.parametrize(("field", "value"), BAD_PARAMS)
def test_bad_parameter_names_field_and_value(field: str, value: Any) -> None:
    with pytest.raises(InvalidParameterError) as info:
        Params(**{field: value})
    assert info.value.field == field
    assert repr(value) in info.value.message


def _net() -> Network:
    return Network(GridMap.from_rows(["....."]), (4, 0), (0, 0))


@pytest.mark.parametrize("k", [-1, 2.5, "3", None, True])
def test_step_counts_must_be_integers(k: Any) -> None:
    # Regression: step(2.5) ran 3 iterations and step("3") raised a bare TypeError.
    with pytest.raises(InvalidParameterError) as info:
        _net().step(k)
    assert info.value.field == "iterations"


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"moves": 0}, "moves"),
        ({"moves": 1.5}, "moves"),
        ({"moves": "2"}, "moves"),
        ({"moves": 1, "iterations": -2}, "iterations"),
        ({"moves": 1, "iterations": 0.5}, "iterations"),
    ],
)
def test_advance_counts_must_be_integers(kwargs: dict[str, Any], field: str) -> None:
    with pytest.raises(InvalidParameterError) as info:
        _net().advance(**kwargs)
    assert info.value.field == field


@pytest.mark.parametrize("budget", [float("nan"), -1.0, "1", True, float("-inf")])
@pytest.mark.parametrize("call", ["converge", "advance", "plan_path"])
def test_time_budgets_must_be_seconds(budget: Any, call: str) -> None:
    # Regression: converge(time_budget=nan) raised a bare ValueError (and inf an
    # OverflowError, "1" a TypeError) once there was work to do.
    with pytest.raises(InvalidParameterError) as info:
        getattr(_net(), call)(time_budget=budget)
    assert info.value.field == "time_budget"


def test_input_errors_are_value_errors() -> None:
    # Regression (an audit): counts, budgets and clocks raised a bare PlannerError, not a
    # ValueError as every other input error; a bool was taken as a TTL of one second (or
    # never expired), cells=None raised TypeError, and a set was read as a cell.
    net = _net()
    for call in (
        lambda: net.step(-1),
        lambda: net.converge(time_budget=-1.0),
        lambda: net.step(1, now="noon"),
        lambda: Network(GridMap.from_rows(["..."]), (2, 0)).advance(1),
        lambda: Network(GridMap.from_rows(["..."]), (2, 0)).plan_path(),
    ):
        with pytest.raises(InvalidParameterError) as info:
            call()
        assert isinstance(info.value, ValueError)
    for ttl in (True, False):
        with pytest.raises(InvalidParameterError) as info:
            net.upsert_obstacle("car", [(2, 0)], ttl=ttl)
        assert info.value.field == "ttl"
    for cells in (None, 5, "20"):
        with pytest.raises(InvalidParameterError) as info:
            net.upsert_obstacle("car", cells)  # type: ignore[arg-type]
        assert info.value.field == "cells"
    with pytest.raises(ValueError) as info:
        net.upsert_obstacle("car", [{2, 0}])
    assert info.value.field == "cells[0]"  # type: ignore[attr-defined]
    with pytest.raises(ValueError):
        net.set_goal({3, 0})  # type: ignore[arg-type]
    assert not net.obstacles


def test_an_infinite_time_budget_is_no_budget() -> None:
    net = _net()
    assert net.converge(time_budget=float("inf")).converged
    assert net.plan_path(time_budget=float("inf")).status == "arrived"


@pytest.mark.parametrize("length", [0, -3, 2.5, "9", True])
def test_path_lengths_must_be_positive_integers(length: Any) -> None:
    # Regression: max_length=0 returned the start alone as a "deadlock".
    with pytest.raises(InvalidParameterError) as info:
        _net().plan_path(max_length=length)
    assert info.value.field == "max_length"


@pytest.mark.parametrize("cap", [-1, 1.5, "10"])
def test_converge_cap_must_be_an_integer(cap: Any) -> None:
    with pytest.raises(InvalidParameterError) as info:
        _net().converge(max_iterations=cap)
    assert info.value.field == "max_iterations"


def test_numpy_integers_are_counts() -> None:

    net = _net()
    assert net.step(np.int64(2)) == 2
    assert net.converge(max_iterations=np.int32(50)).converged


def test_numpy_scalars_and_large_ints_are_held_as_python_numbers() -> None:
    # Regressions: numpy scalars were refused as "not an integer" / "not a number", and
    # tolerance=2**80 passed validation, then the kernels raised a numba TypingError.
    p = Params(
        gamma=np.float32(3), safety_margin=np.int64(1), max_iterations=np.int64(10**6),
        corner_cutting=np.bool_(True), tolerance=2**80, turn_tolerance=np.float64(0.5),
    )  # fmt: skip
    assert p == Params(
        gamma=3.0, safety_margin=1, corner_cutting=True, tolerance=2.0**80, turn_tolerance=0.5
    )
    assert type(p.gamma) is float and type(p.safety_margin) is int
    assert type(p.corner_cutting) is bool and type(p.tolerance) is float
    net = Network(GridMap.from_rows(["....", ".#..", "...."]), (3, 2), (0, 0), p)
    assert net.converge().converged
    assert net.plan_path().status.value == "arrived"
    for name in ("gamma", "turn_tolerance"):  # an int no float can hold
        with pytest.raises(InvalidParameterError, match="int of") as info:
            Params(**{name: 10**400})
        assert info.value.field == name


def test_from_dict_names_a_value_that_is_no_mapping() -> None:
    with pytest.raises(InvalidParameterError) as info:
        Params.from_dict([("gamma", 3)])  # type: ignore[arg-type]
    assert info.value.field == "params"


@pytest.mark.parametrize(
    "params",
    [
        {"gamma": 100.0, "radius": 3.0},  # exp(-100 * 9) underflows
        {"model": "shunting", "mu": 1e-320},  # mu / sqrt(2) is subnormal
    ],
)
def test_weights_that_underflow_are_rejected(params: dict[str, Any]) -> None:
    field = "mu" if params.get("model") == "shunting" else "gamma"
    with pytest.raises(InvalidParameterError) as info:
        Params(**params)
    assert info.value.field == field and "underflow" in str(info.value)


def test_the_largest_gamma_whose_weights_stay_normal_builds_a_network() -> None:
    grid = GridMap.from_rows(["....", ".#..", "...."])
    for move_rule in ("activity", "weighted"):
        params = Params(gamma=350.0, beta=1e-9, move_rule=move_rule)
        res = Network(grid, (3, 2), (0, 0), params).plan_path()
        assert res.status == "arrived" and res.path[-1] == (3, 2)


@pytest.mark.parametrize(
    ("params", "field", "value"),
    [({"mu": 2.0}, "mu", 2.0), ({"radius": 2.3, "mu": 1.0}, "mu", 1.0),
     ({"radius": 3.0, "mu": 1.0}, "mu", 1.0), ({"A": 5.0}, "A", 5.0), ({"B": 1.5}, "B", 1.5),
     ({"A": 0.5}, "A", 0.5), ({"B": 1e99}, "B", 1e99)],
)  # fmt: skip
def test_a_shunting_network_whose_excitation_sustains_itself_is_rejected(
    params: dict[str, Any], field: str, value: float
) -> None:
    # Regression: with B * sum(w) >= A the activity no longer falls away from the goal.
    # Converging took thousands of passes or never ended, and in a static map most
    # vehicles deadlocked on the plateau (mu = 2: 33 of 40 random 20x20 maps).
    with pytest.raises(InvalidParameterError) as info:
        Params(model="shunting", **params)
    # Regression (an audit): always reported at mu, with its default 1.0, when only A or B
    # was given.
    assert (info.value.field, info.value.value) == (field, value)
    assert "sustain" in str(info.value)
    if field == "mu":
        Params(model="shunting", **{**params, "mu": 0.5})  # a smaller weight scale is fine


@pytest.mark.parametrize(
    ("params", "saturates"),
    [({"gamma": 1e-300}, True), ({"gamma": 0.03}, True), ({"gamma": 0.04}, False),
     ({"gamma": 0.3, "beta": 0.12}, True), ({"gamma": 0.3, "beta": 0.05}, False),
     ({"gamma": 0.5, "radius": 2.3}, False), ({"gamma": 0.1, "radius": 3.0}, True),
     ({"gamma": 0.15, "radius": 3.0}, False)],
)  # fmt: skip
def test_weights_that_saturate_the_target_s_neighbours_are_rejected(
    params: dict[str, Any], saturates: bool
) -> None:
    # Regression (an audit): gamma=1e-300 was accepted, g of eq. (4) capped every cell at
    # 1, the landscape was flat and the first step said "deadlock". The check solves the
    # open-field fixed point; here an open map shows the same thing directly.
    grid = GridMap.from_rows(["." * 15] * 15)
    if saturates:
        with pytest.raises(InvalidParameterError) as info:
            Params(**params)
        assert info.value.field == "gamma" and "saturate" in str(info.value)
        return
    net = Network(grid, (7, 7), (0, 0), Params(**params))
    net.converge()
    L = net.activity()
    assert np.count_nonzero(L >= 0.0) == 1  # only the target is at activity 1
    assert net.plan_path().status == "arrived"


def test_a_soft_attenuation_too_steep_for_float64_is_rejected() -> None:
    # Regression (an audit): 1e300 overflowed the float32 penalty into inf and NaN, and
    # the plan said "no free route"; at 1e30 the band was flat and the vehicle deadlocked.
    for value in (1e300, 1e30, 1.5e6):
        with pytest.raises(InvalidParameterError) as info:
            Params(safety_margin=1, safety_mode="soft", soft_attenuation=value)
        assert info.value.field == "soft_attenuation"
    grid = GridMap.from_rows(["......", "..##..", "......"])
    net = Network(
        grid, (5, 2), (0, 0), Params(safety_margin=1, safety_mode="soft", soft_attenuation=1e6)
    )
    assert net.plan_path().status == "arrived"


def test_a_path_cut_at_max_length_is_moving_not_deadlocked() -> None:
    # Regression: a roll-out cut short by max_length was reported as a deadlock.
    res = _net().plan_path(max_length=2)
    assert res.status == "moving" and res.path == [(0, 0), (1, 0)]
    assert "max_length=2" in (res.reason or "")
    assert _net().plan_path(max_length=5).status == "arrived"


def test_a_network_takes_params_as_a_mapping_and_names_a_wrong_type() -> None:
    grid = GridMap.from_rows(["....."])
    net = Network(grid, (4, 0), (0, 0), {"gamma": 3.2, "move_rule": "weighted"})
    assert net.params == Params(gamma=3.2, move_rule="weighted")
    # Regression: a non-Params raised a bare AttributeError ('... has no attribute radius').
    with pytest.raises(InvalidParameterError) as info:
        Network(grid, (4, 0), (0, 0), [("gamma", 3.0)])  # type: ignore[arg-type]
    assert info.value.field == "params"
    with pytest.raises(InvalidParameterError) as info:
        Network(grid, (4, 0), (0, 0), {"gama": 3.0})
    assert info.value.field == "gama"
    with pytest.raises(PlannerError) as err:
        Network(["....."], (4, 0), (0, 0))  # type: ignore[arg-type]
    assert err.value.field == "grid"


def test_the_weighted_rule_with_steep_weights_and_no_diagonal_connections() -> None:
    # Regression: radius 1 lets gamma grow until exp(-2 gamma) is 0, and the diagonal
    # penalty, computed from the weights, divided by zero.
    params = Params(gamma=400.0, radius=1.0, move_rule="weighted")
    assert params.diagonal_penalty == 400.0
    assert Params(model="shunting", move_rule="weighted").diagonal_penalty == pytest.approx(
        math.log(math.sqrt(2.0))
    )
    res = Network(GridMap.from_rows(["....", "...."]), (3, 1), (0, 0), params).plan_path()
    assert res.status == "arrived"


@pytest.mark.parametrize(("radius", "mu"), [(1.0, 1.0), (math.sqrt(2.0), 1.0), (2.3, 0.5504)])
def test_the_default_shunting_weight_keeps_the_8_neighbours_total(radius: float, mu: float) -> None:
    # mu = None: 1 for the paper's 8 neighbours; wider fields share the same total weight,
    # so Params(model="shunting", radius=2.3) is valid (B * sum(w) / A = 0.68, not 1.24).
    p = Params(model="shunting", radius=radius)
    assert p.mu is None and p.weight_scale == pytest.approx(mu, abs=1e-4)
    assert p.to_dict()["mu"] == pytest.approx(mu, abs=1e-4)
    assert p.to_dict(resolve=False)["mu"] is None
    if radius > 2:
        assert p.B * p._weight_sum() / p.A == pytest.approx(0.683, abs=1e-3)
    grid = GridMap.from_rows(["......", ".##...", "......"])
    assert Network(grid, (5, 2), (0, 0), p).plan_path().status == "arrived"


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda net: net.step(10**20), "iterations"),
        (lambda net: net.converge(max_iterations=10**20), "max_iterations"),
        (lambda net: net.advance(10**20), "moves"),
        (lambda net: net.advance(1, iterations=10**20), "iterations"),
        (lambda net: net.plan_path(max_length=10**20), "max_length"),
    ],
)
def test_counts_beyond_int64_are_named(call: Any, field: str) -> None:
    # Regression: step(10**20) raised a bare OverflowError, and converge(max_iterations=
    # 10**20) a numba TypingError after trying for 3 s to compile a kernel for it.
    with pytest.raises(PlannerError) as info:
        call(_net())
    assert info.value.field == field and str(2**62) in info.value.message


@pytest.mark.parametrize("oid", ["", 7, None, {"a": 1}, ("car",)])
def test_obstacle_ids_must_be_non_empty_strings(oid: Any) -> None:
    # Regression: remove_obstacle({...}) raised a bare "unhashable type" TypeError.
    net = _net()
    for call in (lambda: net.upsert_obstacle(oid, [(2, 0)]), lambda: net.remove_obstacle(oid)):
        with pytest.raises(InvalidParameterError) as info:
            call()
        assert info.value.field == "id"
    assert net.remove_obstacle("never-added") is False


@pytest.mark.parametrize("now", [float("nan"), float("inf"), -float("inf"), (0, 0), "0", True])
def test_clock_readings_must_be_seconds(now: Any) -> None:
    # Regression: upsert_obstacle(..., ttl=1, now=(0, 0)) raised a bare TypeError, and a
    # NaN clock stored an expiry that never came; an infinite one expired a TTL of inf.
    net = _net()
    for call in (
        lambda: net.upsert_obstacle("car", [(2, 0)], ttl=1.0, now=now),
        lambda: net.expire(now),
        lambda: net.plan_path(now=now),
    ):
        with pytest.raises(PlannerError) as info:
            call()
        assert info.value.field == "now"
