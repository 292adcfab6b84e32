"""Seeded benchmark maps: random blocked grids and perfect (DFS) mazes.

Maps are bool arrays ``blocked[y, x]``. Reachability is checked 4-connected: without
corner cutting a diagonal step needs one of its orthogonal cells free, which joins the
same cells in two straight steps, so 8-connected moves reach exactly the 4-connected
component.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

Cell = tuple[int, int]


def connected(blocked: NDArray[np.bool_], a: Cell, b: Cell) -> bool:
    """True when cells ``a`` and ``b`` (x, y) are in the same 4-connected free component."""
    label, _ = ndimage.label(~blocked)
    la = label[a[1], a[0]]
    return bool(la != 0 and la == label[b[1], b[0]])


def random_map(n: int, density: float = 0.2, seed: int = 0) -> tuple[NDArray[np.bool_], int]:
    """An ``n`` x ``n`` map with each cell blocked with probability ``density``.

    The start (0, 0) and goal (n-1, n-1) corners are cleared. When they are not connected
    (an enclosed corner) the next seed is tried; returns ``(blocked, seed_used)``.
    """
    for s in range(seed, seed + 1000):
        rng = np.random.default_rng([n, s])
        blocked = rng.random((n, n)) < density
        blocked[0, 0] = blocked[n - 1, n - 1] = False
        if connected(blocked, (0, 0), (n - 1, n - 1)):
            return blocked, s
    raise RuntimeError("no connected random map found")


def dfs_maze(k: int, seed: int = 0) -> NDArray[np.bool_]:
    """A perfect maze on a (2k+1) x (2k+1) grid by randomised depth-first search.

    Maze cells are at odd coordinates, walls elsewhere (a full border included), so the
    corridors are one cell wide and there is exactly one route between any two cells.
    Use start (1, 1) and goal (2k-1, 2k-1).
    """
    rng = np.random.default_rng([k, seed])
    n = 2 * k + 1
    blocked = np.ones((n, n), dtype=bool)
    seen = np.zeros((k, k), dtype=bool)
    dirs = ((1, 0), (-1, 0), (0, 1), (0, -1))
    stack = [(0, 0)]
    seen[0, 0] = True
    blocked[1, 1] = False
    # Pre-drawn random numbers: one permutation choice per visit keeps the loop cheap.
    rand = rng.integers(0, 1 << 30, size=4 * k * k + 16)
    r = 0
    while stack:
        cx, cy = stack[-1]
        opts = []
        for dx, dy in dirs:
            nx, ny = cx + dx, cy + dy
            if 0 <= nx < k and 0 <= ny < k and not seen[ny, nx]:
                opts.append((nx, ny))
        if not opts:
            stack.pop()
            continue
        nx, ny = opts[int(rand[r % rand.size]) % len(opts)]
        r += 1
        seen[ny, nx] = True
        blocked[2 * ny + 1, 2 * nx + 1] = False
        blocked[cy + ny + 1, cx + nx + 1] = False  # the wall between the two cells
        stack.append((nx, ny))
    return blocked
