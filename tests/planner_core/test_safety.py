"""Safety margin (virtual obstacles, Fig. 3), hard and soft modes, and corner cutting."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracle import check_path, octile_dijkstra, perfect_maze, random_map
from scipy import ndimage

from planner_core import GridMap, InvalidParameterError, Network, Params, Status


def double_u() -> tuple[GridMap, tuple[int, int], tuple[int, int]]:
    """A 40x40 double-U map like the paper's Fig. 5: S(15, 6) and G(15, 27) are each
    inside a U whose open side faces away from the other."""
    b = np.zeros((40, 40), dtype=bool)
    b[10, 8:23] = True  # U1 around the start, open towards y = 0
    b[3:11, 8] = True
    b[3:11, 22] = True
    b[22, 8:23] = True  # U2 around the goal, open towards y = 39
    b[22:31, 8] = True
    b[22:31, 22] = True
    return GridMap.from_array(b), (15, 6), (15, 27)


def band(blocked: np.ndarray, margin: int) -> np.ndarray:
    """Free cells within Chebyshev distance ``margin`` of a blocked cell."""
    near = ndimage.binary_dilation(blocked, structure=np.ones((3, 3), bool), iterations=margin)
    return near & ~blocked


def test_margin_increases_clearance_on_double_u():
    grid, start, goal = double_u()
    plain = Network(grid, goal, start).plan_path()
    safe = Network(grid, goal, start, Params(safety_margin=1)).plan_path()
    for res in (plain, safe):
        assert res.status == Status.ARRIVED, res.reason
        check_path(grid.blocked, res.path, start, goal)
    assert plain.min_clearance is not None and safe.min_clearance is not None
    assert plain.min_clearance == pytest.approx(1.0)  # margin 0 hugs the U's corners
    assert safe.min_clearance >= 2.0 - 1e-12
    assert safe.min_clearance > plain.min_clearance
    assert safe.mean_clearance > plain.mean_clearance
    # The margin costs length, never saves it.
    assert safe.length >= plain.length
    # No path cell of the safe plan lies in the margin band.
    b = band(grid.blocked, 1)
    assert not any(b[y, x] for x, y in safe.path)


@pytest.mark.parametrize("margin", [1, 2])
def test_virtual_is_exactly_the_band_when_start_and_goal_are_clear(margin):
    grid, start, goal = double_u()
    net = Network(grid, goal, start, Params(safety_margin=margin))
    np.testing.assert_array_equal(net.virtual(), band(grid.blocked, margin))
    assert not net.blocked_now()[net.virtual()].any()  # virtual cells are free cells


@pytest.mark.parametrize("mode", ["hard", "soft"])
def test_virtual_never_covers_vehicle_or_goal(mode):
    rng = np.random.default_rng(17)
    for _ in range(25):
        blocked, start, goal = random_map(rng, int(rng.integers(6, 18)), int(rng.integers(6, 18)))
        margin = int(rng.integers(1, 3))
        net = Network(GridMap.from_array(blocked), goal, start,
                      Params(safety_margin=margin, safety_mode=mode))  # fmt: skip
        v = net.virtual()
        assert not v[start[1], start[0]] and not v[goal[1], goal[0]]
        assert not (v & ~band(blocked, margin)).any(), "virtual cells outside the band"
        for _ in range(30):
            (r,) = net.advance(1, now=0.0)
            v = net.virtual()
            x, y = r.position
            assert not v[y, x] and not v[goal[1], goal[0]]
            assert not blocked[y, x]
            if r.status in (Status.ARRIVED, Status.UNREACHABLE):
                break


def test_vehicle_starting_inside_margin_next_to_a_wall():
    """Minimal case: a wall at x = 0, the vehicle at (1, 3) inside a 2-cell margin."""
    b = np.zeros((7, 7), dtype=bool)
    b[:, 0] = True
    grid = GridMap.from_array(b)
    for start in [(1, 3), (1, 0), (2, 5)]:
        res = Network(grid, (6, 3), start, Params(safety_margin=2)).plan_path()
        assert res.status == Status.ARRIVED, (start, res.status, res.reason)
        check_path(b, res.path, start, (6, 3))


def test_vehicle_starting_inside_margin_leaves_and_arrives():
    grid, _, goal = double_u()
    start = (9, 5)  # right next to U1's left leg: deep inside a margin of 2
    assert band(grid.blocked, 2)[start[1], start[0]]
    net = Network(grid, goal, start, Params(safety_margin=2))
    assert not net.virtual()[start[1], start[0]]
    res = net.plan_path()
    assert res.status == Status.ARRIVED, res.reason
    check_path(grid.blocked, res.path, start, goal)
    # Driving it: every position is free, and once out of the band it stays out.
    b = band(grid.blocked, 2)
    left = False
    for _ in range(400):
        (r,) = net.advance(1, now=0.0)
        x, y = r.position
        assert not grid.blocked[y, x]
        if not b[y, x]:
            left = True
        elif left:
            raise AssertionError(f"re-entered the margin band at {(x, y)}")
        if r.status == Status.ARRIVED:
            break
    assert net.position == goal and left


@pytest.mark.parametrize("model", ["discrete", "shunting"])
def test_vehicle_under_a_moving_obstacle_still_leaves_in_hard_mode(model):
    # Regression (an audit): a car driven onto the vehicle's cell made the band around the
    # car wall the vehicle in, and the plan said no free route joined start and goal.
    # Without a margin, or in soft mode, the vehicle drove off; the way out of the band is
    # now found from a covered cell too.
    grid = GridMap.from_rows(["........"] * 5)
    net = Network(grid, (7, 4), (3, 2), Params(model=model, safety_margin=1))
    net.upsert_obstacle("car", [(3, 2)], now=0.0)
    res = net.plan_path(now=0.0)
    assert res.status == Status.ARRIVED, res.reason
    (r,) = net.advance(1, now=0.0)
    assert r.status == Status.MOVING and r.position != (3, 2)
    assert not net.blocked_now()[r.position[1], r.position[0]]


def door_map(door: int) -> tuple[GridMap, tuple[int, int], tuple[int, int]]:
    """A 20x12 room split by a wall at y = 6 with one door ``door`` cells wide."""
    b = np.zeros((12, 20), dtype=bool)
    b[6, :] = True
    b[6, 9 : 9 + door] = False
    return GridMap.from_array(b), (10, 1), (10, 10)


@pytest.mark.parametrize("door", [1, 2])
def test_door_narrower_than_margin(door):
    grid, start, goal = door_map(door)
    base = Network(grid, goal, start).plan_path()
    assert base.status == Status.ARRIVED
    hard = Network(grid, goal, start, Params(safety_margin=1)).plan_path()
    assert hard.status == Status.UNREACHABLE
    assert hard.path == [start]
    assert hard.reason is not None and "margin" in hard.reason
    soft = Network(grid, goal, start, Params(safety_margin=1, safety_mode="soft")).plan_path()
    assert soft.status == Status.ARRIVED, soft.reason
    check_path(grid.blocked, soft.path, start, goal)
    assert any(y == 6 for _, y in soft.path)  # through the door


def test_margin_wider_than_every_corridor_is_reported_not_dropped():
    # Regression: the vehicle's way out of the band used to take in every band cell it
    # could reach, which here is the whole maze: the hard margin vanished without a word,
    # and building the network took 25 s at 201² (one window refresh per exempt cell).
    blocked = perfect_maze(np.random.default_rng(100), 100)  # 1-wide corridors, 201²
    grid = GridMap.from_array(blocked)
    start, goal = (1, 1), (199, 199)
    assert Network(grid, goal, start).plan_path().status == Status.ARRIVED
    hard = Network(grid, goal, start, Params(safety_margin=1))
    assert hard.virtual().sum() > 0.9 * (~blocked).sum()
    res = hard.plan_path()
    assert res.status == Status.UNREACHABLE
    assert res.reason is not None and "margin" in res.reason
    soft = Network(grid, goal, start, Params(safety_margin=1, safety_mode="soft")).plan_path()
    assert soft.status == Status.ARRIVED


def test_vehicle_deep_in_a_narrow_corridor_can_still_leave_it():
    # A 1-wide dead end 40 cells long off a room: with margin 1 every corridor cell is in
    # the band, and the vehicle's way out is the whole corridor.
    b = np.ones((11, 60), dtype=bool)
    b[1:10, 41:59] = False  # the room
    b[5, 1:41] = False  # the corridor, entering the room at x = 41
    grid = GridMap.from_array(b)
    start, goal = (1, 5), (50, 5)
    net = Network(grid, goal, start, Params(safety_margin=1))
    res = net.plan_path()
    assert res.status == Status.ARRIVED, res.reason
    check_path(b, res.path, start, goal)
    # the room's own band stays blocked
    assert net.virtual()[1, 41:59].all() and net.virtual()[9, 41:59].all()


def test_every_shortest_way_out_stays_free_not_only_the_first_found():
    # Regression (an audit): the vehicle (3, 5) has two ways out of the band, each one
    # step. The search kept the first it found, west through (2, 5) into a pocket the
    # margin closes, and the plan said the margin closed every route; east, through
    # (4, 5), leads round to the goal. On 3000 random maps of 5-12 cells a side with
    # margin 1, 89 plans were unreachable so, and none the other way round.
    rows = ["..#.#.", "......", "......", "#.#...", "...#..", "......"]
    b = np.array([[ch == "#" for ch in r] for r in rows])
    start, goal = (3, 5), (3, 3)
    net = Network(GridMap.from_rows(rows), goal, start, Params(safety_margin=1))
    res = net.plan_path()
    assert res.status == Status.ARRIVED, res.reason
    check_path(b, res.path, start, goal)


def test_a_way_out_takes_no_diagonal_between_two_band_cells():
    # What the README says (an audit asked): with a car on the vehicle's cell in open
    # space the band surrounds the vehicle; the diagonal (0,0)->(1,1) would pass between
    # two virtual cells, so the ways out run straight and (1, 1) stays virtual.
    net = Network(GridMap.from_rows(["........"] * 5), (7, 4), (0, 0), Params(safety_margin=1))
    net.upsert_obstacle("car", [(0, 0)])
    virtual = net.virtual()
    assert not virtual[0, 1] and not virtual[1, 0] and virtual[1, 1]
    step = net.advance(moves=1)[0]
    assert step.status == Status.MOVING and step.command in {(1, 0), (0, 1)}


@pytest.mark.parametrize("margin", [0, 1])
def test_unreachable_reason_follows_the_corner_cutting_rule(margin):
    # Regression: the reason used 8-connectivity, so a route that only a cut corner joins
    # was blamed on the margin. Without corner cutting no route exists at all.
    grid = GridMap.from_rows(["...#", "...#", "##.#", "#.##", "#..."])
    start, goal = (0, 0), (3, 4)
    res = Network(grid, goal, start, Params(safety_margin=margin)).plan_path()
    assert res.status == Status.UNREACHABLE
    assert res.reason == "no free route connects the start to the goal"
    cut = Network(grid, goal, start, Params(corner_cutting=True)).plan_path()
    assert cut.status == Status.ARRIVED


def test_door_as_wide_as_needed_stays_open_in_hard_mode():
    grid, start, goal = door_map(3)  # the middle door cell is 2 cells from the jambs
    res = Network(grid, goal, start, Params(safety_margin=1)).plan_path()
    assert res.status == Status.ARRIVED
    assert (10, 6) in res.path
    assert res.min_clearance >= 2.0 - 1e-12


def l_corridor() -> tuple[GridMap, tuple[int, int], tuple[int, int]]:
    """A 9-cell-wide L-shaped corridor; the shortest path cuts its inner corner."""
    b = np.ones((30, 30), dtype=bool)
    b[3:27, 3:12] = False  # vertical leg
    b[18:27, 3:27] = False  # horizontal leg
    return GridMap.from_array(b), (7, 4), (25, 22)


def test_soft_margin_keeps_to_the_middle_of_a_wide_corridor():
    grid, start, goal = l_corridor()
    plain = Network(grid, goal, start).plan_path()
    soft = Network(grid, goal, start, Params(safety_margin=3, safety_mode="soft")).plan_path()
    for res in (plain, soft):
        assert res.status == Status.ARRIVED, res.reason
        check_path(grid.blocked, res.path, start, goal)
    assert plain.min_clearance == pytest.approx(1.0)
    assert soft.mean_clearance > plain.mean_clearance + 0.5
    assert soft.min_clearance > plain.min_clearance
    # Soft mode never blocks a cell: no virtual obstacles are reported as blocked.
    net = Network(grid, goal, start, Params(safety_margin=3, safety_mode="soft"))
    assert not net.blocked_now()[~grid.blocked].any()


def test_a_wider_soft_margin_keeps_the_path_at_least_as_far_from_the_walls():
    # Regression (an audit): the attenuation was scaled to the same value next to a wall
    # whatever the margin, so a wider margin made those cells cheaper against the rest
    # of the band. The four-doors room's path kept 2 cells away with margin 1 and 1 cell
    # with margins 2-4; a 7-cell door was crossed 3 cells from its jamb at every margin.
    from planner_core.scenarios import four_doors_room

    room = four_doors_room()
    for margin in (1, 2, 3, 4):
        res = Network(
            room.grid, room.goal, room.start, Params(safety_margin=margin, safety_mode="soft")
        ).plan_path()
        assert res.status == Status.ARRIVED and res.min_clearance == 2.0, margin
    rows = ["." * 31] * 12 + ["#" * 10 + "." * 7 + "#" * 14] + ["." * 31] * 12
    door = GridMap.from_rows(rows)  # the door is x = 10..16 of row 12, its middle x = 13
    from_jamb = []  # how far from the nearer jamb (x = 9 or 17) the path crosses row 12
    for margin in (1, 2, 3):
        params = Params(safety_margin=margin, safety_mode="soft")
        res = Network(door, (28, 22), (2, 2), params).plan_path()
        from_jamb.append(min(min(x - 9, 17 - x) for x, y in res.path if y == 12))
    assert from_jamb == [3, 3, 4]


def test_corner_cutting_is_a_diagonal_between_two_blocked_cells():
    # Issue 2's definition: off by default, a diagonal step needs one orthogonal cell free.
    beside = GridMap.from_rows([".#", ".."])
    for params in (Params(), Params(corner_cutting=True)):
        res = Network(beside, (1, 1), (0, 0), params).plan_path()
        assert res.path == [(0, 0), (1, 1)]
        assert res.length == pytest.approx(math.sqrt(2))
    between = GridMap.from_rows([".#.", "#..", "..."])
    res = Network(between, (2, 2), (0, 0)).plan_path()
    assert res.status == Status.UNREACHABLE and res.path == [(0, 0)]
    cut = Network(between, (2, 2), (0, 0), Params(corner_cutting=True)).plan_path()
    assert cut.path == [(0, 0), (1, 1), (2, 2)]
    # And on random maps the corner-cutting plan is never longer than the oracle allows.
    rng = np.random.default_rng(3)
    for _ in range(10):
        blocked, start, goal = random_map(rng, 12, 12, 0.35)
        d = octile_dijkstra(blocked, goal, corner_cutting=True)[start[1], start[0]]
        res = Network(GridMap.from_array(blocked), goal, start,
                      Params(corner_cutting=True)).plan_path()  # fmt: skip
        if np.isfinite(d):
            check_path(blocked, res.path, start, goal, corner_cutting=True)
        else:
            assert res.status == Status.UNREACHABLE


def test_metre_margin_needs_a_resolution():
    grid, start, goal = double_u()
    with pytest.raises(InvalidParameterError) as exc:
        Network(grid, goal, start, Params(robot_radius=0.5))
    assert exc.value.field == "robot_radius"
    # Regression: the error named robot_radius with the inflation radius's value.
    with pytest.raises(InvalidParameterError) as exc:
        Network(grid, goal, start, Params(robot_radius=0.1, inflation_radius=0.25))
    assert (exc.value.field, exc.value.value) == ("inflation_radius", 0.25)
    assert "inflation_radius=0.25" in str(exc.value)
    # With a 0.25 m resolution, robot_radius 0.5 m = 2 cells (Euclidean).
    metric = GridMap.from_array(grid.blocked, resolution=0.25)
    net = Network(metric, goal, start, Params(robot_radius=0.5))
    res = net.plan_path()
    assert res.status == Status.ARRIVED
    assert res.length_m == pytest.approx(res.length * 0.25)
    assert res.min_clearance > 2.0


@pytest.mark.parametrize(
    ("robot", "inflation", "cells"), [(None, 0.5, 2.0), (0.25, 0.75, 3.0), (0.75, 0.25, 3.0)]
)
def test_inflation_radius_and_robot_radius_unite_into_one_euclidean_band(robot, inflation, cells):
    # Both are metres between cell centres, as Nav2 inflates; the band is the wider one.
    b = np.zeros((15, 15), dtype=bool)
    b[7, 7] = True
    grid = GridMap.from_array(b, resolution=0.25)
    net = Network(grid, (0, 0), (14, 14), Params(robot_radius=robot, inflation_radius=inflation))
    ys, xs = np.mgrid[0:15, 0:15]
    want = (np.hypot(xs - 7, ys - 7) <= cells + 1e-9) & ~b
    np.testing.assert_array_equal(net.virtual(), want)


@pytest.mark.parametrize("resolution", [5e-324, 1e-300])
def test_a_metre_margin_wider_than_any_map_covers_it(resolution):
    # Regression: 1 m over a 5e-324 m resolution is an infinite number of cells, and the
    # margin's reach raised OverflowError (a 500 in the service).
    b = np.zeros((5, 6), dtype=bool)
    b[2, 3] = True
    grid = GridMap.from_array(b, resolution=resolution)
    net = Network(grid, (5, 4), (0, 0), Params(robot_radius=1.0))
    assert net.virtual().sum() == b.size - 3  # all but the obstacle, start and goal
    res = net.plan_path()
    assert res.status == Status.UNREACHABLE and "safety margin" in res.reason
    soft = Network(grid, (5, 4), (0, 0), Params(robot_radius=1.0, safety_mode="soft"))
    assert soft.plan_path().status == Status.ARRIVED
    # The attenuation grows with the square of the depth, which a margin of ~2**31 cells
    # took to 3.5e19 log units; it is capped where the widest cell margin (64) puts it.
    assert soft._pen is not None
    assert soft._pen.max() <= 64**2 * soft.params.attenuation * (1 + 1e-6)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([1, 2]), st.booleans())
def test_hard_margin_paths_keep_out_of_the_band_on_random_maps(seed, margin, cc):
    # The band is the oracle's (Chebyshev dilation). The planner may leave free only the
    # start's and the goal's ways out of it: every band cell it does not block must connect
    # to the start or the goal through such cells, and the path must avoid all the others.
    rng = np.random.default_rng(seed)
    blocked, start, goal = random_map(rng, int(rng.integers(8, 24)), int(rng.integers(8, 24)), 0.12)
    params = Params(safety_margin=margin, corner_cutting=cc)
    net = Network(GridMap.from_array(blocked), goal, start, params)
    res = net.plan_path()
    inside = band(blocked, margin)
    virtual = net.virtual()
    assert not (virtual & ~inside).any()
    exempt = inside & ~virtual
    ends = exempt.copy()
    for x, y in (start, goal):
        ends[y, x] = True
    label, _ = ndimage.label(ends, structure=np.ones((3, 3), bool))
    assert set(np.unique(label[exempt])) <= {label[start[1], start[0]], label[goal[1], goal[0]]}
    if res.status == Status.ARRIVED:
        check_path(blocked | virtual, res.path, start, goal, corner_cutting=cc)
    # Blocking the whole band but the start and goal leaves fewer free cells than the
    # planner has: if that map still connects them, the planner must arrive.
    strict = blocked | inside
    strict[start[1], start[0]] = strict[goal[1], goal[0]] = False
    if np.isfinite(octile_dijkstra(strict, goal, corner_cutting=cc)[start[1], start[0]]):
        assert res.status == Status.ARRIVED, res.reason


@pytest.mark.parametrize("params", [
    Params(safety_margin=1),
    Params(safety_margin=2, safety_mode="soft"),
    Params(safety_margin=1, model="shunting"),
    Params(safety_margin=1, radius=2.3),
])  # fmt: skip
def test_a_fresh_network_does_not_visit_its_virtual_cells(params, monkeypatch):
    # Regression: every virtual (or soft-band) cell was a seed of the first converge, and
    # the solver visited each one and its neighbours on a landscape with no activity
    # anywhere: 261k updates for the 11 cells reached on a 512² random map.
    blocked, start, goal = random_map(np.random.default_rng(3), 80, 80, 0.12)
    grid = GridMap.from_array(blocked)
    net = Network(grid, goal, start, params)
    seeds = sum(p.size for p in net._pending)
    assert seeds > 1_000  # the band, and the goal
    result = net.converge()
    assert result.converged
    # The same landscape as a converge that gets every seed (the check off), which
    # visits each seed at least once more.
    monkeypatch.setattr("planner_core.network._BLANK_SCAN", 0)
    every = Network(grid, goal, start, params)
    assert every.converge().updates >= result.updates + seeds - 1
    assert np.array_equal(every.activity(), net.activity())
    # And the real-time mode agrees with itself the same way.
    a, b = Network(grid, goal, start, params), Network(grid, goal, start, params)
    b.step(12)
    monkeypatch.undo()
    a.step(12)
    assert np.array_equal(a.activity(), b.activity())


def test_a_long_connection_does_not_cross_a_soft_band():
    # An audit: over the band a connection of length 2 lit (0, 3) from the goal past the
    # attenuated cells between, more than every neighbour it could step to, and the
    # vehicle deadlocked there; so it did on 74 of 110 random maps (soft margin 2, radius
    # 2.3) and in the four-doors room (margin 3, radius 2).
    from planner_core.scenarios import four_doors_room

    grid = GridMap.from_rows(["....", "....", "..#.", "...#"])
    net = Network(grid, (2, 3), (0, 0), Params(radius=2.0, safety_margin=2, safety_mode="soft"))
    assert net.plan_path().path == [(0, 0), (0, 1), (1, 2), (2, 3)]
    room = four_doors_room()
    params = Params(radius=2.0, safety_margin=3, safety_mode="soft")
    res = Network(room.grid, room.goal, room.start, params).plan_path()
    assert res.status == Status.ARRIVED, res.reason


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 2**32 - 1), st.sampled_from([1, 2, 3]), st.sampled_from([2.0, 2.3, 3.0]),
    st.booleans(),
)  # fmt: skip
def test_soft_margins_with_long_connections_arrive_when_connected(seed, margin, radius, cc):
    # Soft mode blocks nothing, so the discrete model must arrive wherever the map connects
    # the start to the goal, whatever the receptive field.
    rng = np.random.default_rng(seed)
    blocked, start, goal = random_map(rng, int(rng.integers(8, 30)), int(rng.integers(8, 30)), 0.25)
    params = Params(radius=radius, safety_margin=margin, safety_mode="soft", corner_cutting=cc)
    res = Network(GridMap.from_array(blocked), goal, start, params).plan_path()
    if np.isfinite(octile_dijkstra(blocked, goal, corner_cutting=cc)[start[1], start[0]]):
        assert res.status == Status.ARRIVED, res.reason
        check_path(blocked, res.path, start, goal, corner_cutting=cc)
    else:
        assert res.status == Status.UNREACHABLE
