"""warm_up compiles every kernel specialisation the planner calls, so that nothing is left
to compile when a real request comes (a cold compile takes 10-30 s per specialisation)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

from planner_core import cli

# In a fresh process (the test process has compiled whatever earlier tests needed): warm
# up, note every kernel's compiled signatures, then exercise the models, margins, modes,
# radii and calls a user can reach, and print what got compiled afterwards.
_SCRIPT = textwrap.dedent(
    """
    import itertools, json
    import numba
    from planner_core import GridMap, Network, Params, _kernels
    from planner_core.warmup import warm_up

    def compiled():
        return {
            name: sorted(str(s) for s in obj.signatures)
            for name, obj in vars(_kernels).items()
            if isinstance(obj, numba.core.registry.CPUDispatcher)
        }

    warm_up()
    before = compiled()
    grid = GridMap.from_rows(["........", ".##.....", "....#...", "........"], resolution=0.5)
    for model, margin, mode, cc, radius in itertools.product(
        ("discrete", "shunting"), (0, 1), ("hard", "soft"), (False, True), (1.5, 2.3)
    ):
        params = Params(model=model, safety_margin=margin, safety_mode=mode,
                        corner_cutting=cc, radius=radius)
        net = Network(grid, goal=(7, 3), start=(0, 0), params=params)
        net.step(3, now=0.0)
        net.converge(time_budget=0.0, now=0.0)
        net.upsert_obstacle("car", [(5, 1), (5, 2)], ttl=1.0, now=0.0)
        net.advance(2, iterations=2, now=0.0)
        net.advance(1, now=0.0)
        net.set_goal((6, 0))
        net = Network.from_bytes(net.to_bytes())
        net.plan_path(now=5.0)
    metres = Params(robot_radius=0.4, inflation_radius=0.6, safety_mode="soft")
    Network(grid, goal=(7, 3), start=(0, 0), params=metres).plan_path()
    weighted = Params(move_rule="weighted")
    Network(grid, goal=(7, 3), start=(0, 0), params=weighted).advance(2, now=0.0)
    Network(grid, goal=(7, 3), start=(0, 0), params=weighted).plan_path()
    steep = Params(gamma=300.0)  # too steep for the linear form: the log domain
    Network(grid, goal=(7, 3), start=(0, 0), params=steep).plan_path()
    after = compiled()
    print(json.dumps({k: v for k, v in after.items() if v != before.get(k)}))
    """
)


def test_nothing_compiles_after_warm_up():
    out = subprocess.run(
        [sys.executable, "-c", _SCRIPT], capture_output=True, text=True, timeout=900
    )
    assert out.returncode == 0, out.stderr
    new = json.loads(out.stdout.strip().splitlines()[-1])
    assert new == {}, f"compiled after warm_up: {new}"


def test_cli_warmup(capsys):
    assert cli.main(["warmup"]) == 0
    assert "kernel variants ready" in capsys.readouterr().out
