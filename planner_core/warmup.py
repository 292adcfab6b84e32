"""Compile every kernel the planner can call, before the first real call needs it.

numba compiles a kernel for each combination of argument types on its first call and
keeps the machine code in its cache (``NUMBA_CACHE_DIR``, else next to the sources or in
the user's cache directory). Without a cache the first plan on a new machine, container or
cache directory takes ~30 s, and the shunting model, a soft margin or a wider connection
radius about 10 s more each (session 14's CPU). :func:`warm_up` pays that once, up front:
``python -m planner_core warmup`` at image build time fills the cache, and a service calls
it at start-up, where it then only loads the cached code (well under a second).

Example
-------
>>> from planner_core.warmup import warm_up
>>> seconds = warm_up()
"""

from __future__ import annotations

import time

from .grid import GridMap
from .navigation import path_metrics
from .network import Network
from .params import Params

__all__ = ["VARIANTS", "warm_up"]

# One set of parameters per compiled specialisation: the plain discrete model runs the
# linear form, everything else the log domain, whose kernels take the soft margin's
# attenuation and the connection table as None where unused; numba compiles a version for
# each (see planner_core._kernels). Otherwise the models differ only in constants.
VARIANTS = (
    Params(),  # the linear form: discrete model, 8 neighbours, no soft margin
    Params(model="shunting"),  # the log domain, 8 neighbours, no soft margin
    Params(safety_margin=1, safety_mode="soft"),  # with the attenuation
    Params(radius=2.3),  # with a connection table
    Params(radius=2.3, safety_margin=1, safety_mode="soft"),  # with both
)

_ROWS = (
    "......",
    ".##...",
    "......",
    "...#..",
    "......",
)


def warm_up() -> float:
    """Run each kernel once on a tiny map, compiling it or loading it from the cache.

    Covers what :class:`~planner_core.network.Network` calls: synchronous iterations,
    converging (whole and budgeted), the next move, obstacle updates, the path and its
    metrics, for every specialisation in :data:`VARIANTS`.

    Returns
    -------
    float
        Seconds taken: ~0.2 s from a filled cache, two to four minutes without
        (by the CPU and its load).
    """
    t0 = time.perf_counter()
    grid = GridMap.from_rows(list(_ROWS))
    for params in VARIANTS:
        net = Network(grid, goal=(5, 4), start=(0, 0), params=params)
        net.step(2, now=0.0)
        net.converge(max_iterations=1, now=0.0)
        net.upsert_obstacle("warm-up", [(4, 2)], now=0.0)
        net.converge(now=0.0)
        net.advance(1, now=0.0)
        net.plan_path(now=0.0)
    path_metrics([(0, 0), (1, 1), (2, 1)], None)
    return time.perf_counter() - t0
