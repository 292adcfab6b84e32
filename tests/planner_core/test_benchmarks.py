"""The benchmark scripts run end to end (on tiny maps), so a change to the library cannot
silently break the commands the README and the issue notes quote."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _run(script: str, *args: str) -> str:
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / script), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def test_bench_planner_prints_its_table():
    table = _run("bench_planner.py", "--sizes", "40,maze31", "--repeats", "1")
    assert "| **planner (converge+path) / MCP** |" in table
    assert "| workspace bytes/cell (net._ws) |" in table
    assert "random 40²" in table and "maze 31²" in table


@pytest.mark.parametrize("script", ["paired.py", "profile_converge.py", "tolerance_sweep.py"])
def test_converge_benchmarks_run(script):
    out = _run(script, "--size", "64", "--repeats", "1")
    assert out.count("|") > 10  # a markdown table


def test_path_quality_prints_its_table():
    out = _run("path_quality.py", "--maps", "30", "--seed", "1")
    assert "| model | move rule | gamma |" in out
    assert out.count("| discrete | weighted |") == 3 and out.count("| discrete | activity |") == 2
    assert out.count("| shunting |") == 2


def test_bench_models_prints_its_table():
    out = _run("bench_models.py", "--sizes", "24", "--repeats", "1")
    assert out.count("| 24² |") == 4 and "| shunting, radius 2.3 |" in out
