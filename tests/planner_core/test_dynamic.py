"""Moving obstacles, TTL expiry, goal changes: warm starts against fresh networks."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracle import octile_dijkstra, random_map, step_allowed

import planner_core.network as network_module
from planner_core import (
    GridMap,
    InvalidParameterError,
    Network,
    OutOfBoundsError,
    Params,
    PlannerError,
    StartOccupiedError,
    StartOutsideMapError,
    Status,
    _state,
)
from planner_core.landscape import Connections, reference_step
from planner_core.obstacles import DynamicObstacle


def city(n: int = 42, pitch: int = 10) -> np.ndarray:
    """Blocks of buildings between 2-cell-wide streets at x, y = 0, 1 (mod pitch)."""
    ys, xs = np.mgrid[0:n, 0:n]
    street = (xs % pitch < 2) | (ys % pitch < 2)
    return ~street


def car_cells(x: int, y: int) -> list[tuple[int, int]]:
    """A 2x2 car with its top-left cell at (x, y), clipped to the map."""
    return [(x + dx, y + dy) for dx in (0, 1) for dy in (0, 1)]


def assert_same_landscape(a: Network, b: Network, tol: float = 1e-9) -> None:
    La, Lb = a.activity(), b.activity()
    assert np.array_equal(np.isneginf(La), np.isneginf(Lb)), "different sets of -inf cells"
    f = np.isfinite(La)
    if f.any():
        err = np.abs(La[f] - Lb[f]).max()
        assert err <= tol, f"warm vs fresh log activity differs by {err:.3e}"


def fresh_like(net: Network) -> Network:
    """A new network with the same inputs as ``net``, converged from scratch."""
    other = Network(net.grid, net.goal, None, net.params)
    if net.position is not None:
        other = Network(net.grid, net.goal, net.position, net.params)
    for oid, obst in net.obstacles.items():
        other.upsert_obstacle(oid, obst.cells, now=0.0)
    res = other.converge()
    assert res.converged
    return other


@pytest.mark.parametrize("move_rule", ["activity", "weighted"])
@pytest.mark.parametrize("car_start", [-6, -2, 0, 2, 4, 6])
def test_vehicle_never_hits_a_car_crossing_its_route(car_start, move_rule):
    blocked = city()
    grid = GridMap.from_array(blocked)
    start, goal = (0, 20), (41, 21)
    params = Params(move_rule=move_rule)
    planned = Network(grid, goal, start, params).plan_path().path
    assert all(y in (20, 21) for _, y in planned)  # straight along the street y = 20..21
    net = Network(grid, goal, start, params)
    # The car drives south down the street x = 20..21 and crosses the vehicle's street.
    t, crossed, waited = 0, False, 0
    pos = start
    for t in range(200):
        y = car_start + t
        actual = {c for c in car_cells(20, y) if 0 <= c[1] < grid.height}
        # Perception reports the car with the cells it sweeps in the next tick (a car
        # that only reported where it is could drive into a vehicle standing in front).
        reported = actual | {c for c in car_cells(20, y + 1) if 0 <= c[1] < grid.height}
        assert pos not in actual, f"t={t}: the car ran into the vehicle at {pos}"
        if reported:
            net.upsert_obstacle("car", sorted(reported), now=float(t))
        else:
            net.remove_obstacle("car")
        occupied = net.blocked_now()
        if actual & set(planned):
            crossed = True
        (r,) = net.advance(1, now=float(t))
        new = r.position
        assert not occupied[new[1], new[0]], f"t={t}: vehicle entered an occupied cell {new}"
        assert new not in actual
        assert new == pos or step_allowed(occupied, pos, new, corner_cutting=False), (pos, new)
        assert r.status in (Status.MOVING, Status.WAITING, Status.ARRIVED, Status.DEADLOCK)
        waited += new == pos
        pos = new
        if r.status == Status.ARRIVED:
            break
    assert pos == goal and net.position == goal, f"did not arrive by t={t}"
    assert crossed, "the car never crossed the planned route: the test proves nothing"
    if car_start == 2:
        # This timing puts the car in the crossing just as the vehicle gets there: it must
        # give way, so it takes longer than the free-road plan.
        assert t + 1 > len(planned) - 1
    # Cells the car left are restored: nothing but the static map is blocked at the end.
    net.remove_obstacle("car")
    np.testing.assert_array_equal(net.blocked_now(), blocked)


def test_car_blocking_the_only_street_then_leaving():
    """A corridor blocked by a car: the vehicle waits or reports, and goes once it leaves."""
    grid = GridMap.from_rows(["#" * 12, "." * 12, "#" * 12])
    net = Network(grid, goal=(11, 1), start=(0, 1))
    net.upsert_obstacle("car", [(6, 1)], now=0.0)
    for t in range(12):
        (r,) = net.advance(1, now=float(t))
        assert r.position[0] < 6
    assert net.plan_path().status == Status.UNREACHABLE
    assert net.remove_obstacle("car") is True
    assert net.remove_obstacle("car") is False
    res = net.plan_path()
    assert res.status == Status.ARRIVED and res.path[-1] == (11, 1)


OPS = st.lists(
    st.one_of(
        st.tuples(
            st.just("upsert"), st.sampled_from(["a", "b", "c"]),
            st.lists(st.tuples(st.integers(0, 30), st.integers(0, 30)), min_size=1, max_size=8),
            st.one_of(st.none(), st.floats(0.5, 5.0)),
        ),
        st.tuples(st.just("remove"), st.sampled_from(["a", "b", "c"])),
        st.tuples(st.just("clear")),
        st.tuples(st.just("tick"), st.floats(0.1, 3.0)),
        st.tuples(st.just("goal"), st.integers(0, 10_000)),
        st.tuples(st.just("advance"), st.integers(1, 3)),
        st.tuples(st.just("converge"), st.sampled_from(["skip", "whole", "one pass", "chunk"])),
    ),
    min_size=1,
    max_size=12,
)  # fmt: skip

PARAMS = [
    Params(),
    Params(model="shunting"),
    Params(safety_margin=1),
    Params(safety_margin=2, safety_mode="soft"),
    Params(corner_cutting=True, radius=2.3),
    Params(move_rule="weighted", safety_margin=1),
]


def apply_ops(net: Network, ops, now: float = 0.0) -> float:
    """Apply a random sequence of operations (cells wrapped into the map)."""
    h, w = net.grid.shape
    for op in ops:
        kind = op[0]
        if kind == "upsert":
            cells = [(x % w, y % h) for x, y in op[2]]
            net.upsert_obstacle(op[1], cells, ttl=op[3], now=now)
        elif kind == "remove":
            net.remove_obstacle(op[1])
        elif kind == "clear":
            net.clear_obstacles()
        elif kind == "tick":
            now += op[1]
            net.expire(now=now)
        elif kind == "goal":
            free = np.argwhere(~net.blocked_now())
            y, x = free[op[1] % len(free)]
            net.set_goal((int(x), int(y)))
        elif kind == "advance":
            if net.position is not None:
                net.advance(op[1], now=now)
        elif kind == "converge" and op[1] == "whole":
            net.converge(now=now)
        elif kind == "converge" and op[1] == "one pass":
            net.converge(max_iterations=1, now=now)
        elif kind == "converge" and op[1] == "chunk":
            net.converge(time_budget=0.0, now=now)  # one minimum-size chunk
    return now


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(range(len(PARAMS))), OPS)
def test_warm_start_equals_fresh_network(seed, pi, ops):
    rng = np.random.default_rng(seed)
    blocked, start, goal = random_map(rng, int(rng.integers(5, 16)), int(rng.integers(5, 16)), 0.2)
    net = Network(GridMap.from_array(blocked), goal, start, PARAMS[pi])
    net.converge()
    # Chunks small enough to interrupt a converge on these maps, with changes in between.
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(network_module, "_MIN_CHUNK", 30)
        apply_ops(net, ops)
    res = net.converge()
    assert res.converged and net.converged
    assert_same_landscape(net, fresh_like(net))
    # blocked_now is exactly the static map plus the obstacles' current cells.
    expect = blocked.copy()
    for obst in net.obstacles.values():
        for x, y in obst.cells:
            expect[y, x] = True
    np.testing.assert_array_equal(net.blocked_now(), expect)


def test_cells_an_obstacle_leaves_are_restored():
    rng = np.random.default_rng(5)
    blocked, start, goal = random_map(rng, 20, 20, 0.15)
    net = Network(GridMap.from_array(blocked), goal, start)
    net.converge()
    base = net.activity()
    free = [tuple(map(int, c[::-1])) for c in np.argwhere(~blocked) if tuple(c[::-1]) != goal]
    for i in range(15):
        cells = [free[(7 * i + k) % len(free)] for k in range(4)]
        net.upsert_obstacle("x", cells, now=0.0)
        net.converge()
        assert net.blocked_now()[[c[1] for c in cells], [c[0] for c in cells]].all()
        assert np.isneginf(net.activity()[[c[1] for c in cells], [c[0] for c in cells]]).all()
    # Overlapping obstacles: a cell stays blocked until the last one leaves it.
    net.upsert_obstacle("y", [free[0]], now=0.0)
    net.upsert_obstacle("z", [free[0]], now=0.0)
    net.remove_obstacle("y")
    assert net.blocked_now()[free[0][1], free[0][0]]
    net.remove_obstacle("x")
    net.remove_obstacle("z")
    net.converge()
    np.testing.assert_array_equal(net.blocked_now(), blocked)
    L = net.activity()
    assert np.array_equal(np.isneginf(L), np.isneginf(base))
    f = np.isfinite(base)
    assert np.abs(L[f] - base[f]).max() <= 1e-8


def test_ttl_expiry_happens_at_the_right_time():
    grid = GridMap.from_rows(["." * 10, "." * 10, "." * 10])
    net = Network(grid, goal=(9, 1), start=(0, 1))
    net.upsert_obstacle("car", [(5, 0), (5, 1), (5, 2)], ttl=5.0, now=100.0)
    assert net.obstacles["car"] == DynamicObstacle(((5, 0), (5, 1), (5, 2)), 105.0)
    net.converge(now=100.0)
    assert net.plan_path(now=104.0).status == Status.UNREACHABLE
    assert net.expire(now=104.999) == []
    assert "car" in net.obstacles and net.blocked_now()[:, 5].all()
    # Refreshing the obstacle restarts its time-to-live.
    net.upsert_obstacle("car", [(5, 0), (5, 1), (5, 2)], ttl=5.0, now=104.0)
    assert net.expire(now=105.0) == []
    assert net.expire(now=109.0) == ["car"]
    assert "car" not in net.obstacles and not net.blocked_now().any()
    assert net.plan_path(now=109.0).status == Status.ARRIVED
    # advance(now=...) expires obstacles before moving.
    net.upsert_obstacle("wall", [(1, 0), (1, 1), (1, 2)], ttl=1.0, now=0.0)
    net.upsert_obstacle("forever", [(3, 0)], now=0.0)
    (r,) = net.advance(1, now=0.5)
    assert r.position == (0, 1) and "wall" in net.obstacles
    (r,) = net.advance(1, now=1.0)
    assert "wall" not in net.obstacles and "forever" in net.obstacles
    assert r.position == (1, 1) and r.status == Status.MOVING
    assert_same_landscape(net, fresh_like(net))


def test_converge_step_and_plan_path_apply_time_to_live():
    # Regression: only advance() and expire() dropped expired obstacles, so plan_path()
    # still routed around a car whose time-to-live had run out.
    grid = GridMap.from_rows(["." * 10, "." * 10, "." * 10])
    wall = [(5, 0), (5, 1), (5, 2)]
    for call in (
        lambda net, now: net.plan_path(now=now),
        lambda net, now: net.converge(now=now),
        lambda net, now: net.step(3, now=now),
    ):
        net = Network(grid, goal=(9, 1), start=(0, 1))
        net.upsert_obstacle("car", wall, ttl=2.0, now=50.0)
        call(net, 51.0)
        assert "car" in net.obstacles
        call(net, 52.5)
        assert "car" not in net.obstacles
        assert net.plan_path(now=52.5).status == Status.ARRIVED
    # Without ``now`` the clock is time.time(), as for upsert_obstacle.
    net = Network(grid, goal=(9, 1), start=(0, 1))
    net.upsert_obstacle("car", wall, ttl=0.01)
    time.sleep(0.05)
    assert net.plan_path().status == Status.ARRIVED and "car" not in net.obstacles


def test_set_goal_warm_start_and_errors():
    rng = np.random.default_rng(9)
    blocked, start, goal = random_map(rng, 18, 18, 0.2)
    net = Network(GridMap.from_array(blocked), goal, start)
    net.converge()
    free = np.argwhere(~blocked)
    for k in range(6):
        y, x = free[(k * 37) % len(free)]
        net.set_goal((int(x), int(y)))
        assert net.goal == (int(x), int(y))
        net.converge()
        assert_same_landscape(net, fresh_like(net))
    from planner_core import GoalOccupiedError, GoalOutsideMapError

    by, bx = np.argwhere(blocked)[0]
    with pytest.raises(GoalOccupiedError):
        net.set_goal((int(bx), int(by)))
    with pytest.raises(GoalOutsideMapError):
        net.set_goal((18, 0))
    # A goal covered by a moving obstacle is rejected too.
    net.upsert_obstacle("o", [tuple(map(int, free[1][::-1]))], now=0.0)
    with pytest.raises(GoalOccupiedError):
        net.set_goal(tuple(map(int, free[1][::-1])))


def test_phase0_rebuilds_a_lost_goal_in_about_a_converge_from_scratch():
    # Regression: phase 0 pushed cells with keys taken before their supports were
    # invalidated, so they popped too early and sat ahead of their supports in the pass
    # order; moving the goal across a 120² map took 17 passes (2.6x the updates of a
    # converge from scratch) instead of 5. A network now blanks such a landscape itself
    # (next test); phase 0 still meets it in a state from before session 13, which does
    # not name the cell its landscape was built from.
    n = 120
    rng = np.random.default_rng(2)
    blocked = rng.random((n, n)) < 0.2
    blocked[:2, :2] = blocked[-2:, -2:] = False
    blocked[n // 2 - 1 : n // 2 + 2, n - 3 :] = False
    grid = GridMap.from_array(blocked)
    net = Network(grid, goal=(n - 2, n // 2), start=(0, 0))
    net.converge()
    net.set_goal((n - 1, n - 1))
    header, arrays = _state.unpack(net.to_bytes())
    del header["source"]
    net = Network.from_bytes(_state.pack(header, arrays))
    warm = net.converge()
    scratch = Network(grid, goal=(n - 1, n - 1), start=(0, 0)).converge()
    assert warm.converged
    assert warm.iterations <= scratch.iterations + 1
    assert warm.updates <= 1.6 * scratch.updates
    assert_same_landscape(net, fresh_like(net))


@pytest.mark.parametrize("params", PARAMS, ids=range(len(PARAMS)))
def test_a_moved_goal_costs_no_more_than_a_converge_from_scratch(params):
    # The old goal was the only positive input, so once it moves no old activity keeps
    # any support, even a cell away. Phase 0 found that out cell by cell: on this map a
    # goal moved to the next cell took 1.2-1.3x the updates of a converge from scratch.
    blocked, start, goal = random_map(np.random.default_rng(7), 60, 60, 0.1)
    grid = GridMap.from_array(blocked)
    net = Network(grid, goal, start, params)
    net.converge()
    path = net.plan_path().path
    assert len(path) > 10
    for new in (path[-2], path[len(path) // 2], goal):
        net.set_goal(new)
        warm = net.converge()
        fresh = Network(grid, new, start, params)
        scratch = fresh.converge()
        assert warm.converged and warm.iterations <= scratch.iterations
        assert warm.updates <= scratch.updates
        assert_same_landscape(net, fresh)


def test_the_real_time_mode_lets_the_old_landscape_decay_after_a_goal_move():
    # Only converge() blanks a landscape whose goal moved: step() runs eq. (1) from the
    # state as it is, so the old activity decays while the new wave spreads.
    blocked, start, goal = random_map(np.random.default_rng(6), 30, 30, 0.2)
    net = Network(GridMap.from_array(blocked), goal, start)
    net.converge()
    L = net.activity()
    net.set_goal(net.plan_path().path[3])
    net.step(2)
    conn = Connections.build(net.params)
    for _ in range(2):
        L = reference_step(L, net._kind, None, conn, net.params)
    got = net.activity()
    assert np.array_equal(np.isneginf(got), np.isneginf(L))
    assert np.isfinite(L).sum() > 100
    f = np.isfinite(L)
    assert np.abs(got[f] - L[f]).max() <= 1e-10  # step()'s active set skips changes < tol
    net.converge()
    assert_same_landscape(net, fresh_like(net))


@pytest.mark.parametrize("model", ["discrete", "shunting"])
@pytest.mark.parametrize("params", [{}, {"safety_margin": 1}], ids=["plain", "hard-margin"])
def test_the_real_time_mode_after_an_obstacle_is_the_reference_step(model, params):
    # An audit: an obstacle placed on a lit cell kept its activity until the next step, so
    # that step (whose kernels read nothing from an obstacle) and the reference step of
    # the landscape as shown differed: -30.4 against -15.2 beside it on a 1x7 corridor.
    # Under a hard margin the obstacle's band, and a moved goal's old exemptions, too.
    rng = np.random.default_rng(11)
    for _ in range(5):
        blocked, start, goal = random_map(rng, 14, 14, 0.15)
        net = Network(GridMap.from_array(blocked), goal, start, Params(model=model, **params))
        net.converge()
        lit = [(x, y) for y, x in np.argwhere(np.isfinite(net.activity())) if (x, y) != goal]
        cell = lit[int(rng.integers(len(lit)))]
        if cell == start:
            continue
        net.upsert_obstacle("car", [cell], now=0.0)
        L = net.activity()
        assert L[cell[1], cell[0]] == -np.inf  # no activity from the moment it is placed
        net.step(3, now=0.0)
        conn = Connections.build(net.params)
        for _ in range(3):
            L = reference_step(L, net._kind, None, conn, net.params)
        got = net.activity()
        assert np.array_equal(np.isneginf(got), np.isneginf(L))
        f = np.isfinite(L)
        assert np.abs(got[f] - L[f]).max() <= 1e-10


def test_a_goal_covered_only_between_converges_keeps_its_landscape():
    blocked, start, goal = random_map(np.random.default_rng(7), 40, 40, 0.2)
    net = Network(GridMap.from_array(blocked), goal, start)
    net.converge()
    before = net.activity()
    net.upsert_obstacle("car", [goal], now=0.0)
    net.remove_obstacle("car")
    res = net.converge(now=0.0)
    assert res.updates < 50  # the goal and its neighbours, checked again
    np.testing.assert_array_equal(net.activity(), before)
    # Covered at the converge, the goal has no input: no activity anywhere. Uncovered, the
    # landscape is rebuilt from it.
    net.upsert_obstacle("car", [goal], now=0.0)
    net.converge(now=0.0)
    assert np.isneginf(net.activity()).all()
    assert net.plan_path(now=0.0).status == Status.UNREACHABLE
    net.remove_obstacle("car")
    net.converge(now=0.0)
    # The uncovered goal holds its activity before the converge, so the rebuild starts
    # from its neighbours: the same fixed point, not the same pass order.
    np.testing.assert_allclose(net.activity(), before, rtol=1e-12)


def test_upsert_out_of_bounds_names_the_cell():
    net = Network(GridMap.from_rows(["...."]), (0, 0))
    with pytest.raises(OutOfBoundsError) as exc:
        net.upsert_obstacle("o", [(1, 0), (4, 0)], now=0.0)
    assert exc.value.field == "cells[1]"
    assert "o" not in net.obstacles


def test_set_position_moves_the_vehicle_and_forgets_its_trail():
    grid = GridMap.from_rows(["......", ".####.", "......"])
    net = Network(grid, goal=(5, 2), start=(0, 0))
    net.advance(2)
    assert net.visited().any() and net.heading is not None
    net.set_position((0, 2))
    assert net.position == (0, 2) and net.heading is None and not net.visited().any()
    steps = net.advance(20)
    assert steps[-1].status == "arrived" and net.position == (5, 2)
    with pytest.raises(StartOccupiedError):
        net.set_position((2, 1))
    with pytest.raises(StartOutsideMapError):
        net.set_position((6, 0))
    net.upsert_obstacle("car", [(3, 0)])
    with pytest.raises(StartOccupiedError):  # a moving obstacle blocks it too
        net.set_position((3, 0))


def test_a_goal_covered_by_a_moving_obstacle_says_so() -> None:
    # It said "no free route connects the start to the goal" (an audit).
    net = Network(GridMap.from_rows(["....", "...."]), (3, 1), (0, 0))
    net.upsert_obstacle("car", [(3, 1)])
    res = net.plan_path()
    assert res.status == Status.UNREACHABLE
    assert res.reason == "a moving obstacle covers the goal"


@pytest.mark.parametrize(
    ("rows", "goal", "start", "params", "warm"),
    [
        ([".........##..", "......#......", "....#......#.", "..#.#.#......",
          "...##.......#", "..#...##....."], (0, 0), (12, 5), Params(), True),
        (["....", "....", "##..", "....", "#...", ".##.", "...."], (0, 0), (3, 6),
         Params(model="shunting", safety_margin=1, safety_mode="soft"), False),
    ],
    ids=["discrete-warm", "shunting-soft"],
)  # fmt: skip
def test_the_refinement_ends_at_the_reference_fixed_point(rows, goal, start, params, warm):
    # Regression (an audit): a refined cell's value assumes its neighbours below follow
    # its change; one fed mostly by others does not, never moves enough to tell the cell,
    # and the cell kept the error: 8.6e-10 in L after one obstacle on this 6x13 map
    # (tolerance 1e-12), 1.7e-8 with the shunting model and a soft margin.
    net = Network(GridMap.from_rows(rows), goal, start, params)
    if warm:
        net.converge()
    car = (10, 4) if warm else (3, 1)
    net.upsert_obstacle("car", [car])
    net.converge()
    L = net.activity()
    pen = None if net._pen is None else net._pen.astype(np.float64)
    ref = L
    for _ in range(1000):
        ref = reference_step(ref, net._kind, pen, net._conn, net.params)
    f = np.isfinite(ref)
    assert np.array_equal(f, np.isfinite(L))
    assert np.abs(L[f] - ref[f]).max() <= 1e-10


def _snapshot(net: Network) -> tuple[object, ...]:
    obstacles = {oid: net.obstacles[oid] for oid in net.obstacles}
    return obstacles, net.blocked_now().copy(), net.activity(), net.converged


def test_a_refused_obstacle_update_changes_nothing():
    # An audit: an upsert refused for a cell's coverage count had already taken the
    # obstacle off its old cells without restoring them, so the route there stayed blocked
    # with no obstacle left to remove.
    net = Network(GridMap.from_rows([".....", "####."]), (4, 0), (0, 0))
    net.update_obstacles([(f"o{i}", [(4, 1)], None) for i in range(65535)], now=0.0)
    net.upsert_obstacle("A", [(2, 0)], now=0.0)
    net.converge(now=0.0)
    before = _snapshot(net)
    with pytest.raises(InvalidParameterError, match="covered by more than 65535") as exc:
        net.upsert_obstacle("A", [(4, 1)], now=0.0)
    assert (exc.value.field, exc.value.value) == ("cells[0]", [4, 1])
    refused = [
        ([("A", [(4, 1)], None)], [], "upsert[0].cells[0]"),
        ([("B", [(0, 0)], None), ("C", [(1, 0), (9, 9)], None)], ["A"], "upsert[1].cells[1]"),
        ([("B", [(0, 0)], -1.0)], [], "upsert[0].ttl"),
        ([("", [(0, 0)], None)], [], "upsert[0].id"),
        ([("B", [(0, 0)], None)], ["A", 7], "remove[1]"),
    ]
    for upsert, remove, field in refused:
        with pytest.raises(PlannerError) as exc:
            net.update_obstacles(upsert, remove, clear=field == "upsert[0].ttl", now=0.0)
        assert exc.value.field == field
        after = _snapshot(net)
        assert after[0] == before[0] and after[3] == before[3]
        np.testing.assert_array_equal(after[1], before[1])
        np.testing.assert_array_equal(after[2], before[2])
    # What a batch within the limit does: o7 freed a place on (4, 1) for D.
    missing = net.update_obstacles([("D", [(4, 1)], None)], ["o7", "nope"], now=0.0)
    assert missing == ["nope"] and "D" in net.obstacles and "o7" not in net.obstacles
    net.clear_obstacles()
    assert net.plan_path(now=0.0).path[-1] == (4, 0)


def test_a_batch_of_far_apart_obstacles_refreshes_around_each(monkeypatch):
    # An audit: one window spanned every changed cell, so two cars at opposite corners
    # of a 2048² map refreshed all of it (214 ms with a margin, 0.6 ms one at a time).
    n = 512
    net = Network(GridMap.from_array(np.zeros((n, n), bool)), (n - 1, n - 1),
                  params=Params(safety_margin=1))  # fmt: skip
    net.update_obstacles([("a", [(5, 5)], None), ("b", [(n - 6, n - 6)], None)], now=0.0)
    windows = []
    refresh = Network._refresh_window

    def spy(self, y0, y1, x0, x1):
        windows.append((y1 - y0) * (x1 - x0))
        refresh(self, y0, y1, x0, x1)

    monkeypatch.setattr(Network, "_refresh_window", spy)
    net.update_obstacles([("a", [(6, 5)], None), ("b", [(n - 5, n - 6)], None)], now=0.0)
    assert sum(windows) < 100  # two 4x3 windows and the exempt cells, not 512²
    monkeypatch.undo()
    net.converge(now=0.0)
    assert_same_landscape(net, fresh_like(net))


def test_batch_inputs_that_are_not_lists_or_triples_are_named():
    net = Network(GridMap.from_rows(["......"] * 3), (5, 2), (0, 0))
    net.update_obstacles([("car", [(2, 0)], None), ("c", [(3, 0)], None)])
    bad = [
        ({"remove": "car"}, "remove"),  # its characters are no ids: "c" was removed
        ({"remove": None}, "remove"),
        ({"upsert": None}, "upsert"),
        ({"upsert": [("x", [(1, 1)])]}, "upsert[0]"),
        ({"max_cells": "5"}, "max_cells"),
        ({"max_cells": float("nan")}, "max_cells"),
        ({"max_cells": True}, "max_cells"),
        ({"max_cells": -1}, "max_cells"),
    ]
    for kwargs, field in bad:
        with pytest.raises(InvalidParameterError) as exc:
            net.update_obstacles(**kwargs)
        assert exc.value.field == field
    assert sorted(net.obstacles) == ["c", "car"]
    # Over a limit lowered since, a batch that adds nothing is taken; one that adds is not.
    assert net.update_obstacles(remove=["zz"], max_cells=1) == ["zz"]
    net.update_obstacles(max_cells=0)
    with pytest.raises(InvalidParameterError) as exc:
        net.update_obstacles([("d", [(4, 0)], None)], max_cells=1)
    assert exc.value.field == "upsert" and exc.value.value == 3


def test_the_overflow_names_the_upsert_that_takes_the_cell_past_the_count():
    net = Network(GridMap.from_rows(["......"]), (5, 0), (0, 0))
    net.update_obstacles([(f"o{i}", [(2, 0)], None) for i in range(65534)], now=0.0)
    with pytest.raises(InvalidParameterError) as exc:  # the second "dup" replaces the first
        net.update_obstacles([("dup", [(2, 0)], None), ("dup", [(2, 0)], None),
                              ("z", [(2, 0)], None)])  # fmt: skip
    assert exc.value.field == "upsert[2].cells[0]"


def _reachable(net: Network, corner_cutting: bool) -> bool:
    """Whether the goal can be reached from the vehicle's cell past every blocked cell now."""
    blocked = np.array(net.grid.blocked)
    for o in net.obstacles.values():
        for x, y in o.cells:
            blocked[y, x] = True
    (px, py), (gx, gy) = net.position, net.goal
    if blocked[gy, gx] or blocked[py, px]:
        return False
    dist = octile_dijkstra(blocked, net.goal, corner_cutting=corner_cutting)
    return bool(np.isfinite(dist[py, px]))


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 2**32 - 1), st.booleans(), st.sampled_from([1.0, 2**0.5, 2.3]),
    st.integers(1, 3),
)  # fmt: skip
def test_real_time_unreachable_only_when_the_goal_is_cut_off(seed, corner_cutting, radius, k):
    # Cars appear, move and go and the goal moves while the vehicle steps k iterations a
    # move; then nothing changes. "unreachable" never comes while a route exists, and once
    # the map stays still the vehicle arrives or is told it cannot.
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(4, 13)), int(rng.integers(4, 13))
    blocked, start, goal = random_map(rng, h, w, float(rng.choice([0.1, 0.25, 0.35])))
    params = Params(corner_cutting=corner_cutting, radius=radius)
    net = Network(GridMap.from_array(blocked), goal, start, params)
    free = [(int(x), int(y)) for y, x in np.argwhere(~blocked)]
    cc = corner_cutting and radius >= 2**0.5
    changes = int(rng.integers(5, 40))
    for t in range(changes + 4 * h * w):
        if t < changes:
            cell = free[rng.integers(len(free))]
            event = rng.random()
            if event < 0.4 and cell != net.position:
                net.upsert_obstacle(f"car{rng.integers(3)}", [cell], now=0.0)
            elif event < 0.5 and net.obstacles:
                net.remove_obstacle(next(iter(net.obstacles)))
            elif event < 0.55 and not any(cell in o.cells for o in net.obstacles.values()):
                net.set_goal(cell)
        (r,) = net.advance(1, iterations=k, now=0.0)
        if r.status == Status.UNREACHABLE:
            assert not _reachable(net, cc), (t, r)
        if t >= changes and r.status in (Status.ARRIVED, Status.UNREACHABLE):
            break
    assert r.status == (Status.ARRIVED if _reachable(net, cc) else Status.UNREACHABLE)
