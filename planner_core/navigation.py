"""Navigation over the activity landscape: eq. (5) and the Autonomous Navigation algorithm.

The next command location ``L_n`` is the allowed 8-neighbour with the highest activity
(eq. (5)); with ``Params(move_rule="weighted")`` it is the one with the highest ``w_ij x_j``,
which only differs in ranking a diagonal neighbour by the weight its connection loses.
Following Fig. 4, the vehicle only moves to an unvisited neighbour whose
activity exceeds its own; when only visited neighbours are better it reports a deadlock
(a loop the landscape would drive it round) and clears its visited flags.

At the fixed point every reachable free cell has a neighbour of strictly higher activity
(``x_i <= beta * sum_j w_ij * max_j x_j`` and ``beta * sum_j w_ij < 1``), so in a static
map the ascent never stalls and reaches the goal, the only maximum.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _kernels
from .errors import InvalidParameterError, OutOfBoundsError, shown
from .landscape import OBSTACLE

__all__ = ["PathResult", "Status", "StepResult", "choose_move", "path_metrics"]

Cell = tuple[int, int]

# Cells this far from 0 are refused by path_metrics: their differences could wrap int64.
_FAR = 2**62

# The 8 moves, straight ones first so that exact ties prefer a straight step.
MOVES: tuple[Cell, ...] = ((1, 0), (0, 1), (-1, 0), (0, -1), (1, 1), (-1, 1), (-1, -1), (1, -1))


class Status(enum.StrEnum):
    """What the vehicle does at one step."""

    MOVING = "moving"
    WAITING = "waiting"  # no better neighbour yet: the activity has not reached it
    ARRIVED = "arrived"
    DEADLOCK = "deadlock"  # only visited neighbours are better (Fig. 4)
    UNREACHABLE = "unreachable"  # converged, and the goal cannot be reached

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class StepResult:
    """One navigation step: the command location ``L_n`` and where the vehicle is now."""

    command: Cell
    position: Cell
    status: Status
    iteration: int


@dataclass(frozen=True)
class PathResult:
    """A path rolled out on the landscape, start and (if reached) goal inclusive.

    ``length`` is octile (straight step 1, diagonal sqrt(2)) in cells; ``length_m`` the same
    in metres (None without a map resolution). Clearances are Euclidean distances in cells
    from path cell centres to the nearest real obstacle cell centre (None without obstacles).
    ``status`` is ``arrived`` when the path ends at the goal.
    """

    status: Status
    path: list[Cell]
    length: float
    length_m: float | None
    turns: int
    min_clearance: float | None
    mean_clearance: float | None
    iterations: int
    reason: str | None = None


def allowed_moves(kind: NDArray[np.uint8], cell: Cell, *, corner_cutting: bool) -> list[Cell]:
    """Neighbours the vehicle may command now: in the map, not an obstacle (real, or
    virtual in hard mode) and, without corner cutting, not a diagonal between two blocked
    orthogonal cells."""
    h, w = kind.shape
    x, y = cell
    out = []
    for dx, dy in MOVES:
        nx, ny = x + dx, y + dy
        if not (0 <= nx < w and 0 <= ny < h) or kind[ny, nx] == OBSTACLE:
            continue
        if dx and dy and not corner_cutting and kind[y, nx] == OBSTACLE and kind[ny, x] == OBSTACLE:
            continue
        out.append((nx, ny))
    return out


def choose_move(
    L: NDArray[np.float64],
    kind: NDArray[np.uint8],
    cell: Cell,
    heading: Cell | None,
    visited: NDArray[np.bool_] | None,
    *,
    corner_cutting: bool,
    turn_tolerance: float,
    diagonal_penalty: float = 0.0,
) -> tuple[Cell | None, bool]:
    """Pick ``L_n`` by eq. (5) among unvisited, allowed neighbours better than ``cell``.

    Parameters
    ----------
    L : ndarray of float64, shape (h, w)
        Log-activity.
    kind : ndarray of uint8, shape (h, w)
        Cell kinds (see :mod:`planner_core.landscape`).
    cell : (int, int)
        Current vehicle cell ``L_c``.
    heading : (int, int) or None
        Last move, for the least-turning tie-break.
    visited : ndarray of bool, shape (h, w), or None
        Visited flags of Fig. 4 (None: ignore).
    diagonal_penalty : float
        Log-units subtracted from a diagonal neighbour's activity when ranking the better
        neighbours (:attr:`Params.diagonal_penalty`; 0 is eq. (5) as written).

    Returns
    -------
    move : (int, int) or None
        The command location, or None when no unvisited neighbour is better.
    deadlock : bool
        True when a better neighbour exists but every one is visited.
    """
    h, w = L.shape
    if not (0 <= cell[0] < w and 0 <= cell[1] < h):  # numpy would wrap a negative index
        raise OutOfBoundsError(
            f"cell {shown(cell)} is outside the {w}x{h} map", field="cell", value=cell
        )
    here = L[cell[1], cell[0]] if kind[cell[1], cell[0]] != OBSTACLE else -math.inf
    best: Cell | None = None
    best_v = -math.inf
    blocked_by_visit = False
    candidates: list[tuple[float, Cell]] = []
    for n in allowed_moves(kind, cell, corner_cutting=corner_cutting):
        if not L[n[1], n[0]] > here:
            continue
        if visited is not None and visited[n[1], n[0]]:
            blocked_by_visit = True
            continue
        v = float(L[n[1], n[0]])
        if n[0] != cell[0] and n[1] != cell[1]:
            v -= diagonal_penalty
        candidates.append((v, n))
        if v > best_v:
            best, best_v = n, v
    if best is None:
        return None, blocked_by_visit
    if heading is not None:  # with a tolerance of 0 an exact tie still keeps the heading
        ahead = (cell[0] + heading[0], cell[1] + heading[1])
        for v, n in candidates:
            if n == ahead and v >= best_v - turn_tolerance:
                return n, False
    return best, False


def path_metrics(
    path: Sequence[Cell] | NDArray[np.int64], clearance: NDArray[np.float64] | None
) -> tuple[float, int, float | None, float | None]:
    """Octile length (cells), turns, min and mean clearance (cells) of a path.

    ``path`` is a sequence of cells ``(x, y)`` or an integer array of shape (n, 2), each
    cell the one before it or one of its 8 neighbours (a vehicle that waited repeats its
    cell; that adds no length and no turn). ``clearance`` is the distance of each path
    cell to the nearest real obstacle, shape (n,), or None when there are no obstacles.

    Raises
    ------
    InvalidParameterError
        A path that is no such sequence, or jumps (``field="path"``); a clearance of
        another length (``field="clearance"``).
    """
    cells: NDArray[Any]
    try:
        cells = np.asarray(path)
    except (ValueError, TypeError):  # ragged
        cells = np.array(None, dtype=object)
    if cells.size == 0 and cells.ndim >= 1:  # [] reads as floats
        cells = np.empty((0, 2), dtype=np.int64)
    if (
        cells.dtype.kind not in "iu"
        or cells.ndim != 2
        or cells.shape[1] != 2
        or (cells.size and not -_FAR < int(cells.min()) <= int(cells.max()) < _FAR)
    ):
        raise InvalidParameterError(
            f"path {shown(path)} is not a sequence of (x, y) integer cells",
            field="path", value=path,
        )  # fmt: skip
    cells = cells.astype(np.int64, copy=False)
    # One compiled loop: the numpy version took ~40 us on a 400-cell path, in ~10 calls.
    straight, diagonal, turns, jump = _kernels.path_shape(cells[:, 0], cells[:, 1])
    if jump >= 0:
        raise InvalidParameterError(
            f"path jumps from {shown(tuple(cells[jump - 1].tolist()))} to "
            f"{shown(tuple(cells[jump].tolist()))} (step {jump})",
            field="path", value=path,
        )  # fmt: skip
    if clearance is not None and np.shape(clearance) != (len(cells),):
        raise InvalidParameterError(
            f"clearance of shape {np.shape(clearance)} for a path of {len(cells)} cells",
            field="clearance", value=clearance,
        )  # fmt: skip
    return step_metrics(straight, diagonal, turns, clearance)


def step_metrics(
    straight: int, diagonal: int, turns: int, clearance: NDArray[np.float64] | None
) -> tuple[float, int, float | None, float | None]:
    """:func:`path_metrics` from the path's counts of straight and diagonal steps and turns
    (as :func:`planner_core._kernels.path_shape` counts them) and its clearance."""
    length = float(straight) + math.sqrt(2.0) * float(diagonal)
    if clearance is None or clearance.size == 0:
        return length, int(turns), None, None
    return length, int(turns), float(clearance.min()), float(clearance.mean())
