"""Converge + path time against the convergence tolerance, beside MCP_Geometric.

Run from the repository root::

    python benchmarks/tolerance_sweep.py [--size 1024] [--repeats 3]

The default tolerance (1e-12) is what the accuracy tests need; navigation only compares
neighbours (ties within ``turn_tolerance`` = 1e-6), so a looser one may give the same path
sooner. Prints one markdown table; medians of the repeats.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _maps import random_map  # noqa: E402
from skimage.graph import MCP_Geometric  # noqa: E402

from planner_core import GridMap, Network, Params  # noqa: E402

TOLERANCES = (1e-12, 1e-9, 1e-6, 1e-4)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    n = args.size
    blocked, seed = random_map(n, 0.2, 0)
    grid = GridMap.from_array(blocked)
    start, goal = (0, 0), (n - 1, n - 1)
    Network(GridMap.from_array(blocked[:40, :40]), (0, 0)).converge()  # compile
    cost = np.where(blocked, np.inf, 1.0)
    mcp = []
    for _ in range(args.repeats):
        t = time.perf_counter()
        m = MCP_Geometric(cost, fully_connected=True)
        m.find_costs([goal[::-1]])
        m.traceback(start[::-1])
        mcp.append(time.perf_counter() - t)
    mcp_ms = 1e3 * float(np.median(mcp))
    print(f"random {n}² (seed {seed}), MCP_Geometric {mcp_ms:.0f} ms\n")
    print("| tolerance | passes | updates/cell | converge + path ms | / MCP | same path as 1e-12 |")
    print("|---|---|---|---|---|---|")
    reference = None
    for tol in TOLERANCES:
        times = []
        for _ in range(args.repeats):
            net = Network(grid, goal, start, Params(tolerance=tol))
            t = time.perf_counter()
            conv = net.converge()
            path = net.plan_path().path
            times.append(time.perf_counter() - t)
        reference = path if reference is None else reference
        ms = 1e3 * float(np.median(times))
        reached = int(np.isfinite(net.activity()).sum())
        print(
            f"| {tol:g} | {conv.iterations} | {conv.updates / reached:.2f} | {ms:.0f} "
            f"| {ms / mcp_ms:.2f} | {'yes' if path == reference else 'no'} |"
        )


if __name__ == "__main__":
    main()
