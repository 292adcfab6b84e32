"""Virtual obstacles: the Obstacle Enlargement algorithm of the paper (Fig. 3).

Every cell within the safety margin of a real obstacle (static or moving) becomes a
*virtual obstacle*. The margin is ``safety_margin`` cells in the Chebyshev metric (the
paper flags the 8 adjacent neurons for a margin of 1), united with ``robot_radius`` /
``inflation_radius`` metres in the Euclidean metric between cell centres, as Nav2 inflates.

Hard mode (the paper) gives virtual cells the obstacle input ``-E``; soft mode leaves them
free but attenuates their activity, most next to the obstacle and falling with the square
of the distance to the band's edge, so narrow doors stay usable while wide passages are
taken down the middle.

The margin never covers the vehicle's cell or the goal. When either lies inside the band,
every shortest way out of the band is exempted too (:func:`escape_path`), so a vehicle that
starts inside the margin can leave it and a goal inside it can be reached. A way out takes
no diagonal between two band cells, which a move would refuse while both are virtual. The search for
the way out is bounded (see :func:`escape_limit`): where it finds no edge of the band, as
in a maze of corridors narrower than the margin, only the cell itself is exempt, and a plan
reports that the margin closes the route instead of quietly dropping the margin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from .errors import InvalidParameterError
from .params import MAX_MARGIN, Params

__all__ = ["Margin", "band_window", "escape_limit", "escape_path"]

Cell = tuple[int, int]
BoolGrid = NDArray[np.bool_]


# A margin in cells wider than any map the kernels can index (int32 cell numbers).
_WIDEST = float(2**31)


@dataclass(frozen=True)
class Margin:
    """The margin in cells: Chebyshev ``cells`` united with Euclidean ``radius``."""

    cells: int
    radius: float

    @classmethod
    def from_params(cls, params: Params, resolution: float | None) -> Margin:
        robot, inflation = params.robot_radius or 0.0, params.inflation_radius or 0.0
        metres = max(robot, inflation)
        if metres > 0 and resolution is None:
            name = "robot_radius" if robot >= inflation else "inflation_radius"  # the wider
            raise InvalidParameterError(
                f"{name}={metres} is in metres but the map has no resolution",
                field=name,
                value=metres,
            )
        # Capped where it already covers any map (and stays finite: 1 m at a resolution of
        # 5e-324 m is infinitely many cells).
        radius = min(metres / resolution, _WIDEST) if resolution else 0.0
        return cls(cells=params.safety_margin, radius=radius)

    @property
    def active(self) -> bool:
        return self.cells > 0 or self.radius >= 1.0

    @property
    def reach(self) -> int:
        """Largest distance in cells at which an obstacle can still mark a cell."""
        return max(self.cells, math.floor(self.radius + 1e-9))

    def depth(self, blocked: BoolGrid) -> NDArray[np.float64]:
        """How deep each cell lies in the band, squared: k² for a cell k cells in from the
        band's edge (k = 1 on the edge, the margin next to an obstacle; Euclidean, k runs
        from 1 at ``radius``, at most the widest cell margin), 0 outside it.

        Soft mode attenuates a cell by its depth times ``soft_attenuation``. Linear in k
        and scaled to 1 next to an obstacle (as before session 17), a wider margin made
        the cells nearest a wall cheaper relative to the rest of the band, and the path
        came closer: 2 cells from the four-doors room's walls with margin 1, 1 cell with
        margin 2. Squared and unscaled, margins 1-4 all keep it 2 cells away there.

        Parameters
        ----------
        blocked : ndarray of bool, shape (h, w)
            Real obstacles of a window that extends ``reach`` cells beyond the cells of
            interest (cells nearer its border may miss obstacles outside it).

        Returns
        -------
        ndarray of float64, shape (h, w)
            0 outside the band and on obstacles themselves.
        """
        depth = np.zeros(blocked.shape)
        if not blocked.any() or not self.active:
            return depth
        free = ~blocked
        if self.cells > 0:
            cheb = ndimage.distance_transform_cdt(free, metric="chessboard").astype(np.float64)
            inside = free & (cheb <= self.cells)
            depth[inside] = (self.cells + 1 - cheb[inside]) ** 2
        if self.radius >= 1.0:
            eucl = ndimage.distance_transform_edt(free)
            inside = free & (eucl <= self.radius + 1e-9)
            # k capped as a cell margin is (64): a metre margin can span billions of cells
            k = np.minimum(self.radius + 1 - eucl[inside], MAX_MARGIN)
            depth[inside] = np.maximum(depth[inside], k**2)
        return depth


def band_window(
    blocked: BoolGrid, margin: Margin, y0: int, y1: int, x0: int, x1: int
) -> NDArray[np.float64]:
    """Band depth for the window ``[y0:y1, x0:x1]`` of a full map of real obstacles.

    Only obstacles within ``margin.reach`` of the window matter, so the work is
    proportional to the window, not to the map.
    """
    h, w = blocked.shape
    r = margin.reach
    ey0, ey1 = max(0, y0 - r), min(h, y1 + r)
    ex0, ex1 = max(0, x0 - r), min(w, x1 + r)
    depth = margin.depth(blocked[ey0:ey1, ex0:ex1])
    return depth[y0 - ey0 : y1 - ey0, x0 - ex0 : x1 - ex0]


def escape_limit(margin: Margin) -> int:
    """Most cells :func:`escape_path` visits while looking for a way out of the band.

    64 (reach + 1)² is a neighbourhood eight band widths across: enough for a way out
    along a corridor hundreds of cells long, while a region that is all band costs a
    bounded search on every move.
    """
    return 64 * (margin.reach + 1) ** 2


def escape_path(
    start: Cell, depth: NDArray[np.floating], blocked: BoolGrid, *, corner_cutting: bool, limit: int
) -> list[Cell]:
    """Every shortest 8-connected way from ``start`` out of the band, through free cells.

    ``depth`` is the band depth (> 0 inside the margin band) and ``blocked`` the real
    obstacles, both shape (h, w). A ``start`` that an obstacle covers (a car on the
    vehicle's cell) is searched from as well: the band around that obstacle surrounds it.
    All the shortest ways are kept, not one: two of equal length can lead to different
    parts of the map, and the one taken might lead into a pocket the margin closes.
    The search visits at most ``limit`` cells. Returns the band cells on those ways
    (``start`` first), ``[]`` when ``start`` is neither in the band nor blocked, and
    ``[start]`` when the search finds no cell outside the band: the margin then walls the
    cell in, which the plan reports.
    """
    sx, sy = start

    # Looked up cell by cell: the search stays inside the band, not the whole map.
    def in_band(x: int, y: int) -> bool:
        return bool(depth[y, x] > 0 and not blocked[y, x])

    def corner(x: int, y: int) -> bool:
        return bool(blocked[y, x] or depth[y, x] > 0)

    if not (in_band(sx, sy) or blocked[sy, sx]):
        return []
    h, w = blocked.shape
    # Breadth first, a whole layer at a time, so that every way of the shortest length
    # is found; each cell keeps all its parents one step nearer the start.
    parents: dict[Cell, list[Cell]] = {start: []}
    steps = {start: 0}
    layer = [start]
    exits: list[Cell] = []  # the band cells a step away from a cell outside it
    while layer and not exits and len(parents) < limit:
        reached: list[Cell] = []
        for cx, cy in layer:
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    nx, ny = cx + dx, cy + dy
                    if (dx == 0 and dy == 0) or not (0 <= nx < w and 0 <= ny < h):
                        continue
                    if blocked[ny, nx]:
                        continue
                    # Moves refuse a diagonal between two obstacles, virtual ones included,
                    # so a way out may only take one beside a cell that stays free.
                    if dx and dy and not corner_cutting and corner(nx, cy) and corner(cx, ny):
                        continue
                    if not in_band(nx, ny):
                        if not exits or exits[-1] != (cx, cy):
                            exits.append((cx, cy))
                        continue
                    far = steps.get((nx, ny))
                    if far is None:
                        steps[(nx, ny)] = steps[(cx, cy)] + 1
                        parents[(nx, ny)] = [(cx, cy)]
                        reached.append((nx, ny))
                    elif far == steps[(cx, cy)] + 1:  # another way of the same length
                        parents[(nx, ny)].append((cx, cy))
        layer = reached
    if not exits:
        return [start]
    on_way: set[Cell] = set()
    todo = list(exits)
    while todo:
        cell = todo.pop()
        if cell not in on_way:
            on_way.add(cell)
            todo.extend(parents[cell])
    return [start] + sorted(on_way - {start})
