"""planner_core: the neural-dynamics trajectory planner of Luo et al. as a library.

Every grid cell is a neuron: the goal excites, obstacles inhibit, activity spreads through
lateral connections, and the vehicle moves to the neighbour with the highest activity.
See :class:`Network` for the stateful planner and :class:`GridMap` for maps.
"""

from .errors import (
    GoalOccupiedError,
    GoalOutsideMapError,
    InvalidMapError,
    InvalidParameterError,
    MapTooLargeError,
    NoPathError,
    OccupiedError,
    OutOfBoundsError,
    PlannerError,
    StaleStateError,
    StartOccupiedError,
    StartOutsideMapError,
    StateFormatError,
)
from .grid import GridMap
from .navigation import PathResult, Status, StepResult
from .network import ConvergeResult, Network
from .obstacles import DynamicObstacle
from .params import Params
from .scenarios import SCENARIOS, Car, Scenario, city_grid, double_u, four_doors_room

__all__ = [
    "SCENARIOS",
    "Car",
    "ConvergeResult",
    "DynamicObstacle",
    "GoalOccupiedError",
    "GoalOutsideMapError",
    "GridMap",
    "InvalidMapError",
    "InvalidParameterError",
    "MapTooLargeError",
    "Network",
    "NoPathError",
    "OccupiedError",
    "OutOfBoundsError",
    "Params",
    "PathResult",
    "PlannerError",
    "Scenario",
    "StaleStateError",
    "StartOccupiedError",
    "StartOutsideMapError",
    "StateFormatError",
    "Status",
    "StepResult",
    "city_grid",
    "double_u",
    "four_doors_room",
]
