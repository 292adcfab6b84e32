"""Test workspaces of the paper (Luo et al., Section IV) and a city-traffic grid.

Every scenario is a :class:`Scenario`: a name, a static :class:`~planner_core.grid.GridMap`,
a start and a goal cell ``(x, y)`` = (column, row), and a description. The maps are drawn
below as rows of text, row 0 (y = 0) first, so in the source the y axis points *down*; the
figures draw y up, as the paper does.

- :func:`double_u` -- the 40x40 double U-shaped workspace of Figs. 5 and 6, start S(15, 6),
  goal G(15, 27).
- :func:`four_doors_room` -- the 40x40 room-like workspace of Figs. 7 and 8, start S(2, 3),
  goal G(37, 37), four doors D-1..D-4 passed in that order.
- :func:`city_grid` -- square blocks of buildings, streets between them and cars driving
  along the streets (moving obstacles for :meth:`Network.upsert_obstacle`).

Every passage of the paper's maps is at least 3 cells wide, so a route survives the
paper's safety margin of 1 cell in hard mode.

Example
-------
>>> from planner_core import Network, Params
>>> from planner_core.scenarios import double_u
>>> sc = double_u()
>>> net = Network(sc.grid, sc.goal, sc.start, Params(safety_margin=1))
>>> net.plan_path().status
<Status.ARRIVED: 'arrived'>
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from ._values import int_pair, is_int
from .errors import InvalidParameterError, MapTooLargeError, shown
from .grid import DEFAULT_MAX_CELLS, GridMap

__all__ = ["SCENARIOS", "Car", "Scenario", "city_grid", "double_u", "four_doors_room"]

Cell = tuple[int, int]

# The most cars city_grid makes: they cost ~4 kB each (10**5 took 3.5 s and 424 MB).
MAX_CARS = 10_000


@dataclass(frozen=True)
class Car:
    """A car driving round a closed route of street cells, one cell per time step.

    Parameters
    ----------
    id : str
        Obstacle id for :meth:`Network.upsert_obstacle`.
    route : tuple of (int, int)
        The cells the car's front visits, in order; after the last it starts again (on a
        straight street the route spans the map, so the car leaves one edge and comes back
        at the other).
    length : int
        Cells the car covers: its front and the ``length - 1`` route cells behind it.
    offset : int
        Route index of the front at ``t = 0``.
    speed : int
        Route cells advanced per time step.

    Raises
    ------
    InvalidParameterError
        An id that is no non-empty string, an empty route or one of cells that are no
        ``(x, y)`` pairs of integers, a ``length`` outside 1..len(route), an ``offset``
        or ``speed`` that is no integer (``field`` names it).
    """

    id: str
    route: tuple[Cell, ...]
    length: int = 2
    offset: int = 0
    speed: int = 1

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not self.id:
            raise InvalidParameterError(
                f"id={shown(self.id)} must be a non-empty string", field="id", value=self.id
            )
        route = tuple(self.route) if isinstance(self.route, list | tuple) else None
        pairs = None if not route else [int_pair(c) for c in route]
        if pairs is None or None in pairs:
            raise InvalidParameterError(
                f"route={shown(self.route)} must be a non-empty sequence of (x, y) cells",
                field="route", value=self.route,
            )  # fmt: skip
        object.__setattr__(self, "route", tuple(pairs))
        _count("length", self.length, 1)
        if self.length > len(pairs):
            raise InvalidParameterError(
                f"length={self.length} is longer than the {len(pairs)}-cell route",
                field="length", value=self.length,
            )  # fmt: skip
        for name in ("offset", "speed"):
            _count(name, getattr(self, name), None)

    def cells(self, t: int) -> tuple[Cell, ...]:
        """Cells covered at integer time ``t`` (front first)."""
        _count("t", t, None)
        n = len(self.route)
        front = self.offset + self.speed * t
        return tuple(self.route[(front - k) % n] for k in range(self.length))

    def __call__(self, t: int) -> tuple[Cell, ...]:
        return self.cells(t)


@dataclass(frozen=True)
class Scenario:
    """A test workspace: map, start, goal and what the paper calls it.

    Attributes
    ----------
    name : str
        Key in :data:`SCENARIOS`.
    grid : GridMap
        The static map.
    start, goal : (int, int)
        Free cells ``(x, y)``.
    description : str
        One sentence on what the scenario shows.
    doors : Mapping[str, tuple of (int, int)]
        Named doorways (``"D-1"`` ...), each the free cells of the gap in its wall, in the
        order the route to the goal passes them; empty when the map has none.
    cars : tuple of Car
        Moving obstacles; empty for static scenarios.
    """

    name: str
    grid: GridMap
    start: Cell
    goal: Cell
    description: str
    doors: Mapping[str, tuple[Cell, ...]] = field(default_factory=lambda: MappingProxyType({}))
    cars: tuple[Car, ...] = ()


# The double U: an inner U (x 11..19, y 10..15) opening towards S and an outer U
# (x 6..25, y 9..20) around it, opening the same way. Straight ahead, S runs into the
# inner cup; the way to G leads round the outside of both. Gaps: 4 cells between the Us,
# 5 cells between the outer U and the west wall.
_DOUBLE_U = (
    "########################################",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#.....#..................#.............#",
    "#.....#....#.......#.....#.............#",
    "#.....#....#.......#.....#.............#",
    "#.....#....#.......#.....#.............#",
    "#.....#....#.......#.....#.............#",
    "#.....#....#.......#.....#.............#",
    "#.....#....#########.....#.............#",
    "#.....#..................#.............#",
    "#.....#..................#.............#",
    "#.....#..................#.............#",
    "#.....#..................#.............#",
    "#.....####################.............#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "########################################",
)

# Five rooms in a chain: the start room (x < 13, y < 13), the hall below the wall y = 20,
# the west wing above it, the east room (x > 26, 20 < y < 30) and the goal room above
# y = 30. Each door is a 4-cell gap, two tables stand in the hall and the west wing.
_ROOM = (
    "########################################",
    "#............#.........................#",
    "#............#.........................#",
    "#............#.........................#",
    "#............#.........................#",
    "#............#..............####.......#",
    "#............#..............####.......#",
    "#............#..............####.......#",
    "#...........................####.......#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#............#.........................#",
    "##############.........................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "##################....##################",
    "#.........................#............#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#......................................#",
    "#.........................#............#",
    "#.........................#............#",
    "#.......####..............#............#",
    "#.......####..............#............#",
    "#.......####..............#######....###",
    "#.......####..............#............#",
    "#.........................#............#",
    "#.........................#............#",
    "#.........................#............#",
    "#.........................#............#",
    "#.........................#............#",
    "#.........................#............#",
    "#.........................#............#",
    "########################################",
)

_ROOM_DOORS: dict[str, tuple[Cell, ...]] = {
    "D-1": tuple((13, y) for y in range(8, 12)),
    "D-2": tuple((x, 20) for x in range(18, 22)),
    "D-3": tuple((26, y) for y in range(22, 26)),
    "D-4": tuple((x, 30) for x in range(33, 37)),
}


def double_u() -> Scenario:
    """The paper's double U-shaped workspace (Figs. 5, 6): 40x40, S(15, 6), G(15, 27).

    Returns
    -------
    Scenario
    """
    return Scenario(
        name="double_u",
        grid=GridMap.from_rows(_DOUBLE_U),
        start=(15, 6),
        goal=(15, 27),
        description=(
            "Two nested U-shaped obstacles open towards the start; the vehicle must go "
            "round both to reach the goal (Luo et al., Figs. 5 and 6)."
        ),
    )


def four_doors_room() -> Scenario:
    """The paper's room-like workspace (Figs. 7, 8): 40x40, S(2, 3), G(37, 37), doors D-1..D-4.

    The walls split the room into a chain of five rooms, so every route passes the four
    doors in order. ``doors`` holds each door's free cells.

    Returns
    -------
    Scenario
    """
    return Scenario(
        name="four_doors_room",
        grid=GridMap.from_rows(_ROOM),
        start=(2, 3),
        goal=(37, 37),
        description=(
            "A room-like workspace whose walls leave four doors D-1..D-4 that the route "
            "passes in order (Luo et al., Figs. 7 and 8)."
        ),
        doors=MappingProxyType(dict(_ROOM_DOORS)),
    )


def _count(name: str, value: object, low: int | None, high: int | None = None) -> int:
    """``value`` as a Python int (so that numpy integers cannot overflow the map's size),
    within ``low``..``high`` where given, else InvalidParameterError naming ``name``."""
    if is_int(value) and (low is None or value >= low) and (high is None or value <= high):
        return int(value)
    if high is not None:
        within = f" in {low}..{high}"
    else:
        within = "" if low is None else f" >= {low}"
    raise InvalidParameterError(
        f"{name}={shown(value)} must be an integer{within}", field=name, value=value
    )


def city_grid(
    blocks: int = 4,
    block_size: int = 6,
    street_width: int = 3,
    n_cars: int = 6,
    car_length: int = 2,
    seed: int = 0,
) -> Scenario:
    """A city-traffic grid: ``blocks`` x ``blocks`` buildings, streets and cars.

    The map is ``street, block, street, ..., block, street`` in both directions, so its
    side is ``blocks * block_size + (blocks + 1) * street_width`` cells. The start is the
    south-west corner (0, 0), the goal the north-east corner. Each car drives along one
    lane of an inner street (never a border street, so it never covers the start or the
    goal), across the whole map, and wraps round at the edge.

    Parameters
    ----------
    blocks : int
        Buildings per row and per column, >= 1.
    block_size : int
        Side of a building in cells, >= 1.
    street_width : int
        Street width in cells, >= 1.
    n_cars : int
        Number of cars, 0..MAX_CARS (none when ``blocks == 1``: there is no inner street).
    car_length : int
        Cells per car, 1..side.
    seed : int
        Seed of the cars' streets, lanes, directions and positions, >= 0.

    Returns
    -------
    Scenario
        With ``cars``: feed ``car.cells(t)`` to ``Network.upsert_obstacle(car.id, ...)``.

    Raises
    ------
    InvalidParameterError
        A size or the seed not an integer, or below its minimum.

    Example
    -------
    >>> sc = city_grid(seed=1)
    >>> sc.grid.shape
    (39, 39)
    >>> car = sc.cars[0]
    >>> len(car.cells(5))
    2
    """
    blocks = _count("blocks", blocks, 1)
    block_size = _count("block_size", block_size, 1)
    street_width = _count("street_width", street_width, 1)
    n_cars = _count("n_cars", n_cars, 0, MAX_CARS)
    car_length = _count("car_length", car_length, 1)
    seed = _count("seed", seed, 0)
    pitch = block_size + street_width
    side = blocks * pitch + street_width
    if side * side > DEFAULT_MAX_CELLS:  # refused before numpy tries to allocate it
        raise MapTooLargeError(
            f"a city of {shown(side)}x{shown(side)} cells is more than the limit of "
            f"{DEFAULT_MAX_CELLS} cells",
            field="cells",
            value=side * side,
        )
    if car_length > side:
        raise InvalidParameterError(
            f"car_length={car_length} is longer than the {side}-cell street",
            field="car_length",
            value=car_length,
        )
    # A cell is a building when it lies inside a block along both axes.
    in_block = (np.arange(side) % pitch) >= street_width
    blocked = in_block[:, None] & in_block[None, :]
    grid = GridMap.from_array(blocked)

    # Inner street lanes: offsets of the street_width lanes of streets 1..blocks-1.
    lanes = [s * pitch + k for s in range(1, blocks) for k in range(street_width)]
    rng = np.random.default_rng(seed)
    cars: list[Car] = []
    for i in range(n_cars if lanes else 0):
        lane = int(rng.choice(lanes))
        along = list(range(side))
        if rng.random() < 0.5:
            along.reverse()
        horizontal = bool(rng.random() < 0.5)
        route = tuple((a, lane) if horizontal else (lane, a) for a in along)
        offset = int(rng.integers(side))
        cars.append(Car(f"car-{i}", route, length=car_length, offset=offset))
    return Scenario(
        name="city_grid",
        grid=grid,
        start=(0, 0),
        goal=(side - 1, side - 1),
        description=(
            f"A {blocks}x{blocks} city of {block_size}-cell blocks and {street_width}-cell "
            f"streets with {len(cars)} cars driving along the streets."
        ),
        cars=tuple(cars),
    )


SCENARIOS: Mapping[str, Callable[..., Scenario]] = MappingProxyType(
    {"double_u": double_u, "four_doors_room": four_doors_room, "city_grid": city_grid}
)
