"""Where does ``Network.converge`` spend its time? (phase 0+1 heap pass vs refinement)

Run from the repository root::

    python benchmarks/profile_converge.py [--size 1024] [--repeats 3]

Calls ``planner_core._kernels.solve`` directly, on copies of a fresh network's arrays,
with ``max_updates`` caps chosen so that the kernel stops (a) right after phase 1 (the
single Gauss-Seidel pass in decreasing-activity order through the indexed heap) and
(b) after each further refinement pass of phase 2. Phase 1 only checks the cap after a
significant update and phase 2 only between passes, so the cap at which the kernel first
reports two passes is the phase-1 update count (found by bisection). Prints a markdown
table: cumulative updates and median time after each stage, and ns per update per stage.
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

from planner_core import GridMap, Network, _kernels  # noqa: E402
from planner_core.network import _DROP_TOL, _Workspace  # noqa: E402


def make_runner(net: Network):  # type: ignore[no-untyped-def]
    h, w = net.grid.shape
    c = net._conn
    L0 = net._L.reshape(-1).copy()
    kind = net._kind.reshape(-1)
    pen = net._pen.reshape(-1)
    seeds0 = np.unique(np.concatenate(net._pending))
    tol = net.params.tolerance
    consts = net._consts

    def run(cap: int) -> tuple[float, int, int, int]:
        L = L0.copy()
        ws = _Workspace(h * w)
        t0 = time.perf_counter()
        p, u, left = _kernels.solve(
            L, kind, pen, w, h, c.dx, c.dy, c.log_w, c.mid_ptr, c.mid_dx, c.mid_dy, consts,
            seeds0, tol, _DROP_TOL, cap,
            ws.flags, ws.pos, ws.hkey, ws.hid, ws.order, ws.fifo,
        )  # fmt: skip
        return time.perf_counter() - t0, int(p), int(u), int(left.size)

    return run


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    n = args.size
    blocked, seed = random_map(n, 0.2, 0)
    grid = GridMap.from_array(blocked, max_cells=blocked.size + 1)
    warm = Network(GridMap.from_array(random_map(24, 0.2, 0)[0]), (23, 23), (0, 0))
    warm.converge()
    net = Network(grid, (n - 1, n - 1), (0, 0))
    run = make_runner(net)

    full_t, passes, total, _ = run(1 << 62)
    # bisect the phase-1 update count: smallest cap for which phase 2 starts
    lo, hi = 1, total
    while hi - lo > 1:
        mid = (lo + hi) // 2
        _, p, _, _ = run(mid)
        if p >= 2:
            hi = mid
        else:
            lo = mid
    _, _, u1, _ = run(lo)
    caps = [lo]
    cum = [u1]
    while cum[-1] < total:
        _, _, u, _ = run(cum[-1] + 1)  # exactly one more refinement pass
        if u <= cum[-1]:
            break
        caps.append(cum[-1] + 1)
        cum.append(u)
    times = []
    for cap in caps:
        times.append(statistics.median(run(cap)[0] for _ in range(args.repeats)))
    full = statistics.median([full_t] + [run(1 << 62)[0] for _ in range(args.repeats - 1)])
    print(f"random {n}² (seed {seed}), {n * n:,} cells; full solve: {passes} passes, "
          f"{total:,} updates, median {full * 1e3:.0f} ms\n")  # fmt: skip
    print("| stage | updates in stage | cumulative ms (median) | stage ms | ns/update | "
          "share of time |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    prev_u, prev_t = 0, 0.0
    for k, (u, t) in enumerate(zip(cum, times, strict=True)):
        label = "phase 0+1 (heap pass)" if k == 0 else f"refinement pass {k}"
        du, dt = u - prev_u, t - prev_t
        print(f"| {label} | {du:,} | {t * 1e3:.0f} | {dt * 1e3:.0f} | "
              f"{dt / max(1, du) * 1e9:.0f} | {dt / full:.0%} |")  # fmt: skip
        prev_u, prev_t = u, t
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
