"""Benchmark planner_core's Network beside grid-search peers on the same maps.

Run from the repository root::

    python benchmarks/bench_planner.py                 # full run (several minutes)
    python benchmarks/bench_planner.py --quick         # under ~2 minutes
    python benchmarks/bench_planner.py --sizes 256,1024,maze1023 --repeats 3

Maps: random 20%-blocked n x n (start (0, 0) and goal (n-1, n-1) cleared; the next seed
is taken when the corners are not connected) and a perfect DFS maze on a (2k+1) grid
(``mazeN`` with N = 2k+1; start (1, 1), goal (N-2, N-2)).

Every figure is the median of several repeats (fewer on the largest maps); the machine
is shared and noisy, so compare ratios rather than single timings. Prints one markdown
table (metrics in rows, maps in columns) on stdout; progress goes to stderr.

Peers (same map, same process): scikit-image ``MCP_Geometric(fully_connected=True)``
(corner cutting allowed, diagonal cost sqrt(2)), ``scipy.sparse.csgraph.dijkstra`` on an
8-connected CSR graph *without* corner cutting (no diagonal edge between two blocked
orthogonal cells: the planner's default rule, so its path length is the exact optimum for
the planner's moves) and ``pyastar2d.astar_path(allow_diagonal=True)`` (corner cutting
allowed; a diagonal step costs the same as a straight one, so it optimises a Chebyshev
cost, not octile). Path lengths are all reported octile (straight 1, diagonal sqrt(2)).
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import statistics
import sys
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import pyastar2d  # noqa: E402
from _maps import dfs_maze, random_map  # noqa: E402
from scipy.sparse import csr_matrix  # noqa: E402
from scipy.sparse.csgraph import dijkstra  # noqa: E402
from skimage.graph import MCP_Geometric  # noqa: E402

from planner_core import GridMap, Network, Params  # noqa: E402
from planner_core.landscape import reference_step  # noqa: E402

Cell = tuple[int, int]
STEP_K = 50
# Gauss-Seidel passes allowed to any one converge (a healthy converge needs < 10): a cap
# that keeps a broken converge from running the benchmark unbounded.
MAX_PASSES = 150
SQRT2 = math.sqrt(2.0)


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def med(xs: list[float]) -> float:
    return statistics.median(xs)


def octile(path: list[Cell]) -> float:
    total = 0.0
    for (x0, y0), (x1, y1) in zip(path, path[1:], strict=False):
        total += SQRT2 if (x0 != x1 and y0 != y1) else 1.0
    return total


def repeats_for(n_cells: int, repeats: int) -> int:
    """Fewer repeats on the big maps to keep the run bounded (never below 2)."""
    if n_cells > 2_000_000:
        return max(2, min(repeats, 3))
    if n_cells > 500_000:
        return max(2, min(repeats, 5))
    return repeats


# -- memory -----------------------------------------------------------------------------


def _status_kb(field: str) -> int | None:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _reset_hwm() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def state_bytes(net: Network) -> int:
    arrays = [net._L, net._kind, net._visited, net._real, net._obstacles.count]
    arrays += [a for a in (net._pen, net._depth) if a is not None]
    return sum(int(a.nbytes) for a in arrays)


def workspace_bytes(net: Network) -> int:
    ws = net._ws
    if ws is None:
        return 0
    return sum(int(a.nbytes) for a in vars(ws).values() if isinstance(a, np.ndarray))


def converge_peaks(grid: GridMap, goal: Cell, start: Cell) -> tuple[float, float]:
    """(peak RSS growth, tracemalloc peak) in bytes during one converge from scratch.

    Each converge is capped at MAX_PASSES // 5 passes (the workspace is allocated first).
    RSS: VmHWM is reset (/proc/self/clear_refs) after construction, so the figure is the
    high-water mark during converge minus the RSS before it. tracemalloc sees numpy
    allocations (the workspace) but not numba's internal ones (leftover arrays).
    """
    net = Network(grid, goal, start)
    gc.collect()
    rss0 = _status_kb("VmRSS")
    rss_peak = float("nan")
    if rss0 is not None and _reset_hwm():
        net.converge(max_iterations=MAX_PASSES // 5)
        hwm = _status_kb("VmHWM")
        if hwm is not None:
            rss_peak = float(max(0, hwm - rss0) * 1024)
    net = Network(grid, goal, start)
    gc.collect()
    tracemalloc.start()
    net.converge(max_iterations=MAX_PASSES // 5)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return rss_peak, float(peak)


# -- peers ------------------------------------------------------------------------------


def build_csr(blocked: np.ndarray) -> csr_matrix:
    """8-connected grid graph over free cells; diagonals only when an orthogonal is free."""
    h, w = blocked.shape
    free = ~blocked
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, wts = [], [], []
    for dx, dy in ((1, 0), (0, 1), (1, 1), (-1, 1)):
        ys0, ys1 = max(0, -dy), h - max(0, dy)
        xs0, xs1 = max(0, -dx), w - max(0, dx)
        a = (slice(ys0, ys1), slice(xs0, xs1))
        b = (slice(ys0 + dy, ys1 + dy), slice(xs0 + dx, xs1 + dx))
        ok = free[a] & free[b]
        cost = 1.0
        if dx and dy:
            # the two orthogonal cells: (x+dx, y) and (x, y+dy)
            c1 = (slice(ys0, ys1), slice(xs0 + dx, xs1 + dx))
            c2 = (slice(ys0 + dy, ys1 + dy), slice(xs0, xs1))
            ok &= free[c1] | free[c2]
            cost = SQRT2
        u = idx[a][ok]
        v = idx[b][ok]
        rows += [u, v]
        cols += [v, u]
        wts += [np.full(u.size, cost), np.full(u.size, cost)]
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    d = np.concatenate(wts)
    return csr_matrix((d, (r, c)), shape=(h * w, h * w))


def run_mcp(blocked: np.ndarray, goal: Cell, start: Cell) -> list[Cell]:
    cost = np.where(blocked, np.inf, 1.0)
    m = MCP_Geometric(cost, fully_connected=True)
    m.find_costs([(goal[1], goal[0])])
    tb = m.traceback((start[1], start[0]))
    return [(int(c[1]), int(c[0])) for c in tb]


def run_dijkstra(graph: csr_matrix, w: int, goal: Cell, start: Cell) -> list[Cell]:
    g = goal[1] * w + goal[0]
    _, pred = dijkstra(graph, directed=False, indices=g, return_predecessors=True)
    s = start[1] * w + start[0]
    out = [s]
    while out[-1] != g and out[-1] >= 0:
        out.append(int(pred[out[-1]]))
    return [(i % w, i // w) for i in out]


def run_astar(weights: np.ndarray, goal: Cell, start: Cell) -> list[Cell]:
    p = pyastar2d.astar_path(weights, (start[1], start[0]), (goal[1], goal[0]), allow_diagonal=True)
    return [] if p is None else [(int(c[1]), int(c[0])) for c in p]


def timed(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    ts, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return med(ts), out


# -- one map ----------------------------------------------------------------------------


def replan_cells(net: Network, path: list[Cell]) -> tuple[Cell, Cell]:
    """A cell on the path ~1/3 of the way, and a free neighbour to move the obstacle to
    (preferring one on the path it forces, so the second move also matters)."""
    a = path[max(1, len(path) // 3)]
    blocked = net.grid.blocked
    h, w = blocked.shape
    cands = []
    for dx, dy in ((1, 0), (0, 1), (-1, 0), (0, -1), (1, 1), (-1, 1), (1, -1), (-1, -1)):
        x, y = a[0] + dx, a[1] + dy
        if 0 <= x < w and 0 <= y < h and not blocked[y, x] and (x, y) not in (net.goal, path[0]):
            cands.append((x, y))
    on_path = [c for c in cands if c in set(path)]
    return a, (on_path or cands)[0]


def bench_map(name: str, blocked: np.ndarray, start: Cell, goal: Cell, repeats: int) -> dict:
    grid = GridMap.from_array(blocked, max_cells=blocked.size + 1)
    h, w = blocked.shape
    n = h * w
    reps = repeats_for(n, repeats)
    r: dict[str, Any] = {"name": name, "cells": n, "free": float((~blocked).mean()), "reps": reps}
    log(f"[{name}] {reps} repeats")

    # synchronous iterations on a fresh network
    step_t = []
    for _ in range(reps):
        net = Network(grid, goal, start)
        t0 = time.perf_counter()
        its = net.step(STEP_K)
        step_t.append((time.perf_counter() - t0) / max(1, its))
    r["step"] = med(step_t)

    # converge from scratch, path, cold
    conv_t, path_t, path2_t, cold_t, ctor_t = [], [], [], [], []
    res = pres = None
    net = None
    for _ in range(reps):
        t0 = time.perf_counter()
        net = Network(grid, goal, start)
        t1 = time.perf_counter()
        res = net.converge(max_iterations=MAX_PASSES)
        t2 = time.perf_counter()
        left = None if res.converged else 0.0  # else roll out on what was reached
        pres = net.plan_path(time_budget=left)
        t3 = time.perf_counter()
        net.plan_path(time_budget=left)
        t4 = time.perf_counter()
        ctor_t.append(t1 - t0)
        conv_t.append(res.seconds)
        path_t.append(t3 - t2)
        path2_t.append(t4 - t3)
        cold_t.append(t3 - t0)
        if not res.converged:
            break  # one bounded attempt is enough to report it
    assert net is not None and res is not None and pres is not None
    reached = int(np.isfinite(net._L).sum())
    r.update(
        ctor=med(ctor_t), conv=med(conv_t), path=med(path_t), path2=med(path2_t),
        cold=med(cold_t), its=res.iterations, updates=res.updates, reached=reached,
        status=str(pres.status), plen=pres.length, plen_cells=len(pres.path),
        converged=res.converged,
    )  # fmt: skip
    log(f"[{name}] converge {r['conv']:.3f}s its={res.iterations} path={pres.status}")

    # full-grid reference step (small maps only)
    if n <= 256 * 256:
        L, kind, conn, params = net._L.copy(), net._kind, net._conn, net._params
        r["ref"], _ = timed(lambda: reference_step(L, kind, None, conn, params), max(3, reps))

    # memory
    r["state_b"] = state_bytes(net) / n
    r["ws_b"] = workspace_bytes(net) / n
    rss, tm = converge_peaks(grid, goal, start)
    r["rss_b"] = rss / n
    r["tm_b"] = tm / n

    # Replanning: after placing one obstacle on the path (move 1), moving it next door
    # (move 2), and moving the goal 2/3 of the way along the path. Each repeat also
    # converges a fresh network, so that the ratios compare runs made under the same load.
    a, b = replan_cells(net, pres.path) if len(pres.path) > 3 else ((0, 0), (0, 0))
    g2 = pres.path[2 * len(pres.path) // 3] if len(pres.path) > 3 else goal
    nan = float("nan")
    fresh_t, re1, re2, gt = [nan], [nan], [nan], [nan]
    st1, st2 = "not run", "not converged"
    for k in range(reps if res.converged else 0):
        if k == 0:
            fresh_t, re1, re2, gt = [], [], [], []
        fresh = Network(grid, goal, start)
        fresh_t.append(fresh.converge(max_iterations=MAX_PASSES).seconds)
        del fresh
        net.upsert_obstacle("o", [a])
        t0 = time.perf_counter()
        net.converge(max_iterations=MAX_PASSES)
        p1 = net.plan_path()
        t1 = time.perf_counter()
        net.upsert_obstacle("o", [b])
        t2 = time.perf_counter()
        net.converge(max_iterations=MAX_PASSES)
        p2 = net.plan_path()
        t3 = time.perf_counter()
        re1.append(t1 - t0)
        re2.append(t3 - t2)
        st1, st2 = str(p1.status), str(p2.status)
        net.remove_obstacle("o")
        net.converge(max_iterations=MAX_PASSES)
        if g2 != goal:
            net.set_goal(g2)
            t0 = time.perf_counter()
            net.converge(max_iterations=MAX_PASSES)
            net.plan_path()
            gt.append(time.perf_counter() - t0)
            net.set_goal(goal)
            net.converge(max_iterations=MAX_PASSES)
    r.update(
        fresh=med(fresh_t), re1=med(re1), re2=med(re2), regoal=med(gt) if gt else nan,
        re_status=f"{st1}/{st2}",
    )  # fmt: skip

    # The same map with the optional move rule (ranking neighbours by w_ij x_j, ADR 0003).
    weighted = Network(grid, goal, start, Params(move_rule="weighted"))
    wres = weighted.converge(max_iterations=MAX_PASSES)
    r["plen_w"] = weighted.plan_path(time_budget=None if wres.converged else 0.0).length
    del weighted

    # peers
    r["mcp"], mp = timed(lambda: run_mcp(blocked, goal, start), reps)
    t0 = time.perf_counter()
    graph = build_csr(blocked)
    r["csr_build"] = time.perf_counter() - t0
    r["dij"], dp = timed(lambda: run_dijkstra(graph, w, goal, start), reps)
    weights = np.where(blocked, np.inf, 1.0).astype(np.float32)
    r["astar"], ap = timed(lambda: run_astar(weights, goal, start), reps)
    r.update(mcp_len=octile(mp), dij_len=octile(dp), astar_len=octile(ap) if ap else float("nan"))
    log(f"[{name}] mcp {r['mcp']:.3f}s dijkstra {r['dij']:.3f}s astar {r['astar']:.3f}s")
    gc.collect()
    return r


# -- table ------------------------------------------------------------------------------


def ms(x: float) -> str:
    if x != x:
        return "-"
    v = x * 1e3
    return f"{v:.3g}" if v < 100 else f"{v:.0f}"


def table(results: list[dict]) -> str:
    def row(label: str, fn: Callable[[dict], str]) -> str:
        return "| " + label + " | " + " | ".join(fn(r) for r in results) + " |"

    def opt(key: str, f: Callable[[float], str]) -> Callable[[dict], str]:
        return lambda r: f(r[key]) if key in r else "-"

    def gt(r: dict) -> str:
        return "" if r["converged"] else "> "

    def pair(a: str, b: str) -> Callable[[dict], str]:
        return lambda r: f"{ms(r[a])} / {ms(r[b])}"

    lines = [
        "| metric | " + " | ".join(r["name"] for r in results) + " |",
        "|---|" + "---|" * len(results),
        row("cells (free %) / repeats",
            lambda r: f"{r['cells']:,} ({100 * r['free']:.0f}%) / {r['reps']}"),
        row(f"step: ms per sync iteration (fresh, k={STEP_K})", lambda r: ms(r["step"])),
        row("reference_step: ms per full-grid call", opt("ref", ms)),
        row("converge: iterations (GS passes)", lambda r: str(r["its"])),
        row("converge from scratch: ms",
            lambda r: ms(r["conv"]) if r["converged"] else f"NOT converged in {ms(r['conv'])}"),
        row("updates per reached cell", lambda r: f"{r['updates'] / max(1, r['reached']):.2f}"),
        row("plan_path on converged net: ms (1st / 2nd call)", pair("path", "path2")),
        row("cold: construct+converge+path ms", lambda r: ms(r["cold"])),
        row("replan, obstacle on path: ms (move 1 / move 2)", pair("re1", "re2")),
        row("replan path status", lambda r: r["re_status"]),
        row("converge-from-scratch / replan (move 1 / 2), interleaved",
            lambda r: f"{r['fresh'] / r['re1']:.1f}x / {r['fresh'] / r['re2']:.1f}x"
            if r["converged"] else "-"),
        row("replan after moving the goal along the path: ms (/ scratch, interleaved)",
            lambda r: f"{ms(r['regoal'])} ({r['regoal'] / r['fresh']:.2f}x)"
            if r["converged"] else "-"),
        row("state bytes/cell (persistent arrays)", lambda r: f"{r['state_b']:.1f}"),
        row("workspace bytes/cell (net._ws)", lambda r: f"{r['ws_b']:.1f}"),
        row("converge peak bytes/cell: RSS growth / tracemalloc",
            lambda r: f"{r['rss_b']:.1f} / {r['tm_b']:.1f}"),
        row("MCP_Geometric find_costs+traceback ms", lambda r: ms(r["mcp"])),
        row("csgraph.dijkstra ms (CSR build ms)",
            lambda r: f"{ms(r['dij'])} ({ms(r['csr_build'])})"),
        row("pyastar2d astar_path ms", lambda r: ms(r["astar"])),
        row("**planner (converge+path) / MCP**",
            lambda r: f"**{gt(r)}{(r['conv'] + r['path']) / r['mcp']:.2f}**"),
        row("planner cold / MCP",
            lambda r: f"{gt(r)}{r['cold'] / r['mcp']:.2f}"),
        row("path length octile: planner", lambda r: f"{r['plen']:.1f} ({r['status']})"),
        row("  MCP (corner cut) / Dijkstra (no cut, optimum) / A* (cut, Chebyshev)",
            lambda r: f"{r['mcp_len']:.1f} / {r['dij_len']:.1f} / {r['astar_len']:.1f}"),
        row("planner length / Dijkstra optimum", lambda r: f"{r['plen'] / r['dij_len']:.3f}"),
        row("  with move_rule=\"weighted\"", lambda r: f"{r['plen_w'] / r['dij_len']:.3f}"),
    ]  # fmt: skip
    return "\n".join(lines)


# -- main -------------------------------------------------------------------------------


def make_case(token: str) -> tuple[str, np.ndarray, Cell, Cell]:
    if token.startswith("maze"):
        size = int(token[4:])
        if size % 2 == 0 or size < 5:
            raise SystemExit(f"maze size must be odd (2k+1) and >= 5: {token}")
        blocked = dfs_maze((size - 1) // 2, seed=0)
        return f"maze {size}²", blocked, (1, 1), (size - 2, size - 2)
    n = int(token)
    blocked, seed = random_map(n, 0.2, seed=0)
    return f"random {n}² (seed {seed})", blocked, (0, 0), (n - 1, n - 1)


def warm_up() -> None:
    """Compile / load the numba kernels and touch every code path once."""
    blocked, _ = random_map(24, 0.2, 0)
    g = GridMap.from_array(blocked)
    net = Network(g, (23, 23), (0, 0))
    net.step(3)
    p = net.plan_path()
    net.upsert_obstacle("o", [p.path[len(p.path) // 3]])
    net.plan_path()
    run_mcp(blocked, (23, 23), (0, 0))
    run_dijkstra(build_csr(blocked), 24, (23, 23), (0, 0))
    run_astar(np.where(blocked, np.inf, 1.0).astype(np.float32), (23, 23), (0, 0))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sizes", default=None,
                    help="comma list of random map sizes and mazeN (N odd), "
                         "default 40,256,1024,2048,maze1023")  # fmt: skip
    ap.add_argument("--repeats", type=int, default=None,
                    help="repeats per measurement (default 7; capped at 5 above 0.5M cells "
                         "and 3 above 2M cells)")  # fmt: skip
    ap.add_argument("--quick", action="store_true",
                    help="40,256,1024,maze511 with 3 repeats (under ~2 minutes)")  # fmt: skip
    ap.add_argument("--max-passes", type=int, default=MAX_PASSES,
                    help=f"pass cap per converge call (default {MAX_PASSES})")  # fmt: skip
    args = ap.parse_args(argv)
    globals()["MAX_PASSES"] = args.max_passes
    if args.quick:
        sizes = args.sizes or "40,256,1024,maze511"
        repeats = args.repeats or 3
    else:
        sizes = args.sizes or "40,256,1024,2048,maze1023"
        repeats = args.repeats or 7
    t0 = time.perf_counter()
    warm_up()
    results = []
    for tok in [s.strip() for s in sizes.split(",") if s.strip()]:
        name, blocked, start, goal = make_case(tok)
        results.append(bench_map(name, blocked, start, goal, repeats))
    log(f"total {time.perf_counter() - t0:.0f}s; nproc={os.cpu_count()}")
    print(table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
