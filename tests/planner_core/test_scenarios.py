"""The scenarios of planner_core.scenarios: sizes, start/goal, reachability, doors, cars."""

from __future__ import annotations

import numpy as np
import pytest

from planner_core import GridMap, Network, Params, Status
from planner_core.errors import InvalidParameterError
from planner_core.scenarios import SCENARIOS, Scenario, city_grid, double_u, four_doors_room

PAPER = [
    (double_u, "double_u", (40, 40), (15, 6), (15, 27)),
    (four_doors_room, "four_doors_room", (40, 40), (2, 3), (37, 37)),
]


def test_registry() -> None:
    assert set(SCENARIOS) == {"double_u", "four_doors_room", "city_grid"}
    for name, make in SCENARIOS.items():
        sc = make()
        assert isinstance(sc, Scenario)
        assert sc.name == name
        assert sc.description


@pytest.mark.parametrize(("make", "name", "shape", "start", "goal"), PAPER)
def test_paper_scenarios_match_the_paper(make, name, shape, start, goal) -> None:  # type: ignore[no-untyped-def]
    sc = make()
    assert sc.name == name
    assert sc.grid.shape == shape
    assert (sc.start, sc.goal) == (start, goal)
    assert not sc.grid.is_blocked(sc.start)
    assert not sc.grid.is_blocked(sc.goal)
    assert sc.cars == ()


@pytest.mark.parametrize("make", [double_u, four_doors_room, city_grid])
@pytest.mark.parametrize("margin", [0, 1])
def test_goal_reachable_with_and_without_margin(make, margin) -> None:  # type: ignore[no-untyped-def]
    sc = make()
    net = Network(sc.grid, sc.goal, sc.start, Params(safety_margin=margin))
    result = net.plan_path()
    assert result.status == Status.ARRIVED
    assert result.path[0] == sc.start and result.path[-1] == sc.goal
    assert not any(sc.grid.is_blocked(c) for c in result.path)
    if margin:
        assert not any(net.virtual()[y, x] for x, y in result.path[1:-1])


def test_double_u_blocks_the_straight_route() -> None:
    sc = double_u()
    x = sc.start[0]
    column = [sc.grid.is_blocked((x, y)) for y in range(sc.start[1], sc.goal[1] + 1)]
    assert sum(column) >= 2  # the bases of both Us lie between S and G
    path = Network(sc.grid, sc.goal, sc.start).plan_path().path
    # The route goes round the outer U (x 6..25, y 9..20), not through it.
    assert any(px < 6 or px > 25 for px, _ in path)
    assert not any(6 < px < 25 and 9 <= py < 20 for px, py in path)


def test_four_doors_are_gaps_in_walls() -> None:
    sc = four_doors_room()
    assert list(sc.doors) == ["D-1", "D-2", "D-3", "D-4"]
    for name, cells in sc.doors.items():
        assert len(cells) >= 4, name
        assert not any(sc.grid.is_blocked(c) for c in cells), name
        # Closing the door disconnects start from goal: every route needs it.
        blocked = np.array(sc.grid.blocked)
        for x, y in cells:
            blocked[y, x] = True
        closed = GridMap.from_array(blocked)
        result = Network(closed, sc.goal, sc.start).plan_path()
        assert result.status == Status.UNREACHABLE, name


@pytest.mark.parametrize("margin", [0, 1])
def test_four_doors_room_path_passes_doors_in_order(margin: int) -> None:
    sc = four_doors_room()
    path = Network(sc.grid, sc.goal, sc.start, Params(safety_margin=margin)).plan_path().path
    firsts = []
    for name, cells in sc.doors.items():
        hits = [i for i, c in enumerate(path) if c in set(cells)]
        assert hits, f"path misses {name}"
        firsts.append(hits[0])
    assert firsts == sorted(firsts)


def test_four_doors_margin_keeps_off_the_jambs() -> None:
    sc = four_doors_room()
    plain = Network(sc.grid, sc.goal, sc.start).plan_path()
    safe = Network(sc.grid, sc.goal, sc.start, Params(safety_margin=1)).plan_path()
    assert plain.min_clearance is not None and safe.min_clearance is not None
    assert safe.min_clearance >= 2.0 > plain.min_clearance


def test_city_grid_layout() -> None:
    sc = city_grid(blocks=3, block_size=5, street_width=2, n_cars=4, seed=3)
    side = 3 * 5 + 4 * 2
    assert sc.grid.shape == (side, side)
    assert sc.start == (0, 0) and sc.goal == (side - 1, side - 1)
    assert sc.grid.n_blocked == 9 * 25
    assert len(sc.cars) == 4
    assert len({car.id for car in sc.cars}) == 4


@pytest.mark.parametrize("seed", range(5))
def test_city_cars_stay_on_streets(seed: int) -> None:
    sc = city_grid(seed=seed, n_cars=8, car_length=3)
    h, w = sc.grid.shape
    for car in sc.cars:
        assert car(0) == car.cells(0)
        previous = car.cells(0)
        for t in range(2 * w + 1):
            cells = car.cells(t)
            assert len(cells) == 3
            for x, y in cells:
                assert 0 <= x < w and 0 <= y < h
                assert not sc.grid.is_blocked((x, y)), (car.id, t, (x, y))
                assert (x, y) not in (sc.start, sc.goal)
            # One cell forward per step, or a wrap from one map edge to the other.
            (x0, y0), (x1, y1) = previous[0], cells[0]
            step = abs(x1 - x0) + abs(y1 - y0)
            assert step in (0, 1, w - 1) if t else step == 0
            previous = cells
        assert car.cells(len(car.route)) == car.cells(0)


def test_city_cars_drive_a_network() -> None:
    sc = city_grid(seed=1)
    net = Network(sc.grid, sc.goal, sc.start)
    for t in range(60):
        for car in sc.cars:
            net.upsert_obstacle(car.id, car.cells(t))
        steps = net.advance(moves=1)
        if steps[-1].status == Status.ARRIVED:
            break
        position = net.position
        assert position is not None and not net.blocked_now()[position[1], position[0]]
    assert set(net.obstacles) == {car.id for car in sc.cars}


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"blocks": 0}, "blocks"), ({"street_width": 0}, "street_width"),
     ({"n_cars": -1}, "n_cars"), ({"car_length": 1000}, "car_length"),
     # Regressions: the seed was not checked (numpy's bare ValueError or TypeError).
     ({"seed": -1}, "seed"), ({"seed": "a"}, "seed"), ({"seed": 1.5}, "seed"),
     ({"seed": True}, "seed"), ({"blocks": np.True_}, "blocks")],
)  # fmt: skip
def test_city_grid_rejects_bad_sizes(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(InvalidParameterError) as info:
        city_grid(**kwargs)  # type: ignore[arg-type]
    assert info.value.field == field
    assert repr(kwargs[field]) in info.value.message


def test_city_grid_takes_numpy_integers() -> None:
    # Regression: isinstance(value, int) refused them, as no other check does.
    sc = city_grid(blocks=np.int64(2), n_cars=np.int32(3), seed=np.uint8(7))
    assert sc == city_grid(blocks=2, n_cars=3, seed=7)
    assert all(type(v) is int for v in sc.goal)


def test_scenarios_are_frozen() -> None:
    sc = double_u()
    with pytest.raises(AttributeError):
        sc.start = (0, 0)  # type: ignore[misc]
    with pytest.raises(TypeError):
        sc.doors["D-9"] = ()  # type: ignore[index]
