"""The activity landscape: lateral connections, cell inputs and the reference step.

Representation
--------------
Activity is held as its natural logarithm ``L = log x`` (``-inf`` for ``x = 0``). With the
paper's parameters activity falls by a factor ``beta * exp(-gamma) ~ 5e-4`` per cell, so
plain float64 underflows to 0 beyond ~90 cells of path and the vehicle never moves. In the
log domain eq. (1) for a free cell is ``L_i = log(beta) + logsumexp_j(log w_ij + L_j)``:
only non-negative terms are summed, so it is exact and cannot underflow.

Only the positive part of the activity propagates (``g`` clips at 0 in eq. (4); ``[x]+`` in
the shunting equation), so obstacle cells carry ``L = -inf``. The negative valleys of the
shunting model (Fig. 5B) are reported by :func:`obstacle_values`, never propagated.

Cell kinds are :data:`FREE` (input 0), :data:`GOAL` (input ``+E``), :data:`OBSTACLE`
(input ``-E``: static, moving and, in hard mode, virtual obstacles) and :data:`BAND` (input
0: a free cell in a soft margin's band, which a connection longer than one step cannot
cross).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from numpy.typing import NDArray

from ._kernels import LINEAR_SPAN
from .params import Params

__all__ = [
    "BAND",
    "FREE",
    "GOAL",
    "OBSTACLE",
    "Connections",
    "model_constants",
    "obstacle_values",
    "reference_step",
]

FREE = np.uint8(0)
GOAL = np.uint8(1)
OBSTACLE = np.uint8(2)
BAND = np.uint8(3)

FloatGrid = NDArray[np.float64]
KindGrid = NDArray[np.uint8]


@dataclass(frozen=True)
class Connections:
    """Lateral connections of one neuron, as offsets with log-weights.

    Attributes
    ----------
    dx, dy : ndarray of int64, shape (K,)
        Offsets to the connected neighbours, in cells.
    log_w : ndarray of float64, shape (K,)
        ``log w`` of each connection (eq. (2), or ``log(mu / d)`` for the shunting model).
    mid_ptr : ndarray of int64, shape (K + 1,)
        Connection ``k`` is cut when any of the cells ``mid_dx/mid_dy[mid_ptr[k]:mid_ptr[k+1]]``
        (offsets from the same neuron) is an obstacle or, for a connection longer than one
        step, in a soft margin's band; a diagonal step, whose cells are its two orthogonal
        cells, only when both are obstacles. This is the corner-cutting rule.
    mid_dx, mid_dy : ndarray of int64
    """

    dx: NDArray[np.int64]
    dy: NDArray[np.int64]
    log_w: NDArray[np.float64]
    mid_ptr: NDArray[np.int64]
    mid_dx: NDArray[np.int64]
    mid_dy: NDArray[np.int64]

    @classmethod
    def build(cls, params: Params) -> Connections:
        """Connections within ``params.radius``, with the cells each one crosses.

        Without corner cutting a diagonal step is cut between two blocked orthogonal
        cells (issue 2's definition of corner cutting; docs/decisions/0004), and a longer
        connection needs every cell of the rectangle between its two cells to be free, so
        it only joins cells a vehicle can drive between inside that rectangle.
        (Asking only for the cells its segment touches let a knight's-move connection
        light a cell more than every neighbour it could step to, and with flat weights the
        vehicle stalled there: ninth round of docs/decisions/0001-numerics.md.) With corner
        cutting only cells whose interior the segment crosses count, so the 8 neighbours
        use the paper's literal weights while a longer connection still cannot jump over a
        wall.

        In soft mode a longer connection must not cross the margin's band either (cells of
        kind :data:`BAND`). Over the band it would carry activity past the attenuated
        cells, and a cell beside the band could then be more active than every neighbour
        it can step to: the vehicle deadlocked on most maps at a soft margin of 2 and a
        radius of 2. The 8 neighbours still connect through the band, attenuated.
        """
        r = params.radius
        ri = math.floor(r + 1e-9)
        dxs, dys, lws, ptr, mdx, mdy = [], [], [], [0], [], []
        for oy in range(-ri, ri + 1):
            for ox in range(-ri, ri + 1):
                d = math.hypot(ox, oy)
                if (ox == 0 and oy == 0) or d > r + 1e-9:
                    continue
                dxs.append(ox)
                dys.append(oy)
                lws.append(math.log(params.weight(d)))
                for cx, cy in _crossed_cells(ox, oy, rectangle=not params.corner_cutting):
                    mdx.append(cx)
                    mdy.append(cy)
                ptr.append(len(mdx))
        # Straight neighbours first, then diagonals: navigation relies on the first eight
        # being the 8-neighbourhood when radius >= sqrt(2).
        order = sorted(range(len(dxs)), key=lambda k: (dxs[k] ** 2 + dys[k] ** 2, k))
        new_ptr = [0]
        nmdx: list[int] = []
        nmdy: list[int] = []
        for k in order:
            nmdx.extend(mdx[ptr[k] : ptr[k + 1]])
            nmdy.extend(mdy[ptr[k] : ptr[k + 1]])
            new_ptr.append(len(nmdx))
        return cls(
            dx=np.array([dxs[k] for k in order], dtype=np.int64),
            dy=np.array([dys[k] for k in order], dtype=np.int64),
            log_w=np.array([lws[k] for k in order], dtype=np.float64),
            mid_ptr=np.array(new_ptr, dtype=np.int64),
            mid_dx=np.array(nmdx, dtype=np.int64),
            mid_dy=np.array(nmdy, dtype=np.int64),
        )

    def __len__(self) -> int:
        return len(self.dx)


def _crossed_cells(ox: int, oy: int, *, rectangle: bool) -> list[tuple[int, int]]:
    """Cells other than the endpoints that a connection from (0, 0) to (ox, oy) needs free.

    ``rectangle``: every cell of the rectangle the two cells span. Otherwise only the cells
    whose open interior the segment between the two centres crosses (exact arithmetic, so
    a segment through a cell corner is classified without rounding).
    """
    cells = []
    for cy in range(min(0, oy), max(0, oy) + 1):
        for cx in range(min(0, ox), max(0, ox) + 1):
            if (cx, cy) in ((0, 0), (ox, oy)):
                continue
            if rectangle or _segment_crosses_square(ox, oy, cx, cy):
                cells.append((cx, cy))
    return cells


def _segment_crosses_square(ox: int, oy: int, cx: int, cy: int) -> bool:
    # Liang-Barsky clipping of P(t) = t * (ox, oy), t in [0, 1], against the open square
    # (cx - 1/2, cx + 1/2) x (cy - 1/2, cy + 1/2).
    lo, hi = Fraction(0), Fraction(1)
    half = Fraction(1, 2)
    for d, c in ((ox, cx), (oy, cy)):
        a, b = c - half, c + half
        if d == 0:
            if not a < 0 < b:
                return False
            continue
        t1, t2 = sorted((a / d, b / d))
        lo, hi = max(lo, t1), min(hi, t2)
    return lo < hi


# The 8-neighbour table as Connections.build orders it; the kernels unroll this case.
_EIGHT = ((0, -1), (-1, 0), (1, 0), (0, 1), (-1, -1), (1, -1), (-1, 1), (1, 1))


def model_constants(params: Params, conn: Connections) -> NDArray[np.float64]:
    """Kernel constants: ``[model, log beta, log E, log A, log B, A, E, dt, eight, linear]``.

    ``eight`` is 1 (corner cutting) or 0 for the plain 8-neighbour table, -1 otherwise.
    ``linear`` is 1 when the discrete model's activity can be held in the kernels' linear
    form (no connection falls by more than ``_kernels.LINEAR_SPAN`` log units), else 0.
    """
    eight = list(zip(conn.dx.tolist(), conn.dy.tolist(), strict=True)) == list(_EIGHT)
    steepest = -(math.log(params.beta) + float(conn.log_w.min()))
    linear = params.model == "discrete" and steepest < LINEAR_SPAN
    return np.array(
        [
            0.0 if params.model == "discrete" else 1.0,
            math.log(params.beta),
            math.log(params.e_input),
            math.log(params.A),
            math.log(params.B),
            params.A,
            params.e_input,
            params.dt,
            (1.0 if params.corner_cutting else 0.0) if eight else -1.0,
            1.0 if linear else 0.0,
        ],
        dtype=np.float64,
    )


def _lateral(L: FloatGrid, kind: KindGrid, conn: Connections) -> FloatGrid:
    """``log sum_j w_ij x_j`` for every cell, with cut connections left out."""
    h, w = L.shape
    pad = int(max(np.abs(conn.dx).max(), np.abs(conn.dy).max()))
    Lp = np.pad(L, pad, constant_values=-np.inf)
    blocked = np.pad(kind == OBSTACLE, pad, constant_values=True)
    banded = np.pad(kind == BAND, pad, constant_values=False) | blocked
    terms = np.full((len(conn),) + L.shape, -np.inf)
    for k in range(len(conn)):
        dx, dy = int(conn.dx[k]), int(conn.dy[k])
        term = Lp[pad + dy : pad + dy + h, pad + dx : pad + dx + w] + conn.log_w[k]
        # a diagonal step is cut between two blocked cells, a longer connection by any
        # blocked or band cell
        step = abs(dx) == abs(dy) == 1
        cells = blocked if step else banded
        mids = []
        for m in range(int(conn.mid_ptr[k]), int(conn.mid_ptr[k + 1])):
            mx, my = int(conn.mid_dx[m]), int(conn.mid_dy[m])
            mids.append(cells[pad + my : pad + my + h, pad + mx : pad + mx + w])
        if mids:
            rule = np.logical_and if step else np.logical_or
            cut = rule.reduce(mids)
            term = np.where(cut, -np.inf, term)
        terms[k] = term
    top = terms.max(axis=0)
    safe_top = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(divide="ignore"):
        return np.where(
            np.isfinite(top), safe_top + np.log(np.exp(terms - safe_top).sum(axis=0)), -np.inf
        )


def reference_step(
    L: FloatGrid, kind: KindGrid, penalty: FloatGrid | None, conn: Connections, params: Params
) -> FloatGrid:
    """One synchronous iteration of the model over the whole grid, in the log domain.

    This is the readable reference the fast kernels are tested against; it mirrors the
    equations term by term.

    Parameters
    ----------
    L : ndarray of float64, shape (height, width)
        Current log-activity, ``-inf`` where the activity is 0.
    kind : ndarray of uint8, shape (height, width)
        :data:`FREE`, :data:`GOAL` or :data:`OBSTACLE` per cell.
    penalty : ndarray of float64, shape (height, width), or None
        Soft-mode log-attenuation per cell (0 outside the margin band).
    conn : Connections
    params : Params

    Returns
    -------
    ndarray of float64, shape (height, width)
        The log-activity after one iteration (eq. (1)) or one integration step of length
        ``params.dt`` (shunting model).
    """
    # log sum_j w_ij [x_j]+ : the lateral excitation of eq. (1).
    S = _lateral(L, kind, conn)
    target = kind == GOAL
    log_e = math.log(params.e_input)
    # Excitatory input [I_i]+ = E at the target; obstacles get -E, which eq. (4)'s g and
    # the shunting [x]+ both clip to zero activity.
    excitation = np.where(target, np.logaddexp(S, log_e), S)
    # Soft mode scales a cell's equilibrium activity by exp(-penalty); never the target's.
    atten = 0.0 if penalty is None else np.where(target, 0.0, penalty)
    with np.errstate(divide="ignore", invalid="ignore"):
        if params.model == "discrete":
            # Eq. (4): g(x) = beta * x on [0, 1), 1 for x >= 1.
            new = np.where(excitation >= 0.0, 0.0, math.log(params.beta) + excitation) - atten
        else:
            # dx/dt = -A x + (B - x) e - (D + x) [I]-, with the excitation e held over dt:
            # exact for a linear ODE, so stable for any dt. x relaxes to B e / (A + e).
            e = np.exp(excitation)
            rate = params.A + e
            log_eq = math.log(params.B) + excitation - np.log(rate) - atten
            decay = -rate * params.dt
            new = np.logaddexp(L + decay, log_eq + np.log(-np.expm1(decay)))
            new = np.where(np.isfinite(excitation), new, L + decay)
    return np.where(kind == OBSTACLE, -np.inf, new)


def obstacle_values(L: FloatGrid, kind: KindGrid, conn: Connections, params: Params) -> FloatGrid:
    """Linear activity of obstacle cells at equilibrium (0 elsewhere).

    In the discrete model eq. (4) clips obstacles to 0. In the shunting model an obstacle
    relaxes to ``(B e - D E) / (A + e + E)``: the negative valleys of Fig. 5B. They never
    propagate, so they are derived here rather than held as state.
    """
    out = np.zeros(L.shape)
    if params.model == "discrete":
        return out
    e = np.exp(_lateral(L, kind, conn))
    E = params.e_input
    val = (params.B * e - params.D * E) / (params.A + e + E)
    return np.where(kind == OBSTACLE, val, out)
