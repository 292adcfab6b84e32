"""Where does ``Network.converge`` spend its time? (the ordered pass vs each refinement)

Run from the repository root::

    python benchmarks/profile_converge.py [--size 1024] [--repeats 3] [--tolerance 1e-12]

Calls ``planner_core._kernels.solve`` directly on copies of a fresh network's arrays,
with ``max_passes`` = 1, 2, ... so that it stops after phase 0+1 (the one Gauss-Seidel
pass in decreasing-activity order, through the indexed heap) and after each further
refinement pass. Prints a markdown table: updates and median time per stage, ns per
update, and the cells still marked for refinement after the stage.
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

from planner_core import GridMap, Network, Params, _kernels  # noqa: E402
from planner_core.network import _DROP_TOL, _Positions, _Workspace  # noqa: E402


def make_runner(net: Network):  # type: ignore[no-untyped-def]
    h, w = net.grid.shape
    c = net._conn
    L0 = net._L.reshape(-1).copy()
    kind = net._kind.reshape(-1)
    pen = net._pen_arg()
    seeds = np.unique(np.concatenate(net._pending))
    no_refine = np.empty(0, np.int64)
    ws = _Workspace(h * w)
    ps = _Positions(h * w)

    def run(max_passes: int) -> tuple[float, int, int, int]:
        L = L0.copy()
        t0 = time.perf_counter()
        p, u, _, n_refine = _kernels.solve(
            L, kind, pen, w, h, c.dx, c.dy, c.log_w, c.mid_ptr, c.mid_dx, c.mid_dy,
            net._consts, seeds, no_refine, net.params.tolerance, _DROP_TOL, 1 << 62,
            max_passes, ws.flags, ws.pos, ws.hkey, ws.hid, ws.order, ws.fifo, ws.rank,
            ps.cellof, ps.pm, ps.pk, ps.pf, ps.nb, ps.pv, ps.spare, net._table,
        )  # fmt: skip
        return time.perf_counter() - t0, int(p), int(u), int(n_refine)

    return run


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--tolerance", type=float, default=Params().tolerance)
    args = ap.parse_args(argv)
    n = args.size
    blocked, seed = random_map(n, 0.2, 0)
    grid = GridMap.from_array(blocked, max_cells=blocked.size + 1)
    net = Network(grid, (n - 1, n - 1), (0, 0), params=Params(tolerance=args.tolerance))
    run = make_runner(net)
    run(1)  # compile

    _, passes, total, _ = run(1 << 30)
    rows = []
    for k in range(1, passes + 1):
        runs = [run(k) for _ in range(args.repeats)]
        rows.append((statistics.median(r[0] for r in runs), runs[0][2], runs[0][3]))
    full = rows[-1][0]
    print(f"random {n}² (seed {seed}), {n * n:,} cells, tolerance {args.tolerance:g}: "
          f"{passes} passes, {total:,} updates, median {full * 1e3:.0f} ms\n")  # fmt: skip
    print("| stage | updates | stage ms (median) | ns/update | share of time | "
          "marked after |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    prev_u, prev_t = 0, 0.0
    for k, (t, u, left) in enumerate(rows):
        label = "phase 0+1 (heap pass)" if k == 0 else f"refinement pass {k}"
        du, dt = u - prev_u, max(0.0, t - prev_t)
        print(f"| {label} | {du:,} | {dt * 1e3:.0f} | {dt / max(1, du) * 1e9:.0f} | "
              f"{dt / full:.0%} | {left:,} |")  # fmt: skip
        prev_u, prev_t = u, t
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
