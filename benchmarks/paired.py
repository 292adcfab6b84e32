"""Planner against MCP_Geometric in alternating runs, for a ratio this noisy machine keeps.

Run from the repository root::

    python benchmarks/paired.py [--size 1024] [--repeats 9] [--tolerance 1e-12]

``bench_planner.py`` times each method in its own block, so a burst of load on the shared
host lands on one side of the ratio. Here each repeat runs both, back to back, on the same
random-20% map (seed 0): a fresh network's converge plus its path, then MCP_Geometric's
find_costs plus traceback. Prints the min and median of each and the ratios.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from skimage.graph import MCP_Geometric

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _maps import random_map  # noqa: E402

from planner_core import GridMap, Network, Params  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--tolerance", type=float, default=Params().tolerance)
    args = ap.parse_args(argv)
    n = args.size
    blocked, seed = random_map(n, 0.2, 0)
    grid = GridMap.from_array(blocked, max_cells=blocked.size + 1)
    params = Params(tolerance=args.tolerance)
    costs = np.where(blocked, -1.0, 1.0)
    start, goal = (0, 0), (n - 1, n - 1)

    def planner() -> float:
        net = Network(grid, goal, start, params)
        t0 = time.perf_counter()
        net.converge()
        net.plan_path()
        return time.perf_counter() - t0

    def mcp() -> float:
        t0 = time.perf_counter()
        m = MCP_Geometric(costs)
        m.find_costs([goal[::-1]])
        m.traceback(start[::-1])
        return time.perf_counter() - t0

    planner(), mcp()  # compile, warm caches
    ours, theirs = [], []
    for _ in range(args.repeats):
        ours.append(planner())
        theirs.append(mcp())
    lo, med = min(ours) / min(theirs), statistics.median(ours) / statistics.median(theirs)
    print(f"random {n}² (seed {seed}), tolerance {args.tolerance:g}, {args.repeats} paired runs\n")
    print("| | min ms | median ms |")
    print("|---|---|---|")
    print(f"| converge + path | {min(ours) * 1e3:.0f} | {statistics.median(ours) * 1e3:.0f} |")
    print(f"| MCP_Geometric | {min(theirs) * 1e3:.0f} | {statistics.median(theirs) * 1e3:.0f} |")
    print(f"| **ratio** | **{lo:.2f}** | **{med:.2f}** |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
