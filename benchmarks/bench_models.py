"""Converging from scratch with each model, on the same random maps.

Run from the repository root::

    python benchmarks/bench_models.py [--sizes 128,256,512] [--repeats 3]

The shunting model's activity falls by a factor of a few per cell where the discrete
model's falls by ~2000, so its neighbours couple far more strongly and a converge needs
many more Gauss-Seidel passes (``docs/decisions/0001-numerics.md``, twelfth round). For
each map (random 20%-blocked n x n, start (0, 0), goal (n-1, n-1)) and model variant this
prints passes, cell updates and the median time of ``Network.converge()`` from scratch,
with scikit-image ``MCP_Geometric`` on the same map for scale. Markdown on stdout.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _maps import random_map  # noqa: E402
from skimage.graph import MCP_Geometric  # noqa: E402

from planner_core import GridMap, Network, Params  # noqa: E402

VARIANTS = {
    "discrete": Params(),
    "shunting": Params(model="shunting"),
    "shunting, soft margin 1": Params(model="shunting", safety_margin=1, safety_mode="soft"),
    "shunting, radius 2.3": Params(model="shunting", radius=2.3),
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", default="128,256,512", help="comma-separated map sizes n")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]
    # Compile (or load) every kernel first, so that no timing includes it.
    tiny, _ = random_map(16)
    for params in VARIANTS.values():
        Network(GridMap.from_array(tiny), (15, 15), (0, 0), params).converge()

    print("| map | model | passes | updates | converge ms (median) | / MCP_Geometric |")
    print("|---|---|---|---|---|---|")
    for n in sizes:
        blocked, _ = random_map(n)
        grid = GridMap.from_array(blocked)
        costs = np.where(blocked, np.inf, 1.0)
        mcp = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            MCP_Geometric(costs).find_costs([(n - 1, n - 1)])
            mcp.append(time.perf_counter() - t0)
        mcp_s = statistics.median(mcp)
        for name, params in VARIANTS.items():
            times = []
            for _ in range(args.repeats):
                net = Network(grid, (n - 1, n - 1), (0, 0), params)
                t0 = time.perf_counter()
                res = net.converge()
                times.append(time.perf_counter() - t0)
                if not res.converged:
                    raise SystemExit(f"{name} on {n}²: did not converge ({res})")
            t = statistics.median(times)
            print(
                f"| {n}² | {name} | {res.iterations} | {res.updates:,} | {t * 1e3:.0f} "
                f"| {t / mcp_s:.1f} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
