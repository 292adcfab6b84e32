"""The public surface of planner_core and its import-time footprint."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import planner_core

ROOT = Path(__file__).resolve().parents[2]

EXPECTED_ALL = [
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


def test_all_is_the_expected_list():
    assert planner_core.__all__ == EXPECTED_ALL
    for name in EXPECTED_ALL:
        assert getattr(planner_core, name) is not None


def test_error_hierarchy_and_codes():
    from planner_core import errors

    assert issubclass(planner_core.StartOutsideMapError, planner_core.OutOfBoundsError)
    assert issubclass(planner_core.GoalOccupiedError, planner_core.OccupiedError)
    assert issubclass(planner_core.MapTooLargeError, planner_core.InvalidMapError)
    codes = set()
    for name in errors.__all__:
        cls = getattr(errors, name)
        assert issubclass(cls, planner_core.PlannerError)
        codes.add(cls.code)
    assert len(codes) == len(errors.__all__), "error codes must be distinct"


def test_status_is_a_str_enum():
    assert {s.value for s in planner_core.Status} == {
        "moving", "waiting", "arrived", "deadlock", "unreachable",
    }  # fmt: skip
    assert planner_core.Status.ARRIVED == "arrived"
    assert str(planner_core.Status.WAITING) == "waiting"


def test_import_does_not_pull_in_service_or_plotting_dependencies():
    code = (
        "import json, sys; import planner_core; "
        "print(json.dumps(sorted(m for m in sys.modules "
        "if m.split('.')[0] in ('fastapi', 'pydantic', 'redis', 'matplotlib', 'starlette', "
        "'uvicorn', 'service'))))"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout) == []
