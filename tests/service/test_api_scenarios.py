"""The paper's double-U and room scenarios driven step by step to the goal."""

from __future__ import annotations

import pytest
from service_support import blocked_cells, scenario

from service.client import PlannerClient


def drive(api: PlannerClient, name: str, **params: object) -> list[list[int]]:
    rows, start, goal, extra = scenario(name)
    blocked = blocked_cells(rows)
    s = api.create_session(map={"rows": rows}, start=start, goal=goal, params={**extra, **params})
    trail, position = [start], start
    for _ in range(len(rows) * len(rows[0])):
        out = api.step(s["id"])
        assert out["status"] in ("moving", "arrived", "waiting"), out
        cmd = out["command"]
        assert tuple(cmd) not in blocked, f"stepped into blocked {cmd}"
        assert max(abs(cmd[0] - position[0]), abs(cmd[1] - position[1])) <= 1
        position = out["position"]
        trail.append(position)
        if out["status"] == "arrived":
            break
    assert position == goal, trail
    path = api.path(s["id"])
    assert path["status"] == "arrived" and path["path"] == [goal]
    return trail


@pytest.mark.parametrize("name", ["double_u", "room"])
def test_scenario_reaches_goal(api: PlannerClient, name: str) -> None:
    trail = drive(api, name)
    assert len(trail) == len({tuple(c) for c in trail})  # no cell visited twice


@pytest.mark.parametrize("name", ["double_u", "room"])
def test_scenario_real_time_mode(api: PlannerClient, name: str) -> None:
    drive(api, name, iterations_per_step=3)


def test_scenario_with_safety_margin(api: PlannerClient) -> None:
    drive(api, "double_u", safety_margin=1)
