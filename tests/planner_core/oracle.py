"""Independent oracles for the planner_core tests.

Nothing here imports planner_core's solver: the shortest paths come from a plain heap
Dijkstra (or scipy's csgraph on big maps) and the activity from a textbook iteration of
eqs. (1)-(4) of Luo et al. in the linear domain, in float64 or in high-precision decimals.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from decimal import Decimal, localcontext

import numpy as np
from numpy.typing import NDArray

Cell = tuple[int, int]
SQRT2 = math.sqrt(2.0)
MOVES8: tuple[Cell, ...] = (
    (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1),
)  # fmt: skip


def step_allowed(blocked: NDArray[np.bool_], a: Cell, b: Cell, *, corner_cutting: bool) -> bool:
    """May a vehicle move from ``a`` to the 8-neighbour ``b``?"""
    h, w = blocked.shape
    (ax, ay), (bx, by) = a, b
    dx, dy = bx - ax, by - ay
    if max(abs(dx), abs(dy)) != 1:
        return False
    if not (0 <= bx < w and 0 <= by < h) or blocked[by, bx]:
        return False
    if dx and dy and not corner_cutting:
        # corner cutting: a diagonal step between two blocked orthogonal cells (issue 2)
        return not (blocked[ay, bx] and blocked[by, ax])
    return True


def octile_dijkstra(
    blocked: NDArray[np.bool_], goal: Cell, *, corner_cutting: bool = False
) -> NDArray[np.float64]:
    """Octile distance of every cell to ``goal`` (inf where unreachable), shape (h, w).

    Straight step 1, diagonal sqrt(2); without corner cutting a diagonal step needs one
    of its orthogonal cells free, with it only the target cell. Moves are symmetric, so the
    distance to the goal equals the distance from it.
    """
    h, w = blocked.shape
    dist = np.full((h, w), np.inf)
    gx, gy = goal
    dist[gy, gx] = 0.0
    heap: list[tuple[float, int, int]] = [(0.0, gx, gy)]
    while heap:
        d, x, y = heapq.heappop(heap)
        if d > dist[y, x]:
            continue
        for dx, dy in MOVES8:
            nx, ny = x + dx, y + dy
            if not step_allowed(blocked, (x, y), (nx, ny), corner_cutting=corner_cutting):
                continue
            nd = d + (SQRT2 if dx and dy else 1.0)
            if nd < dist[ny, nx] - 1e-12:
                dist[ny, nx] = nd
                heapq.heappush(heap, (nd, nx, ny))
    return dist


def csgraph_octile(
    blocked: NDArray[np.bool_], goal: Cell, *, corner_cutting: bool = False
) -> NDArray[np.float64]:
    """Same as :func:`octile_dijkstra`, with scipy's compiled Dijkstra (for big maps)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    h, w = blocked.shape
    free = ~blocked
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []
    for dx, dy in MOVES8:
        ys, xs = np.mgrid[0:h, 0:w]
        nx, ny = xs + dx, ys + dy
        ok = (nx >= 0) & (nx < w) & (ny >= 0) & (ny < h)
        ok &= free
        nxc, nyc = np.clip(nx, 0, w - 1), np.clip(ny, 0, h - 1)
        ok &= free[nyc, nxc]
        if dx and dy and not corner_cutting:
            ok &= free[ys, nxc] | free[nyc, xs]
        rows.append(idx[ok])
        cols.append(idx[nyc[ok], nxc[ok]])
        vals.append(np.full(int(ok.sum()), SQRT2 if dx and dy else 1.0))
    graph = coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w,) * 2
    ).tocsr()
    d = dijkstra(graph, directed=True, indices=goal[1] * w + goal[0])
    return np.asarray(d, dtype=np.float64).reshape(h, w)


def octile_length(path: Sequence[Cell]) -> float:
    return sum(
        SQRT2 if (b[0] - a[0]) and (b[1] - a[1]) else 1.0
        for a, b in zip(path, path[1:], strict=False)
    )


def check_path(
    blocked: NDArray[np.bool_],
    path: Sequence[Cell],
    start: Cell,
    goal: Cell,
    *,
    corner_cutting: bool = False,
) -> None:
    """Assert ``path`` is a valid 8-connected collision-free walk from start to goal."""
    assert path[0] == start, (path[0], start)
    assert path[-1] == goal, (path[-1], goal)
    assert len(set(path)) == len(path), "the path revisits a cell"
    for x, y in path:
        assert not blocked[y, x], f"path enters blocked cell {(x, y)}"
    for a, b in zip(path, path[1:], strict=False):
        assert step_allowed(blocked, a, b, corner_cutting=corner_cutting), f"bad move {a}->{b}"


def random_map(
    rng: np.random.Generator, h: int, w: int, density: float = 0.25
) -> tuple[NDArray[np.bool_], Cell, Cell]:
    """A random map with two distinct free cells (start, goal)."""
    while True:
        blocked = rng.random((h, w)) < density
        free = np.argwhere(~blocked)
        if len(free) >= 2:
            a, b = rng.choice(len(free), size=2, replace=False)
            sy, sx = free[a]
            gy, gx = free[b]
            return blocked, (int(sx), int(sy)), (int(gx), int(gy))


def perfect_maze(rng: np.random.Generator, k: int) -> NDArray[np.bool_]:
    """A perfect maze on a (2k+1) x (2k+1) grid by iterative randomized DFS."""
    n = 2 * k + 1
    blocked = np.ones((n, n), dtype=bool)
    seen = np.zeros((k, k), dtype=bool)
    stack = [(0, 0)]
    seen[0, 0] = True
    blocked[1, 1] = False
    while stack:
        cx, cy = stack[-1]
        nbrs = [
            (cx + dx, cy + dy)
            for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1))
            if 0 <= cx + dx < k and 0 <= cy + dy < k and not seen[cy + dy, cx + dx]
        ]
        if not nbrs:
            stack.pop()
            continue
        nx, ny = nbrs[int(rng.integers(len(nbrs)))]
        seen[ny, nx] = True
        blocked[2 * ny + 1, 2 * nx + 1] = False
        blocked[cy + ny + 1, cx + nx + 1] = False
        stack.append((nx, ny))
    return blocked


def serpentine(rows: int, width: int) -> NDArray[np.bool_]:
    """One corridor winding through ``rows`` rows of ``width`` cells, walls between them:
    it starts at (0, 0) and ends at the far end of the last row."""
    blocked = np.ones((2 * rows - 1, width), dtype=bool)
    blocked[0::2, :] = False
    for r in range(rows - 1):
        x = width - 1 if r % 2 == 0 else 0  # the opening to the next row alternates sides
        blocked[2 * r + 1, x] = False
    return blocked


# -- the textbook model ------------------------------------------------------------------


def neighbour_table(
    blocked: NDArray[np.bool_], *, corner_cutting: bool = False
) -> list[list[tuple[int, float]]]:
    """For each cell index, its connected 8-neighbours with their distance.

    A diagonal connection is cut (without corner cutting) when both orthogonal cells are
    obstacles, as a vehicle's diagonal step is.
    """
    h, w = blocked.shape
    table: list[list[tuple[int, float]]] = [[] for _ in range(h * w)]
    for y in range(h):
        for x in range(w):
            for dx, dy in MOVES8:
                nx, ny = x + dx, y + dy
                if not (0 <= nx < w and 0 <= ny < h):
                    continue
                if dx and dy and not corner_cutting and blocked[y, nx] and blocked[ny, x]:
                    continue
                table[y * w + x].append((ny * w + nx, SQRT2 if dx and dy else 1.0))
    return table


def textbook_float64(
    blocked: NDArray[np.bool_],
    goal: Cell,
    *,
    gamma: float = 3.0,
    E: float = 200.0,
    beta: float = 0.01,
    corner_cutting: bool = False,
    max_iter: int = 100_000,
) -> tuple[NDArray[np.float64], int]:
    """Synchronous iteration x <- g(sum_j w_ij x_j + I_i) from x = 0 until it stops changing.

    Plain float64 in the linear domain, exactly as eqs. (1)-(4) read (g(x) = beta x on
    [0, 1), 1 from 1 on, 0 for x <= 0). Returns the activity (h, w) and the iterations.
    """
    h, w = blocked.shape
    n = h * w
    # Dense-ish weighted adjacency as index arrays, for a vectorised sum.
    src, dst, wt = [], [], []
    for i, nbrs in enumerate(neighbour_table(blocked, corner_cutting=corner_cutting)):
        for j, d in nbrs:
            src.append(i)
            dst.append(j)
            wt.append(math.exp(-gamma * d * d))
    src_a, dst_a, wt_a = np.array(src), np.array(dst), np.array(wt)
    inp = np.zeros(n)
    inp[blocked.reshape(-1)] = -E
    inp[goal[1] * w + goal[0]] = E
    x = np.zeros(n)
    for it in range(1, max_iter + 1):
        s = np.zeros(n)
        np.add.at(s, src_a, wt_a * x[dst_a])
        a = s + inp
        new = np.where(a <= 0.0, 0.0, np.where(a >= 1.0, 1.0, beta * a))
        if np.array_equal(new, x):
            return x.reshape(h, w), it
        x = new
    raise AssertionError("the textbook iteration did not settle")


def textbook_decimal(
    blocked: NDArray[np.bool_],
    goal: Cell,
    *,
    gamma: float = 3.0,
    beta: float = 0.01,
    corner_cutting: bool = False,
    digits: int = 50,
    rel_tol: str = "1e-40",
) -> list[list[Decimal | None]]:
    """The fixed point of eqs. (1)-(4) in ``digits``-digit decimal arithmetic.

    Gauss-Seidel sweeps in order of graph distance from the goal (the fixed point is unique,
    so the order only changes the speed) until no cell changes by more than ``rel_tol``
    relative. Activity far from the goal is ~1e-1000 and more: no underflow with decimals.
    Returns per [y][x] a Decimal (0 where unreachable) or None for obstacles.

    Free non-goal cells stay below 1 (beta * sum w < 1), so g is beta * (.) there; the goal's
    input E saturates it at 1.
    """
    h, w = blocked.shape
    table = neighbour_table(blocked, corner_cutting=corner_cutting)
    with localcontext() as ctx:
        ctx.prec = digits
        ctx.Emin = -999_999_999
        bd = Decimal(beta)
        wts = {1.0: (Decimal(-gamma)).exp(), SQRT2: (Decimal(-2 * gamma)).exp()}
        gi = goal[1] * w + goal[0]
        # BFS order from the goal over free cells.
        order, seen = [gi], {gi}
        k = 0
        while k < len(order):
            i = order[k]
            k += 1
            for j, _ in table[i]:
                if j not in seen and not blocked.flat[j]:
                    seen.add(j)
                    order.append(j)
        x = [Decimal(0)] * (h * w)
        x[gi] = Decimal(1)
        tol = Decimal(rel_tol)
        while True:
            worst = Decimal(0)
            for i in order[1:]:
                s = sum((wts[d] * x[j] for j, d in table[i] if not blocked.flat[j]), Decimal(0))
                new = bd * s
                if new >= 1:  # pragma: no cover - impossible for free cells
                    new = Decimal(1)
                if x[i] != 0:
                    worst = max(worst, abs(new - x[i]) / x[i])
                elif new != 0:
                    worst = Decimal(1)
                x[i] = new
            if worst <= tol:
                break
        return [[None if blocked[y, xx] else x[y * w + xx] for xx in range(w)] for y in range(h)]


def decimal_log(v: Decimal) -> float:
    """Natural log of a (possibly astronomically small) positive Decimal, as a float."""
    with localcontext() as ctx:
        ctx.prec = 50
        ctx.Emin = -999_999_999
        return float(v.ln())
