"""Path length and turns against the exact optimum, for each move rule, on small random maps.

Run from the repository root::

    python benchmarks/path_quality.py [--maps 1500] [--seed 7]

Maps are 5-40 cells a side, 10, 25 or 35% blocked, with start and goal drawn among the
free cells (maps where they are not connected are skipped). The optimum is
``scipy.sparse.csgraph.dijkstra`` on the 8-connected graph without corner cutting, the
planner's moves. Prints one markdown table: for each configuration the share of paths of
exactly optimal octile length, the 99th percentile and the worst length ratio, how many
paths are more than 1.5% longer, the mean number of turns, and how many plans did not
arrive (``docs/decisions/0003-move-rule.md`` quotes it). The ratios are over the paths
that arrived.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from scipy.sparse.csgraph import dijkstra

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_planner import build_csr  # noqa: E402

from planner_core import GridMap, Network, Params  # noqa: E402

# gamma = ln(1/beta) / sqrt(2) prices a diagonal step at exactly sqrt(2) straight ones.
SQRT2_GAMMA = math.log(100.0) / math.sqrt(2.0)
# (model, move rule, gamma (the discrete model's), turn_tolerance)
CONFIGS = [
    ("discrete", "activity", 3.0, 1e-6),
    ("discrete", "weighted", 3.0, 1e-6),
    ("discrete", "weighted", 3.0, 0.25),
    ("discrete", "activity", SQRT2_GAMMA, 1e-6),
    ("discrete", "weighted", SQRT2_GAMMA, 1e-6),
    ("shunting", "activity", 3.0, 1e-6),
    ("shunting", "weighted", 3.0, 1e-6),
]


def maps(n: int, seed: int):  # type: ignore[no-untyped-def]
    """Yield ``(blocked, start, goal, optimum)`` for connected seeded maps."""
    rng = np.random.default_rng(seed)
    for i in range(n):
        h, w = (int(v) for v in rng.integers(5, 41, size=2))
        blocked = rng.random((h, w)) < (0.1, 0.25, 0.35)[i % 3]
        free = np.flatnonzero(~blocked)
        if free.size < 2:
            continue
        s, g = (int(v) for v in rng.choice(free, size=2, replace=False))
        dist = dijkstra(build_csr(blocked), indices=g)
        if math.isfinite(dist[s]):
            yield blocked, (s % w, s // w), (g % w, g // w), float(dist[s])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--maps", type=int, default=1500)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args(argv)
    ratios: dict[int, list[float]] = {k: [] for k in range(len(CONFIGS))}
    turns: dict[int, list[int]] = {k: [] for k in range(len(CONFIGS))}
    failed = dict.fromkeys(range(len(CONFIGS)), 0)
    connected = 0
    for blocked, start, goal, optimum in maps(args.maps, args.seed):
        connected += 1
        grid = GridMap.from_array(blocked)
        for k, (model, rule, gamma, tt) in enumerate(CONFIGS):
            params = Params(model=model, move_rule=rule, gamma=gamma, turn_tolerance=tt)
            res = Network(grid, goal, start, params).plan_path()
            if res.status != "arrived":
                failed[k] += 1  # a deadlock: the goal is connected
                continue
            ratios[k].append(res.length / optimum)
            turns[k].append(res.turns)
    print(f"{connected} connected maps of {args.maps} drawn (seed {args.seed})\n")
    print("| model | move rule | gamma | turn_tolerance | exactly optimal | p99 | worst "
          "| > 1.5% longer | mean turns | did not arrive |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    for k, (model, rule, gamma, tt) in enumerate(CONFIGS):
        r = np.array(ratios[k])
        g = f"{gamma:.3f}" if model == "discrete" else "—"
        print(f"| {model} | {rule} | {g} | {tt:g} | {np.mean(r <= 1 + 1e-9):.1%} "
              f"| {np.percentile(r, 99):.4f} | {r.max():.4f} | {int(np.sum(r > 1.015))} "
              f"| {np.mean(turns[k]):.2f} | {failed[k]} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
