"""Network.plan_path / advance on static maps, checked against an octile Dijkstra oracle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from oracle import (
    check_path,
    csgraph_octile,
    octile_dijkstra,
    octile_length,
    perfect_maze,
    random_map,
)
from scipy import ndimage

from planner_core import GridMap, Network, OutOfBoundsError, Params, Status
from planner_core.navigation import choose_move

# Issue 2 asks for 1.015, the price of a diagonal in the model's single best path. Two things
# exceed it. Eq. (5) ranks neighbours by raw activity, so a diagonal neighbour slightly ahead
# of a straight one wins although the diagonal step costs more; the "weighted" move rule
# ranks them by w_ij x_j and avoids that. And eq. (1) sums activity over all paths, so where
# many near-shortest routes crowd together they can outweigh one shortest route, whatever the
# rule. Over 300 seeded maps (test_length_ratio_distribution_over_300_seeded_maps): eq. (5)
# 98.2% exactly optimal, p99 1.012, max 1.0458; weighted 99.6%, p99 1.000, max 1.0195.
RATIO_BOUND = 1.05


def _plan(blocked, start, goal, **params):
    net = Network(GridMap.from_array(blocked), goal, start, Params(**params))
    return net, net.plan_path()


def _check_against_oracle(blocked, start, goal, *, corner_cutting=False, move_rule="activity"):
    """Plan, validate the path and return the octile length ratio (None if unreachable)."""
    _, res = _plan(blocked, start, goal, corner_cutting=corner_cutting, move_rule=move_rule)
    dist = octile_dijkstra(blocked, goal, corner_cutting=corner_cutting)
    opt = dist[start[1], start[0]]
    if not np.isfinite(opt):
        assert res.status == Status.UNREACHABLE, (res.status, res.reason)
        assert res.path == [start]
        assert res.reason
        return None
    assert res.status == Status.ARRIVED, (res.status, res.reason)
    check_path(blocked, res.path, start, goal, corner_cutting=corner_cutting)
    assert math.isclose(res.length, octile_length(res.path), rel_tol=1e-12)
    # Never shorter than the optimum (that would mean an illegal move slipped through).
    assert res.length >= opt - 1e-9
    return res.length / opt if opt > 0 else 1.0


# Maps are drawn as (height, width, seed, density) so that hypothesis reports plain numbers.
map_specs = st.tuples(
    st.integers(5, 30), st.integers(5, 30), st.integers(0, 2**32 - 1),
    st.sampled_from([0.1, 0.25, 0.35]),
)  # fmt: skip


def build(spec):
    h, w, seed, density = spec
    return random_map(np.random.default_rng(seed), h, w, density)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(map_specs, st.booleans(), st.sampled_from(["activity", "weighted"]))
def test_plan_path_valid_and_connected_iff_oracle(spec, corner_cutting, move_rule):
    blocked, start, goal = build(spec)
    ratio = _check_against_oracle(
        blocked, start, goal, corner_cutting=corner_cutting, move_rule=move_rule
    )
    # Sanity bound only: eq. (5) and eq. (1)'s sum over all paths can make the roll-out a few
    # percent longer than the optimum; how often the 1.5% holds is checked below.
    assert ratio is None or ratio <= 1.10


def _ratio_distribution(n_maps: int, seed: int, move_rule: str):
    rng = np.random.default_rng(seed)
    ratios, unreachable, worst = [], 0, []
    for _ in range(n_maps):
        h, w = int(rng.integers(5, 31)), int(rng.integers(5, 31))
        blocked, start, goal = random_map(rng, h, w, 0.25)
        r = _check_against_oracle(blocked, start, goal, move_rule=move_rule)
        if r is None:
            unreachable += 1
            continue
        ratios.append(r)
        if r > RATIO_BOUND:
            worst.append((r, GridMap.from_array(blocked).to_rows(), start, goal))
    return np.array(ratios), unreachable, worst


# Per rule: the least share of exactly optimal paths, the largest p99 and the most paths
# beyond the 1.5% over the 300 maps, with a little room (measured: 0.9815 / 1.0123 /
# 3 of 271, and 0.9963 / 1.0000 / 1).
@pytest.mark.parametrize(
    ("move_rule", "min_exact", "max_p99", "max_over"),
    [("activity", 0.975, 1.015, 4), ("weighted", 0.99, 1.0, 1)],
)
def test_length_ratio_distribution_over_300_seeded_maps(move_rule, min_exact, max_p99, max_over):
    ratios, unreachable, worst = _ratio_distribution(300, seed=1, move_rule=move_rule)
    exact = float(np.mean(ratios <= 1 + 1e-9))
    print(
        f"\n[length ratio, {move_rule}] maps={len(ratios) + unreachable} "
        f"connected={len(ratios)} unreachable={unreachable} exactly-optimal={exact:.4f} "
        f"p50={np.percentile(ratios, 50):.4f} p90={np.percentile(ratios, 90):.4f} "
        f"p99={np.percentile(ratios, 99):.4f} max={ratios.max():.4f} "
        f"over-1.015={int(np.sum(ratios > 1.015))} over-{RATIO_BOUND}={len(worst)}"
    )
    assert len(ratios) > 200
    assert exact >= min_exact
    assert np.percentile(ratios, 99) <= max_p99 + 1e-9
    assert int(np.sum(ratios > 1.015)) <= max_over
    assert ratios.max() <= RATIO_BOUND, (
        f"{len(worst)} maps exceed the bound; worst: ratio={max(worst)[0]:.5f} "
        f"start={max(worst)[2]} goal={max(worst)[3]} rows={max(worst)[1]}"
    )


def test_the_weighted_rule_takes_the_straight_route_where_eq5_steps_aside():
    """A crop of the worst map of the distribution above (seed 1): at (11, 3) the vehicle
    has a straight and a diagonal neighbour ahead, the diagonal (10, 2) a little more
    active. Eq. (5) takes it and goes over the top row (18.899, 4.6% longer); ranked by
    w_ij x_j the straight neighbour wins and the vehicle keeps to the bottom row, the
    optimum (18.071)."""
    rows = [
        "............#.#..",
        "..#..#....##..#.#",
        "..#..#.....##....",
        "..............##.",
    ]
    blocked = GridMap.from_rows(rows).blocked
    start, goal = (16, 0), (0, 1)
    net, eq5 = _plan(blocked, start, goal)
    L = net.activity()
    assert 0 < L[2, 10] - L[3, 10] < net.params.gamma  # ahead, by less than gamma
    at = eq5.path.index((11, 3))
    assert eq5.path[at + 1] == (10, 2) and (8, 0) in eq5.path
    assert eq5.length == pytest.approx(9 + 7 * np.sqrt(2), rel=1e-12)
    _, weighted = _plan(blocked, start, goal, move_rule="weighted")
    check_path(blocked, weighted.path, start, goal)
    assert weighted.path[weighted.path.index((11, 3)) + 1] == (10, 3)
    assert weighted.length == pytest.approx(octile_dijkstra(blocked, goal)[0, 16])
    assert weighted.length == pytest.approx(11 + 5 * np.sqrt(2), rel=1e-12)


def test_on_an_open_field_the_weighted_rule_climbs_a_staircase_unless_turns_are_tolerated():
    # ADR 0003: both rules find the octile optimum; eq. (5) goes diagonal, then straight,
    # while the weighted rule follows the share of shortest routes along the straight line.
    grid = GridMap.from_array(np.zeros((40, 60), dtype=bool))
    start, goal = (0, 0), (59, 20)
    optimum = 39 + 20 * math.sqrt(2)
    eq5 = Network(grid, goal, start).plan_path()
    assert eq5.length == pytest.approx(optimum) and eq5.turns == 1
    turns = []
    for tolerance in (1e-6, 0.25, 0.5, 1.0):
        params = Params(move_rule="weighted", turn_tolerance=tolerance)
        res = Network(grid, goal, start, params).plan_path()
        assert res.length == pytest.approx(optimum)
        turns.append(res.turns)
    assert turns[0] > 30
    assert turns == sorted(turns, reverse=True) and turns[-1] <= 3


@pytest.mark.parametrize("move_rule", ["activity", "weighted"])
@pytest.mark.parametrize("model", ["discrete", "shunting"])
def test_each_move_is_the_best_neighbour_under_its_rule(move_rule, model):
    """Eq. (5) (highest x_j) or the weighted rule (highest w_ij x_j, with the weights of
    Params.weight) at every cell of paths on seeded random maps; no turning tie-break."""
    rng = np.random.default_rng(5)
    for _ in range(15):
        blocked, start, goal = random_map(rng, int(rng.integers(6, 20)), int(rng.integers(6, 20)))
        params = Params(model=model, move_rule=move_rule, turn_tolerance=0.0)
        net = Network(GridMap.from_array(blocked), goal, start, params)
        res = net.plan_path()
        L = net.activity()
        h, w = blocked.shape
        for (x, y), nxt in zip(res.path, res.path[1:], strict=False):
            scores = {}
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    nx, ny = x + dx, y + dy
                    if (dx, dy) == (0, 0) or not (0 <= nx < w and 0 <= ny < h):
                        continue
                    if blocked[ny, nx] or (dx and dy and blocked[y, nx] and blocked[ny, x]):
                        continue
                    if L[ny, nx] > L[y, x]:
                        weight = params.weight(math.hypot(dx, dy))
                        scores[nx, ny] = L[ny, nx] + (
                            math.log(weight) if move_rule == "weighted" else 0.0
                        )
            assert scores[nxt] == max(scores.values()), ((x, y), nxt, scores)


def test_ratio_bound_on_small_map():
    """A crop of map 11 of the distribution above (seed 1), where both rules go over 1.5%.

    The optimum is 1 straight step, 1 diagonal and 10 straight steps up the right-hand
    column x=3 (11 + sqrt(2)). The roll-out goes up the open left side instead: 7 straight
    + 4 diagonal = 12.657 (2.0% longer). Eq. (1) sums the activity over all paths, so a
    region with many near-shortest routes outweighs a single shortest one; 1.015
    (~ sqrt(2) / (1 + gamma / (ln(1/beta) + gamma))) only bounds the single best path.
    """
    rows = [
        "....",
        "....",
        "..#.",
        "....",
        "....",
        "....",
        "....",
        "..#.",
        "....",
        ".#..",
        "..#.",
        "....",
    ]
    blocked = GridMap.from_rows(rows).blocked
    for move_rule in ("activity", "weighted"):
        ratio = _check_against_oracle(blocked, (1, 11), (3, 0), move_rule=move_rule)
        assert ratio is not None
        # The known excess of the summed-activity model on this map, pinned so a change shows.
        assert ratio == pytest.approx((7 + 4 * np.sqrt(2)) / (11 + np.sqrt(2)), rel=1e-9)


def test_unreachable_returns_start_only():
    grid = GridMap.from_rows(
        [
            "..#..",
            "..#..",
            "..#..",
        ]
    )
    net = Network(grid, goal=(4, 1), start=(0, 0))
    res = net.plan_path()
    assert res.status == Status.UNREACHABLE
    assert res.path == [(0, 0)]
    assert "no free route" in (res.reason or "")
    # The diagonal-only gap is closed without corner cutting, open with it.
    diag = GridMap.from_rows([".#", "#."])
    assert Network(diag, (1, 1), (0, 0)).plan_path().status == Status.UNREACHABLE
    res = Network(diag, (1, 1), (0, 0), Params(corner_cutting=True)).plan_path()
    assert res.status == Status.ARRIVED and res.path == [(0, 0), (1, 1)]


def test_seeded_loop_with_corner_cutting():
    rng = np.random.default_rng(11)
    for _ in range(40):
        blocked, start, goal = random_map(rng, int(rng.integers(5, 25)), int(rng.integers(5, 25)))
        for cc in (False, True):
            r = _check_against_oracle(blocked, start, goal, corner_cutting=cc)
            assert r is None or r <= 1.10


@settings(max_examples=25, deadline=None)
@given(map_specs)
def test_advance_step_by_step_matches_plan_path(spec):
    blocked, start, goal = build(spec)
    grid = GridMap.from_array(blocked)
    planned = Network(grid, goal, start).plan_path()
    net = Network(grid, goal, start)
    cells = [start]
    statuses = []
    for _ in range(grid.n_cells):
        (r,) = net.advance(1, now=0.0)
        statuses.append(r.status)
        if r.status in (Status.ARRIVED, Status.UNREACHABLE):
            if r.status == Status.ARRIVED:
                cells.append(r.position)
            break
        assert r.status == Status.MOVING, r
        assert r.command == r.position
        cells.append(r.position)
    assert net.position == cells[-1]
    if planned.status == Status.ARRIVED:
        assert statuses[-1] == Status.ARRIVED
        assert cells == planned.path
    else:
        assert planned.status == Status.UNREACHABLE
        assert statuses == [Status.UNREACHABLE]
        assert cells == [start]
    # Further advances after arrival report arrival without moving.
    if planned.status == Status.ARRIVED:
        (again,) = net.advance(1, now=0.0)
        assert again.status == Status.ARRIVED and again.position == goal


def test_docstring_example_and_goal_equals_start():
    grid = GridMap.from_rows(["....", ".##.", "...."])
    res = Network(grid, goal=(3, 2), start=(0, 0)).plan_path()
    assert res.status == Status.ARRIVED
    check_path(grid.blocked, res.path, (0, 0), (3, 2))
    assert res.length == pytest.approx(octile_dijkstra(grid.blocked, (3, 2))[0, 0])
    same = Network(grid, goal=(1, 0), start=(1, 0)).plan_path()
    assert same.status == Status.ARRIVED and same.path == [(1, 0)] and same.length == 0


# -- large maps ---------------------------------------------------------------------------


@pytest.mark.slow
def test_large_random_600x600():
    rng = np.random.default_rng(600)
    blocked = rng.random((600, 600)) < 0.2
    start, goal = (3, 4), (590, 585)
    for x, y in (start, goal):
        blocked[y - 1 : y + 2, x - 1 : x + 2] = False
    dist = csgraph_octile(blocked, goal)
    assert np.isfinite(dist[start[1], start[0]])
    net = Network(GridMap.from_array(blocked), goal, start)
    res = net.plan_path()
    assert res.status == Status.ARRIVED, res.reason
    check_path(blocked, res.path, start, goal)
    ratio = res.length / dist[start[1], start[0]]
    print(f"\n[600x600] length={res.length:.3f} optimum={dist[start[1], start[0]]:.3f} "
          f"ratio={ratio:.5f}")  # fmt: skip
    assert ratio <= 1.03
    # The far-corner activity is ~1e-3500: only the log domain represents it.
    assert net.activity()[start[1], start[0]] < math.log(np.finfo(float).tiny)


@pytest.mark.slow
def test_4096_map_converges_without_underflow_and_takes_the_shortest_way():
    # Issue 2, item 2: the state works on 4096x4096 maps. A wall across the middle with
    # one gap, which a path may enter and leave diagonally (each such step passes one
    # blocked cell, not two): the optimum is the octile distance to the gap and from it.
    n = 4096
    blocked = np.zeros((n, n), dtype=bool)
    yw, xg = n // 2, n // 4
    blocked[yw, :] = True
    blocked[yw, xg] = False
    start, goal = (0, 0), (n - 1, n - 1)

    def octile(a, b):
        dx, dy = abs(a[0] - b[0]), abs(a[1] - b[1])
        return max(dx, dy) - min(dx, dy) + math.sqrt(2) * min(dx, dy)

    opt = octile(start, (xg, yw)) + octile((xg, yw), goal)
    net = Network(GridMap.from_array(blocked), goal, start)
    res = net.plan_path()
    assert res.status == Status.ARRIVED, res.reason
    check_path(blocked, res.path, start, goal)
    assert res.length == pytest.approx(opt, rel=1e-12)
    # ~e^-44700 at the start: float64 ends at e^-745
    assert -50_000 < net.activity()[0, 0] < math.log(np.finfo(float).tiny)


@pytest.mark.slow
def test_large_perfect_maze():
    rng = np.random.default_rng(150)
    blocked = perfect_maze(rng, 150)  # 301 x 301
    start, goal = (1, 1), (299, 299)
    dist = csgraph_octile(blocked, goal)
    opt = dist[start[1], start[0]]
    assert np.isfinite(opt) and opt > 500  # winding: far longer than the diagonal
    res = Network(GridMap.from_array(blocked), goal, start).plan_path()
    assert res.status == Status.ARRIVED, res.reason
    check_path(blocked, res.path, start, goal)
    # A perfect maze has one simple path between two cells: it must be exactly that one.
    assert res.length == pytest.approx(opt, rel=1e-12)
    print(f"\n[maze 301x301] path cells={len(res.path)} optimum={opt:.1f}")


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(map_specs, st.booleans(), st.sampled_from(["activity", "weighted"]))
def test_turning_preference_never_lengthens_a_static_path(spec, corner_cutting, move_rule):
    """Issue 2, item 6: the least-turning tie-break may change the path, never its length."""
    blocked, start, goal = build(spec)
    _, plain = _plan(blocked, start, goal, corner_cutting=corner_cutting, turn_tolerance=0.0,
                     move_rule=move_rule)  # fmt: skip
    _, turning = _plan(blocked, start, goal, corner_cutting=corner_cutting, move_rule=move_rule)
    assert turning.status == plain.status
    assert turning.length <= plain.length + 1e-9


@pytest.mark.parametrize(("gap", "keeps_heading"), [(0.0, True), (5e-7, True), (2e-6, False)])
def test_turning_preference_breaks_only_near_ties(gap, keeps_heading):
    """Heading east, the east neighbour within turn_tolerance (1e-6) of the best is kept."""
    L = np.full((3, 3), -30.0)
    L[1, 1] = -20.0  # the vehicle's cell
    L[0, 2] = -10.0  # north-east: the best neighbour
    L[1, 2] = -10.0 - gap  # east, straight ahead
    kind = np.zeros((3, 3), dtype=np.uint8)
    move, _ = choose_move(
        L, kind, (1, 1), (1, 0), None, corner_cutting=False,
        turn_tolerance=Params().turn_tolerance,
    )  # fmt: skip
    assert move == ((2, 1) if keeps_heading else (2, 0))


# -- the paper's real-time mode: a few iterations per move ---------------------------------


def test_real_time_mode_waits_for_the_wave_then_moves():
    # advance(iterations=k): the vehicle waits while the activity has not reached it.
    grid = GridMap.from_rows(["." * 30])
    net = Network(grid, (29, 0), (0, 0))
    first = net.advance(5, iterations=1)
    assert [r.status for r in first] == [Status.WAITING] * 5
    assert all(r.position == (0, 0) and r.command == (0, 0) for r in first)
    statuses = []
    for _ in range(200):
        (r,) = net.advance(1, iterations=3)
        statuses.append(r.status)
        if r.status == Status.ARRIVED:
            break
    assert statuses[-1] == Status.ARRIVED and net.position == (29, 0)
    assert Status.MOVING in statuses
    # one cell per move, never backwards
    assert statuses.count(Status.MOVING) == 28


def _drive(net, moves, iterations=3):
    return [r.status for _ in range(moves) for r in net.advance(1, iterations=iterations)]


# The goal's room, closed off by a wall with no door, beside the open area the vehicle is in.
_WALLED = [
    "..........",
    "..........",
    "......####",
    "......#...",
    "......#...",
]


def test_real_time_mode_says_unreachable_when_the_goal_moves_out_of_reach():
    # Eq. (1) lets the old landscape decay, and in the log domain it never reaches 0, so
    # before session 20 the vehicle went on climbing it, then waited there for ever.
    net = Network(GridMap.from_rows(_WALLED), (0, 0), (5, 4))
    assert _drive(net, 30)[-1] == Status.ARRIVED
    net.set_goal((8, 4))
    assert _drive(net, 5) == [Status.UNREACHABLE] * 5
    assert net.position == (0, 0) and not net.converged
    net.set_goal((9, 0))  # back within reach: the new wave still has to come
    statuses = _drive(net, 60)
    assert Status.UNREACHABLE not in statuses
    assert statuses[-1] == Status.ARRIVED and net.position == (9, 0)


def test_real_time_mode_says_unreachable_while_a_region_is_cut_off():
    # A car closes the only door between the vehicle's room and the goal. The room keeps
    # activity that decays for ever; the vehicle climbs it to the door, where it must not
    # wait for ever. Once the car leaves, it goes on to the goal.
    rows = [
        "....#....",
        "....#....",
        ".........",
        "....#....",
        "....#....",
    ]
    net = Network(GridMap.from_rows(rows), (8, 2), (0, 0))
    net.converge()
    net.upsert_obstacle("car", [(4, 2)], now=0.0)
    statuses = _drive(net, 20, iterations=2)
    assert statuses[-1] == Status.UNREACHABLE
    # and it stays so: an audit saw moving again between two (the old activity shifts)
    assert set(statuses[statuses.index(Status.UNREACHABLE) :]) == {Status.UNREACHABLE}
    assert net.position[0] < 4
    net.remove_obstacle("car")
    statuses = _drive(net, 60)
    assert statuses[-1] == Status.ARRIVED


def test_real_time_mode_says_unreachable_while_an_obstacle_covers_the_goal():
    net = Network(GridMap.from_rows(["." * 12]), (11, 0), (0, 0))
    assert Status.MOVING in _drive(net, 8)
    net.upsert_obstacle("car", [(11, 0)], now=0.0)
    before = net.position
    assert _drive(net, 3) == [Status.UNREACHABLE] * 3
    assert net.position == before
    net.remove_obstacle("car")
    assert _drive(net, 40)[-1] == Status.ARRIVED


def test_real_time_mode_says_unreachable_when_the_goal_is_covered_before_the_wave_came():
    # The old wave, with no input left, still spreads to new cells, so a vehicle it has not
    # reached would have waited until it covered the whole region.
    net = Network(GridMap.from_rows(["." * 60]), (59, 0), (0, 0))
    assert _drive(net, 3, iterations=1) == [Status.WAITING] * 3
    net.upsert_obstacle("car", [(59, 0)], now=0.0)
    assert _drive(net, 1, iterations=1) == [Status.UNREACHABLE]


def test_real_time_mode_says_unreachable_at_once_after_the_goal_was_covered_and_freed():
    # An audit: a converge or a stationary landscape with the goal covered left it built
    # from no target, and once the car left the goal the next moved goal went unnoticed:
    # the vehicle drove 158 moves towards the old one.
    w = 40
    rows = ["." * w for _ in range(6)]
    rows[2], rows[3], rows[4] = (
        "." * (w - 4) + "###.",
        "." * (w - 4) + "#.#.",
        "." * (w - 4) + "###.",
    )
    net = Network(GridMap.from_rows(rows), (w - 1, 0), (10, 5))
    net.upsert_obstacle("car", [(w - 1, 0)], now=0.0)
    assert _drive(net, 1, iterations=2) == [Status.UNREACHABLE]
    net.converge()  # with the goal covered: a blank landscape
    net.remove_obstacle("car")
    assert Status.MOVING in _drive(net, 12)
    net.set_goal((w - 3, 3))  # walled off
    assert _drive(net, 1) == [Status.UNREACHABLE]


def test_a_restored_real_time_network_answers_as_the_original():
    # _stalled and the goal found within reach are state: with no iteration to run (0 per
    # move) a restored network said "waiting" where the original said "unreachable".
    net = Network(GridMap.from_rows([".#....", "##....", "......"]), (5, 2), (0, 0))
    assert net.advance(20, iterations=1)[-1].status == Status.UNREACHABLE  # stops there
    assert not net.converged
    back = Network.from_bytes(net.to_bytes())
    assert _drive(back, 3, iterations=0) == _drive(net, 3, iterations=0) == [Status.UNREACHABLE] * 3
    net = Network(GridMap.from_rows(_WALLED), (0, 0), (5, 4))
    net.converge()
    net.set_goal((9, 0))
    assert _drive(net, 1) == [Status.MOVING]
    net.upsert_obstacle("door", [(6, 0), (6, 1)], now=0.0)  # now cut off, climbing
    back = Network.from_bytes(net.to_bytes())
    assert _drive(back, 5, iterations=1) == _drive(net, 5, iterations=1)


def test_a_moved_goal_is_checked_for_reach_once_while_cars_move(monkeypatch):
    # An audit: after a goal move every move labelled the whole map again while a car
    # kept moving (14 ms a move on 1024²) until the landscape was stationary once more.
    net = Network(GridMap.from_rows(["." * 30] * 6), (29, 0), (0, 5))
    net.converge()
    net.set_goal((29, 5))
    calls = []
    real = ndimage.label
    monkeypatch.setattr(ndimage, "label", lambda *a, **k: calls.append(1) or real(*a, **k))
    for t in range(10):
        net.upsert_obstacle("car", [(10 + t, 0)], now=0.0)
        assert _drive(net, 1, iterations=1) == [Status.MOVING]
    assert len(calls) == 1


def test_real_time_reach_is_checked_for_every_new_goal():
    # An audit: the check ran only while the landscape's own target was gone, so a goal
    # set back to that cell, or a moved goal after a capped converge (which builds from
    # the new goal), went unnoticed for 5 and 91 moves.
    rows = ["....#....", "....#....", ".........", "....#....", "....#...."]
    net = Network(GridMap.from_rows(rows), (8, 2), (0, 2))
    net.converge()
    net.set_goal((0, 0))
    assert _drive(net, 2) == [Status.MOVING, Status.ARRIVED]
    net.upsert_obstacle("car", [(4, 2)], now=0.0)
    net.set_goal((8, 2))
    assert _drive(net, 1) == [Status.UNREACHABLE]
    net = Network(GridMap.from_rows(_WALLED), (0, 0), (5, 4))
    net.converge()
    net.set_goal((8, 4))
    net.converge(max_iterations=1)
    assert _drive(net, 1) == [Status.UNREACHABLE]


def test_a_converge_cut_short_after_a_moved_goal_leaves_the_vehicle_waiting():
    # An audit: a real-time move left the wave marked as stalled, a converge that ran out
    # of time after a moved goal blanked the landscape and rebuilt only part of it, and the
    # dark vehicle was told "unreachable" on an open map (stored so, for every later move).
    net = Network(GridMap.from_rows(["." * 200] * 200), (199, 199), (0, 0))
    net.converge()
    net.set_goal((199, 198))
    assert _drive(net, 1, iterations=1) == [Status.MOVING]
    (r,) = net.advance(1, time_budget=0.0)
    assert r.status == Status.WAITING
    assert Network.from_bytes(net.to_bytes()).advance(1, iterations=0)[0].status == Status.WAITING


def test_real_time_reach_counts_the_moves_the_vehicle_can_make():
    # An audit: at radius 1 activity takes no diagonal, but with corner cutting the
    # vehicle does, out of a cell activity cannot reach; it was told "unreachable".
    rows = [".#....", "#.#...", ".#....", "......"]
    params = Params(radius=1.0, corner_cutting=True)
    net = Network(GridMap.from_rows(rows), (5, 3), (1, 1), params)
    assert net.plan_path().status == Status.ARRIVED
    net.converge()
    net.set_goal((5, 0))
    statuses = _drive(net, 20, iterations=2)
    assert Status.UNREACHABLE not in statuses and statuses[-1] == Status.ARRIVED


def test_a_restored_blank_landscape_runs_the_same_iterations():
    # An audit: repeated pending cells counted towards the scan for a blank landscape, and
    # a restored state holds none, so it ran one iteration where the original ran none.
    grid = GridMap.from_rows(["." * 10] * 10)

    def covered():
        net = Network(grid, (9, 9), (0, 0))
        net.upsert_obstacle("car", [(9, 9)], now=0.0)
        return net

    kept, back = covered(), Network.from_bytes(covered().to_bytes())
    assert back.advance(1, iterations=1, now=0.0) == kept.advance(1, iterations=1, now=0.0)
    assert back.to_bytes() == kept.to_bytes()


def test_real_time_mode_tells_a_sealed_vehicle_while_a_car_moves_elsewhere():
    # No activity reaches the vehicle's room. A car moving every step changes an input each
    # time, and the cell it leaves is reached again at once, but that is not a wave coming.
    net = Network(GridMap.from_rows(_WALLED), (0, 0), (8, 4))
    statuses = []
    for t in range(40):
        net.upsert_obstacle("car", [(t % 6, 1)], now=0.0)
        statuses += [r.status for r in net.advance(1, iterations=1, now=0.0)]
    assert statuses[-1] == Status.UNREACHABLE and net.position == (8, 4)
    assert Status.MOVING not in statuses


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(map_specs, st.booleans(), st.integers(1, 4))
def test_real_time_mode_ends_as_the_oracle_says(spec, corner_cutting, iterations):
    # Moves a few iterations apart, the vehicle arrives where the goal is connected and is
    # told it is unreachable where not, with no unreachable on the way to a connected goal.
    blocked, start, goal = build(spec)
    net = Network(GridMap.from_array(blocked), goal, start, Params(corner_cutting=corner_cutting))
    connected = np.isfinite(octile_dijkstra(blocked, goal, corner_cutting=corner_cutting))
    statuses = _drive(net, 4 * blocked.size, iterations)
    if connected[start[1], start[0]]:
        assert Status.UNREACHABLE not in statuses
        assert statuses[-1] == Status.ARRIVED
    else:
        assert statuses[-1] == Status.UNREACHABLE


def test_deadlock_when_every_better_neighbour_was_visited():
    # Fig. 4: the vehicle walks into a corridor, the corridor is closed ahead of it, and
    # the only better cells left are the ones it came through: deadlock, and the visited
    # flags are cleared so that the next move follows the new landscape back out.
    grid = GridMap.from_rows([
        "..........",
        ".########.",
        "..........",
    ])  # fmt: skip
    net = Network(grid, (9, 2), (0, 2))
    for _ in range(3):
        (r,) = net.advance(1)
        assert r.status == Status.MOVING
    assert net.position == (3, 2)
    net.upsert_obstacle("block", [(5, 2)], now=0.0)
    statuses = [r.status for r in net.advance(3, now=0.0)]
    assert Status.DEADLOCK in statuses
    assert not net.visited().any() or statuses[-1] == Status.MOVING
    res = net.advance(40, now=0.0)
    assert res[-1].status == Status.ARRIVED
    assert (5, 2) not in [r.position for r in res]
    assert any(y == 0 for _, y in (r.position for r in res))  # round by the top row


# -- work after a local change ----------------------------------------------------------


def _changed_cells(before, after, tol):
    fin = np.isfinite(before) & np.isfinite(after)
    moved = np.abs(after[fin] - before[fin]) > tol
    return int((np.isfinite(before) != np.isfinite(after)).sum() + moved.sum())


@pytest.mark.parametrize(("n", "seed"), [(64, 3), (256, 3), (512, 3)])
def test_replan_work_is_proportional_to_the_changed_region(n, seed):
    # Eq. (1) couples every cell, so which cells change after one obstacle moves depends
    # on the map (on an open map its shadow spans the map); the solver's work must follow
    # that region, not the map: a few updates per changed cell.
    rng = np.random.default_rng(seed)
    blocked = rng.random((n, n)) < 0.2
    blocked[0, 0] = blocked[n - 1, n - 1] = False
    net = Network(GridMap.from_array(blocked), (n - 1, n - 1), (0, 0))
    net.converge()
    path = net.plan_path().path
    assert len(path) > 10  # seed 3 connects the corners at these sizes
    before = net.activity()
    net.upsert_obstacle("car", [path[len(path) // 3]])
    res = net.converge()
    assert res.converged
    changed = _changed_cells(before, net.activity(), net.params.tolerance)
    assert res.updates <= 6 * changed + 200, (res.updates, changed)
    if n >= 256:
        assert changed < 0.1 * n * n  # on a cluttered map the change stays local


def test_replan_work_on_an_open_map_follows_the_obstacle_shadow():
    blocked = np.zeros((128, 128), dtype=bool)
    blocked[10:14, 20] = True
    net = Network(GridMap.from_array(blocked), (24, 12), None)
    net.converge()
    before = net.activity()
    net.upsert_obstacle("car", [(30, 12)])
    res = net.converge()
    changed = _changed_cells(before, net.activity(), net.params.tolerance)
    assert res.updates <= 6 * changed + 200, (res.updates, changed)


@pytest.mark.parametrize(
    "params",
    [{}, {"radius": 2.3}, {"model": "shunting"}, {"radius": 2.3, "gamma": 0.5},
     {"model": "shunting", "radius": 2.3, "mu": 0.5}],
)  # fmt: skip
def test_a_long_connection_needs_its_rectangle_free(params):
    """Regression (ninth round of docs/decisions/0001-numerics.md).

    From (2, 2) the goal (1, 4) is a knight's move away. The cells the connection's segment
    crosses, (2, 3) and (1, 3), are free; (1, 2) and (2, 4) in its rectangle are blocked.
    Under the corner rule of the time (a diagonal needed both orthogonal cells free) no
    two moves joined the ends, and when the segment's cells were all a connection needed,
    flat weights made the start more active than (2, 3), the only neighbour it could move
    to: the roll-out stopped where it began. The connection now needs its whole
    rectangle, so it is cut here, and the vehicle steps diagonally beside (1, 2).
    """
    grid = GridMap.from_rows([".....", "#....", ".#..#", "...#.", "..##."])
    res = Network(grid, (1, 4), (2, 2), Params(**params)).plan_path()
    assert res.status == Status.ARRIVED and res.path == [(2, 2), (1, 3), (1, 4)]


def test_flat_long_weights_can_still_strand_the_vehicle():
    """The limit that remains (ninth round of docs/decisions/0001-numerics.md): with the
    shunting model's weights mu / d over the neighbours within radius 3 (default mu),
    (4, 1) gathers more activity over long connections than every neighbour it can step
    to. The vehicle stops there, and the reason says why. The 8-neighbour model arrives.
    (Found in a search of 3,000 small random maps, 2 such; none in 180 maps of 8-40 cells.)"""
    rows = ["..#....###", ".....##...", "..##..#...", "...#...#..", "......#...", ".#...##..."]
    grid = GridMap.from_rows(rows)
    wide = Network(grid, (1, 4), (5, 0), Params(model="shunting", radius=3.0))
    res = wide.plan_path()
    assert res.status == Status.DEADLOCK and res.path == [(5, 0), (4, 1)]
    assert "longer than one step" in (res.reason or "")
    L = wide.activity()
    steps = [(3, 0), (4, 0), (5, 0), (3, 1), (5, 1), (4, 2), (5, 2)]  # (3, 2) is blocked
    assert all(L[1, 4] > L[y, x] for x, y in steps)
    assert Network(grid, (1, 4), (5, 0), Params(model="shunting")).plan_path().status == (
        Status.ARRIVED
    )


def _small_net() -> Network:
    return Network(GridMap.from_rows(["...", "..."]), goal=(2, 1))


CELL_ENTRIES = {
    "goal": lambda c: Network(GridMap.from_rows(["...", "..."]), goal=c),
    "start": lambda c: Network(GridMap.from_rows(["...", "..."]), (2, 1), start=c),
    "plan_path": lambda c: _small_net().plan_path(c),
    "set_goal": lambda c: _small_net().set_goal(c),
    "set_position": lambda c: _small_net().set_position(c),
    "upsert_obstacle": lambda c: _small_net().upsert_obstacle("car", [c]),
}


@pytest.mark.parametrize("entry", CELL_ENTRIES)
def test_cells_refuse_numpy_bools_as_python_bools_and_take_numpy_integers(entry: str) -> None:
    # Regression: int_pair refused True but took np.True_ for 1.
    for cell in [(True, 0), (np.True_, np.False_), np.array([True, False])]:
        with pytest.raises(OutOfBoundsError, match=r"not an \(x, y\) pair of integers"):
            CELL_ENTRIES[entry](cell)
    CELL_ENTRIES[entry]((np.int64(1), np.uint8(0)))
    CELL_ENTRIES[entry](np.array([1, 0], dtype=np.int32))


def test_unreachable_at_radius_1_with_corner_cutting_says_why():
    # An audit: the vehicle may cut the corner at (2, 1)-(3, 2), but at radius 1 activity
    # spreads to straight neighbours only, so the plan is unreachable; its reason said no
    # free route existed.
    grid = GridMap.from_rows(["...#", "...#", "..#.", "##.."])
    res = Network(grid, (3, 3), (0, 0), Params(corner_cutting=True, radius=1.0)).plan_path()
    assert res.status == Status.UNREACHABLE
    assert "radius 1" in res.reason and "sqrt(2)" in res.reason
    wide = Network(grid, (3, 3), (0, 0), Params(corner_cutting=True)).plan_path()
    assert wide.status == Status.ARRIVED
    closed = GridMap.from_rows(["..#.", "..#.", "..#."])
    res = Network(closed, (3, 0), (0, 0), Params(corner_cutting=True, radius=1.0)).plan_path()
    assert res.reason == "no free route connects the start to the goal"
